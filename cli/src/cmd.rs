use crate::UserError;
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use pss::{Backend, BackendChoice, ExtractOptions, Stage, SurfaceOpt};
use pss_core::synth::{Shape, Spec};
use pss_core::{DType, Volume};
use pss_io::raw::RawOptions;
use std::path::{Path, PathBuf};
use std::time::Instant;

fn user(msg: impl Into<String>) -> anyhow::Error {
    UserError(msg.into()).into()
}

fn parse3<T: std::str::FromStr>(s: &str) -> Result<[T; 3], String> {
    let v: Vec<T> = s
        .split(',')
        .map(|x| x.trim().parse::<T>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("expected three comma-separated numbers, got {s:?}"))?;
    v.try_into()
        .map_err(|_| format!("expected three comma-separated numbers, got {s:?}"))
}

fn parse_dtype(s: &str) -> Result<DType, String> {
    DType::parse(s)
        .ok_or_else(|| format!("unknown type {s:?} (u8, i8, u16, i16, u32, i32, f32, f64)"))
}

/// How to read a headerless raw volume (ignored for NRRD and NIfTI).
#[derive(Args, Clone, Debug, Default)]
pub struct RawArgs {
    /// Raw volume dims X,Y,Z (x fastest in memory).
    #[arg(long, value_parser = parse3::<usize>, value_name = "X,Y,Z")]
    dims: Option<[usize; 3]>,
    /// Raw sample type: u8|i8|u16|i16|u32|i32|f32|f64.
    #[arg(long, value_parser = parse_dtype)]
    dtype: Option<DType>,
    /// Raw voxel spacing (world units).
    #[arg(long, value_parser = parse3::<f64>, value_name = "SX,SY,SZ")]
    spacing: Option<[f64; 3]>,
    /// Raw volume origin (world units).
    #[arg(long, value_parser = parse3::<f64>, value_name = "X,Y,Z", allow_hyphen_values = true)]
    origin: Option<[f64; 3]>,
    /// Raw byte order.
    #[arg(long, value_enum, default_value = "little")]
    endian: Endian,
}

#[derive(Clone, Copy, Debug, Default, ValueEnum)]
enum Endian {
    #[default]
    Little,
    Big,
}

impl RawArgs {
    fn options(&self) -> RawOptions {
        RawOptions {
            dims: self.dims,
            dtype: self.dtype,
            spacing: self.spacing,
            origin: self.origin,
            big_endian: matches!(self.endian, Endian::Big),
        }
    }
}

fn read(path: &Path, raw: &RawArgs) -> Result<Volume> {
    Ok(pss_io::read_volume(path, &raw.options())?)
}

pub fn devices() -> Result<()> {
    let n = pss_cl::probe();
    if n == 0 {
        println!(
            "no OpenCL platform found (install pocl-opencl-icd, or a GPU driver's OpenCL ICD)"
        );
        return Ok(());
    }
    for (i, (_, _, d)) in pss_cl::devices().into_iter().enumerate() {
        println!(
            "[{i}] {} | {} | {} | {} compute units | {} MiB global, {} MiB max allocation",
            d.platform,
            d.name,
            d.version,
            d.compute_units,
            d.global_mem >> 20,
            d.max_alloc >> 20
        );
    }
    Ok(())
}

#[derive(Args)]
pub struct InfoArgs {
    /// Volume file (.nrrd, .nhdr, .nii, .nii.gz, raw).
    input: PathBuf,
    #[command(flatten)]
    raw: RawArgs,
}

pub fn info(a: InfoArgs) -> Result<()> {
    let v = read(&a.input, &a.raw)?;
    let (lo, hi) = v.value_range().unwrap_or((f32::NAN, f32::NAN));
    println!("file:    {}", a.input.display());
    println!(
        "dims:    {} x {} x {} ({} voxels)",
        v.dims[0],
        v.dims[1],
        v.dims[2],
        v.len()
    );
    println!(
        "spacing: {} {} {}",
        v.spacing[0], v.spacing[1], v.spacing[2]
    );
    println!("origin:  {} {} {}", v.origin[0], v.origin[1], v.origin[2]);
    println!("type:    {}", v.dtype.short());
    println!("range:   [{lo}, {hi}]");
    let missing = v.missing_count();
    if missing > 0 {
        println!("missing: {missing} NaN/Inf voxels");
    }
    Ok(())
}

#[derive(Args)]
pub struct SynthArgs {
    /// sphere | torus | bucky | marschner-lobb
    shape: String,
    /// Output volume: .nrrd (gzip), .nhdr (+ .raw), .nii or .nii.gz.
    #[arg(short, long)]
    output: PathBuf,
    /// Voxels per axis.
    #[arg(long, default_value_t = 64)]
    size: usize,
    /// Gaussian noise, standard deviation as a fraction of the value range (0.08 = 8%).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Voxel spacing.
    #[arg(long, value_parser = parse3::<f64>, default_value = "1,1,1", value_name = "SX,SY,SZ")]
    spacing: [f64; 3],
    /// Stored type (u8 by default; f32 keeps the noise unquantised).
    #[arg(long, value_parser = parse_dtype, default_value = "u8")]
    dtype: DType,
}

pub fn synth(a: SynthArgs) -> Result<()> {
    let shape = Shape::parse(&a.shape).ok_or_else(|| {
        user(format!(
            "unknown shape {:?} (sphere, torus, bucky, marschner-lobb)",
            a.shape
        ))
    })?;
    if !(4..=2048).contains(&a.size) {
        return Err(user(format!("--size {} must lie in [4, 2048]", a.size)));
    }
    if !(a.noise >= 0.0 && a.noise.is_finite()) {
        return Err(user("--noise must be a non-negative fraction of the range"));
    }
    let spec = Spec {
        shape,
        dims: [a.size; 3],
        spacing: a.spacing,
        noise: a.noise,
        seed: a.seed,
        dtype: a.dtype,
    };
    let vol = spec.sample();
    write_volume(&a.output, &vol, a.dtype)?;
    eprintln!(
        "wrote {} ({}^3 {} {:?}, iso-value {})",
        a.output.display(),
        a.size,
        a.dtype.short(),
        shape,
        shape.iso()
    );
    Ok(())
}

fn write_volume(path: &Path, vol: &Volume, dtype: DType) -> Result<()> {
    let name = path.to_string_lossy().to_lowercase();
    if name.ends_with(".nii") || name.ends_with(".nii.gz") {
        pss_io::nifti::write(path, vol, dtype, false)?;
    } else if name.ends_with(".nhdr") {
        let data = path.with_extension("raw");
        pss_io::nrrd::write(
            path,
            vol,
            dtype,
            pss_io::nrrd::Encoding::Raw,
            false,
            Some(&data),
        )?;
    } else if name.ends_with(".nrrd") {
        pss_io::nrrd::write(path, vol, dtype, pss_io::nrrd::Encoding::Gzip, false, None)?;
    } else {
        return Err(user(format!(
            "{}: output must end in .nrrd, .nhdr, .nii or .nii.gz",
            path.display()
        )));
    }
    Ok(())
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum BackendArg {
    Auto,
    Opencl,
    Cpu,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum StageArg {
    Predictor,
    Corrector,
}

/// Where the kernels run.
#[derive(Args, Clone, Debug)]
pub struct BackendArgs {
    /// auto: OpenCL when a platform exists, else the CPU reference.
    #[arg(long, value_enum, default_value = "auto")]
    pub backend: BackendArg,
    /// Use the first OpenCL device whose "platform / name" contains this.
    #[arg(long)]
    pub device: Option<String>,
}

impl BackendArgs {
    pub fn open(&self) -> Result<Backend> {
        let choice = match self.backend {
            BackendArg::Auto => BackendChoice::Auto,
            BackendArg::Opencl => BackendChoice::OpenCl,
            BackendArg::Cpu => BackendChoice::Cpu,
        };
        let (b, notice) = Backend::open(choice, self.device.as_deref()).map_err(|e| match e {
            pss::ClError::NoDevice(_) | pss::ClError::NoPlatform => user(e.to_string()),
            e => anyhow::Error::new(e),
        })?;
        if let Some(n) = notice {
            eprintln!("pss: {n}");
        }
        Ok(b)
    }
}

/// The PSS parameters (ALGORITHM.md section 7).
#[derive(Args, Clone, Debug)]
pub struct PssArgs {
    /// Extract the iso-surface f = V.
    #[arg(
        long,
        value_name = "V",
        allow_hyphen_values = true,
        conflicts_with = "gradient"
    )]
    pub iso: Option<f64>,
    /// Extract the surfaces of high gradient magnitude instead.
    #[arg(long)]
    pub gradient: bool,
    /// Gradient mode: candidates have q2 = (|grad f| / max)^2 above this.
    #[arg(long, default_value_t = 0.5, requires = "gradient")]
    pub threshold: f64,
    /// predictor: stop after the WLS predictor; corrector: predictor then MLS corrector.
    #[arg(long, value_enum, default_value = "corrector")]
    pub stage: StageArg,
    /// Smoothing length h in voxels [default: 2].
    #[arg(long)]
    pub h: Option<f64>,
    /// Neighbourhood radius rho in voxels [default: 2h].
    #[arg(long)]
    pub radius: Option<f64>,
    /// Iso weight width k in value units [default: 15% of the signal range, the 0.1-99.9 percentiles of the 3x3x3-smoothed volume].
    #[arg(long)]
    pub k: Option<f64>,
    /// Candidate band |V - f| < tau in value units [default: k].
    #[arg(long)]
    pub tau: Option<f64>,
    /// Corrector weight mix a1 (a2 = 1 - a1).
    #[arg(long, default_value_t = 0.5)]
    pub a1: f64,
    /// Predictor iterations.
    #[arg(long, default_value_t = 4)]
    pub iters: u32,
    /// Corrector iterations.
    #[arg(long, default_value_t = 3)]
    pub corr_iters: u32,
    /// --h and --radius are in world units instead of voxels.
    #[arg(long)]
    pub world: bool,
    /// Device memory for the volume's weights (bytes; K, M, G suffixes); larger
    /// volumes are processed in bricks [default: half the device memory].
    #[arg(long, value_parser = parse_bytes, value_name = "BYTES")]
    pub max_memory: Option<u64>,
}

fn parse_bytes(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let (num, mul) = match t.char_indices().last() {
        Some((i, 'K' | 'k')) => (&t[..i], 1u64 << 10),
        Some((i, 'M' | 'm')) => (&t[..i], 1 << 20),
        Some((i, 'G' | 'g')) => (&t[..i], 1 << 30),
        _ => (t, 1),
    };
    num.parse::<u64>()
        .ok()
        .and_then(|n| n.checked_mul(mul))
        .ok_or_else(|| format!("expected bytes like 512M, got {s:?}"))
}

impl PssArgs {
    pub fn options(&self) -> Result<ExtractOptions> {
        let surface = match (self.iso, self.gradient) {
            (Some(v), false) => SurfaceOpt::Iso(v),
            (None, true) => SurfaceOpt::Gradient(Some(self.threshold)),
            _ => return Err(user("give --iso V or --gradient")),
        };
        Ok(ExtractOptions {
            surface,
            stage: match self.stage {
                StageArg::Predictor => Stage::Predictor,
                StageArg::Corrector => Stage::Corrector,
            },
            h: self.h,
            radius: self.radius,
            k: self.k,
            tau: self.tau,
            a1: self.a1,
            pred_iters: self.iters,
            corr_iters: self.corr_iters,
            world_units: self.world,
            max_memory: self.max_memory,
        })
    }
}

#[derive(Args)]
pub struct ExtractArgs {
    /// Volume file (.nrrd, .nhdr, .nii, .nii.gz, raw).
    input: PathBuf,
    /// Output points: .ply (splat PLY), .glb or .gltf (+ .bin); repeat for several.
    #[arg(short, long, required = true)]
    output: Vec<PathBuf>,
    #[command(flatten)]
    pss: PssArgs,
    #[command(flatten)]
    backend: BackendArgs,
    /// Write statistics (counts, seconds per stage, device) as JSON.
    #[arg(long, value_name = "FILE.json")]
    stats: Option<PathBuf>,
    /// Also write a shaded front view of the points as PNG.
    #[arg(long, value_name = "FILE.png")]
    preview: Option<PathBuf>,
    #[command(flatten)]
    out: OutputArgs,
    #[command(flatten)]
    raw: RawArgs,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum PlyFormatArg {
    /// x y z nx ny nz radius red green blue quality (MeshLab, CloudCompare)
    Surfel,
    /// 3D Gaussian Splatting layout, for splat viewers
    #[value(name = "3dgs")]
    Gaussian,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SplatsArg {
    /// glTF POINTS with POSITION, NORMAL, COLOR_0, _RADIUS
    Points,
    /// each point a hexagonal disc of its radius (triangles)
    Discs,
    /// one disc mesh instanced per point (EXT_mesh_gpu_instancing)
    Instanced,
}

/// How points are written (beyond the file extension).
#[derive(Args, Clone, Debug)]
pub struct OutputArgs {
    /// PLY layout.
    #[arg(long, value_enum, default_value = "surfel")]
    format: PlyFormatArg,
    /// glTF geometry.
    #[arg(long, value_enum, default_value = "points")]
    splats: SplatsArg,
    /// ascii PLY instead of binary little-endian.
    #[arg(long)]
    ascii: bool,
}

impl OutputArgs {
    pub fn format(&self) -> pss_io::sink::OutputFormat {
        pss_io::sink::OutputFormat {
            ply: match self.format {
                PlyFormatArg::Surfel => pss_io::ply::PlyKind::Surfel,
                PlyFormatArg::Gaussian => pss_io::ply::PlyKind::Gaussian,
            },
            ascii: self.ascii,
            gltf: match self.splats {
                SplatsArg::Points => pss_io::gltf::GltfKind::Points,
                SplatsArg::Discs => pss_io::gltf::GltfKind::Discs,
                SplatsArg::Instanced => pss_io::gltf::GltfKind::Instanced,
            },
        }
    }
}

fn check_output(path: &Path) -> Result<()> {
    let name = path.to_string_lossy().to_lowercase();
    if !(name.ends_with(".ply") || name.ends_with(".glb") || name.ends_with(".gltf")) {
        return Err(user(format!(
            "{}: output must end in .ply, .glb or .gltf",
            path.display()
        )));
    }
    Ok(())
}

/// Writes points by extension (and the output flags).
pub fn write_points(path: &Path, pts: &pss_core::PointSet, out: &OutputArgs) -> Result<()> {
    if let Some(r) = pss_io::text::write(path, pts) {
        return Ok(r?);
    }
    let mut sink = pss_io::sink::open(path, out.format())?;
    sink.push(pts)?;
    sink.finish()?;
    Ok(())
}

/// Pipeline errors that say whether the input or options caused them.
trait Blame: std::error::Error + Send + Sync + 'static {
    fn is_user_error(&self) -> bool;
}

impl Blame for pss::ExtractError {
    fn is_user_error(&self) -> bool {
        pss::ExtractError::is_user_error(self)
    }
}

impl Blame for pss::project::ProjectError {
    fn is_user_error(&self) -> bool {
        pss::project::ProjectError::is_user_error(self)
    }
}

/// Maps a pipeline error on `input`: the user's (exit 2, one line naming the
/// file) or ours (with `doing` as context).
fn blame<'a, E: Blame>(
    input: &'a Path,
    doing: &'static str,
) -> impl FnOnce(E) -> anyhow::Error + 'a {
    move |e| {
        if e.is_user_error() {
            user(format!("{}: {e}", input.display()))
        } else {
            anyhow::Error::new(e).context(format!("{doing} {}", input.display()))
        }
    }
}

/// Reads a point cloud, telling how many NaN points were dropped.
fn read_cloud(path: &Path) -> Result<pss_core::Cloud> {
    let cloud = pss_io::cloud::read(path)?;
    if cloud.dropped_nan > 0 {
        eprintln!(
            "pss: {}: {} points with NaN or Inf (non-finite) coordinates dropped",
            path.display(),
            cloud.dropped_nan
        );
    }
    Ok(cloud)
}

/// Writes `--stats` JSON atomically, when asked for.
pub fn write_stats<T: serde::Serialize>(path: Option<&Path>, stats: &T) -> Result<()> {
    if let Some(s) = path {
        let text = serde_json::to_string_pretty(stats)?;
        pss_io::atomic::write_atomic(s, |w| std::io::Write::write_all(w, text.as_bytes()))
            .context("writing stats")?;
    }
    Ok(())
}

/// `a and b and c`, for the closing line of a command.
fn names(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|o| o.display().to_string())
        .collect::<Vec<_>>()
        .join(" and ")
}

/// The pipelines' progress callback, drawing on `pb`.
fn report_to(pb: &ProgressBar) -> impl Fn(&str, usize, usize) + '_ {
    move |stage: &str, done: usize, total: usize| {
        pb.set_message(stage.to_string());
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    }
}

fn progress_bar() -> ProgressBar {
    let pb = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
    pb.set_style(
        ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} ({eta})")
            .unwrap()
            .progress_chars("=> "),
    );
    pb
}

pub fn extract(a: ExtractArgs) -> Result<()> {
    for o in &a.output {
        check_output(o)?;
    }
    if let Some(p) = &a.preview {
        if !p.to_string_lossy().to_lowercase().ends_with(".png") {
            return Err(user(format!("{}: --preview must end in .png", p.display())));
        }
    }
    let opts = a.pss.options()?;
    let backend = a.backend.open()?;
    let t = Instant::now();
    let vol = read(&a.input, &a.raw)?;
    let read_s = t.elapsed().as_secs_f64();
    let missing = vol.missing_count();
    if missing > 0 {
        eprintln!(
            "pss: {}: {missing} NaN/Inf voxels treated as missing",
            a.input.display()
        );
    }
    let pb = progress_bar();
    let progress = report_to(&pb);
    // every output streams brick by brick; nothing appears unless all succeed
    let mut sinks = a
        .output
        .iter()
        .map(|o| pss_io::sink::open(o, a.out.format()))
        .collect::<Result<Vec<_>, _>>()?;
    let o = vol.origin;
    let far = [0, 1, 2].map(|ax| (o[ax] + (vol.dims[ax] - 1) as f64 * vol.spacing[ax]) as f32);
    let mut canvas = a
        .preview
        .as_ref()
        .map(|_| pss_io::preview::Canvas::new(768, o.map(|x| x as f32), far));
    let mut write_s = 0.0;
    let result = pss::extract::extract_each(&vol, &opts, &backend, &progress, &mut |pts| {
        let t = Instant::now();
        for s in &mut sinks {
            s.push(&pts)?;
        }
        if let Some(c) = &mut canvas {
            c.draw(&pts);
        }
        write_s += t.elapsed().as_secs_f64();
        Ok(())
    });
    let mut stats = result.map_err(blame(&a.input, "extracting"))?;
    pb.finish_and_clear();
    stats.input = a.input.display().to_string();
    stats.seconds.read = read_s;
    let t = Instant::now();
    for s in sinks {
        s.finish()?;
    }
    if let (Some(p), Some(c)) = (&a.preview, &canvas) {
        c.save(p)?;
    }
    stats.seconds.write = write_s + t.elapsed().as_secs_f64();
    write_stats(a.stats.as_deref(), &stats)?;
    eprintln!(
        "wrote {} points to {} ({} candidates, {} dropped, {} on {}, {:.2} s)",
        stats.output_points,
        names(&a.output),
        stats.candidates,
        stats.dropped,
        stats.backend,
        stats.device,
        stats.seconds.read
            + stats.seconds.weights
            + stats.seconds.predictor
            + stats.seconds.corrector
            + stats.seconds.write
    );
    Ok(())
}

#[derive(Args)]
pub struct ProjectArgs {
    /// Point cloud: .ply (ascii or binary; a mesh's vertices), .off, .obj, .xyz; optionally .gz.
    input: PathBuf,
    /// Output points: .ply, .glb or .gltf; repeat for several.
    #[arg(short, long, required = true)]
    output: Vec<PathBuf>,
    /// Smoothing length h in world units [default: 2.5x the mean sample spacing].
    #[arg(long)]
    h: Option<f64>,
    /// Range query radius rho in world units [default: 2h].
    #[arg(long)]
    radius: Option<f64>,
    /// Projection iterations.
    #[arg(long, default_value_t = 2)]
    iterations: u32,
    #[command(flatten)]
    backend: BackendArgs,
    /// Write statistics as JSON.
    #[arg(long, value_name = "FILE.json")]
    stats: Option<PathBuf>,
    /// Also write a shaded front view of the points as PNG.
    #[arg(long, value_name = "FILE.png")]
    preview: Option<PathBuf>,
    #[command(flatten)]
    out: OutputArgs,
}

pub fn project(a: ProjectArgs) -> Result<()> {
    for o in &a.output {
        check_output(o)?;
    }
    let backend = a.backend.open()?;
    let t = Instant::now();
    let cloud = read_cloud(&a.input)?;
    let read_s = t.elapsed().as_secs_f64();
    let opts = pss::project::ProjectOptions {
        h: a.h,
        radius: a.radius,
        iterations: a.iterations,
    };
    let pb = progress_bar();
    let progress = report_to(&pb);
    let result = pss::project::project(&cloud, &opts, &backend, &progress)
        .map_err(blame(&a.input, "projecting"))?;
    pb.finish_and_clear();
    let mut stats = result.stats;
    stats.input = a.input.display().to_string();
    stats.seconds.read = read_s;
    let t = Instant::now();
    for o in &a.output {
        write_points(o, &result.points, &a.out)?;
    }
    stats.seconds.write = t.elapsed().as_secs_f64();
    if let Some(p) = &a.preview {
        pss_io::preview::write_png(p, &result.points, 768)?;
    }
    write_stats(a.stats.as_deref(), &stats)?;
    eprintln!(
        "wrote {} projected points to {} ({} dropped, h {:.4}, {} on {}, {:.2} s)",
        stats.output_points,
        names(&a.output),
        stats.dropped,
        stats.h,
        stats.backend,
        stats.device,
        stats.seconds.read + stats.seconds.grid + stats.seconds.project + stats.seconds.write
    );
    Ok(())
}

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
    /// Point cloud (.ply, .off, .obj, .xyz, optionally .gz).
    input: PathBuf,
    /// Output image (.png).
    #[arg(short, long)]
    output: PathBuf,
    #[arg(long, value_parser = parse_size, default_value = "512x512", value_name = "WxH")]
    size: [u32; 2],
    #[arg(long, value_parser = parse3::<f32>, allow_hyphen_values = true, value_name = "X,Y,Z")]
    eye: Option<[f32; 3]>,
    #[arg(long, value_parser = parse3::<f32>, allow_hyphen_values = true, value_name = "X,Y,Z")]
    target: Option<[f32; 3]>,
    #[arg(long, value_parser = parse3::<f32>, allow_hyphen_values = true, value_name = "X,Y,Z")]
    up: Option<[f32; 3]>,
    /// Vertical field of view in degrees.
    #[arg(long, default_value_t = 40.0)]
    fov: f32,
    /// Iterations of the ray-PSS intersection (section 6).
    #[arg(long, default_value_t = 2)]
    iterations: u32,
    /// One reflection bounce.
    #[arg(long)]
    reflect: bool,
    /// Shadow rays toward the light.
    #[arg(long)]
    shadows: bool,
    /// Point light position [default: above and left of the camera].
    #[arg(long, value_parser = parse3::<f32>, allow_hyphen_values = true, value_name = "X,Y,Z")]
    light: Option<[f32; 3]>,
    /// Write the primary hits as PLY: x y z nx ny nz px py.
    #[arg(long, value_name = "HITS.ply")]
    hits: Option<PathBuf>,
    /// Smoothing length h: clouds in world units [default: 2.5x the mean
    /// sample spacing]; volumes in voxels [default: 2].
    #[arg(long)]
    h: Option<f64>,
    /// Range query radius rho (units as --h) [default: 2h].
    #[arg(long)]
    radius: Option<f64>,
    /// Volumes: ray cast the PSS of the iso-surface f = V.
    #[arg(long, value_name = "V", allow_hyphen_values = true)]
    iso: Option<f64>,
    /// Volumes: iso weight width k in value units [default: 15% of the range].
    #[arg(long)]
    k: Option<f64>,
    /// Volumes: candidate band |V - f| < tau [default: k].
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

pub fn render(a: RenderArgs) -> Result<()> {
    if !a.output.to_string_lossy().to_lowercase().ends_with(".png") {
        return Err(user(format!(
            "{}: output must end in .png",
            a.output.display()
        )));
    }
    let lower = a.input.to_string_lossy().to_lowercase();
    let is_volume = a.raw.dims.is_some()
        || [".nrrd", ".nhdr", ".nii", ".nii.gz", ".raw"]
            .iter()
            .any(|e| lower.ends_with(e));
    if !(a.fov > 0.0 && a.fov < 180.0) {
        return Err(user(format!("--fov {} must lie in (0, 180)", a.fov)));
    }
    if is_volume {
        return render_volume(a);
    }
    if a.iso.is_some() {
        return Err(user(format!(
            "{}: --iso is for volumes; this is read as a point cloud",
            a.input.display()
        )));
    }
    let backend = a.backend.open()?;
    let cloud = read_cloud(&a.input)?;
    let opts = pss::render::RenderOptions {
        h: a.h,
        radius: a.radius,
        iterations: a.iterations,
    };
    let mut prep =
        pss::render::prepare(&cloud, &opts, &backend).map_err(blame(&a.input, "rendering"))?;
    let mut view = pss::render::frame_box(&cloud.pos, a.size[0], a.size[1], a.fov);
    apply_camera(&a, &mut view);
    let pb = progress_bar();
    let progress = report_to(&pb);
    let frame = prep
        .render(&view, &progress)
        .map_err(blame(&a.input, "rendering"))?;
    pb.finish_and_clear();
    let mut stats = prep.stats.clone();
    stats.input = a.input.display().to_string();
    finish_render(&a, &frame, &stats)
}

fn apply_camera(a: &RenderArgs, view: &mut pss::render::View) {
    if let Some(e) = a.eye {
        view.eye = e;
    }
    if let Some(t) = a.target {
        view.target = t;
    }
    if let Some(u) = a.up {
        view.up = u;
    }
    if let Some(l) = a.light {
        view.light = l;
    }
    view.reflect = a.reflect;
    view.shadows = a.shadows;
}

fn render_volume(a: RenderArgs) -> Result<()> {
    let iso = a.iso.ok_or_else(|| {
        user(format!(
            "{}: ray casting a volume needs --iso V",
            a.input.display()
        ))
    })?;
    if a.reflect || a.shadows {
        return Err(user("--reflect and --shadows apply to point clouds; volumes are ray cast with the predictor and Phong shading"));
    }
    let backend = a.backend.open()?;
    let vol = read(&a.input, &a.raw)?;
    let mut opts = ExtractOptions::iso(iso);
    opts.h = a.h;
    opts.radius = a.radius;
    opts.k = a.k;
    opts.tau = a.tau;
    let o = vol.origin;
    let corners: Vec<[f32; 3]> = (0..8)
        .map(|c| {
            [0, 1, 2].map(|ax| {
                (o[ax]
                    + if c >> ax & 1 == 1 {
                        (vol.dims[ax] - 1) as f64 * vol.spacing[ax]
                    } else {
                        0.0
                    }) as f32
            })
        })
        .collect();
    let mut view = pss::render::frame_box(&corners, a.size[0], a.size[1], a.fov);
    apply_camera(&a, &mut view);
    let pb = progress_bar();
    let progress = report_to(&pb);
    let (frame, mut stats) = pss::render::raycast_volume(&vol, &opts, &view, &backend, &progress)
        .map_err(blame(&a.input, "ray casting"))?;
    pb.finish_and_clear();
    stats.input = a.input.display().to_string();
    finish_render(&a, &frame, &stats)
}

fn finish_render(
    a: &RenderArgs,
    frame: &pss::render::Frame,
    stats: &pss::render::RenderStats,
) -> Result<()> {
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
        pss_io::ply::write_hits(h, &hits)?;
    }
    write_stats(a.stats.as_deref(), &stats)?;
    eprintln!(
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

#[derive(Args)]
pub struct ConvertArgs {
    /// Points: .ply (any layout, its radius and colours kept), .off, .obj, .xyz, optionally .gz.
    input: PathBuf,
    /// .ply (surfel or --format 3dgs), .glb / .gltf (--splats points|discs), .xyz, .obj, .off; repeat for several.
    #[arg(short, long, required = true)]
    output: Vec<PathBuf>,
    #[command(flatten)]
    out: OutputArgs,
    #[command(flatten)]
    backend: BackendArgs,
}

fn check_convert_output(path: &Path) -> Result<()> {
    let name = path.to_string_lossy().to_lowercase();
    if [".ply", ".glb", ".gltf", ".xyz", ".obj", ".off"]
        .iter()
        .any(|e| name.ends_with(e))
    {
        Ok(())
    } else {
        Err(user(format!(
            "{}: output must end in .ply, .glb, .gltf, .xyz, .obj or .off",
            path.display()
        )))
    }
}

/// Converts between point formats. Normals the input lacks are estimated by
/// one local fit per point (positions unchanged); radii it lacks are the mean
/// sample spacing; colours it lacks are a light grey.
pub fn convert(a: ConvertArgs) -> Result<()> {
    for o in &a.output {
        check_convert_output(o)?;
    }
    let cloud = read_cloud(&a.input)?;
    let needs_normals = cloud
        .nrm
        .as_ref()
        .is_none_or(|v| v.iter().any(|n| n.iter().all(|&x| x == 0.0)));
    let needs_radius = cloud
        .radius
        .as_ref()
        .is_none_or(|v| v.iter().any(|&r| r <= 0.0));
    let estimated = if needs_normals {
        let backend = a.backend.open()?;
        Some(
            pss::project::estimate_normals(&cloud, &backend)
                .map_err(blame(&a.input, "converting"))?,
        )
    } else {
        None
    };
    let spacing = if needs_radius {
        pss::project::mean_spacing(&cloud.pos).unwrap_or(0.0) as f32
    } else {
        0.0
    };
    let n = cloud.len();
    let mut pts = pss_core::PointSet::default();
    for i in 0..n {
        pts.pos.push(cloud.pos[i]);
        let given = cloud
            .nrm
            .as_ref()
            .map(|v| v[i])
            .filter(|m| m.iter().any(|&x| x != 0.0));
        pts.nrm.push(
            given
                .or_else(|| estimated.as_ref().map(|e| e[i]))
                .unwrap_or([0.0, 0.0, 1.0]),
        );
        pts.radius.push(
            cloud
                .radius
                .as_ref()
                .map(|r| r[i])
                .filter(|&r| r > 0.0)
                .unwrap_or(spacing),
        );
        pts.quality.push(0.0);
        pts.color.push(
            cloud
                .color
                .as_ref()
                .map_or(pss_core::DEFAULT_COLOR, |c| c[i]),
        );
    }
    for o in &a.output {
        write_points(o, &pts, &a.out)?;
    }
    eprintln!(
        "wrote {n} points to {}{}",
        names(&a.output),
        if needs_normals {
            " (normals estimated)"
        } else {
            ""
        }
    );
    Ok(())
}

#[derive(Args)]
pub struct MeshArgs {
    /// A volume (extracted first, with the extraction's flags) or a point
    /// cloud (projected onto its PSS first).
    input: PathBuf,
    /// Output mesh: .glb, .gltf, .ply or .obj; repeat for several.
    #[arg(short, long, required = true)]
    output: Vec<PathBuf>,
    /// The classic marching-cubes mesh of a volume instead of the PSS mesh.
    #[arg(long)]
    marching_cubes: bool,
    #[command(flatten)]
    pss: PssArgs,
    #[command(flatten)]
    backend: BackendArgs,
    #[command(flatten)]
    raw: RawArgs,
}

fn is_volume_name(p: &Path, raw: &RawArgs) -> bool {
    let lower = p.to_string_lossy().to_lowercase();
    raw.dims.is_some()
        || [".nrrd", ".nhdr", ".nii", ".nii.gz", ".raw"]
            .iter()
            .any(|e| lower.ends_with(e))
}

pub fn mesh(a: MeshArgs) -> Result<()> {
    for o in &a.output {
        let name = o.to_string_lossy().to_lowercase();
        if ![".glb", ".gltf", ".ply", ".obj"]
            .iter()
            .any(|e| name.ends_with(e))
        {
            return Err(user(format!(
                "{}: mesh output must end in .glb, .gltf, .ply or .obj",
                o.display()
            )));
        }
    }
    let volume = is_volume_name(&a.input, &a.raw);
    let t = Instant::now();
    let m = if a.marching_cubes {
        if !volume {
            return Err(user(format!(
                "{}: --marching-cubes needs a volume",
                a.input.display()
            )));
        }
        let iso = a
            .pss
            .iso
            .ok_or_else(|| user("--marching-cubes needs --iso V"))?;
        let vol = read(&a.input, &a.raw)?;
        let (lo, hi) = vol.value_range().ok_or_else(|| {
            user(format!(
                "{}: the volume has no finite samples",
                a.input.display()
            ))
        })?;
        if !(iso > lo as f64 && iso < hi as f64) {
            return Err(user(format!(
                "{}: iso-value {iso} is outside the data range [{lo}, {hi}]",
                a.input.display()
            )));
        }
        pss_core::mesh::marching_cubes(&vol, iso as f32)
    } else {
        let backend = a.backend.open()?;
        let pts = if volume {
            let vol = read(&a.input, &a.raw)?;
            let opts = a.pss.options()?;
            pss::extract(&vol, &opts, &backend, &|_, _, _| {})
                .map_err(blame(&a.input, "meshing"))?
                .points
        } else {
            let cloud = read_cloud(&a.input)?;
            let opts = pss::project::ProjectOptions {
                h: a.pss.h,
                radius: a.pss.radius,
                iterations: 2,
            };
            pss::project::project(&cloud, &opts, &backend, &|_, _, _| {})
                .map_err(blame(&a.input, "meshing"))?
                .points
        };
        pss::meshing::mesh_points(&pts).ok_or_else(|| {
            user(format!(
                "{}: the points have no spacing to mesh with",
                a.input.display()
            ))
        })?
    };
    let mesh_s = t.elapsed().as_secs_f64();
    let r = m.edge_report();
    for o in &a.output {
        pss_io::meshio::write_mesh(o, &m)?;
    }
    eprintln!(
        "wrote {} vertices, {} triangles to {} ({:.2} s; {} boundary and {} non-manifold edges of {}, {} with flipped orientation)",
        m.pos.len(),
        m.tri.len(),
        a.output.iter().map(|o| o.display().to_string()).collect::<Vec<_>>().join(" and "),
        mesh_s,
        r.boundary,
        r.non_manifold,
        r.edges,
        r.inconsistent
    );
    Ok(())
}
