use crate::backend::run_items;
use crate::Backend;
use pss_cl::ClError;
use pss_core::candidates::{Candidates, CandidatesBuilder};
use pss_core::cpu::refine::{Edge, EDGE_HT_MAX, EDGE_MAX, EDGE_NORMAL, EDGE_QMAX};
use pss_core::weights::{self, Surface};
use pss_core::{Params, PointSet, Volume, VolumeSource};
use serde::Serialize;
use std::time::Instant;

/// Which surface, as the user gave it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SurfaceOpt {
    Iso(f64),
    /// Gradient magnitude; the threshold on q2 defaults to 0.5.
    Gradient(Option<f64>),
}

/// `--band`: how thick the candidate band is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Band {
    /// By estimated distance to the surface, in voxels (`d = (V - f) /
    /// |grad V|`; for `--gradient` the distance to the ridge of `|grad V|`):
    /// about two voxels thick on any volume, so the cost follows the
    /// surface's area whatever the field's slope.
    #[default]
    Distance,
    /// The paper's band in value units (`|V - f| < tau`, weights of width
    /// `k`; for `--gradient` every voxel above the threshold).
    Value,
}

/// The refinement on the field values after the paper's stages
/// (docs/ALGORITHM.md section 4b, `kernels-cl/refine.cl`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RefineOptions {
    /// Gaussian width of the fit, in voxels (or world units with
    /// `world_units`); the fit takes the voxels within 2h. `None`: chosen
    /// from the volume's noise, see [`refine_width`].
    pub h: Option<f64>,
    /// Fit-and-step iterations (default [`REFINE_ITERS`]).
    pub iters: u32,
    /// Then fit a blurred step to the values where the edge is sharp
    /// (docs/ALGORITHM.md section 4c); on by default.
    pub edge: bool,
    /// The step fit's tangential width in voxels (or world units with
    /// `world_units`); `None`: from the volume's noise, see [`edge_width`].
    pub edge_h: Option<f64>,
}

/// The refinement's default iterations: a third brought nothing measurable
/// (docs/ALGORITHM.md section 4b).
pub const REFINE_ITERS: u32 = 2;

/// The predictor's iterations by default (docs/ALGORITHM.md section 7: one
/// plane fit, then the polynomial; more move no point measurably, the paper
/// runs 4).
pub const PRED_ITERS: u32 = 1;

/// The corrector's iterations by default (docs/ALGORITHM.md section 7: one
/// search along the predictor's normal, then the covariance normal and the
/// polynomial there; more move no point measurably, the paper runs 3).
pub const CORR_ITERS: u32 = 1;

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions {
            h: None,
            iters: REFINE_ITERS,
            edge: true,
            edge_h: None,
        }
    }
}

/// `--stage`: stop after the predictor, or run predictor then corrector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    Predictor,
    Corrector,
}

/// Extraction parameters (ALGORITHM.md section 7). Lengths are in voxel
/// units (the geometric mean of the spacing) unless `world_units` is set.
#[derive(Clone, Debug)]
pub struct ExtractOptions {
    pub surface: SurfaceOpt,
    pub stage: Stage,
    /// Smoothing length; default 2 voxels.
    pub h: Option<f64>,
    /// Neighbourhood radius rho; default 2h.
    pub radius: Option<f64>,
    /// How the candidate band is measured; default [`Band::Distance`].
    pub band: Band,
    /// Weight width: voxels for [`Band::Distance`] (default 1), value units
    /// for [`Band::Value`] (default 15% of the signal range,
    /// [`pss_core::Volume::signal_range`]).
    pub k: Option<f64>,
    /// Candidate band half-width, in the units of `k`: voxels (default 1)
    /// or value units (iso; default k).
    pub tau: Option<f64>,
    /// Corrector weight mix; default 0.5.
    pub a1: f64,
    /// Predictor iterations; default 2 (docs/ALGORITHM.md section 7: a
    /// third and fourth moved the points of analytic volumes and of the MNI
    /// brain by nothing measurable, and cost 30% of the predictor).
    pub pred_iters: u32,
    /// Corrector iterations; default 3.
    pub corr_iters: u32,
    /// Refine the points on the field values after `stage` (iso surfaces only).
    pub refine: Option<RefineOptions>,
    /// `h` and `radius` are in world units.
    pub world_units: bool,
    /// Bytes the extraction may hold at once beyond the volume's own
    /// samples ([`VolumeSource::resident_bytes`]): half of it for the slabs
    /// the weights are swept in, the rest for the candidates and each
    /// brick's working set (the values it refines, its outputs, the device's
    /// buffers: on PoCL those are host memory). Volumes whose working set
    /// does not fit are processed in z slabs ("bricks") with a halo. Default:
    /// the bricks' buffers within half the device's global memory, at most
    /// its largest allocation (CPU: no limit).
    pub max_memory: Option<u64>,
    /// The gradient modes' normaliser: the whole volume's largest `|grad f|`
    /// (Sobel, kernel spacing) when `vol` is a slab of it, so that a
    /// distributed extraction's slabs weigh as the whole does
    /// ([`gradient_max`] of each core, their largest); `None`: measured.
    pub gradient_max: Option<f32>,
}

impl ExtractOptions {
    pub fn iso(v: f64) -> ExtractOptions {
        ExtractOptions {
            surface: SurfaceOpt::Iso(v),
            stage: Stage::Corrector,
            h: None,
            radius: None,
            band: Band::Distance,
            k: None,
            tau: None,
            a1: 0.5,
            pred_iters: PRED_ITERS,
            corr_iters: CORR_ITERS,
            refine: None,
            world_units: false,
            max_memory: None,
            gradient_max: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ExtractError {
    #[error("iso-value {value} is not strictly inside the data range [{min}, {max}]: no voxel lies on each side of it")]
    IsoOutsideRange { value: f64, min: f32, max: f32 },
    #[error("the volume has no finite samples")]
    NoData,
    /// Samples beyond [`MAX_ABS_VALUE`] in size.
    #[error("values reach {largest:e}, beyond the {MAX_ABS_VALUE:e} that float32 gradients and fits hold (sums of tens of differences overflow); rescale the volume")]
    ValuesTooLarge { largest: f32 },
    #[error(
        "no candidate voxels found (try another --iso, a wider --tau, or a lower --threshold)"
    )]
    NoCandidates,
    /// A slab of slices the memory limit does not hold; `least` the
    /// `max_memory` that holds it (the weights' slabs take half of it, the
    /// bricks what the candidates leave).
    #[error("a {what} of {need} bytes (one slice plus a halo of {halo} slices each side) does not fit in the {limit} bytes the memory limit leaves for it")]
    BrickTooLarge {
        /// "brick" or "weight slab".
        what: &'static str,
        need: u64,
        halo: usize,
        limit: u64,
        least: u64,
    },
    #[error("the candidates take {bytes} bytes, more than the memory limit of {limit} bytes; give a larger --max-memory")]
    CandidatesTooLarge { bytes: u64, limit: u64 },
    /// The surface is not an iso-surface where `by` needs one.
    #[error("{by}")]
    NeedsIso { by: IsoUse },
    /// An option's value that cannot be used; `option` names the
    /// [`ExtractOptions`] field (`h`, `radius`, `a1`, `k`, `pred_iters`,
    /// `corr_iters`, `refine.h`, `refine.iters`; `threshold` for the
    /// gradient's threshold in `surface`; `h` where h and radius are refused
    /// together, `k` where k and tau are).
    #[error("{msg}")]
    BadOption { option: &'static str, msg: String },
    /// The volume's geometry: a spacing or origin not finite and positive,
    /// dims beyond 2^31.
    #[error("{0}")]
    BadVolume(String),
    /// A ray-casting view that cannot be rendered (eye, target, fov, size).
    #[error("{0}")]
    BadView(String),
    /// The volume's scale or position exceeds what float32 can hold.
    #[error("{0}")]
    Scale(String),
    /// Every candidate was dropped: nothing to write.
    #[error("all {candidates} candidates were dropped ({predictor} by the predictor, {corrector} by the corrector): no point to write (degenerate neighbourhoods; try a larger h)")]
    AllDropped {
        candidates: usize,
        predictor: usize,
        corrector: usize,
    },
    /// Every candidate was dropped on a volume a few voxels thick: no h
    /// can help there.
    #[error("all {candidates} candidates were dropped: the volume is {}x{}x{} voxels, too few along an axis for the fits (under 4 along an axis, they may give no point)", dims[0], dims[1], dims[2])]
    TooSmall { candidates: usize, dims: [usize; 3] },
    #[error(transparent)]
    Cl(#[from] ClError),
    #[error(transparent)]
    Write(#[from] pss_io::WriteError),
}

/// What needs an iso-surface ([`ExtractError::NeedsIso`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum IsoUse {
    #[error("the refinement fits the values around an iso-value: it needs --iso")]
    Refine,
    #[error("a refined marching-cubes mesh follows an iso-surface: it needs --iso")]
    Mesh,
    #[error("ray casting needs --iso")]
    Raycast,
}

impl ExtractError {
    fn option(option: &'static str) -> impl FnOnce(String) -> ExtractError {
        move |msg| ExtractError::BadOption { option, msg }
    }

    /// Errors caused by the input or the options (exit code 2).
    pub fn is_user_error(&self) -> bool {
        !matches!(self, ExtractError::Cl(_) | ExtractError::Write(_))
    }
}

/// The largest sample size extraction takes: float32's largest over 64
/// (a Sobel gradient sums 32 weighted samples; values near 3e38 overflowed
/// it to infinity and left no candidate).
pub const MAX_ABS_VALUE: f32 = f32::MAX / 64.0;

/// Seconds per stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Seconds {
    pub read: f64,
    pub weights: f64,
    pub predictor: f64,
    pub corrector: f64,
    pub refine: f64,
    pub write: f64,
}

/// What `--stats` writes.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Stats {
    pub input: String,
    pub dims: [usize; 3],
    pub spacing: [f64; 3],
    pub voxels: usize,
    pub missing_voxels: usize,
    pub candidates: usize,
    pub zero_gradient: usize,
    /// Band voxels left out: no value around them on the other side of the
    /// iso-value (`--band distance`; pss_core::weights).
    pub no_crossing: usize,
    /// Voxels added to the distance band at the ends of marching cubes'
    /// edges it left without a candidate (thick slices, steps).
    pub edge_voxels: usize,
    pub dropped_predictor: usize,
    pub dropped_corrector: usize,
    /// Points the refinement could not improve (its fit failed, or it would
    /// have moved them beyond 2h): moved to the trilinear values' crossing
    /// with the iso-value nearest them (or else their candidate voxel) along
    /// their normal, within 1.5 coarsest spacings, or else kept as the
    /// paper's stages left them.
    pub unrefined: usize,
    /// Refined points farther than a voxel (4 nu, when more) from the
    /// values' crossing nearest their candidate, put there: the fit took
    /// them onto another sheet (the other face of a thin plate, the far
    /// bank of a sulcus).
    pub off_sheet: usize,
    /// Refined points left out for lying within 1e-3 voxel of another (a
    /// mirror-symmetric volume folds two candidates onto one point: the
    /// MNI template's midline), within a brick.
    pub duplicates: usize,
    pub dropped: usize,
    pub output_points: usize,
    /// z slabs the volume was processed in (1 when it fit at once).
    pub bricks: usize,
    /// Slabs the weights were swept in.
    pub weight_slabs: usize,
    /// Bytes the candidates take while the bricks run (positions, normals,
    /// noise samples, the compacted cells), counted against `max_memory`.
    pub candidate_bytes: u64,
    /// Movement threshold for the two counts below (1e-3 h, world units).
    pub eps: f64,
    pub moved_predictor: usize,
    pub moved_corrector: usize,
    pub moved_refine: usize,
    /// The refinement's h (world units), when it ran.
    pub refine_h: Option<f64>,
    /// The step fit's tangential width (world units), when it ran.
    pub edge_h: Option<f64>,
    /// Points the step fit placed (the others keep the quadratic's).
    pub edge_fitted: usize,
    /// The noise the refinement's h was chosen from: the noise's standard
    /// deviation over the median gradient near the surface, in voxels.
    pub noise_to_slope: Option<f64>,
    pub h: f64,
    pub rho: f64,
    /// How `k` and `tau` are measured: voxels (`distance`) or value units (`value`).
    pub band: Option<Band>,
    pub k: f64,
    pub tau: f64,
    /// The last stage run: predictor, corrector or refine.
    pub stage: Option<&'static str>,
    pub seconds: Seconds,
    pub backend: String,
    pub device: String,
}

/// Points and statistics of one extraction.
pub struct Extraction {
    pub points: PointSet,
    pub stats: Stats,
}

/// The refinement's parameters (kernel units) and iso-value, when it runs:
/// the extraction's dims and spacing, `h` and `rho = 2h` its own,
/// `pred_iters` its iterations, at least 20 finite voxels per fit (twice the
/// quadratic's 10 coefficients).
pub(crate) fn refine_params(
    vol: &dyn VolumeSource,
    opts: &ExtractOptions,
    params: &Params,
    surface: Surface,
    width: impl FnOnce() -> (f64, f64),
) -> Result<Option<Refine>, ExtractError> {
    let Some(r) = opts.refine else {
        return Ok(None);
    };
    let iso = match surface {
        Surface::Iso { value, .. } | Surface::IsoDistance { value, .. } => value,
        _ => return Err(ExtractError::NeedsIso { by: IsoUse::Refine }),
    };
    // the noise is measured once, when a width needs it
    let mut width = Some(width);
    let mut measured: Option<(f64, f64)> = None;
    let mut noise = || *measured.get_or_insert_with(|| (width.take().expect("measured once"))());
    let to_voxels = |h: f64| {
        if opts.world_units {
            h / vol.voxel_unit()
        } else {
            h
        }
    };
    let h = match r.h {
        Some(h) => to_voxels(h),
        None => noise().0,
    };
    let edge_ht = match (r.edge, r.edge_h) {
        (false, _) => 0.0,
        (true, Some(e)) => to_voxels(e),
        (true, None) => edge_width(noise().1),
    };
    let noise_to_slope = measured.map(|(_, nu)| nu);
    if r.edge && !(edge_ht > 0.0 && edge_ht <= EDGE_HT_MAX as f64) {
        return Err(ExtractError::BadOption {
            option: "refine.edge_h",
            msg: format!(
                "the step fit's width ({edge_ht} voxels) must lie in (0, {EDGE_HT_MAX}] voxels (its window holds at most {EDGE_MAX} voxels)"
            ),
        });
    }
    if !(h > 0.0 && h.is_finite() && (h as f32).is_normal()) {
        return Err(ExtractError::BadOption {
            option: "refine.h",
            msg: format!("the refinement's h ({h} voxels) must be positive"),
        });
    }
    check_iterations("refinement iterations", r.iters)
        .map_err(ExtractError::option("refine.iters"))?;
    Ok(Some(Refine {
        params: Params {
            h: h as f32,
            rho: (2.0 * h * (1.0 - 5e-6)) as f32,
            pred_iters: r.iters as i32,
            min_neighbours: 20,
            ..*params
        },
        iso,
        noise_to_slope,
        inv_scale: value_scale(vol, iso)?,
        edge: Edge {
            ht: edge_ht as f32,
            wmax: EDGE_WMAX,
        },
    }))
}

/// The power of two nearest 1 over the data's largest distance from `iso`
/// (1 where that is not a normal float32), the scale of the values in the
/// refinement's fits. A power of two scales every float of the fits
/// exactly, so the points are the same bits whatever the scale a slab of
/// the volume (`pss.dask`, its own range) picks.
fn value_scale(vol: &dyn VolumeSource, iso: f32) -> Result<f32, ExtractError> {
    let (lo, hi) = vol.value_range().ok_or(ExtractError::NoData)?;
    let span = ((hi as f64 - iso as f64).abs()).max((iso as f64 - lo as f64).abs());
    let inv = 2f64.powi(-(span.log2().round() as i32)) as f32;
    Ok(if inv.is_normal() && span > 0.0 {
        inv
    } else {
        1.0
    })
}

/// The widest edge the step fit is taken for (voxels): a tanh step of width
/// 2 is followed by the quadratic as well (docs/ALGORITHM.md section 4c).
pub const EDGE_WMAX: f32 = 1.6;

/// The step fit's tangential width from the volume's noise `nu` (the
/// noise over the slope, as [`refine_width`] measures it): `2 + 10 nu`
/// voxels, at most 3.5. A wider window averages more noise and follows a
/// curved surface less well; chosen by a sweep over analytic volumes
/// (BENCHMARKS.md, session 12).
pub fn edge_width(nu: f64) -> f64 {
    (2.0 + 10.0 * nu).clamp(2.0, EDGE_HT_MAX as f64)
}

/// What the refinement runs with (from [`refine_params`]).
#[derive(Clone, Copy)]
pub(crate) struct Refine {
    /// Kernel units; dims of the whole volume (a brick sets its own).
    pub(crate) params: Params,
    iso: f32,
    /// When the width was chosen from the noise: the noise over the slope.
    noise_to_slope: Option<f64>,
    /// The step fit's settings (`ht` 0: off).
    edge: Edge,
    /// The values' scale in the fits ([`value_scale`]).
    pub(crate) inv_scale: f32,
}

/// The refinement's width from the volume's noise, spacing and curvature
/// (docs/ALGORITHM.md section 4b): `h = max(b, min(b + min(8 nu, 2.75),
/// 0.55 / kappa))` voxels (where that ball is too narrow for the cubic,
/// thick slices, the quadric's `b + min(4 nu, 2.75) (1.25 / b)^2`), `b = max(1.25, s)` with `s` the coarsest spacing
/// in voxel units (so the fit's ball of radius 2h spans three slices or more
/// along every axis wherever it sits; on anisotropic volumes a narrower ball
/// leaves the fit singular and the point unrefined), where `nu` is the
/// noise's standard deviation over the median gradient magnitude at the
/// voxels nearest the points `near` (kernel units: the candidates, or a
/// mesh's vertices), a voxel's position noise in voxels, and `kappa` the
/// lower quartile of the surface's largest curvature (1/voxels) that quadric
/// fits at one in [`KAPPA_EVERY`] of those voxels measure: wider windows
/// average more noise, but a window wider than about half the radius of
/// curvature follows the surface no more (the torus' tube, the gyroid's
/// folds). The
/// noise is the median absolute response of the `[1, -2, 1]^3` filter there
/// (which a field smooth at the voxel scale does not excite) over 0.6745
/// sqrt(216). Returns (h, nu); at most 200,000 points are looked at.
pub fn refine_width(vol: &Volume, near: &[[f32; 4]], params: &Params, iso: f32) -> (f64, f64) {
    use rayon::prelude::*;
    let stride = near.len().div_ceil(MAX_NOISE_SAMPLES).max(1);
    let probe = value_scale(vol, iso)
        .ok()
        .map(|inv| KappaProbe::new(vol, 0, params, iso, inv));
    let samples: Vec<NoiseSample> = near
        .par_iter()
        .step_by(stride)
        .map(|q| noise_sample(vol, 0, vol.dims[2], q, params, probe.as_ref()))
        .collect();
    width_from_noise(&samples, vol.kernel_spacing())
}

/// Points [`refine_width`] looks at, at most.
const MAX_NOISE_SAMPLES: usize = 200_000;

/// What [`refine_width`] reads at a point: the `[1, -2, 1]^3` filter's
/// absolute response, the Sobel gradient's length and the surface's largest
/// curvature (NaN where not measured).
pub type NoiseSample = [f32; 3];

/// One voxel in this many (by a hash of its indices, so a slab's own
/// candidates give the whole's sample) has its curvature measured.
pub const KAPPA_EVERY: u32 = 32;

/// [`refine_width`]'s noise slope: `h` grows by this many voxels per voxel
/// of position noise.
const NOISE_SLOPE: f64 = 8.0;

/// [`refine_width`]'s curvature bound: `h` at most this share of the radius
/// of curvature (the lower quartile's): 0.45 suits the sphere and torus
/// best, 0.55 the noisy gyroid (docs/ALGORITHM.md section 4b).
const KAPPA_SHARE: f64 = 0.55;

/// Curvature measurements that [`refine_width`] needs before it bounds h.
const KAPPA_MIN_SAMPLES: usize = 16;

/// The curvature probe's fit: a quadric of width `b + 0.75` voxels
/// ([`refine_width`]'s floor `b`), in the frame of a slab (slices `at ..`
/// of `nz`) that holds its ball around every candidate of its core.
struct KappaProbe {
    params: Params,
    iso: f32,
    inv_scale: f32,
}

impl KappaProbe {
    /// The probe for the slab `vol` (slices `at ..` of the whole), the
    /// values scaled by `inv_scale` ([`value_scale`]; a power of two, so
    /// the curvatures are the same bits whatever the slab's range).
    fn new(vol: &Volume, at: usize, params: &Params, iso: f32, inv_scale: f32) -> KappaProbe {
        let h = kappa_probe_h(vol.kernel_spacing());
        let [nx, ny, nz] = vol.dims;
        KappaProbe {
            params: Params {
                dims: [nx as i32, ny as i32, nz as i32, at as i32],
                h: h as f32,
                rho: (2.0 * h * (1.0 - 5e-6)) as f32,
                min_neighbours: 20,
                ..*params
            },
            iso,
            inv_scale,
        }
    }

    /// The largest principal curvature's size (1/voxels) of the level set
    /// through `r` (kernel units), from the quadric's Hessian over its
    /// slope in the tangent plane; NaN where the fit fails.
    fn kappa(&self, data: &[f32], r: glam::Vec3) -> f32 {
        let Some(c) =
            pss_core::cpu::refine::refine_fit(data, &self.params, self.iso, self.inv_scale, r)
        else {
            return f32::NAN;
        };
        let g = glam::Vec3::new(c[1], c[2], c[3]);
        let gl = g.length();
        if !(gl > 0.0) {
            return f32::NAN;
        }
        let hm = glam::Mat3::from_cols(
            glam::Vec3::new(2.0 * c[4], c[7], c[8]),
            glam::Vec3::new(c[7], 2.0 * c[5], c[9]),
            glam::Vec3::new(c[8], c[9], 2.0 * c[6]),
        );
        let (t1, t2) = pss_core::cpu::common::frame_tangents(g / gl);
        let (k11, k12, k22) = (t1.dot(hm * t1), t1.dot(hm * t2), t2.dot(hm * t2));
        let mean = 0.5 * (k11 + k22);
        let dev = (0.25 * (k11 - k22) * (k11 - k22) + k12 * k12).sqrt();
        // scaled coordinates (x / h): the curvature in 1/voxels
        (mean.abs() + dev) / gl / self.params.h
    }
}

/// The curvature probe's h (voxels) for a volume of kernel spacing `sp`.
fn kappa_probe_h(sp: [f32; 3]) -> f64 {
    let coarsest = sp.iter().fold(0.0f64, |m, &s| m.max(s as f64));
    coarsest.max(1.25) + 0.75
}

/// Slices the curvature probe's ball reaches beyond its centre's.
fn kappa_probe_halo(sp: [f32; 3]) -> usize {
    (2.0 * kappa_probe_h(sp) / sp[2] as f64).ceil() as usize + 1
}

/// Whether the voxel `(i, j, k)` (the whole volume's indices) is one of the
/// [`KAPPA_EVERY`] whose curvature is measured.
fn kappa_voxel(i: usize, j: usize, k: usize) -> bool {
    let h = (i as u32).wrapping_mul(0x9E37_79B1)
        ^ (j as u32).wrapping_mul(0x85EB_CA77)
        ^ (k as u32).wrapping_mul(0xC2B2_AE3D);
    (h ^ (h >> 15)).wrapping_mul(0x2C1B_3C6D) >> 16 & (KAPPA_EVERY - 1) == 0
}

/// What [`refine_width`] reads at the voxel nearest `q` (kernel units) of
/// the slab `vol` (slices `at ..` of a volume `nz` slices deep): the
/// `[1, -2, 1]^3` filter's absolute response and the Sobel gradient's
/// length, as float32 (NaN at the volume's border and where the gradient
/// vanishes), and with `probe` at one voxel in [`KAPPA_EVERY`] the surface's
/// largest curvature (NaN elsewhere).
fn noise_sample(
    vol: &Volume,
    at: usize,
    nz: usize,
    q: &[f32; 4],
    params: &Params,
    probe: Option<&KappaProbe>,
) -> NoiseSample {
    let [nx, ny, _] = vol.dims;
    let ks = vol.kernel_spacing();
    let idx = [0, 1, 2].map(|a| (q[a] as f64 / params.spacing[a] as f64).round() as usize);
    let [i, j, k] = idx;
    if i == 0 || j == 0 || k == 0 || i + 1 >= nx || j + 1 >= ny || k + 1 >= nz {
        return [f32::NAN; 3];
    }
    let kappa = match probe {
        Some(p) if kappa_voxel(i, j, k) => p.kappa(&vol.data, glam::Vec3::new(q[0], q[1], q[2])),
        _ => f32::NAN,
    };
    let k = k - at;
    const D: [f64; 3] = [1.0, -2.0, 1.0];
    let mut hp = 0.0;
    for (c, dc) in D.iter().enumerate() {
        for (b, db) in D.iter().enumerate() {
            for (a, da) in D.iter().enumerate() {
                let v = vol.data[vol.index(i + a - 1, j + b - 1, k + c - 1)] as f64;
                hp += da * db * dc * v;
            }
        }
    }
    let g = weights::sobel_gradient_in(vol, i, j, k, ks);
    let slope = g.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
    if hp.is_finite() && slope > 0.0 {
        [hp.abs() as f32, slope as f32, kappa]
    } else {
        [f32::NAN; 3]
    }
}

/// The refinement's noise samples ([`refine_width`]'s) at the candidates of
/// `vol` whose voxel lies in the slices `core` (all with `None`), as
/// [`extract`] with `opts` measures them: a distributed extraction's slabs
/// each measure their core's, and [`refine_widths`] of them all is the
/// whole volume's widths (`pss.dask`). Iso-surfaces only.
pub fn noise_samples(
    vol: &dyn VolumeSource,
    opts: &ExtractOptions,
    core: Option<(usize, usize)>,
) -> Result<Vec<NoiseSample>, ExtractError> {
    let (params, surface, _) = resolve(vol, opts)?;
    if !matches!(surface, Surface::Iso { .. } | Surface::IsoDistance { .. }) {
        return Err(ExtractError::NeedsIso { by: IsoUse::Refine });
    }
    let wts = sweep_weights(vol, &params, surface, None, true, None, &|_, _, _| {})?;
    let sz = params.spacing[2];
    Ok(wts
        .pos
        .iter()
        .zip(wts.noise)
        .filter(|(p, _)| {
            let k = (p[2] / sz).round() as usize;
            core.is_none_or(|(z0, z1)| (z0..z1).contains(&k))
        })
        .map(|(_, n)| n)
        .collect())
}

/// The gradient modes' normaliser over the slices `core` of `vol` (which
/// must hold a slice beyond each end of `core` where the volume does): the
/// largest `|grad f|` there. The largest over a distributed extraction's
/// slab cores is the whole's ([`ExtractOptions::gradient_max`]).
pub fn gradient_max(vol: &dyn VolumeSource, core: (usize, usize)) -> f32 {
    let nz = vol.dims()[2];
    let (lo, hi) = (core.0.saturating_sub(1), (core.1 + 1).min(nz));
    let slab = vol.slab(lo, hi);
    weights::gradient_max(&slab, (core.0 - lo, core.1.min(nz) - lo))
}

/// The refinement's widths from [`noise_samples`] (of a whole volume, in
/// any order) for a volume of spacing `spacing`: `(h, edge_h, nu)`, the
/// quadratic's and the step fit's widths in voxels and the noise over the
/// slope, as [`extract`] chooses them.
pub fn refine_widths(samples: &[NoiseSample], spacing: [f64; 3]) -> (f64, f64, f64) {
    let u = pss_core::voxel_unit(spacing);
    let ks = spacing.map(|s| (s / u) as f32);
    let (h, nu) = width_from_noise(samples, ks);
    (h, edge_width(nu), nu)
}

/// The most [`refine_width`] adds to its floor for noise (voxels).
const NOISE_SHARE_MAX: f64 = 2.75;

/// [`refine_width`] from the samples of [`noise_sample`] for a volume of
/// kernel spacing `sp`: (h, nu).
fn width_from_noise(samples: &[NoiseSample], sp: [f32; 3]) -> (f64, f64) {
    let coarsest = sp.iter().fold(0.0f64, |m, &s| m.max(s as f64));
    let base = coarsest.max(1.25);
    let median = |mut v: Vec<f32>| {
        let m = v.len() / 2;
        *v.select_nth_unstable_by(m, |a, b| a.total_cmp(b)).1 as f64
    };
    let kept: Vec<&NoiseSample> = samples
        .iter()
        .filter(|s| s[0].is_finite() && s[1].is_finite())
        .collect();
    if kept.is_empty() {
        return (base, 0.0);
    }
    let noise = median(kept.iter().map(|s| s[0]).collect()) / 0.6745 / 216f64.sqrt();
    let slope = median(kept.iter().map(|s| s[1]).collect());
    let nu = noise / slope;
    let mut h = base + (NOISE_SLOPE * nu).clamp(0.0, NOISE_SHARE_MAX);
    // a ball too narrow for the cubic (thick slices: the kernel fits the
    // quadric alone) takes the quadric's own width, session 11's rule
    if !cubic_fits(h, coarsest) {
        return (
            base + (4.0 * nu).clamp(0.0, NOISE_SHARE_MAX) * (1.25 / base).powi(2),
            nu,
        );
    }
    let mut kappas: Vec<f32> = kept
        .iter()
        .map(|s| s[2])
        .filter(|k| k.is_finite())
        .collect();
    if kappas.len() >= KAPPA_MIN_SAMPLES {
        // the lower quartile: the curvature most of the surface has or exceeds
        // less (the gyroid's range is 0.2-0.46 per voxel, a torus' 0.12-0.15)
        let q = kappas.len() / 4;
        let kappa = *kappas.select_nth_unstable_by(q, |a, b| a.total_cmp(b)).1 as f64;
        if kappa > 0.0 {
            h = h.min(KAPPA_SHARE / kappa);
        }
    }
    let h = h.max(base);
    if cubic_fits(h, coarsest) {
        (h, nu)
    } else {
        (
            base + (4.0 * nu).clamp(0.0, NOISE_SHARE_MAX) * (1.25 / base).powi(2),
            nu,
        )
    }
}

/// Whether the refinement at width `h` (voxels) fits the bend and cubic
/// terms on a volume whose coarsest spacing is `coarsest` voxels (as the
/// kernel decides, `REFINE_CUBIC_SPAN`).
fn cubic_fits(h: f64, coarsest: f64) -> bool {
    let rho = (2.0 * h * (1.0 - 5e-6)) as f32;
    rho >= pss_core::cpu::refine::REFINE_CUBIC_SPAN * coarsest as f32
}

/// A watertight mesh of the iso-surface: marching cubes' topology (closed,
/// manifold, consistently oriented) with every vertex moved onto the
/// refined surface (section 4b) and given its normal. A vertex the
/// refinement cannot place, or would move more than a voxel (a fold, a thin
/// sheet), keeps its marching-cubes position; returns the mesh and how many
/// vertices kept it.
pub fn refined_marching_cubes(
    vol: &Volume,
    opts: &ExtractOptions,
    backend: &Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<(pss_core::mesh::Mesh, usize, usize), ExtractError> {
    let SurfaceOpt::Iso(iso) = opts.surface else {
        return Err(ExtractError::NeedsIso { by: IsoUse::Mesh });
    };
    let (params, surface, _) = resolve(vol, opts)?;
    let mut mesh = pss_core::mesh::marching_cubes(vol, iso as f32);
    if mesh.pos.is_empty() {
        return Err(ExtractError::NoCandidates);
    }
    let (unit, o) = (vol.voxel_unit(), vol.origin);
    let pos: Vec<[f32; 4]> = mesh
        .pos
        .iter()
        .map(|p| {
            let k = [0, 1, 2].map(|a| ((p[a] as f64 - o[a]) / unit) as f32);
            [k[0], k[1], k[2], 0.0]
        })
        .collect();
    let nrm: Vec<[f32; 4]> = mesh.nrm.iter().map(|n| [n[0], n[1], n[2], 1.0]).collect();
    // the width from the noise at the candidates, as extraction chooses it
    // (at the voxels nearest the vertices the estimate reads 2.5x higher on
    // the MNI brain: the surface passes right by them)
    let ropts = ExtractOptions {
        refine: Some(opts.refine.unwrap_or_default()),
        ..opts.clone()
    };
    let near = weights::compute_with_progress(vol, surface, progress).pos;
    let Some(r) = refine_params(vol, &ropts, &params, surface, || {
        refine_width(vol, &near, &params, iso as f32)
    })?
    else {
        unreachable!("the refinement was asked for")
    };
    drop(near);
    let (rpos, rnrm, _, _) =
        run_refine(backend, &r, vol.dims, &vol.data, &pos, &nrm, None, progress)?;
    let mut kept = 0;
    // marching cubes' own positions are distinct; a refined vertex that lands
    // on a position already taken keeps its own, so no two vertices coincide
    let mut taken: std::collections::HashSet<[u32; 3]> =
        mesh.pos.iter().map(|p| p.map(f32::to_bits)).collect();
    let base = mesh.pos.clone();
    for i in 0..mesh.pos.len() {
        // refined and within a voxel of the marching-cubes vertex
        if rpos[i][3] > 0.0 && rpos[i][3] <= 1.0 {
            let p = [0, 1, 2].map(|a| (o[a] + rpos[i][a] as f64 * unit) as f32);
            if taken.insert(p.map(f32::to_bits)) {
                taken.remove(&mesh.pos[i].map(f32::to_bits));
                mesh.pos[i] = p;
                mesh.nrm[i] = [rnrm[i][0], rnrm[i][1], rnrm[i][2]];
                continue;
            }
        }
        kept += 1;
    }
    // faces the refinement made cross (on a convoluted surface the
    // vertices of facing folds move past each other: 2,992 pairs on the
    // MNI brain at iso 90) go back toward marching cubes' places
    let (mut untangled, _) = pss_core::mesh::untangle(&mut mesh.pos, &base, &mesh.tri, None);
    // slivers (about samples at the iso-value, and where the refinement drew
    // vertices together) collapsed (`kept` counts the vertices before)
    let mut base = base;
    let sliver = pss_core::mesh::SLIVER_EDGE * unit as f32;
    untangled += pss_core::mesh::collapse_slivers(&mut mesh, &mut base, sliver).1;
    Ok((mesh, kept, untangled))
}

/// Runs the refinement over all points in chunks, on the backend. A point it
/// cannot refine, or would take more than half a voxel out of the volume
/// (dims `whole`, kernel units from 0), is tried again from `retry(i)` for
/// point `i` when given
/// (its candidate voxel, which lies within the band); one that fails again
/// keeps its input position and normal (quality 0) and is counted (the third
/// value); the fourth counts the points the step fit placed.
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
fn run_refine(
    backend: &Backend,
    r: &Refine,
    whole: [usize; 3],
    values: &[f32],
    pos: &[[f32; 4]],
    nrm: &[[f32; 4]],
    retry: Option<&(dyn Fn(usize) -> [f32; 4] + Sync)>,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<(Vec<[f32; 4]>, Vec<[f32; 4]>, Vec<Placed>, usize), ClError> {
    let n = pos.len();
    let (mut out_p, mut out_n) = refine_items(backend, r, values, pos, nrm, progress)?;
    // out_n.w: 0 failed, 1 refined, 2 placed by the step fit; a point the
    // fit took more than half a voxel out of the volume failed (very noisy
    // volumes: fits near the border extrapolate)
    let outside = |q: &[f32; 4]| {
        (0..3).any(|a| {
            let s = r.params.spacing[a];
            let end = (whole[a] as f32 - 1.0) * s;
            !(q[a] >= -0.5 * s && q[a] <= end + 0.5 * s)
        })
    };
    for i in 0..n {
        if out_n[i][3] != 0.0 && outside(&out_p[i]) {
            out_n[i][3] = 0.0;
        }
    }
    if let Some(start) = retry {
        let failed: Vec<usize> = (0..n).filter(|&i| out_n[i][3] == 0.0).collect();
        if !failed.is_empty() {
            let sp: Vec<[f32; 4]> = failed.iter().map(|&i| start(i)).collect();
            let sn: Vec<[f32; 4]> = failed.iter().map(|&i| nrm[i]).collect();
            let (rp, rn) = refine_items(backend, r, values, &sp, &sn, progress)?;
            for (k, &i) in failed.iter().enumerate() {
                if rn[k][3] != 0.0 && !outside(&rp[k]) {
                    // quality: the distance from the point refined, as for the others
                    out_p[i] = moved_from(&pos[i], [rp[k][0], rp[k][1], rp[k][2]]);
                    out_n[i] = rn[k];
                }
            }
        }
    }
    let (mut unrefined, mut stepped) = (vec![Placed::Refined; n], 0);
    for i in 0..n {
        if out_n[i][3] == 0.0 {
            unrefined[i] = Placed::Unrefined;
            // the values' own crossing along the normal, from its candidate
            // voxel (in the band, within about a voxel of its own sheet;
            // the paper's point may sit between two: a plate two voxels
            // thick), else from the point; where neither has one near, the
            // paper's point
            let near = |q: &[f32; 4]| snap_to_crossing(values, &r.params, r.iso, q, &nrm[i]);
            // (and where the normal crosses nothing, down the values'
            // slope: a volume one slice deep, whose fitted normal is the
            // slice's)
            let down = |q: &[f32; 4]| {
                let g = slab_gradient(values, &r.params, glam::Vec3::new(q[0], q[1], q[2]));
                snap_to_crossing(values, &r.params, r.iso, q, &[g.x, g.y, g.z, 0.0])
            };
            let snapped = retry
                .and_then(|start| near(&start(i)).or_else(|| down(&start(i))))
                .or_else(|| near(&pos[i]))
                .or_else(|| down(&pos[i]));
            (out_p[i], out_n[i]) = match snapped {
                Some((q, m)) => (moved_from(&pos[i], q.into()), [m[0], m[1], m[2], 1.0]),
                None => (
                    [pos[i][0], pos[i][1], pos[i][2], 0.0],
                    [nrm[i][0], nrm[i][1], nrm[i][2], 1.0],
                ),
            };
        } else if out_n[i][3] == 2.0 {
            stepped += 1;
            out_n[i][3] = 1.0;
        }
    }
    // a point the fit took off its candidate's own sheet (a plate thinner
    // than the fit's ball: onto the other face, or between the two) goes to
    // the values' crossing nearest the candidate; only where the noise
    // leaves that crossing near the surface
    let nu = r.noise_to_slope.unwrap_or(0.0) as f32;
    if let Some(start) = retry {
        use rayon::prelude::*;
        let [sx, sy, sz, _] = r.params.spacing;
        let far = AGREE_MIN.max(4.0 * nu) * sx.max(sy).max(sz);
        // (on rayon's threads: the kernels have finished)
        let moved: Vec<Option<(glam::Vec3, glam::Vec3)>> = (0..n)
            .into_par_iter()
            .map(|i| {
                if unrefined[i] != Placed::Refined {
                    return None;
                }
                // (whatever the noise: a point among voxels of one value, a
                // label mask's plateau, is on no surface of the data)
                let flat = flat_cell(values, &r.params, &out_p[i]).is_some_and(|v| v != r.iso);
                if !(flat || nu <= AGREE_NU_MAX) {
                    return None;
                }
                let (q, m) = snap_to_crossing(values, &r.params, r.iso, &start(i), &out_n[i])?;
                let d = (0..3).map(|a| (q[a] - out_p[i][a]).powi(2)).sum::<f32>();
                (flat || d > far * far).then_some((q, m))
            })
            .collect();
        for (i, mv) in moved.into_iter().enumerate() {
            if let Some((q, m)) = mv {
                out_p[i] = moved_from(&pos[i], q.into());
                out_n[i] = [m[0], m[1], m[2], 1.0];
                unrefined[i] = Placed::OffSheet;
            }
        }
    }
    Ok((out_p, out_n, unrefined, stepped))
}

/// The crossing of the trilinear values with `iso` nearest `q` (kernel
/// units) along the line of `n`, within [`SNAP_REACH`] coarsest spacings,
/// with the values' own normal there (down their gradient); `None` where
/// that line crosses no iso-value so near, or `n` is no direction.
fn snap_to_crossing(
    values: &[f32],
    params: &Params,
    iso: f32,
    q: &[f32; 4],
    n: &[f32; 4],
) -> Option<(glam::Vec3, glam::Vec3)> {
    use glam::Vec3;
    use pss_core::cpu::common::trilinear;
    let d = Vec3::new(n[0], n[1], n[2]).try_normalize()?;
    let [sx, sy, sz, _] = params.spacing;
    // the line's samples held within the slab (a point a hair outside it,
    // a normal that leaves it at a grazing angle)
    let (lo, hi) = slab_box(params);
    let o = Vec3::new(q[0], q[1], q[2]);
    let at_s = |s: f32| (o + s * d).clamp(lo, hi);
    let value = |s: f32| trilinear(values, params, at_s(s));
    let step = 0.25 * sx.min(sy).min(sz);
    let steps = (SNAP_REACH * sx.max(sy).max(sz) / step).ceil() as i32;
    // outward from q, both ways by turns: the nearest crossing first
    for k in 1..=steps {
        for sign in [1.0f32, -1.0] {
            let (mut sa, mut sb) = (sign * (k - 1) as f32 * step, sign * k as f32 * step);
            let (mut va, vb) = (value(sa), value(sb));
            if !(va.is_finite() && vb.is_finite() && (va - iso) * (vb - iso) <= 0.0 && va != vb) {
                continue;
            }
            for _ in 0..16 {
                let sm = 0.5 * (sa + sb);
                let vm = value(sm);
                if !((vm - iso) * (va - iso) > 0.0) {
                    sb = sm;
                } else {
                    (sa, va) = (sm, vm);
                }
            }
            let p = at_s(0.5 * (sa + sb));
            let m = -slab_gradient(values, params, p).try_normalize()?;
            return Some((p, m));
        }
    }
    None
}

/// A refined point farther than `max(AGREE_MIN, 4 nu)` coarsest spacings
/// from the values' crossing nearest its candidate voxel (along its normal)
/// left its candidate's sheet, and takes that crossing instead, on volumes
/// whose noise over slope `nu` is at most [`AGREE_NU_MAX`] (docs/ALGORITHM.md
/// section 4b: a mask plate two voxels thick had every point on one face;
/// at 0.25 a tilted plate 1.5 voxels thick went 0.309 -> 0.070 voxel RMS,
/// but a third of the MNI brain's points moved onto the trilinear values'
/// crossings, whose texture the fits smooth).
const AGREE_MIN: f32 = 1.0;

/// The noisiest volume (noise over slope) whose refined points are held to
/// their candidate's crossing ([`AGREE_MIN`]): at 9% noise on blur-4 edges
/// (`nu` 0.4) the crossings follow the noise, and the rule cost the sphere
/// 0.057 -> 0.071 voxel RMS.
const AGREE_NU_MAX: f32 = 0.3;

/// `q` with, as `w`, its distance from `from` (the point the refinement
/// started at: the quality every refined point carries).
fn moved_from(from: &[f32; 4], q: [f32; 3]) -> [f32; 4] {
    let d = [0, 1, 2].map(|a| (q[a] - from[a]) as f64);
    let moved = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() as f32;
    [q[0], q[1], q[2], moved]
}

/// Where the refinement left a point ([`run_refine`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Placed {
    /// By its fit (or the step fit).
    Refined,
    /// Its fit failed twice: at the values' crossing, or the paper's point.
    Unrefined,
    /// Its fit left its candidate's sheet: at the values' crossing nearest
    /// the candidate ([`AGREE_MIN`]).
    OffSheet,
}

/// The value the eight voxels around `q` (kernel units) all hold, if they
/// do (a plateau of a label mask, where no other iso-surface of the values
/// passes); `None` outside the slab or next to a missing voxel.
fn flat_cell(values: &[f32], params: &Params, q: &[f32; 4]) -> Option<f32> {
    use pss_core::cpu::common::voxel_index;
    let [nx, ny, nz, at] = params.dims;
    let g = [0, 1, 2].map(|a| (q[a] / params.spacing[a]).floor() as i32);
    let lo = [0, 0, at];
    let hi = [nx - 1, ny - 1, at + nz - 1];
    if (0..3).any(|a| g[a] < lo[a] || g[a] > hi[a]) {
        return None;
    }
    let first = values[voxel_index(g[0], g[1], g[2], params)];
    let one = (0..8).all(|c| {
        let v = [c & 1, (c >> 1) & 1, c >> 2];
        let [i, j, k] = [0, 1, 2].map(|a| (g[a] + v[a]).min(hi[a]));
        values[voxel_index(i, j, k, params)] == first
    });
    (one && first.is_finite()).then_some(first)
}

/// The corners (kernel units) of the slab's voxel centres: slices
/// `params.dims[3] ..` of `params.dims[2]`.
fn slab_box(params: &Params) -> (glam::Vec3, glam::Vec3) {
    let [sx, sy, sz, _] = params.spacing;
    let [nx, ny, nz, at] = params.dims;
    let lo = glam::Vec3::new(0.0, 0.0, at as f32 * sz);
    let hi = glam::Vec3::new(
        (nx - 1) as f32 * sx,
        (ny - 1) as f32 * sy,
        (at + nz - 1) as f32 * sz,
    );
    (lo, hi)
}

/// The trilinear values' gradient at `p` (kernel units) of the slab
/// `values` (`params.dims`), central differences half a spacing either
/// side, one-sided at the slab's faces (0 along an axis one sample deep).
fn slab_gradient(values: &[f32], params: &Params, p: glam::Vec3) -> glam::Vec3 {
    use glam::Vec3;
    let (lo, hi) = slab_box(params);
    let mut g = Vec3::ZERO;
    for a in 0..3 {
        let mut e = Vec3::ZERO;
        e[a] = 0.5 * params.spacing[a];
        let (p1, p0) = ((p + e).clamp(lo, hi), (p - e).clamp(lo, hi));
        if p1[a] > p0[a] {
            let at = |q| pss_core::cpu::common::trilinear(values, params, q);
            g[a] = (at(p1) - at(p0)) / (p1[a] - p0[a]);
        }
    }
    g
}

/// How far [`snap_to_crossing`] looks, in coarsest spacings.
const SNAP_REACH: f32 = 1.5;

/// The refinement kernel (or its twin) over `pos`, in chunks.
#[allow(clippy::type_complexity)]
fn refine_items(
    backend: &Backend,
    r: &Refine,
    values: &[f32],
    pos: &[[f32; 4]],
    nrm: &[[f32; 4]],
    progress: &dyn Fn(&str, usize, usize),
) -> Result<(Vec<[f32; 4]>, Vec<[f32; 4]>), ClError> {
    let Refine {
        ref params,
        iso,
        inv_scale,
        edge,
        ..
    } = *r;
    let k = backend
        .items()
        .refine(params, values, iso, inv_scale, edge)?;
    run_items(&*k, "refine", pos, nrm, progress)
}

/// Leaves out, of each pair of points within [`DUPLICATE_EPS`] voxel of
/// each other, the later one (normals, the moved distance and `flag` kept
/// from the earlier); how many. Positions in kernel units; the pairs found
/// along the points sorted by x (a surface puts a few within any thin slab).
fn drop_duplicates<T: Send>(
    p: &mut Vec<[f32; 4]>,
    n: &mut Vec<[f32; 4]>,
    flag: &mut Vec<T>,
) -> usize {
    use rayon::prelude::*;
    let mut order: Vec<u32> = (0..p.len() as u32).collect();
    order.par_sort_unstable_by(|&a, &b| p[a as usize][0].total_cmp(&p[b as usize][0]));
    let mut keep = vec![true; p.len()];
    let eps2 = DUPLICATE_EPS * DUPLICATE_EPS;
    for (k, &a) in order.iter().enumerate() {
        let q = p[a as usize];
        for &b in order[k + 1..]
            .iter()
            .take_while(|&&b| p[b as usize][0] - q[0] <= DUPLICATE_EPS)
        {
            let r = p[b as usize];
            if (0..3).map(|c| (q[c] - r[c]).powi(2)).sum::<f32>() <= eps2 {
                keep[a.max(b) as usize] = false;
            }
        }
    }
    let before = p.len();
    for v in [&mut *p, &mut *n] {
        let mut k = keep.iter();
        v.retain(|_| *k.next().unwrap_or(&true));
    }
    let mut k = keep.iter();
    flag.retain(|_| *k.next().unwrap_or(&true));
    before - p.len()
}

/// Points nearer than this (voxels) to one kept are left out as duplicates:
/// a mirror-symmetric volume folds candidates either side of its plane onto
/// one point, bit for bit or within float rounding (the MNI template at iso
/// 90: 83 identical, 81 more pairs 7.6e-6 voxel apart).
const DUPLICATE_EPS: f32 = 1e-3;

/// Keeps the valid items (`nrm.w == 1`): positions, normals and moved distances.
fn compact(mut p: Vec<[f32; 4]>, mut n: Vec<[f32; 4]>) -> (Vec<[f32; 4]>, Vec<[f32; 4]>) {
    // in place: no second pair of arrays grown point by point
    p = kept_sources(p, &n);
    n.retain(|m| m[3] == 1.0);
    (p, n)
}

/// The entries of `src` (indices of the candidates) whose point `n` keeps
/// (`n[3] == 1`), in order: what [`compact`] keeps of the same points.
fn kept_sources<T>(mut src: Vec<T>, n: &[[f32; 4]]) -> Vec<T> {
    let mut valid = n.iter().map(|m| m[3] == 1.0);
    src.retain(|_| valid.next().unwrap_or(false));
    src
}

/// Most iterations any stage accepts (`--iters`, `--corr-iters`,
/// `--iterations`): every stage converges in a handful, and a count of 10^9
/// would run for ever.
pub const MAX_ITERATIONS: u32 = 64;

/// Refuses an iteration count outside `1..=MAX_ITERATIONS`; `what` names the option.
pub fn check_iterations(what: &str, n: u32) -> Result<(), String> {
    if (1..=MAX_ITERATIONS).contains(&n) {
        Ok(())
    } else {
        Err(format!("{what} {n} must lie in 1..={MAX_ITERATIONS}"))
    }
}

/// Refuses a volume whose output points float32 cannot hold: world
/// coordinates beyond its range, or so far from 0 that neighbouring floats
/// there lie more than h/16 apart (e.g. origin 1e6 with spacing 1e-3: 0.0625
/// apart for h = 0.002). The kernels work relative to the origin in voxel
/// units, so only the f32 world coordinates of the results limit this.
fn check_output_precision(vol: &dyn VolumeSource, h: f64) -> Result<(), ExtractError> {
    let (o, d, sp) = (vol.origin(), vol.dims(), vol.spacing());
    let far = (0..3)
        .map(|a| {
            let end = o[a] + d[a].saturating_sub(1) as f64 * sp[a];
            o[a].abs().max(end.abs())
        })
        .fold(0.0f64, f64::max);
    check_f32_precision(far, h).map_err(ExtractError::Scale)
}

/// Refuses world coordinates up to `far` from 0 that float32 cannot hold to
/// h/16 (or at all). Shared with the cloud pipelines.
pub fn check_f32_precision(far: f64, h: f64) -> Result<(), String> {
    if !(far < f32::MAX as f64 / 2.0) {
        return Err(format!(
            "world coordinates up to {far:e} exceed the float32 range of the points"
        ));
    }
    let x = far as f32;
    let ulp = (f32::from_bits(x.to_bits() + 1) - x) as f64;
    if ulp > h / 16.0 {
        return Err(format!(
            "the data lie up to {far:e} from the origin, where float32 coordinates are \
             {ulp:e} apart: more than h/16 ({:e}); translate the data nearer the origin, \
             or remove far outliers",
            h / 16.0
        ));
    }
    Ok(())
}

/// The value band's default weight width `k` (and `tau`): 15% of the
/// signal's range ([`VolumeSource::signal_range`], which noise does not
/// widen), or of `range()` (min, max) where the signal has none.
pub fn value_band_k(vol: &dyn VolumeSource, range: impl FnOnce() -> (f32, f32)) -> f64 {
    let signal = vol
        .signal_range()
        .map(|(lo, hi)| (hi - lo) as f64)
        .filter(|&s| s > 0.0);
    0.15 * signal.unwrap_or_else(|| {
        let (min, max) = range();
        (max - min) as f64
    })
}

/// The parameters after defaults. `Params` are in voxel units (world /
/// [`Volume::voxel_unit`], spacings near 1), as the kernels and
/// [`weights::compute`] see them; the four lengths returned (h, rho, k,
/// tau) are in world units (k and tau in value units).
pub fn resolve(
    vol: &dyn VolumeSource,
    opts: &ExtractOptions,
) -> Result<(Params, Surface, [f64; 4]), ExtractError> {
    if !vol.spacing().iter().all(|s| s.is_normal() && *s > 0.0) {
        return Err(ExtractError::BadVolume(format!(
            "spacing {:?} must be positive and finite",
            vol.spacing()
        )));
    }
    if !vol.origin().iter().all(|o| o.is_finite()) {
        return Err(ExtractError::BadVolume(format!(
            "origin {:?} must be finite",
            vol.origin()
        )));
    }
    let (min, max) = vol.value_range().ok_or(ExtractError::NoData)?;
    // the kernels work in voxel units (Decision: scale invariance)
    let vox = vol.voxel_unit();
    let ks = vol.kernel_spacing();
    if !(vox.is_normal() && ks.iter().all(|s| s.is_normal())) {
        return Err(ExtractError::Scale(format!(
            "spacing {:?} is too anisotropic for float32 voxel units",
            vol.spacing()
        )));
    }
    let to_vox = |x: f64| if opts.world_units { x / vox } else { x };
    let hk = opts.h.map(to_vox).unwrap_or(2.0);
    let rk = opts.radius.map(to_vox).unwrap_or(2.0 * hk);
    let (h, rho) = (hk * vox, rk * vox);
    if !(hk > 0.0 && (hk as f32).is_normal() && rk > 0.0 && (rk as f32).is_normal()) {
        return Err(ExtractError::BadOption {
            option: "h",
            msg: format!("h ({h}) and radius ({rho}) must be positive"),
        });
    }
    // a ball of radius rho below a voxel holds no neighbours; one far beyond
    // 32 voxels makes every candidate read ~140,000 voxels (hours of work)
    let ks_min = ks.iter().cloned().fold(f32::INFINITY, f32::min) as f64;
    if rk < ks_min {
        return Err(ExtractError::BadOption {
            option: "radius",
            msg: format!(
                "radius {rho} (h {h}) is below one voxel spacing: no neighbours; give --h of at least {:.3} voxel",
                0.5 * ks_min
            ),
        });
    }
    if rk > MAX_RADIUS_VOXELS {
        return Err(ExtractError::BadOption {
            option: "radius",
            msg: format!(
                "radius {:.1} voxels (h {:.1}) exceeds {MAX_RADIUS_VOXELS} voxels: every candidate would read about {:.0} voxels; give a smaller --h or --radius",
                rk,
                hk,
                4.19 * rk * rk * rk
            ),
        });
    }
    check_output_precision(vol, h)?;
    check_iterations("predictor iterations", opts.pred_iters)
        .map_err(ExtractError::option("pred_iters"))?;
    // a corrector with no iteration would only refit the predictor's polynomial
    if opts.stage == Stage::Corrector {
        check_iterations("corrector iterations", opts.corr_iters)
            .map_err(ExtractError::option("corr_iters"))?;
    }
    if !(0.0..=1.0).contains(&opts.a1) {
        return Err(ExtractError::BadOption {
            option: "a1",
            msg: format!("--a1 {} must lie in [0, 1]", opts.a1),
        });
    }
    // gradients and moments sum tens of samples' differences in float32
    let largest = min.abs().max(max.abs());
    if !(largest <= MAX_ABS_VALUE) {
        return Err(ExtractError::ValuesTooLarge { largest });
    }
    let (surface, k, tau) = match (opts.surface, opts.band) {
        (SurfaceOpt::Iso(v), Band::Distance) => {
            if !(v > min as f64 && v < max as f64) {
                return Err(ExtractError::IsoOutsideRange { value: v, min, max });
            }
            let (k, tau) = distance_band(opts, to_vox)?;
            (
                Surface::IsoDistance {
                    value: v as f32,
                    k: k as f32,
                    tau: tau as f32,
                    // a band asked for by its width is that band
                    edges: opts.tau.is_none(),
                },
                k,
                tau,
            )
        }
        (SurfaceOpt::Gradient(t), Band::Distance) => {
            let thr = gradient_threshold(t)?;
            let (k, band) = distance_band(opts, to_vox)?;
            (
                Surface::GradientRidge {
                    tau: thr as f32,
                    k: k as f32,
                    band: band as f32,
                },
                k,
                band,
            )
        }
        (SurfaceOpt::Iso(v), Band::Value) => {
            if !(v > min as f64 && v < max as f64) {
                return Err(ExtractError::IsoOutsideRange { value: v, min, max });
            }
            let k = opts.k.unwrap_or_else(|| value_band_k(vol, || (min, max)));
            let tau = opts.tau.unwrap_or(k);
            if !(k > 0.0) || !(tau > 0.0) {
                return Err(ExtractError::BadOption {
                    option: "k",
                    msg: format!("k ({k}) and tau ({tau}) must be positive"),
                });
            }
            // the weights are exp(-(v - f)^2 / k^2) in float32
            let k2 = (k as f32) * (k as f32);
            if !(k2.is_normal() && k2.is_finite() && (tau as f32).is_finite()) {
                return Err(ExtractError::Scale(format!(
                    "k ({k}) squared is outside the float32 range of the weights; rescale the values"
                )));
            }
            (
                Surface::Iso {
                    value: v as f32,
                    k: k as f32,
                    tau: tau as f32,
                },
                k,
                tau,
            )
        }
        (SurfaceOpt::Gradient(t), Band::Value) => {
            let tau = gradient_threshold(t)?;
            (Surface::Gradient { tau: tau as f32 }, 0.0, tau)
        }
    };
    let dims = vol.dims();
    let params = Params {
        dims: [dims[0] as i32, dims[1] as i32, dims[2] as i32, 0],
        spacing: [ks[0], ks[1], ks[2], 0.0],
        h: hk as f32,
        // shrunk by 5e-6 (relative) so that voxels at exactly rho, which the
        // lattice makes common, are outside at every scale, not by rounding
        rho: (rk * (1.0 - 5e-6)) as f32,
        a1: opts.a1 as f32,
        b: (0.75 * hk) as f32,
        eps_t: (1e-4 * hk) as f32,
        pred_iters: opts.pred_iters as i32,
        corr_iters: opts.corr_iters as i32,
        min_neighbours: 8,
    };
    Ok((params, surface, [h, rho, k, tau]))
}

/// The largest neighbourhood radius, in voxels (the default is 4): a ball
/// of 32 voxels holds about 137,000 of them for every candidate.
pub const MAX_RADIUS_VOXELS: f64 = 32.0;

/// The gradient mode's threshold on q2, default 0.5.
fn gradient_threshold(t: Option<f64>) -> Result<f64, ExtractError> {
    let tau = t.unwrap_or(0.5);
    if !(0.0..1.0).contains(&tau) {
        return Err(ExtractError::BadOption {
            option: "threshold",
            msg: format!("--threshold {tau} must lie in [0, 1)"),
        });
    }
    Ok(tau)
}

/// The distance band's weight width `k` and half-width `tau`, in voxels
/// (`to_vox` maps world lengths when `--world` is set): 1 and 1 by default,
/// a band about two voxels thick.
fn distance_band(
    opts: &ExtractOptions,
    to_vox: impl Fn(f64) -> f64,
) -> Result<(f64, f64), ExtractError> {
    let k = opts.k.map(&to_vox).unwrap_or(1.0);
    let tau = opts.tau.map(&to_vox).unwrap_or(1.0);
    if !(k > 0.0 && k.is_finite() && tau > 0.0 && tau.is_finite()) {
        return Err(ExtractError::BadOption {
            option: "k",
            msg: format!("k ({k}) and tau ({tau}) must be positive voxel distances"),
        });
    }
    Ok((k, tau))
}

/// One z slab: the slices whose candidates it projects (`core`) and the
/// slices it uploads (`slab`: the core plus a halo that holds every voxel
/// the kernels may read for those candidates).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Brick {
    pub core: (usize, usize),
    pub slab: (usize, usize),
}

/// Splits the volume into z slabs whose weights fit the memory limit
/// (`params` from [`resolve`], in voxel units).
pub fn plan_bricks(
    vol: &dyn VolumeSource,
    params: &Params,
    backend: &Backend,
    max_memory: Option<u64>,
) -> Result<Vec<Brick>, ExtractError> {
    let nz = vol.dims()[2];
    plan_bricks_for(
        vol,
        params,
        backend,
        max_memory,
        stage_reach(params),
        4.0,
        (0, nz),
    )
}

/// How far from a candidate the predictor and corrector read (kernel
/// units): every voxel lies within `2 rho + b` of it (see predictor.cl).
fn stage_reach(params: &Params) -> f64 {
    2.0 * params.rho as f64 + params.b as f64
}

/// [`plan_bricks`] for stages that read up to `reach` (kernel units) from a
/// candidate and keep `bytes` per voxel on the device.
fn plan_bricks_for(
    vol: &dyn VolumeSource,
    params: &Params,
    backend: &Backend,
    max_memory: Option<u64>,
    reach: f64,
    bytes: f64,
    range: (usize, usize),
) -> Result<Vec<Brick>, ExtractError> {
    let limit = max_memory.or(backend.brick_memory());
    let halo = (reach / params.spacing[2] as f64).ceil() as usize + 1;
    // no slab reaches below the range's start: the slices that hold samples
    // start there (a placed slab's; the absent ones are missing, so reading
    // them or not gives the same bits)
    let mut plan = plan_slabs(vol.dims(), range, limit, halo, bytes, 1)?;
    for b in &mut plan {
        b.slab.0 = b.slab.0.max(range.0);
    }
    Ok(plan)
}

/// [`plan_slabs`]' refusal of a slab the limit does not hold, told what the
/// slab is and the `max_memory` that holds one of `need` bytes.
fn slab_refusal(
    what: &'static str,
    least: impl Fn(u64) -> u64,
) -> impl Fn(ExtractError) -> ExtractError {
    move |e| match e {
        ExtractError::BrickTooLarge {
            need, halo, limit, ..
        } => ExtractError::BrickTooLarge {
            what,
            need,
            halo,
            limit,
            least: least(need),
        },
        e => e,
    }
}

/// Splits the slices `range` of a `dims` volume into z slabs of at most
/// `limit` bytes at `bytes` per voxel, each a core and `halo` slices either
/// side (fewer at the volume's ends), cores a multiple of `align` slices
/// long (the last one excepted) from `range.0` on; one slab when the range
/// fits or there is no limit.
fn plan_slabs(
    dims: [usize; 3],
    range: (usize, usize),
    limit: Option<u64>,
    halo: usize,
    bytes: f64,
    align: usize,
) -> Result<Vec<Brick>, ExtractError> {
    let nz = dims[2];
    let (z0, z1) = (range.0.min(nz), range.1.min(nz));
    let plane = (dims[0] * dims[1]) as u64;
    let slab_bytes = |slices: usize| (slices as f64 * plane as f64 * bytes).ceil() as u64;
    let span = |a: usize, b: usize| Brick {
        core: (a, b),
        slab: (a.saturating_sub(halo), (b + halo).min(nz)),
    };
    let whole = span(z0, z1);
    let Some(limit) = limit else {
        return Ok(vec![whole]);
    };
    if slab_bytes(whole.slab.1 - whole.slab.0) <= limit {
        return Ok(vec![whole]);
    }
    let slices = (limit as f64 / (bytes * plane as f64)).floor() as usize;
    if slices < 2 * halo + align {
        let need = slab_bytes(2 * halo + align);
        return Err(ExtractError::BrickTooLarge {
            what: "brick",
            need,
            halo,
            limit,
            least: need,
        });
    }
    let core = (slices - 2 * halo) / align * align;
    let mut out = Vec::new();
    let mut k = z0;
    while k < z1 {
        let end = (k + core).min(z1);
        out.push(span(k, end));
        k = end;
    }
    Ok(out)
}

/// Bytes a brick takes per candidate: its copy of the compacted
/// candidates (16), each stage's outputs and their compaction (4 x 32), the
/// points handed on (36).
const BRICK_BYTES_PER_CANDIDATE: f64 = 180.0;

/// Bytes per voxel the weights sweep holds for a slab: its float32 values,
/// their weights, and the gradient modes' `|grad f|`.
const SWEEP_BYTES: f64 = 12.0;

/// What the weights sweep gives: the candidates (positions and first
/// normals in voxel order, compacted into cells) and, when asked, the
/// refinement's noise samples at every candidate.
struct Sweep {
    pos: Vec<[f32; 4]>,
    nrm: Vec<[f32; 4]>,
    cands: Candidates,
    zero_gradient: usize,
    no_crossing: usize,
    edge_voxels: usize,
    noise: Vec<NoiseSample>,
    slabs: usize,
}

/// Weights the volume z slab by z slab (one slab when it fits `max_memory`,
/// or without a limit) and keeps only its candidates, so that no weight
/// volume of the whole exists; the result is the whole volume's, bit for
/// bit, whatever the slabs.
fn sweep_weights(
    vol: &dyn VolumeSource,
    params: &Params,
    surface: Surface,
    max_memory: Option<u64>,
    noise: bool,
    given_grad_max: Option<f32>,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<Sweep, ExtractError> {
    let dims = vol.dims();
    let halo = weights::slab_halo(params.spacing[2]);
    // slices whose weights' halo holds no sample (below a placed slab's
    // first, `VolumeSource::data_start`) have no candidates: not swept
    let bz = pss_core::candidates::BZ as usize;
    let start = vol.data_start().saturating_sub(halo) / bz * bz;
    // the noise samples' curvature probes read a ball around each candidate
    let ks = [0, 1, 2].map(|a| params.spacing[a]);
    let probe_of = match surface {
        Surface::Iso { value, .. } | Surface::IsoDistance { value, .. } if noise => {
            value_scale(vol, value).ok().map(|inv| (value, inv))
        }
        _ => None,
    };
    let read_halo = if probe_of.is_some() {
        halo.max(kappa_probe_halo(ks))
    } else {
        halo
    };
    let plan = plan_slabs(
        dims,
        (start, dims[2]),
        max_memory,
        read_halo,
        SWEEP_BYTES,
        bz,
    )?;
    let local = |b: &Brick| (b.core.0 - b.slab.0, b.core.1 - b.slab.0);
    // the gradient modes normalise by the largest gradient of the whole
    let grad_max = match surface {
        Surface::Gradient { .. } | Surface::GradientRidge { .. } if given_grad_max.is_some() => {
            given_grad_max
        }
        Surface::Gradient { .. } | Surface::GradientRidge { .. } if plan.len() > 1 => Some(
            plan.iter()
                .map(|b| weights::gradient_max(&vol.slab(b.slab.0, b.slab.1), local(b)))
                .fold(0.0f32, f32::max),
        ),
        _ => None,
    };
    let mut builder = CandidatesBuilder::new(params);
    builder.skip(start);
    let mut out = Sweep {
        pos: Vec::new(),
        nrm: Vec::new(),
        cands: Candidates::default(),
        zero_gradient: 0,
        no_crossing: 0,
        edge_voxels: 0,
        noise: Vec::new(),
        slabs: plan.len(),
    };
    let nz = dims[2];
    for b in &plan {
        let slab = vol.slab(b.slab.0, b.slab.1);
        let frame = weights::SlabFrame {
            at: b.slab.0,
            core: local(b),
            grad_max,
        };
        let len = b.core.1 - b.core.0;
        let tell = |s: &str, k: usize, n: usize| {
            progress(s, b.core.0 + (k * len).checked_div(n).unwrap_or(len), nz)
        };
        let w = weights::compute_slab(&slab, surface, frame, &tell);
        builder.add(&w.w, b.core.0, b.core.1);
        if noise {
            use rayon::prelude::*;
            let at = out.noise.len();
            let probe =
                probe_of.map(|(iso, inv)| KappaProbe::new(&slab, b.slab.0, params, iso, inv));
            out.noise.resize(at + w.pos.len(), [0.0; 3]);
            out.noise[at..]
                .par_iter_mut()
                .zip(&w.pos)
                .for_each(|(s, q)| {
                    *s = noise_sample(&slab, b.slab.0, nz, q, params, probe.as_ref())
                });
        }
        if out.pos.is_empty() {
            // the first (often the only) slab's arrays, moved
            out.pos = w.pos;
            out.nrm = w.nrm;
        } else {
            out.pos.extend_from_slice(&w.pos);
            out.nrm.extend_from_slice(&w.nrm);
        }
        out.zero_gradient += w.zero_gradient;
        out.no_crossing += w.no_crossing;
        out.edge_voxels += w.edge_voxels;
    }
    out.cands = builder.finish();
    Ok(out)
}

/// A point's splat radius (world units): 0.75 of the coarsest spacing that
/// lies along its surface (`s_a sqrt(1 - n_a^2)` over the axes, the voxel
/// unit at least), so that thick slices leave no gaps between the points of
/// a surface that crosses them, while a surface along the slices keeps the
/// voxel unit's disc; on isotropic voxels 0.75 of the spacing, as before.
fn splat_radius(spacing: [f64; 3], unit: f64, n: &[f32; 4]) -> f32 {
    let along = (0..3)
        .map(|a| spacing[a] * (1.0 - (n[a] as f64).powi(2)).max(0.0).sqrt())
        .fold(unit, f64::max);
    (0.75 * along) as f32
}

/// Extracts the point set surface of `vol`, collecting the points.
pub fn extract(
    vol: &dyn VolumeSource,
    opts: &ExtractOptions,
    backend: &Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<Extraction, ExtractError> {
    let mut points = PointSet::default();
    let stats = extract_each(vol, opts, backend, progress, &mut |b: PointSet| {
        points.extend(b);
        Ok(())
    })?;
    Ok(Extraction { points, stats })
}

/// Extracts the point set surface of `vol`, handing the points of each brick
/// to `emit` as soon as they are projected (in candidate order), so that
/// large volumes stream to their outputs.
pub fn extract_each(
    vol: &dyn VolumeSource,
    opts: &ExtractOptions,
    backend: &Backend,
    progress: &dyn Fn(&str, usize, usize),
    emit: &mut dyn FnMut(PointSet) -> Result<(), ExtractError>,
) -> Result<Stats, ExtractError> {
    if vol.dims().iter().any(|&d| d > i32::MAX as usize) {
        return Err(ExtractError::BadVolume("volume dims exceed 2^31".into()));
    }
    let (params, surface, [h, rho, k, tau]) = resolve(vol, opts)?;
    let mut stats = Stats {
        dims: vol.dims(),
        spacing: vol.spacing(),
        voxels: vol.voxels(),
        missing_voxels: vol.missing_count(),
        h,
        rho,
        band: Some(opts.band),
        k,
        tau,
        eps: 1e-3 * h,
        stage: Some(match (opts.refine, opts.stage) {
            (Some(_), _) => "refine",
            (None, Stage::Predictor) => "predictor",
            (None, Stage::Corrector) => "corrector",
        }),
        backend: backend.kind().into(),
        device: backend.device(),
        ..Default::default()
    };

    let t = Instant::now();
    // the refinement's width from the noise at the candidates, unless given
    let noise = opts
        .refine
        .is_some_and(|r| r.h.is_none() || (r.edge && r.edge_h.is_none()))
        && matches!(surface, Surface::Iso { .. } | Surface::IsoDistance { .. });
    // the kernels read the candidates compacted into cells (counted with the weights)
    let wts = sweep_weights(
        vol,
        &params,
        surface,
        opts.max_memory.map(|m| m / 2),
        noise,
        opts.gradient_max,
        progress,
    )
    // (they take half the limit)
    .map_err(slab_refusal("weight slab", |need| 2 * need))?;
    let cands = &wts.cands;
    stats.seconds.weights = t.elapsed().as_secs_f64();
    stats.candidates = wts.pos.len();
    stats.zero_gradient = wts.zero_gradient;
    stats.no_crossing = wts.no_crossing;
    stats.edge_voxels = wts.edge_voxels;
    if wts.pos.is_empty() {
        return Err(ExtractError::NoCandidates);
    }

    // (every candidate's sample: a median over a set, so slabs that each
    // measure their own candidates give the whole's widths, `noise_samples`)
    let refine = refine_params(vol, opts, &params, surface, || {
        width_from_noise(&wts.noise, vol.kernel_spacing())
    })?;
    // what the bricks may take: the limit less the candidates held meanwhile
    stats.weight_slabs = wts.slabs;
    stats.candidate_bytes = (wts.pos.len() * 32 + wts.noise.len() * 12 + cands.bytes()) as u64;
    let candidate_bytes = stats.candidate_bytes;
    let brick_memory = match opts.max_memory {
        Some(m) if m <= stats.candidate_bytes => {
            return Err(ExtractError::CandidatesTooLarge {
                bytes: stats.candidate_bytes,
                limit: m,
            })
        }
        Some(m) => Some(m - stats.candidate_bytes),
        None => None,
    };
    // each brick's candidates' copy, outputs and points, spread over its voxels
    let [nx, ny, nz] = vol.dims();
    let held = (nx * ny * (nz - vol.data_start().min(nz))).max(1);
    let per_voxel = BRICK_BYTES_PER_CANDIDATE * wts.pos.len() as f64 / held as f64;
    // the bricks start at the first slice that holds samples, and a whole
    // volume's one brick stays borrowed
    let sz = params.spacing[2] as f64;
    let k_of = |q: &[f32; 4]| (q[2] as f64 / sz).round() as usize;
    let bricks_range = (vol.data_start().min(nz), nz);
    let plan = match &refine {
        None => {
            let reach = stage_reach(&params);
            plan_bricks_for(
                vol,
                &params,
                backend,
                brick_memory,
                reach,
                4.0 + per_voxel,
                bricks_range,
            )
        }
        // the refinement reads 2 h_r around points up to rho + b + 2 h_r from
        // their candidate, and keeps the values (on the host and the device)
        Some(r) => {
            // (and the step fit reads its window around the refined point)
            let edge_reach = EDGE_NORMAL.max(EDGE_QMAX.sqrt() * r.edge.ht);
            let reach = (2.0 * params.rho + params.b)
                .max(params.rho + params.b + 2.0 * r.params.rho)
                .max(params.rho + params.b + r.params.rho + edge_reach);
            plan_bricks_for(
                vol,
                &params,
                backend,
                brick_memory,
                reach as f64,
                8.0 + per_voxel,
                bricks_range,
            )
        }
    }
    // (they take what the candidates leave)
    .map_err(slab_refusal("brick", |need| need + candidate_bytes))?;
    if let Some(r) = &refine {
        stats.refine_h = Some(r.params.h as f64 * vol.voxel_unit());
        stats.edge_h = (r.edge.ht > 0.0).then(|| r.edge.ht as f64 * vol.voxel_unit());
        stats.noise_to_slope = r.noise_to_slope;
    }
    stats.bricks = plan.len();
    // the kernels' positions are in voxel units relative to the origin
    let unit = vol.voxel_unit();
    let eps = (1e-3 * params.h as f64) as f32;
    let o = vol.origin();
    for &Brick { core, slab } in &plan {
        // candidates are in voxel order, so a core's are one contiguous run
        let first = wts.pos.partition_point(|q| k_of(q) < core.0);
        let last = wts.pos.partition_point(|q| k_of(q) < core.1);
        if first == last {
            continue;
        }
        // positions stay global and a brick holds the candidate bundles that
        // overlap its slab (a range of the whole volume's), so a brick
        // computes with the same floats, in the same order, as the whole
        // volume and gives the same bits
        let (pos, nrm) = (&wts.pos[first..last], &wts.nrm[first..last]);
        // one brick for the whole volume: its candidates, not a copy
        let whole = plan.len() == 1;
        let w = if whole {
            std::borrow::Cow::Borrowed(cands)
        } else {
            std::borrow::Cow::Owned(cands.brick(slab))
        };
        let w = &*w;
        let mut bp = params;
        bp.dims[2] = (slab.1 - slab.0) as i32;
        bp.dims[3] = slab.0 as i32;
        let (predictor, corrector) = backend.items().volume(&bp, w)?;
        let t = Instant::now();
        let (pp, pn) = run_items(&*predictor, "predictor", pos, nrm, progress)?;
        // which candidate each point comes from (the refinement's second start)
        let mut src = kept_sources((0..pos.len() as u32).collect(), &pn);
        let (mut bpp, mut bpn) = compact(pp, pn);
        stats.seconds.predictor += t.elapsed().as_secs_f64();
        stats.dropped_predictor += pos.len() - bpp.len();
        stats.moved_predictor += bpp.iter().filter(|q| q[3] > eps).count();
        if opts.stage == Stage::Corrector {
            let t = Instant::now();
            let before = bpp.len();
            let (cp, cn) = run_items(&*corrector, "corrector", &bpp, &bpn, progress)?;
            src = kept_sources(src, &cn);
            (bpp, bpn) = compact(cp, cn);
            stats.seconds.corrector += t.elapsed().as_secs_f64();
            stats.dropped_corrector += before - bpp.len();
            stats.moved_corrector += bpp.iter().filter(|q| q[3] > eps).count();
        }
        if let Some(r) = &refine {
            let t = Instant::now();
            // the brick's dims
            let mut rb = *r;
            rb.params.dims = bp.dims;
            let v = vol.slab(slab.0, slab.1);
            let (mut unrefined, stepped);
            // a failed point's candidate voxel
            let candidate = |i: usize| pos[src[i] as usize];
            (bpp, bpn, unrefined, stepped) = run_refine(
                backend,
                &rb,
                vol.dims(),
                &v.data,
                &bpp,
                &bpn,
                Some(&candidate),
                progress,
            )?;
            stats.duplicates += drop_duplicates(&mut bpp, &mut bpn, &mut unrefined);
            stats.seconds.refine += t.elapsed().as_secs_f64();
            stats.unrefined += unrefined
                .iter()
                .filter(|&&u| u == Placed::Unrefined)
                .count();
            stats.off_sheet += unrefined.iter().filter(|&&u| u == Placed::OffSheet).count();
            stats.edge_fitted += stepped;
            stats.moved_refine += bpp.iter().filter(|q| q[3] > eps).count();
        }
        stats.output_points += bpp.len();
        emit(PointSet {
            pos: bpp
                .iter()
                .map(|q| [0, 1, 2].map(|a| (o[a] + q[a] as f64 * unit) as f32))
                .collect(),
            nrm: bpn.iter().map(|m| [m[0], m[1], m[2]]).collect(),
            radius: bpn
                .iter()
                .map(|m| splat_radius(vol.spacing(), unit, m))
                .collect(),
            quality: bpp.iter().map(|q| (q[3] as f64 * unit) as f32).collect(),
            color: vec![pss_core::DEFAULT_COLOR; bpp.len()],
        })?;
    }
    stats.dropped = stats.dropped_predictor + stats.dropped_corrector + stats.duplicates;
    if stats.output_points == 0 && vol.dims().iter().any(|&d| d < 4) {
        return Err(ExtractError::TooSmall {
            candidates: stats.candidates,
            dims: vol.dims(),
        });
    }
    if stats.output_points == 0 {
        return Err(ExtractError::AllDropped {
            candidates: stats.candidates,
            predictor: stats.dropped_predictor,
            corrector: stats.dropped_corrector,
        });
    }

    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::splat_radius;

    /// On isotropic voxels 0.75 of the spacing whatever the normal; on thick
    /// slices a surface that crosses them (normal in the slices' plane) gets
    /// 0.75 of the slice distance, one along the slices the voxel unit's.
    #[test]
    fn splats_cover_thick_slices() {
        let n = |x: f32, y: f32, z: f32| {
            let l = (x * x + y * y + z * z).sqrt();
            [x / l, y / l, z / l, 1.0]
        };
        for m in [n(1.0, 0.0, 0.0), n(0.0, 0.0, 1.0), n(1.0, 1.0, 1.0)] {
            assert_eq!(splat_radius([2.0; 3], 2.0, &m), 1.5);
        }
        let (sp, unit) = ([0.5, 0.5, 2.0], (0.5f64 * 0.5 * 2.0).cbrt());
        assert_eq!(splat_radius(sp, unit, &n(1.0, 0.0, 0.0)), 1.5);
        assert_eq!(
            splat_radius(sp, unit, &n(0.0, 0.0, 1.0)),
            (0.75 * unit) as f32
        );
        let r = splat_radius(sp, unit, &n(0.0, 1.0, 1.0));
        assert!(
            (r - (0.75 * 2.0 * 0.5f64.sqrt()) as f32).abs() < 1e-6,
            "{r}"
        );
    }
}
