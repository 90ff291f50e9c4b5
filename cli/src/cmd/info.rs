//! `pss info`: what a volume file (or a LAS/LAZ cloud) holds.

use super::*;

#[derive(Args)]
pub struct InfoArgs {
    /// Volume: .nrrd, .nhdr, .nii, .nii.gz, .mha, .mhd, .vti, .vtk, .tif/.tiff (or a folder of TIFF slices), DICOM (a folder of slices or one file), or raw (--dims/--dtype, or a name like vol_256x256x128_uint8.raw); or a .las / .laz point cloud (version, format, points, scale, offset, bounds, colour, classes).
    input: PathBuf,
    #[command(flatten)]
    raw: RawArgs,
}

/// What decides where info's flags apply.
pub(super) struct Ctx {
    las: bool,
}

/// Where info's flags apply: a LAS/LAZ file takes none of the volume's.
pub(super) const APPLIES: Table<Ctx> = Table {
    rules: &[Rule {
        flags: applies::RAW,
        applies: |c| !c.las,
        why: "is for volumes; this is a LAS/LAZ point cloud",
    }],
    everywhere: &[],
};

pub fn info(a: InfoArgs, given: &Given) -> Result<()> {
    let lower = a.input.to_string_lossy().to_lowercase();
    let las = lower.ends_with(".las") || lower.ends_with(".laz");
    APPLIES.check(given, a.input.display(), &Ctx { las })?;
    if las {
        return las_info(&a);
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
    crate::print_checked(&text)
}

/// `pss info` of a LAS/LAZ file.
fn las_info(a: &InfoArgs) -> Result<()> {
    let (c, i) = pss_io::cloud::read_las_info(&a.input)?;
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
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in &c.pos {
            for k in 0..3 {
                lo[k] = lo[k].min(c.origin[k] + p[k] as f64);
                hi[k] = hi[k].max(c.origin[k] + p[k] as f64);
            }
        }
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
    crate::print_checked(&text)
}
