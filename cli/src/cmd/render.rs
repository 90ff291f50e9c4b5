//! `pss render`: ray tracing a cloud's PSS, or ray casting a volume's.

use super::*;

fn parse_size(s: &str) -> Result<[u32; 2], String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WxH, got {s:?}"))?;
    let w: u32 = w
        .trim()
        .parse()
        .map_err(|_| format!("bad width in {s:?}"))?;
    let h: u32 = h
        .trim()
        .parse()
        .map_err(|_| format!("bad height in {s:?}"))?;
    if w == 0 || h == 0 || w > 16384 || h > 16384 {
        return Err(format!("size {s:?} must be between 1x1 and 16384x16384"));
    }
    Ok([w, h])
}

#[derive(Args)]
pub struct RenderArgs {
    /// Point cloud (.ply, .off, .obj, .xyz, optionally .gz; .las / .laz lidar; - for standard input), or a volume with --iso.
    input: PathBuf,
    /// Output image (.png).
    #[arg(short, long)]
    output: PathBuf,
    /// Image size in pixels.
    #[arg(long, value_parser = parse_size, default_value = "512x512", value_name = "WxH")]
    size: [u32; 2],
    /// Camera position (world units) [default: framing the object along the
    /// thinnest axis of its box, 20 degrees above].
    #[arg(long, value_parser = parse3::<f64>, allow_hyphen_values = true, value_name = "X,Y,Z")]
    eye: Option<[f64; 3]>,
    /// The point the camera looks at [default: the centre of the object's box].
    #[arg(long, value_parser = parse3::<f64>, allow_hyphen_values = true, value_name = "X,Y,Z")]
    target: Option<[f64; 3]>,
    /// The camera's up direction [default: +Z, or +Y when the view runs along Z].
    #[arg(long, value_parser = parse3::<f32>, allow_hyphen_values = true, value_name = "X,Y,Z")]
    up: Option<[f32; 3]>,
    /// Vertical field of view in degrees.
    #[arg(long, default_value_t = 40.0)]
    fov: f32,
    /// Clouds: iterations of the ray-PSS intersection (section 6), 1 to 64.
    #[arg(long, default_value_t = 2, value_parser = iterations)]
    iterations: u32,
    /// Clouds: one reflection bounce.
    #[arg(long)]
    reflect: bool,
    /// Shadow rays toward the light (clouds and volumes).
    #[arg(long)]
    shadows: bool,
    /// Point light position [default: above and left of the camera].
    #[arg(long, value_parser = parse3::<f64>, allow_hyphen_values = true, value_name = "X,Y,Z")]
    light: Option<[f64; 3]>,
    /// Write the primary hits as PLY: x y z nx ny nz px py (x y z double
    /// for a LAS cloud, in its world coordinates).
    #[arg(long, value_name = "HITS.ply")]
    hits: Option<PathBuf>,
    #[command(flatten)]
    las: LasArgs,
    /// Smoothing length h: clouds in world units [default: 1.75x the mean
    /// sample spacing, less than `project`'s 2.5 so that rays show fine
    /// features; balls of at least 1.875 spacings]; volumes in voxels
    /// [default: 2].
    #[arg(long)]
    h: Option<f64>,
    /// Range query radius rho (units as --h) [default: 2h].
    #[arg(long)]
    radius: Option<f64>,
    /// Clouds: an adaptive smoothing length (the default unless --h is
    /// given): samples in parts sampled 1.5x or more sparsely than the
    /// median get h (and their balls) grown with their spacing ratio (in
    /// full from 2x), up to 8x, so
    /// sparse parts render without holes; samples whose ball wraps around a
    /// thin part or bends tightly fit with a smaller h (down to 0.51x, the
    /// ball kept), so thin legs show no fins.
    #[arg(long, conflicts_with = "fixed_h")]
    adaptive_h: bool,
    /// Clouds: one smoothing length everywhere (the default with --h).
    #[arg(long)]
    fixed_h: bool,
    /// Volumes: ray cast the PSS of the iso-surface f = V.
    #[arg(long, value_name = "V", allow_hyphen_values = true)]
    iso: Option<f64>,
    /// Volumes: refine: the hit is where the ray meets the refinement's
    /// quadratic fit to the values (the surface `pss extract` writes by
    /// default; its ball spans several slices of a thick-slice scan);
    /// predictor: the paper's predictor frames and ray polynomial
    /// [default: refine].
    #[arg(long, value_enum)]
    stage: Option<super::StageArg>,
    /// Volumes, --stage refine: Gaussian width of the fit, in voxels
    /// [default: from the volume's noise, as `pss extract` chooses it].
    #[arg(long)]
    refine_h: Option<f64>,
    /// Volumes: the predictor's candidate band, as `pss extract --band`
    /// (distance: within tau voxels of the surface by (V - f) / |grad V|;
    /// value: the paper's |V - f| < tau). The march tests its samples in
    /// value units either way (15% of the signal range, or --tau with --band
    /// value).
    #[arg(long, value_enum, default_value = "distance")]
    band: super::BandArg,
    /// Volumes: weight width k, in voxels with --band distance [default: 1],
    /// value units with --band value [default: 15% of the signal range, the
    /// 0.1-99.9 percentiles of the 3x3x3-smoothed volume].
    #[arg(long)]
    k: Option<f64>,
    /// Volumes: candidate band half-width tau, in the units of --k [default:
    /// 1 voxel, or k].
    #[arg(long)]
    tau: Option<f64>,
    #[command(flatten)]
    raw: RawArgs,
    #[command(flatten)]
    backend: BackendArgs,
    /// Write statistics (rays per second, fps, hits) as JSON.
    #[arg(long, value_name = "FILE.json")]
    stats: Option<PathBuf>,
}

/// What decides where render's flags apply.
pub(super) struct Ctx {
    volume: bool,
}

/// Where render's flags apply: a cloud is ray traced, a volume ray cast.
pub(super) const APPLIES: Table<Ctx> = Table {
    rules: &[
        Rule {
            flags: &["--iso", "--band", "--k", "--tau", "--stage", "--refine-h"],
            applies: |c| c.volume,
            why: "is for volumes; this is read as a point cloud",
        },
        Rule {
            flags: applies::RAW,
            applies: |c| c.volume,
            why: "is for volumes; this is read as a point cloud",
        },
        Rule {
            flags: &["--reflect", "--adaptive-h", "--fixed-h", "--iterations"],
            applies: |c| !c.volume,
            why: "is for point clouds; a volume is ray cast onto the refinement's fit (or the predictor's, --stage predictor) with Phong shading",
        },
        Rule {
            flags: &["--class"],
            applies: |c| !c.volume,
            why: "keeps LAS/LAZ points by class; this is read as a volume",
        },
    ],
    everywhere: &[&[
        "--output", "--size", "--eye", "--target", "--up", "--fov", "--light", "--hits", "--h", "--shadows",
        "--radius", "--backend", "--device", "--stats",
    ]],
};

pub fn render(a: RenderArgs, given: &Given) -> Result<()> {
    let mut plan = Plan::new();
    plan.input(&a.input)
        .output("-o", &a.output, &outputs::PNG)?;
    if let Some(h) = &a.hits {
        plan.output("--hits", h, &outputs::HITS)?;
    }
    side_outputs(&mut plan, a.stats.as_deref(), None)?;
    plan.check()?;
    if !(a.fov > 0.0 && a.fov < 180.0) {
        return Err(user(format!("--fov {} must lie in (0, 180)", a.fov)));
    }
    // the image, its hit positions and normals, and the PNG's bytes
    let pixels = a.size[0] as u128 * a.size[1] as u128;
    pss_io::check_memory(&format!("a {}x{} image", a.size[0], a.size[1]), pixels * 44)
        .map_err(|e| user(format!("--size: {e}")))?;
    let volume = is_volume_name(&a.input, &a.raw);
    APPLIES.check(given, a.input.display(), &Ctx { volume })?;
    check_camera_early(&a)?;
    if volume {
        return render_volume(a);
    }
    let (backend, cloud) = a.backend.open_while(|| {
        let cloud = read_cloud_with(&a.input, &a.las)?;
        check_cloud_memory(&a.input, &cloud)?;
        Ok(cloud)
    })?;
    let opts = pss::render::RenderOptions {
        h: a.h,
        radius: a.radius,
        iterations: a.iterations,
        adaptive: super::adaptive_h(a.adaptive_h, a.fixed_h, a.h),
    };
    // strays left out here, so that the default camera frames the rest
    let t_strays = Instant::now();
    let (cloud, strays) = match pss::project::drop_strays(&cloud) {
        Some((rest, kept)) => {
            let strays = cloud.len() - kept.len();
            crate::info!(
                "pss: {}: {strays} stray point{} left out (fewer than 8 others within {} mean spacings: no fit can use them)",
                a.input.display(),
                if strays == 1 { "" } else { "s" },
                pss::project::MAX_RADIUS_SPACINGS
            );
            (rest, strays)
        }
        None => (cloud, 0),
    };
    let strays_s = t_strays.elapsed().as_secs_f64();
    let pb = progress_bar();
    let mut prep = pss::render::prepare_kept_with(&cloud, &opts, &backend, &report_to(&pb))
        .map_err(blame(&a.input, "rendering"))?;
    pb.finish_and_clear();
    prep.stats.strays = strays;
    if let Some(why) = &prep.stats.left_out_why {
        crate::note!(
            "pss: {}: {} points of parts far from the others left out: {why}",
            a.input.display(),
            prep.stats.left_out_points
        );
    }
    super::adaptive_note(
        &a.input,
        (prep.stats.adaptive_points, prep.stats.bent_points),
        prep.stats.points,
        prep.stats.h_ratio_max as f64,
    );
    // the stray pass is part of what precedes the first frame
    prep.stats.prepare_seconds += strays_s;
    let mut view = prep.frame(&cloud.pos, a.size[0], a.size[1], a.fov);
    // parts far from the others that prepared no frame (too few points)
    let unfitted = cloud
        .len()
        .saturating_sub(prep.stats.points + prep.stats.left_out_points);
    if unfitted > 0 {
        crate::note!(
            "pss: {}: {unfitted} points of small parts far from the others left out: no surface fits them (too few or degenerate)",
            a.input.display()
        );
    }
    if a.eye.is_none() && a.target.is_none() && !prep.others.is_empty() {
        let framed: usize = prep.framed_parts().iter().map(|p| p.grid.pts.len()).sum();
        let outside = prep.stats.points - framed;
        if outside > 0 {
            crate::note!(
                "pss: {}: the default view frames the parts holding {framed} of the {} samples; {outside} in small parts far from them lie outside it (--eye and --target to see them)",
                a.input.display(),
                prep.stats.points
            );
        }
    }
    apply_camera(&a, &mut view, cloud.origin)?;
    // float32 rays from an eye this far (in the kernels' units, from the
    // cloud's centre) cannot resolve h: refused, not rendered as a blank image
    // (of the part nearest in float32 steps, for a cloud of parts far apart)
    let (far, ulp) = prep.eye_precision(&view);
    // float32 steps at the eye against h: measured on the kitten, rays find
    // half their hits at steps of 3e-3 h and none at 1.3e-2 h
    if ulp > 5e-3 {
        // the default camera frames the whole cloud: a cloud many thousand
        // h wide (far-apart scans, a tiny h) puts it this far
        let fix = if a.eye.is_some() {
            "move --eye nearer and widen --fov"
        } else {
            "the default camera frames the whole cloud, which is that many h wide: give an --eye near the part to see (and --target), or a larger --h"
        };
        return Err(user(format!(
            "{}: the eye {:?} is {far:.0} h from the cloud: too far for float32 rays (steps of {ulp:.2} h there); {fix}",
            a.input.display(),
            view.eye,
        )));
    }
    if ulp > 5e-4 {
        crate::note!(
            "pss: {}: the eye is {far:.0} h from the cloud, where float32 rays step {ulp:.1e} h: expect missing hits; move --eye nearer",
            a.input.display(),
        );
    }
    let pb = progress_bar();
    let progress = report_to(&pb);
    let frame = prep
        .render(&view, &progress)
        .map_err(blame(&a.input, "rendering"))?;
    pb.finish_and_clear();
    let mut stats = prep.stats.clone();
    stats.input = a.input.display().to_string();
    finish_render(&a, &frame, &stats, cloud.origin)
}

/// The camera's refusals that need no input (a number not finite, up zero,
/// and with both `--eye` and `--target` given, eye at the target or up
/// along the view), before the input is read: the error is the run's only
/// line. The same checks as [`apply_camera`]'s, on a view of the flags.
fn check_camera_early(a: &RenderArgs) -> Result<()> {
    let f32s = |v: [f64; 3]| v.map(|x| x as f32);
    let view = pss::render::View {
        width: a.size[0],
        height: a.size[1],
        eye: a.eye.map_or([0.0, 0.0, 1.0], f32s),
        target: a.target.map_or([0.0; 3], f32s),
        up: a.up.unwrap_or([0.0, 1.0, 0.0]),
        fov: a.fov,
        light: a.light.map_or([0.0; 3], f32s),
        reflect: false,
        shadows: false,
    };
    if a.eye.is_some() && a.target.is_some() {
        return apply_camera(a, &mut view.clone(), [0.0; 3]);
    }
    // the default view decides eye or target: only the flags' own numbers
    // can be wrong yet
    check_finite(a, [0.0; 3])?;
    if a.up == Some([0.0; 3]) {
        return Err(user("--up must not be zero".to_string()));
    }
    Ok(())
}

/// Refuses a camera flag whose numbers, relative to `origin`, are not
/// finite in float32.
fn check_finite(a: &RenderArgs, origin: [f64; 3]) -> Result<()> {
    let up = a.up.map(|u| u.map(|x| x as f64));
    for (flag, v) in [
        ("--eye", a.eye),
        ("--target", a.target),
        ("--up", up),
        ("--light", a.light),
    ] {
        if let Some(v) = v {
            if !(0..3).all(|k| ((v[k] - origin[k]) as f32).is_finite()) {
                let v = v.map(|x| x as f32);
                return Err(user(format!("{flag} {v:?} must be finite")));
            }
        }
    }
    Ok(())
}

/// Sets the camera flags on `view` and refuses a camera that sees nothing:
/// non-finite numbers, eye at the target, up zero or along the view. The
/// flags are world coordinates; `view` is relative to the cloud's `origin`
/// (a LAS cloud's centre), subtracted in f64.
fn apply_camera(a: &RenderArgs, view: &mut pss::render::View, origin: [f64; 3]) -> Result<()> {
    let rel = |v: [f64; 3]| [0, 1, 2].map(|k| (v[k] - origin[k]) as f32);
    check_finite(a, origin)?;
    if let Some(e) = a.eye {
        view.eye = rel(e);
    }
    if let Some(t) = a.target {
        view.target = rel(t);
    }
    if let Some(u) = a.up {
        view.up = u;
    } else if a.eye.is_some() || a.target.is_some() {
        // the user's camera, the help's up: +Z, or +Y when the view runs
        // along Z (not the default view's, which follows the box)
        let d = [0, 1, 2].map(|k| view.target[k] as f64 - view.eye[k] as f64);
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        view.up = if len > 0.0 && (d[2] / len).abs() > 0.9 {
            [0.0, 1.0, 0.0]
        } else {
            [0.0, 0.0, 1.0]
        };
    }
    match a.light {
        Some(l) => view.light = rel(l),
        // the default light follows the camera the user chose: above and to
        // the left of the eye, as the default view has it
        None if a.eye.is_some() || a.target.is_some() || a.up.is_some() => {
            view.light = pss::render::light_for(view.eye, view.target, view.up);
        }
        None => {}
    }
    view.reflect = a.reflect;
    view.shadows = a.shadows;
    // in f64: eye and target far out (1e38) still differ and have a direction
    let f = |p: [f32; 3]| glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    let (eye, target, up) = (f(view.eye), f(view.target), f(view.up));
    // name the flags the user gave; the rest is the default camera
    let name = |flag: &str, given: bool| {
        if given {
            flag.to_string()
        } else {
            format!("the default {}", flag.trim_start_matches("--"))
        }
    };
    let (ne, nt, nu) = (
        name("--eye", a.eye.is_some()),
        name("--target", a.target.is_some()),
        name("--up", a.up.is_some()),
    );
    if !(eye.is_finite() && target.is_finite()) {
        return Err(user(format!(
            "{ne} {:?} and {nt} {:?} are not finite (the cloud's extent is beyond float32; rescale it)",
            view.eye, view.target
        )));
    }
    let v = target - eye;
    let scale = eye.abs().max(target.abs()).max_element();
    if !(v.length() > 1e-6 * scale) {
        return Err(user(format!(
            "{ne} {:?} and {nt} {:?} must differ",
            view.eye, view.target
        )));
    }
    if up.length() == 0.0 {
        return Err(user(format!("{nu} must not be zero")));
    }
    if a.up.is_none() && v.normalize().cross(up.normalize()).length() < 1e-4 {
        // the user's eye and target look along the default up: take the
        // axis least parallel to the view as up instead
        let d = v.normalize();
        let axes = [[0.0f32, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        view.up = *axes
            .iter()
            .min_by(|x, y| {
                let dx = (d.x * x[0] as f64 + d.y * x[1] as f64 + d.z * x[2] as f64).abs();
                let dy = (d.x * y[0] as f64 + d.y * y[1] as f64 + d.z * y[2] as f64).abs();
                dx.total_cmp(&dy)
            })
            .unwrap();
        if a.light.is_none() {
            view.light = pss::render::light_for(view.eye, view.target, view.up);
        }
        return Ok(());
    }
    if v.normalize().cross(up.normalize()).length() < 1e-4 {
        return Err(user(format!(
            "{nu} {:?} is parallel to the view direction (from {ne} to {nt})",
            view.up
        )));
    }
    Ok(())
}

fn render_volume(a: RenderArgs) -> Result<()> {
    let iso = a.iso.ok_or_else(|| {
        user(format!(
            "{}: ray casting a volume needs --iso V",
            a.input.display()
        ))
    })?;
    let (backend, vol) = a
        .backend
        .open_while(|| read_for_extraction(&a.input, &a.raw))?;
    let missing = vol.missing_count();
    if missing > 0 {
        crate::note!(
            "pss: {}: {missing} NaN/Inf voxels treated as missing: rays pass where they lie (a missing slice cuts the surface open)",
            a.input.display()
        );
    }
    let mut opts = ExtractOptions::iso(iso);
    opts.h = a.h;
    opts.radius = a.radius;
    opts.k = a.k;
    opts.tau = a.tau;
    opts.band = match a.band {
        super::BandArg::Distance => pss::Band::Distance,
        super::BandArg::Value => pss::Band::Value,
    };
    opts.refine = match a.stage.unwrap_or(super::StageArg::Refine) {
        super::StageArg::Refine => Some(pss::RefineOptions {
            h: a.refine_h,
            ..Default::default()
        }),
        super::StageArg::Predictor if a.refine_h.is_some() => {
            return Err(user(format!(
                "{}: --refine-h is the width of --stage refine's fit; --stage predictor has none",
                a.input.display()
            )))
        }
        super::StageArg::Predictor => {
            let sp = vol.spacing;
            let ratio = sp.iter().fold(0f64, |m, &x| m.max(x)) / sp.iter().fold(f64::MAX, |m, &x| m.min(x));
            if ratio >= 3.0 {
                crate::note!(
                    "pss: {}: slices {ratio:.1}x thicker than the voxels are wide: the predictor's ball spans one or two of them, and rays pass between (rings, see-through); --stage refine (the default) follows thick slices",
                    a.input.display()
                );
            }
            None
        }
        super::StageArg::Corrector => {
            return Err(user(format!(
                "{}: --stage corrector: the ray caster stops at the predictor (--stage predictor) or refines (--stage refine, the default)",
                a.input.display()
            )))
        }
    };
    let mut view = pss::render::frame_volume(&vol, iso as f32, a.size[0], a.size[1], a.fov);
    apply_camera(&a, &mut view, [0.0; 3])?;
    let pb = progress_bar();
    let progress = report_to(&pb);
    let (frame, mut stats) = pss::render::raycast_volume(&vol, &opts, &view, &backend, &progress)
        .map_err(blame(&a.input, "ray casting"))?;
    pb.finish_and_clear();
    stats.input = a.input.display().to_string();
    finish_render(&a, &frame, &stats, [0.0; 3])
}

fn finish_render(
    a: &RenderArgs,
    frame: &pss::render::Frame,
    stats: &pss::render::RenderStats,
    origin: [f64; 3],
) -> Result<()> {
    if stats.hits == 0 {
        // an empty image is a result, but rarely the one wanted
        crate::note!(
            "pss: {}: no ray hit the surface (the image is empty): the camera may miss the object, or its samples form no surface (collinear, too sparse for h)",
            a.input.display()
        );
    }
    pss_io::preview::write_rgba_png(&a.output, a.size[0], a.size[1], &frame.rgba)?;
    if let Some(h) = &a.hits {
        let w = a.size[0] as usize;
        let hits: Vec<([f32; 3], [f32; 3], [i32; 2])> = frame
            .hit_p
            .iter()
            .zip(&frame.hit_n)
            .enumerate()
            .filter(|(_, (p, _))| p[3] == 1.0)
            .map(|(k, (p, n))| {
                (
                    [p[0], p[1], p[2]],
                    [n[0], n[1], n[2]],
                    [(k % w) as i32, (k / w) as i32],
                )
            })
            .collect();
        pss_io::ply::write_hits_at(h, &hits, origin)?;
    }
    write_stats(a.stats.as_deref(), &stats)?;
    crate::info!(
        "wrote {} ({}x{}, {} hits, {:.3} s per frame, {:.0} rays/s, {} on {})",
        a.output.display(),
        a.size[0],
        a.size[1],
        stats.hits,
        stats.frame_seconds,
        stats.primary_rays_per_second,
        stats.backend,
        stats.device
    );
    Ok(())
}
