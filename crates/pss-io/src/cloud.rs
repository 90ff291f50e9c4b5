//! Point clouds: PLY (ascii, binary little and big endian; vertex `x y z`,
//! optional `nx ny nz`, `red green blue` and `radius` (or `scalar_radius`,
//! CloudCompare's name); other elements such as faces are
//! ignored, so a mesh's vertices are a cloud), OFF, OBJ (`v` lines) and XYZ
//! (3, 6 or 9 columns, see below), each optionally gzip-compressed (`.gz`,
//! detected by its magic bytes); LAS and LAZ (`.las`, `.laz` or the `LASF`
//! magic: [`crate::lidar`], positions relative to the cloud's `origin`). Points with a non-finite coordinate (NaN or
//! Inf) are dropped and counted. A PLY, XYZ, OBJ or OFF cloud whose box lies farther
//! than [`REBASE_FROM`] of its diagonals from the origin (UTM, ECEF) is
//! measured from its rounded centre too, its positions read in
//! f64.
//!
//! XYZ columns (space- or comma-separated, `#` and `//` comment lines; every
//! row has the first row's count): 3 `x y z`; 6 `x y z` and a triple that is
//! read as normals when every row's has length 1 +- 0.1 (or 0, or is not
//! finite: no hint), else as 8-bit colours when all are integers 0..255,
//! else as colours in 0..1 when all are, else refused; 9
//! `x y z nx ny nz r g b` (colours as for 6). Other counts are refused.
//!
//! Bounds: a file must fit in the available memory; a `.gz` is inflated no
//! further than a binary PLY's header needs, else no further than half the
//! available memory. Every PLY element count is checked against the bytes
//! left in the file before it is skipped or read (elements without
//! properties are skipped at once); list counts must have an integer type
//! and be non-negative.

use crate::lidar::LasOptions;
use crate::{available_memory, InputError, Source};
use pss_core::{Cloud, DType};
use std::borrow::Cow;
use std::path::{Path, PathBuf};

/// The longest PLY header searched for `end_header`.
const MAX_PLY_HEADER: usize = 1 << 20;

/// Reads a cloud, choosing the format by the name (without `.gz`). Only
/// regular files are read, and only when they fit in the available memory.
pub fn read(path: &Path) -> Result<Cloud, InputError> {
    read_with(path, &LasOptions::default())
}

/// [`read`] with what to keep of a LAS/LAZ file (its classes); options
/// other than the default are refused for other formats.
pub fn read_with(path: &Path, opts: &LasOptions) -> Result<Cloud, InputError> {
    let mut src = Source::open(path)?;
    check_fits(path, src.len())?;
    let len = src.len() as usize;
    let raw = src.read_at(path, 0, len)?.into_owned();
    from_bytes(path, Cow::Owned(raw), opts)
}

/// A LAS/LAZ file's cloud and what it holds besides (version, format,
/// classes, where the colours came from), for `pss info`.
pub fn read_las_info(path: &Path) -> Result<(Cloud, crate::lidar::LasInfo), InputError> {
    let mut src = Source::open(path)?;
    check_fits(path, src.len())?;
    let len = src.len() as usize;
    let raw = src.read_at(path, 0, len)?.into_owned();
    read_las_info_bytes(path, raw)
}

/// [`read_las_info`] of bytes already read (gzipped or not; `path` names
/// them in messages): standard input's.
pub fn read_las_info_bytes(
    path: &Path,
    mut raw: Vec<u8>,
) -> Result<(Cloud, crate::lidar::LasInfo), InputError> {
    // gzipped (`scan.las.gz`), as `read_with` takes it
    if raw.starts_with(&[0x1f, 0x8b]) {
        raw = inflate(path, &raw)?;
    }
    crate::lidar::read_info(path, raw, &LasOptions::default())
}

/// The name standard input goes by in messages (`-` on the command line).
pub const STDIN_NAME: &str = "<stdin>";

/// A cloud from standard input (`-` on the command line): the whole stream,
/// read up to half the available memory, its format from its content:
/// gzip (inflated first), LAS/LAZ (`LASF`), PLY (`ply`), OFF (an `OFF`
/// first line), OBJ (a `v ` line among the first 64), else XYZ text.
pub fn read_stdin_with(opts: &LasOptions) -> Result<Cloud, InputError> {
    from_stream_bytes(read_stdin()?, opts)
}

/// Standard input's bytes, whole (refused on a terminal, or beyond half the
/// available memory).
pub fn read_stdin() -> Result<Vec<u8>, InputError> {
    use std::io::{IsTerminal, Read};
    let path = Path::new(STDIN_NAME);
    if std::io::stdin().is_terminal() {
        return Err(InputError::format(
            path,
            "standard input is a terminal: pipe a cloud in (`cat scan.ply | pss ...`) or name a file",
        ));
    }
    let limit = available_memory().map_or(u64::MAX, |a| a / 2);
    let mut raw = Vec::new();
    std::io::stdin()
        .lock()
        .take(limit.saturating_add(1))
        .read_to_end(&mut raw)
        .map_err(|e| InputError::io(path, e))?;
    if raw.len() as u64 > limit {
        return Err(InputError::too_large(
            path,
            format!(
                "standard input holds more than the {} MiB of memory it may take",
                limit >> 20
            ),
        ));
    }
    Ok(raw)
}

/// [`read_stdin_with`] of bytes already read.
pub fn from_stream_bytes(raw: Vec<u8>, opts: &LasOptions) -> Result<Cloud, InputError> {
    let path = Path::new(STDIN_NAME);
    let bytes = if raw.starts_with(&[0x1f, 0x8b]) {
        inflate(path, &raw)?
    } else {
        raw
    };
    if bytes.is_empty() {
        return Err(InputError::format(path, "standard input is empty"));
    }
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(1 << 16)]).to_string();
    // OFF's first line: OFF, NOFF, COFF, CNOFF, STOFF, 4OFF ... (comments
    // before it allowed)
    let first = head
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .unwrap_or("");
    let off = first
        .split_whitespace()
        .next()
        .is_some_and(|t| t.ends_with("OFF") && t.len() <= 6);
    let ext = if bytes.starts_with(b"LASF") {
        "las"
    } else if bytes.starts_with(b"ply") {
        "ply"
    } else if off {
        "off"
    } else if head.lines().take(64).any(|l| l.starts_with("v ")) {
        "obj"
    } else {
        "xyz"
    };
    let named = PathBuf::from(format!("{STDIN_NAME}.{ext}"));
    // messages name standard input, not the format's stand-in name
    from_bytes(&named, Cow::Owned(bytes), opts).map_err(|mut e| {
        e.path = path.to_path_buf();
        e
    })
}

/// Refuses a file larger than the available memory.
fn check_fits(path: &Path, len: u64) -> Result<(), InputError> {
    if let Some(avail) = available_memory() {
        if len > avail {
            return Err(InputError::too_large(
                path,
                format!(
                    "the file is {} MiB, more than the {} MiB of memory available",
                    len >> 20,
                    avail >> 20
                ),
            ));
        }
    }
    Ok(())
}

/// `f` of the file's bytes, when it is a regular file that fits in the
/// available memory.
fn with_file<T>(
    path: &Path,
    f: impl FnOnce(&[u8]) -> Result<T, InputError>,
) -> Result<T, InputError> {
    let mut src = Source::open(path)?;
    let len = src.len();
    check_fits(path, len)?;
    let raw = src.read_at(path, 0, len as usize)?;
    f(&raw)
}

/// [`read`] from bytes in memory; `path` names them in messages and its
/// name (without `.gz`) chooses the format.
pub fn read_bytes(path: &Path, raw: &[u8]) -> Result<Cloud, InputError> {
    from_bytes(path, Cow::Borrowed(raw), &LasOptions::default())
}

/// [`read_bytes`] with [`read_with`]'s options.
pub fn read_bytes_with(path: &Path, raw: &[u8], opts: &LasOptions) -> Result<Cloud, InputError> {
    from_bytes(path, Cow::Borrowed(raw), opts)
}

fn from_bytes(path: &Path, raw: Cow<[u8]>, opts: &LasOptions) -> Result<Cloud, InputError> {
    let bytes: Cow<[u8]> = if raw.starts_with(&[0x1f, 0x8b]) {
        Cow::Owned(inflate(path, &raw)?)
    } else {
        raw
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let name = name.strip_suffix(".gz").unwrap_or(&name);
    if crate::lidar::is_las(name, &bytes) {
        let cloud = crate::lidar::read(path, bytes.into_owned(), opts)?;
        return if cloud.is_empty() {
            Err(InputError::format(path, "no points"))
        } else {
            Ok(cloud)
        };
    }
    if opts.classes.is_some() {
        return Err(InputError::format(
            path,
            "--class keeps points by their LAS classification; this is not a LAS/LAZ file",
        ));
    }
    let bytes: &[u8] = &bytes;
    let cloud = if name.ends_with(".ply") || bytes.starts_with(b"ply") {
        read_ply(path, bytes)?
    } else if name.ends_with(".off") {
        read_off(path, bytes)?
    } else if name.ends_with(".obj") {
        read_obj(path, bytes)?
    } else if [".xyz", ".xyzn", ".pts", ".txt"]
        .iter()
        .any(|e| name.ends_with(e))
    {
        read_xyz(path, bytes)?
    } else {
        return Err(InputError::not_format(
            path,
            "unknown cloud format (use .ply, .off, .obj or .xyz, optionally .gz, or .las / .laz)",
        ));
    };
    if cloud.is_empty() {
        return Err(InputError::format(
            path,
            if cloud.dropped_nan == 0 {
                "no points".to_string()
            } else {
                format!(
                    "no finite points ({} dropped as non-finite (NaN or Inf))",
                    cloud.dropped_nan
                )
            },
        ));
    }
    Ok(cloud)
}

/// Inflates a gzip cloud: a binary PLY no further than its header needs
/// (the elements up to `vertex`, when their records have a fixed size),
/// anything else no further than half the available memory.
fn inflate(path: &Path, compressed: &[u8]) -> Result<Vec<u8>, InputError> {
    inflate_within(
        path,
        compressed,
        available_memory().map_or(u64::MAX / 2, |a| a / 2),
    )
}

/// [`inflate`] with the bound given.
fn inflate_within(path: &Path, compressed: &[u8], limit: u64) -> Result<Vec<u8>, InputError> {
    let mut dec = flate2::read::MultiGzDecoder::new(compressed);
    let mut out = Vec::new();
    let mut fill = |out: &mut Vec<u8>, upto: u64| -> Result<(), InputError> {
        let more = upto.saturating_sub(out.len() as u64);
        std::io::Read::read_to_end(&mut std::io::Read::take(&mut dec, more), out)
            .map(|_| ())
            .map_err(|e| {
                if e.kind() == std::io::ErrorKind::UnexpectedEof {
                    InputError::truncated(path, "gzip stream ends early")
                } else {
                    InputError::corrupt(path, "gzip data", e)
                }
            })
    };
    fill(&mut out, (MAX_PLY_HEADER as u64).min(limit + 1))?;
    let extent = if out.starts_with(b"ply") {
        parse_ply_header(path, &out)
            .ok()
            .and_then(|h| h.extent())
            .map(|n| n as u64)
    } else {
        None
    };
    let upto = extent.unwrap_or(limit + 1);
    if upto > limit + 1 {
        return Err(InputError::too_large(
            path,
            format!(
                "the PLY header describes {upto} bytes of data, more than half the {} MiB of memory available",
                (limit * 2) >> 20
            ),
        ));
    }
    fill(&mut out, upto)?;
    if out.len() as u64 > limit {
        return Err(InputError::too_large(
            path,
            format!("gzip data inflates to more than {limit} bytes, half the memory available"),
        ));
    }
    Ok(out)
}

fn text(path: &Path, bytes: &[u8]) -> Result<String, InputError> {
    // a UTF-8 byte order mark (Windows editors write one) is not data
    let bytes = bytes.strip_prefix(&[0xef, 0xbb, 0xbf][..]).unwrap_or(bytes);
    String::from_utf8(bytes.to_vec()).map_err(|_| InputError::not_format(path, "not a text file"))
}

fn floats(path: &Path, line_no: usize, toks: &[&str]) -> Result<Vec<f32>, InputError> {
    toks.iter()
        .map(|t| {
            t.parse::<f32>()
                .map_err(|_| InputError::format(path, format!("line {line_no}: bad number {t:?}")))
        })
        .collect()
}

/// What XYZ columns 4-6 (or 7-9 of nine) hold.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Extra {
    Normals,
    Rgb8,
    RgbUnit,
}

/// Decides what the triples are over every row (rows whose point is dropped
/// do not count): unit normals (length 1 +- 0.1, or zero; non-finite ones are
/// kept as "no hint") when `normals_ok`, else 8-bit colours (integers
/// 0..=255), else colours in 0..=1; `None` when none fits.
fn classify(triples: &[[f32; 3]], normals_ok: bool) -> Option<Extra> {
    let all = |f: &dyn Fn(&[f32; 3]) -> bool| triples.iter().all(f);
    if normals_ok
        && all(&|t| {
            let l = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
            !l.is_finite() || l == 0.0 || (l - 1.0).abs() < 0.1
        })
    {
        Some(Extra::Normals)
    } else if all(&|t| {
        t.iter()
            .all(|v| v.fract() == 0.0 && (0.0..=255.0).contains(v))
    }) {
        Some(Extra::Rgb8)
    } else if all(&|t| t.iter().all(|v| (0.0..=1.0).contains(v))) {
        Some(Extra::RgbUnit)
    } else {
        None
    }
}

/// What a named column of an XYZ file holds ([`xyz_header`]).
#[derive(Clone, Copy, PartialEq)]
enum Col {
    /// Position, normal or colour component `0..9` of the 9-column layout.
    At(usize),
    /// A column pss does not use (intensity, a scalar field, alpha).
    Other,
}

/// A first line that names the columns (`x y z intensity`, `X,Y,Z,R,G,B`,
/// `x y z nx ny nz red green blue`): each column's role, or `None` where a
/// token is a number (a data line). An error where it names no x, y and z,
/// or only part of a normal or a colour.
fn xyz_header(path: &Path, toks: &[&str]) -> Result<Option<Vec<Col>>, InputError> {
    if toks.is_empty() || toks.iter().any(|t| t.parse::<f64>().is_ok()) {
        return Ok(None);
    }
    let cols: Vec<Col> = toks
        .iter()
        .map(|t| {
            let t = t.trim_start_matches("//").to_ascii_lowercase();
            let at = match t.as_str() {
                "x" => 0,
                "y" => 1,
                "z" => 2,
                "nx" | "normal_x" | "normalx" => 3,
                "ny" | "normal_y" | "normaly" => 4,
                "nz" | "normal_z" | "normalz" => 5,
                "r" | "red" => 6,
                "g" | "green" => 7,
                "b" | "blue" => 8,
                _ => return Col::Other,
            };
            Col::At(at)
        })
        .collect();
    let has = |k: usize| cols.iter().filter(|&&c| c == Col::At(k)).count();
    if (0..9).any(|k| has(k) > 1) {
        return Err(InputError::format(
            path,
            format!("line 1 names a column twice: {toks:?}"),
        ));
    }
    if (0..3).any(|k| has(k) == 0) {
        return Err(InputError::format(
            path,
            format!("line 1 is not numbers but names no x, y and z columns: {toks:?}"),
        ));
    }
    for (what, k) in [("normal (nx ny nz)", 3), ("colour (red green blue)", 6)] {
        let n: usize = (k..k + 3).map(has).sum();
        if n != 0 && n != 3 {
            return Err(InputError::format(
                path,
                format!("line 1 names part of a {what}: {toks:?}"),
            ));
        }
    }
    Ok(Some(cols))
}

fn read_xyz(path: &Path, bytes: &[u8]) -> Result<Cloud, InputError> {
    let t = text(path, bytes)?;
    let mut cols = None;
    // the columns a first line names (their rows held in the 9-column
    // layout)
    let mut named: Option<Vec<Col>> = None;
    let mut vals: Vec<f32> = Vec::new();
    // the positions again in f64, for [`rebase`]
    let mut pos64: Vec<[f64; 3]> = Vec::new();
    let mut first = true;
    for (i, line) in t.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with("//") {
            continue;
        }
        let toks: Vec<&str> = line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .collect();
        if std::mem::take(&mut first) {
            if let Some(h) = xyz_header(path, &toks)? {
                named = Some(h);
                continue;
            }
        }
        if let Some(h) = &named {
            if toks.len() != h.len() {
                return Err(InputError::format(
                    path,
                    format!(
                        "line {}: {} values under a header of {} columns",
                        i + 1,
                        toks.len(),
                        h.len()
                    ),
                ));
            }
            let f = floats(path, i + 1, &toks)?;
            let mut row = [0f32; 9];
            let mut row64 = [0f64; 3];
            for (k, c) in h.iter().enumerate() {
                if let Col::At(at) = *c {
                    row[at] = f[k];
                    if at < 3 {
                        row64[at] = toks[k].parse().unwrap_or(f64::NAN);
                    }
                }
            }
            vals.extend_from_slice(&row);
            pos64.push(row64);
            continue;
        }
        let c = match cols {
            Some(c) => c,
            None if matches!(toks.len(), 3 | 6 | 9) => *cols.insert(toks.len()),
            None => {
                return Err(InputError::format(
                    path,
                    format!(
                        "line {}: {} columns (XYZ takes 3: x y z; 6: x y z and normals or colours; 9: x y z nx ny nz r g b; any other under a first line that names them, e.g. `x y z intensity`)",
                        i + 1,
                        toks.len()
                    ),
                ))
            }
        };
        if toks.len() != c {
            return Err(InputError::format(
                path,
                format!(
                    "line {}: {} values, expected {c} like the first line",
                    i + 1,
                    toks.len()
                ),
            ));
        }
        vals.extend(floats(path, i + 1, &toks)?);
        pos64.push(f64_triple(&toks));
    }
    // named columns are held in the 9-column layout
    let c = if named.is_some() {
        9
    } else {
        cols.unwrap_or(3)
    };
    let rows = || vals.chunks_exact(c);
    let finite = |r: &&[f32]| r[..3].iter().all(|x| x.is_finite());
    let triple = |r: &[f32], at: usize| [r[at], r[at + 1], r[at + 2]];
    let (normals, colours) = match (&named, c) {
        // normals where the header names them, colours where it names them
        // (8-bit or in 0..1, by their values)
        (Some(h), _) => {
            let colours = if h.contains(&Col::At(6)) {
                let t: Vec<[f32; 3]> = rows().filter(finite).map(|r| triple(r, 6)).collect();
                let k = classify(&t, false).ok_or_else(|| {
                    InputError::format(
                        path,
                        "the colour columns are not colours (integers 0..255, or all in 0..1)",
                    )
                })?;
                Some((6, k))
            } else {
                None
            };
            (h.contains(&Col::At(3)).then_some(3), colours)
        }
        (None, 6) => {
            let t: Vec<[f32; 3]> = rows().filter(finite).map(|r| triple(r, 3)).collect();
            match classify(&t, true) {
                Some(Extra::Normals) => (Some(3), None),
                Some(k) => (None, Some((3, k))),
                None => {
                    return Err(InputError::format(
                        path,
                        "columns 4-6 are neither unit normals (length 1 +- 0.1, or 0) nor colours (integers 0..255, or all in 0..1)",
                    ))
                }
            }
        }
        (None, 9) => {
            let t: Vec<[f32; 3]> = rows().filter(finite).map(|r| triple(r, 6)).collect();
            match classify(&t, false) {
                Some(k) => (Some(3), Some((6, k))),
                None => {
                    return Err(InputError::format(
                        path,
                        "columns 7-9 are not colours (integers 0..255, or all in 0..1)",
                    ))
                }
            }
        }
        (None, _) => (None, None),
    };
    let mut cloud = Cloud {
        nrm: normals.map(|_| Vec::new()),
        color: colours.map(|_| Vec::new()),
        ..Default::default()
    };
    let mut xyz64 = Vec::new();
    for (r, p64) in rows().zip(&pos64) {
        let rgb = colours.map(|(at, k)| {
            triple(r, at).map(|v| match k {
                Extra::RgbUnit => (v * 255.0).round() as u8,
                _ => v as u8,
            })
        });
        if finite(&r) {
            xyz64.push(*p64);
        }
        cloud.push(triple(r, 0), normals.map(|at| triple(r, at)), rgb);
    }
    rebase(&mut cloud, &xyz64);
    Ok(cloud)
}

fn read_obj(path: &Path, bytes: &[u8]) -> Result<Cloud, InputError> {
    let t = text(path, bytes)?;
    let mut cloud = Cloud::default();
    let mut normals: Vec<[f32; 3]> = Vec::new();
    let mut xyz64: Vec<[f64; 3]> = Vec::new();
    // `v x y z r g b` (MeshLab's, pss's): the colour of each vertex kept
    let mut rgb: Vec<Option<[f32; 3]>> = Vec::new();
    for (i, line) in t.lines().enumerate() {
        let mut toks = line.split_whitespace();
        match toks.next() {
            Some("v") => {
                let rest: Vec<&str> = toks.collect();
                if rest.len() < 3 {
                    return Err(InputError::format(
                        path,
                        format!("line {}: a 'v' line needs x y z", i + 1),
                    ));
                }
                let v = floats(path, i + 1, &rest[..3])?;
                let kept = cloud.len();
                cloud.push([v[0], v[1], v[2]], None, None);
                if cloud.len() > kept {
                    xyz64.push(f64_triple(&rest[..3]));
                    rgb.push(match rest.len() {
                        6 | 7 => {
                            let c = floats(path, i + 1, &rest[3..6])?;
                            Some([c[0], c[1], c[2]])
                        }
                        _ => None,
                    });
                }
            }
            Some("vn") => {
                let rest: Vec<&str> = toks.collect();
                if rest.len() >= 3 {
                    let v = floats(path, i + 1, &rest[..3])?;
                    normals.push([v[0], v[1], v[2]]);
                }
            }
            _ => {}
        }
    }
    // per-vertex normals only when there is one for every vertex
    if !normals.is_empty()
        && normals.len() == cloud.len() + cloud.dropped_nan
        && cloud.dropped_nan == 0
    {
        let mut c = Cloud {
            nrm: Some(Vec::new()),
            ..Default::default()
        };
        for (p, n) in cloud.pos.iter().zip(&normals) {
            c.push(*p, Some(*n), None);
        }
        c.color = channels(&rgb);
        rebase(&mut c, &xyz64);
        return Ok(c);
    }
    cloud.color = channels(&rgb);
    rebase(&mut cloud, &xyz64);
    Ok(cloud)
}

/// Per-vertex colours of a text format, when every vertex has one: 0..1
/// floats (every channel of the file at most 1) or 0..255, rounded and
/// clamped (NaN as 0).
fn channels(rgb: &[Option<[f32; 3]>]) -> Option<Vec<[u8; 3]>> {
    if rgb.is_empty() || rgb.iter().any(|c| c.is_none()) {
        return None;
    }
    let unit = rgb.iter().flatten().flatten().all(|&x| !(x > 1.0));
    let k = if unit { 255.0 } else { 1.0 };
    Some(
        rgb.iter()
            .flatten()
            .map(|c| c.map(|x| (x * k).round().clamp(0.0, 255.0) as u8))
            .collect(),
    )
}

/// The first three tokens in f64 (already parsed as f32, so they parse).
fn f64_triple(toks: &[&str]) -> [f64; 3] {
    [0, 1, 2].map(|a| toks[a].parse::<f64>().unwrap_or(f64::NAN))
}

fn read_off(path: &Path, bytes: &[u8]) -> Result<Cloud, InputError> {
    let t = text(path, bytes)?;
    let mut lines = t
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim()))
        .filter(|(_, l)| !l.is_empty());
    let (_, first) = lines
        .next()
        .ok_or_else(|| InputError::format(path, "empty file"))?;
    let mut rest_of_first: Vec<&str> = first.split_whitespace().skip(1).collect();
    let Some(prefix) = first
        .split_whitespace()
        .next()
        .and_then(|w| w.strip_suffix("OFF"))
    else {
        return Err(InputError::not_format(
            path,
            "not an OFF file (first line must be OFF)",
        ));
    };
    // [ST][C][N][4][n]OFF: each vertex x y z [nx ny nz] [r g b [a]] [s t]
    let has_normals = prefix.contains('N');
    let has_colors = prefix.contains('C');
    if rest_of_first.is_empty() {
        let (_, l) = lines
            .next()
            .ok_or_else(|| InputError::format(path, "missing vertex count"))?;
        rest_of_first = l.split_whitespace().collect();
    }
    let nv: usize = rest_of_first
        .first()
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| InputError::format(path, "bad vertex count"))?;
    if nv > bytes.len() / 6 + 1 {
        return Err(InputError::truncated(
            path,
            format!("truncated: the header says {nv} vertices, more than the file can hold"),
        ));
    }
    let mut cloud = Cloud::default();
    if has_normals {
        cloud.nrm = Some(Vec::new());
    }
    let mut xyz64: Vec<[f64; 3]> = Vec::new();
    let mut rgb: Vec<Option<[f32; 3]>> = Vec::new();
    for _ in 0..nv {
        let (no, l) = lines.next().ok_or_else(|| {
            InputError::truncated(
                path,
                format!("truncated: fewer than the {nv} vertices of the header"),
            )
        })?;
        let toks: Vec<&str> = l.split_whitespace().collect();
        let need = if has_normals { 6 } else { 3 };
        if toks.len() < need {
            return Err(InputError::format(
                path,
                format!("line {no}: expected {need} values"),
            ));
        }
        let v = floats(path, no, &toks[..need])?;
        let kept = cloud.len();
        cloud.push(
            [v[0], v[1], v[2]],
            has_normals.then(|| [v[3], v[4], v[5]]),
            None,
        );
        if cloud.len() > kept {
            xyz64.push(f64_triple(&toks[..3]));
            if has_colors {
                // (a colour-map index instead of r g b is not read)
                rgb.push(match toks.get(need..need + 3) {
                    Some(t) => {
                        let c = floats(path, no, t)?;
                        Some([c[0], c[1], c[2]])
                    }
                    None => None,
                });
            }
        }
    }
    cloud.color = channels(&rgb);
    rebase(&mut cloud, &xyz64);
    Ok(cloud)
}

/// A PLY property type by its name (`char` .. `double`, `int8` ..
/// `float64`), as the sample type the volumes use.
fn ply_type(name: &str) -> Option<DType> {
    Some(match name {
        "char" | "int8" => DType::I8,
        "uchar" | "uint8" => DType::U8,
        "short" | "int16" => DType::I16,
        "ushort" | "uint16" => DType::U16,
        "int" | "int32" => DType::I32,
        "uint" | "uint32" => DType::U32,
        "float" | "float32" => DType::F32,
        "double" | "float64" => DType::F64,
        _ => return None,
    })
}

#[derive(Debug)]
enum Prop {
    Scalar(String, DType),
    /// A list: the count's type (an integer type) and the values' type.
    List(DType, DType),
}

struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
}

impl Element {
    /// The smallest binary record: every scalar, and every list's count.
    fn min_record(&self) -> usize {
        self.props
            .iter()
            .map(|p| match p {
                Prop::Scalar(_, t) | Prop::List(t, _) => t.size(),
            })
            .sum()
    }

    /// The binary record's size when it has no lists.
    fn fixed_record(&self) -> Option<usize> {
        self.props
            .iter()
            .map(|p| match p {
                Prop::Scalar(_, t) => Some(t.size()),
                Prop::List(..) => None,
            })
            .sum()
    }
}

#[derive(PartialEq)]
enum Format {
    Ascii,
    Le,
    Be,
}

struct PlyHeader {
    format: Format,
    elements: Vec<Element>,
    /// `comment pss origin X Y Z`: the origin pss's 3DGS writer measured
    /// the positions from (a cloud far from the origin).
    origin: Option<[f64; 3]>,
    /// Offset of the first byte after `end_header`'s line.
    body: usize,
}

impl PlyHeader {
    /// Bytes up to the end of the vertex element, when a binary header fixes
    /// them (no lists up to it); `usize::MAX` when they overflow.
    fn extent(&self) -> Option<usize> {
        if self.format == Format::Ascii {
            return None;
        }
        let vi = self.elements.iter().position(|e| e.name == "vertex")?;
        let mut n = self.body;
        for e in &self.elements[..=vi] {
            let rec = e.fixed_record()?;
            n = match e.count.checked_mul(rec).and_then(|b| b.checked_add(n)) {
                Some(n) => n,
                None => return Some(usize::MAX),
            };
        }
        Some(n)
    }
}

fn parse_ply_header(path: &Path, bytes: &[u8]) -> Result<PlyHeader, InputError> {
    let end = bytes[..bytes.len().min(MAX_PLY_HEADER)]
        .windows(10)
        .position(|w| w == b"end_header")
        .ok_or_else(|| {
            InputError::format(
                path,
                format!("PLY header has no end_header (within its first {MAX_PLY_HEADER} bytes)"),
            )
        })?;
    let mut body = end + 10;
    while body < bytes.len() && bytes[body] != b'\n' {
        body += 1;
    }
    body += 1;
    let header = String::from_utf8_lossy(&bytes[..end]);
    let mut lines = header.lines();
    if lines.next().map(|l| l.trim()) != Some("ply") {
        return Err(InputError::not_format(
            path,
            "not a PLY file (no 'ply' magic)",
        ));
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut origin = None;
    for l in lines {
        let t: Vec<&str> = l.split_whitespace().collect();
        match t.first().copied() {
            Some("comment") if t.get(1) == Some(&"pss") && t.get(2) == Some(&"origin") => {
                let v: Vec<f64> = t[3..]
                    .iter()
                    .take(3)
                    .filter_map(|x| x.parse().ok())
                    .collect();
                if v.len() == 3 && v.iter().all(|x| x.is_finite()) {
                    origin = Some([v[0], v[1], v[2]]);
                }
            }
            Some("format") => {
                format = Some(match t.get(1).copied() {
                    Some("ascii") => Format::Ascii,
                    Some("binary_little_endian") => Format::Le,
                    Some("binary_big_endian") => Format::Be,
                    f => {
                        return Err(InputError::format(
                            path,
                            format!("unknown PLY format {f:?}"),
                        ))
                    }
                })
            }
            Some("element") => {
                let count = t
                    .get(2)
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| InputError::format(path, format!("bad element line {l:?}")))?;
                elements.push(Element {
                    name: t.get(1).unwrap_or(&"").to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            Some("property") => {
                let e = elements
                    .last_mut()
                    .ok_or_else(|| InputError::format(path, "property before any element"))?;
                let bad = || InputError::format(path, format!("bad property line {l:?}"));
                if t.get(1) == Some(&"list") {
                    let c = ply_type(t.get(2).ok_or_else(bad)?).ok_or_else(bad)?;
                    let v = ply_type(t.get(3).ok_or_else(bad)?).ok_or_else(bad)?;
                    if matches!(c, DType::F32 | DType::F64) {
                        return Err(InputError::format(
                            path,
                            format!("{l:?}: a list count must have an integer type"),
                        ));
                    }
                    e.props.push(Prop::List(c, v));
                } else {
                    let ty = ply_type(t.get(1).ok_or_else(bad)?).ok_or_else(|| {
                        InputError::format(path, format!("unknown PLY type in {l:?}"))
                    })?;
                    e.props
                        .push(Prop::Scalar(t.get(2).ok_or_else(bad)?.to_string(), ty));
                }
            }
            _ => {}
        }
    }
    let format = format.ok_or_else(|| InputError::format(path, "PLY header has no format line"))?;
    Ok(PlyHeader {
        format,
        elements,
        origin,
        body,
    })
}

fn read_ply(path: &Path, bytes: &[u8]) -> Result<Cloud, InputError> {
    let PlyHeader {
        format,
        elements,
        origin,
        body,
    } = parse_ply_header(path, bytes)?;
    let vi = elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| InputError::format(path, "PLY has no vertex element"))?;
    let find = |n: &str| {
        elements[vi]
            .props
            .iter()
            .position(|p| matches!(p, Prop::Scalar(s, _) if s == n))
    };
    let (ix, iy, iz) = match (find("x"), find("y"), find("z")) {
        (Some(a), Some(b), Some(c)) => (a, b, c),
        _ => return Err(InputError::format(path, "PLY vertices lack x, y or z")),
    };
    let normal = match (find("nx"), find("ny"), find("nz")) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    let color = match (
        // `diffuse_*`: what some scanners' and older tools' PLY names them
        find("red").or(find("r")).or(find("diffuse_red")),
        find("green").or(find("g")).or(find("diffuse_green")),
        find("blue").or(find("b")).or(find("diffuse_blue")),
    ) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    // `scalar_radius`: pss's CloudCompare layout, and what CloudCompare
    // writes for a scalar field named `radius`
    let radius = find("radius").or(find("scalar_radius"));
    // a 3D Gaussian Splatting PLY: colour from f_dc, the disc's radius from
    // the two larger scales, the normal along the smallest scale's axis
    let gauss = match (
        [find("f_dc_0"), find("f_dc_1"), find("f_dc_2")],
        [find("scale_0"), find("scale_1"), find("scale_2")],
        [find("rot_0"), find("rot_1"), find("rot_2"), find("rot_3")],
    ) {
        (
            [Some(a), Some(b), Some(c)],
            [Some(d), Some(e), Some(f)],
            [Some(g), Some(h), Some(i), Some(j)],
        ) => Some(Gauss {
            dc: [a, b, c],
            scale: [d, e, f],
            rot: [g, h, i, j],
        }),
        _ => None,
    };
    let mut cloud = Cloud {
        nrm: (normal.is_some() || gauss.is_some()).then(Vec::new),
        color: (color.is_some() || gauss.is_some()).then(Vec::new),
        radius: (radius.is_some() || gauss.is_some()).then(Vec::new),
        ..Default::default()
    };
    let nv = elements[vi].count;
    let body = body.min(bytes.len());
    // every count before anything is read or allocated: binary records take
    // at least their scalars and list counts, ascii records a line each; an
    // element without properties takes nothing, but a count beyond the
    // file's bytes is not a file's
    let mut left = bytes.len() - body;
    for e in &elements[..=vi] {
        let need = if format == Format::Ascii || e.props.is_empty() {
            Some(e.count)
        } else {
            e.count.checked_mul(e.min_record())
        };
        if need.is_none_or(|n| n > left) {
            return Err(InputError::truncated(
                path,
                format!(
                    "truncated: element {} has {} records, more than the {left} bytes left in the file hold",
                    e.name, e.count
                ),
            ));
        }
        if format != Format::Ascii {
            left -= e.count * e.min_record();
        }
    }
    cloud.pos.reserve(nv.min(bytes.len() / 8));
    // the kept vertices' positions in f64, for [`rebase`]
    let mut xyz64: Vec<[f64; 3]> = Vec::with_capacity(nv.min(bytes.len() / 8));
    let mut vals = vec![0f64; elements[vi].props.len()];
    // float colours in 0..1; 16-bit ones (PDAL's, LAS-derived) in 0..65535
    let to_color = |v: f64, ty: DType| -> u8 {
        match ty {
            DType::F32 | DType::F64 => (v.clamp(0.0, 1.0) * 255.0).round() as u8,
            DType::U16 | DType::I16 => (v.clamp(0.0, 65535.0) / 257.0).round() as u8,
            _ => v.clamp(0.0, 255.0) as u8,
        }
    };
    if format == Format::Ascii {
        let text = std::str::from_utf8(&bytes[body..])
            .map_err(|_| InputError::format(path, "ascii PLY body is not text"))?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        for e in elements[..vi].iter().filter(|e| !e.props.is_empty()) {
            for _ in 0..e.count {
                lines.next().ok_or_else(|| {
                    InputError::truncated(path, format!("truncated in element {}", e.name))
                })?;
            }
        }
        for i in 0..nv {
            let l = lines.next().ok_or_else(|| {
                InputError::truncated(path, format!("truncated: {i} of {nv} vertices"))
            })?;
            let toks: Vec<&str> = l.split_whitespace().collect();
            // a vertex line holds exactly its properties: a longer one is
            // another element's (a header that promises more vertices than
            // the file has, followed by faces)
            let lists = elements[vi]
                .props
                .iter()
                .any(|p| matches!(p, Prop::List(..)));
            if !lists && toks.len() != elements[vi].props.len() {
                return Err(InputError::format(
                    path,
                    format!(
                        "vertex {i}: {} values where the header declares {} properties (line {l:?}; does the header promise more vertices than the file has?)",
                        toks.len(),
                        elements[vi].props.len()
                    ),
                ));
            }
            let mut k = 0;
            for (pi, p) in elements[vi].props.iter().enumerate() {
                let t = toks.get(k).ok_or_else(|| {
                    InputError::format(path, format!("vertex {i}: too few values"))
                })?;
                match p {
                    Prop::Scalar(..) => {
                        vals[pi] = t.parse::<f64>().map_err(|_| {
                            InputError::format(path, format!("vertex {i}: bad number {t:?}"))
                        })?;
                        k += 1;
                    }
                    Prop::List(..) => {
                        let n: usize = t.parse().map_err(|_| {
                            InputError::format(path, format!("vertex {i}: bad list count {t:?}"))
                        })?;
                        if n >= toks.len() - k {
                            return Err(InputError::format(
                                path,
                                format!("vertex {i}: a list of {n} values is longer than its line"),
                            ));
                        }
                        k += 1 + n;
                    }
                }
            }
            push_vertex(
                &mut cloud,
                &mut xyz64,
                &vals,
                [ix, iy, iz],
                normal,
                color,
                radius,
                gauss.as_ref(),
                &elements[vi].props,
                to_color,
            );
        }
        // the elements after the vertices (faces, edges) are not read, but a
        // file that ends before them is damaged: refused, as MeshLab and
        // Open3D refuse it
        let want: usize = elements[vi + 1..]
            .iter()
            .filter(|e| !e.props.is_empty())
            .fold(0usize, |n, e| n.saturating_add(e.count));
        let have = lines.take(want).count();
        if have < want {
            return Err(InputError::truncated(
                path,
                format!(
                    "truncated after the vertices: {have} of the {want} lines of element {} and after",
                    elements[vi + 1].name
                ),
            ));
        }
    } else {
        let big = format == Format::Be;
        let mut at = body;
        // the elements after the vertices are not read, but a file that
        // ends before them is damaged (a download cut short): walked, list
        // counts and all, only as far as the bytes go, and refused where it
        // ends early
        for (ei, e) in elements.iter().enumerate() {
            let after = ei > vi;
            let need = |at: usize, n: usize, r: usize| -> Result<(), InputError> {
                if n <= bytes.len() - at.min(bytes.len()) {
                    Ok(())
                } else if after {
                    Err(InputError::truncated(
                        path,
                        format!(
                            "truncated after the vertices: element {} ends at record {r} of {}",
                            e.name, e.count
                        ),
                    ))
                } else {
                    Err(InputError::truncated(
                        path,
                        "truncated: binary PLY data ends early",
                    ))
                }
            };
            if ei != vi {
                if let Some(rec) = e.fixed_record() {
                    // before the vertices: checked above to fit in the file
                    let fits = e
                        .count
                        .checked_mul(rec)
                        .is_some_and(|n| n <= bytes.len() - at);
                    if after && !fits {
                        return Err(InputError::truncated(
                            path,
                            format!(
                                "truncated after the vertices: element {} ({} records of {rec} bytes) ends past the file's end",
                                e.name, e.count
                            ),
                        ));
                    }
                    at += e.count * rec;
                    continue;
                }
            }
            for r in 0..e.count {
                for (pi, p) in e.props.iter().enumerate() {
                    match p {
                        Prop::Scalar(_, t) => {
                            need(at, t.size(), r)?;
                            if ei == vi {
                                vals[pi] = t.value_at(&bytes[at..], big);
                            }
                            at += t.size();
                        }
                        Prop::List(c, v) => {
                            need(at, c.size(), r)?;
                            let n = c.value_at(&bytes[at..], big);
                            if n < 0.0 {
                                return Err(InputError::format(
                                    path,
                                    format!(
                                        "element {} record {r}: negative list count {n}",
                                        e.name
                                    ),
                                ));
                            }
                            at += c.size();
                            // n < 2^32 and at most 8 bytes a value: no overflow
                            let len = n as usize * v.size();
                            need(at, len, r)?;
                            at += len;
                        }
                    }
                }
                if ei == vi {
                    push_vertex(
                        &mut cloud,
                        &mut xyz64,
                        &vals,
                        [ix, iy, iz],
                        normal,
                        color,
                        radius,
                        gauss.as_ref(),
                        &e.props,
                        to_color,
                    );
                }
            }
        }
    }
    match origin {
        // pss's own 3DGS of a far cloud: positions relative to it, as kept
        Some(o) => cloud.origin = o,
        None => rebase(&mut cloud, &xyz64),
    }
    Ok(cloud)
}

/// How far from the origin, in multiples of its bounding box's diagonal, a
/// cloud's box may lie before the PLY and XYZ readers measure its positions
/// from a nearer origin: its box's centre, rounded.
pub const REBASE_FROM: f64 = 64.0;

/// Measures the positions from the box's centre, rounded to a power of ten
/// below the diagonal (UTM eastings 500,012.3 .. 500,031.9 get the origin
/// 500,020), when the box lies farther than [`REBASE_FROM`] diagonals from
/// the origin: as float32 world coordinates such a cloud is quantised
/// (0.25 m at 4e6 m) coarser than its spacing. `xyz` holds the kept points'
/// positions as read, in f64; a cloud near the origin keeps them as read.
/// The writers add the origin back (`pss_io::sink::open_at`).
pub fn rebase(cloud: &mut Cloud, xyz: &[[f64; 3]]) {
    if xyz.is_empty() || xyz.len() != cloud.pos.len() {
        return;
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in xyz {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let diag = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt();
    let far = (0..3)
        .map(|a| lo[a].abs().max(hi[a].abs()))
        .fold(0.0, f64::max);
    if !(far > REBASE_FROM * diag) || !diag.is_finite() || !(diag > 0.0) {
        return;
    }
    let q = 10f64.powf(diag.log10().floor());
    let origin = [0, 1, 2].map(|a| ((lo[a] + hi[a]) / 2.0 / q).round() * q);
    for (p, x) in cloud.pos.iter_mut().zip(xyz) {
        *p = [0, 1, 2].map(|a| (x[a] - origin[a]) as f32);
    }
    cloud.origin = origin;
}

/// A PLY mesh: its vertices as a cloud (as [`read`] gives them) and its
/// faces (element `face`, list `vertex_indices` or `vertex_index`), polygons
/// split into fans of triangles. Refused when the file has no faces, when a
/// face names a vertex the file does not have, or when a vertex is not
/// finite (the faces' indices would not match the cloud's).
pub fn read_mesh(path: &Path) -> Result<(Cloud, Vec<[u32; 3]>), InputError> {
    // read and inflated once, whole (the faces follow the vertices)
    with_file(path, |raw| {
        if raw.starts_with(&[0x1f, 0x8b]) {
            let inflated = inflate_within(
                path,
                raw,
                available_memory().map_or(u64::MAX / 2, |a| a / 2),
            )?;
            mesh_from_bytes(path, &inflated)
        } else {
            mesh_from_bytes(path, raw)
        }
    })
}

/// The problem [`read_mesh`] names for a PLY without a `face` element (a
/// point cloud, not a mesh).
pub const NO_FACE_ELEMENT: &str = "PLY has no face element";

/// The problem [`read_mesh`] names for a PLY whose `face` element holds no
/// polygon of three vertices or more.
pub const NO_TRIANGLES: &str = "PLY has no triangles";

/// [`read_mesh`] of a PLY's (inflated) bytes (standard input's, read
/// whole), named `path` in errors.
pub fn mesh_from_bytes(path: &Path, bytes: &[u8]) -> Result<(Cloud, Vec<[u32; 3]>), InputError> {
    let cloud = read_bytes(path, bytes)?;
    if cloud.dropped_nan > 0 {
        return Err(InputError::format(
            path,
            format!(
                "{} vertices are not finite: the faces cannot be kept",
                cloud.dropped_nan
            ),
        ));
    }
    if !bytes.starts_with(b"ply") {
        return Err(InputError::unsupported(
            path,
            "faces are read from PLY files only",
        ));
    }
    let h = parse_ply_header(path, bytes)?;
    let fi = h
        .elements
        .iter()
        .position(|e| e.name == "face")
        .ok_or_else(|| InputError::format(path, NO_FACE_ELEMENT))?;
    let li = h.elements[fi]
        .props
        .iter()
        .position(|p| matches!(p, Prop::List(..)))
        .ok_or_else(|| InputError::format(path, "PLY faces have no vertex index list"))?;
    let nv = cloud.len();
    let mut tri = Vec::new();
    let mut poly: Vec<f64> = Vec::new();
    let mut emit = |poly: &[f64], r: usize| -> Result<(), InputError> {
        for &v in poly {
            if !(v >= 0.0 && v < nv as f64) || v.fract() != 0.0 {
                return Err(InputError::format(
                    path,
                    format!("face {r} names vertex {v}, but there are {nv}"),
                ));
            }
        }
        for k in 2..poly.len() {
            tri.push([poly[0] as u32, poly[k - 1] as u32, poly[k] as u32]);
        }
        Ok(())
    };
    if h.format == Format::Ascii {
        let text = std::str::from_utf8(&bytes[h.body.min(bytes.len())..])
            .map_err(|_| InputError::format(path, "ascii PLY body is not text"))?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        for e in h.elements[..fi].iter().filter(|e| !e.props.is_empty()) {
            for _ in 0..e.count {
                lines.next().ok_or_else(|| {
                    InputError::truncated(path, format!("truncated in element {}", e.name))
                })?;
            }
        }
        for r in 0..h.elements[fi].count {
            let l = lines
                .next()
                .ok_or_else(|| InputError::truncated(path, format!("truncated: face {r}")))?;
            let toks: Vec<&str> = l.split_whitespace().collect();
            let mut k = 0;
            for (pi, p) in h.elements[fi].props.iter().enumerate() {
                let bad = || InputError::format(path, format!("face {r}: bad values {l:?}"));
                match p {
                    Prop::Scalar(..) => k += 1,
                    Prop::List(..) => {
                        let n: usize = toks.get(k).and_then(|t| t.parse().ok()).ok_or_else(bad)?;
                        if n > toks.len().saturating_sub(k + 1) {
                            return Err(bad());
                        }
                        if pi == li {
                            poly.clear();
                            for t in &toks[k + 1..k + 1 + n] {
                                poly.push(t.parse().map_err(|_| bad())?);
                            }
                        }
                        k += 1 + n;
                    }
                }
            }
            emit(&poly, r)?;
        }
    } else {
        let big = h.format == Format::Be;
        let mut at = h.body;
        let short = || InputError::truncated(path, "truncated: binary PLY data ends early");
        for (ei, e) in h.elements.iter().enumerate().take(fi + 1) {
            if ei != fi {
                if let Some(rec) = e.fixed_record() {
                    at = e
                        .count
                        .checked_mul(rec)
                        .and_then(|n| n.checked_add(at))
                        .ok_or_else(short)?;
                    continue;
                }
            }
            for r in 0..e.count {
                for (pi, p) in e.props.iter().enumerate() {
                    match p {
                        Prop::Scalar(_, t) => at += t.size(),
                        Prop::List(c, v) => {
                            if at + c.size() > bytes.len() {
                                return Err(short());
                            }
                            let n = c.value_at(&bytes[at..], big);
                            if n < 0.0 {
                                return Err(InputError::format(
                                    path,
                                    format!("element {} record {r}: negative list count", e.name),
                                ));
                            }
                            at += c.size();
                            let len = n as usize * v.size();
                            if at + len > bytes.len() {
                                return Err(short());
                            }
                            if ei == fi && pi == li {
                                poly.clear();
                                poly.extend(
                                    (0..n as usize)
                                        .map(|m| v.value_at(&bytes[at + m * v.size()..], big)),
                                );
                            }
                            at += len;
                        }
                    }
                }
                if ei == fi {
                    if at > bytes.len() {
                        return Err(short());
                    }
                    emit(&poly, r)?;
                }
            }
        }
    }
    if tri.is_empty() {
        return Err(InputError::format(path, NO_TRIANGLES));
    }
    Ok((cloud, tri))
}

/// The property indices of a 3DGS PLY's splat.
struct Gauss {
    dc: [usize; 3],
    scale: [usize; 3],
    rot: [usize; 4],
}

impl Gauss {
    /// (normal, colour, radius) of a splat: the colour `0.5 + C0 f_dc`; the
    /// radius the geometric mean of the two larger scales (stored as logs);
    /// the normal the rotated axis of the smallest scale when the splat is
    /// flat (smallest under half the middle one), else none.
    fn decode(&self, vals: &[f64]) -> ([f32; 3], [u8; 3], f32) {
        let c = self.dc.map(|i| {
            let v = 0.5 + crate::ply::SH_C0 as f64 * vals[i];
            (v.clamp(0.0, 1.0) * 255.0).round() as u8
        });
        let s = self.scale.map(|i| vals[i]);
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| s[a].total_cmp(&s[b]));
        let radius = (0.5 * (s[order[1]] + s[order[2]])).exp() as f32;
        let q = self.rot.map(|i| vals[i]);
        let l = (q.iter().map(|x| x * x).sum::<f64>()).sqrt();
        let flat = s[order[0]] < s[order[1]] - std::f64::consts::LN_2;
        let n = if l > 0.0 && l.is_finite() && flat {
            let [w, x, y, z] = q.map(|v| v / l);
            // the columns of the rotation matrix of (w, x, y, z)
            let m = [
                [
                    1.0 - 2.0 * (y * y + z * z),
                    2.0 * (x * y + w * z),
                    2.0 * (x * z - w * y),
                ],
                [
                    2.0 * (x * y - w * z),
                    1.0 - 2.0 * (x * x + z * z),
                    2.0 * (y * z + w * x),
                ],
                [
                    2.0 * (x * z + w * y),
                    2.0 * (y * z - w * x),
                    1.0 - 2.0 * (x * x + y * y),
                ],
            ];
            m[order[0]].map(|v| v as f32)
        } else {
            [0.0; 3]
        };
        (n, c, radius)
    }
}

#[allow(clippy::too_many_arguments)]
fn push_vertex(
    cloud: &mut Cloud,
    xyz64: &mut Vec<[f64; 3]>,
    vals: &[f64],
    xyz: [usize; 3],
    normal: Option<[usize; 3]>,
    color: Option<[usize; 3]>,
    radius: Option<usize>,
    gauss: Option<&Gauss>,
    props: &[Prop],
    to_color: impl Fn(f64, DType) -> u8,
) {
    let p = xyz.map(|i| vals[i] as f32);
    if p.iter().all(|x| x.is_finite()) {
        xyz64.push(xyz.map(|i| vals[i]));
    }
    if let Some(g) = gauss {
        let (n, c, r) = g.decode(vals);
        cloud.push_with_radius(p, Some(n), Some(c), Some(r));
        return;
    }
    let n = normal.map(|ix| ix.map(|i| vals[i] as f32));
    let c = color.map(|ix| {
        ix.map(|i| match &props[i] {
            Prop::Scalar(_, t) => to_color(vals[i], *t),
            Prop::List(..) => 0,
        })
    });
    cloud.push_with_radius(p, n, c, radius.map(|i| vals[i] as f32));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gz(b: &[u8]) -> Vec<u8> {
        use std::io::Write;
        let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        e.write_all(b).unwrap();
        e.finish().unwrap()
    }

    #[test]
    fn inflation_stops_at_the_bound() {
        let p = Path::new("bomb.xyz.gz");
        // text: inflated up to the bound, then refused
        let mut text = b"1 2 3\n".to_vec();
        text.resize(3 << 20, b' ');
        let z = gz(&text);
        let e = inflate_within(p, &z, 1 << 20).unwrap_err().to_string();
        assert!(e.contains("more than 1048576 bytes"), "{e}");
        assert_eq!(inflate_within(p, &z, 4 << 20).unwrap(), text);
        // a binary PLY: inflated to the end of its vertices only, whatever follows
        let mut ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
        let need = ply.len() + 12;
        ply.resize(need + (8 << 20), 0);
        let out = inflate_within(p, &gz(&ply), 1 << 20).unwrap();
        assert_eq!(out.len(), need.max(MAX_PLY_HEADER.min(1 << 20)));
        // ... and refused when its header alone asks for more than the bound
        let mut ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 100000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
        ply.resize(4096, 0);
        let e = inflate_within(p, &gz(&ply), 1 << 20)
            .unwrap_err()
            .to_string();
        assert!(e.contains("PLY header describes 1200000"), "{e}");
    }

    /// An ascii PLY whose header promises more vertices than the file holds
    /// is refused, not read on into the faces (a user's truncated export).
    #[test]
    fn ascii_vertices_hold_exactly_their_properties() {
        let ok = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 1 1\n";
        assert_eq!(read_bytes(Path::new("a.ply"), ok).unwrap().len(), 2);
        let bad = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 1 1\n3 0 1 1\n";
        let e = read_bytes(Path::new("a.ply"), bad).unwrap_err().to_string();
        assert!(e.contains("vertex 2: 4 values"), "{e}");
    }

    /// Vertex colours in OBJ (`v x y z r g b`, 0..1 or 0..255) and OFF
    /// (`COFF` / `CNOFF`, after the normals) are read; a file where one
    /// vertex lacks them, or a plain `NOFF`, has none.
    #[test]
    fn text_formats_read_vertex_colours() {
        let obj = b"v 0 0 0 1 0 0.5\nv 1 0 0 0 0.2 1\nvn 0 0 1\nvn 0 0 1\n";
        let c = read_bytes(Path::new("a.obj"), obj).unwrap();
        assert_eq!(c.color, Some(vec![[255, 0, 128], [0, 51, 255]]));
        assert!(c.nrm.is_some());
        let obj255 = b"v 0 0 0 255 0 128\nv 1 0 0 0 51 255\n";
        let c = read_bytes(Path::new("a.obj"), obj255).unwrap();
        assert_eq!(c.color, Some(vec![[255, 0, 128], [0, 51, 255]]));
        let partial = b"v 0 0 0 1 0 0.5\nv 1 0 0\n";
        assert_eq!(read_bytes(Path::new("a.obj"), partial).unwrap().color, None);
        let off = b"CNOFF\n2 0 0\n0 0 0 0 0 1 255 0 128 255\n1 0 0 0 0 1 0 51 255 255\n";
        let c = read_bytes(Path::new("a.off"), off).unwrap();
        assert_eq!(c.color, Some(vec![[255, 0, 128], [0, 51, 255]]));
        assert_eq!(c.nrm.as_ref().unwrap()[1], [0.0, 0.0, 1.0]);
        let coff = b"COFF\n2 0 0\n0 0 0 1 0 0.5 1\n1 0 0 0 0.2 1 1\n";
        let c = read_bytes(Path::new("a.off"), coff).unwrap();
        assert_eq!(c.color, Some(vec![[255, 0, 128], [0, 51, 255]]));
        assert!(c.nrm.is_none());
        let noff = b"NOFF\n1 0 0\n0 0 0 0 0 1\n";
        assert_eq!(read_bytes(Path::new("a.off"), noff).unwrap().color, None);
    }

    /// A cloud in UTM coordinates (eastings 5e5, northings 4.1e6, a few
    /// metres across, as photogrammetry and lidar exports write them in
    /// double PLY or text) is measured from its box's centre, rounded, with
    /// every position kept to f64's precision; as float32 world coordinates
    /// it was quantised at 0.25-0.5 m and refused by every command. A cloud
    /// near the origin keeps its positions as read.
    #[test]
    fn a_cloud_far_from_the_origin_is_measured_from_its_centre() {
        let pts: Vec<[f64; 3]> = (0..50)
            .map(|i| {
                let t = i as f64 * 0.37;
                [
                    500_012.3 + 3.0 * t.cos(),
                    4_100_007.9 + 3.0 * t.sin(),
                    251.25 + 0.01 * i as f64,
                ]
            })
            .collect();
        let mut ply = format!("ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z\nend_header\n", pts.len()).into_bytes();
        let (mut xyz, mut obj) = (String::new(), String::new());
        let mut off = format!("OFF\n{} 0 0\n", pts.len());
        for p in &pts {
            for v in p {
                ply.extend_from_slice(&v.to_le_bytes());
            }
            xyz += &format!("{} {} {}\n", p[0], p[1], p[2]);
            obj += &format!("v {} {} {}\n", p[0], p[1], p[2]);
            off += &format!("{} {} {}\n", p[0], p[1], p[2]);
        }
        let files = [
            ("utm.ply", ply),
            ("utm.xyz", xyz.into_bytes()),
            ("utm.obj", obj.into_bytes()),
            ("utm.off", off.into_bytes()),
        ];
        for (name, bytes) in files {
            let c = read_bytes(Path::new(name), &bytes).unwrap();
            assert_eq!(c.origin, [500_012.0, 4_100_008.0, 251.0], "{name}");
            for (p, q) in c.pos.iter().zip(&pts) {
                for a in 0..3 {
                    let world = c.origin[a] + p[a] as f64;
                    assert!((world - q[a]).abs() < 1e-5, "{name}: {world} for {}", q[a]);
                }
            }
        }
        // pss's 3DGS of such a cloud keeps x y z relative to the origin it
        // names in a comment: read back at it
        let g = b"ply\nformat ascii 1.0\ncomment pss origin 500000.0 4100000.0 -0.0 (x y z are relative to it)\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0.5 0 0\n1.5 1 1\n";
        let c = read_bytes(Path::new("g.ply"), g).unwrap();
        assert_eq!(c.origin, [500_000.0, 4_100_000.0, 0.0]);
        assert_eq!(c.pos[0], [0.5, 0.0, 0.0]);
        // near the origin (and 64 diagonals from it at most): as read
        let near = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty double x\nproperty double y\nproperty double z\nend_header\n100.1 0 0\n101.1 1 1\n";
        let c = read_bytes(Path::new("a.ply"), near).unwrap();
        assert_eq!(c.origin, [0.0; 3]);
        assert_eq!(c.pos[0], [100.1f32, 0.0, 0.0]);
    }
}
