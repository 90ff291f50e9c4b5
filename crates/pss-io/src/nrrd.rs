//! NRRD (teem.sourceforge.net/nrrd/format.html): attached `.nrrd` and
//! detached `.nhdr` headers; encodings raw, gzip and ascii; 3-D scalar volumes;
//! `spacings` or axis-aligned `space directions`; `space origin`.

use crate::{axis_aligned, check_dims, gunzip_exact, normalise_axes, InputError};
use pss_core::{DType, Volume};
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
    let bad = || InputError::new(path, format!("cannot parse vector {s:?}"));
    let v: Vec<f64> = inner
        .ok_or_else(bad)?
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    if v.len() != 3 {
        return Err(InputError::new(path, format!("vector {s:?} is not 3-D")));
    }
    Ok(Some([v[0], v[1], v[2]]))
}

/// Reads an attached or detached NRRD volume.
pub fn read(path: &Path) -> Result<Volume, InputError> {
    let bytes =
        std::fs::read(path).map_err(|e| InputError::new(path, format!("cannot read: {e}")))?;
    if !bytes.starts_with(b"NRRD000") {
        return Err(InputError::new(path, "not a NRRD file (no NRRD000x magic)"));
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
            return Err(InputError::new(path, format!("bad header line {line:?}")));
        };
        fields.insert(k.trim().to_lowercase(), v.trim().to_string());
    }
    let get = |k: &str| fields.get(k).map(|s| s.as_str());
    let need = |k: &str| {
        get(k)
            .ok_or_else(|| InputError::new(path, format!("header lacks the required field '{k}'")))
    };

    let ty_s = need("type")?;
    let dtype =
        nrrd_type(ty_s).ok_or_else(|| InputError::new(path, format!("unknown type {ty_s:?}")))?;
    let dim: usize = need("dimension")?
        .parse()
        .map_err(|_| InputError::new(path, "bad dimension"))?;
    if dim != 3 {
        return Err(InputError::new(
            path,
            format!("only 3-D scalar volumes are supported (dimension {dim})"),
        ));
    }
    let sizes: Vec<usize> = need("sizes")?
        .split_whitespace()
        .map(|s| s.parse())
        .collect::<Result<_, _>>()
        .map_err(|_| InputError::new(path, "bad sizes"))?;
    if sizes.len() != 3 {
        return Err(InputError::new(
            path,
            format!("sizes has {} entries for dimension 3", sizes.len()),
        ));
    }
    let dims = [sizes[0], sizes[1], sizes[2]];
    let big_endian = match get("endian") {
        Some("big") => true,
        Some("little") | None => false,
        Some(e) => return Err(InputError::new(path, format!("unknown endian {e:?}"))),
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
            return Err(InputError::new(
                path,
                format!("space directions {dirs:?} needs 3 vectors"),
            ));
        }
        for a in 0..3 {
            cols[a] = parse_vector(path, &vecs[a])?
                .ok_or_else(|| InputError::new(path, "space direction 'none' on a spatial axis"))?;
        }
        signed = axis_aligned(path, cols)?;
    } else if let Some(sp) = get("spacings") {
        let v: Vec<f64> = sp
            .split_whitespace()
            .map(|s| s.parse())
            .collect::<Result<_, _>>()
            .map_err(|_| InputError::new(path, format!("bad spacings {sp:?}")))?;
        if v.len() != 3 {
            return Err(InputError::new(
                path,
                format!("spacings {sp:?} needs 3 values"),
            ));
        }
        for a in 0..3 {
            signed[a] = if v[a].is_finite() && v[a] != 0.0 {
                v[a]
            } else {
                1.0
            };
        }
    }
    if let Some(o) = get("space origin") {
        origin = parse_vector(path, o)?.unwrap_or([0.0; 3]);
    }

    let count = check_dims(path, dims, dtype.size())?;
    let want = count * dtype.size();

    // where the data is: after the header, or in the detached data file
    let (data_path, data_bytes): (PathBuf, Vec<u8>) = match get("data file").or(get("datafile")) {
        Some(f) => {
            if f.starts_with("LIST") || f.contains('%') {
                return Err(InputError::new(
                    path,
                    format!("multi-file data {f:?} is not supported"),
                ));
            }
            let p = if Path::new(f).is_absolute() {
                PathBuf::from(f)
            } else {
                path.parent().unwrap_or(Path::new(".")).join(f)
            };
            let b = std::fs::read(&p)
                .map_err(|e| InputError::new(&p, format!("cannot read data file: {e}")))?;
            (p, b)
        }
        None => {
            if !ended {
                return Err(InputError::new(
                    path,
                    "header has no data file and no blank line before attached data",
                ));
            }
            (path.to_path_buf(), bytes[pos..].to_vec())
        }
    };
    let mut data_slice: &[u8] = &data_bytes;
    if let Some(ls) = get("line skip").or(get("lineskip")) {
        let n: usize = ls
            .parse()
            .map_err(|_| InputError::new(path, "bad line skip"))?;
        for _ in 0..n {
            let e = data_slice
                .iter()
                .position(|&b| b == b'\n')
                .ok_or_else(|| InputError::new(&data_path, "line skip past the end of the data"))?;
            data_slice = &data_slice[e + 1..];
        }
    }
    let byte_skip: i64 = get("byte skip")
        .or(get("byteskip"))
        .map(|s| s.parse())
        .transpose()
        .map_err(|_| InputError::new(path, "bad byte skip"))?
        .unwrap_or(0);

    let mut data = Vec::with_capacity(count);
    match encoding.as_str() {
        "raw" => {
            let body = if byte_skip == -1 {
                if data_slice.len() < want {
                    return Err(truncated(&data_path, want, data_slice.len()));
                }
                &data_slice[data_slice.len() - want..]
            } else {
                let skip = byte_skip.max(0) as usize;
                if data_slice.len() < skip {
                    return Err(truncated(&data_path, want + skip, data_slice.len()));
                }
                &data_slice[skip..]
            };
            if body.len() < want {
                return Err(truncated(&data_path, want, body.len()));
            }
            if body.len() > want {
                return Err(InputError::new(
                    &data_path,
                    format!(
                        "data holds {} bytes but the header's sizes and type describe {want}",
                        body.len()
                    ),
                ));
            }
            dtype.decode(body, big_endian, &mut data);
        }
        "gzip" | "gz" => {
            let raw = gunzip_exact(&data_path, data_slice, want)?;
            let skip = byte_skip.max(0) as usize;
            if skip != 0 {
                return Err(InputError::new(
                    path,
                    "byte skip with gzip encoding is not supported",
                ));
            }
            dtype.decode(&raw, big_endian, &mut data);
        }
        "ascii" | "text" | "txt" => {
            let text = std::str::from_utf8(data_slice)
                .map_err(|_| InputError::new(&data_path, "ascii data is not text"))?;
            for tok in text.split_whitespace() {
                if data.len() == count {
                    return Err(InputError::new(
                        &data_path,
                        format!("ascii data holds more than the {count} values of the header"),
                    ));
                }
                data.push(
                    tok.parse::<f64>().map_err(|_| {
                        InputError::new(&data_path, format!("bad ascii value {tok:?}"))
                    })? as f32,
                );
            }
            if data.len() < count {
                return Err(InputError::new(
                    &data_path,
                    format!("ascii data ends after {} of {count} values", data.len()),
                ));
            }
        }
        e => {
            return Err(InputError::new(
                path,
                format!("unsupported encoding {e:?} (use raw, gzip or ascii)"),
            ))
        }
    }
    let mut vol = Volume {
        dims,
        spacing: [1.0; 3],
        origin,
        data,
        dtype,
    };
    normalise_axes(&mut vol, signed);
    Ok(vol)
}

fn truncated(path: &Path, want: usize, got: usize) -> InputError {
    InputError::new(
        path,
        format!("truncated: the header describes {want} bytes of data, the file has {got}"),
    )
}

/// How [`write`] stores the samples.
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
            .map_err(|e| crate::WriteError {
                path: path.to_path_buf(),
                msg: e.to_string(),
            })?;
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
