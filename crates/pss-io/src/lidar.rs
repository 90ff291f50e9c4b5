//! LAS and LAZ point clouds (ASPRS LAS 1.0 to 1.4, point formats 0 to 10),
//! read with the `las` crate, LAZ through its `laz` feature (LASzip in pure
//! Rust).
//!
//! - **Positions**: LAS stores scaled integers `X * scale + offset`, usually
//!   UTM-sized (1e5..1e7 m), which f32 cannot hold to the millimetre. The
//!   cloud's [`Cloud::origin`] is the centre of the points' integer box (on
//!   the file's lattice, so `origin` is a multiple of the scale plus the
//!   offset) and `pos` the integer differences times the scale, rounded once
//!   to f32: a point `d` from the centre is off by at most `d * 2^-24` (a
//!   10 km tile: 0.3 mm at its edge).
//! - **Colour**: RGB (formats 2, 3, 5, 7, 8, 10) scaled from 16 to 8 bits
//!   (`round(c * 255 / 65535)`), or taken as is when no channel of any point
//!   exceeds 255 (writers that put 8-bit values in the 16-bit fields).
//!   Without RGB, or with RGB all zero, the intensity is the grey level:
//!   `round(i * 255 / (2^b - 1))` with b the least of 8, 12, 16 bits that
//!   holds the largest intensity; all-zero intensity gives no colour. The
//!   largest values are the whole file's, so a class filter keeps colours.
//! - **Classes**: [`LasOptions::classes`] keeps only points of those ASPRS
//!   classes (the low 5 bits of formats 0-5, the class byte of 6-10).
//!   Withheld, synthetic and overlap points are kept; waveform packets and
//!   extra bytes are ignored.
//!
//! Before the `las` crate sees a byte, the header is checked against the
//! file: header size, the VLRs within the point data offset, the point
//! records (count x record length) within the file for LAS, the EVLRs within
//! the file, finite non-zero scales and finite offsets; for LAZ the LASzip
//! VLR's items against the record length and the chunk table's count
//! against the compressed bytes (the decoder allocates an entry per chunk).

use crate::InputError;
use pss_core::Cloud;
use std::path::Path;

/// What to keep of a LAS/LAZ file.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LasOptions {
    /// Only these ASPRS classes (`--class 2,6`); `None`: every point.
    pub classes: Option<Vec<u8>>,
}

/// Whether `name` (lower case, without `.gz`) or the bytes' magic say LAS.
pub fn is_las(name: &str, bytes: &[u8]) -> bool {
    name.ends_with(".las") || name.ends_with(".laz") || bytes.starts_with(b"LASF")
}

/// The smallest record of each point format (0..=10), in bytes.
const RECORD_MIN: [u16; 11] = [20, 28, 26, 34, 57, 63, 30, 36, 38, 59, 67];

/// Points decoded per batch (bounds the decoder's buffer).
const BATCH: u64 = 1 << 16;

fn u16_at(b: &[u8], o: usize) -> u16 {
    u16::from_le_bytes([b[o], b[o + 1]])
}
fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes(b[o..o + 4].try_into().unwrap())
}
fn u64_at(b: &[u8], o: usize) -> u64 {
    u64::from_le_bytes(b[o..o + 8].try_into().unwrap())
}
fn f64_at(b: &[u8], o: usize) -> f64 {
    f64::from_le_bytes(b[o..o + 8].try_into().unwrap())
}

/// The header's numbers that the reader relies on, checked against the file.
#[derive(Debug)]
struct Checked {
    count: u64,
    file_len: u64,
    version: (u8, u8),
    format: u8,
    compressed: bool,
    scale: [f64; 3],
    offset: [f64; 3],
}

/// The ASPRS name of a class (LAS 1.4 table 17), for messages.
fn class_name(c: u8) -> &'static str {
    match c {
        0 => "never classified",
        1 => "unclassified",
        2 => "ground",
        3 => "low vegetation",
        4 => "medium vegetation",
        5 => "high vegetation",
        6 => "building",
        7 => "low noise",
        9 => "water",
        10 => "rail",
        11 => "road surface",
        13 => "wire guard",
        14 => "wire conductor",
        15 => "transmission tower",
        16 => "wire connector",
        17 => "bridge deck",
        18 => "high noise",
        _ => "reserved or user",
    }
}

/// Checks the header, VLRs, EVLRs and (LAZ) the LASzip VLR and chunk table
/// against the file's length, before any of it is used.
fn check(path: &Path, b: &[u8]) -> Result<Checked, InputError> {
    let bad = |m: String| InputError::format(path, m);
    let len = b.len() as u64;
    if !b.starts_with(b"LASF") {
        return Err(InputError::not_format(
            path,
            "not a LAS file (no LASF signature)",
        ));
    }
    if b.len() < 227 {
        return Err(InputError::truncated(
            path,
            format!("truncated: {len} bytes, less than a LAS header's 227"),
        ));
    }
    let (major, minor) = (b[24], b[25]);
    if major != 1 || minor > 4 {
        return Err(InputError::unsupported(
            path,
            format!("LAS version {major}.{minor} (1.0 to 1.4 are read)"),
        ));
    }
    let header_size = u16_at(b, 94) as u64;
    let need = match minor {
        0..=2 => 227,
        3 => 235,
        _ => 375,
    };
    if header_size < need {
        return Err(bad(format!(
            "header size {header_size} is less than LAS 1.{minor}'s {need} bytes"
        )));
    }
    if header_size > len {
        return Err(InputError::truncated(
            path,
            format!("truncated: the header's {header_size} bytes are more than the file's {len}"),
        ));
    }
    let data = u32_at(b, 96) as u64;
    if data < header_size || data > len {
        return Err(bad(format!(
            "offset to point data {data} is outside the file's {header_size}..{len} bytes after the header"
        )));
    }
    let n_vlr = u32_at(b, 100);
    let format_byte = b[104];
    let compressed = format_byte & 0xc0 != 0;
    let format = format_byte & 0x3f;
    if format > 10 {
        return Err(InputError::unsupported(
            path,
            format!("point format {format} (0 to 10 are read)"),
        ));
    }
    let record = u16_at(b, 105) as u64;
    if record < RECORD_MIN[format as usize] as u64 {
        return Err(bad(format!(
            "point record length {record} is less than point format {format}'s {} bytes",
            RECORD_MIN[format as usize]
        )));
    }
    let legacy = u32_at(b, 107) as u64;
    let count = if minor >= 4 {
        let wide = u64_at(b, 247);
        if legacy != 0 && wide != 0 && legacy != wide {
            return Err(bad(format!(
                "the header's point counts disagree ({legacy} and {wide})"
            )));
        }
        legacy.max(wide)
    } else {
        legacy
    };
    let scale = [0, 1, 2].map(|a| f64_at(b, 131 + 8 * a));
    let offset = [0, 1, 2].map(|a| f64_at(b, 155 + 8 * a));
    if scale.iter().any(|s| !s.is_finite() || *s == 0.0) {
        return Err(bad(format!(
            "scale factors {scale:?} must be finite and non-zero"
        )));
    }
    if offset.iter().any(|o| !o.is_finite()) {
        return Err(bad(format!("offsets {offset:?} must be finite")));
    }
    // VLRs: 54-byte headers and their data, all before the point data
    let mut at = header_size;
    let mut laszip = None;
    for i in 0..n_vlr {
        if at + 54 > data {
            return Err(bad(format!(
                "VLR {i} of {n_vlr} runs past the offset to point data ({data})"
            )));
        }
        let o = at as usize;
        let n = u16_at(b, o + 20) as u64;
        if at + 54 + n > data {
            return Err(bad(format!(
                "VLR {i} ({n} bytes) runs past the offset to point data ({data})"
            )));
        }
        if &b[o + 2..o + 16] == b"laszip encoded" && u16_at(b, o + 18) == 22204 {
            laszip = Some((o + 54, n as usize));
        }
        at += 54 + n;
    }
    // EVLRs (1.4): each a 60-byte header and its data, inside the file
    if minor >= 4 {
        let (start, n_evlr) = (u64_at(b, 235), u32_at(b, 243));
        if n_evlr > 0 {
            let mut at = start;
            for i in 0..n_evlr {
                let fits = at.checked_add(60).is_some_and(|e| e <= len);
                let n = if fits { u64_at(b, at as usize + 20) } else { 0 };
                match at.checked_add(60).and_then(|e| e.checked_add(n)) {
                    Some(end) if fits && end <= len => at = end,
                    _ => {
                        return Err(InputError::truncated(path, format!(
                            "EVLR {i} of {n_evlr} (at byte {at}) runs past the end of the file ({len} bytes)"
                        )))
                    }
                }
            }
        }
    }
    // a count the file cannot hold is truncation, said before memory (a
    // header claiming 4e9 points in a file of 100 said it needed 150 GiB)
    if !compressed {
        let need = count as u128 * record as u128;
        if data as u128 + need > len as u128 {
            return Err(InputError::truncated(path, format!(
                "truncated: {count} points of {record} bytes need {need} bytes after offset {data}, the file has {}",
                len - data
            )));
        }
    }
    let mem = count as u128 * 40;
    if let Some(avail) = crate::available_memory() {
        if mem > avail as u128 {
            return Err(InputError::too_large(
                path,
                format!(
                    "{count} points need {} MiB, more than the {} MiB of memory available",
                    mem >> 20,
                    avail >> 20
                ),
            ));
        }
    }
    if !compressed {
        return Ok(Checked {
            count,
            file_len: len,
            version: (major, minor),
            format,
            compressed,
            scale,
            offset,
        });
    }
    // LAZ: the LASzip VLR's items make up the record, and the chunk table
    // holds no more chunks than there are compressed bytes
    let (o, n) = laszip.ok_or_else(|| {
        bad("compressed point format but no LASzip VLR (laszip encoded 22204)".into())
    })?;
    if n < 34 {
        return Err(bad(format!("LASzip VLR of {n} bytes, less than 34")));
    }
    let items = u16_at(b, o + 32) as usize;
    if 34 + 6 * items > n {
        return Err(bad(format!(
            "LASzip VLR lists {items} items, more than its {n} bytes hold"
        )));
    }
    let sizes: u64 = (0..items)
        .map(|k| u16_at(b, o + 34 + 6 * k + 2) as u64)
        .sum();
    if sizes != record {
        return Err(bad(format!(
            "LASzip items of {sizes} bytes do not make up the {record}-byte point record"
        )));
    }
    // the decoder reads the chunk table when it opens, whatever the count
    {
        if data + 8 > len {
            return Err(InputError::truncated(
                path,
                format!("truncated: no compressed point data after offset {data}"),
            ));
        }
        let mut table = u64_at(b, data as usize) as i64;
        if table <= data as i64 && len >= 8 {
            table = u64_at(b, (len - 8) as usize) as i64;
        }
        let mut table_at = None;
        if table > data as i64 {
            let t = table as u64;
            if t.checked_add(8).is_none_or(|e| e > len) {
                return Err(bad(format!(
                    "the LAZ chunk table's offset {t} is past the end of the file ({len} bytes)"
                )));
            }
            let chunks = u32_at(b, t as usize + 4) as u64;
            if chunks > t - data {
                return Err(bad(format!(
                    "the LAZ chunk table lists {chunks} chunks in {} bytes of compressed points",
                    t - data
                )));
            }
            table_at = Some(t);
        }
        check_chunks(path, b, &b[o..o + n], data, table_at, count, record)?;
    }
    Ok(Checked {
        count,
        file_len: len,
        version: (major, minor),
        format,
        compressed,
        scale,
        offset,
    })
}

/// How many panics of the `las`/`laz` (and DICOM) decoders the readers
/// have caught on this thread (each became an error naming the file), and
/// the last one's message: for the fuzz tests, which count them.
pub fn caught_panics() -> (u64, String) {
    crate::guard::caught_panics()
}

/// The LAZ chunks as the decoder will walk them, checked before it does:
/// with variable-sized chunks the chunk table must hold the header's points
/// (the decoder indexes it by chunk), no chunk may be empty, and for the
/// layered chunks of formats 6-10 every chunk's layer sizes (which the
/// decoder allocates and zero-fills before reading) must fit in the bytes
/// before the chunk table.
fn check_chunks(
    path: &Path,
    b: &[u8],
    vlr: &[u8],
    data: u64,
    table_at: Option<u64>,
    count: u64,
    record: u64,
) -> Result<(), InputError> {
    let bad = |m: String| InputError::format(path, m);
    let laz_vlr =
        laz::LazVlr::read_from(vlr).map_err(|e| InputError::decode(path, "bad LASzip VLR", e))?;
    let compressor = u16_at(vlr, 0);
    let chunk_size = u32_at(vlr, 12);
    let variable = chunk_size == u32::MAX;
    if chunk_size == 0 {
        return Err(bad("LASzip chunk size 0".into()));
    }
    // per-chunk point counts as the decoder takes them
    let table: Option<Vec<u64>> = match table_at {
        Some(_) if variable || compressor == 3 => {
            let mut whole = std::io::Cursor::new(b);
            whole.set_position(data);
            let t = laz::laszip::ChunkTable::read_from(&mut whole, &laz_vlr)
                .map_err(|e| InputError::decode(path, "bad LAZ chunk table", e))?;
            Some(t.as_ref().iter().map(|e| e.point_count).collect())
        }
        _ => None,
    };
    if variable && table.is_none() && compressor != 3 {
        return Err(bad("variable-sized LAZ chunks without a chunk table".into()));
    }
    if let (true, Some(t)) = (variable, &table) {
        if t.contains(&0) {
            return Err(bad("the LAZ chunk table has a chunk of 0 points".into()));
        }
        let held: u64 = t.iter().fold(0u64, |s, &c| s.saturating_add(c));
        if held < count {
            return Err(InputError::truncated(
                path,
                format!(
                    "truncated: the LAZ chunk table holds {held} of the header's {count} points"
                ),
            ));
        }
    }
    if compressor != 3 {
        return Ok(());
    }
    // layered chunks: first point raw, its count, the layer sizes, the layers
    let items = u16_at(vlr, 32) as usize;
    let mut layers = 0u64;
    for k in 0..items {
        let (ty, size) = (u16_at(vlr, 34 + 6 * k), u16_at(vlr, 34 + 6 * k + 2));
        layers += match ty {
            10 => 9,
            11 | 13 => 1,
            12 => 2,
            14 => size as u64,
            _ => 0,
        };
    }
    let limit = table_at.unwrap_or(b.len() as u64);
    let (mut at, mut total, mut k) = (data + 8, 0u64, 0usize);
    while total < count {
        let head = record + 4 + 4 * layers;
        if at + head > limit {
            return Err(InputError::truncated(
                path,
                format!("truncated: the LAZ chunks hold {total} of the header's {count} points"),
            ));
        }
        let p = (at + record) as usize;
        let in_chunk = u32_at(b, p) as u64;
        let sizes: u64 = (0..layers as usize)
            .map(|l| u32_at(b, p + 4 + 4 * l) as u64)
            .sum();
        if at + head + sizes > limit {
            return Err(bad(format!(
                "LAZ chunk {k} states {sizes} bytes of layers, past the end of the compressed points"
            )));
        }
        let points = match (&table, variable) {
            (Some(t), true) => t[k],
            (None, true) => in_chunk,
            _ => chunk_size as u64,
        };
        if points == 0 {
            return Err(bad(format!("LAZ chunk {k} holds no points")));
        }
        total = total.saturating_add(points);
        at += head + sizes;
        k += 1;
        if table.as_ref().is_some_and(|t| variable && k >= t.len()) && total < count {
            break;
        }
    }
    Ok(())
}

/// What a LAS/LAZ file holds beyond its points (`pss info`).
#[derive(Clone, Debug, PartialEq)]
pub struct LasInfo {
    pub version: (u8, u8),
    pub format: u8,
    pub compressed: bool,
    /// The header's point count.
    pub points: u64,
    pub scale: [f64; 3],
    pub offset: [f64; 3],
    /// Points per ASPRS class present, with the class's name.
    pub classes: Vec<(u8, u64, &'static str)>,
    /// Where the colours came from: `RGB (16-bit)`, `RGB (8-bit values)`,
    /// `intensity (B bits) as grey`, or `none`.
    pub colour: String,
}

/// Reads a LAS or LAZ file's bytes (see the module's description).
pub fn read(path: &Path, bytes: Vec<u8>, opts: &LasOptions) -> Result<Cloud, InputError> {
    read_info(path, bytes, opts).map(|r| r.0)
}

/// [`read`], with what the file holds besides.
pub fn read_info(
    path: &Path,
    bytes: Vec<u8>,
    opts: &LasOptions,
) -> Result<(Cloud, LasInfo), InputError> {
    let h = check(path, &bytes)?;
    let info = |seen: &[u64; 256], colour: &str| LasInfo {
        version: h.version,
        format: h.format,
        compressed: h.compressed,
        points: h.count,
        scale: h.scale,
        offset: h.offset,
        classes: (0..256)
            .filter(|&c| seen[c] > 0)
            .map(|c| (c as u8, seen[c], class_name(c as u8)))
            .collect(),
        colour: colour.to_string(),
    };
    if h.count == 0 {
        return Ok((Cloud::default(), info(&[0; 256], "none")));
    }
    // the decoders on hostile data: an error, never a panic of the command
    let (cloud, seen, colour) = crate::guard::decoding(|| decode(path, bytes, &h, opts))
        .unwrap_or_else(|| {
            Err(InputError::format(
                path,
                "corrupt point data (the LAS/LAZ decoder failed)",
            ))
        })?;
    let i = info(&seen, &colour);
    Ok((cloud, i))
}

fn decode(
    path: &Path,
    bytes: Vec<u8>,
    h: &Checked,
    opts: &LasOptions,
) -> Result<(Cloud, [u64; 256], String), InputError> {
    let mut reader = las::Reader::new(std::io::Cursor::new(bytes))
        .map_err(|e| InputError::decode(path, "bad LAS header or VLRs", e))?;
    let mut pd = las::PointDataBuilder::new()
        .for_header(reader.header())
        .build();
    let keep: [bool; 256] = {
        let mut k = [opts.classes.is_none(); 256];
        for &c in opts.classes.iter().flatten() {
            k[c as usize] = true;
        }
        k
    };
    // LAZ claims are checked against the memory only: reserve by the file
    let cap = h.count.min(h.file_len).min(1 << 24) as usize;
    let mut raw: Vec<[i32; 3]> = Vec::with_capacity(cap);
    let mut rgb: Vec<[u16; 3]> = Vec::new();
    let mut intensity: Vec<u16> = Vec::with_capacity(cap);
    let mut seen = [0u64; 256];
    let mut read = 0u64;
    // over every point, kept or not, so a filter does not change the colours
    let (mut max_rgb, mut max_i) = (0u16, 0u16);
    loop {
        let n = reader.fill_points(BATCH, &mut pd).map_err(|e| {
            InputError::truncated(
                path,
                format!(
                    "truncated or corrupt point data after {read} of {} points ({e})",
                    h.count
                ),
            )
        })?;
        if n == 0 {
            break;
        }
        read += n;
        let mut colours = pd.rgb().map(|c| c.collect::<Vec<_>>().into_iter());
        for ((((x, y), z), c), i) in pd
            .x_raw()
            .zip(pd.y_raw())
            .zip(pd.z_raw())
            .zip(pd.classification())
            .zip(pd.intensity())
        {
            let colour = colours.as_mut().and_then(|it| it.next());
            seen[c as usize] += 1;
            max_i = max_i.max(i);
            if let Some((r, g, b)) = colour {
                max_rgb = max_rgb.max(r).max(g).max(b);
            }
            if !keep[c as usize] {
                continue;
            }
            raw.push([x, y, z]);
            intensity.push(i);
            if let Some((r, g, b)) = colour {
                rgb.push([r, g, b]);
            }
        }
    }
    if read < h.count {
        return Err(InputError::truncated(
            path,
            format!(
                "truncated: {read} of the header's {} points could be read",
                h.count
            ),
        ));
    }
    if raw.is_empty() {
        if let (Some(want), true) = (&opts.classes, read > 0) {
            let want: Vec<String> = want.iter().map(|c| c.to_string()).collect();
            let has: Vec<String> = (0..256)
                .filter(|&c| seen[c] > 0)
                .map(|c| format!("{c} {} ({} points)", class_name(c as u8), seen[c]))
                .collect();
            return Err(InputError::format(
                path,
                format!(
                    "no points of class {} (--class); the file's classes: {}",
                    want.join(", "),
                    has.join(", ")
                ),
            ));
        }
        return Ok((Cloud::default(), seen, "none".into()));
    }
    // the centre of the integer box, on the file's lattice
    let mut lo = [i64::MAX; 3];
    let mut hi = [i64::MIN; 3];
    for p in &raw {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a] as i64);
            hi[a] = hi[a].max(p[a] as i64);
        }
    }
    let centre = [0, 1, 2].map(|a| (lo[a] + hi[a]).div_euclid(2));
    let origin = [0, 1, 2].map(|a| centre[a] as f64 * h.scale[a] + h.offset[a]);
    for a in 0..3 {
        let half = (hi[a] - lo[a]) as f64 * h.scale[a].abs();
        if !origin[a].is_finite() || half > 1e30 {
            return Err(InputError::format(
                path,
                format!(
                    "coordinates on axis {} span {half:e} around {:e}: beyond float32",
                    ["x", "y", "z"][a],
                    origin[a]
                ),
            ));
        }
    }
    let mut cloud = Cloud {
        origin,
        ..Default::default()
    };
    cloud.pos = raw
        .iter()
        .map(|p| [0, 1, 2].map(|a| ((p[a] as i64 - centre[a]) as f64 * h.scale[a]) as f32))
        .collect();
    drop(raw);
    let mut colour = "none".to_string();
    if rgb.len() == cloud.pos.len() && max_rgb > 0 {
        let wide = max_rgb > 255;
        colour = if wide {
            "RGB (16-bit)".into()
        } else {
            "RGB (8-bit values in the 16-bit fields)".into()
        };
        cloud.color = Some(
            rgb.iter()
                .map(|c| {
                    c.map(|v| {
                        if wide {
                            ((v as u32 * 255 + 32767) / 65535) as u8
                        } else {
                            v as u8
                        }
                    })
                })
                .collect(),
        );
    } else {
        if max_i > 0 {
            let full: u32 = if max_i <= 255 {
                255
            } else if max_i <= 4095 {
                4095
            } else {
                65535
            };
            colour = format!(
                "intensity ({} bits) as grey",
                match full {
                    255 => 8,
                    4095 => 12,
                    _ => 16,
                }
            );
            cloud.color = Some(
                intensity
                    .iter()
                    .map(|&i| {
                        let g = ((i as u32 * 255 + full / 2) / full) as u8;
                        [g, g, g]
                    })
                    .collect(),
            );
        }
    }
    Ok((cloud, seen, colour))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A LAS 1.2 file of format 2 written by the `las` crate.
    fn las_bytes(points: &[([f64; 3], u8, [u16; 3], u16)], laz: bool) -> Vec<u8> {
        let mut b = las::Builder::from((1, 2));
        b.point_format = las::point::Format::new(2).unwrap();
        b.point_format.is_compressed = laz;
        b.transforms = las::Vector {
            x: las::Transform {
                scale: 0.001,
                offset: 500000.0,
            },
            y: las::Transform {
                scale: 0.001,
                offset: 4100000.0,
            },
            z: las::Transform {
                scale: 0.001,
                offset: 0.0,
            },
        };
        let header = b.into_header().unwrap();
        let mut w = las::Writer::new(std::io::Cursor::new(Vec::new()), header).unwrap();
        for &(p, c, rgb, i) in points {
            w.write_point(las::Point {
                x: p[0],
                y: p[1],
                z: p[2],
                classification: las::point::Classification::new(c).unwrap(),
                color: Some(las::Color::new(rgb[0], rgb[1], rgb[2])),
                intensity: i,
                ..Default::default()
            })
            .unwrap();
        }
        w.into_inner().unwrap().into_inner()
    }

    fn grid(n: usize) -> Vec<([f64; 3], u8, [u16; 3], u16)> {
        (0..n)
            .map(|k| {
                (
                    [
                        500000.123 + (k % 7) as f64,
                        4100000.456 + (k / 7) as f64,
                        12.789 + 0.01 * k as f64,
                    ],
                    if k % 3 == 0 { 2 } else { 6 },
                    [(k * 1000) as u16, 65535, 0],
                    k as u16,
                )
            })
            .collect()
    }

    #[test]
    fn positions_keep_millimetres_far_from_zero() {
        for laz in [false, true] {
            let pts = grid(30);
            let p = Path::new(if laz { "t.laz" } else { "t.las" });
            let c = read(p, las_bytes(&pts, laz), &LasOptions::default()).unwrap();
            assert_eq!(c.len(), 30);
            for (k, q) in pts.iter().enumerate() {
                for a in 0..3 {
                    let got = c.origin[a] + c.pos[k][a] as f64;
                    assert!((got - q.0[a]).abs() < 1e-4, "{k} {a}: {got} vs {}", q.0[a]);
                }
            }
            let col = c.color.unwrap();
            assert_eq!(col[1], [4, 255, 0], "16-bit colour scaled");
        }
    }

    #[test]
    fn classes_filter_and_name_what_the_file_has() {
        let pts = grid(30);
        let keep = LasOptions {
            classes: Some(vec![2]),
        };
        let c = read(Path::new("t.las"), las_bytes(&pts, false), &keep).unwrap();
        assert_eq!(c.len(), 10);
        let none = LasOptions {
            classes: Some(vec![9]),
        };
        let e = read(Path::new("t.las"), las_bytes(&pts, false), &none)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no points of class 9") && e.contains("6 building (20 points)"),
            "{e}"
        );
    }

    #[test]
    fn hostile_headers_are_refused_before_allocating() {
        let good = las_bytes(&grid(12), false);
        let patch = |o: usize, v: &[u8]| {
            let mut b = good.clone();
            b[o..o + v.len()].copy_from_slice(v);
            read(Path::new("h.las"), b, &LasOptions::default())
                .unwrap_err()
                .to_string()
        };
        assert!(patch(107, &1000u32.to_le_bytes()).contains("truncated"));
        // more points than the file holds: truncation, before memory
        let e = patch(107, &u32::MAX.to_le_bytes());
        assert!(e.contains("truncated") && !e.contains("memory"), "{e}");
        assert!(patch(96, &u32::MAX.to_le_bytes()).contains("offset to point data"));
        assert!(patch(105, &3u16.to_le_bytes()).contains("record length"));
        assert!(patch(131, &0f64.to_le_bytes()).contains("scale"));
        assert!(patch(100, &1000u32.to_le_bytes()).contains("VLR"));
        let e = read(
            Path::new("h.las"),
            good[..good.len() - 5].to_vec(),
            &LasOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("truncated"), "{e}");
    }
}
