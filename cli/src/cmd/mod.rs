//! The commands, one file each; the flags and helpers they share are here.

mod applies;
mod convert;
mod extract;
mod info;
mod mesh;
mod project;
mod render;
mod synth;

pub use convert::{convert, ConvertArgs};
pub use extract::{extract, ExtractArgs};
pub use info::{info, InfoArgs};
pub use mesh::{mesh, MeshArgs};
pub use project::{project, ProjectArgs};
pub use render::{render, RenderArgs};
pub use synth::{synth, SynthArgs};

pub use applies::Given;
use applies::{Rule, Table};

use crate::outputs::{self, Plan};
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

/// The most iterations any stage takes: more never converge further, and a
/// huge count would run for ever.
pub const MAX_ITERATIONS: u32 = 64;

fn iterations(s: &str) -> Result<u32, String> {
    match s.trim().parse::<u32>() {
        Ok(n) if (1..=MAX_ITERATIONS).contains(&n) => Ok(n),
        _ => Err(format!(
            "expected 1 to {MAX_ITERATIONS} iterations, got {s:?}"
        )),
    }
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
    /// Voxel spacing (world units): a raw volume's, or replacing the file's
    /// (TIFF stacks without one, a wrong header).
    #[arg(long, value_parser = parse3::<f64>, value_name = "SX,SY,SZ", allow_hyphen_values = true)]
    spacing: Option<[f64; 3]>,
    /// Volume origin (world units): a raw volume's, or replacing the file's.
    #[arg(long, value_parser = parse3::<f64>, value_name = "X,Y,Z", allow_hyphen_values = true)]
    origin: Option<[f64; 3]>,
    /// DICOM: the series to read (its SeriesInstanceUID) from a folder that
    /// holds several (the error without it lists them).
    #[arg(long, value_name = "UID")]
    series: Option<String>,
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
    Ok(read_packed(path, raw)?.decode())
}

/// The volume as stored (its samples undecoded).
fn read_packed(path: &Path, raw: &RawArgs) -> Result<pss_core::PackedVolume> {
    Ok(pss_io::read_volume_series(
        path,
        &raw.options(),
        raw.series.as_deref(),
    )?)
}

/// Bytes per voxel that extraction allocates beyond the volume: the weights,
/// their device copy and the values' (PoCL's device memory is host memory),
/// and the gradient pass; plus what the OpenCL runtime and the threads take
/// while it runs.
const BYTES_PER_VOXEL: u128 = 16;
const RUNTIME_HEADROOM: u128 = 256 << 20;

/// Reads a volume to extract from, and checks that the extraction's memory
/// fits before any of it is allocated.
fn read_for_extraction(path: &Path, raw: &RawArgs) -> Result<Volume> {
    let vol = read(path, raw)?;
    pss_io::check_memory(
        &format!("extracting from {} voxels", vol.len()),
        vol.len() as u128 * BYTES_PER_VOXEL + RUNTIME_HEADROOM,
    )
    .map_err(|e| user(format!("{}: {e}", path.display())))?;
    Ok(vol)
}

/// A volume to extract from: decoded whole, or (under `--max-memory`) kept
/// as stored and decoded slab by slab.
pub enum Input {
    Whole(Volume),
    Packed(pss_core::PackedVolume),
}

impl Input {
    pub fn source(&self) -> &dyn pss_core::VolumeSource {
        match self {
            Input::Whole(v) => v,
            Input::Packed(p) => p,
        }
    }
}

/// [`read_for_extraction`]; under a memory limit the samples stay as stored
/// and the limit passed on is what remains of `total` after them and the
/// runtime's own memory (an error when nothing remains).
fn read_within(path: &Path, raw: &RawArgs, total: Option<u64>) -> Result<(Input, Option<u64>)> {
    let Some(total) = total else {
        return Ok((Input::Whole(read_for_extraction(path, raw)?), None));
    };
    let vol = read_packed(path, raw)?;
    let held = vol.bytes.len() as u64 + RUNTIME_HEADROOM as u64;
    if total <= held {
        return Err(user(format!(
            "{}: --max-memory {total} does not hold the volume's {} bytes of samples and the runtime's {} MiB; give more than {held}, and room for the extraction's weight slabs, candidates and bricks on top (a later message names what they take)",
            path.display(),
            vol.bytes.len(),
            RUNTIME_HEADROOM >> 20,
        )));
    }
    Ok((Input::Packed(vol), Some(total - held)))
}

pub fn devices() -> Result<()> {
    use std::fmt::Write as _;
    let mut text = String::new();
    let n = pss_cl::probe();
    if n == 0 {
        let _ = writeln!(
            text,
            "{}",
            if pss_cl::ENABLED {
                "no OpenCL platform found (install pocl-opencl-icd, or a GPU driver's OpenCL ICD)"
            } else {
                "this pss was built without OpenCL (cargo's `opencl` feature): the commands run on the CPU reference"
            }
        );
        return crate::print_checked(&text);
    }
    for (i, d) in pss_cl::devices().into_iter().enumerate() {
        let _ = writeln!(
            text,
            "[{i}] {} | {} | {} | {} compute units | {} MiB global, {} MiB max allocation",
            d.platform,
            d.name,
            d.version,
            d.compute_units,
            d.global_mem >> 20,
            d.max_alloc >> 20
        );
    }
    crate::print_checked(&text)
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum BackendArg {
    Auto,
    Opencl,
    Cpu,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum BandArg {
    Distance,
    Value,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum StageArg {
    Predictor,
    Corrector,
    Refine,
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
    /// [`BackendArgs::open`] on a thread of its own while `read` runs (the
    /// OpenCL start, 0.15 s on PoCL, overlaps reading the input); the
    /// backend's error comes first, as when it was opened first.
    pub fn open_while<T>(&self, read: impl FnOnce() -> Result<T>) -> Result<(Backend, T)> {
        let (backend, read) = std::thread::scope(|sc| {
            let backend = sc.spawn(|| self.open());
            let read = read();
            let backend = backend
                .join()
                .unwrap_or_else(|e| std::panic::resume_unwind(e));
            (backend, read)
        });
        Ok((backend?, read?))
    }

    pub fn open(&self) -> Result<Backend> {
        if matches!(self.backend, BackendArg::Cpu) && self.device.is_some() {
            return Err(user(
                "--device chooses an OpenCL device; it does not apply to --backend cpu",
            ));
        }
        let choice = match self.backend {
            BackendArg::Auto => BackendChoice::Auto,
            BackendArg::Opencl => BackendChoice::OpenCl,
            BackendArg::Cpu => BackendChoice::Cpu,
        };
        let (b, notice) = Backend::open(choice, self.device.as_deref()).map_err(|e| match e {
            pss::ClError::NoDevice(_) | pss::ClError::NoPlatform | pss::ClError::Disabled => {
                user(e.to_string())
            }
            e => anyhow::Error::new(e),
        })?;
        if let Some(n) = notice {
            crate::note!("pss: {n}");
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
    /// predictor: stop after the WLS predictor; corrector: predictor then MLS corrector
    /// (the paper); refine: then a cubic fit to the values around each point
    /// [default: refine for --iso, corrector for --gradient].
    #[arg(long, value_enum)]
    pub stage: Option<StageArg>,
    /// Smoothing length h in voxels (world units with --world) [default: 2].
    #[arg(long)]
    pub h: Option<f64>,
    /// Neighbourhood radius rho, in the units of --h [default: 2h].
    #[arg(long)]
    pub radius: Option<f64>,
    /// distance: candidates within tau voxels of the surface, by the estimated
    /// distance (V - f) / |grad V| (for --gradient: of the ridge of |grad V|),
    /// about 2 voxels thick on any volume; value: the paper's band |V - f| < tau
    /// in value units, which is thick where values change slowly.
    #[arg(long, value_enum, default_value = "distance")]
    pub band: BandArg,
    /// Weight width k: voxels with --band distance [default: 1]; value units with
    /// --band value [default: 15% of the signal range, the 0.1-99.9 percentiles
    /// of the 3x3x3-smoothed volume].
    #[arg(long)]
    pub k: Option<f64>,
    /// Candidate band half-width tau, in the units of --k [default: 1 voxel, or k].
    /// Given, the band is exactly that: without it the distance band also takes
    /// an end of every marching-cubes edge it would leave without a candidate
    /// (thick slices, steps).
    #[arg(long)]
    pub tau: Option<f64>,
    /// Corrector weight mix a1 (a2 = 1 - a1).
    #[arg(long, default_value_t = 0.5)]
    pub a1: f64,
    /// Predictor iterations (1 to 64; more than 1 move no point measurably:
    /// the polynomial's constant term absorbs the plane's offset; the paper
    /// runs 4).
    #[arg(long, default_value_t = pss::extract::PRED_ITERS, value_parser = iterations)]
    pub iters: u32,
    /// Corrector iterations (1 to 64; more than 1 move no point measurably;
    /// the paper runs 3).
    #[arg(long, default_value_t = pss::extract::CORR_ITERS, value_parser = iterations)]
    pub corr_iters: u32,
    /// --stage refine: Gaussian width of the cubic fit to the values, in
    /// voxels (world units with --world); the fit takes the voxels within 2h
    /// [default: from the volume's noise and curvature, 1.25 voxels on clean isotropic data, up to 4 on noisy].
    #[arg(long)]
    pub refine_h: Option<f64>,
    /// --stage refine: fit-and-step iterations (1 to 64; a third moves no
    /// point measurably).
    #[arg(long, default_value_t = pss::extract::REFINE_ITERS, value_parser = iterations)]
    pub refine_iters: u32,
    /// --stage refine: then fit a blurred step (a + b tanh(d / w)) to the
    /// values where the edge is about 1.6 voxels wide or sharper, which the
    /// quadratic cannot follow; elsewhere the quadratic's point stands.
    #[arg(long, value_enum, default_value_t = OnOff::On)]
    pub edge_fit: OnOff,
    /// --stage refine: tangential Gaussian width of the step fit, in voxels
    /// (world units with --world), at most 3.5 voxels [default: from the
    /// volume's noise, 2 voxels on clean data, up to 3.5 on noisy].
    #[arg(long)]
    pub edge_h: Option<f64>,
    /// --h, --radius, --refine-h and --edge-h are in world units instead of voxels.
    #[arg(long)]
    pub world: bool,
    /// Memory the extraction may take (bytes; K, M, G, T suffixes, powers of
    /// 1024, with decimals: 512M, 1.5G): the volume is kept as stored and
    /// decoded slab by slab, the weights are swept and the kernels run in z
    /// slabs that fit [default: the kernels' buffers within half the device
    /// memory].
    #[arg(long, value_parser = pss::parse_bytes, value_name = "BYTES")]
    pub max_memory: Option<u64>,
}

impl PssArgs {
    /// The last stage: `--stage`, else refine for `--iso` and the corrector
    /// for `--gradient` (the refinement fits values around an iso-value).
    pub fn stage(&self) -> StageArg {
        self.stage.unwrap_or(if self.gradient {
            StageArg::Corrector
        } else {
            StageArg::Refine
        })
    }

    pub fn options(&self) -> Result<ExtractOptions> {
        let stage = self.stage();
        let surface = match (self.iso, self.gradient) {
            (Some(v), false) => SurfaceOpt::Iso(v),
            (None, true) => SurfaceOpt::Gradient(Some(self.threshold)),
            _ => return Err(user("give --iso V or --gradient")),
        };
        Ok(ExtractOptions {
            surface,
            stage: match stage {
                StageArg::Predictor => Stage::Predictor,
                StageArg::Corrector | StageArg::Refine => Stage::Corrector,
            },
            refine: matches!(stage, StageArg::Refine).then_some(pss::RefineOptions {
                h: self.refine_h,
                iters: self.refine_iters,
                edge: self.edge_fit == OnOff::On,
                edge_h: self.edge_h,
            }),
            h: self.h,
            radius: self.radius,
            band: match self.band {
                BandArg::Distance => pss::Band::Distance,
                BandArg::Value => pss::Band::Value,
            },
            k: self.k,
            tau: self.tau,
            a1: self.a1,
            pred_iters: self.iters,
            corr_iters: self.corr_iters,
            world_units: self.world,
            max_memory: self.max_memory,
            gradient_max: None,
        })
    }
}

/// Whether a cloud command runs with an adaptive smoothing length: asked
/// for (`--adaptive-h`), refused (`--fixed-h`), or by default unless `--h`
/// fixes one. It grows h only where the cloud is sampled 1.5x or more
/// sparsely than its median, and shrinks it only where a part is thinner
/// than the fits' balls or bends tightly (`pss::project::bend_ratios`), so
/// a smooth cloud sampled alike everywhere renders and projects as with
/// one h; a cloud whose density varies has no holes in
/// its sparse parts (the horse thinned 10x over its upper half: 41-89%
/// coverage with one h, 99.8-99.97% adaptive).
pub fn adaptive_h(adaptive: bool, fixed: bool, h: Option<f64>) -> bool {
    adaptive || (!fixed && h.is_none())
}

/// The notice of an adaptive h that grew on 1% of the samples or more (a
/// cloud whose density varies: on one sampled alike everywhere, the few
/// samples at its rims and holes are not worth a line).
pub fn adaptive_note(
    input: &std::path::Path,
    (grown, bent): (usize, usize),
    points: usize,
    max_ratio: f64,
) {
    if grown > 0 && grown * 100 >= points {
        crate::info!(
            "pss: {}: {grown} of {points} samples lie where the cloud is sampled more sparsely than elsewhere (1.5x its median spacing or more): their h grows with their spacing (up to {max_ratio:.1}x; --fixed-h keeps one h)",
            input.display()
        );
    }
    if bent > 0 && bent * 100 >= points {
        crate::info!(
            "pss: {}: {bent} of {points} samples lie on parts thinner than their ball or on tight bends: their h shrinks (down to {:.2}x; --fixed-h keeps one h)",
            input.display(),
            pss::project::BEND_STEP.powi(pss::project::BEND_STEPS)
        );
    }
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
pub enum OnOff {
    On,
    Off,
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
pub enum PlyFormatArg {
    /// x y z nx ny nz radius red green blue quality (MeshLab)
    Surfel,
    /// 3D Gaussian Splatting layout, for splat viewers
    #[value(name = "3dgs")]
    Gaussian,
    /// x y z nx ny nz red green blue scalar_radius scalar_quality: the
    /// names CloudCompare's command line (-SILENT) keeps as scalar fields
    #[value(name = "cloudcompare")]
    CloudCompare,
}

impl PlyFormatArg {
    fn kind(self) -> pss_io::ply::PlyKind {
        match self {
            PlyFormatArg::Surfel => pss_io::ply::PlyKind::Surfel,
            PlyFormatArg::Gaussian => pss_io::ply::PlyKind::Gaussian,
            PlyFormatArg::CloudCompare => pss_io::ply::PlyKind::CloudCompare,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
pub enum ColorArg {
    /// every point the default ivory (or the input's colours)
    Constant,
    /// the volume's value at the point (extract), through --colormap
    Value,
    /// the distance the projection moved the point, through --colormap
    Quality,
    /// the unit normal as RGB
    Normal,
    /// the mean curvature (a quadric fitted to the 16 nearest points), through --colormap: flat mid-map, convex above, concave below
    Curvature,
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
pub enum ColormapArg {
    Viridis,
    Magma,
    Grey,
}

impl ColormapArg {
    /// `--colormap`'s map (viridis when not given).
    pub fn colormap(arg: Option<ColormapArg>) -> pss::color::Colormap {
        use pss::color::Colormap;
        match arg.unwrap_or(ColormapArg::Viridis) {
            ColormapArg::Viridis => Colormap::Viridis,
            ColormapArg::Magma => Colormap::Magma,
            ColormapArg::Grey => Colormap::Grey,
        }
    }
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
    /// PLY layout of the .ply outputs [default: surfel]. Given once, it is
    /// every .ply output's; repeated (or comma-separated), one per .ply
    /// output in the order of their -o: `-o a.ply -o a.glb -o b.ply
    /// --format surfel --format 3dgs` writes a.ply as surfels and b.ply as
    /// 3DGS (a stream, `-o -`, counts as a .ply output).
    #[arg(long, value_enum, value_delimiter = ',', value_name = "FORMAT")]
    format: Vec<PlyFormatArg>,
    /// glTF geometry (.glb/.gltf outputs) [default: points].
    #[arg(long, value_enum)]
    splats: Option<SplatsArg>,
    /// Compress the .glb/.gltf outputs: positions quantized to 16 bits on
    /// the bounding box's longest side (KHR_mesh_quantization), normals to
    /// 10-bit octahedral, then meshoptimizer's codecs (EXT_meshopt_compression;
    /// the file requires both, as three.js with its MeshoptDecoder,
    /// Babylon.js, gltf-transform and gltfpack read them).
    #[arg(long)]
    compress: bool,
    /// ascii PLY instead of binary little-endian (.ply outputs).
    #[arg(long)]
    ascii: bool,
    /// --format 3dgs: spherical-harmonic degree 0..3 (3 writes the 45
    /// f_rest_* coefficients the reference loader expects; they are 0).
    #[arg(long, value_parser = clap::value_parser!(u8).range(0..=3))]
    sh_degree: Option<u8>,
    /// What the points' colour shows (PLY colour, glTF COLOR_0) [default: constant].
    #[arg(long, value_enum)]
    color: Option<ColorArg>,
    /// The colormap of --color value, quality and curvature [default: viridis].
    #[arg(long, value_enum)]
    colormap: Option<ColormapArg>,
    /// The up axis of the text outputs (.xyz, .obj, .off): z (pss's, the
    /// volume's and the scan's) or y, as Blender's and most DCC tools' OBJ
    /// importers take it (x, z, -y written for x, y, z) [default: z]. PLY
    /// stays Z up; glTF is Y up by its node.
    #[arg(long, value_enum)]
    up: Option<UpArg>,
}

/// `--up`: the text outputs' up axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum UpArg {
    Y,
    Z,
}

/// Whether an output is a text format `--up` turns.
pub fn is_text_output(p: &Path) -> bool {
    let n = p.to_string_lossy().to_lowercase();
    [".xyz", ".xyzn", ".obj", ".off"]
        .iter()
        .any(|e| n.ends_with(e))
}

impl OutputArgs {
    /// Refuses output flags that no output takes: `--format` or `--ascii`
    /// without a PLY output, `--splats` or `--compress` without a glTF one;
    /// and a repeated `--format` whose count is not the PLY outputs'.
    pub fn check(&self, outputs: &[PathBuf]) -> Result<()> {
        // (a name with no extension at all is written as PLY)
        let has = |exts: &[&'static str]| {
            outputs.iter().any(|o| {
                let n = o.to_string_lossy().to_lowercase();
                crate::outputs::ext_in(o, exts).is_some()
                    || (exts.contains(&".ply") && !n.ends_with(".glb") && !n.contains('.'))
            })
        };
        if (!self.format.is_empty() || self.ascii) && !has(&[".ply"]) {
            return Err(user(
                "--format and --ascii set the PLY layout, but no output is a .ply",
            ));
        }
        let plys: Vec<&PathBuf> = outputs.iter().filter(|o| pss_io::sink::is_ply(o)).collect();
        if self.format.len() > 1 && self.format.len() != plys.len() {
            return Err(user(format!(
                "--format is given {} times for {} PLY output{} ({}): give it once for every .ply output, or once per .ply output in the order of their -o",
                self.format.len(),
                plys.len(),
                if plys.len() == 1 { "" } else { "s" },
                plys.iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        if self.colormap.is_some()
            && !matches!(
                self.color,
                Some(ColorArg::Value | ColorArg::Quality | ColorArg::Curvature)
            )
        {
            return Err(user(
                "--colormap applies to --color value, quality or curvature",
            ));
        }
        if self.sh_degree.is_some() && !self.format.contains(&PlyFormatArg::Gaussian) {
            return Err(user("--sh-degree applies to --format 3dgs"));
        }
        if self.splats.is_some() && !has(&[".glb", ".gltf"]) {
            return Err(user(
                "--splats sets the glTF geometry, but no output is a .glb or .gltf",
            ));
        }
        if self.compress && !has(&[".glb", ".gltf"]) {
            return Err(user(
                "--compress compresses glTF outputs, but no output is a .glb or .gltf",
            ));
        }
        let colored = !matches!(self.color, None | Some(ColorArg::Constant));
        let no_place = |o: &PathBuf| pss_io::text::TextSink::holds_colors(o) == Some(false);
        if colored && !outputs.is_empty() && outputs.iter().all(no_place) {
            return Err(user(
                "--color colours the points, but .xyz has no colour column (its readers take six columns as normals): write .ply, .glb, .obj or .off",
            ));
        }
        if self.up.is_some() && !outputs.iter().any(|o| is_text_output(o)) {
            return Err(user(
                "--up sets the text outputs' up axis, but no output is a .xyz, .obj or .off (PLY stays Z up, glTF is Y up by its node)",
            ));
        }
        Ok(())
    }

    /// The colouring asked for; `volume` says whether the command has one
    /// (`--color value` needs it).
    pub fn coloring(&self, volume: bool) -> Result<(pss::color::ColorBy, pss::color::Colormap)> {
        use pss::color::ColorBy;
        let by = match self.color.unwrap_or(ColorArg::Constant) {
            ColorArg::Constant => ColorBy::Constant,
            ColorArg::Value if !volume => {
                return Err(user(
                    "--color value samples a volume; this command reads a cloud",
                ))
            }
            ColorArg::Value => ColorBy::Value,
            ColorArg::Quality => ColorBy::Quality,
            ColorArg::Normal => ColorBy::Normal,
            ColorArg::Curvature => ColorBy::Curvature,
        };
        Ok((by, ColormapArg::colormap(self.colormap)))
    }

    /// How each of `outputs` is written (checked by [`Self::check`]): a
    /// single `--format` for every PLY output, repeated ones in turn.
    pub fn formats(&self, outputs: &[PathBuf]) -> Vec<pss_io::sink::OutputFormat> {
        let mut next = 0;
        outputs
            .iter()
            .map(|o| {
                let mut f = self.base_format();
                if pss_io::sink::is_ply(o) {
                    let arg = match self.format.as_slice() {
                        [one] => *one,
                        many => many.get(next).copied().unwrap_or(PlyFormatArg::Surfel),
                    };
                    next += 1;
                    f.ply = arg.kind();
                }
                f
            })
            .collect()
    }

    /// The format of every output but the PLY layout (surfel).
    fn base_format(&self) -> pss_io::sink::OutputFormat {
        pss_io::sink::OutputFormat {
            ply: pss_io::ply::PlyKind::Surfel,
            ascii: self.ascii,
            gltf: match self.splats.unwrap_or(SplatsArg::Points) {
                SplatsArg::Points => pss_io::gltf::GltfKind::Points,
                SplatsArg::Discs => pss_io::gltf::GltfKind::Discs,
                SplatsArg::Instanced => pss_io::gltf::GltfKind::Instanced,
            },
            gltf_compress: self.compress,
            sh_degree: self.sh_degree.unwrap_or(pss_io::ply::DEFAULT_SH_DEGREE),
            y_up: self.up == Some(UpArg::Y),
            colors: !matches!(self.color, None | Some(ColorArg::Constant)),
        }
    }
}

/// Writes points by extension (and `format`, from
/// [`OutputArgs::formats`]), relative to `origin` (a LAS cloud's; zero for
/// every other input): see `pss_io::sink::open_at`. A 3DGS PLY keeps the
/// relative positions, which is said on stderr.
pub fn write_points(
    path: &Path,
    pts: &pss_core::PointSet,
    format: pss_io::sink::OutputFormat,
    origin: [f64; 3],
) -> Result<()> {
    if pss_io::sink::re_centres(path, format, origin) {
        crate::note!(
            "pss: {}: 3DGS positions are relative to the cloud's origin {:?} (named in the PLY's comment; splat viewers take float x y z)",
            path.display(),
            origin
        );
    }
    if format.colors && pss_io::text::TextSink::holds_colors(path) == Some(false) {
        crate::note!(
            "pss: {}: .xyz holds positions and normals only: the points' colours are not written (.ply, .glb, .obj and .off carry them)",
            path.display()
        );
    }
    let mut sink = pss_io::sink::open_at(path, format, origin)?;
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

/// `--class`, for the commands that read point clouds.
#[derive(Args, Clone, Debug, Default)]
pub struct LasArgs {
    /// LAS/LAZ: keep only the points of these ASPRS classes, e.g. `--class
    /// 2,6` (2 ground, 3-5 vegetation, 6 building, 9 water; 1 unclassified).
    #[arg(long, value_delimiter = ',', value_name = "C,C,..")]
    class: Option<Vec<u8>>,
}

impl LasArgs {
    fn options(&self) -> pss_io::lidar::LasOptions {
        pss_io::lidar::LasOptions {
            classes: self.class.clone(),
        }
    }
}

/// Reads a point cloud (LAS/LAZ through `las`' options), telling how many
/// NaN points were dropped.
/// Clouds of fewer points get a notice: too few for local fits to be local.
const FEW_POINTS: usize = 100;

fn read_cloud_with(path: &Path, las: &LasArgs) -> Result<pss_core::Cloud> {
    // `-`: standard input, its format from its content
    let cloud = if path == Path::new("-") {
        pss_io::cloud::read_stdin_with(&las.options())?
    } else {
        pss_io::cloud::read_with(path, &las.options())?
    };
    // (not where the cloud is refused anyway: its error is the one line)
    if (pss::project::MIN_POINTS..FEW_POINTS).contains(&cloud.len())
        && pss::project::mean_spacing(&cloud.pos).is_some()
    {
        crate::note!(
            "pss: {}: {} points: each local fit takes in most of the cloud, so its surface is a rough blob (a point set surface wants a few hundred samples or more)",
            path.display(),
            cloud.len()
        );
    }
    if cloud.origin != [0.0; 3] {
        // f32 offsets from the centre: d 2^-24 at distance d
        let far = cloud.pos.iter().flatten().fold(0f32, |m, x| m.max(x.abs())) as f64;
        let step = far * 2f64.powi(-24);
        if step > 5e-4 {
            crate::note!(
                "pss: {}: points reach {far:.0} units from their centre, where float32 offsets round by up to {step:.1e}: positions may move that much (split the tile for finer)",
                path.display()
            );
        }
        // world coordinates the file stored as float32 (every sampled one
        // on float32's grid at its magnitude): that grid is all the detail
        // there is, however the cloud is re-based
        let world = |i: usize, a: usize| cloud.origin[a] + cloud.pos[i][a] as f64;
        let n = cloud.len();
        let sample: Vec<usize> = (0..n).step_by((n / 1000).max(1)).collect();
        let on_f32 = sample
            .iter()
            .all(|&i| (0..3).all(|a| (world(i, a) as f32) as f64 == world(i, a)));
        let top = (0..3)
            .map(|a| cloud.origin[a].abs() + far)
            .fold(0f64, f64::max);
        let quantum = top * 2f64.powi(-23);
        if on_f32 && cloud.origin.iter().any(|o| *o != 0.0) {
            if let Some(s) = pss::project::mean_spacing(&cloud.pos) {
                if quantum > 0.25 * s {
                    crate::note!(
                        "pss: {}: warning: the coordinates were stored as float32 at up to {top:.0} units from 0, where float32 steps by {quantum:.2e}, {:.0}x the mean spacing ({s:.2e}): the file holds no finer detail than that (export in double, or shifted nearer 0)",
                        path.display(),
                        quantum / s
                    );
                }
            }
        }
    }
    if cloud.dropped_nan > 0 {
        crate::note!(
            "pss: {}: {} points with NaN or Inf (non-finite) coordinates dropped",
            path.display(),
            cloud.dropped_nan
        );
    }
    Ok(cloud)
}

/// `--stats` and `--preview`, for the commands that write points.
#[derive(Args)]
pub struct SideArgs {
    /// Write statistics (counts, seconds per stage, device) as JSON.
    #[arg(long, value_name = "FILE.json")]
    pub stats: Option<PathBuf>,
    /// Also write a shaded front view of the points as PNG.
    #[arg(long, value_name = "FILE.png")]
    pub preview: Option<PathBuf>,
}

/// Checks the files of a command that reads `input` and writes points to
/// `outputs` and its side outputs, before any work.
fn plan_points(input: &Path, outputs: &[PathBuf], side: &SideArgs, out: &OutputArgs) -> Result<()> {
    out.check(outputs)?;
    let mut plan = Plan::new();
    plan.input(input);
    for o in outputs {
        plan.output("-o", o, &outputs::POINTS)?;
    }
    side_outputs(&mut plan, side.stats.as_deref(), side.preview.as_deref())?;
    plan.check()
}

/// Adds `--stats` and `--preview` to a command's plan.
fn side_outputs(plan: &mut Plan, stats: Option<&Path>, preview: Option<&Path>) -> Result<()> {
    if let Some(p) = stats {
        plan.output("--stats", p, &outputs::JSON)?;
    }
    if let Some(p) = preview {
        plan.output("--preview", p, &outputs::PNG)?;
    }
    Ok(())
}

/// Bytes per point that projection and rendering allocate beyond the cloud
/// itself: sorted coordinates, frames, colours, ball registrations and the
/// host's sorted copy (README, "Point clouds"), with room for the outputs.
const BYTES_PER_CLOUD_POINT: u128 = 128;

/// Checks, before the grids are built, that a cloud's working memory fits.
fn check_cloud_memory(path: &Path, cloud: &pss_core::Cloud) -> Result<()> {
    pss_io::check_memory(
        &format!("the grids and frames of {} points", cloud.len()),
        cloud.len() as u128 * BYTES_PER_CLOUD_POINT,
    )
    .map_err(|e| user(format!("{}: {e}", path.display())))
}

/// Writes `--stats` JSON atomically, when asked for.
pub fn write_stats<T: serde::Serialize>(path: Option<&Path>, stats: &T) -> Result<()> {
    if crate::verbosity() > 0 {
        crate::note!("{}", serde_json::to_string_pretty(stats)?);
    }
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
    // the length first: a bar drawn on the message's change shows no 0/0
    move |stage: &str, done: usize, total: usize| {
        pb.set_length(total as u64);
        pb.set_position(done.min(total) as u64);
        pb.set_message(stage.to_string());
    }
}

fn progress_bar() -> ProgressBar {
    // `-q`: drawn nowhere
    let target = if crate::verbosity() < 0 {
        ProgressDrawTarget::hidden()
    } else {
        ProgressDrawTarget::stderr()
    };
    let pb = ProgressBar::with_draw_target(None, target);
    pb.set_style(
        ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} ({eta})")
            .unwrap()
            .progress_chars("=> "),
    );
    pb
}

/// Whether `render` and `mesh` read `p` as a volume: raw flags, a volume
/// extension (`.nrrd`, `.nhdr`, `.nii`, `.mha`, `.mhd`, `.vti`, `.vtk`,
/// `.tif`, `.tiff`, `.dcm`, `.raw`, each optionally `.gz`), a folder (a DICOM
/// series or TIFF slices), a file with the DICOM magic (DICOM files often
/// have no extension), or a raw name with dims and type (`x_16x16x16_uint8.bin`); cloud
/// extensions (`.ply`, `.off`, `.obj`, `.xyz`, `.pts`, `.txt`, `.las`, `.laz`) are clouds.
pub fn is_volume_name(p: &Path, raw: &RawArgs) -> bool {
    let lower = p
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let base = lower.strip_suffix(".gz").unwrap_or(&lower);
    if raw.dims.is_some()
        || p.is_dir()
        || [
            ".nrrd", ".nhdr", ".nii", ".mha", ".mhd", ".vti", ".vtk", ".tif", ".tiff", ".dcm",
            ".raw",
        ]
        .iter()
        .any(|e| base.ends_with(e))
        || pss_io::dicom::is_dicom(p)
    {
        return true;
    }
    let cloud = [
        ".ply", ".off", ".obj", ".xyz", ".xyzn", ".pts", ".txt", ".las", ".laz",
    ]
    .iter()
    .any(|e| base.ends_with(e));
    !cloud && matches!(pss_io::raw::from_name(p), (Some(_), Some(_)))
}
