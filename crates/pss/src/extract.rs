use crate::Backend;
use pss_cl::stages::{VolumeStages, CHUNK};
use pss_cl::ClError;
use pss_core::weights::{self, Surface};
use pss_core::{cpu, Params, PointSet, Volume};
use serde::Serialize;
use std::time::Instant;

/// Which surface, as the user gave it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SurfaceOpt {
    Iso(f64),
    /// Gradient magnitude; the threshold on q2 defaults to 0.5.
    Gradient(Option<f64>),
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
    /// Iso weight width in value units; default 15% of the value range.
    pub k: Option<f64>,
    /// Candidate band in value units (iso); default k.
    pub tau: Option<f64>,
    /// Corrector weight mix; default 0.5.
    pub a1: f64,
    /// Predictor iterations; default 4.
    pub pred_iters: u32,
    /// Corrector iterations; default 3.
    pub corr_iters: u32,
    /// `h` and `radius` are in world units.
    pub world_units: bool,
}

impl ExtractOptions {
    pub fn iso(v: f64) -> ExtractOptions {
        ExtractOptions {
            surface: SurfaceOpt::Iso(v),
            stage: Stage::Corrector,
            h: None,
            radius: None,
            k: None,
            tau: None,
            a1: 0.5,
            pred_iters: 4,
            corr_iters: 3,
            world_units: false,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ExtractError {
    #[error("iso-value {value} is outside the data range [{min}, {max}]")]
    IsoOutsideRange { value: f64, min: f32, max: f32 },
    #[error("the volume has no finite samples")]
    NoData,
    #[error("no candidate voxels found (try another --iso, a wider --tau, or a lower --threshold)")]
    NoCandidates,
    #[error("{0}")]
    BadOption(String),
    #[error(transparent)]
    Cl(#[from] ClError),
}

impl ExtractError {
    /// Errors caused by the input or the options (exit code 2).
    pub fn is_user_error(&self) -> bool {
        !matches!(self, ExtractError::Cl(_))
    }
}

/// Seconds per stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Seconds {
    pub read: f64,
    pub weights: f64,
    pub predictor: f64,
    pub corrector: f64,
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
    pub dropped_predictor: usize,
    pub dropped_corrector: usize,
    pub dropped: usize,
    pub output_points: usize,
    /// Movement threshold for the two counts below (1e-3 h, world units).
    pub eps: f64,
    pub moved_predictor: usize,
    pub moved_corrector: usize,
    pub h: f64,
    pub rho: f64,
    pub k: f64,
    pub tau: f64,
    pub stage: Option<Stage>,
    pub seconds: Seconds,
    pub backend: String,
    pub device: String,
}

/// Points and statistics of one extraction.
pub struct Extraction {
    pub points: PointSet,
    pub stats: Stats,
}

/// Runs one stage over all items in chunks, on the backend.
fn run_stage(
    backend: &Backend,
    stages: Option<&VolumeStages>,
    which: Stage,
    w: &[f32],
    params: &Params,
    pos: &[[f32; 4]],
    nrm: &[[f32; 4]],
    progress: &dyn Fn(&str, usize, usize),
) -> Result<(Vec<[f32; 4]>, Vec<[f32; 4]>), ClError> {
    let n = pos.len();
    let mut out_p = vec![[0f32; 4]; n];
    let mut out_n = vec![[0f32; 4]; n];
    let label = match which {
        Stage::Predictor => "predictor",
        Stage::Corrector => "corrector",
    };
    let mut done = 0;
    while done < n {
        let end = (done + CHUNK).min(n);
        let r = done..end;
        match (backend, stages) {
            (Backend::OpenCl(_), Some(s)) => match which {
                Stage::Predictor => s.predictor(&pos[r.clone()], &nrm[r.clone()], &mut out_p[r.clone()], &mut out_n[r])?,
                Stage::Corrector => s.corrector(&pos[r.clone()], &nrm[r.clone()], &mut out_p[r.clone()], &mut out_n[r])?,
            },
            _ => match which {
                Stage::Predictor => {
                    cpu::predictor(w, params, &pos[r.clone()], &nrm[r.clone()], &mut out_p[r.clone()], &mut out_n[r])
                }
                Stage::Corrector => {
                    cpu::corrector(w, params, &pos[r.clone()], &nrm[r.clone()], &mut out_p[r.clone()], &mut out_n[r])
                }
            },
        }
        done = end;
        progress(label, done, n);
    }
    Ok((out_p, out_n))
}

/// Keeps the valid items (`nrm.w == 1`): positions, normals and moved distances.
fn compact(p: Vec<[f32; 4]>, n: Vec<[f32; 4]>) -> (Vec<[f32; 4]>, Vec<[f32; 4]>) {
    p.into_iter().zip(n).filter(|(_, n)| n[3] == 1.0).unzip()
}

/// The parameters after defaults, in world units.
pub fn resolve(vol: &Volume, opts: &ExtractOptions) -> Result<(Params, Surface, [f64; 4]), ExtractError> {
    let (min, max) = vol.value_range().ok_or(ExtractError::NoData)?;
    let range = (max - min) as f64;
    let vox = (vol.spacing[0] * vol.spacing[1] * vol.spacing[2]).cbrt();
    let unit = if opts.world_units { 1.0 } else { vox };
    let h = opts.h.map(|h| h * unit).unwrap_or(2.0 * vox);
    let rho = opts.radius.map(|r| r * unit).unwrap_or(2.0 * h);
    if !(h > 0.0) || !h.is_finite() || !(rho > 0.0) || !rho.is_finite() {
        return Err(ExtractError::BadOption(format!("h ({h}) and radius ({rho}) must be positive")));
    }
    if !(0.0..=1.0).contains(&opts.a1) {
        return Err(ExtractError::BadOption(format!("--a1 {} must lie in [0, 1]", opts.a1)));
    }
    let (surface, k, tau) = match opts.surface {
        SurfaceOpt::Iso(v) => {
            if !(v > min as f64 && v < max as f64) {
                return Err(ExtractError::IsoOutsideRange { value: v, min, max });
            }
            let k = opts.k.unwrap_or(0.15 * range);
            let tau = opts.tau.unwrap_or(k);
            if !(k > 0.0) || !(tau > 0.0) {
                return Err(ExtractError::BadOption(format!("k ({k}) and tau ({tau}) must be positive")));
            }
            (Surface::Iso { value: v as f32, k: k as f32, tau: tau as f32 }, k, tau)
        }
        SurfaceOpt::Gradient(t) => {
            let tau = t.unwrap_or(0.5);
            if !(0.0..1.0).contains(&tau) {
                return Err(ExtractError::BadOption(format!("--threshold {tau} must lie in [0, 1)")));
            }
            (Surface::Gradient { tau: tau as f32 }, 0.0, tau)
        }
    };
    let params = Params {
        dims: [vol.dims[0] as i32, vol.dims[1] as i32, vol.dims[2] as i32, 0],
        spacing: [vol.spacing[0] as f32, vol.spacing[1] as f32, vol.spacing[2] as f32, 0.0],
        h: h as f32,
        // shrunk by 5e-6 (relative) so that voxels at exactly rho, which the
        // lattice makes common, are outside at every scale, not by rounding
        rho: (rho * (1.0 - 5e-6)) as f32,
        a1: opts.a1 as f32,
        b: (0.75 * h) as f32,
        eps_t: (1e-4 * h) as f32,
        pred_iters: opts.pred_iters as i32,
        corr_iters: opts.corr_iters as i32,
        min_neighbours: 8,
    };
    Ok((params, surface, [h, rho, k, tau]))
}

/// Extracts the point set surface of `vol`.
pub fn extract(
    vol: &Volume,
    opts: &ExtractOptions,
    backend: &Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<Extraction, ExtractError> {
    if vol.dims.iter().any(|&d| d > i32::MAX as usize) {
        return Err(ExtractError::BadOption("volume dims exceed 2^31".into()));
    }
    let (params, surface, [h, rho, k, tau]) = resolve(vol, opts)?;
    let mut stats = Stats {
        dims: vol.dims,
        spacing: vol.spacing,
        voxels: vol.len(),
        missing_voxels: vol.missing_count(),
        h,
        rho,
        k,
        tau,
        eps: 1e-3 * h,
        stage: Some(opts.stage),
        backend: backend.kind().into(),
        device: backend.device(),
        ..Default::default()
    };

    let t = Instant::now();
    let wts = weights::compute(vol, surface);
    stats.seconds.weights = t.elapsed().as_secs_f64();
    stats.candidates = wts.pos.len();
    stats.zero_gradient = wts.zero_gradient;
    if wts.pos.is_empty() {
        return Err(ExtractError::NoCandidates);
    }

    let stages = match backend {
        Backend::OpenCl(rt) => Some(VolumeStages::new(rt, &params, &wts.w)?),
        Backend::Cpu => None,
    };
    let t = Instant::now();
    let (p, n) = run_stage(backend, stages.as_ref(), Stage::Predictor, &wts.w, &params, &wts.pos, &wts.nrm, progress)?;
    let (mut p, mut n) = compact(p, n);
    stats.seconds.predictor = t.elapsed().as_secs_f64();
    stats.dropped_predictor = wts.pos.len() - p.len();
    let eps = stats.eps as f32;
    stats.moved_predictor = p.iter().filter(|q| q[3] > eps).count();

    if opts.stage == Stage::Corrector {
        let t = Instant::now();
        let before = p.len();
        let (cp, cn) = run_stage(backend, stages.as_ref(), Stage::Corrector, &wts.w, &params, &p, &n, progress)?;
        (p, n) = compact(cp, cn);
        stats.seconds.corrector = t.elapsed().as_secs_f64();
        stats.dropped_corrector = before - p.len();
        stats.moved_corrector = p.iter().filter(|q| q[3] > eps).count();
    }
    stats.dropped = stats.dropped_predictor + stats.dropped_corrector;
    stats.output_points = p.len();

    let unit = (vol.spacing[0] * vol.spacing[1] * vol.spacing[2]).cbrt();
    let o = vol.origin;
    let points = PointSet {
        pos: p.iter().map(|q| [0, 1, 2].map(|a| (o[a] + q[a] as f64) as f32)).collect(),
        nrm: n.iter().map(|m| [m[0], m[1], m[2]]).collect(),
        radius: vec![(0.75 * unit) as f32; p.len()],
        quality: p.iter().map(|q| q[3]).collect(),
    };
    Ok(Extraction { points, stats })
}
