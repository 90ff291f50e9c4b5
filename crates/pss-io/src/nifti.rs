//! NIfTI-1 single files (`.nii`, `.nii.gz`, magic `n+1`), either byte order.
//!
//! Geometry: the sform (`srow_*`) when `sform_code > 0`, else the qform
//! (quaternion, `qoffset_*`, `pixdim`, `qfac`) when `qform_code > 0`, else
//! `pixdim` spacing at origin 0: nibabel's order of preference. Only
//! axis-aligned matrices are accepted; negative axes are flipped so that the
//! spacing is positive and world positions stay the same. Values are scaled
//! by `scl_slope`/`scl_inter` when the slope is non-zero and finite.
//!
//! Checked before use: `vox_offset` (finite, whole, >= 352, and with the data
//! inside the file, or inside what the gzip stream can inflate to; a `.gz`
//! is inflated no further than the data's end, plus one byte to tell extra
//! data); `pixdim[1..3]` where it is the voxel size (qform, or no form):
//! positive and finite, as nibabel requires; origins finite.

use crate::{
    axis_aligned, check_geometry, check_gzip_size, check_samples, gunzip_skip_exact,
    normalise_axes, show, InputError, Source,
};
use pss_core::{DType, PackedVolume, Volume};
use std::path::Path;

const HDR: usize = 348;
/// The first byte data may start at: the header and its extension flag.
const MIN_OFFSET: usize = 352;

fn dtype_of(code: i16) -> Option<DType> {
    Some(match code {
        2 => DType::U8,
        4 => DType::I16,
        8 => DType::I32,
        16 => DType::F32,
        64 => DType::F64,
        256 => DType::I8,
        512 => DType::U16,
        768 => DType::U32,
        _ => return None,
    })
}

fn code_of(t: DType) -> i16 {
    match t {
        DType::U8 => 2,
        DType::I16 => 4,
        DType::I32 => 8,
        DType::F32 => 16,
        DType::F64 => 64,
        DType::I8 => 256,
        DType::U16 => 512,
        DType::U32 => 768,
    }
}

struct Hdr<'a> {
    b: &'a [u8],
    big: bool,
}

impl Hdr<'_> {
    fn i16(&self, o: usize) -> i16 {
        let a = [self.b[o], self.b[o + 1]];
        if self.big {
            i16::from_be_bytes(a)
        } else {
            i16::from_le_bytes(a)
        }
    }
    fn i32(&self, o: usize) -> i32 {
        let a: [u8; 4] = self.b[o..o + 4].try_into().unwrap();
        if self.big {
            i32::from_be_bytes(a)
        } else {
            i32::from_le_bytes(a)
        }
    }
    fn f32(&self, o: usize) -> f64 {
        let a: [u8; 4] = self.b[o..o + 4].try_into().unwrap();
        (if self.big {
            f32::from_be_bytes(a)
        } else {
            f32::from_le_bytes(a)
        }) as f64
    }
}

volume_reader!(
    "a NIfTI-1 volume",
    " (`.nii` or `.nii.gz`, told by the magic)"
);

fn read_source(path: &Path, src: &mut Source) -> Result<PackedVolume, InputError> {
    let len = src.len();
    let gz = src
        .read_at(path, 0, (len as usize).min(2))?
        .starts_with(&[0x1f, 0x8b]);
    // the header first (decompressing only its 348 bytes), then the sizes it gives
    let head: Vec<u8> = if gz {
        use std::io::Read;
        let mut h = vec![0u8; HDR];
        flate2::read::MultiGzDecoder::new(src.reader(path, 0)?)
            .read_exact(&mut h)
            .map_err(|e| {
                if e.kind() == std::io::ErrorKind::UnexpectedEof {
                    InputError::truncated(path, "gzip stream ends early, inside the NIfTI header")
                } else {
                    InputError::corrupt(path, "gzip data in the NIfTI header", e)
                }
            })?;
        h
    } else {
        if len < HDR as u64 {
            return Err(InputError::truncated(
                path,
                format!("truncated: {len} bytes, a NIfTI-1 header needs 348"),
            ));
        }
        src.read_at(path, 0, HDR)?.into_owned()
    };
    let big = match (
        i32::from_le_bytes(head[0..4].try_into().unwrap()),
        i32::from_be_bytes(head[0..4].try_into().unwrap()),
    ) {
        (348, _) => false,
        (_, 348) => true,
        _ => {
            return Err(InputError::not_format(
                path,
                "not a NIfTI-1 file (sizeof_hdr is not 348)",
            ))
        }
    };
    let h = Hdr { b: &head, big };
    match &head[344..348] {
        b"n+1\0" => {}
        b"ni1\0" => {
            return Err(InputError::unsupported(
                path,
                "NIfTI-1 pairs (.hdr/.img) are not supported; convert to a single .nii",
            ))
        }
        m => {
            return Err(InputError::not_format(
                path,
                format!("bad NIfTI-1 magic {m:?}"),
            ))
        }
    }
    let ndim = h.i16(40);
    let d: Vec<i64> = (0..7).map(|i| h.i16(42 + 2 * i) as i64).collect();
    if !(3..=7).contains(&ndim) || d[3..ndim as usize].iter().any(|&x| x != 1) {
        return Err(InputError::unsupported(
            path,
            format!(
                "only 3-D scalar volumes are supported (dim = {:?})",
                &d[..ndim.clamp(0, 7) as usize]
            ),
        ));
    }
    if d[..3].iter().any(|&x| x <= 0) {
        return Err(InputError::format(
            path,
            format!("bad dims {}x{}x{}", d[0], d[1], d[2]),
        ));
    }
    let dims = [d[0] as usize, d[1] as usize, d[2] as usize];
    let code = h.i16(70);
    let dtype = dtype_of(code).ok_or_else(|| {
        InputError::unsupported(path, format!("unsupported NIfTI datatype code {code}"))
    })?;
    let pixdim: Vec<f64> = (0..8).map(|i| h.f32(76 + 4 * i)).collect();
    // vox_offset: a whole number of bytes past the header and its 4-byte
    // extension flag (a float in the header, so checked before any use)
    let vox_offset = h.f32(108);
    if !(vox_offset.is_finite() && vox_offset >= MIN_OFFSET as f64 && vox_offset.fract() == 0.0) {
        return Err(InputError::format(
            path,
            format!(
                "bad vox_offset {} (the data's offset must be a whole number of bytes, at least {MIN_OFFSET})",
                show(vox_offset)
            ),
        ));
    }
    let (slope, inter) = (h.f32(112), h.f32(116));
    let qform_code = h.i16(252);
    let sform_code = h.i16(254);

    let stored = (!gz).then(|| len.saturating_sub(vox_offset.max(0.0) as u64));
    let count = crate::check_dims_stored(path, dims, dtype.size(), stored)?;
    let want = count * dtype.size();
    let end = vox_offset + want as f64;
    let body = if gz {
        if end > len as f64 * 1032.0 + 1024.0 {
            return Err(InputError::format(
                path,
                format!(
                    "vox_offset {} plus the {want} bytes of data the header describes is more than {len} bytes of gzip data can inflate to",
                    show(vox_offset)
                ),
            ));
        }
        let start = vox_offset as u64;
        check_gzip_size(path, len, start + want as u64)?;
        gunzip_skip_exact(path, src.reader(path, 0)?, start, want)?
    } else {
        if end > len as f64 {
            return Err(InputError::truncated(
                path,
                format!(
                    "truncated: vox_offset {} plus the {want} bytes of data the header describes is more than the file's {len} bytes",
                    show(vox_offset)
                ),
            ));
        }
        src.read_at(path, vox_offset as u64, want)?.into_owned()
    };
    // scaling as nibabel: none when the slope is 0 or not finite; a finite
    // slope with an intercept that is not is refused
    let scale = (slope != 0.0 && slope.is_finite() && (slope != 1.0 || inter != 0.0))
        .then_some((slope, inter));
    if scale.is_some() && !inter.is_finite() {
        return Err(InputError::format(
            path,
            format!("scl_slope {slope} with scl_inter {inter}, which is not finite"),
        ));
    }
    let mut vol = PackedVolume {
        dims,
        spacing: [1.0; 3],
        origin: [0.0; 3],
        dtype,
        stored: dtype,
        big_endian: big,
        scale,
        bytes: body,
    };
    check_samples(path, &vol)?;

    // pixdim where it is the voxel size (the qform, or no form at all):
    // positive and finite, as nibabel requires ("pixdims[1,2,3] should be
    // positive"); the NIfTI reference library's silent 1 is not taken
    let spacing_of = |i: usize, what: &str| {
        let v = pixdim[i];
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(InputError::geometry(
                path,
                format!(
                    "pixdim[{i}] = {v} {} ({what} uses pixdim as the voxel size, which must be positive and finite)",
                    if v < 0.0 { "is negative" } else { "is zero or not finite" }
                ),
            ))
        }
    };
    let (signed, origin) = if sform_code > 0 {
        let rows: Vec<[f64; 4]> = (0..3)
            .map(|r| [0, 1, 2, 3].map(|c| h.f32(280 + 16 * r + 4 * c)))
            .collect();
        let cols = [0, 1, 2].map(|c| [rows[0][c], rows[1][c], rows[2][c]]);
        (
            axis_aligned(path, cols)?,
            [rows[0][3], rows[1][3], rows[2][3]],
        )
    } else if qform_code > 0 {
        let (b, c, dq) = (h.f32(256), h.f32(260), h.f32(264));
        let a = (1.0 - (b * b + c * c + dq * dq)).max(0.0).sqrt();
        let r = [
            [
                a * a + b * b - c * c - dq * dq,
                2.0 * (b * c - a * dq),
                2.0 * (b * dq + a * c),
            ],
            [
                2.0 * (b * c + a * dq),
                a * a + c * c - b * b - dq * dq,
                2.0 * (c * dq - a * b),
            ],
            [
                2.0 * (b * dq - a * c),
                2.0 * (c * dq + a * b),
                a * a + dq * dq - c * c - b * b,
            ],
        ];
        let qfac = if pixdim[0] < 0.0 { -1.0 } else { 1.0 };
        let s = [
            spacing_of(1, "the qform")?,
            spacing_of(2, "the qform")?,
            qfac * spacing_of(3, "the qform")?,
        ];
        let cols = [0, 1, 2].map(|col| [0, 1, 2].map(|row| r[row][col] * s[col]));
        (
            axis_aligned(path, cols)?,
            [h.f32(268), h.f32(272), h.f32(276)],
        )
    } else {
        let what = "with no sform or qform, the geometry";
        (
            [
                spacing_of(1, what)?,
                spacing_of(2, what)?,
                spacing_of(3, what)?,
            ],
            [0.0; 3],
        )
    };
    if origin.iter().any(|o| !o.is_finite()) {
        return Err(InputError::geometry(
            path,
            format!(
                "origin {origin:?} ({}) is not finite",
                if sform_code > 0 {
                    "srow_x/y/z[3]"
                } else {
                    "qoffset_x/y/z"
                }
            ),
        ));
    }
    let _ = h.i32(0);
    vol.origin = origin;
    normalise_axes(&mut vol, signed);
    check_geometry(path, &vol)?;
    Ok(vol)
}

/// Writes a single-file NIfTI-1 (`.nii`, or gzip when the name ends in `.gz`)
/// with an axis-aligned sform; used by `pss synth` and the reader tests.
pub fn write(
    path: &Path,
    vol: &Volume,
    dtype: DType,
    big_endian: bool,
) -> Result<(), crate::WriteError> {
    let mut h = vec![0u8; 352];
    let put_i16 = |h: &mut Vec<u8>, o: usize, v: i16| {
        h[o..o + 2].copy_from_slice(&if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        })
    };
    let put_i32 = |h: &mut Vec<u8>, o: usize, v: i32| {
        h[o..o + 4].copy_from_slice(&if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        })
    };
    let put_f32 = |h: &mut Vec<u8>, o: usize, v: f64| {
        let v = v as f32;
        h[o..o + 4].copy_from_slice(&if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        })
    };
    put_i32(&mut h, 0, 348);
    put_i16(&mut h, 40, 3);
    for a in 0..3 {
        put_i16(&mut h, 42 + 2 * a, vol.dims[a] as i16);
    }
    for a in 3..7 {
        put_i16(&mut h, 42 + 2 * a, 1);
    }
    put_i16(&mut h, 70, code_of(dtype));
    put_i16(&mut h, 72, (8 * dtype.size()) as i16);
    put_f32(&mut h, 76, 1.0);
    for a in 0..3 {
        put_f32(&mut h, 80 + 4 * a, vol.spacing[a]);
    }
    put_f32(&mut h, 108, 352.0);
    put_f32(&mut h, 112, 1.0);
    put_i16(&mut h, 254, 1);
    for r in 0..3 {
        put_f32(&mut h, 280 + 16 * r + 4 * r, vol.spacing[r]);
        put_f32(&mut h, 280 + 16 * r + 12, vol.origin[r]);
    }
    h[344..348].copy_from_slice(b"n+1\0");
    for &v in &vol.data {
        dtype.encode(v, big_endian, &mut h);
    }
    let gz = path.to_string_lossy().ends_with(".gz");
    crate::atomic::write_atomic(path, |w| {
        if gz {
            let mut enc = flate2::write::GzEncoder::new(w, flate2::Compression::fast());
            std::io::Write::write_all(&mut enc, &h)?;
            enc.finish().map(|_| ())
        } else {
            std::io::Write::write_all(w, &h)
        }
    })
}
