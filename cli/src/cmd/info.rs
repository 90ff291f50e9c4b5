//! `pss info`: what a volume file or a point cloud holds.

use super::*;
use crate::outputs::ext_in_unzipped;

#[derive(Args)]
pub struct InfoArgs {
    /// Volume: .nrrd, .nhdr, .nii, .nii.gz, .mha, .mhd, .vti, .vtk, .tif/.tiff (or a folder of TIFF slices), DICOM (a folder of slices or one file), or raw (--dims/--dtype, or a name like vol_256x256x128_uint8.raw); or a point cloud: .ply, .off, .obj, .xyz (optionally .gz) (points, attributes, bounds, mean spacing, faces), .las / .laz (also version, format, scale, offset, classes); - reads a cloud from standard input.
    input: PathBuf,
    /// Print what the file holds as one JSON object on standard output instead of text: kind (volume, cloud, las), file, and the fields the text shows (dims, spacing, origin, type, range; points, faces (as triangles, polygons split into fans; faces_error, why faces the file has were not read), attributes, bounds, mean spacing; LAS version, format, scale, offset, classes).
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    raw: RawArgs,
}

/// Prints `text`, or with `--json` the object `j`.
fn emit(a: &InfoArgs, text: &str, j: serde_json::Value) -> Result<()> {
    if a.json {
        let mut s = serde_json::to_string_pretty(&j).map_err(|e| anyhow::anyhow!("{e}"))?;
        s.push('\n');
        crate::print_checked(&s)
    } else {
        crate::print_checked(text)
    }
}

/// A float for the JSON: `null` when not finite (JSON has no NaN).
fn num(v: f64) -> serde_json::Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else {
        serde_json::Value::Null
    }
}

/// What decides where info's flags apply.
pub(super) struct Ctx {
    cloud: bool,
}

/// Where info's flags apply: a point cloud takes none of the volume's.
pub(super) const APPLIES: Table<Ctx> = Table {
    rules: &[Rule {
        flags: applies::RAW,
        applies: |c| !c.cloud,
        why: "is for volumes; this is a point cloud",
    }],
    everywhere: &[&["--json"]],
};

pub fn info(a: InfoArgs, given: &Given) -> Result<()> {
    // (gzipped too: `scan.las.gz`, as the readers take it)
    let las = ext_in_unzipped(&a.input, &[".las", ".laz"]).is_some();
    // `-`: a cloud on standard input (its format from its content)
    let cloud = las
        || a.input.as_os_str() == "-"
        || !is_volume_name(&a.input, &a.raw)
            && ext_in_unzipped(
                &a.input,
                &[".ply", ".off", ".obj", ".xyz", ".xyzn", ".pts", ".txt"],
            )
            .is_some();
    APPLIES.check(given, a.input.display(), &Ctx { cloud })?;
    if ext_in_unzipped(&a.input, &[".glb", ".gltf"]).is_some() {
        return Err(user(format!(
            "{}: glTF is an output of pss, not an input: info reads volumes and .ply, .off, .obj, .xyz, .las and .laz clouds",
            a.input.display()
        )));
    }
    if las {
        return las_info(&a, None);
    }
    if a.input.as_os_str() == "-" {
        // standard input: LAS/LAZ (plain or gzipped) as a LAS file's info
        let raw = pss_io::cloud::read_stdin()?;
        if raw.starts_with(b"LASF") {
            return las_info(&a, Some(raw));
        }
        if raw.starts_with(&[0x1f, 0x8b]) {
            let path = Path::new(pss_io::cloud::STDIN_NAME);
            if let Ok(found) = pss_io::cloud::read_las_info_bytes(path, raw.clone()) {
                return print_las_info(&a, found);
            }
        }
        return cloud_info(&a, Some(raw));
    }
    if cloud {
        return cloud_info(&a, None);
    }
    let v = read(&a.input, &a.raw)?;
    let (lo, hi) = v.value_range().unwrap_or((f32::NAN, f32::NAN));
    use std::fmt::Write as _;
    let mut text = String::new();
    let _ = writeln!(text, "file:    {}", a.input.display());
    let _ = writeln!(
        text,
        "dims:    {} x {} x {} ({} voxels)",
        v.dims[0],
        v.dims[1],
        v.dims[2],
        v.len()
    );
    let _ = writeln!(
        text,
        "spacing: {} {} {}",
        v.spacing[0], v.spacing[1], v.spacing[2]
    );
    let _ = writeln!(
        text,
        "origin:  {} {} {}",
        v.origin[0], v.origin[1], v.origin[2]
    );
    let _ = writeln!(text, "type:    {}", v.dtype.short());
    let _ = writeln!(text, "range:   [{lo}, {hi}]");
    let missing = v.missing_count();
    if missing > 0 {
        let _ = writeln!(text, "missing: {missing} NaN/Inf voxels");
    }
    let j = serde_json::json!({
        "kind": "volume",
        "file": a.input.display().to_string(),
        "dims": v.dims,
        "voxels": v.len(),
        "spacing": v.spacing,
        "origin": v.origin,
        "type": v.dtype.short(),
        "range": [num(lo as f64), num(hi as f64)],
        "missing": missing,
    });
    emit(&a, &text, j)
}

/// `pss info` of a PLY, OFF, OBJ or XYZ cloud (or mesh: its vertices).
/// `raw`: standard input's bytes (else the file is read).
fn cloud_info(a: &InfoArgs, raw: Option<Vec<u8>>) -> Result<()> {
    let ply_file = ext_in_unzipped(&a.input, &[".ply"]).is_some();
    // a PLY mesh, read once as one: its vertices are the cloud, and its
    // faces counted (standard input's from its bytes)
    let mesh = match &raw {
        Some(b) if b.starts_with(b"ply") => Some(pss_io::cloud::mesh_from_bytes(&a.input, b)),
        None if ply_file => Some(pss_io::cloud::read_mesh(&a.input)),
        _ => None,
    };
    // faces the file has but that cannot be kept (an index past the
    // vertices, vertices not finite) are said, not counted as none
    let (mesh, faces_error) = match mesh {
        Some(Ok(m)) => (Some(m), None),
        Some(Err(e)) => {
            let why = e.kind.to_string();
            let none = [pss_io::cloud::NO_FACE_ELEMENT, pss_io::cloud::NO_TRIANGLES];
            (None, (!none.contains(&why.as_str())).then_some(why))
        }
        None => (None, None),
    };
    let (c, faces) = match (mesh, raw) {
        (Some((c, t)), _) => (c, t.len()),
        (None, Some(raw)) => (
            pss_io::cloud::from_stream_bytes(raw, &Default::default())?,
            0,
        ),
        (None, None) => (pss_io::cloud::read(&a.input)?, 0),
    };
    use std::fmt::Write as _;
    let mut text = String::new();
    let _ = writeln!(text, "file:    {}", a.input.display());
    let _ = writeln!(text, "points:  {}", c.len());
    if c.dropped_nan > 0 {
        let _ = writeln!(
            text,
            "dropped: {} points with a NaN or infinite coordinate",
            c.dropped_nan
        );
    }
    if faces > 0 {
        let _ = writeln!(
            text,
            "faces:   {faces} triangles (polygons split into fans)"
        );
    }
    if let Some(why) = &faces_error {
        let _ = writeln!(text, "faces:   not read: {why}");
    }
    let mut attrs = Vec::new();
    if c.nrm.is_some() {
        attrs.push("normals");
    }
    if c.color.is_some() {
        attrs.push("colour");
    }
    if c.radius.is_some() {
        attrs.push("radius");
    }
    let _ = writeln!(
        text,
        "holds:   positions{}{}",
        if attrs.is_empty() { "" } else { ", " },
        attrs.join(", ")
    );
    if !c.is_empty() {
        let (lo, hi) = world_bounds(&c);
        // as stored (float32) when the reader kept world positions
        let show = |v: f64| {
            if c.origin == [0.0; 3] {
                format!("{}", v as f32)
            } else {
                format!("{v}")
            }
        };
        let _ = writeln!(
            text,
            "bounds:  [{}, {}] x [{}, {}] x [{}, {}]",
            show(lo[0]),
            show(hi[0]),
            show(lo[1]),
            show(hi[1]),
            show(lo[2]),
            show(hi[2])
        );
        let _ = writeln!(
            text,
            "size:    {} x {} x {}",
            show(hi[0] - lo[0]),
            show(hi[1] - lo[1]),
            show(hi[2] - lo[2])
        );
    }
    let spacing = pss_core::grid::mean_spacing(&c.pos);
    let mut j = serde_json::json!({
        "kind": "cloud",
        "file": a.input.display().to_string(),
        "points": c.len(),
        "dropped_nan": c.dropped_nan,
        "faces": faces,
        "faces_error": faces_error,
        "attributes": attrs,
        "mean_spacing": spacing.map(num),
    });
    if !c.is_empty() {
        let (lo, hi) = world_bounds(&c);
        j["bounds"] = serde_json::json!({"min": lo, "max": hi});
        j["size"] = serde_json::json!([0, 1, 2].map(|k| hi[k] - lo[k]));
    }
    match spacing {
        Some(s) => {
            let _ = writeln!(
                text,
                "spacing: {} (mean sample spacing; render's default h is {:.2}x it, project's and mesh's {:.2}x)",
                s as f32,
                pss::render::H_PER_SPACING,
                pss::project::H_PER_SPACING
            );
        }
        None => {
            let _ = writeln!(
                text,
                "spacing: none (too few distinct points to measure one: give --h to the commands)"
            );
        }
    }
    emit(a, &text, j)
}

/// A cloud's box in world coordinates (its origin added in f64).
fn world_bounds(c: &pss_core::Cloud) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in &c.pos {
        for k in 0..3 {
            lo[k] = lo[k].min(c.origin[k] + p[k] as f64);
            hi[k] = hi[k].max(c.origin[k] + p[k] as f64);
        }
    }
    (lo, hi)
}

/// `pss info` of a LAS/LAZ file.
/// `raw`: standard input's bytes (else the file is read).
fn las_info(a: &InfoArgs, raw: Option<Vec<u8>>) -> Result<()> {
    let found = match raw {
        Some(raw) => pss_io::cloud::read_las_info_bytes(Path::new(pss_io::cloud::STDIN_NAME), raw)?,
        None => pss_io::cloud::read_las_info(&a.input)?,
    };
    print_las_info(a, found)
}

fn print_las_info(a: &InfoArgs, found: (pss_core::Cloud, pss_io::lidar::LasInfo)) -> Result<()> {
    let (c, i) = found;
    use std::fmt::Write as _;
    let mut text = String::new();
    let _ = writeln!(text, "file:    {}", a.input.display());
    let _ = writeln!(
        text,
        "format:  LAS {}.{}, point format {}{}",
        i.version.0,
        i.version.1,
        i.format,
        if i.compressed { " (LAZ)" } else { "" }
    );
    let _ = writeln!(text, "points:  {}", i.points);
    let _ = writeln!(
        text,
        "scale:   {} {} {}",
        i.scale[0], i.scale[1], i.scale[2]
    );
    let _ = writeln!(
        text,
        "offset:  {} {} {}",
        i.offset[0], i.offset[1], i.offset[2]
    );
    if !c.is_empty() {
        let (lo, hi) = world_bounds(&c);
        let _ = writeln!(
            text,
            "origin:  {} {} {} (the box centre; pss keeps positions as float32 offsets from it)",
            c.origin[0], c.origin[1], c.origin[2]
        );
        // on the file's lattice, with the scale's decimals
        let show = |k: usize, v: f64| {
            let q = ((v - i.offset[k]) / i.scale[k]).round() * i.scale[k] + i.offset[k];
            let d = (-i.scale[k].abs().log10()).ceil().clamp(0.0, 12.0) as usize;
            format!("{q:.d$}")
        };
        let _ = writeln!(
            text,
            "bounds:  [{}, {}] x [{}, {}] x [{}, {}]",
            show(0, lo[0]),
            show(0, hi[0]),
            show(1, lo[1]),
            show(1, hi[1]),
            show(2, lo[2]),
            show(2, hi[2])
        );
    }
    let _ = writeln!(text, "colour:  {}", i.colour);
    let classes: Vec<String> = i
        .classes
        .iter()
        .map(|(k, n, name)| format!("{k} {name} ({n})"))
        .collect();
    let _ = writeln!(text, "classes: {}", classes.join(", "));
    let mut j = serde_json::json!({
        "kind": "las",
        "file": a.input.display().to_string(),
        "version": format!("{}.{}", i.version.0, i.version.1),
        "point_format": i.format,
        "compressed": i.compressed,
        "points": i.points,
        "scale": i.scale,
        "offset": i.offset,
        "colour": i.colour,
        "classes": i.classes.iter().map(|(k, n, name)| serde_json::json!({"class": k, "name": name, "points": n})).collect::<Vec<_>>(),
    });
    if !c.is_empty() {
        let (lo, hi) = world_bounds(&c);
        j["origin"] = serde_json::json!(c.origin);
        j["bounds"] = serde_json::json!({"min": lo, "max": hi});
    }
    emit(a, &text, j)
}
