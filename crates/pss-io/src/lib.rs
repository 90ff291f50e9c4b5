//! Reading volumes and writing points.
//!
//! Readers: [`nrrd`] (attached `.nrrd`, detached `.nhdr`; raw, gzip, ascii),
//! [`nifti`] (NIfTI-1 `.nii`, `.nii.gz`), [`mha`] (MetaImage `.mha`,
//! `.mhd` + data file), [`vtk`] (VTK `.vti` and legacy `.vtk` images),
//! [`tif`] (multi-page TIFF, a folder of TIFF slices), [`dicom`] (a DICOM
//! series in a folder, a multi-frame DICOM file), [`raw`] (headerless,
//! described by flags or by a name like `engine_256x256x128_uint8.raw`).
//! Every error is an [`InputError`] naming the file and the problem; sizes
//! in a header are checked against the data and the available memory
//! before allocating. Inputs are [`Source`]s: regular files only (folders,
//! FIFOs and devices are refused unopened; a folder given as a volume is
//! read by [`dicom`] when it holds DICOM files, else by [`tif`] as TIFF
//! slices, each a regular file), read piece by piece so that no more is read than
//! the header needs; each reader also has a `read_bytes` entry for bytes in
//! memory (the fuzzer, `tests/fuzz.rs`). Degenerate geometry (spacing not
//! finite and positive, an origin not finite) is refused by
//! [`check_geometry`]. The refusals are listed in `docs/BAD_INPUT.md`.
//!
//! Writers: [`ply`] (binary splat PLY), [`gltf`] (glTF 2.0 points) and
//! [`preview`] (a shaded PNG of the splats), all through [`atomic`] so a
//! failure leaves no file behind.

/// The entry points of a volume reader over its `read_source(path, src)`:
/// `read` (decoded), `read_packed` (the samples as stored) and `read_bytes`
/// (from memory; `path` names them in messages). `$what` completes "Reads
/// ..."; `$bytes` says more of `read_bytes`.
macro_rules! volume_reader {
    ($what:literal, $bytes:literal) => {
        #[doc = concat!("Reads ", $what, ".")]
        pub fn read(path: &Path) -> Result<Volume, InputError> {
            Ok(read_packed(path)?.decode())
        }

        /// [`read`], the samples left as stored.
        pub fn read_packed(path: &Path) -> Result<PackedVolume, InputError> {
            read_source(path, &mut crate::Source::open(path)?)
        }

        #[doc = concat!("[`read`] from bytes in memory; `path` names them in messages", $bytes, ".")]
        pub fn read_bytes(path: &Path, bytes: &[u8]) -> Result<Volume, InputError> {
            Ok(read_source(path, &mut crate::Source::Bytes(bytes))?.decode())
        }
    };
}

pub mod atomic;
pub mod cloud;
pub mod dicom;
pub mod gltf;
pub mod guard;
pub mod le;
pub mod lidar;
pub mod meshio;
pub mod mha;
pub mod nifti;
pub mod nrrd;
pub mod ply;
pub mod preview;
pub mod raw;
pub mod sink;
pub mod spool;
pub mod text;
pub mod tif;
pub mod vtk;

use pss_core::{PackedVolume, Volume};
use std::path::{Path, PathBuf};

/// Bad input: one line naming the file and the problem (`{path}: {kind}`,
/// cut to 300 characters and kept on one line, so a hostile header line is
/// quoted, not echoed whole). The kind says what went wrong, to be matched
/// on; the error a library or the system gave is kept as its
/// [`source`](std::error::Error::source).
#[derive(Debug)]
pub struct InputError {
    pub path: PathBuf,
    pub kind: InputErrorKind,
}

/// What is wrong with an input. The kinds holding a `String` hold the whole
/// problem as the message says it (a `Truncated` one starts with
/// "truncated" or says what ends early).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InputErrorKind {
    /// The path names nothing.
    #[error("no such file")]
    NotFound,
    /// A folder, FIFO, socket or device where a regular file is read.
    #[error("{}", if *folder { "is a directory (folder), not a file" } else { "is not a regular file (a FIFO, socket or device); pss reads only regular files" })]
    NotRegular { folder: bool },
    /// The system could not read it.
    #[error("cannot read: {0}")]
    Io(#[source] std::io::Error),
    /// The file (or a compressed stream in it) ends before the data its
    /// header describes.
    #[error("{0}")]
    Truncated(String),
    /// Not the format its name or its reader says (a magic number, a first
    /// line or element), or no format told by the name.
    #[error("{0}")]
    NotFormat(String),
    /// Valid in its format, but outside what pss reads (a type, encoding,
    /// compression, layout or dimension).
    #[error("{0}")]
    Unsupported(String),
    /// More than the memory available (or than a count can hold).
    #[error("{0}")]
    TooLarge(String),
    /// Geometry that would misplace the points: a spacing, origin or
    /// direction not finite or degenerate, slices not evenly spaced.
    #[error("{0}")]
    Geometry(String),
    /// Compressed data (gzip, zlib) that do not inflate; `what` names them.
    #[error("corrupt {what}: {source}")]
    Corrupt {
        what: String,
        source: std::io::Error,
    },
    /// A decoding library (tiff, dicom-rs, las, laz) refused the file;
    /// `what` says where, `source` is the library's error.
    #[error("{what}: {source}")]
    Decode {
        what: String,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A problem of one page of a TIFF stack.
    #[error("page {page}: {inner}")]
    Page {
        page: usize,
        inner: Box<InputErrorKind>,
    },
    /// A problem of the data file a detached header (`.nhdr`) names.
    #[error("{inner} (the data file of {})", header.display())]
    DataFile {
        header: PathBuf,
        inner: Box<InputErrorKind>,
    },
    /// Anything else the format does not allow: a header value, a count,
    /// the syntax, options that do not fit the file.
    #[error("{0}")]
    Format(String),
}

impl InputErrorKind {
    /// The kind under [`Page`](Self::Page) and [`DataFile`](Self::DataFile)
    /// (itself for the others).
    pub fn root(&self) -> &InputErrorKind {
        match self {
            InputErrorKind::Page { inner, .. } | InputErrorKind::DataFile { inner, .. } => {
                inner.root()
            }
            k => k,
        }
    }
}

impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut msg: String = self.kind.to_string().replace(['\n', '\r'], " ");
        if msg.chars().count() > 300 {
            msg = msg.chars().take(300).collect::<String>() + "...";
        }
        write!(f, "{}: {msg}", self.path.display())
    }
}

impl std::error::Error for InputError {
    /// The library's or the system's error under the kind (the kind's own
    /// text is this error's).
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        std::error::Error::source(self.kind.root())
    }
}

impl InputError {
    pub fn new(path: &Path, kind: InputErrorKind) -> InputError {
        InputError {
            path: path.to_path_buf(),
            kind,
        }
    }

    /// [`InputErrorKind::Format`]: the long tail.
    pub fn format(path: &Path, msg: impl Into<String>) -> InputError {
        InputError::new(path, InputErrorKind::Format(msg.into()))
    }

    /// [`InputErrorKind::Truncated`].
    pub fn truncated(path: &Path, msg: impl Into<String>) -> InputError {
        InputError::new(path, InputErrorKind::Truncated(msg.into()))
    }

    /// [`InputErrorKind::NotFormat`].
    pub fn not_format(path: &Path, msg: impl Into<String>) -> InputError {
        InputError::new(path, InputErrorKind::NotFormat(msg.into()))
    }

    /// [`InputErrorKind::Unsupported`].
    pub fn unsupported(path: &Path, msg: impl Into<String>) -> InputError {
        InputError::new(path, InputErrorKind::Unsupported(msg.into()))
    }

    /// [`InputErrorKind::TooLarge`].
    pub fn too_large(path: &Path, msg: impl Into<String>) -> InputError {
        InputError::new(path, InputErrorKind::TooLarge(msg.into()))
    }

    /// [`InputErrorKind::Geometry`].
    pub fn geometry(path: &Path, msg: impl Into<String>) -> InputError {
        InputError::new(path, InputErrorKind::Geometry(msg.into()))
    }

    /// [`InputErrorKind::Io`].
    pub fn io(path: &Path, e: std::io::Error) -> InputError {
        InputError::new(path, InputErrorKind::Io(e))
    }

    /// [`InputErrorKind::Corrupt`].
    pub fn corrupt(path: &Path, what: impl Into<String>, e: std::io::Error) -> InputError {
        InputError::new(
            path,
            InputErrorKind::Corrupt {
                what: what.into(),
                source: e,
            },
        )
    }

    /// [`InputErrorKind::Decode`].
    pub fn decode(
        path: &Path,
        what: impl Into<String>,
        e: impl std::error::Error + Send + Sync + 'static,
    ) -> InputError {
        InputError::new(
            path,
            InputErrorKind::Decode {
                what: what.into(),
                source: Box::new(e),
            },
        )
    }
}

/// Any failure to write an output file: the file and what went wrong.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", path.display())]
pub struct WriteError {
    pub path: PathBuf,
    #[source]
    pub kind: WriteErrorKind,
}

/// What went wrong writing an output.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WriteErrorKind {
    /// The system could not create, write, flush or rename it (the source
    /// kept: `ErrorKind::StorageFull`, `PermissionDenied`, ...).
    #[error("{0}")]
    Io(#[source] std::io::Error),
    /// A name whose extension no writer of its kind takes (the message
    /// lists those that do).
    #[error("{0}")]
    Extension(&'static str),
    /// Data the format cannot hold (a mesh into a point output, binary
    /// glTF over 4 GiB, pixels that do not fill the image).
    #[error("{0}")]
    Unfit(String),
    /// An encoder failed (glTF JSON, meshopt).
    #[error("{0}")]
    Encode(String),
}

impl WriteError {
    /// An I/O failure writing `path`.
    pub fn io(path: &Path, e: std::io::Error) -> Self {
        WriteError {
            path: path.to_path_buf(),
            kind: WriteErrorKind::Io(e),
        }
    }

    /// `kind` of failure writing `path`.
    pub fn new(path: &Path, kind: WriteErrorKind) -> Self {
        WriteError {
            path: path.to_path_buf(),
            kind,
        }
    }
}

/// Reads a volume, choosing the reader by the file name: `.nrrd`/`.nhdr`,
/// `.nii`/`.nii.gz`, `.mha`/`.mhd`, `.vti`/`.vtk`, `.tif`/`.tiff` (or a
/// folder of TIFF slices), `.dcm`, a folder of DICOM files or any file with
/// the DICOM magic ([`dicom::is_dicom`]), otherwise raw (flags or a name with
/// dims and type).
/// Only regular files are read; the volume's geometry is checked
/// ([`check_geometry`]) whichever reader made it.
pub fn read_volume(path: &Path, raw_opts: &raw::RawOptions) -> Result<Volume, InputError> {
    Ok(read_volume_packed(path, raw_opts)?.decode())
}

/// [`read_volume`], the samples left as the file stores them (decoded a
/// slab at a time by the extraction: a quarter of the memory for uint8).
pub fn read_volume_packed(
    path: &Path,
    raw_opts: &raw::RawOptions,
) -> Result<PackedVolume, InputError> {
    read_volume_series(path, raw_opts, None)
}

/// [`read_volume_packed`] that reads the DICOM series `series` (a
/// SeriesInstanceUID) of a folder holding several; refused for other
/// formats. For every format the spacing and origin of `raw_opts`, when
/// given, replace the file's (TIFF stacks carry none; a header may be
/// wrong).
pub fn read_volume_series(
    path: &Path,
    raw_opts: &raw::RawOptions,
    series: Option<&str>,
) -> Result<PackedVolume, InputError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if !path.exists() {
        return Err(InputError::new(path, InputErrorKind::NotFound));
    }
    // the reader, by the flags, the name, then the content (DICOM's magic is
    // read only for names no other reader claims)
    #[derive(PartialEq)]
    enum Reader {
        Raw,
        Nrrd,
        Nifti,
        Mha,
        Vtk,
        Dicom,
        Tiff,
    }
    let reader = if raw_opts.dims.is_some() {
        Reader::Raw
    } else if name.ends_with(".nrrd") || name.ends_with(".nhdr") {
        Reader::Nrrd
    } else if name.ends_with(".nii") || name.ends_with(".nii.gz") {
        Reader::Nifti
    } else if name.ends_with(".mha") || name.ends_with(".mhd") {
        Reader::Mha
    } else if name.ends_with(".vti") || name.ends_with(".vtk") {
        Reader::Vtk
    } else if name.ends_with(".dcm")
        || (path.is_dir() && dicom::folder_has_dicom(path))
        || dicom::is_dicom(path)
    {
        Reader::Dicom
    } else if name.ends_with(".tif") || name.ends_with(".tiff") || path.is_dir() {
        Reader::Tiff
    } else {
        Reader::Raw
    };
    if series.is_some() && reader != Reader::Dicom {
        return Err(InputError::format(
            path,
            "--series chooses a DICOM series, and this is not DICOM",
        ));
    }
    if (raw_opts.dtype.is_some() || raw_opts.big_endian) && reader != Reader::Raw {
        return Err(InputError::format(
            path,
            "--dtype and --endian describe a headerless raw volume; this file's header gives its type and byte order",
        ));
    }
    let mut vol = match reader {
        Reader::Raw => raw::read_packed(path, raw_opts),
        Reader::Nrrd => nrrd::read_packed(path),
        Reader::Nifti => nifti::read_packed(path),
        Reader::Mha => mha::read_packed(path),
        Reader::Vtk => vtk::read_packed(path),
        Reader::Dicom => dicom::read_series(path, series),
        Reader::Tiff => tif::read_packed(path),
    }?;
    if let Some(s) = raw_opts.spacing {
        vol.spacing = s;
    }
    if let Some(o) = raw_opts.origin {
        vol.origin = o;
    }
    check_geometry(path, &vol)?;
    Ok(vol)
}

/// Refuses a volume whose spacing is not finite and positive, whose origin
/// is not finite, or whose samples do not match its dims: degenerate
/// geometry is an error, never a volume that silently misplaces the points.
pub fn check_geometry(path: &Path, vol: &PackedVolume) -> Result<(), InputError> {
    let whole = vol.bytes.len().is_multiple_of(vol.stored.size());
    geometry(path, vol.dims, vol.spacing, vol.origin, vol.len(), whole)
}

/// Refuses samples float32 cannot hold ([`PackedVolume::first_beyond_f32`]):
/// a double beyond its range, or a value the NIfTI scaling takes beyond it.
pub fn check_samples(path: &Path, vol: &PackedVolume) -> Result<(), InputError> {
    let Some((v, scaled)) = vol.first_beyond_f32() else {
        return Ok(());
    };
    Err(InputError::unsupported(
        path,
        match vol.scale {
            Some((slope, inter)) if (v as f32).is_finite() => format!(
                "scl_slope {slope} and scl_inter {inter} scale {v} to {scaled:e}, beyond the float32 range pss computes in"
            ),
            _ => format!("sample {v:e} is beyond the float32 range pss computes in; rescale the data"),
        },
    ))
}

/// [`check_geometry`] of a decoded volume.
pub fn check_volume(path: &Path, vol: &Volume) -> Result<(), InputError> {
    geometry(
        path,
        vol.dims,
        vol.spacing,
        vol.origin,
        vol.data.len(),
        true,
    )
}

fn geometry(
    path: &Path,
    dims: [usize; 3],
    spacing: [f64; 3],
    origin: [f64; 3],
    samples: usize,
    whole: bool,
) -> Result<(), InputError> {
    if spacing.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(InputError::geometry(
            path,
            format!("spacing {spacing:?} must be finite and positive on every axis"),
        ));
    }
    if origin.iter().any(|o| !o.is_finite()) {
        return Err(InputError::geometry(
            path,
            format!("origin {origin:?} is not finite"),
        ));
    }
    let n = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    if n != Some(samples) || !whole {
        return Err(InputError::format(
            path,
            format!(
                "{samples} samples for dims {}x{}x{}",
                dims[0], dims[1], dims[2]
            ),
        ));
    }
    Ok(())
}

/// The bytes of an input: a buffer (the `read_bytes` entries, the fuzzer)
/// or a regular file read piece by piece, so that no more is read than a
/// header asks for and nothing is allocated before the size is checked.
pub enum Source<'a> {
    Bytes(&'a [u8]),
    File(std::fs::File, u64),
}

impl Source<'static> {
    /// Opens a regular file; folders, FIFOs, sockets and devices are refused
    /// before opening (opening a FIFO would block, a device never ends).
    pub fn open(path: &Path) -> Result<Source<'static>, InputError> {
        let not_regular = |m: &std::fs::Metadata| {
            (!m.is_file())
                .then(|| InputError::new(path, InputErrorKind::NotRegular { folder: m.is_dir() }))
        };
        let meta = std::fs::metadata(path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                InputError::new(path, InputErrorKind::NotFound)
            } else {
                InputError::io(path, e)
            }
        })?;
        if let Some(e) = not_regular(&meta) {
            return Err(e);
        }
        let file = std::fs::File::open(path).map_err(|e| InputError::io(path, e))?;
        // the file opened may not be the one looked at (renamed in between)
        let meta = file.metadata().map_err(|e| InputError::io(path, e))?;
        if let Some(e) = not_regular(&meta) {
            return Err(e);
        }
        Ok(Source::File(file, meta.len()))
    }
}

impl<'a> Source<'a> {
    /// Length in bytes (a file's from its metadata).
    pub fn len(&self) -> u64 {
        match self {
            Source::Bytes(b) => b.len() as u64,
            Source::File(_, n) => *n,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `n` bytes at `off`; an error (nothing allocated) when the input is shorter.
    pub fn read_at(
        &mut self,
        path: &Path,
        off: u64,
        n: usize,
    ) -> Result<std::borrow::Cow<'a, [u8]>, InputError> {
        let len = self.len();
        if off > len || n as u64 > len - off {
            return Err(InputError::truncated(
                path,
                format!(
                    "truncated: {n} bytes at offset {off} are past the end of the file's {len}"
                ),
            ));
        }
        match self {
            Source::Bytes(b) => {
                let b: &'a [u8] = b;
                Ok(std::borrow::Cow::Borrowed(
                    &b[off as usize..off as usize + n],
                ))
            }
            Source::File(f, _) => {
                use std::io::{Read, Seek};
                let mut v = vec![0u8; n];
                f.seek(std::io::SeekFrom::Start(off))
                    .and_then(|_| f.read_exact(&mut v))
                    .map_err(|e| InputError::io(path, e))?;
                Ok(std::borrow::Cow::Owned(v))
            }
        }
    }

    /// The bytes from `off` to the end (at most `len - off`), as a reader.
    pub fn reader(
        &mut self,
        path: &Path,
        off: u64,
    ) -> Result<Box<dyn std::io::Read + '_>, InputError> {
        let len = self.len();
        let off = off.min(len);
        match self {
            Source::Bytes(b) => Ok(Box::new(&b[off as usize..])),
            Source::File(f, _) => {
                use std::io::{Read, Seek};
                f.seek(std::io::SeekFrom::Start(off))
                    .map_err(|e| InputError::io(path, e))?;
                Ok(Box::new(std::io::BufReader::new(Read::take(
                    &*f,
                    len - off,
                ))))
            }
        }
    }
}

/// Refuses, before inflating, `inflated` bytes from a gzip stream of
/// `compressed` bytes when deflate could not hold them (at most 1032:1),
/// and a compressed stream far larger than the data it should hold (stored
/// blocks add 5 bytes in 65,535; more would be padding or empty blocks that
/// cost time to read and give nothing).
pub fn check_gzip_size(path: &Path, compressed: u64, inflated: u64) -> Result<(), InputError> {
    if inflated as u128 > compressed as u128 * 1032 + 1024 {
        return Err(InputError::format(
            path,
            format!("the header describes {inflated} bytes, more than {compressed} bytes of gzip data can inflate to"),
        ));
    }
    if compressed as u128 > inflated as u128 + inflated as u128 / 64 + (1 << 20) {
        return Err(InputError::format(
            path,
            format!("{compressed} bytes of gzip data, far more than the {inflated} bytes the header describes need"),
        ));
    }
    Ok(())
}

/// Inflates a gzip stream, skipping its first `skip` bytes (not kept) and
/// returning the next `want`; the stream must end there (one byte more is
/// read to tell). Memory grows with the data actually inflated, so a header
/// that promises more than the stream holds allocates nothing extra.
pub fn gunzip_skip_exact(
    path: &Path,
    compressed: impl std::io::Read,
    skip: u64,
    want: usize,
) -> Result<Vec<u8>, InputError> {
    use std::io::Read;
    let total = skip as u128 + want as u128;
    let gz_err = |e: std::io::Error, got: u128| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            InputError::truncated(
                path,
                format!("gzip stream ends early after {got} of {total} bytes"),
            )
        } else {
            InputError::corrupt(path, "gzip data", e)
        }
    };
    let mut dec = flate2::read::MultiGzDecoder::new(compressed);
    let skipped = std::io::copy(&mut (&mut dec).take(skip), &mut std::io::sink())
        .map_err(|e| gz_err(e, 0))?;
    if skipped < skip {
        return Err(InputError::truncated(
            path,
            format!("gzip stream ends early: {skipped} of {total} bytes the header describes"),
        ));
    }
    // the first MiB, then (the stream holding gzip data) room for the rest
    // at once: no array grown by doubling and copied
    let first = want.min(1 << 20);
    let mut out = Vec::with_capacity(first);
    (&mut dec)
        .take(first as u64)
        .read_to_end(&mut out)
        .map_err(|e| gz_err(e, skip as u128 + out.len() as u128))?;
    if out.len() == first && want > first {
        out.reserve_exact(want - first);
        (&mut dec)
            .take((want - first) as u64)
            .read_to_end(&mut out)
            .map_err(|e| gz_err(e, skip as u128 + out.len() as u128))?;
    }
    if out.len() < want {
        return Err(InputError::truncated(
            path,
            format!(
                "gzip stream ends early: {} of {total} bytes the header describes",
                skip as u128 + out.len() as u128
            ),
        ));
    }
    let mut extra = [0u8; 1];
    match dec.read(&mut extra) {
        Ok(0) => Ok(out),
        Ok(_) => Err(InputError::format(
            path,
            format!("gzip data holds more than the {total} bytes the header describes"),
        )),
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => Err(InputError::truncated(
            path,
            "gzip stream ends early (truncated trailer)",
        )),
        Err(e) => Err(InputError::corrupt(path, "gzip data", e)),
    }
}

/// Formats a header's number for a message: whole numbers below 10^15 as
/// integers, anything else in exponent form (never a wrapped integer).
pub(crate) fn show(v: f64) -> String {
    if v.is_finite() && v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{}", v as i64)
    } else {
        format!("{v:e}")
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
    check_dims_stored(path, dims, sample_size, None)
}

/// [`check_dims`] of data stored uncompressed in the `stored` bytes the
/// file holds for them: where they cannot hold the samples, the memory is
/// not what is wrong, and the count is returned for the caller to refuse
/// the file as truncated (a 360-byte NIfTI whose header says 30000^3 was
/// refused for want of 128 TiB of memory).
pub fn check_dims_stored(
    path: &Path,
    dims: [usize; 3],
    sample_size: usize,
    stored: Option<u64>,
) -> Result<usize, InputError> {
    let count = voxel_count(path, dims)?;
    if stored.is_some_and(|b| count as u128 * sample_size as u128 > b as u128) {
        return Ok(count);
    }
    let need = count as u128 * (4 + sample_size) as u128;
    if let Some(avail) = available_memory() {
        if need > avail as u128 {
            return Err(InputError::too_large(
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

/// The voxel count of `dims`: refused when one is zero or the count (in
/// bytes of f64) overflows; no memory check ([`check_dims`]).
pub fn voxel_count(path: &Path, dims: [usize; 3]) -> Result<usize, InputError> {
    if dims.contains(&0) {
        return Err(InputError::format(
            path,
            format!("dims {}x{}x{} contain a zero", dims[0], dims[1], dims[2]),
        ));
    }
    let count = dims[0]
        .checked_mul(dims[1])
        .and_then(|c| c.checked_mul(dims[2]))
        .filter(|c| c.checked_mul(8).is_some())
        .ok_or_else(|| {
            InputError::too_large(
                path,
                format!(
                    "dims {}x{}x{} overflow the voxel count",
                    dims[0], dims[1], dims[2]
                ),
            )
        })?;
    Ok(count)
}

/// Reads exactly `want` bytes from a gzip stream, with errors that say
/// whether the stream ended early or holds more than the header says.
pub fn gunzip_exact(path: &Path, compressed: &[u8], want: usize) -> Result<Vec<u8>, InputError> {
    gunzip_skip_exact(path, compressed, 0, want)
}

/// The last steps of every reader: refuses samples float32 cannot hold
/// (`samples` names the file that holds them, which a detached header's is
/// not), makes the spacings positive ([`normalise_axes`]) and checks the
/// geometry.
pub fn finish_volume(
    path: &Path,
    samples: &Path,
    mut vol: PackedVolume,
    signed_spacing: [f64; 3],
) -> Result<PackedVolume, InputError> {
    check_samples(samples, &vol)?;
    normalise_axes(&mut vol, signed_spacing);
    check_geometry(path, &vol)?;
    Ok(vol)
}

/// Makes spacings positive by flipping axes: a column `(-s)` along axis `a`
/// becomes `+s` with the data reversed and the origin moved to the far end.
pub fn normalise_axes(vol: &mut PackedVolume, signed_spacing: [f64; 3]) {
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
            return Err(InputError::geometry(
                path,
                format!("axis {a} has a zero or invalid direction {c:?}"),
            ));
        }
        for b in 0..3 {
            if b != a && c[b].abs() > 1e-6 * len {
                return Err(InputError::unsupported(
                    path,
                    format!("axis {a} direction {c:?} is not axis-aligned (rotated or permuted volumes are not supported)"),
                ));
            }
        }
        out[a] = c[a];
    }
    Ok(out)
}
