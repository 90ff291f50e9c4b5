//! MetaImage (ITK, 3D Slicer): `.mha` (header and data in one file,
//! `ElementDataFile = LOCAL`) and `.mhd` (a header naming its data file).
//!
//! Read: `NDims = 3`, `DimSize`, `ElementType` (`MET_CHAR` .. `MET_DOUBLE`,
//! one channel), `ElementSpacing` (or `ElementSize`), `Offset` (or
//! `Position`, `Origin`), `TransformMatrix` (or `Rotation`, `Orientation`:
//! axis-aligned, negative axes flipped as for NIfTI), `ElementByteOrderMSB`
//! (or `BinaryDataByteOrderMSB`), `CompressedData` (a zlib stream, inflated
//! no further than the data's size plus one byte), `HeaderSize` (bytes of
//! the data file to skip; -1: the data are its last bytes). Refused: ASCII
//! data, several channels, lists and patterns of data files, a data file
//! that is not a regular file.
//!
//! Bounds: the header is read from the first MiB and its sizes are checked
//! against the data's length before anything is read or allocated.

use crate::{axis_aligned, check_gzip_size, InputError, Source};
use pss_core::{DType, PackedVolume, Volume};
use std::path::{Path, PathBuf};

const MAX_HEADER: usize = 1 << 20;

volume_reader!(
    "a MetaImage volume",
    " and locates a `.mhd` header's data file"
);

fn element_type(s: &str) -> Option<DType> {
    Some(match s {
        "MET_CHAR" => DType::I8,
        "MET_UCHAR" => DType::U8,
        "MET_SHORT" => DType::I16,
        "MET_USHORT" => DType::U16,
        "MET_INT" | "MET_LONG" => DType::I32,
        "MET_UINT" | "MET_ULONG" => DType::U32,
        "MET_FLOAT" => DType::F32,
        "MET_DOUBLE" => DType::F64,
        _ => return None,
    })
}

fn read_source(path: &Path, src: &mut Source) -> Result<PackedVolume, InputError> {
    let len = src.len();
    let head = src.read_at(path, 0, (len as usize).min(MAX_HEADER))?;
    // `Key = Value` lines; ElementDataFile is the last
    let mut fields: Vec<(String, String)> = Vec::new();
    let mut pos = 0;
    let mut data_start = None;
    while pos < head.len() {
        let end = head[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|e| pos + e)
            .unwrap_or(head.len());
        let raw = &head[pos..end];
        pos = (end + 1).min(head.len());
        let Ok(line) = std::str::from_utf8(raw) else {
            return Err(InputError::not_format(
                path,
                "not a MetaImage header (a header line is not text)",
            ));
        };
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let Some((k, v)) = line.split_once('=') else {
            return Err(InputError::not_format(
                path,
                format!("not a MetaImage header: line {line:?} is not 'Key = Value'"),
            ));
        };
        let k = k.trim().to_string();
        if fields.is_empty() && !matches!(k.as_str(), "ObjectType" | "NDims" | "Comment") {
            return Err(InputError::not_format(
                path,
                format!("not a MetaImage header (it starts with {k:?}, not ObjectType or NDims)"),
            ));
        }
        let done = k.eq_ignore_ascii_case("ElementDataFile");
        fields.push((k, v.trim().to_string()));
        if done {
            data_start = Some(pos as u64);
            break;
        }
    }
    let Some(data_start) = data_start else {
        return Err(InputError::format(
            path,
            if head.len() < MAX_HEADER {
                "the MetaImage header has no ElementDataFile line".to_string()
            } else {
                format!("no ElementDataFile line within the header's first {MAX_HEADER} bytes")
            },
        ));
    };
    drop(head);
    let get = |keys: &[&str]| {
        fields
            .iter()
            .find(|(k, _)| keys.iter().any(|w| k.eq_ignore_ascii_case(w)))
            .map(|(_, v)| v.as_str())
    };
    let numbers = |key: &str, v: &str, n: usize| -> Result<Vec<f64>, InputError> {
        let x: Vec<f64> = v
            .split_whitespace()
            .map(|t| t.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| InputError::format(path, format!("{key} {v:?} is not {n} numbers")))?;
        if x.len() != n || x.iter().any(|a| !a.is_finite()) {
            return Err(InputError::format(
                path,
                format!("{key} {v:?} must be {n} finite numbers"),
            ));
        }
        Ok(x)
    };
    let flag = |keys: &[&str]| -> Result<bool, InputError> {
        match get(keys) {
            None => Ok(false),
            Some(v) if v.eq_ignore_ascii_case("true") || v == "1" => Ok(true),
            Some(v) if v.eq_ignore_ascii_case("false") || v == "0" => Ok(false),
            Some(v) => Err(InputError::format(
                path,
                format!("{} {v:?} must be True or False", keys[0]),
            )),
        }
    };
    if let Some(t) = get(&["ObjectType"]) {
        if !t.eq_ignore_ascii_case("Image") {
            return Err(InputError::unsupported(
                path,
                format!("ObjectType {t:?}: only images are read"),
            ));
        }
    }
    let ndims = get(&["NDims"])
        .ok_or_else(|| InputError::format(path, "the MetaImage header lacks NDims"))?;
    if ndims != "3" {
        return Err(InputError::unsupported(
            path,
            format!("only 3-D scalar volumes are supported (NDims = {ndims})"),
        ));
    }
    let ds = get(&["DimSize"])
        .ok_or_else(|| InputError::format(path, "the MetaImage header lacks DimSize"))?;
    let sizes: Vec<usize> = ds
        .split_whitespace()
        .map(|t| t.parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| InputError::format(path, format!("DimSize {ds:?} is not 3 whole numbers")))?;
    if sizes.len() != 3 || sizes.contains(&0) {
        return Err(InputError::format(
            path,
            format!("DimSize {ds:?} must be 3 positive whole numbers"),
        ));
    }
    let dims = [sizes[0], sizes[1], sizes[2]];
    let et = get(&["ElementType"])
        .ok_or_else(|| InputError::format(path, "the MetaImage header lacks ElementType"))?;
    let dtype = element_type(et).ok_or_else(|| {
        InputError::unsupported(
            path,
            format!("unsupported ElementType {et:?} (MET_CHAR, MET_UCHAR, MET_SHORT, MET_USHORT, MET_INT, MET_UINT, MET_FLOAT, MET_DOUBLE)"),
        )
    })?;
    if let Some(c) = get(&["ElementNumberOfChannels"]) {
        if c != "1" {
            return Err(InputError::unsupported(
                path,
                format!("ElementNumberOfChannels {c}: only scalar volumes are supported"),
            ));
        }
    }
    if get(&["BinaryData"]).is_some() && !flag(&["BinaryData"])? {
        return Err(InputError::unsupported(
            path,
            "ASCII MetaImage data (BinaryData = False) is not supported",
        ));
    }
    let spacing = match get(&["ElementSpacing", "ElementSize"]) {
        Some(v) => numbers("ElementSpacing", v, 3)?,
        None => vec![1.0; 3],
    };
    if spacing.iter().any(|&s| s <= 0.0) {
        return Err(InputError::geometry(
            path,
            format!("ElementSpacing {spacing:?} must be positive"),
        ));
    }
    let origin = match get(&["Offset", "Position", "Origin"]) {
        Some(v) => numbers("Offset", v, 3)?,
        None => vec![0.0; 3],
    };
    let m = match get(&["TransformMatrix", "Rotation", "Orientation"]) {
        Some(v) => numbers("TransformMatrix", v, 9)?,
        None => vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
    };
    // axis a's direction is the a-th triple (ITK writes the direction
    // matrix column by column); axis-aligned matrices are diagonal either way
    let cols = [0, 1, 2].map(|a| [0, 1, 2].map(|r| m[3 * a + r] * spacing[a]));
    let signed = axis_aligned(path, cols)?;
    let big = flag(&["ElementByteOrderMSB", "BinaryDataByteOrderMSB"])?;
    let compressed = flag(&["CompressedData"])?;
    // the count now, the memory once the data's bytes are known (raw data
    // too short for its dims is truncated, whatever memory they need)
    let count = crate::voxel_count(path, dims)?;
    let want = count * dtype.size();

    let file = get(&["ElementDataFile"]).unwrap_or_default();
    let mut detached: Source<'_>;
    let (data_path, dsrc, base): (PathBuf, &mut Source, u64) = if file.eq_ignore_ascii_case("LOCAL")
    {
        (path.to_path_buf(), src, data_start)
    } else {
        if file.eq_ignore_ascii_case("LIST") || file.contains('%') || file.contains(' ') {
            return Err(InputError::unsupported(
                path,
                format!(
                    "ElementDataFile {file:?}: lists and patterns of data files are not supported"
                ),
            ));
        }
        let p = if Path::new(file).is_absolute() {
            PathBuf::from(file)
        } else {
            path.parent().unwrap_or(Path::new(".")).join(file)
        };
        detached = Source::open(&p)?;
        (p, &mut detached, 0)
    };
    let remaining = dsrc.len().saturating_sub(base);
    crate::check_dims_stored(path, dims, dtype.size(), (!compressed).then_some(remaining))?;
    let header_size: i64 = match get(&["HeaderSize"]) {
        None => 0,
        Some(v) => v.parse().ok().filter(|&h| h >= -1).ok_or_else(|| {
            InputError::format(
                path,
                format!("HeaderSize {v:?} must be a whole number of bytes, or -1"),
            )
        })?,
    };
    let bytes = if compressed {
        if header_size != 0 {
            return Err(InputError::format(
                path,
                "HeaderSize cannot be used with CompressedData",
            ));
        }
        check_gzip_size(&data_path, remaining, want as u64)?;
        inflate_exact(&data_path, dsrc.reader(&data_path, base)?, want)?
    } else {
        let (off, need) = if header_size == -1 {
            (base + remaining.saturating_sub(want as u64), want as u64)
        } else {
            (base + header_size as u64, header_size as u64 + want as u64)
        };
        if remaining < need {
            return Err(InputError::truncated(
                &data_path,
                format!("truncated: the header describes {need} bytes of data, the file holds {remaining}"),
            ));
        }
        if header_size != -1 && remaining > need {
            return Err(InputError::format(
                &data_path,
                format!("the data hold {remaining} bytes but the header's DimSize and ElementType describe {need}"),
            ));
        }
        dsrc.read_at(&data_path, off, want)?.into_owned()
    };
    let vol = PackedVolume {
        dims,
        spacing: [1.0; 3],
        origin: [origin[0], origin[1], origin[2]],
        dtype,
        stored: dtype,
        big_endian: big,
        scale: None,
        bytes,
    };
    crate::finish_volume(path, &data_path, vol, signed)
}

/// Inflates a zlib stream to exactly `want` bytes (one byte more is read to
/// tell extra data); memory grows with what is actually inflated.
fn inflate_exact(
    path: &Path,
    compressed: impl std::io::Read,
    want: usize,
) -> Result<Vec<u8>, InputError> {
    use std::io::Read;
    let mut dec = flate2::read::ZlibDecoder::new(compressed);
    let mut out = Vec::with_capacity(want.min(1 << 20));
    let err = |e: std::io::Error, got: usize| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            InputError::truncated(
                path,
                format!("zlib stream ends early after {got} of {want} bytes"),
            )
        } else {
            InputError::corrupt(path, "zlib data (CompressedData)", e)
        }
    };
    (&mut dec)
        .take(want as u64)
        .read_to_end(&mut out)
        .map_err(|e| err(e, out.len()))?;
    if out.len() < want {
        return Err(InputError::truncated(
            path,
            format!(
                "zlib stream ends early: {} of the {want} bytes the header describes",
                out.len()
            ),
        ));
    }
    let mut extra = [0u8; 1];
    match dec.read(&mut extra) {
        Ok(0) => Ok(out),
        Ok(_) => Err(InputError::format(
            path,
            format!("zlib data hold more than the {want} bytes the header describes"),
        )),
        Err(e) => Err(err(e, want)),
    }
}
