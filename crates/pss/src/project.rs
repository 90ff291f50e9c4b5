//! `pss project`: every point of a cloud moved onto the cloud's PSS
//! (ALGORITHM.md section 6, steps 2-3 iterated), on the chosen backend, with
//! range queries on the uniform grid.

use crate::backend::run_items;
use crate::{Backend, Normalise};
use pss_cl::ClError;
use pss_core::grid::Grid;
use pss_core::{Cloud, CloudParams, PointSet};
use serde::Serialize;
use std::time::Instant;

/// Default `h` in mean sample spacings. ALGORITHM.md starts from 2; on a
/// noisy sphere (noise 0.4 spacing) 2 reduces the RMS distance 2.8x, 2.5
/// reduces it 3.6x and 3 by 4.4x (measured with `pss project`), so 2.5 keeps
/// features of 5 spacings while removing most noise.
pub const H_PER_SPACING: f64 = 2.5;

/// Fewest points a cloud needs for a surface.
pub const MIN_POINTS: usize = 10;

#[derive(Clone, Debug)]
pub struct ProjectOptions {
    /// Smoothing length in world units; default [`H_PER_SPACING`] x the mean sample spacing.
    pub h: Option<f64>,
    /// Range query radius in world units; default 2h.
    pub radius: Option<f64>,
    /// Projection iterations; default 2.
    pub iterations: u32,
    /// Adaptive smoothing length: a point in a part sampled at least
    /// [`ADAPT_FROM`] times more sparsely than the cloud's median projects
    /// with an `h` (and `rho`) that grows with its spacing, at most
    /// [`MAX_H_RATIO`] times ([`spacing_ratios`]).
    pub adaptive: bool,
}

impl Default for ProjectOptions {
    fn default() -> Self {
        ProjectOptions {
            h: None,
            radius: None,
            iterations: 2,
            adaptive: false,
        }
    }
}

/// Local spacing over the median from which a sample's smoothing length
/// grows with it (below, the global `h`).
pub const ADAPT_FROM: f32 = 2.0;

/// Spacing over the median up to which a sample below [`ADAPT_FROM`] keeps
/// the global `h` ([`spacing_ratios`]).
pub const ADAPT_RAMP: f32 = 1.5;

/// The largest factor by which a sparse sample's smoothing length exceeds
/// the global `h`.
pub const MAX_H_RATIO: f32 = 8.0;

/// The 8 nearest neighbours of every point and the distance to the 8th (the
/// local spacing; infinite without neighbours).
pub fn local_spacing(pos: &[[f32; 3]]) -> (Vec<Vec<u32>>, Vec<f32>) {
    let nb = pss_core::orient::knn(pos, 8);
    let d8 = last_neighbour_distance(pos, &nb);
    (nb, d8)
}

/// The distance from every point to its last neighbour in `nb` (infinite
/// without neighbours).
fn last_neighbour_distance(pos: &[[f32; 3]], nb: &[Vec<u32>]) -> Vec<f32> {
    pos.iter()
        .zip(nb)
        .map(|(p, n)| {
            n.last().map_or(f32::INFINITY, |&j| {
                let q = pos[j as usize];
                (0..3).map(|a| (q[a] - p[a]).powi(2)).sum::<f32>().sqrt()
            })
        })
        .collect()
}

/// Adaptive smoothing length (issue 15): each sample's `h` over the global
/// one, from its local spacing (`d8` averaged over the sample and its
/// neighbours `nb`) over the cloud's median: that ratio from [`ADAPT_FROM`]
/// on, at most [`MAX_H_RATIO`]; below it, the larger of it and the sample's
/// own `d8` over the median, ramped from 1 at [`ADAPT_RAMP`] to
/// [`ADAPT_FROM`] (parts sampled like the rest keep the global `h`).
///
/// The own spacing is for the samples on the sparse side of a density step:
/// their neighbours include the dense side's, whose spacings pull the average
/// below [`ADAPT_FROM`], and with the global `h` their balls left gaps
/// that rays passed through (a line of see-through along the step of the
/// horse thinned 10x above its median height: docs/ALGORITHM.md section 6).
///
/// The own spacing counts only for a sample whose neighbours lie around
/// it (`surrounded`): at the rim of an open surface (a plane's corners,
/// a line's ends, a scan's edge) they lie to one side, the own spacing is
/// up to 2x the median with the density the same, and the grown balls
/// showed as bulges at a flat grid's corners. A sample on the sparse side
/// of a density step has its neighbours to both sides (the dense side's
/// nearer) and keeps its own spacing.
pub fn spacing_ratios(pos: &[[f32; 3]], d8: &[f32], nb: &[Vec<u32>]) -> Vec<f32> {
    ratios(Some(pos), d8, nb)
}

/// The flatness above which a sample's ball is taken to bend: the least
/// eigenvalue of its weighted covariance over the middle one
/// ([`bend_ratios`]). On a sphere of radius `R` it is about `(h / R)^2`, so
/// 0.3 is a bend of radius 1.8 `h`; a flat scan with noise of 0.3 spacings
/// reads about 0.05 at the default `h`.
pub const BEND_FLAT: f32 = 0.3;

/// A sample bends only where its flatness is this many times the cloud's
/// median too (noise of 0.3 mean spacings reads a median of 0.25), unless
/// the median falls as `h` shrinks (curvature, not noise).
pub const BEND_OVER_MEDIAN: f32 = 2.5;

/// Samples over which [`bend_ratios`] tells whether the cloud's median
/// flatness falls with `h` (curvature) or grows (noise).
pub const BEND_MEDIAN_SAMPLES: usize = 4096;

/// A step is taken while the flatness falls, or grows less than this much
/// (a bend's falls as `h^2`, 0.64x a step; a part thinner than the ball
/// keeps it; noise's grows as `1 / h^2`, 1.56x).
pub const BEND_FALL: f32 = 1.25;

/// Each step's factor on a bending sample's `h`, and the most steps (down
/// to 0.51x).
pub const BEND_STEP: f32 = 0.8;
pub const BEND_STEPS: i32 = 3;

/// Fewest neighbours within a shrunk ball (a fit needs 6).
pub const BEND_NEIGHBOURS: usize = 10;

/// Thin parts and tight bends (issue 15): where a sample's ball of radius
/// `rho` wraps around a part thinner than it (a leg, an ear, a finger) its
/// covariance has no clear least direction, the normal the fit takes from
/// it is arbitrary, and the sample's polynomial stands out of the part as
/// a fin (the horse's legs at a tenth of its vertices). Each sample whose
/// flatness ([`BEND_FLAT`], [`BEND_OVER_MEDIAN`]) is exceeded at its `h` (`h` times its entry of
/// `ratio`, kernel units) has the entry shrunk by [`BEND_STEP`] while the
/// flatness falls with it, as a bend's does (as `h^2`; noise's rises) and
/// the ball keeps [`BEND_NEIGHBOURS`], at most [`BEND_STEPS`] times.
/// Returns how many entries shrank.
pub fn bend_ratios(
    pos: &[[f32; 3]],
    nb: &[Vec<u32>],
    ratio: &mut [f32],
    h: f32,
    rho: f32,
) -> usize {
    use rayon::prelude::*;
    let tree = pss_core::kdtree::KdTree::new(pos);
    let flatness = |i: usize, s: f32| -> f32 {
        let (hh, rr) = (h * s, rho * s);
        let p = pos[i];
        let mut c = [0f64; 6];
        let mut count = 0;
        tree.within(&p, rr, |j| {
            let d: [f64; 3] = std::array::from_fn(|a| (pos[j as usize][a] - p[a]) as f64);
            let w = (-(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) / (hh as f64 * hh as f64)).exp();
            add_outer(&mut c, d, w);
            count += 1;
        });
        if count <= BEND_NEIGHBOURS {
            return f32::NAN;
        }
        let e = sym3_eigenvalues(c);
        if e[1] > 0.0 {
            (e[0] / e[1]) as f32
        } else {
            f32::NAN
        }
    };
    // the flatness at each step, over the sample and its neighbours (one
    // sample's reads too noisy to tell a bend from noise); a step is
    // computed only where the one before it bent
    let steps = BEND_STEPS as usize + 1;
    let mut flat = BEND_FLAT;
    let mut level = vec![0usize; pos.len()];
    let mut prev: Vec<f32> = Vec::new();
    for k in 0..steps {
        // the samples that may step, and their neighbours
        let bends = |i: usize| k > 0 && level[i] == k - 1 && prev[i] > flat;
        let live: Vec<bool> = (0..pos.len())
            .map(|i| bends(i) || nb[i].iter().any(|&j| bends(j as usize)))
            .collect();
        let s = BEND_STEP.powi(k as i32);
        let q: Vec<f32> = (0..pos.len())
            .into_par_iter()
            .map(|i| {
                if k == 0 || live[i] {
                    flatness(i, ratio[i] * s)
                } else {
                    f32::NAN
                }
            })
            .collect();
        let smooth: Vec<f32> = (0..pos.len())
            .map(|i| {
                let (mut sum, mut c) = (0f32, 0f32);
                for j in std::iter::once(i as u32).chain(nb[i].iter().copied()) {
                    let x = q[j as usize];
                    if x.is_finite() {
                        sum += x;
                        c += 1.0;
                    }
                }
                if c > 0.0 {
                    sum / c
                } else {
                    f32::NAN
                }
            })
            .collect();
        if k == 0 {
            // noise raises every sample's flatness: the cloud's median
            // tells it, and only samples well above it bend; but a cloud
            // whose median falls with h (a sparse scan, curved at its
            // sampling everywhere: the dragon at 5,205 points reads 0.31 at
            // project's h, 0.23 at 0.8 h) bends by the threshold alone
            let median = |q: &[f32]| {
                let mut v: Vec<f32> = q.iter().copied().filter(|x| x.is_finite()).collect();
                if v.is_empty() {
                    return f32::NAN;
                }
                let mid = v.len() / 2;
                *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
            };
            let here = median(&smooth);
            if !here.is_finite() {
                return 0;
            }
            // one sample in `stride`, at h (this step's) and a step below
            let stride = (pos.len() / BEND_MEDIAN_SAMPLES).max(1);
            let some: Vec<usize> = (0..pos.len()).step_by(stride).collect();
            let below: Vec<f32> = some
                .par_iter()
                .map(|&i| flatness(i, ratio[i] * BEND_STEP))
                .collect();
            let at_h: Vec<f32> = some.iter().map(|&i| q[i]).collect();
            let falls = median(&below) < median(&at_h);
            if !falls {
                flat = flat.max(BEND_OVER_MEDIAN * here);
            }
        }
        if k > 0 {
            for i in 0..pos.len() {
                // a bend's flatness falls as h^2 (0.64x a step), a part
                // thinner than the ball's keeps it, noise's rises (1.56x)
                if level[i] == k - 1 && prev[i] > flat && smooth[i] < BEND_FALL * prev[i] {
                    level[i] = k;
                }
            }
        }
        prev = (0..pos.len())
            .map(|i| if level[i] == k { smooth[i] } else { f32::NAN })
            .collect();
    }
    let mut n = 0;
    for (r, &l) in ratio.iter_mut().zip(&level) {
        if l > 0 {
            n += 1;
            *r *= BEND_STEP.powi(l as i32);
        }
    }
    n
}

/// Whether every point lies on one line: the spread across the cloud's
/// main axis (the square root of its covariance's middle eigenvalue) under
/// 1e-4 of the spread along it. Points on a line give the fits no plane:
/// `mesh` wrapped one in a tube of 3,214 faces, `render` showed discs.
fn on_a_line(pos: &[[f32; 3]]) -> bool {
    let n = pos.len() as f64;
    if n < 2.0 {
        return false;
    }
    let mut m = [0f64; 3];
    for p in pos {
        for a in 0..3 {
            m[a] += p[a] as f64 / n;
        }
    }
    let mut c = [0f64; 6];
    for p in pos {
        add_outer(&mut c, std::array::from_fn(|a| p[a] as f64 - m[a]), 1.0);
    }
    let e = sym3_eigenvalues(c);
    e[2] > 0.0 && e[1].max(0.0).sqrt() < 1e-4 * e[2].sqrt()
}

/// Adds `w d d^T` to the symmetric 3x3 matrix `c` (xx, xy, xz, yy, yz, zz).
fn add_outer(c: &mut [f64; 6], d: [f64; 3], w: f64) {
    c[0] += w * d[0] * d[0];
    c[1] += w * d[0] * d[1];
    c[2] += w * d[0] * d[2];
    c[3] += w * d[1] * d[1];
    c[4] += w * d[1] * d[2];
    c[5] += w * d[2] * d[2];
}

/// The eigenvalues of the symmetric 3x3 matrix (xx, xy, xz, yy, yz, zz),
/// least first (the trigonometric solution).
fn sym3_eigenvalues([a, b, c, d, e, f]: [f64; 6]) -> [f64; 3] {
    let p1 = b * b + c * c + e * e;
    let q = (a + d + f) / 3.0;
    if p1 <= 1e-30 * (a * a + d * d + f * f) {
        let mut v = [a, d, f];
        v.sort_by(|x, y| x.total_cmp(y));
        return v;
    }
    let p2 = (a - q).powi(2) + (d - q).powi(2) + (f - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    // B = (A - qI) / p; r = det(B) / 2
    let (ba, bd, bf, bb, bc, be) = ((a - q) / p, (d - q) / p, (f - q) / p, b / p, c / p, e / p);
    let det = ba * (bd * bf - be * be) - bb * (bb * bf - be * bc) + bc * (bb * be - bd * bc);
    let phi = (det / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    let hi = q + 2.0 * p * phi.cos();
    let lo = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    [lo, 3.0 * q - hi - lo, hi]
}

/// Whether the neighbours `nb` of `p` lie around it rather than to one
/// side of it: their centroid lies within a tenth of their distances from
/// `p`, or one of them lies behind `p` as seen from the centroid, by more
/// than a quarter of its distance (14 degrees past the perpendicular). Not
/// at a lattice's corner or a line's end, where all of them lie ahead.
fn surrounded(pos: &[[f32; 3]], p: [f32; 3], nb: &[u32]) -> bool {
    let off = |j: u32| -> [f32; 3] { std::array::from_fn(|a| pos[j as usize][a] - p[a]) };
    let len = |v: [f32; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let mut c = [0f32; 3];
    let mut reach = 0f32;
    for &j in nb {
        let d = off(j);
        for a in 0..3 {
            c[a] += d[a];
        }
        reach += len(d);
    }
    let cl = len(c);
    if !(cl > 0.1 * reach) {
        return !nb.is_empty();
    }
    nb.iter().any(|&j| {
        let d = off(j);
        (d[0] * c[0] + d[1] * c[1] + d[2] * c[2]) < -0.05 * len(d) * cl
    })
}

/// [`spacing_ratios`] from the averaged spacing alone: 1 below
/// [`ADAPT_FROM`]. The mesher's (`pss::meshing`), whose zero set changes
/// topology where single samples grow their supports.
pub fn averaged_spacing_ratios(d8: &[f32], nb: &[Vec<u32>]) -> Vec<f32> {
    ratios(None, d8, nb)
}

/// The ratios, with the own spacing of the samples of `step` (their
/// positions) that [`surrounded`] holds, or the averaged alone.
fn ratios(step: Option<&[[f32; 3]]>, d8: &[f32], nb: &[Vec<u32>]) -> Vec<f32> {
    let local: Vec<f32> = (0..d8.len())
        .map(|i| {
            let (mut sum, mut c) = (d8[i], 1.0f32);
            for &j in &nb[i] {
                if d8[j as usize].is_finite() {
                    sum += d8[j as usize];
                    c += 1.0;
                }
            }
            sum / c
        })
        .collect();
    let median = {
        let mut v: Vec<f32> = local.iter().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        v.get(v.len() / 2).copied().unwrap_or(1.0)
    };
    let over = |x: f32| {
        if x.is_finite() && median > 0.0 {
            x / median
        } else {
            1.0
        }
    };
    local
        .iter()
        .zip(d8)
        .enumerate()
        .map(|(i, (&l, &own))| {
            let r = over(l);
            if r >= ADAPT_FROM {
                return r.min(MAX_H_RATIO);
            }
            let Some(pos) = step else {
                return 1.0;
            };
            let own = if surrounded(pos, pos[i], &nb[i]) {
                over(own)
            } else {
                1.0
            };
            let r = r.max(own).min(ADAPT_FROM);
            if r <= ADAPT_RAMP {
                1.0
            } else {
                1.0 + (r - ADAPT_RAMP) * (ADAPT_FROM - 1.0) / (ADAPT_FROM - ADAPT_RAMP)
            }
        })
        .collect()
}

#[derive(Debug, thiserror::Error)]
pub enum ProjectError {
    #[error("the cloud has {0} points; a surface needs at least {MIN_POINTS}")]
    TooFewPoints(usize),
    #[error("no sample spacing to derive h from (give --h)")]
    NoSpacing,
    /// The cloud's robust box (0.1-99.9 percentiles) is a point: no h helps.
    #[error(
        "all {0} points coincide (their 0.1-99.9 percentile box is a point): no surface to fit"
    )]
    Coincide(usize),
    /// Every point lies on one line: a curve, no surface.
    #[error("all {0} points lie on one line (across it they spread less than 1e-4 of its length): no surface to fit")]
    OnALine(usize),
    /// An option's value that cannot be used; `option` names the field of
    /// the options (`iterations`, `h`; `h` where h and radius are refused
    /// together, `radius`).
    #[error("{msg}")]
    BadOption { option: &'static str, msg: String },
    /// A view that cannot be rendered (eye, target, fov, size).
    #[error("{0}")]
    BadView(String),
    /// The cloud's scale or position exceeds what float32 can hold.
    #[error("{0}")]
    Scale(String),
    /// Every point was dropped: nothing to write.
    #[error("all {0} points were dropped (degenerate neighbourhoods; try a larger h)")]
    AllDropped(usize),
    #[error(transparent)]
    Cl(#[from] ClError),
}

impl ProjectError {
    pub fn is_user_error(&self) -> bool {
        !matches!(self, ProjectError::Cl(_))
    }
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct ProjectSeconds {
    pub read: f64,
    pub grid: f64,
    pub project: f64,
    /// Orienting the normals of a cloud that has none.
    pub orient: f64,
    /// Looking for strays ([`drop_strays`]), every cloud.
    pub strays: f64,
    pub write: f64,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct ProjectStats {
    pub input: String,
    pub input_points: usize,
    pub dropped_nan: usize,
    pub dropped: usize,
    pub output_points: usize,
    pub mean_spacing: f64,
    pub h: f64,
    pub rho: f64,
    pub iterations: u32,
    pub grid_cells: usize,
    pub grid_cell_size: f64,
    pub grid_bytes: usize,
    /// `adaptive`: points whose h grew, and the largest h over the global.
    pub adaptive_points: usize,
    pub h_ratio_max: f64,
    /// `adaptive`: points whose h shrank on a thin part or a tight bend
    /// ([`bend_ratios`]).
    pub bent_points: usize,
    /// Parts projected each on a grid of its own (far apart: no range
    /// query joins them); 1 for one grid over the whole box.
    pub parts: usize,
    /// Normals turned to agree with their neighbours (clouds without
    /// normals: [`pss_core::orient::orient_normals`]).
    pub flipped: usize,
    /// Points dropped as strays before anything else ([`drop_strays`]; also
    /// counted in `dropped`).
    pub strays: usize,
    pub seconds: ProjectSeconds,
    pub backend: String,
    pub device: String,
}

pub struct Projection {
    pub points: PointSet,
    /// The input index of each output point (dropped points are missing).
    pub index: Vec<usize>,
    pub stats: ProjectStats,
}

/// The cloud's mean sample spacing (in `pss_core::grid`, next to the grid it searches).
pub use pss_core::grid::mean_spacing;

/// The points no range query can fit: those with fewer than 8 others (the
/// fits' least neighbourhood) within [`MAX_RADIUS_SPACINGS`] mean spacings,
/// the largest query radius any command takes, so every command would drop
/// them anyway. Stray returns of a scanner, far outliers of a merged scan:
/// left in, they set the box, and with it the grid's cells, the float32
/// precision the cloud needs and the default camera (500 strays within 250
/// of the horse's lengths took its projection from 0.4 s to 47 s and made the
/// default view of `render` refuse). Returns the cloud without them and the
/// kept points' input indices, or `None` when it has none. Strays 300
/// spacings from the horse, inside a box under 16 `spacing sqrt(n)` across,
/// cost the neighbour search of the orientation 0.13 s each: every cloud
/// is looked at (one hash of cells 37 spacings wide).
pub fn drop_strays(cloud: &Cloud) -> Option<(Cloud, Vec<usize>)> {
    let n = cloud.pos.len();
    if n < MIN_POINTS {
        return None;
    }
    let s = mean_spacing(&cloud.pos)?;
    const NEED: usize = 8;
    let reach = MAX_RADIUS_SPACINGS * s;
    // cells whose diagonal is the reach: a cell of more than NEED points
    // holds no stray
    let cell = reach / 3f64.sqrt();
    let key = |p: &[f32; 3]| p.map(|x| (x as f64 / cell).floor() as i64);
    let mut cells: std::collections::HashMap<[i64; 3], Vec<u32>> = Default::default();
    for (i, p) in cloud.pos.iter().enumerate() {
        cells.entry(key(p)).or_default().push(i as u32);
    }
    let r2 = reach * reach;
    let mut stray = vec![false; n];
    for (c, own) in &cells {
        if own.len() > NEED {
            continue;
        }
        for &i in own {
            let p = cloud.pos[i as usize];
            let mut found = 0;
            'search: for dz in -2..=2i64 {
                for dy in -2..=2i64 {
                    for dx in -2..=2i64 {
                        for &j in cells
                            .get(&[c[0] + dx, c[1] + dy, c[2] + dz])
                            .into_iter()
                            .flatten()
                        {
                            let q = cloud.pos[j as usize];
                            let d2: f64 = (0..3).map(|a| (q[a] as f64 - p[a] as f64).powi(2)).sum();
                            if j != i && d2 <= r2 {
                                found += 1;
                                if found >= NEED {
                                    break 'search;
                                }
                            }
                        }
                    }
                }
            }
            stray[i as usize] = found < NEED;
        }
    }
    let strays = stray.iter().filter(|&&x| x).count();
    if strays == 0 || strays == n {
        return None;
    }
    let kept: Vec<usize> = (0..n).filter(|&i| !stray[i]).collect();
    let out = Cloud {
        dropped_nan: cloud.dropped_nan,
        ..subset(cloud, kept.iter().copied())
    };
    Some((out, kept))
}

/// The points `members` of `cloud` (input indices), with their attributes.
pub(crate) fn subset(cloud: &Cloud, members: impl Iterator<Item = usize> + Clone) -> Cloud {
    fn pick<T: Copy>(v: &[T], m: impl Iterator<Item = usize>) -> Vec<T> {
        m.map(|i| v[i]).collect()
    }
    Cloud {
        pos: pick(&cloud.pos, members.clone()),
        origin: cloud.origin,
        nrm: cloud.nrm.as_deref().map(|v| pick(v, members.clone())),
        color: cloud.color.as_deref().map(|v| pick(v, members.clone())),
        radius: cloud.radius.as_deref().map(|v| pick(v, members)),
        dropped_nan: 0,
    }
}

/// What projection and rendering share: `h`, `rho`, the grid and the kernel
/// parameters. The grid, its lanes and `params` are in the kernels'
/// coordinates (`norm`: the cloud's box centre subtracted, in f64, and
/// divided by the mean sample spacing), so no threshold in the kernels
/// depends on the cloud's units or position; `spacing`, `h` and `rho` are in
/// world units.
/// The largest range-query radius, in mean sample spacings (default 5).
pub const MAX_RADIUS_SPACINGS: f64 = 64.0;

pub struct CloudSetup {
    pub spacing: Option<f64>,
    pub h: f64,
    pub rho: f64,
    /// World <-> kernel coordinates.
    pub norm: Normalise,
    pub grid: Grid,
    /// The grid's points as the kernels read them ([`Grid::lanes`]).
    pub lanes: Vec<f32>,
    pub params: CloudParams,
}

impl CloudSetup {
    /// Checks the cloud's size, derives `h` (default `h_per_spacing` mean
    /// spacings: [`H_PER_SPACING`] for projection and meshing,
    /// [`crate::render::H_PER_SPACING`] for ray tracing) and `rho` (default
    /// 2h), maps the cloud to the kernels' coordinates and builds the grid.
    pub fn new(
        cloud: &Cloud,
        h: Option<f64>,
        h_per_spacing: f64,
        radius: Option<f64>,
        iterations: u32,
    ) -> Result<CloudSetup, ProjectError> {
        crate::extract::check_iterations("iterations", iterations).map_err(|msg| {
            ProjectError::BadOption {
                option: "iterations",
                msg,
            }
        })?;
        if cloud.len() < MIN_POINTS {
            return Err(ProjectError::TooFewPoints(cloud.len()));
        }
        // the robust box (0.1 and 99.9 percentiles per axis, so one far
        // outlier does not set the scale), its centre and diagonal in f64
        // (exact under power-of-two scalings); `far` is the true extent
        let n = cloud.pos.len();
        let (lq, hq) = (n / 1000, n - 1 - n / 1000);
        let (mut lo, mut hi) = ([0f64; 3], [0f64; 3]);
        let mut far = 0f64;
        for a in 0..3 {
            let mut v: Vec<f64> = cloud.pos.iter().map(|p| p[a] as f64).collect();
            far = v.iter().fold(far, |m, x| m.max(x.abs()));
            lo[a] = *v.select_nth_unstable_by(lq, |x, y| x.total_cmp(y)).1;
            hi[a] = *v.select_nth_unstable_by(hq, |x, y| x.total_cmp(y)).1;
        }
        let centre = [0, 1, 2].map(|a| 0.5 * lo[a] + 0.5 * hi[a]);
        let diag = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt();
        // the spacing, measured on the cloud divided by its diagonal (any scale
        // fits float32 then); the kernels' unit is the spacing
        let (mut pos, spacing) = if diag.is_normal() {
            let pre = Normalise {
                centre,
                scale: diag,
            };
            let pos: Vec<[f32; 3]> = cloud.pos.iter().map(|p| pre.to_kernel(*p)).collect();
            let s = mean_spacing(&pos);
            (pos, s.map(|s| (s, s * diag)))
        } else {
            (Vec::new(), None)
        };
        if !diag.is_normal() {
            return Err(ProjectError::Coincide(cloud.len()));
        }
        if on_a_line(&pos) {
            return Err(ProjectError::OnALine(cloud.len()));
        }
        let h = match (h, spacing) {
            (Some(h), _) => h,
            (None, Some((_, s))) => h_per_spacing * s,
            (None, None) => return Err(ProjectError::NoSpacing),
        };
        let rho = radius.unwrap_or(2.0 * h);
        if !(h > 0.0 && h.is_finite() && rho > 0.0 && rho.is_finite()) {
            return Err(ProjectError::BadOption {
                option: "h",
                msg: format!("h ({h}) and radius ({rho}) must be positive"),
            });
        }
        crate::extract::check_f32_precision(far, h).map_err(ProjectError::Scale)?;
        let norm = match spacing {
            Some((s1, s)) => {
                // from diagonal units to spacings, in place
                for p in &mut pos {
                    *p = p.map(|x| (x as f64 / s1) as f32);
                }
                Normalise { centre, scale: s }
            }
            None => {
                let norm = Normalise {
                    centre,
                    scale: h / h_per_spacing,
                };
                pos = cloud.pos.iter().map(|p| norm.to_kernel(*p)).collect();
                norm
            }
        };
        let (hk, rk) = (norm.length_to_kernel(h), norm.length_to_kernel(rho));
        // a range query of 64 mean spacings reads about 13,000 points of a
        // surface for every point and ray step; more runs for hours
        if spacing.is_some() && rk > MAX_RADIUS_SPACINGS {
            return Err(ProjectError::BadOption {
                option: "radius",
                msg: format!(
                    "radius {rho} (h {h}) is {rk:.0} mean sample spacings ({:e}); at most {MAX_RADIUS_SPACINGS}: give a smaller --h or --radius",
                    norm.scale
                ),
            });
        }
        if !((hk as f32).is_normal() && (rk as f32).is_normal() && hk < 1e7 && rk < 1e7) {
            return Err(ProjectError::Scale(format!(
                "h ({h}) and radius ({rho}) are {hk:e} and {rk:e} mean spacings ({:e}): outside what float32 kernels can use",
                norm.scale
            )));
        }
        let grid = Grid::build(&pos, hk as f32, rk as f32);
        drop(pos);
        let params = CloudParams {
            origin: [grid.origin[0], grid.origin[1], grid.origin[2], grid.cell],
            dims: [
                grid.dims[0],
                grid.dims[1],
                grid.dims[2],
                pss_core::grid::lane_stride(grid.pts.len()) as i32,
            ],
            h: hk as f32,
            rho: rk as f32,
            iterations: iterations as i32,
            min_neighbours: 8,
            levels: [0; 4],
        };
        let lanes = grid.lanes();
        Ok(CloudSetup {
            spacing: spacing.map(|(_, s)| s),
            h,
            rho,
            norm,
            grid,
            lanes,
            params,
        })
    }
}

/// Orientation hints for the points `order` (input indices): the input's
/// normals where it has them, else the direction away from the centroid.
pub fn orientation_hints(cloud: &Cloud, order: impl Iterator<Item = usize>) -> Vec<[f32; 4]> {
    let n = cloud.len();
    let mut centroid = [0f64; 3];
    for p in &cloud.pos {
        for a in 0..3 {
            centroid[a] += p[a] as f64 / n as f64;
        }
    }
    order
        .map(|i| {
            let given = cloud
                .nrm
                .as_ref()
                .map(|v| v[i])
                .filter(|m| m.iter().any(|&x| x != 0.0));
            let h = given.unwrap_or_else(|| {
                // in f64, so that tiny and huge clouds get the same directions
                let d = [0, 1, 2].map(|a| cloud.pos[i][a] as f64 - centroid[a]);
                let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                if l > 0.0 {
                    d.map(|x| (x / l) as f32)
                } else {
                    [0.0; 3]
                }
            });
            [h[0], h[1], h[2], 0.0]
        })
        .collect()
}

/// Projects `pos` (kernel coordinates, with orientation hints) onto the PSS
/// of the cloud in `lanes` / `start` with `params`, on the backend, in chunks
/// of [`pss_cl::stages::CHUNK`], telling `progress` (`label`, done, all) after each.
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
pub fn project_chunks(
    lanes: &[f32],
    start: &[u32],
    params: &CloudParams,
    backend: &Backend,
    pos: &[[f32; 4]],
    hint: &[[f32; 4]],
    label: &str,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<(Vec<[f32; 4]>, Vec<[f32; 4]>), ProjectError> {
    let k = backend.items().project(params, lanes, start)?;
    Ok(run_items(&*k, label, pos, hint, progress)?)
}

/// [`project_chunks`] with an adaptive smoothing length: the query of point
/// `i` (kernel coordinates, grid order) takes `h` and `rho` times its
/// [`spacing_ratios`] entry (`pos.w`, `hint.w`) and runs on a grid whose
/// cells are `2^L` times the global one's, `L` the least with `ratio <=
/// 2^L`: a query reads as many cells as one of the global `h`, however
/// much `h` varies. Returns the outputs (in `pos`'s order) the ratios (after [`bend_ratios`]) and how many of them it shrank.
#[allow(clippy::type_complexity)]
fn project_adaptive(
    lanes: &[f32],
    grid: &Grid,
    params: &CloudParams,
    backend: &Backend,
    hint: &[[f32; 4]],
    (kpos, nb): (&[[f32; 3]], &[Vec<u32>]),
    progress: &dyn Fn(&str, usize, usize),
) -> Result<(Vec<[f32; 4]>, Vec<[f32; 4]>, Vec<f32>, usize), ProjectError> {
    let mut ratio = spacing_ratios(kpos, &last_neighbour_distance(kpos, nb), nb);
    let bent = bend_ratios(kpos, nb, &mut ratio, params.h, params.rho);
    let level = |r: f32| if r > 1.0 { r.log2().ceil() as u32 } else { 0 };
    let top = ratio.iter().map(|&r| level(r)).max().unwrap_or(0);
    let n = kpos.len();
    let (mut out_p, mut out_n) = (vec![[0f32; 4]; n], vec![[0f32; 4]; n]);
    let mut done = 0;
    for l in 0..=top {
        let members: Vec<usize> = (0..n).filter(|&i| level(ratio[i]) == l).collect();
        if members.is_empty() {
            continue;
        }
        // level 0 keeps the cloud's grid, and its h and rho (w = 0) but
        // for a sample on a bend ([`bend_ratios`])
        let (h, rho) = (params.h, params.rho);
        let with =
            |v: &[f32; 4], r: f32, w: f32| [v[0], v[1], v[2], if r == 1.0 { 0.0 } else { w }];
        let qpos: Vec<[f32; 4]> = members
            .iter()
            .map(|&i| {
                with(
                    &[kpos[i][0], kpos[i][1], kpos[i][2], 0.0],
                    ratio[i],
                    h * ratio[i],
                )
            })
            .collect();
        let qhint: Vec<[f32; 4]> = members
            .iter()
            .map(|&i| with(&hint[i], ratio[i], rho * ratio[i]))
            .collect();
        let report = |label: &str, d: usize, _: usize| progress(label, done + d, n);
        let (p, m) = if l == 0 {
            project_chunks(
                lanes,
                &grid.start,
                params,
                backend,
                &qpos,
                &qhint,
                "project",
                &report,
            )?
        } else {
            let s = (1u32 << l) as f32;
            let g = Grid::build(kpos, h * s, rho * s);
            let mut lp = *params;
            lp.origin = [g.origin[0], g.origin[1], g.origin[2], g.cell];
            lp.dims = [
                g.dims[0],
                g.dims[1],
                g.dims[2],
                pss_core::grid::lane_stride(g.pts.len()) as i32,
            ];
            lp.h = h * s;
            lp.rho = rho * s;
            project_chunks(
                &g.lanes(),
                &g.start,
                &lp,
                backend,
                &qpos,
                &qhint,
                "project",
                &report,
            )?
        };
        for (k, &i) in members.iter().enumerate() {
            out_p[i] = p[k];
            out_n[i] = m[k];
        }
        done += members.len();
    }
    Ok((out_p, out_n, ratio, bent))
}

/// Most parts [`far_apart_parts`] tells apart; beyond, one grid.
pub const MAX_PARTS: usize = 64;

/// Parts of a cloud that no range query of radius `reach` (world units)
/// can join, as input indices: [`lattice_parts`] merged by [`merge_within`].
pub fn far_apart_parts(pos: &[[f32; 3]], reach: f64) -> Vec<Vec<u32>> {
    merge_within(pos, lattice_parts(pos), reach)
}

/// The occupied cells of a coarse lattice (1/64 of the box's longest side)
/// joined through their 26 neighbours, as input indices; one part when
/// there are more than [`MAX_PARTS`].
pub fn lattice_parts(pos: &[[f32; 3]]) -> Vec<Vec<u32>> {
    let n = pos.len();
    let whole = || vec![(0..n as u32).collect::<Vec<u32>>()];
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in pos {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a] as f64);
            hi[a] = hi[a].max(p[a] as f64);
        }
    }
    let side = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
    if !(side > 0.0 && side.is_finite()) {
        return whole();
    }
    let cell = side / 64.0;
    let key = |p: &[f32; 3]| -> [i64; 3] {
        [0, 1, 2].map(|a| (((p[a] as f64 - lo[a]) / cell) as i64).min(63))
    };
    // occupied cells, each with a union-find slot
    let mut slot: std::collections::HashMap<[i64; 3], usize> = std::collections::HashMap::new();
    let mut of_point = Vec::with_capacity(n);
    for p in pos {
        let k = key(p);
        let next = slot.len();
        of_point.push(*slot.entry(k).or_insert(next));
    }
    let mut sets = pss_core::union_find::UnionFind::new(slot.len());
    let mut cells: Vec<([i64; 3], usize)> = slot.iter().map(|(k, &v)| (*k, v)).collect();
    cells.sort_unstable();
    for &(k, v) in &cells {
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if let Some(&w) = slot.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                        sets.union(v, w);
                    }
                }
            }
        }
    }
    let mut part_of: std::collections::HashMap<usize, usize> = std::collections::HashMap::new();
    let mut parts: Vec<Vec<u32>> = Vec::new();
    for (i, &c) in of_point.iter().enumerate() {
        let r = sets.find(c);
        let next = parts.len();
        let k = *part_of.entry(r).or_insert(next);
        if k == parts.len() {
            parts.push(Vec::new());
        }
        parts[k].push(i as u32);
    }
    if parts.len() == 1 || parts.len() > MAX_PARTS {
        return whole();
    }
    parts
}

/// `parts` with those whose boxes, grown by `reach`, overlap merged (until
/// none do); the indices of each sorted.
pub fn merge_within(pos: &[[f32; 3]], parts: Vec<Vec<u32>>, reach: f64) -> Vec<Vec<u32>> {
    merge_where(pos, parts, |b, c| {
        (0..3).all(|a| b.0[a] - reach <= c.1[a] + reach && c.0[a] - reach <= b.1[a] + reach)
    })
}

/// A part's box (f64 world units): its least and greatest coordinates.
pub type PartBox = ([f64; 3], [f64; 3]);

/// `parts` with any two whose boxes `near` says are near merged (until none
/// are); the indices of each sorted.
pub fn merge_where(
    pos: &[[f32; 3]],
    mut parts: Vec<Vec<u32>>,
    near: impl Fn(&PartBox, &PartBox) -> bool,
) -> Vec<Vec<u32>> {
    let bounds = |m: &[u32]| {
        let (mut l, mut h) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for &i in m {
            for a in 0..3 {
                l[a] = l[a].min(pos[i as usize][a] as f64);
                h[a] = h[a].max(pos[i as usize][a] as f64);
            }
        }
        (l, h)
    };
    let mut boxes: Vec<PartBox> = parts.iter().map(|m| bounds(m)).collect();
    while let Some((i, j)) = (0..parts.len()).find_map(|i| {
        (i + 1..parts.len())
            .find(|&j| near(&boxes[i], &boxes[j]))
            .map(|j| (i, j))
    }) {
        let (m, b) = (parts.swap_remove(j), boxes.swap_remove(j));
        parts[i].extend(m);
        parts[i].sort_unstable();
        boxes[i] = (
            [0, 1, 2].map(|a| boxes[i].0[a].min(b.0[a])),
            [0, 1, 2].map(|a| boxes[i].1[a].max(b.1[a])),
        );
    }
    parts
}

/// Projects every point of `cloud` onto its PSS. A cloud whose parts lie
/// farther apart than any range query reaches ([`far_apart_parts`]) is
/// projected part by part, each on a grid of its own box and with its own
/// orientation (normals away from its own centre), with one `h` for all;
/// one grid over the whole box would be coarse where the parts are dense
/// (two horses 1000 of their lengths apart: cells 14x coarser, 11x slower).
pub fn project(
    cloud: &Cloud,
    opts: &ProjectOptions,
    backend: &Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<Projection, ProjectError> {
    let t = std::time::Instant::now();
    let found = drop_strays(cloud);
    let strays_s = t.elapsed().as_secs_f64();
    let mut p = match found {
        Some((rest, kept)) => {
            let mut p = project_kept(&rest, opts, backend, progress)?;
            for i in &mut p.index {
                *i = kept[*i];
            }
            let strays = cloud.len() - rest.len();
            p.stats.strays = strays;
            p.stats.dropped += strays;
            p.stats.input_points += strays;
            p
        }
        None => project_kept(cloud, opts, backend, progress)?,
    };
    p.stats.seconds.strays = strays_s;
    Ok(p)
}

/// [`project`] of a cloud without strays.
fn project_kept(
    cloud: &Cloud,
    opts: &ProjectOptions,
    backend: &Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<Projection, ProjectError> {
    let n = cloud.len();
    if n >= MIN_POINTS {
        if let Some(p) = project_far_apart(cloud, opts, backend, progress)? {
            return Ok(p);
        }
    }
    project_whole(cloud, opts, backend, progress)
}

/// The parts of [`far_apart_parts`] projected one by one; `None` for a cloud
/// of one part.
fn project_far_apart(
    cloud: &Cloud,
    opts: &ProjectOptions,
    backend: &Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<Option<Projection>, ProjectError> {
    let t = Instant::now();
    let n = cloud.len();
    let Some(FarApart {
        parts,
        spacing,
        h,
        rho,
    }) = split_far_apart(cloud, opts.h, H_PER_SPACING, opts.radius, opts.adaptive)
    else {
        return Ok(None);
    };
    let sub = |m: &[u32]| subset(cloud, m.iter().map(|&i| i as usize));
    let part_opts = ProjectOptions {
        h: Some(h),
        radius: Some(rho),
        ..opts.clone()
    };
    let split_s = t.elapsed().as_secs_f64();
    // (input index, part, output index in the part's projection)
    let mut out: Vec<(usize, usize, usize)> = Vec::new();
    let mut done_parts: Vec<PointSet> = Vec::new();
    let mut stats = ProjectStats::default();
    let mut done = 0;
    for m in &parts {
        let c = sub(m);
        let shift = |stage: &str, d: usize, _t: usize| progress(stage, done + d, n);
        let pr = match project_whole(&c, &part_opts, backend, &shift) {
            Ok(pr) => pr,
            Err(ProjectError::AllDropped(_)) => {
                done += m.len();
                continue;
            }
            Err(e) => return Err(e),
        };
        done += m.len();
        for (k, &i) in pr.index.iter().enumerate() {
            out.push((m[i] as usize, done_parts.len(), k));
        }
        let s = &pr.stats;
        stats.grid_cells += s.grid_cells;
        stats.grid_bytes += s.grid_bytes;
        stats.grid_cell_size = stats.grid_cell_size.max(s.grid_cell_size);
        stats.adaptive_points += s.adaptive_points;
        stats.bent_points += s.bent_points;
        stats.h_ratio_max = stats.h_ratio_max.max(s.h_ratio_max);
        stats.seconds.grid += s.seconds.grid;
        stats.seconds.project += s.seconds.project;
        stats.seconds.orient += s.seconds.orient;
        stats.flipped += s.flipped;
        stats.backend = s.backend.clone();
        stats.device = s.device.clone();
        done_parts.push(pr.points);
    }
    if out.is_empty() {
        return Err(ProjectError::AllDropped(n));
    }
    out.sort_unstable_by_key(|o| o.0);
    let mut points = PointSet::default();
    let mut index = Vec::with_capacity(out.len());
    for (i, part, k) in out {
        let p = &done_parts[part];
        index.push(i);
        points.pos.push(p.pos[k]);
        points.nrm.push(p.nrm[k]);
        points.radius.push(p.radius[k]);
        points.quality.push(p.quality[k]);
        points.color.push(p.color[k]);
    }
    stats.input_points = n + cloud.dropped_nan;
    stats.dropped_nan = cloud.dropped_nan;
    stats.dropped = n - points.len();
    stats.output_points = points.len();
    stats.mean_spacing = spacing.unwrap_or(f64::NAN);
    stats.h = h;
    stats.rho = rho;
    stats.iterations = opts.iterations;
    stats.parts = parts.len();
    stats.seconds.grid += split_s;
    Ok(Some(Projection {
        points,
        index,
        stats,
    }))
}

/// A cloud's parts farther apart than any range query reaches, for the
/// pipelines to take one by one (each on a grid of its own box: one grid
/// over the whole box is coarse where the parts are dense).
pub struct FarApart {
    /// Input indices of each part (sorted), of [`MIN_POINTS`] or more.
    pub parts: Vec<Vec<u32>>,
    /// The point-weighted median of the parts' mean spacings (none when
    /// `h` was given).
    pub spacing: Option<f64>,
    /// One `h` and `rho` for all parts (world units).
    pub h: f64,
    pub rho: f64,
}

/// [`FarApart`] of `cloud`: its [`lattice_parts`] merged where their boxes
/// come within the reach of a range query (`2 rho`, times
/// [`MAX_H_RATIO`] under adaptive h) of `h` (given, or `per_spacing`
/// times the parts' median spacing) and `radius` (default `2 h`); `None`
/// for one part.
pub fn split_far_apart(
    cloud: &Cloud,
    h: Option<f64>,
    per_spacing: f64,
    radius: Option<f64>,
    adaptive: bool,
) -> Option<FarApart> {
    // the parts' spacings, before any h: coarse cells only (the reach is
    // grown once h is known)
    let coarse = merge_within(&cloud.pos, lattice_parts(&cloud.pos), 0.0);
    if coarse.len() < 2 {
        return None;
    }
    // one h for the whole cloud: the point-weighted median of the parts'
    // spacings (each measured about its own centre, in float32 units of it)
    let spacing = if h.is_none() {
        let mut sp: Vec<(f64, usize)> = coarse
            .iter()
            .filter_map(|m| {
                let c = [0, 1, 2].map(|a| {
                    m.iter()
                        .map(|&i| cloud.pos[i as usize][a] as f64)
                        .sum::<f64>()
                        / m.len() as f64
                });
                let local: Vec<[f32; 3]> = m
                    .iter()
                    .map(|&i| [0, 1, 2].map(|a| (cloud.pos[i as usize][a] as f64 - c[a]) as f32))
                    .collect();
                mean_spacing(&local).map(|s| (s, m.len()))
            })
            .collect();
        sp.sort_by(|a, b| a.0.total_cmp(&b.0));
        let half = sp.iter().map(|x| x.1).sum::<usize>() / 2;
        let mut acc = 0;
        sp.iter()
            .find(|x| {
                acc += x.1;
                acc > half
            })
            .map(|x| x.0)
    } else {
        None
    };
    let h = match (h, spacing) {
        (Some(h), _) => h,
        (None, Some(s)) => per_spacing * s,
        (None, None) => return None,
    };
    let rho = radius.unwrap_or(2.0 * h);
    let grow = if adaptive { MAX_H_RATIO as f64 } else { 1.0 };
    let parts = merge_within(&cloud.pos, coarse, 2.0 * rho * grow);
    let parts: Vec<Vec<u32>> = parts
        .into_iter()
        .filter(|m| m.len() >= MIN_POINTS)
        .collect();
    if parts.len() < 2 {
        return None;
    }
    Some(FarApart {
        parts,
        spacing,
        h,
        rho,
    })
}

/// [`project`] on one grid over the whole cloud's box.
fn project_whole(
    cloud: &Cloud,
    opts: &ProjectOptions,
    backend: &Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<Projection, ProjectError> {
    let n = cloud.len();
    let t = Instant::now();
    let CloudSetup {
        spacing,
        h,
        rho,
        norm,
        grid,
        lanes,
        params,
    } = CloudSetup::new(cloud, opts.h, H_PER_SPACING, opts.radius, opts.iterations)?;
    let grid_s = t.elapsed().as_secs_f64();

    // points go through the kernel in grid order (kernel coordinates), so that neighbouring work
    // items read neighbouring cells (4x faster on PoCL than input order),
    // and come back in input order
    let order: Vec<usize> = grid.pts.iter().map(Grid::input_index).collect();
    let pos: Vec<[f32; 4]> = grid.pts.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
    let hint = orientation_hints(cloud, order.iter().copied());

    let t = Instant::now();
    // the 8 nearest neighbours, for --adaptive-h's spacings and for the
    // orientation of a cloud without normals (below): found once
    let orient = cloud.nrm.is_none();
    let kpos: Vec<[f32; 3]> = grid.pts.iter().map(|p| [p[0], p[1], p[2]]).collect();
    let nb = if opts.adaptive || orient {
        pss_core::orient::knn(&kpos, 8)
    } else {
        Vec::new()
    };
    let knn_s = t.elapsed().as_secs_f64();
    let (out_p, out_n, ratio, bent) = if opts.adaptive {
        project_adaptive(
            &lanes,
            &grid,
            &params,
            backend,
            &hint,
            (&kpos, &nb),
            progress,
        )?
    } else {
        let (p, n) = project_chunks(
            &lanes,
            &grid.start,
            &params,
            backend,
            &pos,
            &hint,
            "project",
            progress,
        )?;
        (p, n, Vec::new(), 0)
    };
    // without input normals the hints face away from the centroid, which
    // turns the normals of legs, concave parts and flat scans around (17.8%
    // of the horse's pointed in): orient them so that neighbours agree, from
    // the topmost point of each connected part (facing +Z), as the mesher does
    let mut out_n = out_n;
    let (flipped, orient_s) = if orient {
        let t = Instant::now();
        let mut nrm: Vec<[f32; 3]> = out_n
            .iter()
            .map(|m| {
                if m[3] == 1.0 {
                    [m[0], m[1], m[2]]
                } else {
                    [0.0; 3]
                }
            })
            .collect();
        let flipped = pss_core::orient::orient_normals(&kpos, &mut nrm, &nb);
        for (m, q) in out_n.iter_mut().zip(&nrm) {
            if m[3] == 1.0 {
                m[..3].copy_from_slice(q);
            }
        }
        // the neighbours' time counts here unless --adaptive-h needed them too
        let knn = if opts.adaptive { 0.0 } else { knn_s };
        (flipped, t.elapsed().as_secs_f64() + knn)
    } else {
        (0, 0.0)
    };
    let project_s = t.elapsed().as_secs_f64() - orient_s;
    // a splat covers its sample's spacing: the mean one, times the
    // sample's ratio where an adaptive h grew it (sparse parts' splats
    // would leave holes between them)
    let radius = spacing.unwrap_or(h / 2.0) as f32;
    let radius_of = |i: usize, k: usize| {
        cloud
            .radius
            .as_ref()
            .map(|r| r[i])
            .filter(|&r| r > 0.0)
            .unwrap_or(radius * ratio.get(k).copied().unwrap_or(1.0))
    };
    let mut back = vec![0usize; n];
    for (k, &i) in order.iter().enumerate() {
        back[i] = k;
    }
    let mut points = PointSet::default();
    let mut index = Vec::with_capacity(n);
    for (i, &k) in back.iter().enumerate() {
        let (p, m) = (&out_p[k], &out_n[k]);
        if m[3] == 1.0 {
            index.push(i);
            points.pos.push(norm.to_world([p[0], p[1], p[2]]));
            points.nrm.push([m[0], m[1], m[2]]);
            points.radius.push(radius_of(i, k));
            points.quality.push(norm.length_to_world(p[3]));
            points.color.push(
                cloud
                    .color
                    .as_ref()
                    .map_or(pss_core::DEFAULT_COLOR, |c| c[i]),
            );
        }
    }
    if points.is_empty() {
        return Err(ProjectError::AllDropped(n));
    }
    let stats = ProjectStats {
        input_points: n + cloud.dropped_nan,
        dropped_nan: cloud.dropped_nan,
        dropped: n - points.len(),
        output_points: points.len(),
        mean_spacing: spacing.unwrap_or(f64::NAN),
        h,
        rho,
        iterations: opts.iterations,
        grid_cells: grid.cells(),
        grid_cell_size: grid.cell as f64 * norm.scale,
        grid_bytes: grid.bytes(),
        adaptive_points: ratio.iter().filter(|&&r| r > 1.0).count(),
        h_ratio_max: ratio.iter().fold(1.0f32, |m, &r| m.max(r)) as f64,
        bent_points: bent,
        parts: 1,
        flipped,
        seconds: ProjectSeconds {
            grid: grid_s,
            project: project_s,
            orient: orient_s,
            ..Default::default()
        },
        backend: backend.kind().into(),
        device: backend.device(),
        ..Default::default()
    };
    Ok(Projection {
        points,
        index,
        stats,
    })
}

/// Normals by one local fit per point (positions unchanged), oriented like
/// [`orientation_hints`]; points whose fit fails keep their hint.
pub fn estimate_normals(cloud: &Cloud, backend: &Backend) -> Result<Vec<[f32; 3]>, ProjectError> {
    estimate_normals_with(cloud, backend, &|_, _, _| {})
}

/// [`estimate_normals`], telling `progress` (stage, done, total) as the fits go.
pub fn estimate_normals_with(
    cloud: &Cloud,
    backend: &Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<Vec<[f32; 3]>, ProjectError> {
    let opts = ProjectOptions {
        iterations: 1,
        ..Default::default()
    };
    let out = project(cloud, &opts, backend, progress)?;
    let mut normals: Vec<[f32; 3]> = orientation_hints(cloud, 0..cloud.len())
        .iter()
        .map(|h| [h[0], h[1], h[2]])
        .collect();
    for (k, &i) in out.index.iter().enumerate() {
        normals[i] = out.points.nrm[k];
    }
    Ok(normals)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plane of 40 x 40 samples, spacing 1, at height `z`, with noise of
    /// `noise` spacings along z (a fixed hash, no dependency).
    fn plane(z: f32, noise: f32) -> Vec<[f32; 3]> {
        (0..1600u32)
            .map(|i| {
                // two uniform hashes -> roughly Gaussian (sum of 4 uniforms)
                let u = |k: u32| {
                    let x = (i
                        .wrapping_mul(2654435761)
                        .wrapping_add(k.wrapping_mul(40503)))
                        ^ (i >> 3);
                    (x.wrapping_mul(0x9E37_79B9) >> 8) as f32 / (1u32 << 24) as f32
                };
                let g = (u(1) + u(2) + u(3) + u(4) - 2.0) * 1.732;
                [(i % 40) as f32, (i / 40) as f32, z + noise * g]
            })
            .collect()
    }

    #[test]
    fn points_on_a_line_are_refused_and_a_thin_strip_is_not() {
        let line: Vec<[f32; 3]> = (0..200)
            .map(|i| [i as f32 * 0.3, i as f32 * 0.6, 1.0 - i as f32 * 0.2])
            .collect();
        let cloud = |pos: Vec<[f32; 3]>| Cloud {
            pos,
            ..Default::default()
        };
        let err = CloudSetup::new(&cloud(line.clone()), None, H_PER_SPACING, None, 2).err();
        assert!(matches!(err, Some(ProjectError::OnALine(200))), "{err:?}");
        // a strip 3 samples wide along the same line is a surface
        let mut strip = line.clone();
        for d in [0.3f32, 0.6] {
            strip.extend(line.iter().map(|p| [p[0] + d, p[1] - 0.5 * d, p[2] + 0.1]));
        }
        assert!(CloudSetup::new(&cloud(strip), None, H_PER_SPACING, None, 2).is_ok());
    }

    #[test]
    fn sym3_eigenvalues_of_a_rotated_diagonal() {
        // R diag(1, 4, 9) R^T with R a rotation by 30 degrees about z
        let (s, c) = (0.5f64, 0.75f64.sqrt());
        let (a, d, b) = (
            c * c + 4.0 * s * s,
            s * s + 4.0 * c * c,
            c * s * (1.0 - 4.0),
        );
        let e = sym3_eigenvalues([a, b, 0.0, d, 0.0, 9.0]);
        for (got, want) in e.iter().zip([1.0, 4.0, 9.0]) {
            assert!((got - want).abs() < 1e-9, "{e:?}");
        }
        assert_eq!(
            sym3_eigenvalues([3.0, 0.0, 0.0, 1.0, 0.0, 2.0]),
            [1.0, 2.0, 3.0]
        );
    }

    /// A plane and a rod of radius `r` 20 spacings above it (rings 0.9
    /// apart, samples about 1 apart around them).
    fn rod_over_plane(r: f32) -> Vec<[f32; 3]> {
        let mut pos = plane(0.0, 0.0);
        let per = (std::f32::consts::TAU * r).round() as usize;
        for k in 0..40 {
            for a in 0..per {
                let t = (a as f32 + 0.5 * (k % 2) as f32) * std::f32::consts::TAU / per as f32;
                pos.push([5.0 + k as f32 * 0.9, 20.0 + r * t.cos(), 20.0 + r * t.sin()]);
            }
        }
        pos
    }

    /// Render's h 1.75 and rho 3.5 (spacing 1): a rod of radius 1.8, whose
    /// balls wrap around it, shrinks h; one of radius 3 (1.7 h), which a
    /// fit follows, keeps it, as does the plane beside both and every
    /// sample of a noisy plane (noise 0.5 spacings: 131 of its samples
    /// shrank without the median rule); the rod alone, whose median bends,
    /// shrinks all the same. Measured: radius 1.6
    /// and 2 shrink all their samples, 2.5 and more none; 1.2 (0.7 h) 10%,
    /// a rod that no ball down to 0.51 h stops wrapping around.
    #[test]
    fn a_thin_rod_shrinks_h_and_thick_rods_flat_or_noisy_planes_keep_it() {
        let (h, rho) = (1.75f32, 3.5f32);
        for (r, thin) in [(1.8, true), (3.0, false)] {
            let pos = rod_over_plane(r);
            let (nb, _) = local_spacing(&pos);
            let mut ratio = vec![1.0f32; pos.len()];
            let n = bend_ratios(&pos, &nb, &mut ratio, h, rho);
            let rod = &ratio[1600..];
            let shrunk = rod.iter().filter(|&&x| x < 1.0).count();
            assert_eq!(n, shrunk, "radius {r}: only the rod's samples shrink");
            if thin {
                assert!(
                    shrunk * 10 >= rod.len() * 9,
                    "radius {r}: {shrunk} of {} shrank",
                    rod.len()
                );
            } else {
                assert_eq!(shrunk, 0, "radius {r}");
            }
            let least = BEND_STEP.powi(BEND_STEPS) - 1e-6;
            assert!(rod.iter().all(|&x| x >= least), "at most BEND_STEPS steps");
            assert!(ratio[..1600].iter().all(|&x| x == 1.0), "the plane keeps h");
            // a ratio grown by the spacing shrinks by the same steps
            let mut grown = vec![2.0f32; pos.len()];
            bend_ratios(&pos, &nb, &mut grown, h, rho);
            assert!(grown[..1600].iter().all(|&x| x == 2.0));
        }
        // the rod alone: its median flatness is high, but falls with h
        // (a bend, not noise), so the rod still shrinks
        let rod: Vec<[f32; 3]> = rod_over_plane(1.8)[1600..].to_vec();
        let (nb, _) = local_spacing(&rod);
        let mut ratio = vec![1.0f32; rod.len()];
        let n = bend_ratios(&rod, &nb, &mut ratio, h, rho);
        assert!(
            n * 10 >= rod.len() * 9,
            "the rod alone: {n} of {} shrank",
            rod.len()
        );
        // a noisy plane: every sample's flatness is raised alike
        let noisy = plane(0.0, 0.5);
        let (nb, _) = local_spacing(&noisy);
        let mut ratio = vec![1.0f32; noisy.len()];
        assert_eq!(bend_ratios(&noisy, &nb, &mut ratio, h, rho), 0);
    }

    /// A flat lattice has the same density everywhere: its corners, whose
    /// neighbours lie to one side (own spacing 2x the median), keep the
    /// global h; the sparse side of a density step grows its own.
    #[test]
    fn a_lattice_rim_keeps_h_and_a_density_step_grows_it() {
        let grid: Vec<[f32; 3]> = (0..900)
            .map(|i| [(i % 30) as f32, (i / 30) as f32, 0.0])
            .collect();
        let (nb, d8) = local_spacing(&grid);
        let r = spacing_ratios(&grid, &d8, &nb);
        for c in [0, 29, 870, 899] {
            assert_eq!(r[c], 1.0, "corner {c}: {}", r[c]);
        }
        let most = r.iter().copied().fold(1.0f32, f32::max);
        assert!(most <= 1.2, "largest ratio on a lattice {most}");
        // spacing 1 for x < 30, 3 beyond: the sparse samples nearest the step
        let mut step: Vec<[f32; 3]> = (0..1800)
            .map(|i| [(i % 30) as f32, (i / 30) as f32, 0.0])
            .collect();
        step.extend((0..400).map(|i| [30.0 + 3.0 * (i % 20) as f32, 3.0 * (i / 20) as f32, 0.0]));
        let (nb, d8) = local_spacing(&step);
        let r = spacing_ratios(&step, &d8, &nb);
        let near: Vec<f32> = (1800..2200)
            .filter(|&i| {
                let p = step[i];
                p[0] == 33.0 && p[1] > 6.0 && p[1] < 50.0
            })
            .map(|i| r[i])
            .collect();
        assert!(!near.is_empty());
        assert!(
            near.iter().all(|&x| x >= 1.5),
            "sparse side of the step: {near:?}"
        );
    }
}
