//! Point clouds: PLY (ascii, binary little and big endian; vertex `x y z`,
//! optional `nx ny nz` and `red green blue`; other elements such as faces are
//! ignored, so a mesh's vertices are a cloud), OFF, OBJ (`v` lines) and XYZ
//! (`x y z [nx ny nz]`), each optionally gzip-compressed (`.gz`, detected by
//! its magic bytes). Points with a NaN coordinate are dropped and counted.

use crate::InputError;
use pss_core::Cloud;
use std::path::Path;

/// Reads a cloud, choosing the format by the name (without `.gz`).
pub fn read(path: &Path) -> Result<Cloud, InputError> {
    let raw = std::fs::read(path).map_err(|e| {
        InputError::new(
            path,
            if e.kind() == std::io::ErrorKind::NotFound {
                "no such file".to_string()
            } else {
                format!("cannot read: {e}")
            },
        )
    })?;
    let bytes = if raw.starts_with(&[0x1f, 0x8b]) {
        use std::io::Read;
        let mut out = Vec::new();
        flate2::read::MultiGzDecoder::new(&raw[..])
            .read_to_end(&mut out)
            .map_err(|e| {
                InputError::new(
                    path,
                    if e.kind() == std::io::ErrorKind::UnexpectedEof {
                        "gzip stream ends early".to_string()
                    } else {
                        format!("corrupt gzip data: {e}")
                    },
                )
            })?;
        out
    } else {
        raw
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let name = name.strip_suffix(".gz").unwrap_or(&name);
    let cloud = if name.ends_with(".ply") || bytes.starts_with(b"ply") {
        read_ply(path, &bytes)?
    } else if name.ends_with(".off") {
        read_off(path, &bytes)?
    } else if name.ends_with(".obj") {
        read_obj(path, &bytes)?
    } else if name.ends_with(".xyz") || name.ends_with(".pts") || name.ends_with(".txt") {
        read_xyz(path, &bytes)?
    } else {
        return Err(InputError::new(
            path,
            "unknown cloud format (use .ply, .off, .obj or .xyz, optionally .gz)",
        ));
    };
    if cloud.is_empty() {
        return Err(InputError::new(
            path,
            format!("no finite points ({} dropped as NaN)", cloud.dropped_nan),
        ));
    }
    Ok(cloud)
}

fn text(path: &Path, bytes: &[u8]) -> Result<String, InputError> {
    String::from_utf8(bytes.to_vec()).map_err(|_| InputError::new(path, "not a text file"))
}

fn floats(path: &Path, line_no: usize, toks: &[&str]) -> Result<Vec<f32>, InputError> {
    toks.iter()
        .map(|t| {
            t.parse::<f32>()
                .map_err(|_| InputError::new(path, format!("line {line_no}: bad number {t:?}")))
        })
        .collect()
}

fn read_xyz(path: &Path, bytes: &[u8]) -> Result<Cloud, InputError> {
    let t = text(path, bytes)?;
    let mut cloud = Cloud::default();
    let mut cols = None;
    for (i, line) in t.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with("//") {
            continue;
        }
        let toks: Vec<&str> = line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .collect();
        let c = *cols.get_or_insert(if toks.len() >= 6 { 6 } else { 3 });
        if toks.len() < c {
            return Err(InputError::new(
                path,
                format!("line {}: {} values, expected {c}", i + 1, toks.len()),
            ));
        }
        let v = floats(path, i + 1, &toks[..c])?;
        if c == 6 && cloud.nrm.is_none() {
            cloud.nrm = Some(Vec::new());
        }
        cloud.push(
            [v[0], v[1], v[2]],
            (c == 6).then(|| [v[3], v[4], v[5]]),
            None,
        );
    }
    Ok(cloud)
}

fn read_obj(path: &Path, bytes: &[u8]) -> Result<Cloud, InputError> {
    let t = text(path, bytes)?;
    let mut cloud = Cloud::default();
    let mut normals: Vec<[f32; 3]> = Vec::new();
    for (i, line) in t.lines().enumerate() {
        let mut toks = line.split_whitespace();
        match toks.next() {
            Some("v") => {
                let rest: Vec<&str> = toks.collect();
                if rest.len() < 3 {
                    return Err(InputError::new(
                        path,
                        format!("line {}: a 'v' line needs x y z", i + 1),
                    ));
                }
                let v = floats(path, i + 1, &rest[..3])?;
                cloud.push([v[0], v[1], v[2]], None, None);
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
        return Ok(c);
    }
    Ok(cloud)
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
        .ok_or_else(|| InputError::new(path, "empty file"))?;
    let has_normals = first.starts_with("NOFF") || first.starts_with("CNOFF");
    let mut rest_of_first: Vec<&str> = first.split_whitespace().skip(1).collect();
    if !first.ends_with("OFF") && rest_of_first.is_empty() {
        return Err(InputError::new(
            path,
            "not an OFF file (first line must be OFF)",
        ));
    }
    if rest_of_first.is_empty() {
        let (_, l) = lines
            .next()
            .ok_or_else(|| InputError::new(path, "missing vertex count"))?;
        rest_of_first = l.split_whitespace().collect();
    }
    let nv: usize = rest_of_first
        .first()
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| InputError::new(path, "bad vertex count"))?;
    if nv > bytes.len() / 6 + 1 {
        return Err(InputError::new(
            path,
            format!("truncated: the header says {nv} vertices, more than the file can hold"),
        ));
    }
    let mut cloud = Cloud::default();
    if has_normals {
        cloud.nrm = Some(Vec::new());
    }
    for _ in 0..nv {
        let (no, l) = lines.next().ok_or_else(|| {
            InputError::new(
                path,
                format!("truncated: fewer than the {nv} vertices of the header"),
            )
        })?;
        let toks: Vec<&str> = l.split_whitespace().collect();
        let need = if has_normals { 6 } else { 3 };
        if toks.len() < need {
            return Err(InputError::new(
                path,
                format!("line {no}: expected {need} values"),
            ));
        }
        let v = floats(path, no, &toks[..need])?;
        cloud.push(
            [v[0], v[1], v[2]],
            has_normals.then(|| [v[3], v[4], v[5]]),
            None,
        );
    }
    Ok(cloud)
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Ty {
    fn parse(s: &str) -> Option<Ty> {
        Some(match s {
            "char" | "int8" => Ty::I8,
            "uchar" | "uint8" => Ty::U8,
            "short" | "int16" => Ty::I16,
            "ushort" | "uint16" => Ty::U16,
            "int" | "int32" => Ty::I32,
            "uint" | "uint32" => Ty::U32,
            "float" | "float32" => Ty::F32,
            "double" | "float64" => Ty::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Ty::I8 | Ty::U8 => 1,
            Ty::I16 | Ty::U16 => 2,
            Ty::I32 | Ty::U32 | Ty::F32 => 4,
            Ty::F64 => 8,
        }
    }
    fn read(self, b: &[u8], big: bool) -> f64 {
        macro_rules! g {
            ($t:ty, $n:expr) => {{
                let a: [u8; $n] = b[..$n].try_into().unwrap();
                (if big {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }) as f64
            }};
        }
        match self {
            Ty::I8 => b[0] as i8 as f64,
            Ty::U8 => b[0] as f64,
            Ty::I16 => g!(i16, 2),
            Ty::U16 => g!(u16, 2),
            Ty::I32 => g!(i32, 4),
            Ty::U32 => g!(u32, 4),
            Ty::F32 => g!(f32, 4),
            Ty::F64 => g!(f64, 8),
        }
    }
}

#[derive(Debug)]
enum Prop {
    Scalar(String, Ty),
    List(Ty, Ty),
}

struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
}

#[derive(PartialEq)]
enum Format {
    Ascii,
    Le,
    Be,
}

fn read_ply(path: &Path, bytes: &[u8]) -> Result<Cloud, InputError> {
    let end = bytes
        .windows(10)
        .position(|w| w == b"end_header")
        .ok_or_else(|| InputError::new(path, "PLY header has no end_header"))?;
    let mut body = end + 10;
    while body < bytes.len() && bytes[body] != b'\n' {
        body += 1;
    }
    body += 1;
    let header = String::from_utf8_lossy(&bytes[..end]);
    let mut lines = header.lines();
    if lines.next().map(|l| l.trim()) != Some("ply") {
        return Err(InputError::new(path, "not a PLY file (no 'ply' magic)"));
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for l in lines {
        let t: Vec<&str> = l.split_whitespace().collect();
        match t.first().copied() {
            Some("format") => {
                format = Some(match t.get(1).copied() {
                    Some("ascii") => Format::Ascii,
                    Some("binary_little_endian") => Format::Le,
                    Some("binary_big_endian") => Format::Be,
                    f => return Err(InputError::new(path, format!("unknown PLY format {f:?}"))),
                })
            }
            Some("element") => {
                let count = t
                    .get(2)
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| InputError::new(path, format!("bad element line {l:?}")))?;
                elements.push(Element {
                    name: t.get(1).unwrap_or(&"").to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            Some("property") => {
                let e = elements
                    .last_mut()
                    .ok_or_else(|| InputError::new(path, "property before any element"))?;
                let bad = || InputError::new(path, format!("bad property line {l:?}"));
                if t.get(1) == Some(&"list") {
                    let c = Ty::parse(t.get(2).ok_or_else(bad)?).ok_or_else(bad)?;
                    let v = Ty::parse(t.get(3).ok_or_else(bad)?).ok_or_else(bad)?;
                    e.props.push(Prop::List(c, v));
                } else {
                    let ty = Ty::parse(t.get(1).ok_or_else(bad)?).ok_or_else(|| {
                        InputError::new(path, format!("unknown PLY type in {l:?}"))
                    })?;
                    e.props
                        .push(Prop::Scalar(t.get(2).ok_or_else(bad)?.to_string(), ty));
                }
            }
            _ => {}
        }
    }
    let format = format.ok_or_else(|| InputError::new(path, "PLY header has no format line"))?;
    let vi = elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| InputError::new(path, "PLY has no vertex element"))?;
    let find = |n: &str| {
        elements[vi]
            .props
            .iter()
            .position(|p| matches!(p, Prop::Scalar(s, _) if s == n))
    };
    let (ix, iy, iz) = match (find("x"), find("y"), find("z")) {
        (Some(a), Some(b), Some(c)) => (a, b, c),
        _ => return Err(InputError::new(path, "PLY vertices lack x, y or z")),
    };
    let normal = match (find("nx"), find("ny"), find("nz")) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    let color = match (
        find("red").or(find("r")),
        find("green").or(find("g")),
        find("blue").or(find("b")),
    ) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    let radius = find("radius");
    let mut cloud = Cloud {
        nrm: normal.map(|_| Vec::new()),
        color: color.map(|_| Vec::new()),
        radius: radius.map(|_| Vec::new()),
        ..Default::default()
    };
    let nv = elements[vi].count;
    let scalar_record: Option<usize> = elements[vi]
        .props
        .iter()
        .map(|p| match p {
            Prop::Scalar(_, t) => Some(t.size()),
            Prop::List(..) => None,
        })
        .sum();
    // sizes before allocating: a binary vertex record has a known minimum size
    let min_record = scalar_record.unwrap_or(1).max(1);
    if format != Format::Ascii
        && nv
            .checked_mul(min_record)
            .is_none_or(|n| n > bytes.len().saturating_sub(body))
    {
        return Err(InputError::new(
            path,
            format!("truncated: the header says {nv} vertices, the file holds fewer"),
        ));
    }
    cloud.pos.reserve(nv.min(bytes.len()));
    let mut vals = vec![0f64; elements[vi].props.len()];
    let to_color = |v: f64, ty: Ty| -> u8 {
        if matches!(ty, Ty::F32 | Ty::F64) {
            (v.clamp(0.0, 1.0) * 255.0).round() as u8
        } else {
            v.clamp(0.0, 255.0) as u8
        }
    };
    if format == Format::Ascii {
        let text = std::str::from_utf8(&bytes[body.min(bytes.len())..])
            .map_err(|_| InputError::new(path, "ascii PLY body is not text"))?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        for e in &elements[..vi] {
            for _ in 0..e.count {
                lines.next().ok_or_else(|| {
                    InputError::new(path, format!("truncated in element {}", e.name))
                })?;
            }
        }
        for i in 0..nv {
            let l = lines
                .next()
                .ok_or_else(|| InputError::new(path, format!("truncated: {i} of {nv} vertices")))?;
            let toks: Vec<&str> = l.split_whitespace().collect();
            let mut k = 0;
            for (pi, p) in elements[vi].props.iter().enumerate() {
                match p {
                    Prop::Scalar(..) => {
                        let t = toks.get(k).ok_or_else(|| {
                            InputError::new(path, format!("vertex {i}: too few values"))
                        })?;
                        vals[pi] = t.parse::<f64>().map_err(|_| {
                            InputError::new(path, format!("vertex {i}: bad number {t:?}"))
                        })?;
                        k += 1;
                    }
                    Prop::List(..) => {
                        let n: usize = toks.get(k).and_then(|s| s.parse().ok()).unwrap_or(0);
                        k += 1 + n;
                    }
                }
            }
            push_vertex(
                &mut cloud,
                &vals,
                [ix, iy, iz],
                normal,
                color,
                radius,
                &elements[vi].props,
                to_color,
            );
        }
    } else {
        let big = format == Format::Be;
        let mut at = body;
        let need = |at: usize, n: usize| -> Result<(), InputError> {
            if at + n > bytes.len() {
                Err(InputError::new(
                    path,
                    "truncated: binary PLY data ends early",
                ))
            } else {
                Ok(())
            }
        };
        for (ei, e) in elements.iter().enumerate().take(vi + 1) {
            for _ in 0..e.count {
                for (pi, p) in e.props.iter().enumerate() {
                    match p {
                        Prop::Scalar(_, t) => {
                            need(at, t.size())?;
                            if ei == vi {
                                vals[pi] = t.read(&bytes[at..], big);
                            }
                            at += t.size();
                        }
                        Prop::List(c, v) => {
                            need(at, c.size())?;
                            let n = c.read(&bytes[at..], big) as usize;
                            at += c.size() + n * v.size();
                            need(at, 0)?;
                        }
                    }
                }
                if ei == vi {
                    push_vertex(
                        &mut cloud,
                        &vals,
                        [ix, iy, iz],
                        normal,
                        color,
                        radius,
                        &e.props,
                        to_color,
                    );
                }
            }
        }
    }
    Ok(cloud)
}

#[allow(clippy::too_many_arguments)]
fn push_vertex(
    cloud: &mut Cloud,
    vals: &[f64],
    xyz: [usize; 3],
    normal: Option<[usize; 3]>,
    color: Option<[usize; 3]>,
    radius: Option<usize>,
    props: &[Prop],
    to_color: impl Fn(f64, Ty) -> u8,
) {
    let p = xyz.map(|i| vals[i] as f32);
    let n = normal.map(|ix| ix.map(|i| vals[i] as f32));
    let c = color.map(|ix| {
        ix.map(|i| match &props[i] {
            Prop::Scalar(_, t) => to_color(vals[i], *t),
            Prop::List(..) => 0,
        })
    });
    cloud.push_with_radius(p, n, c, radius.map(|i| vals[i] as f32));
}
