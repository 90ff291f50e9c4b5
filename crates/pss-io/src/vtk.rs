//! VTK image data: XML ImageData (`.vti`) and legacy `.vtk` files of
//! `DATASET STRUCTURED_POINTS`.
//!
//! `.vti`: `WholeExtent`, `Origin`, `Spacing`, `Direction` (axis-aligned;
//! negative axes flipped as for NIfTI), one `Piece` covering the whole
//! extent, and one `PointData` `DataArray`: the one `Scalars=` names, else
//! the first with one component. Formats `ascii`, `binary` (base64, with the
//! `header_type` UInt32/UInt64 size header) and `appended` (`raw` or
//! `base64` `AppendedData`); `compressor="vtkZLibDataCompressor"` (blocks of
//! zlib with their block header); `byte_order` Little/BigEndian; types Int8
//! to UInt32, Float32, Float64. The XML is scanned by hand (start tags and
//! their attributes, comments, processing instructions): no DOM is built and
//! the data are never held as text.
//!
//! `.vtk`: `ASCII` or `BINARY` (big-endian), `DIMENSIONS`, `SPACING` (or
//! `ASPECT_RATIO`), `ORIGIN`, `POINT_DATA n`, `SCALARS name type [1]`,
//! `LOOKUP_TABLE`, or `COLOR_SCALARS name 1` (how VTK's writer stores
//! unsigned char scalars: bytes, or value / 255 in ascii). Legacy files
//! have no direction. Other datasets (POLYDATA, UNSTRUCTURED_GRID, ...) are
//! refused naming their kind.
//!
//! Bounds: every size the header gives (the extent, the size header, the
//! zlib block header) is checked against the bytes the file holds before
//! anything is allocated; zlib blocks are inflated one by one to exactly
//! the size their header gives.

use crate::{axis_aligned, check_dims_stored, InputError, Source};
use pss_core::{DType, PackedVolume, Volume};
use std::io::Read;
use std::path::Path;

/// The longest start tag, and the longest legacy header.
const MAX_TAG: usize = 1 << 20;
/// Ascii data longer than this per value is refused unread (as for NRRD).
const MAX_ASCII_PER_VALUE: u64 = 64;

volume_reader!(
    "a `.vti` or legacy `.vtk` image (told by the content; ascii samples as float32 when packed)",
    ""
);

fn read_source(path: &Path, src: &mut Source) -> Result<PackedVolume, InputError> {
    let head = src.read_at(path, 0, (src.len() as usize).min(64))?;
    let start = head
        .strip_prefix(b"\xef\xbb\xbf")
        .unwrap_or(&head)
        .trim_ascii_start();
    if start.len() >= 5 && start[..5].eq_ignore_ascii_case(b"# vtk") {
        legacy(path, src)
    } else if start.starts_with(b"<") {
        xml(path, src)
    } else {
        Err(InputError::not_format(
            path,
            "not a VTK file (neither '# vtk DataFile' nor XML)",
        ))
    }
}

fn vtk_type(s: &str) -> Result<DType, &'static str> {
    Ok(match s {
        "Int8" => DType::I8,
        "UInt8" => DType::U8,
        "Int16" => DType::I16,
        "UInt16" => DType::U16,
        "Int32" => DType::I32,
        "UInt32" => DType::U32,
        "Float32" => DType::F32,
        "Float64" => DType::F64,
        "Int64" | "UInt64" => return Err(
            "64-bit integer samples are not supported (pss reads Int8 to UInt32, Float32, Float64)",
        ),
        _ => return Err("unsupported"),
    })
}

/// `n` numbers of a header attribute or line.
fn numbers<T: std::str::FromStr>(
    path: &Path,
    key: &str,
    v: &str,
    n: usize,
) -> Result<Vec<T>, InputError> {
    let x: Vec<T> = v
        .split_ascii_whitespace()
        .map(|t| t.parse::<T>())
        .collect::<Result<_, _>>()
        .map_err(|_| InputError::format(path, format!("{key} {v:?} is not {n} numbers")))?;
    if x.len() != n {
        return Err(InputError::format(
            path,
            format!("{key} {v:?} must be {n} numbers"),
        ));
    }
    Ok(x)
}

fn finite(path: &Path, key: &str, v: &str, n: usize) -> Result<Vec<f64>, InputError> {
    let x: Vec<f64> = numbers(path, key, v, n)?;
    if x.iter().any(|a| !a.is_finite()) {
        return Err(InputError::format(
            path,
            format!("{key} {v:?} must be {n} finite numbers"),
        ));
    }
    Ok(x)
}

// ------------------------------------------------------------------ XML

/// A start or end tag: its name and attributes.
#[derive(Debug, Default)]
struct Tag {
    name: String,
    attrs: Vec<(String, String)>,
    end: bool,
    empty: bool,
}

impl Tag {
    fn get(&self, k: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(a, _)| a == k)
            .map(|(_, v)| v.as_str())
    }
}

/// The input read forward through a buffer, its position known.
struct Scan<'r> {
    rd: Box<dyn Read + 'r>,
    buf: Vec<u8>,
    at: usize,
    base: u64,
    /// Where the last tag's `<` was.
    lt: u64,
}

impl<'r> Scan<'r> {
    fn pos(&self) -> u64 {
        self.base + self.at as u64
    }

    fn fill(&mut self, path: &Path) -> Result<bool, InputError> {
        if self.at < self.buf.len() {
            return Ok(true);
        }
        self.base += self.buf.len() as u64;
        self.at = 0;
        self.buf.resize(1 << 16, 0);
        let n = loop {
            match self.rd.read(&mut self.buf) {
                Ok(n) => break n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(InputError::io(path, e)),
            }
        };
        self.buf.truncate(n);
        Ok(n > 0)
    }

    fn byte(&mut self, path: &Path) -> Result<Option<u8>, InputError> {
        if !self.fill(path)? {
            return Ok(None);
        }
        self.at += 1;
        Ok(Some(self.buf[self.at - 1]))
    }

    /// Moves to the next `b` (consumed); false at the end of the input.
    fn skip_to(&mut self, path: &Path, b: u8) -> Result<bool, InputError> {
        while self.fill(path)? {
            if let Some(i) = self.buf[self.at..].iter().position(|&c| c == b) {
                self.at += i + 1;
                return Ok(true);
            }
            self.at = self.buf.len();
        }
        Ok(false)
    }

    /// Moves past the next occurrence of `pat` (comments, `?>`).
    fn skip_past(&mut self, path: &Path, pat: &[u8]) -> Result<bool, InputError> {
        let mut matched = 0;
        while let Some(c) = self.byte(path)? {
            if c == pat[matched] {
                matched += 1;
                if matched == pat.len() {
                    return Ok(true);
                }
            } else {
                matched = usize::from(c == pat[0]);
            }
        }
        Ok(false)
    }

    /// The next element tag (after text, comments, declarations), or None
    /// at the end of the input. `<` has not been read yet.
    fn tag(&mut self, path: &Path) -> Result<Option<Tag>, InputError> {
        loop {
            if !self.skip_to(path, b'<')? {
                return Ok(None);
            }
            self.lt = self.pos() - 1;
            let mut raw = Vec::new();
            let first = self.byte(path)?;
            match first {
                Some(b'?') => {
                    if !self.skip_past(path, b"?>")? {
                        return Err(InputError::truncated(
                            path,
                            "truncated: the XML ends inside a '<?'",
                        ));
                    }
                    continue;
                }
                Some(b'!') => {
                    let a = self.byte(path)?;
                    let b = self.byte(path)?;
                    let ok = if (a, b) == (Some(b'-'), Some(b'-')) {
                        self.skip_past(path, b"-->")?
                    } else {
                        self.skip_to(path, b'>')?
                    };
                    if !ok {
                        return Err(InputError::truncated(
                            path,
                            "truncated: the XML ends inside a comment or declaration",
                        ));
                    }
                    continue;
                }
                Some(c) => raw.push(c),
                None => {
                    return Err(InputError::truncated(
                        path,
                        "truncated: the XML ends inside a tag",
                    ))
                }
            }
            // to the closing '>' outside quotes
            let mut quote = 0u8;
            loop {
                let Some(c) = self.byte(path)? else {
                    return Err(InputError::truncated(
                        path,
                        "truncated: the XML ends inside a tag",
                    ));
                };
                if quote != 0 {
                    if c == quote {
                        quote = 0;
                    }
                } else if c == b'"' || c == b'\'' {
                    quote = c;
                } else if c == b'>' {
                    break;
                }
                raw.push(c);
                if raw.len() > MAX_TAG {
                    return Err(InputError::format(
                        path,
                        format!("an XML tag longer than {MAX_TAG} bytes"),
                    ));
                }
            }
            return parse_tag(path, &raw).map(Some);
        }
    }
}

fn parse_tag(path: &Path, raw: &[u8]) -> Result<Tag, InputError> {
    let text = std::str::from_utf8(raw).map_err(|_| {
        InputError::not_format(path, "not a VTK XML file (a tag is not UTF-8 text)")
    })?;
    let mut t = Tag::default();
    let mut s = text.trim();
    if let Some(r) = s.strip_prefix('/') {
        t.end = true;
        s = r.trim_start();
    }
    if let Some(r) = s.strip_suffix('/') {
        t.empty = true;
        s = r.trim_end();
    }
    let name_end = s.find(|c: char| c.is_ascii_whitespace()).unwrap_or(s.len());
    t.name = s[..name_end].to_string();
    if t.name.is_empty() {
        return Err(InputError::format(path, format!("bad XML tag <{text}>")));
    }
    let mut rest = s[name_end..].trim_start();
    while !rest.is_empty() {
        let bad = || InputError::format(path, format!("bad XML attribute in <{text}>"));
        let eq = rest.find('=').ok_or_else(bad)?;
        let key = rest[..eq].trim();
        let after = rest[eq + 1..].trim_start();
        let q = after.chars().next().ok_or_else(bad)?;
        if (q != '"' && q != '\'') || key.is_empty() || key.contains(char::is_whitespace) {
            return Err(bad());
        }
        let close = after[1..].find(q).ok_or_else(bad)?;
        let value = unescape(&after[1..1 + close]);
        t.attrs.push((key.to_string(), value));
        rest = after[close + 2..].trim_start();
    }
    Ok(t)
}

fn unescape(s: &str) -> String {
    if !s.contains('&') {
        return s.to_string();
    }
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&apos;", "'")
        .replace("&amp;", "&")
}

/// A `PointData` array as the XML describes it.
#[derive(Debug)]
struct Array {
    name: String,
    ty: String,
    comps: String,
    format: String,
    offset: Option<String>,
    /// Text between its start and end tag (ascii, binary).
    content: (u64, u64),
}

fn xml(path: &Path, src: &mut Source) -> Result<PackedVolume, InputError> {
    let len = src.len();
    let mut sc = Scan {
        rd: src.reader(path, 0)?,
        buf: Vec::new(),
        at: 0,
        base: 0,
        lt: 0,
    };
    let file = match sc.tag(path)? {
        Some(t) if t.name == "VTKFile" && !t.end => t,
        Some(t) => {
            return Err(InputError::not_format(
                path,
                format!(
                    "not a VTK XML file (the first element is <{}>, not <VTKFile>)",
                    t.name
                ),
            ))
        }
        None => {
            return Err(InputError::not_format(
                path,
                "not a VTK XML file (no <VTKFile> element)",
            ))
        }
    };
    match file.get("type") {
        Some("ImageData") => {}
        Some(k) => {
            return Err(InputError::unsupported(
                path,
                format!("VTK XML type {k:?}: only ImageData (.vti) volumes are read"),
            ))
        }
        None => return Err(InputError::format(path, "<VTKFile> has no type attribute")),
    }
    let big = match file.get("byte_order").unwrap_or("LittleEndian") {
        "LittleEndian" => false,
        "BigEndian" => true,
        b => {
            return Err(InputError::format(
                path,
                format!("byte_order {b:?} must be LittleEndian or BigEndian"),
            ))
        }
    };
    let header_bytes = match file.get("header_type").unwrap_or("UInt32") {
        "UInt32" => 4,
        "UInt64" => 8,
        h => {
            return Err(InputError::format(
                path,
                format!("header_type {h:?} must be UInt32 or UInt64"),
            ))
        }
    };
    let zlib = match file.get("compressor") {
        None | Some("") => false,
        Some("vtkZLibDataCompressor") => true,
        Some(c) => {
            return Err(InputError::unsupported(
                path,
                format!("compressor {c:?} is not supported (only vtkZLibDataCompressor)"),
            ))
        }
    };

    let mut image: Option<Tag> = None;
    let mut pieces = 0;
    let mut piece_extent: Option<String> = None;
    let mut in_points = false;
    let mut scalars: Option<String> = None;
    let mut arrays: Vec<Array> = Vec::new();
    let mut appended: Option<(String, u64)> = None;
    let mut closed = false;
    while let Some(t) = sc.tag(path)? {
        match (t.name.as_str(), t.end) {
            ("ImageData", false) => image = Some(t),
            ("Piece", false) => {
                pieces += 1;
                if pieces > 1 {
                    return Err(InputError::unsupported(
                        path,
                        "the ImageData has several Pieces; only one-piece images are read",
                    ));
                }
                piece_extent = t.get("Extent").map(str::to_string);
            }
            ("PointData", false) => {
                in_points = !t.empty;
                scalars = t.get("Scalars").map(str::to_string);
            }
            ("PointData", true) => in_points = false,
            ("DataArray", false) if in_points => {
                // the text up to the first element inside (VTK writes its
                // InformationKeys after the data), then to </DataArray>
                let start = sc.pos();
                let mut end = start;
                if !t.empty {
                    let mut first = true;
                    loop {
                        match sc.tag(path)? {
                            Some(e) if e.name == "DataArray" => {
                                if first {
                                    end = sc.lt;
                                }
                                if e.end {
                                    break;
                                }
                                return Err(InputError::format(
                                    path,
                                    "a DataArray inside a DataArray",
                                ));
                            }
                            Some(_) => {
                                if first {
                                    end = sc.lt;
                                }
                                first = false;
                            }
                            None => {
                                return Err(InputError::truncated(
                                    path,
                                    "truncated: a DataArray is not closed by </DataArray>",
                                ))
                            }
                        }
                    }
                }
                let get = |k: &str| t.get(k).map(str::to_string);
                arrays.push(Array {
                    name: get("Name").unwrap_or_default(),
                    ty: get("type").unwrap_or_default(),
                    comps: get("NumberOfComponents").unwrap_or_else(|| "1".into()),
                    format: get("format").unwrap_or_else(|| "ascii".into()),
                    offset: get("offset"),
                    content: (start, end),
                });
            }
            ("AppendedData", false) => {
                let enc = t.get("encoding").unwrap_or("raw").to_string();
                // the data begin after '_' (whitespace before it)
                loop {
                    match sc.byte(path)? {
                        Some(b'_') => break,
                        Some(c) if c.is_ascii_whitespace() => {}
                        _ => {
                            return Err(InputError::format(
                                path,
                                "AppendedData does not start with the '_' marker",
                            ))
                        }
                    }
                }
                appended = Some((enc, sc.pos()));
                break;
            }
            ("VTKFile", true) => {
                closed = true;
                break;
            }
            _ => {}
        }
    }
    drop(sc);
    if !closed && appended.is_none() {
        return Err(InputError::truncated(
            path,
            "truncated: the XML ends before </VTKFile>",
        ));
    }

    let image = image.ok_or_else(|| InputError::format(path, "no <ImageData> element"))?;
    let we = image
        .get("WholeExtent")
        .ok_or_else(|| InputError::format(path, "<ImageData> has no WholeExtent"))?;
    let ext: Vec<i64> = numbers(path, "WholeExtent", we, 6)?;
    if let Some(pe) = &piece_extent {
        let p: Vec<i64> = numbers(path, "Piece Extent", pe, 6)?;
        if p != ext {
            return Err(InputError::unsupported(
                path,
                format!("Piece Extent {pe:?} is not the WholeExtent {we:?} (pieces of a larger image are not read)"),
            ));
        }
    }
    let mut dims = [0usize; 3];
    for a in 0..3 {
        let n = ext[2 * a + 1]
            .checked_sub(ext[2 * a])
            .and_then(|d| d.checked_add(1))
            .filter(|&d| d > 0);
        dims[a] = match n.and_then(|n| usize::try_from(n).ok()) {
            Some(n) => n,
            None => {
                return Err(InputError::format(
                    path,
                    format!("WholeExtent {we:?}: every axis needs max >= min"),
                ))
            }
        };
    }
    let spacing = match image.get("Spacing") {
        Some(v) => finite(path, "Spacing", v, 3)?,
        None => vec![1.0; 3],
    };
    let origin = match image.get("Origin") {
        Some(v) => finite(path, "Origin", v, 3)?,
        None => vec![0.0; 3],
    };
    let m = match image.get("Direction") {
        Some(v) => finite(path, "Direction", v, 9)?,
        None => vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
    };
    // row-major: index axis a steps along column a
    let cols = [0, 1, 2].map(|a| [0, 1, 2].map(|r| m[3 * r + a] * spacing[a]));
    let signed = axis_aligned(path, cols)?;
    let origin = [0, 1, 2].map(|a| origin[a] + signed[a] * ext[2 * a] as f64);

    if arrays.is_empty() {
        return Err(InputError::format(
            path,
            "the image has no PointData DataArray",
        ));
    }
    let arr = match &scalars {
        Some(s) => arrays.iter().find(|a| &a.name == s).ok_or_else(|| {
            InputError::format(
                path,
                format!("PointData Scalars {s:?} names no DataArray of the point data"),
            )
        })?,
        None => arrays
            .iter()
            .find(|a| a.comps.trim() == "1")
            .unwrap_or(&arrays[0]),
    };
    if arr.comps.trim() != "1" {
        return Err(InputError::unsupported(
            path,
            format!(
                "DataArray {:?} has NumberOfComponents {}: only scalar (one-component) volumes are read",
                arr.name, arr.comps
            ),
        ));
    }
    let dtype = vtk_type(&arr.ty).map_err(|why| {
        InputError::format(
            path,
            format!(
                "DataArray {:?} type {:?}: {}",
                arr.name,
                arr.ty,
                if why == "unsupported" {
                    "unsupported (Int8, UInt8, Int16, UInt16, Int32, UInt32, Float32, Float64)"
                } else {
                    why
                }
            ),
        )
    })?;
    let (cs, ce) = arr.content;
    // the bytes that can hold the samples: an extent beyond them is a
    // truncation, told as one before the memory check (zlib data inflate
    // to at most 1032 times their size, ascii values take two characters
    // at least)
    let stored = match arr.format.as_str() {
        "ascii" => Some((ce - cs).div_ceil(2).saturating_mul(dtype.size() as u64)),
        "binary" => Some((ce - cs) / 4 * 3),
        "appended" => appended.as_ref().and_then(|(enc, at)| {
            let off: u64 = arr.offset.as_deref()?.trim().parse().ok()?;
            let left = len.checked_sub(at.saturating_add(off))?;
            match enc.as_str() {
                "raw" => Some(left),
                "base64" => Some(left / 4 * 3),
                _ => None,
            }
        }),
        _ => None,
    };
    let stored = match stored {
        Some(b) if zlib && arr.format != "ascii" => {
            Some(b.saturating_mul(1032).saturating_add(1024))
        }
        b => b,
    };
    let count = check_dims_stored(path, dims, dtype.size(), stored)?;
    let want = count * dtype.size();
    let layout = Layout {
        header_bytes,
        big,
        zlib,
        want,
    };
    let (bytes, stored, big) = match arr.format.as_str() {
        "ascii" => (
            ascii(path, src, cs, ce - cs, count, dtype, true)?,
            DType::F32,
            false,
        ),
        "binary" => {
            let chars = ce - cs;
            let r = Base64::new(Read::take(src.reader(path, cs)?, chars));
            (binary(path, r, chars / 4 * 3, &layout)?, dtype, big)
        }
        "appended" => {
            let Some((enc, at)) = &appended else {
                return Err(InputError::format(
                    path,
                    "an appended DataArray, but the file has no AppendedData",
                ));
            };
            let off = arr.offset.as_deref().unwrap_or("");
            let off: u64 = off.trim().parse().map_err(|_| {
                InputError::format(
                    path,
                    format!("DataArray offset {off:?} is not a whole number"),
                )
            })?;
            let start = at.saturating_add(off);
            if start > len {
                return Err(InputError::truncated(
                    path,
                    format!("truncated: DataArray offset {off} is past the end of the file"),
                ));
            }
            let left = len - start;
            match enc.as_str() {
                "raw" => (
                    binary(path, src.reader(path, start)?, left, &layout)?,
                    dtype,
                    big,
                ),
                "base64" => {
                    let r = Base64::new(src.reader(path, start)?);
                    (binary(path, r, left / 4 * 3, &layout)?, dtype, big)
                }
                e => {
                    return Err(InputError::format(
                        path,
                        format!("AppendedData encoding {e:?} must be raw or base64"),
                    ))
                }
            }
        }
        f => {
            return Err(InputError::format(
                path,
                format!("DataArray format {f:?} must be ascii, binary or appended"),
            ))
        }
    };
    let vol = PackedVolume {
        dims,
        spacing: [1.0; 3],
        origin,
        dtype,
        stored,
        big_endian: big,
        scale: None,
        bytes,
    };
    crate::finish_volume(path, path, vol, signed)
}

/// How a binary or appended array is laid out.
struct Layout {
    header_bytes: usize,
    big: bool,
    zlib: bool,
    /// The samples' size, from the extent and the type.
    want: usize,
}

fn read_full(path: &Path, r: &mut dyn Read, buf: &mut [u8], what: &str) -> Result<(), InputError> {
    r.read_exact(buf).map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => {
            InputError::truncated(path, format!("truncated: the data end inside {what}"))
        }
        // base64 that does not decode
        std::io::ErrorKind::InvalidData => InputError::format(path, format!("{e} (in {what})")),
        _ => InputError::io(path, e),
    })
}

/// The samples of a binary (decoded from base64) or appended array: a size
/// header, then the data or zlib blocks. `avail`: the most bytes `r` can
/// give, so that no header's size is believed beyond the file.
fn binary(path: &Path, mut r: impl Read, avail: u64, l: &Layout) -> Result<Vec<u8>, InputError> {
    let h = l.header_bytes;
    let word = |r: &mut dyn Read, what: &str| -> Result<u64, InputError> {
        let mut b = [0u8; 8];
        read_full(path, r, &mut b[..h], what)?;
        Ok(match (h, l.big) {
            (4, false) => u32::from_le_bytes(b[..4].try_into().unwrap()) as u64,
            (4, true) => u32::from_be_bytes(b[..4].try_into().unwrap()) as u64,
            (_, false) => u64::from_le_bytes(b),
            (_, true) => u64::from_be_bytes(b),
        })
    };
    let want = l.want as u64;
    if !l.zlib {
        let n = word(&mut r, "the size header")?;
        if n != want {
            return Err(InputError::format(
                path,
                format!("the DataArray's size header says {n} bytes, but the extent and type describe {want}"),
            ));
        }
        if avail < h as u64 + want {
            return Err(InputError::truncated(
                path,
                format!("truncated: the DataArray needs {want} bytes of data, the file holds at most {}", avail.saturating_sub(h as u64)),
            ));
        }
        let mut out = vec![0u8; l.want];
        read_full(path, &mut r, &mut out, "the DataArray's samples")?;
        return Ok(out);
    }
    // zlib: [blocks, block size, last block size, compressed sizes...]
    let blocks = word(&mut r, "the zlib block header")?;
    let size = word(&mut r, "the zlib block header")?;
    let last = word(&mut r, "the zlib block header")?;
    let last = if last == 0 { size } else { last };
    let total = blocks
        .checked_sub(1)
        .and_then(|b| b.checked_mul(size))
        .and_then(|t| t.checked_add(last));
    if blocks == 0 || last > size || total != Some(want) {
        return Err(InputError::format(
            path,
            format!("the zlib block header ({blocks} blocks of {size} bytes, the last {last}) does not describe the {want} bytes of the extent and type"),
        ));
    }
    if blocks.saturating_mul(h as u64) > avail {
        return Err(InputError::truncated(
            path,
            format!(
                "truncated: the zlib block header lists {blocks} blocks, more than the file holds"
            ),
        ));
    }
    let mut sizes = Vec::with_capacity(blocks as usize);
    for _ in 0..blocks {
        sizes.push(word(&mut r, "the zlib block header")?);
    }
    let compressed = sizes.iter().fold(0u64, |a, &s| a.saturating_add(s));
    let left = avail.saturating_sub((blocks + 3) * h as u64);
    if compressed > left {
        return Err(InputError::truncated(
            path,
            format!(
                "truncated: the zlib blocks take {compressed} bytes, the file holds at most {left}"
            ),
        ));
    }
    if want as u128 > compressed as u128 * 1032 + 1024 * blocks as u128 {
        return Err(InputError::format(
            path,
            format!("the zlib block header describes {want} bytes, more than {compressed} bytes of zlib data can inflate to"),
        ));
    }
    let mut out = Vec::with_capacity(l.want);
    let mut block = Vec::new();
    for (i, &c) in sizes.iter().enumerate() {
        let n = if i + 1 == sizes.len() { last } else { size } as usize;
        block.resize(c as usize, 0);
        read_full(path, &mut r, &mut block, "the zlib blocks")?;
        let at = out.len();
        let mut dec = flate2::read::ZlibDecoder::new(&block[..]);
        let got = (&mut dec)
            .take(n as u64)
            .read_to_end(&mut out)
            .map_err(|e| InputError::corrupt(path, format!("zlib data in block {i}"), e))?;
        if got < n {
            return Err(InputError::format(
                path,
                format!(
                    "zlib block {i} inflates to {} bytes, its header says {n}",
                    out.len() - at
                ),
            ));
        }
        if dec.read(&mut [0u8; 1]).map_or(true, |k| k > 0) {
            return Err(InputError::format(
                path,
                format!(
                    "zlib block {i} holds more than the {n} bytes its header says (or is corrupt)"
                ),
            ));
        }
    }
    Ok(out)
}

/// Base64 text to bytes, quad by quad: `=` may end any quad, so streams
/// written one after another (VTK encodes a zlib header apart from its
/// blocks) decode as one. Whitespace is skipped; `<` or the end of the input
/// ends the stream; anything else is an error.
struct Base64<R: Read> {
    inner: std::io::BufReader<R>,
    out: [u8; 3],
    have: usize,
    next: usize,
    done: bool,
}

impl<R: Read> Base64<R> {
    fn new(r: R) -> Self {
        Base64 {
            inner: std::io::BufReader::with_capacity(1 << 16, r),
            out: [0; 3],
            have: 0,
            next: 0,
            done: false,
        }
    }

    fn quad(&mut self) -> std::io::Result<()> {
        use std::io::BufRead;
        let mut q = [0u8; 4];
        let mut n = 0;
        while n < 4 {
            let buf = self.inner.fill_buf()?;
            if buf.is_empty() {
                if n == 0 {
                    self.done = true;
                    return Ok(());
                }
                return Err(std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    "base64 data end inside a group of 4",
                ));
            }
            let mut used = 0;
            for &c in buf {
                if n == 4 {
                    break;
                }
                used += 1;
                if c.is_ascii_whitespace() {
                    continue;
                }
                if c == b'<' && n == 0 {
                    used -= 1;
                    self.done = true;
                    break;
                }
                q[n] = c;
                n += 1;
            }
            self.inner.consume(used);
            if self.done {
                return Ok(());
            }
        }
        let val = |c: u8| -> Option<u32> {
            Some(match c {
                b'A'..=b'Z' => c - b'A',
                b'a'..=b'z' => c - b'a' + 26,
                b'0'..=b'9' => c - b'0' + 52,
                b'+' => 62,
                b'/' => 63,
                _ => return None,
            } as u32)
        };
        let pad = match (q[2], q[3]) {
            (b'=', b'=') => 2,
            (_, b'=') => 1,
            _ => 0,
        };
        let mut v = 0u32;
        for (i, &c) in q.iter().enumerate() {
            let d = if i >= 4 - pad { Some(0) } else { val(c) };
            let Some(d) = d else {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    format!("not base64: {:?}", String::from_utf8_lossy(&q)),
                ));
            };
            v = v << 6 | d;
        }
        self.out = [(v >> 16) as u8, (v >> 8) as u8, v as u8];
        self.have = 3 - pad;
        self.next = 0;
        Ok(())
    }
}

impl<R: Read> Read for Base64<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut n = 0;
        while n < buf.len() {
            if self.next == self.have {
                if self.done {
                    break;
                }
                self.quad()?;
                continue;
            }
            let k = (self.have - self.next).min(buf.len() - n);
            buf[n..n + k].copy_from_slice(&self.out[self.next..self.next + k]);
            self.next += k;
            n += k;
        }
        Ok(n)
    }
}

/// `count` ascii values from `len` bytes at `off`, as float32 (as the NRRD
/// reader stores ascii data); the file's type bounds the values. `exact`:
/// the text must hold no more values (an XML array's text).
fn ascii(
    path: &Path,
    src: &mut Source,
    off: u64,
    len: u64,
    count: usize,
    dtype: DType,
    exact: bool,
) -> Result<Vec<u8>, InputError> {
    use std::io::BufRead;
    let most = count as u64 * MAX_ASCII_PER_VALUE + 4096;
    if exact && len > most {
        return Err(InputError::format(
            path,
            format!("ascii data of {len} bytes is far longer than {count} values need"),
        ));
    }
    let mut r = std::io::BufReader::new(Read::take(src.reader(path, off)?, len.min(most)));
    let mut out: Vec<u8> = Vec::with_capacity((count * 4).min(len as usize / 2 * 4 + 4));
    let mut n = 0usize;
    let mut tok: Vec<u8> = Vec::new();
    let (lo, hi) = dtype.value_limits();
    let whole = !matches!(dtype, DType::F32 | DType::F64);
    let mut value = |tok: &[u8], out: &mut Vec<u8>| -> Result<bool, InputError> {
        if n == count {
            return if exact {
                Err(InputError::format(
                    path,
                    format!("ascii data hold more than the {count} values of the extent"),
                ))
            } else {
                Ok(false)
            };
        }
        let t = std::str::from_utf8(tok).unwrap_or("?");
        let v = t
            .parse::<f64>()
            .map_err(|_| InputError::format(path, format!("bad ascii value {t:?}")))?;
        if v.is_finite() && (v < lo || v > hi || (whole && v.fract() != 0.0)) {
            return Err(InputError::format(
                path,
                format!("ascii value {t:?} does not fit the type {}", dtype.short()),
            ));
        }
        out.extend_from_slice(&(v as f32).to_le_bytes());
        n += 1;
        Ok(true)
    };
    'read: loop {
        let buf = r.fill_buf().map_err(|e| InputError::io(path, e))?;
        if buf.is_empty() {
            break;
        }
        let k = buf.len();
        for &c in buf {
            if c.is_ascii_whitespace() {
                if !tok.is_empty() {
                    if !value(&tok, &mut out)? {
                        break 'read;
                    }
                    tok.clear();
                }
            } else {
                tok.push(c);
                if tok.len() > 64 {
                    return Err(InputError::format(
                        path,
                        format!("bad ascii value {:?}...", String::from_utf8_lossy(&tok)),
                    ));
                }
            }
        }
        r.consume(k);
    }
    if !tok.is_empty() {
        value(&tok, &mut out)?;
    }
    let n = out.len() / 4;
    if n < count {
        return Err(InputError::truncated(
            path,
            format!("ascii data end after {n} of {count} values"),
        ));
    }
    Ok(out)
}

// ---------------------------------------------------------------- legacy

fn legacy_type(s: &str) -> Result<DType, String> {
    Ok(match s.to_ascii_lowercase().as_str() {
        "char" | "signed_char" => DType::I8,
        "unsigned_char" => DType::U8,
        "short" => DType::I16,
        "unsigned_short" => DType::U16,
        "int" => DType::I32,
        "unsigned_int" => DType::U32,
        "float" => DType::F32,
        "double" => DType::F64,
        t => {
            return Err(format!(
                "SCALARS type {t:?} is not supported (char, unsigned_char, short, unsigned_short, int, unsigned_int, float, double)"
            ))
        }
    })
}

fn legacy(path: &Path, src: &mut Source) -> Result<PackedVolume, InputError> {
    let len = src.len();
    let head = src.read_at(path, 0, (len as usize).min(MAX_TAG))?;
    let mut pos = 0usize;
    // the next line; `pos` moves past its newline
    let line = |pos: &mut usize| -> Option<String> {
        if *pos >= head.len() {
            return None;
        }
        let end = head[*pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(head.len(), |e| *pos + e);
        let l = String::from_utf8_lossy(&head[*pos..end]).trim().to_string();
        *pos = (end + 1).min(head.len());
        Some(l)
    };
    let short = || InputError::truncated(path, "truncated: the legacy VTK header ends early");
    let magic = line(&mut pos).ok_or_else(short)?;
    if !magic.to_ascii_lowercase().starts_with("# vtk datafile") {
        return Err(InputError::not_format(
            path,
            "not a legacy VTK file (no '# vtk DataFile Version' line)",
        ));
    }
    let _title = line(&mut pos).ok_or_else(short)?;
    let fmt = line(&mut pos).ok_or_else(short)?.to_ascii_uppercase();
    let binary = match fmt.as_str() {
        "ASCII" => false,
        "BINARY" => true,
        f => {
            return Err(InputError::format(
                path,
                format!("legacy VTK format {f:?} must be ASCII or BINARY"),
            ))
        }
    };
    let mut dims: Option<Vec<usize>> = None;
    let mut spacing = vec![1.0; 3];
    let mut origin = vec![0.0; 3];
    let mut points: Option<u64> = None;
    let mut scalars: Option<(String, DType)> = None;
    let mut dataset = false;
    let mut color = false;
    let data_start = loop {
        let at_line = pos;
        let Some(l) = line(&mut pos) else {
            return Err(InputError::format(
                path,
                if head.len() < MAX_TAG {
                    "the legacy VTK header has no SCALARS of POINT_DATA".to_string()
                } else {
                    format!("no SCALARS within the header's first {MAX_TAG} bytes")
                },
            ));
        };
        let (key, rest) = l.split_once(char::is_whitespace).unwrap_or((&l, ""));
        let rest = rest.trim();
        let key = key.to_ascii_uppercase();
        if scalars.is_some() {
            // the data follow SCALARS, or its LOOKUP_TABLE line
            break if key == "LOOKUP_TABLE" { pos } else { at_line };
        }
        if l.is_empty() {
            continue;
        }
        if !dataset && key != "DATASET" {
            return Err(InputError::format(
                path,
                format!("expected DATASET, found {key:?}"),
            ));
        }
        match key.as_str() {
            "DATASET" => {
                let kind = rest.to_ascii_uppercase();
                if kind != "STRUCTURED_POINTS" {
                    return Err(InputError::unsupported(
                        path,
                        format!("DATASET {kind}: only STRUCTURED_POINTS (image) volumes are read"),
                    ));
                }
                dataset = true;
            }
            "DIMENSIONS" => {
                let d: Vec<usize> = numbers(path, "DIMENSIONS", rest, 3)?;
                dims = Some(d);
            }
            "SPACING" | "ASPECT_RATIO" => spacing = finite(path, &key, rest, 3)?,
            "ORIGIN" => origin = finite(path, "ORIGIN", rest, 3)?,
            "POINT_DATA" => {
                points = Some(rest.parse().map_err(|_| {
                    InputError::format(path, format!("POINT_DATA {rest:?} is not a whole number"))
                })?)
            }
            "SCALARS" if points.is_some() => {
                let f: Vec<&str> = rest.split_ascii_whitespace().collect();
                if f.len() < 2 || f.len() > 3 {
                    return Err(InputError::format(
                        path,
                        format!("SCALARS {rest:?} must be 'name type [components]'"),
                    ));
                }
                if f.len() == 3 && f[2] != "1" {
                    return Err(InputError::unsupported(
                        path,
                        format!("SCALARS {} has {} components: only scalar (one-component) volumes are read", f[0], f[2]),
                    ));
                }
                let t = legacy_type(f[1]).map_err(|m| InputError::unsupported(path, m))?;
                scalars = Some((f[0].to_string(), t));
            }
            "COLOR_SCALARS" if points.is_some() => {
                // VTK's writer stores unsigned char scalars so: bytes in
                // binary files, value / 255 in ascii ones; no lookup table
                let f: Vec<&str> = rest.split_ascii_whitespace().collect();
                if f.len() != 2 || f[1] != "1" {
                    return Err(InputError::unsupported(
                        path,
                        format!(
                            "COLOR_SCALARS {rest:?}: only one value per point (greyscale) is read"
                        ),
                    ));
                }
                scalars = Some((f[0].to_string(), DType::U8));
                color = true;
                break pos;
            }
            "FIELD"
            | "CELL_DATA"
            | "VECTORS"
            | "NORMALS"
            | "TENSORS"
            | "COLOR_SCALARS"
            | "TEXTURE_COORDINATES"
            | "SCALARS" => {
                return Err(InputError::format(
                    path,
                    format!(
                    "{key} before the point SCALARS: only a volume's POINT_DATA SCALARS are read"
                ),
                ))
            }
            k => {
                return Err(InputError::format(
                    path,
                    format!("unknown legacy VTK keyword {k:?}"),
                ))
            }
        }
    } as u64;
    drop(head);
    let d =
        dims.ok_or_else(|| InputError::format(path, "the legacy VTK header lacks DIMENSIONS"))?;
    let dims = [d[0], d[1], d[2]];
    let (_, dtype) = scalars.unwrap();
    // binary samples: dims beyond the file are a truncation, told as one
    // before the memory check (a 1 KB file claiming 4000^3 voxels)
    let stored = binary.then_some(len - data_start);
    let count = check_dims_stored(path, dims, dtype.size(), stored)?;
    if points != Some(count as u64) {
        return Err(InputError::format(
            path,
            format!(
                "POINT_DATA {} is not the {count} points of DIMENSIONS {}x{}x{}",
                points.unwrap_or(0),
                dims[0],
                dims[1],
                dims[2]
            ),
        ));
    }
    let want = count * dtype.size();
    let left = len - data_start;
    let (bytes, stored, big) = if binary {
        if left < want as u64 {
            return Err(InputError::truncated(
                path,
                format!(
                    "truncated: the header describes {want} bytes of data, the file holds {left}"
                ),
            ));
        }
        (
            src.read_at(path, data_start, want)?.into_owned(),
            dtype,
            true,
        )
    } else if color {
        let text = ascii(path, src, data_start, left, count, DType::F32, false)?;
        let mut out = Vec::with_capacity(count);
        for c in text.chunks_exact(4) {
            let v = f32::from_le_bytes(c.try_into().unwrap());
            if !(0.0..=1.0).contains(&v) {
                return Err(InputError::format(
                    path,
                    format!("COLOR_SCALARS value {v} is outside 0..1"),
                ));
            }
            out.push((v * 255.0).round() as u8);
        }
        (out, DType::U8, false)
    } else {
        (
            ascii(path, src, data_start, left, count, dtype, false)?,
            DType::F32,
            false,
        )
    };
    let vol = PackedVolume {
        dims,
        spacing: [1.0; 3],
        origin: [origin[0], origin[1], origin[2]],
        dtype,
        stored,
        big_endian: big,
        scale: None,
        bytes,
    };
    crate::finish_volume(path, path, vol, [spacing[0], spacing[1], spacing[2]])
}
