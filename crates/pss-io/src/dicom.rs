//! DICOM (the dicom-rs crates `dicom-object`, `dicom-pixeldata`): a folder
//! of slice files (one file a slice, named anything: DICOM files are told by
//! their 128-byte preamble and `DICM` magic, not by an extension) or one
//! multi-frame file.
//!
//! Read: one series (files grouped by SeriesInstanceUID; a folder of several
//! is refused, listing them, unless [`read_series`] is given one's UID).
//! Slices are ordered by ImagePositionPatient projected on the slice normal
//! (the cross product of ImageOrientationPatient's row and column
//! directions), never by file name or InstanceNumber. Spacing: PixelSpacing
//! (row spacing, i.e. along y, then column spacing, along x) and the mean
//! distance between consecutive slice positions; the origin is the first
//! slice's position; axis-aligned orientations only (reversed axes are
//! flipped to a positive spacing, as for the other readers).
//! RescaleSlope/RescaleIntercept are carried as [`PackedVolume::scale`]
//! (CT reads in Hounsfield units), the samples kept as stored. Pixels:
//! MONOCHROME1/MONOCHROME2 (read as stored: MONOCHROME1's inversion is a
//! display matter), one sample per pixel, BitsAllocated 8, 16 or 32,
//! signed per PixelRepresentation (bits above BitsStored masked or
//! sign-extended). Transfer syntaxes: implicit and explicit VR little
//! endian, deflated explicit little endian, RLE lossless, JPEG baseline,
//! extended and lossless, JPEG 2000 (lossless and lossy, and HTJ2K) and
//! JPEG XL (all pure-Rust decoders: `jpeg-decoder`, `openjp2`,
//! `jxl-oxide`); JPEG-LS, video and big endian are refused naming the
//! syntax. Multi-frame files
//! (NumberOfFrames) need per-frame positions
//! (PerFrameFunctionalGroupsSequence / PlanePositionSequence); orientation,
//! spacing and rescaling come from the top level or the shared (else the
//! first per-frame) functional groups.
//!
//! In a folder, files without the DICOM magic are ignored (so are hidden
//! files, subfolders, and DICOM files without an image, e.g. DICOMDIR); a
//! folder with no DICOM image is refused. A file refused (colour, an
//! unsupported type, a broken header) refuses its own series, not another
//! one read from the same folder.
//!
//! Refused, one line each: several series, uneven slice gaps (beyond 1% of
//! the median gap, naming it), duplicate positions, slices shifted off the
//! normal (gantry tilt), oblique orientations, slices that disagree in
//! size, type, orientation, spacing or rescaling, pixel data shorter than
//! Rows x Columns x BitsAllocated x frames (checked against the file's size
//! before the file is parsed whole), an element whose declared length runs
//! past the end of the file (the element headers are walked first with the
//! crate's token reader: the crate would allocate and zero the declared
//! length before reading), and a volume beyond the free memory (checked
//! before it is allocated).

use crate::{axis_aligned, check_dims, InputError};
use dicom_dictionary_std::tags;
use dicom_object::mem::InMemElement;
use dicom_object::{InMemDicomObject, OpenFileOptions};
use dicom_pixeldata::PixelDecoder;
use pss_core::{DType, PackedVolume, Volume};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

type Tag = dicom_object::Tag;

/// Transfer syntaxes read: (UID, name).
const ACCEPTED: [(&str, &str); 16] = [
    ("1.2.840.10008.1.2", "Implicit VR Little Endian"),
    ("1.2.840.10008.1.2.1", "Explicit VR Little Endian"),
    (
        "1.2.840.10008.1.2.1.99",
        "Deflated Explicit VR Little Endian",
    ),
    ("1.2.840.10008.1.2.5", "RLE Lossless"),
    ("1.2.840.10008.1.2.4.50", "JPEG Baseline"),
    ("1.2.840.10008.1.2.4.51", "JPEG Extended"),
    ("1.2.840.10008.1.2.4.57", "JPEG Lossless"),
    ("1.2.840.10008.1.2.4.70", "JPEG Lossless SV1"),
    ("1.2.840.10008.1.2.4.90", "JPEG 2000 Lossless"),
    ("1.2.840.10008.1.2.4.91", "JPEG 2000"),
    ("1.2.840.10008.1.2.4.201", "HTJ2K Lossless"),
    ("1.2.840.10008.1.2.4.202", "HTJ2K Lossless RPCL"),
    ("1.2.840.10008.1.2.4.203", "HTJ2K"),
    ("1.2.840.10008.1.2.4.110", "JPEG XL Lossless"),
    ("1.2.840.10008.1.2.4.111", "JPEG XL JPEG Recompression"),
    ("1.2.840.10008.1.2.4.112", "JPEG XL"),
];

/// Whether `path` is a regular file with the DICOM preamble and magic
/// (`DICM` at byte 128).
pub fn is_dicom(path: &Path) -> bool {
    use std::io::Read;
    if !std::fs::metadata(path).is_ok_and(|m| m.is_file()) {
        return false;
    }
    let mut head = [0u8; 132];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok()
        && &head[128..] == b"DICM"
}

/// Whether a folder holds at least one DICOM file (see [`is_dicom`]).
pub fn folder_has_dicom(dir: &Path) -> bool {
    candidates(dir).is_ok_and(|f| f.iter().any(|p| is_dicom(p)))
}

/// Reads a DICOM series (a folder) or a multi-frame DICOM file.
pub fn read(path: &Path) -> Result<Volume, InputError> {
    Ok(read_packed(path)?.decode())
}

/// [`read`], the samples left as stored.
pub fn read_packed(path: &Path) -> Result<PackedVolume, InputError> {
    read_series(path, None)
}

/// [`read_packed`] of the series `series` (a SeriesInstanceUID) when given;
/// without it, a folder must hold one series.
pub fn read_series(path: &Path, series: Option<&str>) -> Result<PackedVolume, InputError> {
    let files = if path.is_dir() {
        candidates(path)?
            .into_iter()
            .filter(|p| is_dicom(p))
            .collect()
    } else {
        // opened as the other readers do: regular files only
        drop(crate::Source::open(path)?);
        if !is_dicom(path) {
            return Err(InputError::not_format(
                path,
                "not a DICOM file (no DICM magic after the 128-byte preamble)",
            ));
        }
        vec![path.to_path_buf()]
    };
    // a file refused is held against its own series only (a colour
    // screenshot beside a CT series does not stop the CT from being read)
    let mut heads = Vec::new();
    let mut bad: Vec<(String, InputError)> = Vec::new();
    for f in &files {
        match header(f) {
            Ok(Some(h)) => heads.push(h),
            Ok(None) => {}
            Err(e) => bad.push((series_of(f).unwrap_or_default(), e)),
        }
    }
    if heads.is_empty() {
        if let Some((_, e)) = bad.into_iter().next() {
            return Err(e);
        }
        return Err(InputError::not_format(
            path,
            "is a directory (folder) without DICOM images (a folder is read as a DICOM series, or as TIFF slices)",
        ));
    }
    let mut groups: BTreeMap<String, Vec<Head>> = BTreeMap::new();
    for h in heads {
        groups.entry(h.series.clone()).or_default().push(h);
    }
    let list = |groups: &BTreeMap<String, Vec<Head>>| {
        groups
            .iter()
            .map(|(uid, hs)| {
                format!(
                    "{uid} {:?} ({} slices)",
                    hs[0].description,
                    hs.iter().map(|h| h.positions.len()).sum::<usize>()
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let heads = match series {
        Some(uid) => match groups.remove(uid) {
            Some(hs) => hs,
            None => {
                if let Some((_, e)) = bad.into_iter().find(|(s, _)| s == uid) {
                    return Err(e);
                }
                return Err(InputError::format(
                    path,
                    format!("no series {uid}; it holds {}", list(&groups)),
                ));
            }
        },
        None if groups.len() > 1 => {
            return Err(InputError::format(
                path,
                format!(
                    "holds {} DICOM series; choose one by its SeriesInstanceUID: {}",
                    groups.len(),
                    list(&groups)
                ),
            ))
        }
        None => groups.into_values().next().unwrap(),
    };
    if let Some((_, e)) = bad
        .into_iter()
        .find(|(uid, _)| uid.is_empty() || *uid == heads[0].series)
    {
        return Err(e);
    }
    assemble(path, heads)
}

/// The regular, non-hidden files of a folder, sorted (for stable messages).
fn candidates(dir: &Path) -> Result<Vec<PathBuf>, InputError> {
    let rd = std::fs::read_dir(dir).map_err(|e| InputError::io(dir, e))?;
    let mut files = Vec::new();
    for e in rd {
        let e = e.map_err(|e| InputError::io(dir, e))?;
        let hidden = e.file_name().to_string_lossy().starts_with('.');
        if !hidden && e.file_type().is_ok_and(|t| t.is_file()) {
            files.push(e.path());
        }
    }
    files.sort();
    Ok(files)
}

/// The SeriesInstanceUID of a file whose header was refused, if it can be
/// read at all.
fn series_of(f: &Path) -> Option<String> {
    let len = std::fs::metadata(f).ok()?.len();
    lengths(f, len).ok()?;
    let obj = OpenFileOptions::new()
        .read_until(tags::PIXEL_DATA)
        .open_file(f)
        .ok()?;
    text(&obj, tags::SERIES_INSTANCE_UID)
}

/// What a file's header says (everything before the pixel data).
struct Head {
    file: PathBuf,
    len: u64,
    series: String,
    description: String,
    ts: String,
    rows: usize,
    cols: usize,
    bits: u16,
    stored_bits: u16,
    signed: bool,
    /// Row direction (along x, the column index), then column direction.
    iop: [f64; 6],
    /// PixelSpacing: between rows (y), between columns (x).
    pixel_spacing: [f64; 2],
    rescale: (f64, f64),
    /// One position per frame.
    positions: Vec<[f64; 3]>,
}

impl Head {
    fn dtype(&self) -> DType {
        match (self.bits, self.signed) {
            (8, false) => DType::U8,
            (8, true) => DType::I8,
            (16, false) => DType::U16,
            (16, true) => DType::I16,
            (_, false) => DType::U32,
            (_, true) => DType::I32,
        }
    }

    fn frame_bytes(&self) -> u128 {
        self.rows as u128 * self.cols as u128 * (self.bits as u128 / 8)
    }
}

fn elem(obj: &InMemDicomObject, tag: Tag) -> Option<&InMemElement> {
    obj.element_opt(tag).ok().flatten()
}

/// `tag` in the first item of the sequence `seq` of `obj`.
fn in_seq(obj: &InMemDicomObject, seq: Tag, tag: Tag) -> Option<&InMemElement> {
    elem(obj, seq)?
        .items()?
        .first()
        .and_then(|item| elem(item, tag))
}

fn text(obj: &InMemDicomObject, tag: Tag) -> Option<String> {
    let s = elem(obj, tag)?.to_str().ok()?;
    Some(
        s.trim_matches(|c: char| c.is_whitespace() || c == '\0')
            .to_string(),
    )
}

fn numbers(path: &Path, e: &InMemElement, name: &str, n: usize) -> Result<Vec<f64>, InputError> {
    let v = e
        .to_multi_float64()
        .map_err(|err| InputError::decode(path, format!("{name} is not {n} numbers"), err))?;
    if v.len() != n || v.iter().any(|x| !x.is_finite()) {
        return Err(InputError::format(
            path,
            format!("{name} {v:?} must be {n} finite numbers"),
        ));
    }
    Ok(v)
}

fn uint(
    path: &Path,
    obj: &InMemDicomObject,
    tag: Tag,
    name: &str,
) -> Result<Option<u32>, InputError> {
    match elem(obj, tag) {
        None => Ok(None),
        Some(e) => e
            .to_int::<u32>()
            .map(Some)
            .map_err(|err| InputError::decode(path, format!("{name} is not a whole number"), err)),
    }
}

/// Reads the header of `f`; `None` for a DICOM file without an image.
fn header(f: &Path) -> Result<Option<Head>, InputError> {
    let len = std::fs::metadata(f)
        .map_err(|e| InputError::io(f, e))?
        .len();
    lengths(f, len)?;
    let obj = OpenFileOptions::new()
        .read_until(tags::PIXEL_DATA)
        .open_file(f)
        .map_err(|e| InputError::decode(f, "not a readable DICOM file", e))?;
    let ts = obj.meta().transfer_syntax().to_string();
    let class = obj.meta().media_storage_sop_class_uid();
    let Some(rows) = uint(f, &obj, tags::ROWS, "Rows")? else {
        if not_an_image(class) {
            return Ok(None);
        }
        return Err(InputError::format(
            f,
            format!(
                "has no Rows (0028,0010) though its SOP class {class} holds images (truncated?)"
            ),
        ));
    };
    let cols = uint(f, &obj, tags::COLUMNS, "Columns")?
        .ok_or_else(|| InputError::format(f, "has Rows but no Columns"))?;
    if rows == 0 || cols == 0 {
        return Err(InputError::format(
            f,
            format!("Rows {rows} x Columns {cols} contain a zero"),
        ));
    }
    let spp = uint(f, &obj, tags::SAMPLES_PER_PIXEL, "SamplesPerPixel")?.unwrap_or(1);
    let photometric = text(&obj, tags::PHOTOMETRIC_INTERPRETATION).unwrap_or_default();
    if spp != 1 || !matches!(photometric.as_str(), "MONOCHROME1" | "MONOCHROME2") {
        return Err(InputError::unsupported(
            f,
            format!("PhotometricInterpretation {photometric:?} with {spp} samples per pixel: only greyscale (MONOCHROME1, MONOCHROME2) images are read"),
        ));
    }
    let bits = uint(f, &obj, tags::BITS_ALLOCATED, "BitsAllocated")?
        .ok_or_else(|| InputError::format(f, "lacks BitsAllocated"))?;
    if !matches!(bits, 8 | 16 | 32) {
        return Err(InputError::unsupported(
            f,
            format!("BitsAllocated {bits}: only 8, 16 and 32 are read"),
        ));
    }
    let stored_bits = uint(f, &obj, tags::BITS_STORED, "BitsStored")?.unwrap_or(bits);
    if stored_bits == 0 || stored_bits > bits {
        return Err(InputError::format(
            f,
            format!("BitsStored {stored_bits} must be 1 to BitsAllocated {bits}"),
        ));
    }
    let signed = match uint(f, &obj, tags::PIXEL_REPRESENTATION, "PixelRepresentation")? {
        None | Some(0) => false,
        Some(1) => true,
        Some(v) => {
            return Err(InputError::format(
                f,
                format!("PixelRepresentation {v} must be 0 (unsigned) or 1 (signed)"),
            ))
        }
    };
    let frames = uint(f, &obj, tags::NUMBER_OF_FRAMES, "NumberOfFrames")?.unwrap_or(1);
    if frames == 0 {
        return Err(InputError::format(f, "NumberOfFrames is 0"));
    }
    let shared = elem(&obj, tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE)
        .and_then(|e| e.items())
        .and_then(|i| i.first());
    let per_frame = elem(&obj, tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE).and_then(|e| e.items());
    // an attribute at the top level, else in a functional group (shared,
    // else the first frame's)
    let grouped = |seq: Tag, tag: Tag| {
        elem(&obj, tag)
            .or_else(|| shared.and_then(|s| in_seq(s, seq, tag)))
            .or_else(|| {
                per_frame
                    .and_then(|p| p.first())
                    .and_then(|p| in_seq(p, seq, tag))
            })
    };
    let iop = grouped(
        tags::PLANE_ORIENTATION_SEQUENCE,
        tags::IMAGE_ORIENTATION_PATIENT,
    )
    .ok_or_else(|| {
        InputError::format(
            f,
            "lacks ImageOrientationPatient (0020,0037): the slices cannot be placed",
        )
    })?;
    let iop = numbers(f, iop, "ImageOrientationPatient", 6)?;
    let ps = match grouped(tags::PIXEL_MEASURES_SEQUENCE, tags::PIXEL_SPACING) {
        Some(e) => numbers(f, e, "PixelSpacing", 2)?,
        None => {
            return Err(InputError::format(
                f,
                "lacks PixelSpacing (0028,0030): the voxel size is unknown",
            ))
        }
    };
    if ps.iter().any(|&s| !(s > 0.0)) {
        return Err(InputError::geometry(
            f,
            format!("PixelSpacing {ps:?} must be positive"),
        ));
    }
    let mut rescale = [1.0, 0.0];
    for (k, (tag, name)) in [
        (tags::RESCALE_SLOPE, "RescaleSlope"),
        (tags::RESCALE_INTERCEPT, "RescaleIntercept"),
    ]
    .into_iter()
    .enumerate()
    {
        if let Some(e) = grouped(tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE, tag) {
            rescale[k] = numbers(f, e, name, 1)?[0];
        }
    }
    if rescale[0] == 0.0 {
        return Err(InputError::format(f, "RescaleSlope is 0"));
    }
    let positions = if frames == 1 && elem(&obj, tags::IMAGE_POSITION_PATIENT).is_some() {
        let e = elem(&obj, tags::IMAGE_POSITION_PATIENT).unwrap();
        let p = numbers(f, e, "ImagePositionPatient", 3)?;
        vec![[p[0], p[1], p[2]]]
    } else {
        let Some(items) = per_frame.filter(|i| i.len() == frames as usize) else {
            return Err(InputError::format(
                f,
                if frames == 1 {
                    "lacks ImagePositionPatient (0020,0032): the slices cannot be ordered"
                        .to_string()
                } else {
                    format!("NumberOfFrames {frames} without a position for each frame (PerFrameFunctionalGroupsSequence with PlanePositionSequence): the frames cannot be placed")
                },
            ));
        };
        let mut out = Vec::with_capacity(items.len());
        for (k, item) in items.iter().enumerate() {
            let e = in_seq(
                item,
                tags::PLANE_POSITION_SEQUENCE,
                tags::IMAGE_POSITION_PATIENT,
            )
            .ok_or_else(|| {
                InputError::format(
                    f,
                    format!(
                        "frame {} has no PlanePositionSequence ImagePositionPatient",
                        k + 1
                    ),
                )
            })?;
            let p = numbers(f, e, "ImagePositionPatient", 3)?;
            // a frame's own orientation or rescaling must be the file's
            if let Some(o) = in_seq(
                item,
                tags::PLANE_ORIENTATION_SEQUENCE,
                tags::IMAGE_ORIENTATION_PATIENT,
            ) {
                let o = numbers(f, o, "ImageOrientationPatient", 6)?;
                if o.iter().zip(&iop).any(|(a, b)| (a - b).abs() > 1e-4) {
                    return Err(InputError::format(
                        f,
                        format!("frame {} has ImageOrientationPatient {o:?}, frame 1 {iop:?}: the frames must agree", k + 1),
                    ));
                }
            }
            for (tag, name, want) in [
                (tags::RESCALE_SLOPE, "RescaleSlope", rescale[0]),
                (tags::RESCALE_INTERCEPT, "RescaleIntercept", rescale[1]),
            ] {
                if let Some(e) = in_seq(item, tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE, tag) {
                    let v = numbers(f, e, name, 1)?[0];
                    if v != want {
                        return Err(InputError::unsupported(
                            f,
                            format!("frame {} has {name} {v}, not {want} as the others: per-frame rescaling is not supported", k + 1),
                        ));
                    }
                }
            }
            out.push([p[0], p[1], p[2]]);
        }
        out
    };
    Ok(Some(Head {
        file: f.to_path_buf(),
        len,
        series: text(&obj, tags::SERIES_INSTANCE_UID).unwrap_or_default(),
        description: text(&obj, tags::SERIES_DESCRIPTION).unwrap_or_default(),
        ts,
        rows: rows as usize,
        cols: cols as usize,
        bits: bits as u16,
        stored_bits: stored_bits as u16,
        signed,
        iop: [iop[0], iop[1], iop[2], iop[3], iop[4], iop[5]],
        pixel_spacing: [ps[0], ps[1]],
        rescale: (rescale[0], rescale[1]),
        positions,
    }))
}

/// Bytes read through a reader, counted.
struct Counting<R> {
    inner: R,
    n: std::rc::Rc<std::cell::Cell<u64>>,
}

impl<R: std::io::Read> std::io::Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let k = self.inner.read(buf)?;
        self.n.set(self.n.get() + k as u64);
        Ok(k)
    }
}

/// Walks the file's element headers (the crate's token reader: the file
/// meta group, then the data set up to the pixel data) and refuses an
/// element whose declared length runs past the end of the file, before the
/// crate allocates (and zeroes) a buffer of that length to read it. Parse
/// errors are left to the full read, which names them; deflated data sets
/// are not walked (their lengths are of the inflated stream).
fn lengths(f: &Path, len: u64) -> Result<(), InputError> {
    use dicom_transfer_syntax_registry::{TransferSyntaxIndex, TransferSyntaxRegistry};
    use std::io::Seek;
    let open = |skip: u64| -> Option<std::io::BufReader<std::fs::File>> {
        let mut r = std::io::BufReader::new(std::fs::File::open(f).ok()?);
        r.seek(std::io::SeekFrom::Start(skip)).ok()?;
        Some(r)
    };
    // the meta group: explicit VR little endian, group 0002
    let Some(r) = open(132) else {
        return Ok(());
    };
    let Some(explicit) = TransferSyntaxRegistry.get("1.2.840.10008.1.2.1") else {
        return Ok(());
    };
    walk(f, r, explicit, 132, len, |tag| tag.group() != 2)?;
    let Some(mut r) = open(128) else {
        return Ok(());
    };
    let Ok(meta) = dicom_object::FileMetaTable::from_reader(&mut r) else {
        return Ok(());
    };
    let uid = meta.transfer_syntax();
    let Some(ts) = TransferSyntaxRegistry.get(uid) else {
        return Ok(());
    };
    let Ok(start) = r.stream_position() else {
        return Ok(());
    };
    if uid == "1.2.840.10008.1.2.1.99" {
        return Ok(());
    }
    walk(f, r, ts, start, len, |tag| tag == tags::PIXEL_DATA)
}

/// [`lengths`] from `start`, up to the first element `stop` says.
fn walk(
    f: &Path,
    r: impl std::io::Read,
    ts: &dicom_transfer_syntax_registry::TransferSyntax,
    start: u64,
    len: u64,
    stop: impl Fn(Tag) -> bool,
) -> Result<(), InputError> {
    use dicom_parser::dataset::read::DataSetReader;
    use dicom_parser::dataset::DataToken;
    let n = std::rc::Rc::new(std::cell::Cell::new(0u64));
    let src = Counting {
        inner: r,
        n: n.clone(),
    };
    let Ok(tokens) = DataSetReader::new_with_ts(src, ts) else {
        return Ok(());
    };
    for t in tokens {
        let Ok(t) = t else {
            return Ok(());
        };
        let (tag, l) = match t {
            DataToken::ElementHeader(h) => (h.tag, h.len.get()),
            DataToken::SequenceStart { tag, len } => (tag, len.get()),
            _ => continue,
        };
        if stop(tag) {
            break;
        }
        if let Some(l) = l {
            let at = start + n.get();
            if at + l as u64 > len {
                return Err(InputError::truncated(
                    f,
                    format!(
                        "truncated: element ({:04X},{:04X}) declares {l} bytes at offset {at}, past the end of the file's {len} bytes",
                        tag.group(),
                        tag.element()
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// SOP classes without pixel data, ignored in a folder: DICOMDIR, structured
/// reports and key objects, presentation states, encapsulated documents,
/// registrations and raw data, RT structure sets and plans.
fn not_an_image(class: &str) -> bool {
    const STORAGE: &str = "1.2.840.10008.5.1.4.1.1.";
    class == "1.2.840.10008.1.3.10"
        || class.strip_prefix(STORAGE).is_some_and(|c| {
            ["88.", "11.", "104.", "66"]
                .iter()
                .any(|p| c.starts_with(p))
                || ["481.3", "481.5", "481.8"].contains(&c)
        })
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn ts_name(uid: &str) -> String {
    use dicom_transfer_syntax_registry::{TransferSyntaxIndex, TransferSyntaxRegistry};
    match TransferSyntaxRegistry.get(uid) {
        Some(t) => format!("{} ({uid})", t.name()),
        None => format!("unknown ({uid})"),
    }
}

/// Orders, checks and reads the slices of one series.
fn assemble(path: &Path, heads: Vec<Head>) -> Result<PackedVolume, InputError> {
    let h0 = &heads[0];
    for h in &heads[1..] {
        let differ = |what: &str, a: String, b: String| {
            InputError::format(
                &h.file,
                format!(
                    "{what} {b}, {} has {a}: the slices of a series must agree",
                    h0.file.display()
                ),
            )
        };
        if (h.rows, h.cols) != (h0.rows, h0.cols) {
            return Err(differ(
                "Rows x Columns",
                format!("{}x{}", h0.rows, h0.cols),
                format!("{}x{}", h.rows, h.cols),
            ));
        }
        if (h.bits, h.signed, h.stored_bits) != (h0.bits, h0.signed, h0.stored_bits) {
            return Err(differ(
                "the sample type",
                format!("{} ({} bits stored)", h0.dtype().short(), h0.stored_bits),
                format!("{} ({} bits stored)", h.dtype().short(), h.stored_bits),
            ));
        }
        if h.iop.iter().zip(&h0.iop).any(|(a, b)| (a - b).abs() > 1e-4) {
            return Err(differ(
                "ImageOrientationPatient",
                format!("{:?}", h0.iop),
                format!("{:?}", h.iop),
            ));
        }
        if h.pixel_spacing
            .iter()
            .zip(&h0.pixel_spacing)
            .any(|(a, b)| (a - b).abs() > 1e-6 * b.abs())
        {
            return Err(differ(
                "PixelSpacing",
                format!("{:?}", h0.pixel_spacing),
                format!("{:?}", h.pixel_spacing),
            ));
        }
        if h.rescale != h0.rescale {
            return Err(differ(
                "RescaleSlope, RescaleIntercept",
                format!("{:?}", h0.rescale),
                format!("{:?}", h.rescale),
            ));
        }
    }
    // the transfer syntax, before any pixel data is read
    for h in &heads {
        if !ACCEPTED.iter().any(|(uid, _)| *uid == h.ts) {
            return Err(InputError::unsupported(
                &h.file,
                format!(
                    "transfer syntax {} is not decoded by pss (read: uncompressed little endian, deflated, RLE, JPEG baseline, extended 8-bit and lossless, JPEG 2000 and HTJ2K, JPEG XL)",
                    ts_name(&h.ts)
                ),
            ));
        }
    }
    // geometry: orthonormal directions, the normal, positions along it
    let r = [h0.iop[0], h0.iop[1], h0.iop[2]];
    let c = [h0.iop[3], h0.iop[4], h0.iop[5]];
    if (dot(r, r).sqrt() - 1.0).abs() > 1e-3
        || (dot(c, c).sqrt() - 1.0).abs() > 1e-3
        || dot(r, c).abs() > 1e-3
    {
        return Err(InputError::geometry(
            &h0.file,
            format!(
                "ImageOrientationPatient {:?} is not two orthogonal unit directions",
                h0.iop
            ),
        ));
    }
    let n = [
        r[1] * c[2] - r[2] * c[1],
        r[2] * c[0] - r[0] * c[2],
        r[0] * c[1] - r[1] * c[0],
    ];
    // (file, frame, position, distance along the normal)
    let mut planes: Vec<(usize, usize, [f64; 3], f64)> = Vec::new();
    for (i, h) in heads.iter().enumerate() {
        for (k, &p) in h.positions.iter().enumerate() {
            planes.push((i, k, p, dot(p, n)));
        }
    }
    planes.sort_by(|a, b| a.3.total_cmp(&b.3));
    let name = |pl: &(usize, usize, [f64; 3], f64)| {
        let h = &heads[pl.0];
        if h.positions.len() > 1 {
            format!("{} frame {}", h.file.display(), pl.1 + 1)
        } else {
            h.file.display().to_string()
        }
    };
    let [sx, sy] = [h0.pixel_spacing[1], h0.pixel_spacing[0]];
    let gap = if planes.len() > 1 {
        let gaps: Vec<f64> = planes.windows(2).map(|w| w[1].3 - w[0].3).collect();
        let mut sorted = gaps.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        for (k, &g) in gaps.iter().enumerate() {
            if !(g > 1e-6 * (1.0 + median.abs())) {
                return Err(InputError::geometry(
                    path,
                    format!(
                        "duplicate slice position {:?}: {} and {}",
                        planes[k + 1].2,
                        name(&planes[k]),
                        name(&planes[k + 1])
                    ),
                ));
            }
            if (g - median).abs() > 0.01 * median {
                return Err(InputError::geometry(
                    path,
                    format!(
                        "uneven slice gap: {g} mm between {} and {}, the median gap is {median} mm (more than 1% apart: a missing or extra slice?)",
                        name(&planes[k]),
                        name(&planes[k + 1])
                    ),
                ));
            }
        }
        let first = planes[0];
        let span = planes[planes.len() - 1].3 - first.3;
        // every slice on the normal through the first (no gantry tilt)
        for pl in &planes[1..] {
            let along = pl.3 - first.3;
            let off = [0, 1, 2].map(|a| pl.2[a] - first.2[a] - along * n[a]);
            if dot(off, off).sqrt() > 0.01 * sx.min(sy) {
                return Err(InputError::unsupported(
                    path,
                    format!(
                        "{} is shifted by {off:?} off the slice normal through the first slice (a gantry tilt or a sheared stack is not supported)",
                        name(pl)
                    ),
                ));
            }
        }
        span / (planes.len() - 1) as f64
    } else {
        1.0
    };
    let cols = [r.map(|v| v * sx), c.map(|v| v * sy), n.map(|v| v * gap)];
    let signed = axis_aligned(path, cols)?;
    let dims = [h0.cols, h0.rows, planes.len()];
    let dtype = h0.dtype();
    // sizes against the files, before any is parsed whole
    let frame = h0.frame_bytes();
    for h in &heads {
        let want = frame * h.positions.len() as u128;
        let bound = if h.ts.ends_with(".1.2.5") {
            h.len as u128 * 64 + (1 << 20) // RLE: at most 64:1
        } else if h.ts.contains(".1.2.4.") {
            h.len as u128 * 1024 + (16 << 20) // JPEG
        } else if h.ts.ends_with(".99") {
            h.len as u128 * 1032 + 1024 // deflate
        } else {
            h.len as u128
        };
        if want > bound {
            let compressed = h.ts.contains(".1.2.4.") || h.ts.ends_with(".1.2.5");
            return Err(InputError::truncated(
                &h.file,
                format!(
                    "truncated: Rows {} x Columns {} x BitsAllocated {} x {} frame(s) = {want} bytes of pixel data, more than the file's {} bytes can hold{}",
                    h.rows,
                    h.cols,
                    h.bits,
                    h.positions.len(),
                    h.len,
                    if compressed {
                        format!(
                            " at the {} codec's best ratio (a header the data cannot fill)",
                            ts_name(&h.ts)
                        )
                    } else {
                        String::new()
                    }
                ),
            ));
        }
    }
    let count = check_dims(path, dims, dtype.size())?;
    let mut bytes = vec![0u8; count * dtype.size()];
    let fb = frame as usize;
    // the slot of each (file, frame)
    let mut slot = vec![Vec::new(); heads.len()];
    for (i, h) in heads.iter().enumerate() {
        slot[i] = vec![0usize; h.positions.len()];
    }
    for (z, pl) in planes.iter().enumerate() {
        slot[pl.0][pl.1] = z;
    }
    for (i, h) in heads.iter().enumerate() {
        let data = pixels(h)?;
        for (k, &z) in slot[i].iter().enumerate() {
            bytes[z * fb..(z + 1) * fb].copy_from_slice(&data[k * fb..(k + 1) * fb]);
        }
    }
    if h0.stored_bits < h0.bits {
        fix_bits(&mut bytes, h0.bits, h0.stored_bits, h0.signed);
    }
    let (slope, inter) = h0.rescale;
    let vol = PackedVolume {
        dims,
        spacing: [1.0; 3],
        origin: planes[0].2,
        dtype,
        stored: dtype,
        big_endian: false,
        scale: (slope != 1.0 || inter != 0.0).then_some((slope, inter)),
        bytes,
    };
    crate::finish_volume(path, path, vol, signed)
}

/// The decoded pixel data of a file (all its frames), checked to hold them.
fn pixels(h: &Head) -> Result<Vec<u8>, InputError> {
    let f = &h.file;
    let mut obj = OpenFileOptions::new()
        .open_file(f)
        .map_err(|e| InputError::decode(f, "cannot read the DICOM data (truncated?)", e))?;
    if elem(&obj, tags::PIXEL_DATA).is_none() {
        return Err(InputError::format(f, "has no PixelData (7FE0,0010)"));
    }
    let want = h.frame_bytes() as usize * h.positions.len();
    if !h.ts.contains(".1.2.4.") && !h.ts.ends_with(".1.2.5") {
        // native: the element itself must hold the frames
        let got = elem(&obj, tags::PIXEL_DATA)
            .and_then(|e| e.to_bytes().ok().map(|b| b.len()))
            .unwrap_or(0);
        if got < want {
            return Err(InputError::truncated(
                f,
                format!(
                    "truncated pixel data: {got} bytes, Rows {} x Columns {} x BitsAllocated {} x {} frame(s) need {want}",
                    h.rows,
                    h.cols,
                    h.bits,
                    h.positions.len()
                ),
            ));
        }
    }
    // each compressed frame's own size, before a decoder allocates it
    let frags = elem(&obj, tags::PIXEL_DATA).and_then(|e| e.value().fragments());
    for frag in frags.unwrap_or(&[]) {
        let bad =
            |what: String| InputError::format(f, format!("{} pixel data: {what}", ts_name(&h.ts)));
        match codestream_size(frag) {
            None => {}
            Some(Err(what)) => return Err(bad(what.to_string())),
            Some(Ok((w, r, c, depth))) => {
                // the decoders rescale a depth other than the file's to
                // its full range (8-bit JPEG or JPEG XL in 16 bits: x 257)
                let jpeg = [".4.50", ".4.51", ".4.57", ".4.70"]
                    .iter()
                    .any(|t| h.ts.ends_with(t));
                if jpeg && h.ts.ends_with(".4.51") && depth > 8 {
                    return Err(bad(format!(
                        "a {depth}-bit lossy JPEG frame: jpeg-decoder reads 8-bit lossy and 2-16-bit lossless JPEG"
                    )));
                }
                if jpeg && (depth > h.bits as u64 || (h.bits > 8) != (depth > 8)) {
                    return Err(bad(format!(
                        "a JPEG frame of {depth}-bit precision, the header says BitsAllocated {} (the decoder would rescale the values)",
                        h.bits
                    )));
                }
                if h.ts.contains(".4.11") {
                    jxl_check(h, frag).map_err(bad)?;
                }
                if w != h.cols as u64 || r != h.rows as u64 {
                    return Err(bad(format!(
                        "a frame of {w} x {r} pixels, the header says Columns {} x Rows {}",
                        h.cols, h.rows
                    )));
                }
                if c > 1 {
                    return Err(bad(format!(
                        "a frame of {c} components, the header says 1 sample per pixel"
                    )));
                }
            }
        }
    }
    // dicom-rs decodes no frame of 16 MiB or more from less than 1/64 of
    // its size (RLE 1/32): said as such, not as its "could not allocate"
    if let Some(frags) = frags {
        let frame = h.frame_bytes() as usize;
        let ratio = if h.ts.ends_with(".1.2.5") { 32 } else { 64 };
        let per_frame = frags.iter().map(|f| f.len()).sum::<usize>() / h.positions.len().max(1);
        if frame >= 16 << 20 && per_frame < frame / ratio {
            return Err(InputError::unsupported(
                f,
                format!(
                    "{} pixel data: frames of {} MiB from about {per_frame} bytes each, compressed beyond {ratio}:1, which dicom-rs does not decode (its guard against hostile files)",
                    ts_name(&h.ts),
                    frame >> 20
                ),
            ));
        }
    }
    // frames split over several fragments without a basic offset table
    // (which dicom-rs needs to find them): the table rebuilt from the
    // fragments that start a codestream, when there is one per frame
    let frames = h.positions.len();
    let table = elem(&obj, tags::PIXEL_DATA).and_then(|e| {
        let v = e.value();
        let frags = v.fragments()?;
        if frames < 2 || frags.len() <= frames || v.offset_table().is_some_and(|t| !t.is_empty()) {
            return None;
        }
        let (mut table, mut at) = (Vec::new(), 0u64);
        for frag in frags {
            if codestream_size(frag).is_some() {
                table.push(u32::try_from(at).ok()?);
            } else if table.is_empty() {
                return None;
            }
            at += 8 + frag.len() as u64;
        }
        (table.len() == frames).then_some(table)
    });
    if let Some(table) = table {
        obj.update_value(tags::PIXEL_DATA, |v| {
            if let Some(t) = v.offset_table_mut() {
                t.clear();
                t.extend(table.iter().copied());
            }
        });
    }
    // the codecs on hostile data: an error, never a panic of the command
    // (dicom-rs' RLE decoder indexed past a segment cut short)
    let dec = crate::guard::decoding(|| obj.decode_pixel_data())
        .ok_or_else(|| {
            InputError::format(
                f,
                format!(
                    "cannot decode the pixel data ({}): the compressed data are corrupt or cut short",
                    ts_name(&h.ts)
                ),
            )
        })?
        .map_err(|e| {
            InputError::decode(
                f,
                format!("cannot decode the pixel data ({})", ts_name(&h.ts)),
                e,
            )
        })?;
    let data = dec.into_data();
    if data.len() < want {
        return Err(InputError::truncated(
            f,
            format!(
                "truncated pixel data: {} bytes decoded, Rows {} x Columns {} x BitsAllocated {} x {} frame(s) need {want}",
                data.len(),
                h.rows,
                h.cols,
                h.bits,
                h.positions.len()
            ),
        ));
    }
    Ok(data)
}

/// Masks (unsigned) or sign-extends (signed) the bits above BitsStored.
fn fix_bits(bytes: &mut [u8], bits: u16, stored: u16, signed: bool) {
    let shift = (bits - stored) as u32;
    match bits {
        8 => {
            for b in bytes.iter_mut() {
                *b = if signed {
                    (((*b << shift) as i8) >> shift) as u8
                } else {
                    (*b << shift) >> shift
                };
            }
        }
        16 => {
            for c in bytes.chunks_exact_mut(2) {
                let v = u16::from_le_bytes([c[0], c[1]]) << shift;
                let v = if signed {
                    ((v as i16) >> shift) as u16
                } else {
                    v >> shift
                };
                c.copy_from_slice(&v.to_le_bytes());
            }
        }
        _ => {
            for c in bytes.chunks_exact_mut(4) {
                let v = u32::from_le_bytes([c[0], c[1], c[2], c[3]]) << shift;
                let v = if signed {
                    ((v as i32) >> shift) as u32
                } else {
                    v >> shift
                };
                c.copy_from_slice(&v.to_le_bytes());
            }
        }
    }
}

/// A JPEG XL frame's sample depth and channels against the file's header
/// (through jxl-oxide's own header reader): the decoder writes every depth
/// scaled to BitsAllocated's full range and every channel.
fn jxl_check(h: &Head, frag: &[u8]) -> Result<(), String> {
    let img = jxl_oxide::JxlImage::builder()
        .read(frag)
        .map_err(|e| format!("an unreadable JPEG XL header ({e})"))?;
    let md = &img.image_header().metadata;
    let bits = md.bit_depth.bits_per_sample();
    let float = matches!(md.bit_depth, jxl_oxide::image::BitDepth::FloatSample { .. });
    if bits != h.bits as u32 || float {
        return Err(format!(
            "a JPEG XL frame of {bits}-bit{} samples, the header says BitsAllocated {} (the decoder would rescale the values)",
            if float { " float" } else { "" },
            h.bits
        ));
    }
    if !md.grayscale() || !md.ec_info.is_empty() {
        return Err(format!(
            "a JPEG XL frame of {} channels, the header says 1 sample per pixel",
            img.pixel_format().channels() + md.ec_info.len()
        ));
    }
    Ok(())
}

/// A compressed frame's own header: columns, rows, components, sample
/// depth in bits (0 where not read).
type Frame = (u64, u64, u64, u64);

/// The picture size (columns, rows, components, depth) a compressed frame's own
/// header declares: JPEG (its SOF segment), JPEG 2000 (the SIZ marker of a
/// codestream, bare or in a JP2 `jp2c` box) and JPEG XL (the SizeHeader of
/// a codestream, bare or in a `jxlc` / first `jxlp` box; components 0, not
/// read). `None` for a fragment that starts with none of them (a frame's
/// continuation); `Err` for a header cut short. Read before the decoder
/// sees the fragment: decoders allocate the picture their header declares,
/// so a hostile 60000 x 60000 codestream in a file of 4 x 3 pixels would be
/// a 14 GB allocation.
fn codestream_size(frag: &[u8]) -> Option<Result<Frame, &'static str>> {
    const BOX_JP2: &[u8] = b"\0\0\0\x0cjP  \r\n\x87\n";
    const BOX_JXL: &[u8] = b"\0\0\0\x0cJXL \r\n\x87\n";
    let be16 = |b: &[u8], i: usize| {
        b.get(i..i + 2)
            .map(|s| u16::from_be_bytes([s[0], s[1]]) as u64)
    };
    let be32 = |b: &[u8], i: usize| {
        b.get(i..i + 4)
            .map(|s| u32::from_be_bytes([s[0], s[1], s[2], s[3]]) as u64)
    };
    // the payload's start and kind of the first box of one of `kinds`
    let find_box = |b: &[u8], kinds: &[&[u8; 4]]| -> Result<(usize, [u8; 4]), &'static str> {
        let mut i = 0usize;
        while i + 8 <= b.len() {
            let size = be32(b, i).unwrap_or(0);
            let kind: [u8; 4] = b[i + 4..i + 8].try_into().unwrap_or([0; 4]);
            let (head, len) = match size {
                0 => (8, (b.len() - i) as u64),
                1 => match b.get(i + 8..i + 16) {
                    Some(s) => (16, u64::from_be_bytes(s.try_into().unwrap_or([0; 8]))),
                    None => return Err("a box header cut short"),
                },
                n => (8, n),
            };
            if kinds.iter().any(|k| **k == kind) {
                return Ok((i + head, kind));
            }
            if len < head as u64 {
                return Err("a box shorter than its header");
            }
            i = match i.checked_add(len as usize) {
                Some(n) => n,
                None => break,
            };
        }
        Err("no codestream box")
    };
    let j2k = |b: &[u8]| -> Result<Frame, &'static str> {
        // FF4F (SOC), FF51 (SIZ), Lsiz, Rsiz, Xsiz, Ysiz, XOsiz, YOsiz,
        // XTsiz, YTsiz, XTOsiz, YTOsiz, Csiz
        let cut = "a JPEG 2000 SIZ marker cut short";
        let g = |i: usize| be32(b, 8 + 4 * i).ok_or(cut);
        let (x, y, xo, yo) = (g(0)?, g(1)?, g(2)?, g(3)?);
        let (xt, yt, xto, yto) = (g(4)?, g(5)?, g(6)?, g(7)?);
        let comps = be16(b, 40).ok_or(cut)?;
        if x <= xo || y <= yo || xt == 0 || yt == 0 || xto > xo || yto > yo {
            return Err("a JPEG 2000 SIZ marker with an empty image or tile");
        }
        let tiles = (x - xto).div_ceil(xt) * (y - yto).div_ceil(yt);
        if tiles > 65535 {
            return Err("a JPEG 2000 codestream of more than 65535 tiles");
        }
        // Ssiz of the first component: its depth less one (bit 7 the sign)
        let depth = b.get(42).map_or(0, |&d| (d & 0x7F) as u64 + 1);
        Ok((x - xo, y - yo, comps, depth))
    };
    let jxl = |b: &[u8]| -> Result<Frame, &'static str> {
        // the SizeHeader after the signature FF0A, bits least significant first
        let mut pos = 16usize;
        let mut bits = |n: usize| -> Result<u64, &'static str> {
            let mut v = 0u64;
            for k in 0..n {
                let byte = *b.get(pos / 8).ok_or("a JPEG XL size header cut short")?;
                v |= (((byte >> (pos % 8)) & 1) as u64) << k;
                pos += 1;
            }
            Ok(v)
        };
        let small = bits(1)? == 1;
        let dim = |bits: &mut dyn FnMut(usize) -> Result<u64, &'static str>| {
            if small {
                Ok((bits(5)? + 1) * 8)
            } else {
                let n = [9, 13, 18, 30][bits(2)? as usize];
                Ok(bits(n)? + 1)
            }
        };
        let y = dim(&mut bits)?;
        let ratio = bits(3)?;
        let x = match ratio {
            0 => dim(&mut bits)?,
            r => {
                let (num, den) =
                    [(1, 1), (12, 10), (4, 3), (3, 2), (16, 9), (5, 4), (2, 1)][r as usize - 1];
                y * num / den
            }
        };
        Ok((x, y, 0, 0))
    };
    if frag.starts_with(&[0xFF, 0xD8]) {
        // JPEG: segments up to a SOF (C0-CF but C4 DHT, C8 JPG, CC DAC)
        let mut i = 2usize;
        loop {
            let (Some(&ff), Some(&m)) = (frag.get(i), frag.get(i + 1)) else {
                return Some(Err("a JPEG header with no SOF segment"));
            };
            if ff != 0xFF {
                return Some(Err("a JPEG header with no SOF segment"));
            }
            if m == 0xFF {
                i += 1; // fill byte
                continue;
            }
            if (0xC0..=0xCF).contains(&m) && ![0xC4, 0xC8, 0xCC].contains(&m) {
                let (Some(&p), Some(h), Some(w), Some(&c)) = (
                    frag.get(i + 4),
                    be16(frag, i + 5),
                    be16(frag, i + 7),
                    frag.get(i + 9),
                ) else {
                    return Some(Err("a JPEG SOF segment cut short"));
                };
                return Some(Ok((w, h, c as u64, p as u64)));
            }
            if m == 0xDA || m == 0xD9 {
                return Some(Err("a JPEG header with no SOF segment"));
            }
            let Some(len) = be16(frag, i + 2) else {
                return Some(Err("a JPEG header with no SOF segment"));
            };
            i += 2 + len as usize;
        }
    }
    if frag.starts_with(&[0xFF, 0x4F, 0xFF, 0x51]) {
        return Some(j2k(frag));
    }
    if frag.starts_with(&[0xFF, 0x0A]) {
        return Some(jxl(frag));
    }
    if frag.starts_with(BOX_JP2) {
        return Some(find_box(frag, &[b"jp2c"]).and_then(|(i, _)| {
            let cs = &frag[i..];
            if cs.starts_with(&[0xFF, 0x4F, 0xFF, 0x51]) {
                j2k(cs)
            } else {
                Err("a jp2c box without a JPEG 2000 codestream")
            }
        }));
    }
    if frag.starts_with(BOX_JXL) {
        return Some(find_box(frag, &[b"jxlc", b"jxlp"]).and_then(|(i, kind)| {
            let cs = &frag[(i + if &kind == b"jxlp" { 4 } else { 0 }).min(frag.len())..];
            if cs.starts_with(&[0xFF, 0x0A]) {
                jxl(cs)
            } else {
                Err("a JPEG XL box without a codestream")
            }
        }));
    }
    None
}
