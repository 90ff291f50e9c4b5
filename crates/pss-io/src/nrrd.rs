//! NRRD (teem.sourceforge.net/nrrd/format.html): attached `.nrrd` and
//! detached `.nhdr` headers; encodings raw, gzip and ascii; 3-D scalar volumes;
//! `spacings` or axis-aligned `space directions`; `space origin`.
//!
//! Bounds: the header is read from the first MiB; the data's size (with
//! `line skip` and `byte skip`) is checked against the file's length before
//! anything is read or allocated. `byte skip: -1` (raw only) means the data
//! are the file's last bytes; with gzip, a byte skip counts decompressed
//! bytes. Data files must be regular files (no FIFOs, devices, folders).

use crate::{axis_aligned, check_gzip_size, gunzip_skip_exact, InputError, InputErrorKind, Source};
use pss_core::{DType, PackedVolume, Volume};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

fn nrrd_type(s: &str) -> Option<DType> {
    Some(match s.trim() {
        "signed char" | "int8" | "int8_t" => DType::I8,
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => DType::U8,
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => {
            DType::I16
        }
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => DType::U16,
        "int" | "signed int" | "int32" | "int32_t" => DType::I32,
        "uint" | "unsigned int" | "uint32" | "uint32_t" => DType::U32,
        "float" => DType::F32,
        "double" => DType::F64,
        _ => return None,
    })
}

fn type_name(t: DType) -> &'static str {
    match t {
        DType::I8 => "int8",
        DType::U8 => "uint8",
        DType::I16 => "int16",
        DType::U16 => "uint16",
        DType::I32 => "int32",
        DType::U32 => "uint32",
        DType::F32 => "float",
        DType::F64 => "double",
    }
}

fn parse_vector(path: &Path, s: &str) -> Result<Option<[f64; 3]>, InputError> {
    let s = s.trim();
    if s == "none" {
        return Ok(None);
    }
    let inner = s.strip_prefix('(').and_then(|s| s.strip_suffix(')'));
    let bad = || InputError::format(path, format!("cannot parse vector {s:?}"));
    let v: Vec<f64> = inner
        .ok_or_else(bad)?
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    if v.len() != 3 {
        return Err(InputError::format(path, format!("vector {s:?} is not 3-D")));
    }
    Ok(Some([v[0], v[1], v[2]]))
}

/// The longest header read: a NRRD header is a few hundred bytes.
const MAX_HEADER: usize = 1 << 20;
/// The most bytes `line skip` may pass over.
const MAX_LINE_SKIP: u64 = 16 << 20;
/// The longest ascii sample accepted on average (`-1.2345678901234567e-300`
/// is 24 characters): ascii data longer than this per value is refused
/// unread.
const MAX_ASCII_PER_VALUE: u64 = 64;

volume_reader!(
    "an attached or detached NRRD volume (ascii samples as float32 when packed)",
    " and locates a detached header's data file"
);

fn read_source(path: &Path, src: &mut Source) -> Result<PackedVolume, InputError> {
    let len = src.len();
    let head = src.read_at(path, 0, (len as usize).min(MAX_HEADER))?;
    let bytes: &[u8] = &head;
    if !bytes.starts_with(b"NRRD000") {
        return Err(InputError::not_format(
            path,
            "not a NRRD file (no NRRD000x magic)",
        ));
    }
    // header: lines up to the first empty line (or the end of a detached header)
    let mut fields: HashMap<String, String> = HashMap::new();
    let mut pos = 0;
    let mut first = true;
    let mut ended = false;
    while pos < bytes.len() {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|e| pos + e)
            .unwrap_or(bytes.len());
        let line = String::from_utf8_lossy(&bytes[pos..end])
            .trim_end_matches('\r')
            .to_string();
        pos = (end + 1).min(bytes.len());
        if first {
            first = false;
            continue;
        }
        if line.is_empty() {
            ended = true;
            break;
        }
        if line.starts_with('#') || line.contains(":=") {
            continue;
        }
        let Some((k, v)) = line.split_once(':') else {
            return Err(InputError::format(
                path,
                format!("bad header line {line:?}"),
            ));
        };
        fields.insert(k.trim().to_lowercase(), v.trim().to_string());
    }
    if !ended && (bytes.len() as u64) < len {
        return Err(InputError::format(
            path,
            format!("no blank line ends the header within its first {MAX_HEADER} bytes"),
        ));
    }
    let data_start = pos as u64;
    drop(head);
    let get = |k: &str| fields.get(k).map(|s| s.as_str());
    let need = |k: &str| {
        get(k).ok_or_else(|| {
            InputError::format(path, format!("header lacks the required field '{k}'"))
        })
    };

    let ty_s = need("type")?;
    let dtype = nrrd_type(ty_s)
        .ok_or_else(|| InputError::format(path, format!("unknown type {ty_s:?}")))?;
    let dim: usize = need("dimension")?
        .parse()
        .map_err(|_| InputError::format(path, "bad dimension"))?;
    if dim != 3 {
        return Err(InputError::unsupported(
            path,
            format!("only 3-D scalar volumes are supported (dimension {dim})"),
        ));
    }
    let sizes: Vec<usize> = need("sizes")?
        .split_whitespace()
        .map(|s| s.parse())
        .collect::<Result<_, _>>()
        .map_err(|_| InputError::format(path, "bad sizes"))?;
    if sizes.len() != 3 {
        return Err(InputError::format(
            path,
            format!("sizes has {} entries for dimension 3", sizes.len()),
        ));
    }
    let dims = [sizes[0], sizes[1], sizes[2]];
    let big_endian = match get("endian") {
        Some("big") => true,
        Some("little") | None => false,
        Some(e) => return Err(InputError::format(path, format!("unknown endian {e:?}"))),
    };
    let encoding = need("encoding")?.to_lowercase();

    let mut signed = [1.0f64; 3];
    let mut origin = [0.0f64; 3];
    if let Some(dirs) = get("space directions") {
        let parts: Vec<&str> = dirs.split_whitespace().collect();
        // vectors may contain spaces after commas: rejoin on ')'
        let joined: String = parts.join("");
        let vecs: Vec<String> = joined
            .split_inclusive(')')
            .map(|s| s.to_string())
            .filter(|s| !s.is_empty())
            .collect();
        let mut cols = [[0.0; 3]; 3];
        if vecs.len() != 3 {
            return Err(InputError::format(
                path,
                format!("space directions {dirs:?} needs 3 vectors"),
            ));
        }
        for a in 0..3 {
            cols[a] = parse_vector(path, &vecs[a])?.ok_or_else(|| {
                InputError::format(path, "space direction 'none' on a spatial axis")
            })?;
        }
        signed = axis_aligned(path, cols)?;
    } else if let Some(sp) = get("spacings") {
        let v: Vec<f64> = sp
            .split_whitespace()
            .map(|s| s.parse())
            .collect::<Result<_, _>>()
            .map_err(|_| InputError::format(path, format!("bad spacings {sp:?}")))?;
        if v.len() != 3 {
            return Err(InputError::format(
                path,
                format!("spacings {sp:?} needs 3 values"),
            ));
        }
        // a negative spacing flips its axis, like a negative space direction
        if v.iter().any(|x| !x.is_finite() || *x == 0.0) {
            return Err(InputError::geometry(
                path,
                format!("spacings {sp:?}: every spacing must be finite and non-zero"),
            ));
        }
        signed = [v[0], v[1], v[2]];
    }
    if let Some(o) = get("space origin") {
        origin = parse_vector(path, o)?.unwrap_or([0.0; 3]);
        if origin.iter().any(|x| !x.is_finite()) {
            return Err(InputError::geometry(
                path,
                format!("space origin {o:?} is not finite"),
            ));
        }
    }

    // the count now, the memory once the data's bytes are known (a raw
    // file too short for its dims is truncated, whatever memory they need)
    let count = crate::voxel_count(path, dims)?;
    let want = count * dtype.size();

    // where the data is: after the header, or in the detached data file
    let mut detached: Source<'_>;
    let (data_path, dsrc, base): (PathBuf, &mut Source, u64) =
        match get("data file").or(get("datafile")) {
            Some(f) => {
                if f.starts_with("LIST") || f.contains('%') {
                    return Err(InputError::unsupported(
                        path,
                        format!("multi-file data {f:?} is not supported"),
                    ));
                }
                let p = if Path::new(f).is_absolute() {
                    PathBuf::from(f)
                } else {
                    path.parent().unwrap_or(Path::new(".")).join(f)
                };
                detached = Source::open(&p).map_err(|e| {
                    InputError::new(
                        &p,
                        InputErrorKind::DataFile {
                            header: path.to_path_buf(),
                            inner: Box::new(e.kind),
                        },
                    )
                })?;
                (p, &mut detached, 0)
            }
            None => {
                if !ended {
                    return Err(InputError::format(
                        path,
                        "header has no data file and no blank line before attached data",
                    ));
                }
                (path.to_path_buf(), src, data_start)
            }
        };
    let mut base = base.min(dsrc.len());
    if let Some(ls) = get("line skip").or(get("lineskip")) {
        let n: u64 = ls.parse().map_err(|_| {
            InputError::format(
                path,
                format!("line skip {ls:?} is not a whole number of lines (0 or more)"),
            )
        })?;
        base = skip_lines(&data_path, dsrc, base, n)?;
    }
    let byte_skip: i64 = match get("byte skip").or(get("byteskip")) {
        None => 0,
        Some(s) => match s.parse::<i64>() {
            Ok(b) if b >= -1 => b,
            _ => {
                return Err(InputError::format(
                    path,
                    format!("byte skip {s:?} must be a whole number of bytes, or -1 (raw data at the end of the file)"),
                ))
            }
        },
    };
    let remaining = dsrc.len() - base;
    crate::check_dims_stored(
        path,
        dims,
        dtype.size(),
        (encoding == "raw").then_some(remaining),
    )?;

    // the samples as stored, and how: type and byte order
    let (bytes, stored, big) = match encoding.as_str() {
        "raw" => {
            let off = if byte_skip == -1 {
                if remaining < want as u64 {
                    return Err(truncated(&data_path, want as u64, remaining));
                }
                dsrc.len() - want as u64
            } else {
                let skip = byte_skip as u64;
                let need = want as u64 + skip;
                if remaining < need {
                    return Err(truncated(&data_path, need, remaining));
                }
                if remaining > need {
                    return Err(InputError::format(
                        &data_path,
                        format!(
                            "data holds {} bytes but the header's sizes and type describe {want}",
                            remaining - skip
                        ),
                    ));
                }
                base + skip
            };
            let body = dsrc.read_at(&data_path, off, want)?.into_owned();
            (body, dtype, big_endian)
        }
        "gzip" | "gz" => {
            if byte_skip == -1 {
                return Err(InputError::format(
                    path,
                    "byte skip -1 (data at the end of the file) cannot be used with gzip encoding",
                ));
            }
            // a byte skip counts decompressed bytes
            let skip = byte_skip as u64;
            check_gzip_size(&data_path, remaining, want as u64 + skip)?;
            let raw = gunzip_skip_exact(&data_path, dsrc.reader(&data_path, base)?, skip, want)?;
            (raw, dtype, big_endian)
        }
        "ascii" | "text" | "txt" => {
            if byte_skip != 0 {
                return Err(InputError::format(
                    path,
                    format!("byte skip {byte_skip} cannot be used with ascii encoding"),
                ));
            }
            let most = count as u64 * MAX_ASCII_PER_VALUE + 4096;
            if remaining > most {
                return Err(InputError::format(
                    &data_path,
                    format!(
                        "ascii data of {remaining} bytes is far longer than {count} values need"
                    ),
                ));
            }
            let bytes = dsrc.read_at(&data_path, base, remaining as usize)?;
            let text = std::str::from_utf8(&bytes)
                .map_err(|_| InputError::format(&data_path, "ascii data is not text"))?;
            let mut data: Vec<f32> = Vec::with_capacity(count.min(text.len() / 2 + 1));
            for tok in text.split_whitespace() {
                if data.len() == count {
                    return Err(InputError::format(
                        &data_path,
                        format!("ascii data holds more than the {count} values of the header"),
                    ));
                }
                let v = tok.parse::<f64>().map_err(|_| {
                    InputError::format(&data_path, format!("bad ascii value {tok:?}"))
                })?;
                // the header's type bounds the values (NaN stays: missing)
                let (lo, hi) = dtype.value_limits();
                let whole = !matches!(dtype, DType::F32 | DType::F64);
                if v.is_finite() && (v < lo || v > hi || (whole && v.fract() != 0.0)) {
                    return Err(InputError::format(
                        &data_path,
                        format!(
                            "ascii value {tok:?} does not fit the header's type {}",
                            dtype.short()
                        ),
                    ));
                }
                data.push(v as f32);
            }
            if data.len() < count {
                return Err(InputError::truncated(
                    &data_path,
                    format!("ascii data ends after {} of {count} values", data.len()),
                ));
            }
            let le: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
            (le, DType::F32, false)
        }
        e => {
            return Err(InputError::unsupported(
                path,
                format!("unsupported encoding {e:?} (use raw, gzip or ascii)"),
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
    crate::finish_volume(path, &data_path, vol, signed)
}

/// Passes over `n` lines from `off`; returns the offset after them.
fn skip_lines(path: &Path, src: &mut Source, off: u64, n: u64) -> Result<u64, InputError> {
    if n == 0 {
        return Ok(off);
    }
    let left = src.len() - off;
    if n > left {
        return Err(InputError::format(
            path,
            format!("line skip {n} is more lines than the {left} bytes of data hold"),
        ));
    }
    let mut r = std::io::Read::take(src.reader(path, off)?, MAX_LINE_SKIP.min(left));
    let mut buf = [0u8; 8192];
    let (mut seen, mut lines) = (0u64, 0u64);
    loop {
        let k = std::io::Read::read(&mut r, &mut buf).map_err(|e| InputError::io(path, e))?;
        if k == 0 {
            return Err(InputError::format(
                path,
                if seen == left {
                    format!("line skip {n} goes past the end of the data ({lines} lines)")
                } else {
                    format!("line skip {n}: the lines are longer than {MAX_LINE_SKIP} bytes")
                },
            ));
        }
        for (i, &b) in buf[..k].iter().enumerate() {
            if b == b'\n' {
                lines += 1;
                if lines == n {
                    return Ok(off + seen + i as u64 + 1);
                }
            }
        }
        seen += k as u64;
    }
}

fn truncated(path: &Path, want: u64, got: u64) -> InputError {
    InputError::truncated(
        path,
        format!("truncated: the header describes {want} bytes of data, the file has {got}"),
    )
}

/// How [`write()`] stores the samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    Raw,
    Gzip,
}

/// Writes an attached NRRD with `space directions` and `space origin`
/// (or, when `detached_data` is given, a `.nhdr` header plus that data file).
pub fn write(
    path: &Path,
    vol: &Volume,
    dtype: DType,
    encoding: Encoding,
    big_endian: bool,
    detached_data: Option<&Path>,
) -> Result<(), crate::WriteError> {
    let mut body = Vec::with_capacity(vol.len() * dtype.size());
    for &v in &vol.data {
        dtype.encode(v, big_endian, &mut body);
    }
    if encoding == Encoding::Gzip {
        use std::io::Write;
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        enc.write_all(&body)
            .and_then(|_| enc.finish())
            .map(|b| body = b)
            .map_err(|e| crate::WriteError::io(path, e))?;
    }
    let [sx, sy, sz] = vol.spacing;
    let [ox, oy, oz] = vol.origin;
    let mut header = format!(
        "NRRD0004\n# written by pss\ntype: {}\ndimension: 3\nspace: 3D-right-handed\nsizes: {} {} {}\nspace directions: ({sx},0,0) (0,{sy},0) (0,0,{sz})\nspace origin: ({ox},{oy},{oz})\nendian: {}\nencoding: {}\n",
        type_name(dtype),
        vol.dims[0],
        vol.dims[1],
        vol.dims[2],
        if big_endian { "big" } else { "little" },
        if encoding == Encoding::Gzip { "gzip" } else { "raw" },
    );
    if let Some(d) = detached_data {
        let rel = d.file_name().unwrap().to_string_lossy();
        header.push_str(&format!("data file: {rel}\n"));
        crate::atomic::write_atomic(d, |w| std::io::Write::write_all(w, &body))?;
        crate::atomic::write_atomic(path, |w| std::io::Write::write_all(w, header.as_bytes()))
    } else {
        header.push('\n');
        crate::atomic::write_atomic(path, |w| {
            std::io::Write::write_all(w, header.as_bytes())?;
            std::io::Write::write_all(w, &body)
        })
    }
}
