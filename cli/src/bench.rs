//! `pss bench extract`: candidates per second of the predictor and of
//! predictor + corrector, OpenCL against the CPU reference, in one process.

use crate::cmd::{BackendArg, BackendArgs};
use anyhow::Result;
use clap::{Args, Subcommand};
use pss::{Backend, ExtractOptions, Stage};
use pss_core::synth::{Shape, Spec};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Volume extraction throughput.
    Extract(ExtractBench),
    /// Ray tracing: primary rays per second and fps at 512x512.
    Render(RenderBench),
    /// Ray tracing against the truth: the PSS of a mesh's vertices (no
    /// normals given) against a ray cast of the mesh itself, from 6 cameras
    /// around it; coverage, false hits, depth error and dark pixels per view.
    Truth(TruthBench),
    /// Export throughput per format, and meshing time against extraction time.
    Export(ExportBench),
    /// The uniform grid built on the host against on the OpenCL device.
    Grid(GridBench),
    /// Draw a chart (JSON: title, x_label, y_label, log_x, log_y, series of
    /// {name, points: [[x, y], ...], line}) as a PNG, for the report of `bench/all.sh`.
    Plot(PlotArgs),
    /// FLOPs per item counted from the kernels, achieved GFLOP/s, and the
    /// device's float4 FMA peak measured by a micro-kernel, in one run.
    Flops(crate::flops::FlopsBench),
}

#[derive(Args)]
struct PlotArgs {
    /// The chart, as JSON.
    spec: PathBuf,
    /// The chart's PNG.
    #[arg(short, long)]
    output: PathBuf,
}

fn bench_plot(a: PlotArgs) -> Result<()> {
    crate::outputs::Plan::new()
        .input(&a.spec)
        .output("-o", &a.output, &crate::outputs::PNG)?
        .check()?;
    let text = std::fs::read_to_string(&a.spec)
        .map_err(|e| crate::UserError(format!("{}: {e}", a.spec.display())))?;
    let chart: crate::plot::Chart = serde_json::from_str(&text)
        .map_err(|e| crate::UserError(format!("{}: not a chart: {e}", a.spec.display())))?;
    crate::plot::write_png(&a.output, &chart)?;
    crate::say!("wrote {}", a.output.display());
    Ok(())
}

#[derive(Args)]
struct GridBench {
    /// Cloud sizes (points on a noisy sphere).
    #[arg(long, value_delimiter = ',', default_values_t = vec![100_000usize, 1_000_000, 4_000_000])]
    sizes: Vec<usize>,
    /// Repetitions per measurement (the median is reported).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
}

fn bench_grid(b: GridBench) -> Result<()> {
    use pss_core::grid::Grid;
    let backend = BackendArgs {
        backend: BackendArg::Opencl,
        device: None,
    }
    .open()?;
    let Backend::OpenCl(rt) = &backend else {
        anyhow::bail!("no OpenCL device")
    };
    crate::say!("device: {}", rt.info.label());
    crate::say!("| points | host build s | device build s (frame on host + count, scan, scatter) | host / device |");
    crate::say!("|---|---|---|---|");
    for &n in &b.sizes {
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let pos: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let r = (1.0 - y * y).sqrt();
                let t = golden * i as f64;
                [(r * t.cos()) as f32, y as f32, (r * t.sin()) as f32]
            })
            .collect();
        let cell = 2.5 * (4.0 * std::f32::consts::PI / n as f32).sqrt();
        let mut host_t = Vec::new();
        let mut dev_t = Vec::new();
        for _ in 0..b.repeat.max(1) + 1 {
            let t = Instant::now();
            let g = Grid::build(&pos, cell, 2.0 * cell);
            host_t.push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            let f = Grid::frame(&pos, cell, 2.0 * cell);
            let params = pss_core::CloudParams {
                origin: [f.origin[0], f.origin[1], f.origin[2], f.cell],
                dims: [f.dims[0], f.dims[1], f.dims[2], 0],
                ..Default::default()
            };
            let p4: Vec<[f32; 4]> = pos.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
            let (start, _) = pss_cl::stages::build_grid(rt, &params, &p4)?;
            dev_t.push(t.elapsed().as_secs_f64());
            assert_eq!(start, g.start);
        }
        // the first round warms the kernel compiler
        host_t.remove(0);
        dev_t.remove(0);
        let (h, d) = (median(host_t), median(dev_t));
        crate::say!("| {n} | {h:.4} | {d:.4} | {:.2} |", h / d);
    }
    Ok(())
}

#[derive(Args)]
struct ExportBench {
    /// Cloud to export (the dragon res2).
    #[arg(long, default_value = "data/cache/dragon_vrip_res2_100250v.ply.gz")]
    cloud: PathBuf,
    /// Volume for the meshing comparison (the MNI brain).
    #[arg(long, default_value = "data/cache/mni152_t1_197x233x189_u8.nii.gz")]
    volume: PathBuf,
    /// Iso-value of the volume's surface.
    #[arg(long, default_value_t = 90.0)]
    iso: f64,
    /// Repetitions per measurement (the median is reported).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
}

fn bench_export(b: ExportBench) -> Result<()> {
    use pss_io::gltf::GltfKind;
    use pss_io::ply::PlyKind;
    use pss_io::sink::OutputFormat;
    let backend = BackendArgs {
        backend: BackendArg::Opencl,
        device: None,
    }
    .open()?;
    let cloud = pss_io::cloud::read(&b.cloud)?;
    let pts = pss::project::project(&cloud, &Default::default(), &backend, &|_, _, _| {})
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .points;
    let dir = std::env::temp_dir().join(format!("pss-bench-export-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let formats: [(&str, &str, OutputFormat); 9] = [
        ("surfel PLY", "a.ply", OutputFormat::default()),
        (
            "surfel PLY ascii",
            "b.ply",
            OutputFormat {
                ascii: true,
                ..Default::default()
            },
        ),
        (
            "3DGS PLY",
            "c.ply",
            OutputFormat {
                ply: PlyKind::Gaussian,
                ..Default::default()
            },
        ),
        ("glTF points .glb", "d.glb", OutputFormat::default()),
        ("glTF points .gltf", "e.gltf", OutputFormat::default()),
        (
            "glTF splat discs .glb",
            "f.glb",
            OutputFormat {
                gltf: GltfKind::Discs,
                ..Default::default()
            },
        ),
        (
            "glTF points .glb --compress",
            "h.glb",
            OutputFormat {
                gltf_compress: true,
                ..Default::default()
            },
        ),
        (
            "glTF splat discs .glb --compress",
            "i.glb",
            OutputFormat {
                gltf: GltfKind::Discs,
                gltf_compress: true,
                ..Default::default()
            },
        ),
        ("XYZ text", "g.xyz", OutputFormat::default()),
    ];
    crate::say!("{}: {} points", b.cloud.display(), pts.len());
    crate::say!("| format | MB | points/s |");
    crate::say!("|---|---|---|");
    for (name, file, f) in formats {
        let path = dir.join(file);
        let mut times = Vec::new();
        for _ in 0..b.repeat.max(1) {
            let t = Instant::now();
            if let Some(r) = pss_io::text::write(&path, &pts) {
                r?;
            } else {
                let mut s = pss_io::sink::open(&path, f)?;
                s.push(&pts)?;
                s.finish()?;
            }
            times.push(t.elapsed().as_secs_f64());
        }
        let mb = std::fs::metadata(&path)?.len() as f64 / 1e6;
        crate::say!(
            "| {name} | {mb:.1} | {:.0} |",
            pts.len() as f64 / median(times)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    let vol = pss_io::read_volume(&b.volume, &Default::default())?;
    let mut o = ExtractOptions::iso(b.iso);
    o.stage = Stage::Predictor;
    let t = Instant::now();
    let e = pss::extract(&vol, &o, &backend, &|_, _, _| {})?;
    let extract_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let m = pss::meshing::mesh_points(&e.points).ok_or_else(|| anyhow::anyhow!("no spacing"))?;
    let mesh_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mc = pss_core::mesh::marching_cubes(&vol, b.iso as f32);
    let mc_s = t.elapsed().as_secs_f64();
    let (r, rc) = (m.edge_report(), mc.edge_report());
    crate::say!();
    crate::say!(
        "{} at iso {} (extraction: predictor on {})",
        b.volume.display(),
        b.iso,
        backend.device()
    );
    crate::say!("| step | seconds | ratio to extraction | triangles | boundary edges |");
    crate::say!("|---|---|---|---|---|");
    crate::say!("| pss extract --stage predictor | {extract_s:.3} | 1.00 | | |");
    crate::say!(
        "| PSS mesh of those points | {mesh_s:.3} | {:.2} | {} | {:.2}% |",
        mesh_s / extract_s,
        m.tri.len(),
        100.0 * r.boundary as f64 / r.edges as f64
    );
    crate::say!(
        "| marching cubes of the volume | {mc_s:.3} | {:.2} | {} | {:.2}% |",
        mc_s / extract_s,
        mc.tri.len(),
        100.0 * rc.boundary as f64 / rc.edges as f64
    );
    Ok(())
}

#[derive(Args)]
struct RenderBench {
    /// Clouds to render [default: the horse and the dragon res2 from data/cache].
    clouds: Vec<PathBuf>,
    /// Image width and height in pixels.
    #[arg(long, default_value_t = 512)]
    size: u32,
    /// Frames per measurement (after one warm-up frame); the median is reported.
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Skip the CPU reference.
    #[arg(long)]
    no_cpu: bool,
    /// Iterations of section 6 to measure.
    #[arg(long, value_delimiter = ',', default_values_t = vec![2u32, 3])]
    iterations: Vec<u32>,
    /// Only primary rays (no reflection + shadow runs).
    #[arg(long)]
    primary_only: bool,
    /// Also measure every row with `--adaptive-h` (the cost of adaptive h
    /// as a ratio to the global h's frame rate, in the same run).
    #[arg(long)]
    adaptive_h: bool,
    /// Also write every row as JSON (with the preparation seconds).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Use the first OpenCL device whose "platform / name" contains this.
    #[arg(long)]
    device: Option<String>,
}

#[derive(serde::Serialize)]
struct RenderRow {
    cloud: String,
    points: usize,
    backend: String,
    iterations: u32,
    secondary: bool,
    adaptive_h: bool,
    /// Samples whose h grew under `adaptive_h`.
    adaptive_points: usize,
    hits: usize,
    prepare_seconds: f64,
    frame_seconds: f64,
    rays_per_second: f64,
    fps: f64,
}

/// Checks a `--json` output before any work.
pub fn plan_json(json: Option<&std::path::Path>) -> Result<()> {
    if let Some(j) = json {
        crate::outputs::Plan::new()
            .output("--json", j, &crate::outputs::JSON)?
            .check()?;
    }
    Ok(())
}

fn bench_render(b: RenderBench) -> Result<()> {
    plan_json(b.json.as_deref())?;
    let clouds = if b.clouds.is_empty() {
        vec![
            PathBuf::from("data/cache/horse_48485v.ply"),
            PathBuf::from("data/cache/dragon_vrip_res2_100250v.ply.gz"),
        ]
    } else {
        b.clouds.clone()
    };
    let mut backends = vec![BackendArgs {
        backend: BackendArg::Opencl,
        device: b.device.clone(),
    }
    .open()?];
    if !b.no_cpu {
        backends.push(Backend::Cpu);
    }
    crate::say!(
        "| cloud | points | backend | iterations | h | secondary rays | hits | primary rays/s | fps |"
    );
    crate::say!("|---|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for path in &clouds {
        let cloud = pss_io::cloud::read(path)?;
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        for be in &backends {
            for (&iterations, adaptive) in b.iterations.iter().flat_map(|i| {
                [false, true]
                    .into_iter()
                    .filter(|&a| !a || b.adaptive_h)
                    .map(move |a| (i, a))
            }) {
                let opts = pss::render::RenderOptions {
                    iterations,
                    adaptive,
                    ..Default::default()
                };
                let mut prep = pss::render::prepare(&cloud, &opts, be)
                    .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
                let secondaries: &[bool] = if b.primary_only {
                    &[false]
                } else {
                    &[false, true]
                };
                for &secondary in secondaries {
                    let mut view = pss::render::frame_box(&cloud.pos, b.size, b.size, 30.0);
                    view.reflect = secondary;
                    view.shadows = secondary;
                    prep.render(&view, &|_, _, _| {})
                        .map_err(|e| anyhow::anyhow!("{e}"))?;
                    let mut times = Vec::new();
                    for _ in 0..b.repeat.max(1) {
                        times.push(
                            prep.render(&view, &|_, _, _| {})
                                .map_err(|e| anyhow::anyhow!("{e}"))?
                                .seconds,
                        );
                    }
                    let t = median(times);
                    let rays = (b.size * b.size) as f64;
                    let h = if adaptive {
                        format!(
                            "adaptive ({} larger, up to {:.2}x)",
                            prep.stats.adaptive_points, prep.stats.h_ratio_max
                        )
                    } else {
                        "global".to_string()
                    };
                    crate::say!(
                        "| {name} | {} | {} | {iterations} | {h} | {} | {} | {:.0} | {:.2} |",
                        cloud.len(),
                        be.device(),
                        if secondary {
                            "reflection + shadow"
                        } else {
                            "none"
                        },
                        prep.stats.hits,
                        rays / t,
                        1.0 / t
                    );
                    rows.push(RenderRow {
                        cloud: name.clone(),
                        points: cloud.len(),
                        backend: be.device(),
                        iterations,
                        secondary,
                        adaptive_h: adaptive,
                        adaptive_points: prep.stats.adaptive_points,
                        hits: prep.stats.hits,
                        prepare_seconds: prep.stats.prepare_seconds,
                        frame_seconds: t,
                        rays_per_second: rays / t,
                        fps: 1.0 / t,
                    });
                }
            }
        }
    }
    crate::cmd::write_stats(b.json.as_deref(), &rows)?;
    Ok(())
}

#[derive(Args)]
struct TruthBench {
    /// PLY meshes [default: the horse and the dragon res2 from data/cache].
    meshes: Vec<PathBuf>,
    /// Image width and height in pixels.
    #[arg(long, default_value_t = 256)]
    size: u32,
    /// Iterations of section 6 per ray.
    #[arg(long, default_value_t = 2)]
    iterations: u32,
    /// Smoothing length (world units) [default: 1.75 mean spacings, as `pss render`].
    #[arg(long)]
    h: Option<f64>,
    /// Adaptive smoothing length (as `pss render --adaptive-h`; the default
    /// unless --h is given, as `pss render`).
    #[arg(long, conflicts_with = "fixed_h")]
    adaptive_h: bool,
    /// One smoothing length everywhere (as `pss render --fixed-h`).
    #[arg(long)]
    fixed_h: bool,
    /// Render a cloud whose density varies K-fold: every vertex below the
    /// median along --thin-axis, one in K above it (`pss::truth::thin_half`);
    /// the mesh stays the truth.
    #[arg(long, value_name = "K", default_value_t = 1)]
    thin_half: usize,
    /// Also render every view with shadow rays and compare them with the
    /// mesh's (through the BVH): self-shadowing and missed shadows.
    #[arg(long)]
    shadows: bool,
    /// The axis of --thin-half: 0 (x), 1 (y) or 2 (z); 3 thins everywhere.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(0..4))]
    thin_axis: u8,
    /// Write, per mesh and view, the mesh | the PSS | the errors (red: missed,
    /// blue: behind, yellow: ahead or outside) as PNGs into this folder.
    #[arg(long)]
    images: Option<PathBuf>,
    /// Also write every row as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Cameras: `axes` (6, along +-X, +-Y, +-Z), `corners` (8, from the box's
    /// corners, 35 degrees above or below: oblique and low views) or `all`.
    #[arg(long, default_value = "axes", value_parser = ["axes", "corners", "all"])]
    views: String,
    /// Ray cast this volume's PSS instead (as `pss render VOLUME --iso`),
    /// against its marching-cubes mesh at --iso (the trilinear field's
    /// iso-surface); --h in voxels [default: 2]. Spacings are voxel units.
    #[arg(long, requires = "iso", conflicts_with_all = ["meshes", "adaptive_h", "fixed_h", "shadows"])]
    volume: Option<PathBuf>,
    /// Iso-value of --volume.
    #[arg(long, requires = "volume")]
    iso: Option<f64>,
    /// The predictor's candidate band for --volume, as `pss render --band`.
    #[arg(long, value_enum, default_value = "distance", requires = "volume")]
    band: crate::cmd::BandArg,
    /// The ray cast's surface for --volume, as `pss render --stage`
    /// (predictor or refine) [default: refine].
    #[arg(long, value_enum, requires = "volume")]
    stage: Option<crate::cmd::StageArg>,
    #[command(flatten)]
    backend: BackendArgs,
}

#[derive(serde::Serialize)]
struct TruthRow {
    mesh: String,
    points: usize,
    spacing: f64,
    #[serde(flatten)]
    stats: pss::truth::TruthStats,
}

fn bench_truth(b: TruthBench) -> Result<()> {
    plan_json(b.json.as_deref())?;
    if let Some(dir) = &b.images {
        if !dir.is_dir() {
            return Err(
                crate::UserError(format!("--images {}: not a folder", dir.display())).into(),
            );
        }
    }
    if let Some(v) = &b.volume {
        return bench_truth_volume(&b, v);
    }
    let meshes = if b.meshes.is_empty() {
        vec![
            PathBuf::from("data/cache/horse_48485v.ply"),
            PathBuf::from("data/cache/dragon_vrip_res2_100250v.ply.gz"),
        ]
    } else {
        b.meshes.clone()
    };
    for m in &meshes {
        if !m.exists() {
            return Err(crate::UserError(format!(
                "{}: no such file{}",
                m.display(),
                if b.meshes.is_empty() {
                    " (the default meshes are read from the repository's data/cache: run from its root after data/fetch.sh, or name PLY meshes)"
                } else {
                    ""
                }
            ))
            .into());
        }
    }
    let backend = b.backend.open()?;
    truth_header();
    let mut rows = Vec::new();
    // every mesh read (and refused) before any work
    let read: Vec<_> = meshes
        .iter()
        .map(|p| pss_io::cloud::read_mesh(p))
        .collect::<Result<_, _>>()?;
    for (path, (mut cloud, tri)) in meshes.iter().zip(read) {
        cloud.nrm = None;
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let bvh = pss_core::bvh::TriBvh::new(&cloud.pos, &tri);
        let opts = pss::render::RenderOptions {
            h: b.h,
            iterations: b.iterations,
            adaptive: crate::cmd::adaptive_h(b.adaptive_h, b.fixed_h, b.h),
            ..Default::default()
        };
        let sampled = pss_core::Cloud {
            pos: pss::truth::thin_half(&cloud.pos, b.thin_half, b.thin_axis as usize),
            origin: cloud.origin,
            nrm: None,
            color: None,
            radius: None,
            dropped_nan: 0,
        };
        let mut prep = pss::render::prepare(&sampled, &opts, &backend)
            .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        let spacing = prep.norm.scale;
        let t = &prep.stats;
        crate::say!(
            "{name}: {} points, spacing {spacing:.4}, h {:.4}, {} with a larger h (up to {:.2}x), {} grids, prepared in {:.2} s",
            t.points, t.h, t.adaptive_points, t.h_ratio_max, t.grid_levels, t.prepare_seconds
        );
        // the false hits in the samples' own spacing too (a cloud whose
        // density varies: --thin-half)
        let local = pss::truth::LocalSpacing::new(&sampled.pos, spacing);
        let mut views = Vec::new();
        if b.views != "corners" {
            views.extend(pss::truth::views_around(&cloud.pos, b.size, b.size, 30.0));
        }
        if b.views != "axes" {
            views.extend(pss::truth::views_corners(&cloud.pos, b.size, b.size, 30.0));
        }
        for (k, (view_name, view)) in views.into_iter().enumerate() {
            let frame = prep
                .render(&view, &|_, _, _| {})
                .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
            let mut shadowed = |v: &pss::render::View| -> Result<pss::render::Frame> {
                prep.render(v, &|_, _, _| {})
                    .map_err(|e| anyhow::anyhow!("{name}: {e}"))
            };
            let shadow_pass: Option<&mut RenderView> =
                if b.shadows { Some(&mut shadowed) } else { None };
            let st = truth_view(
                &b,
                &TruthScene {
                    name: &name,
                    pos: &cloud.pos,
                    tri: &tri,
                    bvh: &bvh,
                    spacing,
                    local: Some(&local),
                },
                k,
                &view_name,
                &view,
                &frame,
                shadow_pass,
            )?;
            rows.push(TruthRow {
                mesh: name.clone(),
                points: sampled.len(),
                spacing,
                stats: st,
            });
        }
    }
    crate::cmd::write_stats(b.json.as_deref(), &rows)?;
    Ok(())
}

/// Renders one view (the cloud's shadow pass of `pss bench truth`).
type RenderView<'a> = dyn FnMut(&pss::render::View) -> Result<pss::render::Frame> + 'a;

fn truth_header() {
    crate::say!("| mesh | view | interior px | unsampled | coverage | false hits | behind | off | outside | false hits, local spacing | ahead | depth median (spacings) | depth p95 (spacings) | near-black | mesh near-black |");
    crate::say!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
}

/// The truth one view is compared with: a mesh (world coordinates), its BVH
/// and the length unit of the errors (mean spacings, or voxel units).
struct TruthScene<'a> {
    name: &'a str,
    pos: &'a [[f32; 3]],
    tri: &'a [[u32; 3]],
    bvh: &'a pss_core::bvh::TriBvh,
    spacing: f64,
    /// The samples' own spacing (clouds), for the `*_local` false hits.
    local: Option<&'a pss::truth::LocalSpacing>,
}

/// Compares one rendered view with the ray cast of the truth mesh: prints
/// its row, writes its images under `--images`, and with `shadowed` (clouds'
/// `--shadows`) renders the view with shadow rays and compares those too.
fn truth_view(
    b: &TruthBench,
    t: &TruthScene,
    k: usize,
    view_name: &str,
    view: &pss::render::View,
    frame: &pss::render::Frame,
    shadowed: Option<&mut RenderView>,
) -> Result<pss::truth::TruthStats> {
    let (name, spacing) = (t.name, t.spacing);
    let cast = pss::truth::cast_mesh(
        t.bvh,
        t.pos,
        t.tri,
        view,
        (pss::truth::SAMPLED_SPACINGS * spacing) as f32,
    );
    let st = pss::truth::compare(view_name, frame, view, &cast, t.bvh, spacing, t.local);
    if let Some(render) = shadowed {
        let sv = pss::render::View {
            shadows: true,
            ..view.clone()
        };
        let shadowed = render(&sv)?;
        let ss =
            pss::truth::compare_shadows(view_name, frame, &shadowed, view, &cast, t.bvh, spacing);
        crate::say!(
            "{name} {view_name}: shadows: {} lit pixels compared, {} in the mesh's shadow; self-shadowing {:.2}% of the lit, missed {:.2}% of the shadowed",
            ss.compared,
            ss.mesh_shadowed,
            100.0 * ss.false_shadow,
            100.0 * ss.missed_shadow
        );
    }
    let pct = |x: f64| {
        if x.is_finite() {
            format!("{:.2}%", 100.0 * x)
        } else {
            "n/a".to_string()
        }
    };
    crate::say!(
            "| {name} | {view_name} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.3} | {:.3} | {} | {} |",
            st.interior,
            st.unsampled,
            pct(st.coverage),
            pct(st.false_hits),
            pct(st.behind),
            pct(st.off),
            pct(st.outside),
            pct(st.false_hits_local),
            pct(st.ahead),
            st.depth_median,
            st.depth_p95,
            pct(st.near_black),
            pct(st.mesh_near_black)
        );
    if let Some(dir) = &b.images {
        let mesh_rgba =
            pss::truth::shade_mesh(view, &cast.depth, &cast.normal, pss::render::DEFAULT_COLOR);
        let errors = pss::truth::error_image(frame, view, &cast.depth, t.bvh, spacing);
        let (w, h) = (b.size as usize, b.size as usize);
        let mut side = vec![0u32; 3 * w * h];
        for j in 0..h {
            for (p, img) in [&mesh_rgba, &frame.rgba, &errors].iter().enumerate() {
                side[j * 3 * w + p * w..j * 3 * w + (p + 1) * w]
                    .copy_from_slice(&img[j * w..(j + 1) * w]);
            }
        }
        let stem = name.split('.').next().unwrap_or("mesh");
        let mut tag = String::new();
        if b.thin_half > 1 {
            tag += &format!("_thin{}", b.thin_half);
        }
        if !crate::cmd::adaptive_h(b.adaptive_h, b.fixed_h, b.h) {
            tag += "_fixed";
        }
        let out = dir.join(format!("truth_{stem}{tag}_{k}.png"));
        pss_io::preview::write_rgba_png(&out, 3 * b.size, b.size, &side)?;
    }
    Ok(st)
}

/// `pss bench truth --volume V --iso X`: the ray cast volume PSS against the
/// marching-cubes mesh of the same iso-value, from the same cameras.
fn bench_truth_volume(b: &TruthBench, path: &std::path::Path) -> Result<()> {
    let iso = b.iso.expect("clap requires --iso with --volume");
    let (backend, vol) = b
        .backend
        .open_while(|| Ok(pss_io::read_volume(path, &Default::default())?))?;
    let name = path
        .file_name()
        .unwrap_or_default()
        .to_string_lossy()
        .to_string();
    let mesh = pss_core::mesh::marching_cubes(&vol, iso as f32);
    if mesh.tri.is_empty() {
        return Err(crate::UserError(format!(
            "{}: no iso-surface at {iso} (no marching-cubes triangle)",
            path.display()
        ))
        .into());
    }
    let bvh = pss_core::bvh::TriBvh::new(&mesh.pos, &mesh.tri);
    let spacing = vol.voxel_unit();
    let mut opts = pss::ExtractOptions::iso(iso);
    opts.h = b.h;
    opts.band = match b.band {
        crate::cmd::BandArg::Distance => pss::Band::Distance,
        crate::cmd::BandArg::Value => pss::Band::Value,
    };
    opts.refine = match b.stage.unwrap_or(crate::cmd::StageArg::Refine) {
        crate::cmd::StageArg::Refine => Some(Default::default()),
        crate::cmd::StageArg::Predictor => None,
        crate::cmd::StageArg::Corrector => {
            return Err(crate::UserError(
                "--stage corrector: the ray caster stops at the predictor or refines".into(),
            )
            .into())
        }
    };
    crate::say!(
        "{name}: iso {iso}, marching cubes {} vertices, {} triangles; voxel unit {spacing:.4}",
        mesh.pos.len(),
        mesh.tri.len()
    );
    truth_header();
    let mut views = Vec::new();
    if b.views != "corners" {
        views.extend(pss::truth::views_around(&mesh.pos, b.size, b.size, 30.0));
    }
    if b.views != "axes" {
        views.extend(pss::truth::views_corners(&mesh.pos, b.size, b.size, 30.0));
    }
    let scene = TruthScene {
        name: &name,
        pos: &mesh.pos,
        tri: &mesh.tri,
        bvh: &bvh,
        spacing,
        local: None,
    };
    let mut rows = Vec::new();
    for (k, (view_name, view)) in views.into_iter().enumerate() {
        let (frame, rs) = pss::render::raycast_volume(&vol, &opts, &view, &backend, &|_, _, _| {})
            .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        let st = truth_view(b, &scene, k, &view_name, &view, &frame, None)?;
        rows.push(TruthRow {
            mesh: name.clone(),
            points: rs.points,
            spacing,
            stats: st,
        });
    }
    crate::cmd::write_stats(b.json.as_deref(), &rows)?;
    Ok(())
}

#[derive(Args)]
struct ExtractBench {
    /// Real volume to measure with its iso-value (e.g. data/cache/mni152_t1_197x233x189_u8.nii.gz).
    #[arg(long)]
    volume: Option<PathBuf>,
    /// Iso-value for --volume.
    #[arg(long, default_value_t = 90.0)]
    iso: f64,
    /// Size of the synthetic torus.
    #[arg(long, default_value_t = 256)]
    size: usize,
    /// Repetitions per measurement (the median is reported).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Skip the CPU reference (it is slow on big volumes).
    #[arg(long)]
    no_cpu: bool,
    /// Use the first OpenCL device whose "platform / name" contains this.
    #[arg(long)]
    device: Option<String>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

pub fn run(a: BenchArgs) -> Result<()> {
    let b = match a.what {
        BenchWhat::Extract(b) => b,
        BenchWhat::Render(r) => return bench_render(r),
        BenchWhat::Truth(t) => return bench_truth(t),
        BenchWhat::Export(e) => return bench_export(e),
        BenchWhat::Grid(g) => return bench_grid(g),
        BenchWhat::Plot(p) => return bench_plot(p),
        BenchWhat::Flops(f) => return crate::flops::run(f),
    };
    if !(4..=2048).contains(&b.size) {
        return Err(crate::UserError(format!("--size {} must lie in [4, 2048]", b.size)).into());
    }
    // the volume, its weights and the candidates' arrays, about 16 bytes a voxel
    pss_io::check_memory(
        &format!("a {0}x{0}x{0} torus", b.size),
        (b.size as u128).pow(3) * 16,
    )
    .map_err(|e| crate::UserError(format!("bench extract --size {}: {e}", b.size)))?;
    let mut cases: Vec<(String, pss_core::Volume, f64)> = Vec::new();
    if let Some(p) = &b.volume {
        cases.push((
            p.display().to_string(),
            pss_io::read_volume(p, &Default::default())?,
            b.iso,
        ));
    }
    cases.push((
        format!("synthetic torus {}^3", b.size),
        Spec::cube(Shape::Torus, b.size).sample(),
        127.5,
    ));
    let mut backends = vec![BackendArgs {
        backend: BackendArg::Opencl,
        device: b.device.clone(),
    }
    .open()?];
    if !b.no_cpu {
        backends.push(Backend::Cpu);
    }
    crate::say!(
        "| volume | backend | candidates | predictor cand/s | predictor+corrector cand/s |"
    );
    crate::say!("|---|---|---|---|---|");
    for (name, vol, iso) in &cases {
        let mut rates = Vec::new();
        for be in &backends {
            let mut r = [0.0f64; 2];
            let mut cand = 0;
            for (s, stage) in [Stage::Predictor, Stage::Corrector].into_iter().enumerate() {
                let mut o = ExtractOptions::iso(*iso);
                o.stage = stage;
                let mut times = Vec::new();
                for _ in 0..b.repeat.max(1) {
                    let t = Instant::now();
                    let e = pss::extract(vol, &o, be, &|_, _, _| {})?;
                    let st = &e.stats;
                    times.push(st.seconds.predictor + st.seconds.corrector);
                    cand = st.candidates;
                    let _ = t;
                }
                r[s] = cand as f64 / median(times);
            }
            crate::say!(
                "| {name} | {} | {cand} | {:.0} | {:.0} |",
                be.device(),
                r[0],
                r[1]
            );
            rates.push(r);
        }
        if rates.len() == 2 {
            crate::say!(
                "| {name} | ratio OpenCL / CPU | | {:.2}x | {:.2}x |",
                rates[0][0] / rates[1][0],
                rates[0][1] / rates[1][1]
            );
        }
    }
    Ok(())
}
