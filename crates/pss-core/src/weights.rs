//! Volume weights and candidate selection (ALGORITHM.md section 2).
//!
//! Every voxel gets one weight: `q1` (iso mode) or `q2` (gradient mode) when it
//! passes the candidate test, 0 otherwise and for missing (NaN) samples. The
//! kernels read only this weight volume: a voxel with weight 0 is not a
//! neighbour. Candidates are the voxels with a weight, with the direction of
//! decreasing value (outward for bright objects) as their first normal.

use crate::Volume;
use rayon::prelude::*;

/// Which surface to extract, and how thick its candidate band is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Surface {
    /// The paper's iso band, in value units: weight `q1 = exp(-(v - f)^2 / k^2)`,
    /// candidates `|v - f| < tau`. On a volume whose values change slowly
    /// across the surface this band is many voxels thick.
    Iso { value: f32, k: f32, tau: f32 },
    /// The iso band by estimated distance, in voxel units: `d = (v - f) /
    /// |grad v|` (Sobel gradient, which noise does not widen), weight
    /// `exp(-d^2 / k^2)`, candidates `|d| < tau`: about `2 tau` voxels thick
    /// on any volume. Voxels at the iso-value with a vanishing gradient are
    /// skipped and counted. `edges`: also the nearer end of every
    /// marching-cubes edge the band leaves bare (`add_edge_voxels`; off when
    /// a band was asked for by its width).
    IsoDistance {
        value: f32,
        k: f32,
        tau: f32,
        edges: bool,
    },
    /// High gradient magnitude: `q2 = (|grad f| / max |grad f|)^2`,
    /// candidates `q2 > tau`.
    Gradient { tau: f32 },
    /// High gradient magnitude near its ridge: candidates have `q2 > tau`
    /// and lie within `band` voxels of the maximum of `|grad f|` along the
    /// gradient (the vertex of the parabola through `|grad f|` one voxel
    /// behind, at and one voxel ahead of the voxel: non-maximum suppression
    /// with a distance), weight `q2 exp(-d^2 / k^2)`.
    GradientRidge { tau: f32, k: f32, band: f32 },
}

/// The weight volume and the compacted candidates.
pub struct Weights {
    /// One weight per voxel, same layout as the volume (of a slab: its
    /// core's slices, [`compute_slab`]).
    pub w: Vec<f32>,
    /// Candidate positions relative to the volume origin in voxel units
    /// (world / [`Volume::voxel_unit`]), as the kernels see them; `.w = 0`.
    pub pos: Vec<[f32; 4]>,
    /// Unit initial normals (`-grad f / |grad f|`); `.w` the first-order
    /// distance `t0 = (f - iso) / |grad f|` along them to the iso-surface
    /// with the distance band (where the predictor centres its
    /// neighbourhood), 0 otherwise.
    pub nrm: Vec<[f32; 4]>,
    /// Candidates skipped because their gradient vanishes.
    pub zero_gradient: usize,
    /// Voxels of the distance band left out because no value around them
    /// lies on the other side of the iso-value within `tau` of it.
    pub no_crossing: usize,
    /// Voxels added at the ends of marching cubes' edges that had no
    /// candidate at either end (`add_edge_voxels`).
    pub edge_voxels: usize,
}

/// Sobel gradient at voxel `(i, j, k)` in value units per world unit:
/// derivative `[-1, 0, 1]` along the axis, smoothing `[1, 2, 1]` across,
/// normalised to a central difference. Borders replicate; missing samples
/// take the centre value.
pub fn sobel_gradient(vol: &Volume, i: usize, j: usize, k: usize) -> [f32; 3] {
    sobel_gradient_in(vol, i, j, k, vol.spacing.map(|s| s as f32))
}

/// [`sobel_gradient`] per unit of the spacing `sp` (the kernels': [`Volume::kernel_spacing`]).
pub fn sobel_gradient_in(vol: &Volume, i: usize, j: usize, k: usize, sp: [f32; 3]) -> [f32; 3] {
    let [nx, ny, nz] = vol.dims;
    let c = vol.data[vol.index(i, j, k)];
    // the 3x3x3 neighbourhood, read once (direct offsets inside the volume,
    // clamped at its borders), missing samples replaced by the centre
    let mut n = [0f32; 27];
    let interior = i > 0 && j > 0 && k > 0 && i + 1 < nx && j + 1 < ny && k + 1 < nz;
    if interior {
        // nine rows of three, one bounds check each
        for (r, row) in n.chunks_exact_mut(3).enumerate() {
            let (dj, dk) = (r % 3, r / 3);
            let at = vol.index(i - 1, j + dj - 1, k + dk - 1);
            for (o, &v) in row.iter_mut().zip(&vol.data[at..at + 3]) {
                *o = if v.is_finite() { v } else { c };
            }
        }
    } else {
        let mut m = 0;
        for dk in -1i64..=1 {
            for dj in -1i64..=1 {
                for di in -1i64..=1 {
                    let ii = (i as i64 + di).clamp(0, nx as i64 - 1) as usize;
                    let jj = (j as i64 + dj).clamp(0, ny as i64 - 1) as usize;
                    let kk = (k as i64 + dk).clamp(0, nz as i64 - 1) as usize;
                    let v = vol.data[vol.index(ii, jj, kk)];
                    n[m] = if v.is_finite() { v } else { c };
                    m += 1;
                }
            }
        }
    }
    let at =
        |di: i64, dj: i64, dk: i64| -> f32 { n[((dk + 1) * 9 + (dj + 1) * 3 + (di + 1)) as usize] };
    const S: [f32; 3] = [1.0, 2.0, 1.0];
    let mut g = [0f32; 3];
    for a in -1i64..=1 {
        for b in -1i64..=1 {
            let s = S[(a + 1) as usize] * S[(b + 1) as usize];
            g[0] += s * (at(1, a, b) - at(-1, a, b));
            g[1] += s * (at(a, 1, b) - at(a, -1, b));
            g[2] += s * (at(a, b, 1) - at(a, b, -1));
        }
    }
    // sum of the smoothing weights is 16; central difference spans 2 spacings
    [
        g[0] / (32.0 * sp[0]),
        g[1] / (32.0 * sp[1]),
        g[2] / (32.0 * sp[2]),
    ]
}

/// [`sobel_gradient_in`] for the voxels `1 .. nx - 1` of the interior row
/// `(j, k)` (`0 < j < ny - 1`, `0 < k < nz - 1`) of a volume whose nine rows
/// around it hold finite samples only: the same operations in the same
/// order, so the same bits, but a row at a time over contiguous slices (the
/// compiler vectorises across the row). `out[i]` is voxel `i`'s gradient;
/// `out[0]` and `out[nx - 1]` are left as they are.
pub fn sobel_row(vol: &Volume, j: usize, k: usize, sp: [f32; 3], out: &mut [[f32; 3]]) {
    let [nx, ny, nz] = vol.dims;
    assert!(j > 0 && k > 0 && j + 1 < ny && k + 1 < nz && nx >= 3 && out.len() == nx);
    let row = |dj: usize, dk: usize| {
        let at = vol.index(0, j + dj - 1, k + dk - 1);
        &vol.data[at..at + nx]
    };
    // the nine rows, [dk][dj] for offsets -1, 0, 1
    let r: [[&[f32]; 3]; 3] = [0, 1, 2].map(|dk| [0, 1, 2].map(|dj| row(dj, dk)));
    const S: [f32; 3] = [1.0, 2.0, 1.0];
    let m = nx - 2;
    let (mut gx, mut gy, mut gz) = (vec![0f32; m], vec![0f32; m], vec![0f32; m]);
    for a in 0..3 {
        for b in 0..3 {
            let s = S[a] * S[b];
            // g[0]: at(1, a, b) - at(-1, a, b), rows (dj, dk) = (a, b)
            let x = r[b][a];
            // g[1]: at(a, 1, b) - at(a, -1, b), column offset a, rows dk = b
            let (yp, ym) = (r[b][2], r[b][0]);
            // g[2]: at(a, b, 1) - at(a, b, -1), column offset a, rows dj = b
            let (zp, zm) = (r[2][b], r[0][b]);
            // voxel i = t + 1 reads columns t + a (a = 0, 1, 2); slices of
            // the row's length, so the loops carry no bounds checks
            let (xp, xm) = (&x[2..2 + m], &x[..m]);
            let (yp, ym) = (&yp[a..a + m], &ym[a..a + m]);
            let (zp, zm) = (&zp[a..a + m], &zm[a..a + m]);
            for (o, (p, q)) in gx.iter_mut().zip(xp.iter().zip(xm)) {
                *o += s * (p - q);
            }
            for (o, (p, q)) in gy.iter_mut().zip(yp.iter().zip(ym)) {
                *o += s * (p - q);
            }
            for (o, (p, q)) in gz.iter_mut().zip(zp.iter().zip(zm)) {
                *o += s * (p - q);
            }
        }
    }
    for (t, o) in out[1..nx - 1].iter_mut().enumerate() {
        *o = [
            gx[t] / (32.0 * sp[0]),
            gy[t] / (32.0 * sp[1]),
            gz[t] / (32.0 * sp[2]),
        ];
    }
}

/// `|g|` in f64, so that gradients of tiny or huge values (1e-24 squared
/// underflows float32) keep their length.
fn norm3(g: [f32; 3]) -> f32 {
    let [x, y, z] = g.map(|c| c as f64);
    (x * x + y * y + z * z).sqrt() as f32
}

/// Trilinear sample of `m` (a volume-shaped array) at the voxel `at` moved
/// by `d` index steps, clamped to the volume. The fractions come from `d`
/// alone, so the result does not depend on where the volume's first slice
/// lies (a slab gives the whole volume's bits).
fn trilinear(m: &[f32], dims: [usize; 3], at: [usize; 3], d: [f32; 3]) -> f32 {
    let [nx, ny, _] = dims;
    // per axis: the lower and upper index and the fraction between them
    let axis = |a: usize| {
        let fl = d[a].floor();
        let lo = at[a] as i64 + fl as i64;
        let top = dims[a] as i64 - 1;
        if lo < 0 {
            (0, 0, 0.0)
        } else if lo >= top {
            (top as usize, top as usize, 0.0)
        } else {
            (lo as usize, lo as usize + 1, d[a] - fl)
        }
    };
    let ((i, i1, fx), (j, j1, fy), (k, k1, fz)) = (axis(0), axis(1), axis(2));
    let at = |i: usize, j: usize, k: usize| m[(k * ny + j) * nx + i];
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let y0 = lerp(
        lerp(at(i, j, k), at(i1, j, k), fx),
        lerp(at(i, j1, k), at(i1, j1, k), fx),
        fy,
    );
    let y1 = lerp(
        lerp(at(i, j, k1), at(i1, j, k1), fx),
        lerp(at(i, j1, k1), at(i1, j1, k1), fx),
        fy,
    );
    lerp(y0, y1, fz)
}

/// The distance band's weight of voxel `idx` (`[f, k, tau]`, spacing `sp` in
/// voxel units): `exp(-d^2 / k^2)` for `|d| < tau`, `d = (v - f) / |grad v|`;
/// 0 outside the band and for missing samples; -1 marks a voxel at the
/// iso-value whose gradient vanishes.
fn distance_weight(
    vol: &Volume,
    sp: [f32; 3],
    [value, k, tau]: [f32; 3],
    [idx, i, j, kk]: [usize; 4],
) -> f32 {
    let f = vol.data[idx];
    if !f.is_finite() {
        return 0.0;
    }
    weight_of(f, sobel_gradient_in(vol, i, j, kk, sp), [value, k, tau])
}

/// [`distance_weight`] of a finite value `f` whose Sobel gradient is `g`.
fn weight_of(f: f32, g: [f32; 3], [value, k, tau]: [f32; 3]) -> f32 {
    let g = norm3(g);
    if !(g > 0.0) || !g.is_finite() {
        return if f == value { -1.0 } else { 0.0 };
    }
    let d = (f - value) / g;
    if d.abs() < tau {
        (-(d * d) / (k * k)).exp()
    } else {
        0.0
    }
}

/// Edge of the blocks of [`SkipBound`] (voxels).
const SKIP_BLOCK: usize = 8;

/// A bound that lets the distance band skip the Sobel gradient far from the
/// surface, with the same weights: in a block of `SKIP_BLOCK^3` voxels whose
/// values (the block grown by the one voxel Sobel reads, NaN left out; an
/// infinite value skips nothing of its block) span `hi - lo`, every Sobel
/// component is at most `(hi - lo) / (2 s_a)`, so `|grad| <= (hi - lo) / 2 *
/// sqrt(sum 1 / s_a^2)`, and a voxel with `|v - f| >= tau` times that bound
/// has `|d| >= tau`: no weight. The margin (1e-3)
/// covers the float32 rounding of the gradient and of `d`.
struct SkipBound {
    nb: [usize; 3],
    /// Per block: `tau * bound * (1 + 1e-3)`; 0 where nothing may be skipped.
    far: Vec<f64>,
}

impl SkipBound {
    fn new(vol: &Volume, sp: [f32; 3], tau: f32) -> SkipBound {
        let [nx, ny, nz] = vol.dims;
        let nb = [nx, ny, nz].map(|n| n.div_ceil(SKIP_BLOCK));
        let c = 0.5
            * (0..3)
                .map(|a| 1.0 / (sp[a] as f64).powi(2))
                .sum::<f64>()
                .sqrt();
        let far = (0..nb[0] * nb[1] * nb[2])
            .into_par_iter()
            .map(|b| {
                let (bi, bj, bk) = (b % nb[0], (b / nb[0]) % nb[1], b / (nb[0] * nb[1]));
                let lo3 = [bi, bj, bk].map(|x| (x * SKIP_BLOCK).saturating_sub(1));
                let hi3 =
                    [(bi, nx), (bj, ny), (bk, nz)].map(|(x, n)| ((x + 1) * SKIP_BLOCK + 1).min(n));
                let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
                for k in lo3[2]..hi3[2] {
                    for j in lo3[1]..hi3[1] {
                        let row = vol.index(lo3[0], j, k);
                        // min / max skip NaN; an infinity makes the bound
                        // infinite, so nothing of its block is skipped
                        for &v in &vol.data[row..row + (hi3[0] - lo3[0])] {
                            lo = lo.min(v);
                            hi = hi.max(v);
                        }
                    }
                }
                let bound = (hi as f64 - lo as f64) * c * tau as f64 * (1.0 + 1e-3);
                if bound.is_finite() {
                    bound
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        SkipBound { nb, far }
    }

    /// Whether voxel `(i, j, k)`, `d = v - f` from the iso-value, certainly
    /// lies outside the band. A voxel at the iso-value is never skipped
    /// (its gradient may vanish, which is counted).
    fn far(&self, d: f32, i: usize, j: usize, k: usize) -> bool {
        let b = ((k / SKIP_BLOCK) * self.nb[1] + j / SKIP_BLOCK) * self.nb[0] + i / SKIP_BLOCK;
        let d = (d as f64).abs();
        d > 0.0 && d >= self.far[b]
    }
}

/// `f([idx, i, j, k])` for every voxel, in parallel, row by row (no index
/// is divided out per voxel), through [`per_row`].
fn per_voxel<T: Send + Default + Clone>(
    vol: &Volume,
    label: &str,
    progress: &dyn Fn(&str, usize, usize),
    f: impl Fn([usize; 4]) -> T + Sync,
) -> Vec<T> {
    per_row(vol, label, progress, |j, k, row| {
        let start = vol.index(0, j, k);
        for (i, o) in row.iter_mut().enumerate() {
            *o = f([start + i, i, j, k]);
        }
    })
}

/// `f(j, k, row)` for every row of voxels (`row` its outputs, voxel `i`
/// at `row[i]`), in parallel, a few slices at a time, telling `progress`
/// the slices done after each group (from the calling thread).
fn per_row<T: Send + Default + Clone>(
    vol: &Volume,
    label: &str,
    progress: &dyn Fn(&str, usize, usize),
    f: impl Fn(usize, usize, &mut [T]) + Sync,
) -> Vec<T> {
    per_row_with(vol, label, progress, |j, k, row| f(j, k, row)).0
}

/// [`per_row`], keeping what `f` returns for each row (rows in volume
/// order, `j + k * ny`).
fn per_row_with<T: Send + Default + Clone, R: Send>(
    vol: &Volume,
    label: &str,
    progress: &dyn Fn(&str, usize, usize),
    f: impl Fn(usize, usize, &mut [T]) -> R + Sync,
) -> (Vec<T>, Vec<R>) {
    let [nx, ny, nz] = vol.dims;
    let plane = nx * ny;
    let mut out = vec![T::default(); vol.len()];
    let mut kept = Vec::with_capacity(ny * nz);
    if plane == 0 {
        return (out, kept);
    }
    // about 32 groups, each at least a few slices
    let group = nz.div_ceil(32).max(4).min(nz.max(1));
    for (g, slices) in out.chunks_mut(group * plane).enumerate() {
        let rows: Vec<R> = slices
            .par_chunks_mut(nx)
            .enumerate()
            .map(|(r, row)| f(r % ny, g * group + r / ny, row))
            .collect();
        kept.extend(rows);
        progress(label, ((g + 1) * group).min(nz), nz);
    }
    (out, kept)
}

/// Computes the weight volume and the candidates.
pub fn compute(vol: &Volume, surface: Surface) -> Weights {
    compute_with_progress(vol, surface, &|_, _, _| {})
}

/// [`compute`], telling `progress` (stage, slices done, slices) as it goes.
pub fn compute_with_progress(
    vol: &Volume,
    surface: Surface,
    progress: &dyn Fn(&str, usize, usize),
) -> Weights {
    compute_slab(vol, surface, SlabFrame::whole(vol), progress)
}

/// Where a z slab lies in its volume, for [`compute_slab`]: the slab holds
/// slices `at ..` of the volume, and the weights and candidates of its
/// slices `core.0 .. core.1` (counted from the slab's first) are wanted.
/// Around the core the slab must hold [`slab_halo`] slices (fewer only at
/// the volume's ends): then every weight is the one the whole volume gives,
/// bit for bit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlabFrame {
    pub at: usize,
    pub core: (usize, usize),
    /// The gradient modes' largest `|grad f|` over the whole volume
    /// ([`gradient_max`]); `None`: the slab's own (a whole volume).
    pub grad_max: Option<f32>,
}

impl SlabFrame {
    /// The whole volume as one slab.
    pub fn whole(vol: &Volume) -> SlabFrame {
        SlabFrame {
            at: 0,
            core: (0, vol.dims[2]),
            grad_max: None,
        }
    }
}

/// Slices a slab holds on either side of its core (see [`SlabFrame`]) for
/// kernel spacing `sz` along z: the Sobel gradient reads one, the ridge
/// mode's `|grad f|` one voxel unit along the gradient (up to `1 / sz`
/// slices, and the one beyond for the interpolation), each read through a
/// Sobel gradient.
pub fn slab_halo(sz: f32) -> usize {
    (1.0 / sz as f64).ceil() as usize + 2
}

/// The largest `|grad f|` (Sobel, kernel spacing, finite voxels) over the
/// slices `core` of `vol` (a slab holding a halo of one slice around them,
/// or the whole volume).
pub fn gradient_max(vol: &Volume, core: (usize, usize)) -> f32 {
    let [nx, ny, _] = vol.dims;
    let sp = vol.kernel_spacing();
    (core.0 * nx * ny..core.1 * nx * ny)
        .into_par_iter()
        .map(|idx| gradient_magnitude(vol, sp, voxel_at(vol, idx)))
        .reduce(|| 0.0f32, f32::max)
}

/// `[idx, i, j, k]` of the voxel at flat index `idx`.
fn voxel_at(vol: &Volume, idx: usize) -> [usize; 4] {
    let [nx, ny, _] = vol.dims;
    [idx, idx % nx, (idx / nx) % ny, idx / (nx * ny)]
}

/// `|grad f|` at voxel `idx` (Sobel, spacing `sp`), 0 at a missing sample:
/// the gradient modes' magnitude.
fn gradient_magnitude(vol: &Volume, sp: [f32; 3], [idx, i, j, k]: [usize; 4]) -> f32 {
    if !vol.data[idx].is_finite() {
        return 0.0;
    }
    norm3(sobel_gradient_in(vol, i, j, k, sp))
}

/// The weights of the slices `frame.core` of the slab `vol` (`w` holds
/// those slices only) and their candidates, positioned in the whole volume
/// (slice `frame.at + k`), the same bits the whole volume gives.
pub fn compute_slab(
    vol: &Volume,
    surface: Surface,
    frame: SlabFrame,
    progress: &dyn Fn(&str, usize, usize),
) -> Weights {
    let [nx, ny, _] = vol.dims;
    let plane = nx * ny;
    let (c0, c1) = frame.core;
    assert!(c0 <= c1 && c1 <= vol.dims[2], "core {c0}..{c1} of a slab");
    // the kernels' frame: voxel units, so no threshold depends on the scale
    let sp = vol.kernel_spacing();
    let mut at_iso_flat = 0;
    let mut no_crossing = 0;
    let mut edge_voxels = 0;
    // the candidates, row by row, where the weights' pass found them
    let mut found: Option<Vec<RowCandidates>> = None;
    let w: Vec<f32> = match surface {
        Surface::Iso { value, k, tau } => vol
            .data
            .par_iter()
            .map(|&f| {
                let d = value - f;
                if f.is_finite() && d.abs() < tau {
                    (-(d * d) / (k * k)).exp()
                } else {
                    0.0
                }
            })
            .collect(),
        Surface::IsoDistance {
            value,
            k,
            tau,
            edges,
        } => {
            let skip = SkipBound::new(vol, sp, tau);
            let [_, ny, nz] = vol.dims;
            // interior rows of a volume without missing samples take the
            // Sobel gradient a row at a time (the same bits, vectorised)
            let finite = vol.data.par_iter().all(|v| v.is_finite());
            let band = [value, k, tau];
            // -1 marks a voxel at the iso-value whose gradient vanishes
            // each row's Sobel gradients at its band voxels (row-wise rows
            // only), for their candidates below: the same bits
            // sobel_gradient_in gives, not taken twice
            let (mut w, grads): (Vec<f32>, Vec<RowGradients>) =
                per_row_with(vol, "weights", progress, |j, kk, out| {
                    let start = vol.index(0, j, kk);
                    let vals = &vol.data[start..start + nx];
                    let near = |i: usize| {
                        let f = vals[i];
                        !(f.is_finite() && skip.far(f - value, i, j, kk))
                    };
                    let fast = finite && nx >= 3 && j > 0 && kk > 0 && j + 1 < ny && kk + 1 < nz;
                    let mut kept = Vec::new();
                    if fast && (1..nx - 1).any(near) {
                        let mut g = vec![[0f32; 3]; nx];
                        sobel_row(vol, j, kk, sp, &mut g);
                        for i in 1..nx - 1 {
                            if near(i) {
                                out[i] = weight_of(vals[i], g[i], band);
                                if out[i] > 0.0 {
                                    kept.push((i as u32, g[i]));
                                }
                            }
                        }
                        for i in [0, nx - 1] {
                            if near(i) {
                                out[i] = distance_weight(vol, sp, band, [start + i, i, j, kk]);
                            }
                        }
                    } else if !fast {
                        for (i, o) in out.iter_mut().enumerate() {
                            if near(i) {
                                *o = distance_weight(vol, sp, band, [start + i, i, j, kk]);
                            }
                        }
                    } else {
                        for i in [0, nx - 1] {
                            if near(i) {
                                out[i] = distance_weight(vol, sp, band, [start + i, i, j, kk]);
                            }
                        }
                    }
                    kept.sort_unstable_by_key(|e| e.0);
                    kept
                });
            // before the crossing test: a band voxel it drops still counts as
            // a candidate nearby here, in bricks as in the whole volume (its
            // -1, a voxel at the iso-value, counts as none)
            if edges {
                edge_voxels = add_edge_voxels(vol, sp, value, k, (c0, c1), &mut w);
            }
            // one pass over the core's rows: the flat voxels zeroed, the
            // crossing test (drop_without_crossing's), the candidates
            let reach = crossing_reach(sp, tau);
            let rows: Vec<RowCandidates> = w[c0 * plane..c1 * plane]
                .par_chunks_mut(nx)
                .enumerate()
                .map(|(r, row)| {
                    let (j, kk) = (r % ny, c0 + r / ny);
                    let start = vol.index(0, j, kk);
                    let known = &grads[kk * ny + j];
                    let mut at = 0;
                    let mut out = RowCandidates::default();
                    for (i, x) in row.iter_mut().enumerate() {
                        if *x < 0.0 {
                            *x = 0.0;
                            out.flat += 1;
                            continue;
                        }
                        if !(*x > 0.0) {
                            continue;
                        }
                        if !has_crossing(vol, value, reach, [i, j, kk]) {
                            *x = 0.0;
                            out.no_crossing += 1;
                            continue;
                        }
                        while at < known.len() && (known[at].0 as usize) < i {
                            at += 1;
                        }
                        let g = match known.get(at) {
                            Some(&(ki, g)) if ki as usize == i => g,
                            _ => sobel_gradient_in(vol, i, j, kk, sp),
                        };
                        match candidate_at(vol, sp, surface, frame.at, [i, j, kk, start + i], g, *x)
                        {
                            Some(c) => out.found.push(c),
                            None => out.zero += 1,
                        }
                    }
                    out
                })
                .collect();
            at_iso_flat = rows.iter().map(|r| r.flat).sum();
            no_crossing = rows.iter().map(|r| r.no_crossing).sum();
            found = Some(rows);
            w
        }
        Surface::GradientRidge { tau, k, band } => {
            let mag: Vec<f32> = per_voxel(vol, "gradient", progress, |at| {
                gradient_magnitude(vol, sp, at)
            });
            let max = frame
                .grad_max
                .unwrap_or_else(|| mag.iter().cloned().fold(0.0f32, f32::max));
            (0..vol.len())
                .into_par_iter()
                .map(|idx| {
                    let m = mag[idx];
                    let q2 = if max > 0.0 {
                        (m / max) * (m / max)
                    } else {
                        0.0
                    };
                    if !(q2 > tau) {
                        return 0.0;
                    }
                    let (i, j, kk) = (idx % nx, (idx / nx) % ny, idx / (nx * ny));
                    let g = sobel_gradient_in(vol, i, j, kk, sp);
                    let l = norm3(g);
                    // one voxel unit along the gradient, in index steps
                    let s = [0, 1, 2].map(|a| g[a] / l / sp[a]);
                    let ahead = trilinear(&mag, vol.dims, [i, j, kk], s);
                    let behind = trilinear(&mag, vol.dims, [i, j, kk], s.map(|x| -x));
                    let curve = behind - 2.0 * m + ahead;
                    if !(curve < 0.0) {
                        return 0.0; // not a maximum along the gradient
                    }
                    let d = 0.5 * (behind - ahead) / curve;
                    if d.abs() < band {
                        q2 * (-(d * d) / (k * k)).exp()
                    } else {
                        0.0
                    }
                })
                .collect()
        }
        Surface::Gradient { tau } => {
            let mag: Vec<f32> = per_voxel(vol, "gradient", progress, |at| {
                gradient_magnitude(vol, sp, at)
            });
            let max = frame
                .grad_max
                .unwrap_or_else(|| mag.iter().cloned().fold(0.0f32, f32::max));
            mag.into_par_iter()
                .map(|m| {
                    let q2 = if max > 0.0 {
                        (m / max) * (m / max)
                    } else {
                        0.0
                    };
                    if q2 > tau {
                        q2
                    } else {
                        0.0
                    }
                })
                .collect()
        }
    };
    // the core's weights only, from here on
    let mut w = w;
    w.truncate(c1 * plane);
    w.drain(..c0 * plane);
    // row by row (no index divided out per voxel, a row without candidates
    // costs a scan): its candidates and its zero gradients
    let rows: Vec<RowCandidates> = match found {
        Some(rows) => rows,
        None => w
            .par_chunks(nx.max(1))
            .enumerate()
            .map(|(r, row)| {
                let (j, k) = (r % ny, c0 + r / ny);
                let start = vol.index(0, j, k);
                let mut out = RowCandidates::default();
                for (i, &wi) in row.iter().enumerate() {
                    if wi > 0.0 {
                        let g = sobel_gradient_in(vol, i, j, k, sp);
                        match candidate_at(vol, sp, surface, frame.at, [i, j, k, start + i], g, wi)
                        {
                            Some(c) => out.found.push(c),
                            None => out.zero += 1,
                        }
                    }
                }
                out
            })
            .collect(),
    };
    let zero_gradient = rows.iter().map(|r| r.zero).sum::<usize>() + at_iso_flat;
    let n: usize = rows.iter().map(|r| r.found.len()).sum();
    let (mut pos, mut nrm) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for row in rows {
        for (p, q) in row.found {
            pos.push(p);
            nrm.push(q);
        }
    }
    Weights {
        w,
        pos,
        nrm,
        zero_gradient,
        no_crossing,
        edge_voxels,
    }
}

/// A candidate voxel's position and first normal (`Weights::pos`, `Weights::nrm`).
type Candidate = ([f32; 4], [f32; 4]);

/// A row's Sobel gradients at its band voxels: `(i, gradient)`, by `i`.
type RowGradients = Vec<(u32, [f32; 3])>;

/// One row's candidates and what it left out.
#[derive(Default)]
struct RowCandidates {
    found: Vec<Candidate>,
    /// Band voxels whose gradient vanishes.
    zero: usize,
    /// Voxels at the iso-value whose gradient vanishes (weight -1).
    flat: usize,
    /// Band voxels without a crossing nearby (`drop_without_crossing`).
    no_crossing: usize,
}

/// Position and first normal of candidate voxel `[i, j, k, idx]` (`k` in
/// the slab, `at` the slab's first slice) of weight `wi` and Sobel gradient
/// `g`; None where the gradient vanishes.
fn candidate_at(
    vol: &Volume,
    sp: [f32; 3],
    surface: Surface,
    at: usize,
    [i, j, k, idx]: [usize; 4],
    g: [f32; 3],
    wi: f32,
) -> Option<Candidate> {
    let len = norm3(g);
    if !(len > 0.0) || !len.is_finite() {
        return None;
    }
    // exactly the kernels' voxel_pos: the f32 product, rounded once
    let p = [
        (i as f64 * sp[0] as f64) as f32,
        (j as f64 * sp[1] as f64) as f32,
        ((at + k) as f64 * sp[2] as f64) as f32,
        0.0,
    ];
    // the predictor starts its neighbourhood on the surface: the
    // first-order distance along -g (within the band's tau); the
    // value band runs the paper's predictor as written (0)
    let t0 = match surface {
        // no farther than the weight's distance: a marching-cubes edge
        // voxel's (add_edge_voxels) is the distance to its crossing
        Surface::IsoDistance { value, k: kw, .. } => {
            let d = (vol.data[idx] - value) / len;
            let bound = kw * (-wi.ln()).max(0.0).sqrt();
            d.clamp(-bound, bound)
        }
        _ => 0.0,
    };
    Some((p, [-g[0] / len, -g[1] / len, -g[2] / len, t0]))
}

/// Adds to the band, for each edge of marching cubes (two voxels along an
/// axis on either side of `value`) with no candidate at either end, its end
/// nearer the iso-value, weighted by the distance along the edge to its
/// crossing (linear; an upper bound of the distance to the surface):
/// `exp(-d^2 / k^2)`. Where slices lie far apart (spacing 1, 1, 5) or the
/// values step, the first-order distance `(V - f) / |grad V|` of both ends
/// can exceed the band, and the surface had no candidate there: holes in the
/// points up to 3 voxels wide. Only where the band left the surface bare:
/// an end with a band voxel among its axis neighbours is not added (a noisy
/// field's edges, whose ends the band's first-order distances leave out
/// while their neighbours are in). The core's rows `c0..c1` of `w` (the
/// slab's weights, before the crossing test); returns how many were added.
fn add_edge_voxels(
    vol: &Volume,
    sp: [f32; 3],
    value: f32,
    k: f32,
    (c0, c1): (usize, usize),
    w: &mut [f32],
) -> usize {
    let [nx, ny, nz] = vol.dims;
    let plane = nx * ny;
    let wr: &[f32] = w;
    let core = c0 * plane..c1 * plane;
    // per row, bit i: the voxel lies above the iso-value, and it is finite
    // and off it (a row without a crossing, within or to the next rows, is
    // passed over by words)
    let words = nx.div_ceil(64);
    let rows = ny * nz;
    let first = c0.saturating_sub(1) * ny;
    // the rows read: up to the slice above the core's last (its +z edges)
    let last = ((c1 + 1) * ny).min(rows);
    let bits: Vec<(Vec<u64>, Vec<u64>)> = (first..last)
        .into_par_iter()
        .map(|r| {
            let (j, kk) = (r % ny, r / ny);
            let at = vol.index(0, j, kk);
            let (mut up, mut ok) = (vec![0u64; words], vec![0u64; words]);
            for (i, &v) in vol.data[at..at + nx].iter().enumerate() {
                if v.is_finite() && v != value {
                    ok[i / 64] |= 1 << (i % 64);
                    if v > value {
                        up[i / 64] |= 1 << (i % 64);
                    }
                }
            }
            (up, ok)
        })
        .collect();
    let row_bits = |r: usize| &bits[r - first];
    // a band voxel among the six axis neighbours of `e` but `other`
    let beside = |e: usize, other: usize| {
        let (i, j, kk) = (e % nx, (e / nx) % ny, e / plane);
        let near = [
            (i > 0).then(|| e - 1),
            (i + 1 < nx).then(|| e + 1),
            (j > 0).then(|| e - nx),
            (j + 1 < ny).then(|| e + nx),
            (kk > 0).then(|| e - plane),
            (kk + 1 < nz).then(|| e + plane),
        ];
        near.into_iter()
            .flatten()
            .any(|x| x != other && wr[x] > 0.0)
    };
    // (index, weight) of the voxels to add, from the band as it is: each
    // edge seen once, from its lower end (rows from the slice below the core,
    // whose +z edges reach into it)
    let mut add: Vec<(usize, f32)> = (first..c1 * ny)
        .into_par_iter()
        .flat_map_iter(|r| {
            let (j, kk) = (r % ny, r / ny);
            let at = vol.index(0, j, kk);
            let (up, ok) = row_bits(r);
            let mut found = Vec::new();
            // the edges along a, as bits of their lower ends
            let mut along = |a: usize, n_up: &[u64], n_ok: &[u64], shift: bool, step: usize| {
                for wd in 0..words {
                    let (mut nu, mut no) = (n_up[wd], n_ok[wd]);
                    if shift {
                        // the next voxel in the row: bit i of the word holds i + 1
                        let carry = |x: &[u64]| if wd + 1 < words { x[wd + 1] << 63 } else { 0 };
                        nu = (nu >> 1) | carry(n_up);
                        no = (no >> 1) | carry(n_ok);
                    }
                    let mut cross = (up[wd] ^ nu) & ok[wd] & no;
                    if shift && wd + 1 == words && nx % 64 != 0 {
                        cross &= (1u64 << (nx % 64 - 1)) - 1;
                    }
                    while cross != 0 {
                        let b = cross.trailing_zeros() as usize;
                        cross &= cross - 1;
                        let me = at + wd * 64 + b;
                        let n = me + step;
                        if wr[me] > 0.0 || wr[n] > 0.0 {
                            continue;
                        }
                        let (v, u) = (vol.data[me], vol.data[n]);
                        // the end nearer the iso-value (ties: the lower one),
                        // at its distance along the edge to the crossing
                        let (end, d) = if (v - value).abs() <= (u - value).abs() {
                            (me, (value - v) / (u - v) * sp[a])
                        } else {
                            (n, (value - u) / (v - u) * sp[a])
                        };
                        // only where the band left the surface without a
                        // candidate: none beside this end either
                        if core.contains(&end) && !beside(end, me + n - end) {
                            found.push((end, (-(d * d) / (k * k)).exp().max(f32::MIN_POSITIVE)));
                        }
                    }
                }
            };
            along(0, up, ok, true, 1);
            if j + 1 < ny {
                let (nu, no) = row_bits(r + 1);
                along(1, nu, no, false, nx);
            }
            if kk + 1 < nz && r + ny < last {
                let (nu, no) = row_bits(r + ny);
                along(2, nu, no, false, plane);
            }
            found.into_iter()
        })
        .collect();
    // a voxel at the end of several edges: its nearest crossing
    add.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(b.1.total_cmp(&a.1)));
    add.dedup_by_key(|a| a.0);
    for &(i, x) in &add {
        w[i] = x;
    }
    add.len()
}

/// Zeroes the weight of each voxel of the core slices `core` whose
/// neighbourhood (the voxels within `tau` voxel units along each axis, at
/// least one, and at most `slab_halo - 1` slices) holds no finite value on
/// each side of `value`: the trilinear field has no crossing there, whatever
/// the first-order distance `(V - f) / |grad V|` said (a valley of the values
/// that nears the iso-value without reaching it; 3% of the MNI brain's
/// points at iso 90 lay there, up to 20 mm off the surface). Returns how
/// many. The weights' pass does the same in its single pass over the core
/// (`has_crossing`); this is the reference its test compares with.
#[cfg(test)]
fn drop_without_crossing(
    vol: &Volume,
    sp: [f32; 3],
    value: f32,
    tau: f32,
    (c0, c1): (usize, usize),
    w: &mut [f32],
) -> usize {
    let [nx, ny, _] = vol.dims;
    let plane = nx * ny;
    let reach = crossing_reach(sp, tau);
    w[c0 * plane..c1 * plane]
        .par_chunks_mut(nx)
        .enumerate()
        .map(|(r, row)| {
            let (j, k) = (r % ny, c0 + r / ny);
            let mut dropped = 0;
            for (i, x) in row.iter_mut().enumerate() {
                if *x > 0.0 && !has_crossing(vol, value, reach, [i, j, k]) {
                    *x = 0.0;
                    dropped += 1;
                }
            }
            dropped
        })
        .sum()
}

/// How far along each axis [`has_crossing`] looks: `tau` voxel units, at
/// least one voxel, at most `slab_halo - 1` slices.
fn crossing_reach(sp: [f32; 3], tau: f32) -> [usize; 3] {
    let reach = [0, 1, 2].map(|a| ((tau / sp[a]).ceil() as usize).max(1));
    [reach[0], reach[1], reach[2].min(slab_halo(sp[2]) - 1)]
}

/// Whether the voxels within `reach` of voxel `(i, j, k)` hold values on
/// both sides of `value` (either may equal it).
fn has_crossing(vol: &Volume, value: f32, reach: [usize; 3], [i, j, k]: [usize; 3]) -> bool {
    let [nx, ny, nz] = vol.dims;
    let (mut below, mut above) = (false, false);
    for kk in k.saturating_sub(reach[2])..(k + reach[2] + 1).min(nz) {
        for jj in j.saturating_sub(reach[1])..(j + reach[1] + 1).min(ny) {
            let at = vol.index(0, jj, kk);
            let lo = i.saturating_sub(reach[0]);
            let hi = (i + reach[0] + 1).min(nx);
            for &v in &vol.data[at + lo..at + hi] {
                below |= v <= value;
                above |= v >= value;
                if below && above {
                    return true;
                }
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The skip bound and the row-wise Sobel gradient change no weight:
    /// every voxel of noisy, stepped and flat volumes, with and without
    /// missing samples, anisotropic spacing, gets exactly what the Sobel
    /// gradient at every voxel gives.
    #[test]
    fn skipping_far_voxels_keeps_every_weight() {
        let dims = [37usize, 29, 23];
        let n = dims[0] * dims[1] * dims[2];
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        for case in 0..8 {
            let holes = case >= 4;
            let mut data = vec![0f32; n];
            for (idx, v) in data.iter_mut().enumerate() {
                let (i, j, k) = (
                    idx % dims[0],
                    (idx / dims[0]) % dims[1],
                    idx / (dims[0] * dims[1]),
                );
                let r = (((i as f32 - 18.0) * 0.7).powi(2)
                    + ((j as f32 - 14.0) * 1.3).powi(2)
                    + (k as f32 - 11.0).powi(2))
                .sqrt();
                *v = match case % 4 {
                    0 => 100.0 - 6.0 * r + 3.0 * rnd(), // smooth ramp with noise
                    1 => {
                        if r < 8.0 {
                            200.0
                        } else {
                            10.0
                        }
                    } // a step
                    2 => {
                        if i < 20 {
                            50.0
                        } else {
                            50.0 + (i - 20) as f32 * 0.01
                        }
                    } // flat, then a gentle slope
                    _ => (r * 0.9).sin() * 40.0 + 50.0, // several shells
                };
                if holes && rnd() < 0.01 {
                    *v = f32::NAN;
                }
            }
            let vol = Volume {
                dims,
                spacing: [0.8, 1.0, 2.1],
                origin: [0.0; 3],
                data,
                dtype: crate::DType::F32,
            };
            let sp = vol.kernel_spacing();
            for iso in [50.0f32, 60.0, 100.0] {
                let (k, tau) = (1.0, 1.0);
                let surface = Surface::IsoDistance {
                    value: iso,
                    k,
                    tau,
                    edges: true,
                };
                let got = compute(&vol, surface);
                let mut flat = 0;
                let mut want: Vec<f32> = (0..n)
                    .map(|idx| {
                        let w = distance_weight(&vol, sp, [iso, k, tau], voxel_at(&vol, idx));
                        if w < 0.0 {
                            flat += 1;
                        }
                        w.max(0.0)
                    })
                    .collect();
                add_edge_voxels(&vol, sp, iso, k, (0, dims[2]), &mut want);
                drop_without_crossing(&vol, sp, iso, tau, (0, dims[2]), &mut want);
                for idx in 0..n {
                    assert_eq!(
                        got.w[idx].to_bits(),
                        want[idx].to_bits(),
                        "case {case} iso {iso} voxel {idx}"
                    );
                }
                assert!(got.zero_gradient >= flat);
                // the candidates: each positive weight's, its gradient taken
                // voxel by voxel (the weights' pass reuses the row's)
                let want_c: Vec<Candidate> = (0..n)
                    .filter(|&idx| want[idx] > 0.0)
                    .filter_map(|idx| {
                        let [_, i, j, kk] = voxel_at(&vol, idx);
                        let g = sobel_gradient_in(&vol, i, j, kk, sp);
                        candidate_at(&vol, sp, surface, 0, [i, j, kk, idx], g, want[idx])
                    })
                    .collect();
                assert_eq!(got.pos.len(), want_c.len(), "case {case} iso {iso}");
                for (c, (p, q)) in want_c.iter().enumerate() {
                    assert_eq!(
                        got.pos[c].map(f32::to_bits),
                        p.map(f32::to_bits),
                        "case {case} iso {iso}"
                    );
                    assert_eq!(
                        got.nrm[c].map(f32::to_bits),
                        q.map(f32::to_bits),
                        "case {case} iso {iso}"
                    );
                }
            }
            if !holes {
                // the row-wise gradient against the voxel-wise one
                let mut g = vec![[f32::NAN; 3]; dims[0]];
                for (j, k) in [(1, 1), (14, 11), (dims[1] - 2, dims[2] - 2)] {
                    sobel_row(&vol, j, k, sp, &mut g);
                    for i in 1..dims[0] - 1 {
                        let want = sobel_gradient_in(&vol, i, j, k, sp);
                        assert_eq!(
                            g[i].map(f32::to_bits),
                            want.map(f32::to_bits),
                            "{case}: {i} {j} {k}"
                        );
                    }
                }
            }
        }
    }

    /// A valley of the values that nears the iso-value without reaching it
    /// (V = f + 0.2 + slopes 1 and 4 either side: first-order distance 0.8
    /// voxel beside its floor) gives no candidate; the same valley reaching
    /// below f does.
    #[test]
    fn a_valley_that_misses_the_iso_value_gives_no_candidates() {
        let dims = [24usize, 12, 12];
        for (lift, want_some) in [(0.2f32, false), (-1.0, true)] {
            let data = (0..dims[0] * dims[1] * dims[2])
                .map(|idx| {
                    let u = (idx % dims[0]) as f32 - 11.5;
                    90.0 + lift + if u > 0.0 { 4.0 * u } else { -u }
                })
                .collect();
            let vol = Volume {
                dims,
                spacing: [1.0; 3],
                origin: [0.0; 3],
                data,
                dtype: crate::DType::F32,
            };
            let got = compute(
                &vol,
                Surface::IsoDistance {
                    value: 90.0,
                    k: 1.0,
                    tau: 1.0,
                    edges: true,
                },
            );
            assert_eq!(
                !got.pos.is_empty(),
                want_some,
                "lift {lift}: {} candidates",
                got.pos.len()
            );
            assert_eq!(
                got.no_crossing > 0,
                !want_some,
                "lift {lift}: {}",
                got.no_crossing
            );
        }
    }
}
