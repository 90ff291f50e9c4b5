//! Headerless raw volumes: described by flags, or by a file name such as
//! `engine_256x256x128_uint8.raw` (dims `NxNxN` and a type token, in any
//! order among the `_`-separated parts). `.gz` is decompressed.
//!
//! The file's length (from its metadata; regular files only) must be the
//! samples' size exactly, checked before reading; a gzip file is inflated
//! no further than the samples' size plus one byte.

use crate::{
    check_geometry, check_gzip_size, check_samples, gunzip_skip_exact, InputError, Source,
};
use pss_core::{DType, PackedVolume, Volume};
use std::path::Path;

/// What the raw reader needs to know; flags override the file name.
#[derive(Clone, Debug, Default)]
pub struct RawOptions {
    pub dims: Option<[usize; 3]>,
    pub dtype: Option<DType>,
    pub spacing: Option<[f64; 3]>,
    pub origin: Option<[f64; 3]>,
    pub big_endian: bool,
}

/// Dims and type from a name like `engine_256x256x128_uint8.raw` (words
/// split by `_`, `-` or spaces; `x` or `X` between the dims).
pub fn from_name(path: &Path) -> (Option<[usize; 3]>, Option<DType>) {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let stem = name.split('.').next().unwrap_or("");
    let mut dims = None;
    let mut dtype = None;
    for tok in stem.split(['_', '-', ' ']) {
        let parts: Vec<&str> = tok.split(['x', 'X']).collect();
        if parts.len() == 3 {
            if let (Ok(a), Ok(b), Ok(c)) = (parts[0].parse(), parts[1].parse(), parts[2].parse()) {
                dims = Some([a, b, c]);
                continue;
            }
        }
        if let Some(t) = DType::parse(tok) {
            dtype = Some(t);
        }
    }
    (dims, dtype)
}

/// Reads a raw volume.
pub fn read(path: &Path, opts: &RawOptions) -> Result<Volume, InputError> {
    Ok(read_packed(path, opts)?.decode())
}

/// [`read`], the samples left as stored.
pub fn read_packed(path: &Path, opts: &RawOptions) -> Result<PackedVolume, InputError> {
    read_source(path, &mut Source::open(path)?, opts)
}

/// [`read`] from bytes in memory; `path` names them (and gives dims and
/// type when `opts` does not).
pub fn read_bytes(path: &Path, bytes: &[u8], opts: &RawOptions) -> Result<Volume, InputError> {
    Ok(read_source(path, &mut Source::Bytes(bytes), opts)?.decode())
}

fn read_source(
    path: &Path,
    src: &mut Source,
    opts: &RawOptions,
) -> Result<PackedVolume, InputError> {
    let (name_dims, name_type) = from_name(path);
    let dims = opts.dims.or(name_dims).ok_or_else(|| {
        InputError::not_format(
            path,
            "unknown format: not .nrrd/.nhdr/.nii/.nii.gz/.mha/.mhd/.vti/.vtk/.tif/.tiff/DICOM, and no dims for a raw volume (give --dims X,Y,Z --dtype T, or a name like vol_256x256x128_uint8.raw)",
        )
    })?;
    let dtype = opts.dtype.or(name_type).ok_or_else(|| {
        InputError::format(
            path,
            "raw volume without a sample type (give --dtype u8|i8|u16|i16|u32|i32|f32|f64)",
        )
    })?;
    let spacing = opts.spacing.unwrap_or([1.0; 3]);
    if spacing.iter().any(|s| !s.is_finite() || *s <= 0.0) {
        return Err(InputError::geometry(
            path,
            format!("spacing {spacing:?} must be finite and positive"),
        ));
    }
    let origin = opts.origin.unwrap_or([0.0; 3]);
    if origin.iter().any(|o| !o.is_finite()) {
        return Err(InputError::geometry(
            path,
            format!("origin {origin:?} is not finite"),
        ));
    }
    let len = src.len();
    let gz = src
        .read_at(path, 0, (len as usize).min(2))?
        .starts_with(&[0x1f, 0x8b]);
    let count = crate::check_dims_stored(path, dims, dtype.size(), (!gz).then_some(len))?;
    let want = count * dtype.size();
    let body = if gz {
        check_gzip_size(path, len, want as u64)?;
        gunzip_skip_exact(path, src.reader(path, 0)?, 0, want)?
    } else {
        // the file's size from its metadata: a file of the wrong size is not read
        if len != want as u64 {
            return Err(InputError::format(
                path,
                format!(
                    "the file is {len} bytes, but {}x{}x{} {} samples need {want}",
                    dims[0],
                    dims[1],
                    dims[2],
                    dtype.short()
                ),
            ));
        }
        src.read_at(path, 0, want)?.into_owned()
    };
    let vol = PackedVolume {
        dims,
        spacing,
        origin,
        dtype,
        stored: dtype,
        big_endian: opts.big_endian,
        scale: None,
        bytes: body,
    };
    check_samples(path, &vol)?;
    check_geometry(path, &vol)?;
    Ok(vol)
}

#[cfg(test)]
mod name_tests {
    use super::*;

    #[test]
    fn dims_and_type_come_from_the_name_however_it_is_spelt() {
        for name in [
            "engine_256x256x128_uint8.raw",
            "engine 256x256x128 uint8.raw",
            "engine-256X256X128-uint8.raw",
        ] {
            let (dims, dtype) = from_name(Path::new(name));
            assert_eq!(dims, Some([256, 256, 128]), "{name}");
            assert_eq!(dtype, Some(DType::U8), "{name}");
        }
        assert_eq!(from_name(Path::new("vol.bin")), (None, None));
    }
}
