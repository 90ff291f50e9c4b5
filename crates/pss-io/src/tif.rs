//! TIFF stacks (the `tiff` crate): one multi-page `.tif`/`.tiff` file, each
//! page a z slice, or a folder of `.tif` slices in natural name order
//! (`s2.tif` before `s10.tif`), each file's pages in turn.
//!
//! Read: greyscale pages, one sample per pixel, of 8, 16 or 32 bits
//! (unsigned or signed) or 32/64-bit floats; uncompressed, LZW, Deflate or
//! PackBits. Every page must have the first one's size and type. Spacing:
//! from ImageJ's metadata when the `ImageDescription` starts `ImageJ=`
//! (`spacing=` for z, `XResolution`/`YResolution` as pixels per unit for x
//! and y, the unit not converted), else 1 on every axis; the origin is 0.
//! Refused: RGB, palette and multi-channel pages, ImageJ hyperstacks with
//! several channels or frames, pages of differing size or type.
//!
//! Bounds: every page's strips or tiles must lie inside the file and hold
//! enough bytes for the page (for compressed pages: at the compression's
//! largest ratio); the pages' total is checked against the free memory
//! before the volume is allocated, then each page is decoded into it.

use crate::{check_dims, check_geometry, check_samples, InputError, InputErrorKind, Source};
use ::tiff::decoder::{Decoder, Limits};
use ::tiff::tags::Tag;
use ::tiff::ColorType;
use pss_core::{DType, PackedVolume, Volume};
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};

/// Reads a multi-page TIFF, or a folder of TIFF slices.
pub fn read(path: &Path) -> Result<Volume, InputError> {
    Ok(read_packed(path)?.decode())
}

/// [`read`], the samples left as stored.
pub fn read_packed(path: &Path) -> Result<PackedVolume, InputError> {
    if path.is_dir() {
        return read_folder(path);
    }
    let mut src = Source::open(path)?;
    let len = src.len();
    let info = with_reader(path, &mut src, |r| scan(path, r, len))?;
    let mut bytes = alloc(path, &info, info.pages)?;
    with_reader(path, &mut src, |r| decode(path, r, &info, &mut bytes))?;
    finish(path, &info, info.pages, bytes)
}

/// [`read`] from bytes in memory; `path` names them in messages.
pub fn read_bytes(path: &Path, bytes: &[u8]) -> Result<Volume, InputError> {
    let len = bytes.len() as u64;
    let info = scan(path, std::io::Cursor::new(bytes), len)?;
    let mut out = alloc(path, &info, info.pages)?;
    decode(path, std::io::Cursor::new(bytes), &info, &mut out)?;
    Ok(finish(path, &info, info.pages, out)?.decode())
}

/// The `.tif`/`.tiff` files of a folder, in natural name order.
pub fn slices(dir: &Path) -> Result<Vec<PathBuf>, InputError> {
    let rd = std::fs::read_dir(dir).map_err(|e| InputError::io(dir, e))?;
    let mut files = Vec::new();
    for e in rd {
        let e = e.map_err(|e| InputError::io(dir, e))?;
        let name = e.file_name().to_string_lossy().to_lowercase();
        if !name.starts_with('.') && (name.ends_with(".tif") || name.ends_with(".tiff")) {
            files.push(e.path());
        }
    }
    files.sort_by(|a, b| {
        natural(
            &a.file_name().unwrap().to_string_lossy(),
            &b.file_name().unwrap().to_string_lossy(),
        )
    });
    Ok(files)
}

/// Compares names with runs of digits as numbers (`s2` < `s10`).
fn natural(a: &str, b: &str) -> std::cmp::Ordering {
    fn runs(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let mut start = 0;
        let b = s.as_bytes();
        for i in 1..=b.len() {
            if i == b.len() || b[i].is_ascii_digit() != b[start].is_ascii_digit() {
                out.push((b[start].is_ascii_digit(), &s[start..i]));
                start = i;
            }
        }
        out
    }
    let (ra, rb) = (runs(a), runs(b));
    for (x, y) in ra.iter().zip(&rb) {
        let o = match (x, y) {
            ((true, p), (true, q)) => {
                let (p, q) = (p.trim_start_matches('0'), q.trim_start_matches('0'));
                p.len().cmp(&q.len()).then(p.cmp(q))
            }
            ((_, p), (_, q)) => p.cmp(q),
        };
        if o.is_ne() {
            return o;
        }
    }
    ra.len().cmp(&rb.len()).then(a.cmp(b))
}

fn read_folder(dir: &Path) -> Result<PackedVolume, InputError> {
    let files = slices(dir)?;
    if files.is_empty() {
        return Err(InputError::not_format(
            dir,
            "is a directory (folder) without .tif or .tiff files (a folder is read as a stack of TIFF slices)",
        ));
    }
    let mut first: Option<Info> = None;
    let mut counts = Vec::with_capacity(files.len());
    for f in &files {
        let mut src = Source::open(f)?;
        let len = src.len();
        let info = with_reader(f, &mut src, |r| scan(f, r, len))?;
        if let Some(i0) = &first {
            if (info.w, info.h, info.dtype) != (i0.w, i0.h, i0.dtype) {
                return Err(InputError::format(
                    f,
                    format!(
                        "its pages are {}x{} {}, those of {} are {}x{} {}: the slices of a folder must agree",
                        info.w,
                        info.h,
                        info.dtype.short(),
                        files[0].display(),
                        i0.w,
                        i0.h,
                        i0.dtype.short()
                    ),
                ));
            }
        }
        counts.push(info.pages);
        first.get_or_insert(info);
    }
    let info = first.unwrap();
    let pages = counts.iter().sum();
    let mut bytes = alloc(dir, &info, pages)?;
    let page = info.page_bytes();
    let mut at = 0;
    for (f, &n) in files.iter().zip(&counts) {
        let mut src = Source::open(f)?;
        let part = Info {
            pages: n,
            ..info.clone()
        };
        with_reader(f, &mut src, |r| {
            decode(f, r, &part, &mut bytes[at * page..(at + n) * page])
        })?;
        at += n;
    }
    finish(dir, &info, pages, bytes)
}

/// Calls `f` with the source as `Read + Seek` from its start.
fn with_reader<T>(
    path: &Path,
    src: &mut Source,
    f: impl FnOnce(&mut dyn ReadSeek) -> Result<T, InputError>,
) -> Result<T, InputError> {
    match src {
        Source::Bytes(b) => f(&mut std::io::Cursor::new(*b)),
        Source::File(file, _) => {
            let mut r = std::io::BufReader::new(&*file);
            r.rewind().map_err(|e| InputError::io(path, e))?;
            f(&mut r)
        }
    }
}

trait ReadSeek: Read + Seek {}
impl<T: Read + Seek> ReadSeek for T {}

/// What the pages are.
#[derive(Clone, Debug)]
struct Info {
    w: usize,
    h: usize,
    dtype: DType,
    pages: usize,
    spacing: [f64; 3],
    /// ImageJ's `images=`.
    images: Option<usize>,
}

impl Info {
    fn page_bytes(&self) -> usize {
        self.w * self.h * self.dtype.size()
    }
}

fn err(path: &Path, e: ::tiff::TiffError) -> InputError {
    match e {
        ::tiff::TiffError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            InputError::truncated(
                path,
                "truncated: the file ends inside a TIFF directory or page",
            )
        }
        ::tiff::TiffError::IoError(io) => InputError::io(path, io),
        e => InputError::decode(path, "not a readable TIFF", e),
    }
}

fn limits(page_bytes: usize) -> Limits {
    let mut l = Limits::default();
    l.decoding_buffer_size = l.decoding_buffer_size.max(page_bytes);
    l.intermediate_buffer_size = l.intermediate_buffer_size.max(page_bytes);
    l
}

/// Walks the chain of directories (IFDs) before the `tiff` crate does:
/// every directory and every tag's values must lie inside the file, so that
/// no count in a tag makes the crate allocate more than the file could hold.
fn precheck<R: Read + Seek>(path: &Path, r: &mut R, len: u64) -> Result<(), InputError> {
    let io = |e: std::io::Error| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            InputError::truncated(path, "truncated: the file ends inside a TIFF directory")
        } else {
            InputError::io(path, e)
        }
    };
    let at = |r: &mut R, off: u64, n: usize| -> Result<Vec<u8>, InputError> {
        if off.checked_add(n as u64).is_none_or(|e| e > len) {
            return Err(InputError::truncated(
                path,
                format!("truncated: a TIFF directory at offset {off} lies past the end of the file's {len} bytes"),
            ));
        }
        let mut b = vec![0u8; n];
        r.seek(std::io::SeekFrom::Start(off)).map_err(io)?;
        r.read_exact(&mut b).map_err(io)?;
        Ok(b)
    };
    let head = at(r, 0, 8.min(len as usize))?;
    let big = match head.get(..2) {
        Some(b"II") => false,
        Some(b"MM") => true,
        _ => {
            return Err(InputError::not_format(
                path,
                "not a TIFF file (no II or MM byte order mark)",
            ))
        }
    };
    let u = |b: &[u8]| -> u64 {
        let mut w = [0u8; 8];
        if big {
            w[8 - b.len()..].copy_from_slice(b);
            u64::from_be_bytes(w)
        } else {
            w[..b.len()].copy_from_slice(b);
            u64::from_le_bytes(w)
        }
    };
    if head.len() < 8 {
        return Err(InputError::truncated(
            path,
            "truncated: shorter than a TIFF header",
        ));
    }
    let bigtiff = match u(&head[2..4]) {
        42 => false,
        43 => true,
        m => {
            return Err(InputError::not_format(
                path,
                format!("not a TIFF file (version {m}, not 42 or 43)"),
            ))
        }
    };
    let (word, entry) = if bigtiff { (8usize, 20usize) } else { (4, 12) };
    let mut next = if bigtiff {
        u(&at(r, 8, 8)?)
    } else {
        u(&head[4..8])
    };
    let mut seen = std::collections::HashSet::new();
    while next != 0 {
        if !seen.insert(next) {
            return Err(InputError::format(
                path,
                "the TIFF's directories form a loop",
            ));
        }
        let cw = if bigtiff { 8 } else { 2 };
        let n = u(&at(r, next, cw)?);
        let size = n
            .checked_mul(entry as u64)
            .filter(|&s| s <= len)
            .ok_or_else(|| {
                InputError::truncated(
                    path,
                    format!("truncated: a TIFF directory of {n} entries, more than the file holds"),
                )
            })?;
        let d = at(r, next + cw as u64, size as usize + word)?;
        for e in d[..size as usize].chunks_exact(entry) {
            let ty = u(&e[2..4]);
            let count = u(&e[4..4 + word]);
            let unit: u64 = match ty {
                1 | 2 | 6 | 7 => 1,
                3 | 8 => 2,
                4 | 9 | 11 | 13 => 4,
                5 | 10 | 12 | 16 | 17 | 18 => 8,
                _ => 1,
            };
            let bytes = count.saturating_mul(unit);
            if bytes > word as u64 {
                let off = u(&e[4 + word..4 + 2 * word]);
                if off.checked_add(bytes).is_none_or(|end| end > len) {
                    return Err(InputError::truncated(
                        path,
                        format!("truncated: TIFF tag {} has {count} values at offset {off}, past the end of the file's {len} bytes", u(&e[..2])),
                    ));
                }
            }
        }
        next = u(&d[size as usize..]);
    }
    Ok(())
}

/// The pages' size, type and spacing, every page checked.
fn scan<R: Read + Seek>(path: &Path, mut r: R, len: u64) -> Result<Info, InputError> {
    precheck(path, &mut r, len)?;
    r.rewind().map_err(|e| InputError::io(path, e))?;
    let mut dec = Decoder::new(r).map_err(|e| err(path, e))?;
    let mut info: Option<Info> = None;
    let mut pages = 0usize;
    loop {
        let (w, h) = dec.dimensions().map_err(|e| err(path, e))?;
        let (w, h) = (w as usize, h as usize);
        let page = pages;
        let ct = dec.colortype().map_err(|e| err(path, e))?;
        let bits = match ct {
            ColorType::Gray(b) => b,
            other => {
                let what = match other {
                    ColorType::RGB(_) => "RGB".to_string(),
                    ColorType::RGBA(_) => "RGBA".to_string(),
                    ColorType::Palette(_) => "palette (indexed colour)".to_string(),
                    ColorType::GrayA(_) => "grey with alpha".to_string(),
                    ColorType::CMYK(_) | ColorType::CMYKA(_) => "CMYK".to_string(),
                    ColorType::YCbCr(_) => "YCbCr".to_string(),
                    ColorType::Multiband { num_samples, .. } => {
                        format!("{num_samples} samples per pixel")
                    }
                    _ => format!("{other:?}"),
                };
                return Err(InputError::unsupported(
                    path,
                    format!("page {page} is {what}: only greyscale (one sample per pixel) stacks are read"),
                ));
            }
        };
        let format = dec
            .find_tag_unsigned_vec::<u16>(Tag::SampleFormat)
            .map_err(|e| err(path, e))?
            .and_then(|v| v.first().copied())
            .unwrap_or(1);
        let dtype = match (format, bits) {
            (1, 8) => DType::U8,
            (1, 16) => DType::U16,
            (1, 32) => DType::U32,
            (2, 8) => DType::I8,
            (2, 16) => DType::I16,
            (2, 32) => DType::I32,
            (3, 32) => DType::F32,
            (3, 64) => DType::F64,
            _ => {
                let kind = match format {
                    1 => "unsigned",
                    2 => "signed",
                    3 => "float",
                    _ => "untyped",
                };
                return Err(InputError::unsupported(
                    path,
                    format!("page {page} has {bits}-bit {kind} samples (SampleFormat {format}): pss reads 8-, 16- and 32-bit integers and 32- and 64-bit floats"),
                ));
            }
        };
        let compression = dec
            .find_tag_unsigned::<u16>(Tag::Compression)
            .map_err(|e| err(path, e))?
            .unwrap_or(1);
        // the largest inflation of each compression (LZW: a 9-bit code for
        // 4096 bytes)
        let ratio: u128 = match compression {
            1 => 1,
            5 => 3641,
            8 | 32946 => 1032,
            32773 => 64,
            c => {
                return Err(InputError::unsupported(
                    path,
                    format!(
                    "page {page}: compression {c} is not supported (none, LZW, Deflate, PackBits)"
                ),
                ))
            }
        };
        let tiled = dec
            .find_tag(Tag::TileOffsets)
            .map_err(|e| err(path, e))?
            .is_some();
        let (otag, ctag) = if tiled {
            (Tag::TileOffsets, Tag::TileByteCounts)
        } else {
            (Tag::StripOffsets, Tag::StripByteCounts)
        };
        let offsets = dec
            .find_tag_unsigned_vec::<u64>(otag)
            .map_err(|e| err(path, e))?
            .unwrap_or_default();
        let counts = dec
            .find_tag_unsigned_vec::<u64>(ctag)
            .map_err(|e| err(path, e))?
            .unwrap_or_default();
        if offsets.is_empty() || offsets.len() != counts.len() {
            return Err(InputError::format(
                path,
                format!(
                    "page {page}: {} strip or tile offsets for {} byte counts",
                    offsets.len(),
                    counts.len()
                ),
            ));
        }
        let mut stored = 0u128;
        for (&o, &c) in offsets.iter().zip(&counts) {
            if o as u128 + c as u128 > len as u128 {
                return Err(InputError::truncated(
                    path,
                    format!("truncated: page {page} has {c} bytes at offset {o}, past the end of the file's {len}"),
                ));
            }
            stored += c as u128;
        }
        let need = w as u128 * h as u128 * dtype.size() as u128;
        if need == 0 {
            return Err(InputError::format(
                path,
                format!("page {page} is {w}x{h}: empty"),
            ));
        }
        let can = if ratio == 1 {
            stored
        } else {
            stored * ratio + 4096 * offsets.len() as u128
        };
        // tiles may overhang the page: only too few bytes are refused
        if can < need {
            return Err(InputError::format(
                path,
                format!(
                    "page {page} is {w}x{h} {} ({need} bytes) but its strips hold {stored} bytes{}",
                    dtype.short(),
                    if ratio == 1 {
                        ""
                    } else {
                        " of compressed data"
                    }
                ),
            ));
        }
        match &info {
            None => {
                let (spacing, images) = imagej(path, &mut dec)?;
                info = Some(Info {
                    w,
                    h,
                    dtype,
                    pages: 0,
                    spacing,
                    images,
                });
            }
            Some(i0) if (w, h, dtype) != (i0.w, i0.h, i0.dtype) => {
                return Err(InputError::format(
                    path,
                    format!(
                        "page {page} is {w}x{h} {}, page 0 is {}x{} {}: every page of a stack must have the same size and type",
                        dtype.short(),
                        i0.w,
                        i0.h,
                        i0.dtype.short()
                    ),
                ))
            }
            _ => {}
        }
        pages += 1;
        if !dec.more_images() {
            break;
        }
        dec.next_image().map_err(|e| err(path, e))?;
    }
    let mut info = info.unwrap();
    info.pages = pages;
    if let Some(n) = info.images {
        if n != pages {
            return Err(InputError::unsupported(
                path,
                format!("ImageJ's metadata say images={n} but the file has {pages} pages (ImageJ's contiguous files over 4 GiB are not read)"),
            ));
        }
    }
    Ok(info)
}

/// Spacing from ImageJ's `ImageDescription` (of the first page), else 1;
/// refuses hyperstacks with channels or frames.
fn imagej<R: Read + Seek>(
    path: &Path,
    dec: &mut Decoder<R>,
) -> Result<([f64; 3], Option<usize>), InputError> {
    let desc = match dec.find_tag(Tag::ImageDescription) {
        Ok(Some(::tiff::decoder::ifd::Value::Ascii(s))) => s,
        _ => return Ok(([1.0; 3], None)),
    };
    if !desc.starts_with("ImageJ=") {
        return Ok(([1.0; 3], None));
    }
    let get = |k: &str| {
        desc.lines()
            .filter_map(|l| l.split_once('='))
            .find(|(a, _)| a.trim() == k)
            .map(|(_, v)| v.trim())
    };
    for key in ["channels", "frames"] {
        if let Some(n) = get(key) {
            if n != "1" {
                return Err(InputError::unsupported(
                    path,
                    format!("an ImageJ hyperstack with {key}={n}: only one channel of one z stack is read"),
                ));
            }
        }
    }
    let mut res = |tag: Tag| -> Result<f64, InputError> {
        let v = dec.find_tag(tag).map_err(|e| err(path, e))?;
        Ok(match v {
            Some(::tiff::decoder::ifd::Value::Rational(n, d)) if n > 0 && d > 0 => {
                d as f64 / n as f64
            }
            _ => 1.0,
        })
    };
    let sx = res(Tag::XResolution)?;
    let sy = res(Tag::YResolution)?;
    let sz = match get("spacing") {
        Some(v) => v.parse::<f64>().map_err(|_| {
            InputError::format(path, format!("ImageJ spacing={v:?} is not a number"))
        })?,
        None => 1.0,
    };
    let images = get("images").and_then(|v| v.parse().ok());
    Ok(([sx, sy, sz], images))
}

/// The volume's bytes, after the memory check.
fn alloc(path: &Path, info: &Info, pages: usize) -> Result<Vec<u8>, InputError> {
    let count = check_dims(path, [info.w, info.h, pages], info.dtype.size())?;
    Ok(vec![0u8; count * info.dtype.size()])
}

/// Decodes `info.pages` pages into `out`, page by page.
fn decode<R: Read + Seek>(
    path: &Path,
    r: R,
    info: &Info,
    out: &mut [u8],
) -> Result<(), InputError> {
    let page = info.page_bytes();
    let mut dec = Decoder::new(r)
        .map_err(|e| err(path, e))?
        .with_limits(limits(page));
    for k in 0..info.pages {
        if k > 0 {
            dec.next_image().map_err(|e| err(path, e))?;
        }
        dec.read_image_bytes(&mut out[k * page..(k + 1) * page])
            .map_err(|e| {
                let e = err(path, e);
                InputError::new(
                    path,
                    InputErrorKind::Page {
                        page: k,
                        inner: Box::new(e.kind),
                    },
                )
            })?;
    }
    Ok(())
}

fn finish(
    path: &Path,
    info: &Info,
    pages: usize,
    bytes: Vec<u8>,
) -> Result<PackedVolume, InputError> {
    let vol = PackedVolume {
        dims: [info.w, info.h, pages],
        spacing: info.spacing,
        origin: [0.0; 3],
        dtype: info.dtype,
        stored: info.dtype,
        big_endian: cfg!(target_endian = "big"),
        scale: None,
        bytes,
    };
    check_samples(path, &vol)?;
    check_geometry(path, &vol)?;
    Ok(vol)
}
