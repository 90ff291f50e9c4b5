//! Reading volumes and writing points.
//!
//! Readers: [`nrrd`] (attached `.nrrd`, detached `.nhdr`; raw, gzip, ascii),
//! [`nifti`] (NIfTI-1 `.nii`, `.nii.gz`), [`raw`] (headerless, described by
//! flags or by a name like `engine_256x256x128_uint8.raw`). Every error is an
//! [`InputError`] naming the file and the problem; sizes in a header are
//! checked against the data and the available memory before allocating.
//!
//! Writers: [`ply`] (binary splat PLY), [`gltf`] (glTF 2.0 points) and
//! [`preview`] (a shaded PNG of the splats), all through [`atomic`] so a
//! failure leaves no file behind.

pub mod atomic;
pub mod cloud;
pub mod gltf;
pub mod meshio;
pub mod nifti;
pub mod nrrd;
pub mod plot;
pub mod ply;
pub mod preview;
pub mod raw;
pub mod sink;
pub mod text;

use pss_core::Volume;
use std::path::{Path, PathBuf};

/// Bad input: one line naming the file and the problem.
#[derive(Debug, thiserror::Error)]
#[error("{}: {msg}", path.display())]
pub struct InputError {
    pub path: PathBuf,
    pub msg: String,
}

impl InputError {
    pub fn new(path: &Path, msg: impl Into<String>) -> InputError {
        InputError {
            path: path.to_path_buf(),
            msg: msg.into(),
        }
    }
}

/// Any failure to write an output file.
#[derive(Debug, thiserror::Error)]
#[error("{}: {msg}", path.display())]
pub struct WriteError {
    pub path: PathBuf,
    pub msg: String,
}

/// Reads a volume, choosing the reader by the file name: `.nrrd`/`.nhdr`,
/// `.nii`/`.nii.gz`, otherwise raw (flags or a name with dims and type).
pub fn read_volume(path: &Path, raw_opts: &raw::RawOptions) -> Result<Volume, InputError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if !path.exists() {
        return Err(InputError::new(path, "no such file"));
    }
    if raw_opts.dims.is_some() {
        raw::read(path, raw_opts)
    } else if name.ends_with(".nrrd") || name.ends_with(".nhdr") {
        nrrd::read(path)
    } else if name.ends_with(".nii") || name.ends_with(".nii.gz") {
        nifti::read(path)
    } else {
        raw::read(path, raw_opts)
    }
}

/// Bytes this process may still allocate, when the system says: the least
/// of the free memory (`MemAvailable`), what the cgroup's limit leaves
/// (`memory.max` - `memory.current`, or cgroup v1's `limit_in_bytes`), and
/// what the address-space limit (`RLIMIT_AS`, `ulimit -v`) leaves of the
/// process's current size.
pub fn available_memory() -> Option<u64> {
    [mem_available(), cgroup_room(), address_space_room()]
        .into_iter()
        .flatten()
        .min()
}

fn mem_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Room under the memory limit of this process's cgroup (v2, else v1).
fn cgroup_room() -> Option<u64> {
    let read_u64 =
        |p: &str| -> Option<u64> { std::fs::read_to_string(p).ok()?.trim().parse().ok() };
    let own = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    for line in own.lines() {
        let mut parts = line.splitn(3, ':');
        let (_, controllers, path) = (parts.next()?, parts.next()?, parts.next()?);
        if controllers.is_empty() {
            let dir = format!("/sys/fs/cgroup{path}");
            // "max" (no limit) does not parse: no room figure from this level
            if let (Some(max), Some(cur)) = (
                read_u64(&format!("{dir}/memory.max")),
                read_u64(&format!("{dir}/memory.current")),
            ) {
                return Some(max.saturating_sub(cur));
            }
        } else if controllers.split(',').any(|c| c == "memory") {
            let dir = format!("/sys/fs/cgroup/memory{path}");
            if let (Some(max), Some(cur)) = (
                read_u64(&format!("{dir}/memory.limit_in_bytes")),
                read_u64(&format!("{dir}/memory.usage_in_bytes")),
            ) {
                // v1 reports "no limit" as a huge number
                if max < 1 << 60 {
                    return Some(max.saturating_sub(cur));
                }
            }
        }
    }
    None
}

/// Room under `RLIMIT_AS` (address space), from `/proc/self/limits` and the
/// process's `VmSize`.
fn address_space_room() -> Option<u64> {
    let limits = std::fs::read_to_string("/proc/self/limits").ok()?;
    let line = limits
        .lines()
        .find(|l| l.starts_with("Max address space"))?;
    let soft: u64 = line
        .trim_start_matches("Max address space")
        .split_whitespace()
        .next()?
        .parse()
        .ok()?; // "unlimited" does not parse: no limit
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let vm = status.lines().find(|l| l.starts_with("VmSize:"))?;
    let kb: u64 = vm.split_whitespace().nth(1)?.parse().ok()?;
    Some(soft.saturating_sub(kb * 1024))
}

/// Checks that `bytes` more can be allocated (see [`available_memory`]);
/// the error says what needs how much, for a one-line message.
pub fn check_memory(what: &str, bytes: u128) -> Result<(), String> {
    match available_memory() {
        Some(avail) if bytes > avail as u128 => Err(format!(
            "{what} needs {} MiB but only {} MiB of memory is available",
            bytes >> 20,
            avail >> 20
        )),
        _ => Ok(()),
    }
}

/// Checks dims before anything is allocated: the voxel count must not
/// overflow, and the decoded volume (f32) plus the raw samples must fit.
pub fn check_dims(path: &Path, dims: [usize; 3], sample_size: usize) -> Result<usize, InputError> {
    if dims.iter().any(|&d| d == 0) {
        return Err(InputError::new(
            path,
            format!("dims {}x{}x{} contain a zero", dims[0], dims[1], dims[2]),
        ));
    }
    let count = dims[0]
        .checked_mul(dims[1])
        .and_then(|c| c.checked_mul(dims[2]))
        .filter(|c| c.checked_mul(8).is_some())
        .ok_or_else(|| {
            InputError::new(
                path,
                format!(
                    "dims {}x{}x{} overflow the voxel count",
                    dims[0], dims[1], dims[2]
                ),
            )
        })?;
    let need = count as u128 * (4 + sample_size) as u128;
    if let Some(avail) = available_memory() {
        if need > avail as u128 {
            return Err(InputError::new(
                path,
                format!(
                    "dims {}x{}x{} need {} MiB but only {} MiB of memory is available",
                    dims[0],
                    dims[1],
                    dims[2],
                    need >> 20,
                    avail >> 20
                ),
            ));
        }
    }
    Ok(count)
}

/// Reads exactly `want` bytes from a gzip stream, with errors that say
/// whether the stream ended early or holds more than the header says.
pub fn gunzip_exact(path: &Path, compressed: &[u8], want: usize) -> Result<Vec<u8>, InputError> {
    use std::io::Read;
    let mut dec = flate2::read::MultiGzDecoder::new(compressed);
    let mut out = vec![0u8; want];
    let mut got = 0;
    while got < want {
        match dec.read(&mut out[got..]) {
            Ok(0) => {
                return Err(InputError::new(
                    path,
                    format!("gzip stream ends early: {got} of {want} bytes the header describes"),
                ))
            }
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                return Err(InputError::new(
                    path,
                    format!("gzip stream ends early after {got} of {want} bytes"),
                ))
            }
            Err(e) => return Err(InputError::new(path, format!("corrupt gzip data: {e}"))),
        }
    }
    let mut extra = [0u8; 1];
    match dec.read(&mut extra) {
        Ok(0) => Ok(out),
        Ok(_) => Err(InputError::new(
            path,
            format!("gzip data holds more than the {want} bytes the header describes"),
        )),
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => Err(InputError::new(
            path,
            "gzip stream ends early (truncated trailer)",
        )),
        Err(e) => Err(InputError::new(path, format!("corrupt gzip data: {e}"))),
    }
}

/// Makes spacings positive by flipping axes: a column `(-s)` along axis `a`
/// becomes `+s` with the data reversed and the origin moved to the far end.
pub fn normalise_axes(vol: &mut Volume, signed_spacing: [f64; 3]) {
    for a in 0..3 {
        if signed_spacing[a] < 0.0 {
            vol.flip_axis(a);
            vol.origin[a] += (vol.dims[a] - 1) as f64 * signed_spacing[a];
        }
        vol.spacing[a] = signed_spacing[a].abs();
    }
}

/// Checks a 3x3 direction matrix (column `a` = world step of index axis `a`)
/// is axis-aligned; returns the signed spacing per axis.
pub fn axis_aligned(path: &Path, cols: [[f64; 3]; 3]) -> Result<[f64; 3], InputError> {
    let mut out = [0.0; 3];
    for a in 0..3 {
        let c = cols[a];
        let len = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        if !(len > 0.0) || !len.is_finite() {
            return Err(InputError::new(
                path,
                format!("axis {a} has a zero or invalid direction {c:?}"),
            ));
        }
        for b in 0..3 {
            if b != a && c[b].abs() > 1e-6 * len {
                return Err(InputError::new(
                    path,
                    format!("axis {a} direction {c:?} is not axis-aligned (rotated or permuted volumes are not supported)"),
                ));
            }
        }
        out[a] = c[a];
    }
    Ok(out)
}
