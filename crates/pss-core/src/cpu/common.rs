//! Twin of `kernels-cl/common/pss_math.h`.

use super::flops::{self, add, add_lanes};
use crate::candidates::{Candidates, BY, BZ, CELL_WORDS};
use crate::grid::LANES;
use crate::Params;
use glam::{IVec3, Vec3};

/// Symmetric 3x3 matrix: xx, xy, xz, yy, yz, zz.
#[derive(Clone, Copy, Debug, Default)]
pub struct Sym3 {
    pub xx: f32,
    pub xy: f32,
    pub xz: f32,
    pub yy: f32,
    pub yz: f32,
    pub zz: f32,
}

impl Sym3 {
    pub fn add_outer(&mut self, d: Vec3, w: f32) {
        self.xx += w * d.x * d.x;
        self.xy += w * d.x * d.y;
        self.xz += w * d.x * d.z;
        self.yy += w * d.y * d.y;
        self.yz += w * d.y * d.z;
        self.zz += w * d.z * d.z;
    }
}

/// Orthonormal tangents of a unit normal (Duff et al. 2017).
pub fn frame_tangents(n: Vec3) -> (Vec3, Vec3) {
    let sgn = if n.z >= 0.0 { 1.0 } else { -1.0 };
    let a = -1.0 / (sgn + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + sgn * n.x * n.x * a, sgn * b, -sgn * n.x),
        Vec3::new(b, sgn + n.y * n.y * a, -n.y),
    )
}

/// [`frame_tangents`] of an array normal (the writers' disc frames).
pub fn tangents(n: [f32; 3]) -> ([f32; 3], [f32; 3]) {
    let (u, v) = frame_tangents(Vec3::from_array(n));
    (u.to_array(), v.to_array())
}

pub const INV_POWER_STEPS: usize = 8;

/// Smallest eigenvector of `c` by the inverse power method (adjugate of the
/// shifted matrix), started from and oriented like `prev`.
pub fn inverse_power(c: Sym3, prev: Vec3) -> Option<Vec3> {
    let tr = c.xx + c.yy + c.zz;
    if !(tr > 0.0) || !tr.is_finite() {
        return None;
    }
    let s = 1e-6 * tr;
    let (a, d, f) = (c.xx + s, c.yy + s, c.zz + s);
    let (b, e, cc) = (c.xy, c.yz, c.xz);
    let i00 = d * f - e * e;
    let i01 = cc * e - b * f;
    let i02 = b * e - cc * d;
    let i11 = a * f - cc * cc;
    let i12 = b * cc - a * e;
    let i22 = a * d - b * b;
    // a start with a small generic component: a start exactly orthogonal to
    // the normal (a plane's points "away from the centroid" lie in the plane)
    // would never turn towards it
    let mut x = prev + Vec3::new(2.67261e-4, 5.34522e-4, 8.01784e-4);
    for _ in 0..INV_POWER_STEPS {
        let y = Vec3::new(
            i00 * x.x + i01 * x.y + i02 * x.z,
            i01 * x.x + i11 * x.y + i12 * x.z,
            i02 * x.x + i12 * x.y + i22 * x.z,
        );
        let len = y.dot(y).sqrt();
        if !(len > 0.0) || !len.is_finite() {
            return None;
        }
        x = y / len;
    }
    if x.dot(prev) < 0.0 {
        x = -x;
    }
    Some(x)
}

/// Normal equations of `g(x,y) = A x^2 + B y^2 + C xy + D` (coordinates
/// scaled by 1/h); `m` is the upper triangle of the 4x4 matrix, row-major.
#[derive(Clone, Copy, Debug, Default)]
pub struct Poly4 {
    pub m: [f32; 10],
    pub r: [f32; 4],
}

impl Poly4 {
    pub fn add(&mut self, x: f32, y: f32, z: f32, w: f32) {
        let a = [x * x, y * y, x * y, 1.0];
        let mut k = 0;
        for i in 0..4 {
            for j in i..4 {
                self.m[k] += w * a[i] * a[j];
                k += 1;
            }
            self.r[i] += w * z * a[i];
        }
    }

    /// Cholesky solve with a small ridge: `(A, B, C, D)` in scaled units.
    pub fn solve(&self) -> Option<[f32; 4]> {
        let ridge = 1e-6 * (self.m[0] + self.m[4] + self.m[7] + self.m[9]);
        let mut a = [[0f32; 4]; 4];
        let mut k = 0;
        for i in 0..4 {
            for j in i..4 {
                a[i][j] = self.m[k];
                a[j][i] = self.m[k];
                k += 1;
            }
            a[i][i] += ridge;
        }
        let mut l = [[0f32; 4]; 4];
        for j in 0..4 {
            let mut s = a[j][j];
            for q in 0..j {
                s -= l[j][q] * l[j][q];
            }
            if !(s > 0.0) {
                return None;
            }
            let ljj = s.sqrt();
            l[j][j] = ljj;
            for i in j + 1..4 {
                let mut t = a[i][j];
                for q in 0..j {
                    t -= l[i][q] * l[j][q];
                }
                l[i][j] = t / ljj;
            }
        }
        let mut y = [0f32; 4];
        for i in 0..4 {
            let mut t = self.r[i];
            for q in 0..i {
                t -= l[i][q] * y[q];
            }
            y[i] = t / l[i][i];
        }
        let mut coef = [0f32; 4];
        for i in (0..4).rev() {
            let mut t = y[i];
            for q in i + 1..4 {
                t -= l[q][i] * coef[q];
            }
            coef[i] = t / l[i][i];
        }
        coef.iter().all(|c| c.is_finite()).then_some(coef)
    }
}

pub fn spacing(p: &Params) -> Vec3 {
    Vec3::new(p.spacing[0], p.spacing[1], p.spacing[2])
}

pub fn dims(p: &Params) -> IVec3 {
    IVec3::new(p.dims[0], p.dims[1], p.dims[2])
}

/// Voxel index box that holds the ball `|p - c| < rad`, clamped to the
/// slices the weight buffer holds (`dims.w .. dims.w + dims.z`).
pub fn ball_box(c: Vec3, rad: f32, p: &Params) -> (IVec3, IVec3) {
    let sp = spacing(p);
    let d = dims(p);
    let a = ((c - rad) / sp).floor();
    let b = ((c + rad) / sp).ceil();
    let first = IVec3::new(0, 0, p.dims[3]);
    let end = first + d;
    let lo = a.max(Vec3::splat(-1.0)).as_ivec3().max(first);
    let hi = b.min(end.as_vec3()).as_ivec3().min(end - 1);
    (lo, hi)
}

/// Twin of `Walk`: the runs of compacted candidates that may lie in the ball
/// of radius `rad` around `c`, bundle by bundle, each cut (by the cells'
/// eighths) to the x interval of the ball's chord through the bundle.
#[derive(Clone, Copy, Debug)]
pub struct Walk {
    c: Vec3,
    reach2: f32,
    inv_sx: f32,
    by: i32,
    bz: i32,
    by_lo: i32,
    by_hi: i32,
    bz_hi: i32,
    /// The current run `i..e`.
    pub i: u32,
    pub e: u32,
}

impl Walk {
    /// Twin of `walk_init` (reach `rad * 1.0001`).
    pub fn new(cs: &Candidates, p: &Params, c: Vec3, rad: f32) -> Walk {
        add(flops::WALK_INIT);
        let sp = spacing(p);
        let reach = rad * 1.0001;
        let cell = |v: Vec3| {
            v.max(Vec3::splat(-1.0))
                .min(Vec3::splat((1 << 30) as f32))
                .floor()
                .as_ivec3()
                .max(IVec3::ZERO)
        };
        let lo = cell((c - reach) / sp);
        let hi = cell((c + reach) / sp);
        let by_lo = lo.y.min(p.dims[1] - 1) / BY;
        Walk {
            c,
            reach2: reach * reach,
            inv_sx: 1.0 / sp.x,
            by: by_lo - 1,
            bz: (lo.z / BZ).max(cs.first_bz),
            by_lo,
            by_hi: hi.y.min(p.dims[1] - 1) / BY,
            bz_hi: (hi.z / BZ).min(cs.first_bz + cs.dims[2] - 1),
            i: 0,
            e: 0,
        }
    }

    /// Twin of `walk_span`: moves to the next run that holds candidates;
    /// false at the end.
    pub fn span(&mut self, cs: &Candidates, p: &Params) -> bool {
        let sp = spacing(p);
        let nx = p.dims[0];
        let cx = ((nx - 1) >> cs.shift) + 1;
        let cy = (p.dims[1] + BY - 1) / BY;
        let c = self.c;
        loop {
            if self.bz > self.bz_hi {
                return false;
            }
            self.by += 1;
            if self.by > self.by_hi {
                self.by = self.by_lo;
                self.bz += 1;
                if self.bz > self.bz_hi {
                    return false;
                }
            }
            add(flops::WALK_BUNDLE);
            let y0 = (self.by * BY) as f32 * sp.y;
            let y1 = (self.by * BY + BY - 1) as f32 * sp.y;
            let z0 = (self.bz * BZ) as f32 * sp.z;
            let z1 = (self.bz * BZ + BZ - 1) as f32 * sp.z;
            let gy = (y0 - c.y).max(c.y - y1).max(0.0);
            let gz = (z0 - c.z).max(c.z - z1).max(0.0);
            let rest = self.reach2 - gy * gy - gz * gz;
            if rest < 0.0 {
                continue;
            }
            add(flops::WALK_RUN);
            let wx = rest.sqrt();
            let (xlo, xhi) = (c.x - wx, c.x + wx);
            let xcell =
                |x: f32| ((x * self.inv_sx).max(0.0).min((1 << 30) as f32) as i32).min(nx - 1);
            let (x0, x1) = (xcell(xlo), xcell(xhi));
            let row = ((self.bz - cs.first_bz) * cy + self.by) * cx;
            let (c0, c1) = (row + (x0 >> cs.shift), row + (x1 >> cs.shift));
            let (e0, e1) = ((x0 >> (cs.shift - 3)) & 7, (x1 >> (cs.shift - 3)) & 7);
            let i = cs.cells[CELL_WORDS * c0 as usize]
                + if e0 > 0 {
                    cs.eighths(c0 as usize, e0 as usize - 1)
                } else {
                    0
                };
            let e = cs.cells[CELL_WORDS * c1 as usize] + cs.eighths(c1 as usize, e1 as usize);
            if i >= e {
                continue;
            }
            (self.i, self.e) = (i, e);
            return true;
        }
    }
}

/// Most neighbours gathered into private memory at once (`MAX_NB` in
/// corrector.cl); the results do not depend on it.
pub const MAX_NB: usize = 288;

/// Twin of `Neighbours`: the gathered offsets `p - s` and weights, one array
/// per coordinate, zero past the count.
#[derive(Clone)]
pub struct Neighbours {
    pub x: [f32; MAX_NB],
    pub y: [f32; MAX_NB],
    pub z: [f32; MAX_NB],
    pub w: [f32; MAX_NB],
}

impl Default for Neighbours {
    fn default() -> Self {
        Neighbours {
            x: [0.0; MAX_NB],
            y: [0.0; MAX_NB],
            z: [0.0; MAX_NB],
            w: [0.0; MAX_NB],
        }
    }
}

/// Twin of `gather_next`: the next neighbours of the walk around `s` into
/// `nb`, at most [`MAX_NB`] (zeros after them up to the next step of
/// [`LANES`]); returns how many.
pub fn gather_next(cs: &Candidates, p: &Params, s: Vec3, w: &mut Walk, nb: &mut Neighbours) -> i32 {
    let rho2 = p.rho * p.rho;
    let st = cs.stride;
    let mut count = 0;
    loop {
        if w.i >= w.e && !w.span(cs, p) {
            break;
        }
        let j = w.i as usize;
        let active = (0..LANES)
            .filter(|&l| {
                let m = j + l;
                let d = [0, 1, 2].map(|a| cs.soa[a * st + m] - [s.x, s.y, s.z][a]);
                d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < rho2 && (l as u32) < w.e - j as u32
            })
            .count();
        add_lanes(flops::CAND_LANE, active as u64);
        let mut l = 0;
        while l < LANES {
            let m = j + l;
            let (dx, dy, dz) = (
                cs.soa[m] - s.x,
                cs.soa[st + m] - s.y,
                cs.soa[2 * st + m] - s.z,
            );
            let dd = dx * dx + dy * dy + dz * dz;
            if dd < rho2 && (l as u32) < w.e - j as u32 {
                if count == MAX_NB {
                    break;
                }
                (nb.x[count], nb.y[count], nb.z[count], nb.w[count]) =
                    (dx, dy, dz, cs.soa[3 * st + m]);
                count += 1;
            }
            l += 1;
        }
        if l < LANES {
            // full: the walk resumes at lane l
            w.i = (j + l) as u32;
            return count as i32;
        }
        w.i = (j + LANES) as u32;
    }
    for m in count..count.div_ceil(LANES) * LANES {
        (nb.x[m], nb.y[m], nb.z[m], nb.w[m]) = (0.0, 0.0, 0.0, 0.0);
    }
    count as i32
}

/// The neighbourhood of `s` as the corrector holds it: `count` neighbours,
/// all in `nb` when `fits`, else gathered again by every pass.
pub struct Hood {
    pub nb: Neighbours,
    pub count: i32,
    pub fits: bool,
}

impl Hood {
    /// Gathers once and counts the rest (the start of `correct_one`).
    pub fn gather(cs: &Candidates, p: &Params, s: Vec3) -> Hood {
        let mut nb = Neighbours::default();
        let mut w = Walk::new(cs, p, s, p.rho);
        let mut count = gather_next(cs, p, s, &mut w, &mut nb);
        let mut fits = true;
        loop {
            let k = gather_next(cs, p, s, &mut w, &mut nb);
            if k <= 0 {
                break;
            }
            count += k;
            fits = false;
        }
        Hood { nb, count, fits }
    }
}

/// Twin of `FOR_NEIGHBOURS`: `f(dx, dy, dz, w, inside)` for every neighbour
/// of `s`, [`LANES`] at a time (`inside` 1 for the lanes that hold one, else 0).
#[inline]
pub fn for_neighbours(
    cs: &Candidates,
    p: &Params,
    s: Vec3,
    hood: &mut Hood,
    mut f: impl FnMut(&Lanes, &Lanes, &Lanes, &Lanes, &Lanes),
) {
    let fits = hood.fits;
    let nb = &mut hood.nb;
    let mut w = Walk::new(cs, p, s, p.rho);
    let mut k = hood.count;
    if !fits {
        k = gather_next(cs, p, s, &mut w, nb);
    }
    while k > 0 {
        let ku = k as usize;
        for b in (0..ku).step_by(LANES) {
            let lanes = |a: &[f32; MAX_NB]| -> Lanes { std::array::from_fn(|l| a[b + l]) };
            let inside: Lanes = std::array::from_fn(|l| if b + l < ku { 1.0 } else { 0.0 });
            f(
                &lanes(&nb.x),
                &lanes(&nb.y),
                &lanes(&nb.z),
                &lanes(&nb.w),
                &inside,
            );
        }
        if fits {
            break;
        }
        k = gather_next(cs, p, s, &mut w, nb);
    }
}

#[inline]
pub fn voxel_pos(i: i32, j: i32, k: i32, p: &Params) -> Vec3 {
    Vec3::new(
        i as f32 * p.spacing[0],
        j as f32 * p.spacing[1],
        k as f32 * p.spacing[2],
    )
}

/// Index of the global voxel `(i, j, k)` in the weight buffer, which starts at slice `dims.w`.
#[inline]
pub fn voxel_index(i: i32, j: i32, k: i32, p: &Params) -> usize {
    ((k - p.dims[3]) as usize * p.dims[1] as usize + j as usize) * p.dims[0] as usize + i as usize
}

pub(crate) fn xyz(v: [f32; 4]) -> Vec3 {
    Vec3::new(v[0], v[1], v[2])
}

/// Runs a per-point stage the way its kernel does: item `gid` moves
/// `pos[gid]` with first normal `nrm[gid]`; `out_p.w` is the distance moved
/// and `out_n.w` is 1 for a valid point, 0 (point kept, normal zero) for a
/// dropped one; `one(r, n0, gid)`. Shared by `predictor`, `corrector` and
/// `project`.
pub fn per_point<F>(
    pos: &[[f32; 4]],
    nrm: &[[f32; 4]],
    out_p: &mut [[f32; 4]],
    out_n: &mut [[f32; 4]],
    one: F,
) where
    F: Fn(Vec3, Vec3, usize) -> Option<(Vec3, Vec3)> + Sync,
{
    per_point_flagged(pos, nrm, out_p, out_n, |r, n0, gid| {
        one(r, n0, gid).map(|(q, n)| (q, n, 1.0))
    });
}

/// [`per_point`] whose valid points set `out_n.w` themselves (`refine`: 1,
/// or 2 for a point its step fit placed).
pub fn per_point_flagged<F>(
    pos: &[[f32; 4]],
    nrm: &[[f32; 4]],
    out_p: &mut [[f32; 4]],
    out_n: &mut [[f32; 4]],
    one: F,
) where
    F: Fn(Vec3, Vec3, usize) -> Option<(Vec3, Vec3, f32)> + Sync,
{
    use rayon::prelude::*;
    out_p
        .par_iter_mut()
        .zip(out_n.par_iter_mut())
        .enumerate()
        .for_each(|(gid, (op, on))| {
            let r = xyz(pos[gid]);
            match one(r, xyz(nrm[gid]), gid) {
                Some((q, n, flag)) => {
                    *op = [q.x, q.y, q.z, (q - r).length()];
                    *on = [n.x, n.y, n.z, flag];
                }
                None => {
                    *op = [r.x, r.y, r.z, 0.0];
                    *on = [0.0; 4];
                }
            }
        });
}

/// One value per lane of a float8 step (`LANES` in pss_math.h).
pub type Lanes = [f32; LANES];

/// Twin of `lanes_sum`: `(v0 + v4) + (v2 + v6)` plus `(v1 + v5) + (v3 + v7)`.
#[inline]
pub fn lanes_sum(v: &Lanes) -> f32 {
    let a = [v[0] + v[4], v[1] + v[5], v[2] + v[6], v[3] + v[7]];
    let b = [a[0] + a[2], a[1] + a[3]];
    b[0] + b[1]
}

/// Twin of `Poly4x8`: the normal equations of [`Poly4`], one per lane.
#[derive(Clone, Copy, Debug, Default)]
pub struct Poly4x8 {
    pub m: [Lanes; 10],
    pub r: [Lanes; 4],
}

impl Poly4x8 {
    /// [`Poly4::add`] in every lane.
    #[inline]
    pub fn add(&mut self, x: &Lanes, y: &Lanes, z: &Lanes, w: &Lanes) {
        for l in 0..LANES {
            let a = [x[l] * x[l], y[l] * y[l], x[l] * y[l], 1.0];
            let mut k = 0;
            for i in 0..4 {
                for j in i..4 {
                    self.m[k][l] += w[l] * a[i] * a[j];
                    k += 1;
                }
                self.r[i][l] += w[l] * z[l] * a[i];
            }
        }
    }

    pub fn sum(&self) -> Poly4 {
        Poly4 {
            m: self.m.map(|v| lanes_sum(&v)),
            r: self.r.map(|v| lanes_sum(&v)),
        }
    }
}

/// `log2(e)` as `exp_neg` scales its argument by it (`EXP_NEG_LOG2E` in the
/// kernels, from [`crate::cpu`] through `pss_cl::source::shared_constants`).
#[allow(clippy::approx_constant)] // the f32 nearest log2(e), as the kernels had it
pub const EXP_NEG_LOG2E: f32 = 1.442_695;

/// The coefficients `p1 .. p6` of the Cephes exp2f polynomial `1 + p1 f + ..
/// + p6 f^6` on [-1/2, 1/2] that `exp_neg` evaluates (`EXP_NEG_P1` ..
/// `EXP_NEG_P6` in the kernels: written here only).
pub const EXP_NEG_POLY: [f32; 6] = [
    6.931_472e-1,
    2.402_264_8e-1,
    5.550_332_5e-2,
    9.618_437e-3,
    1.339_887_4e-3,
    1.535_336_2e-4,
];

/// Twin of `exp_neg`: `exp(x)` for `x <= 0` to about 4e-7 relative, 0 below
/// -64 ln 2, by the same operations as the kernel.
#[inline]
pub fn exp_neg(x: f32) -> f32 {
    let [p1, p2, p3, p4, p5, p6] = EXP_NEG_POLY;
    let t = (x * EXP_NEG_LOG2E).max(-64.0);
    // round to nearest (even) by the 1.5 * 2^23 trick: no SSE4.1 needed
    let k = (t + 12_582_912.0) - 12_582_912.0;
    let f = t - k;
    let f2 = f * f;
    let f4 = f2 * f2;
    let a = 1.0 + p1 * f;
    let b = p2 + p3 * f;
    let c = p4 + p5 * f;
    let p = (a + f2 * b) + f4 * (c + f2 * p6);
    let v = p * f32::from_bits(((k as i32 + 127) << 23) as u32);
    if k <= -64.0 {
        0.0
    } else {
        v
    }
}

/// Twin of `trilinear`: the value at `r` of a buffer holding the slices
/// `dims[3] .. dims[3] + dims[2] - 1`; NaN outside them or next to a missing voxel.
pub fn trilinear(f: &[f32], p: &Params, r: Vec3) -> f32 {
    let sp = Vec3::new(p.spacing[0], p.spacing[1], p.spacing[2]);
    let first = IVec3::new(0, 0, p.dims[3]);
    let last = first + IVec3::new(p.dims[0], p.dims[1], p.dims[2]) - 1;
    let g = r / sp;
    if g.cmplt(first.as_vec3()).any() || g.cmpgt(last.as_vec3()).any() {
        return f32::NAN;
    }
    let i0 = g.floor().as_ivec3().clamp(first, (last - 1).max(first));
    let i1 = (i0 + 1).min(last);
    let t = g - i0.as_vec3();
    let at = |i: i32, j: i32, k: i32| f[voxel_index(i, j, k, p)];
    let (c000, c100) = (at(i0.x, i0.y, i0.z), at(i1.x, i0.y, i0.z));
    let (c010, c110) = (at(i0.x, i1.y, i0.z), at(i1.x, i1.y, i0.z));
    let (c001, c101) = (at(i0.x, i0.y, i1.z), at(i1.x, i0.y, i1.z));
    let (c011, c111) = (at(i0.x, i1.y, i1.z), at(i1.x, i1.y, i1.z));
    let (c00, c10) = (c000 + t.x * (c100 - c000), c010 + t.x * (c110 - c010));
    let (c01, c11) = (c001 + t.x * (c101 - c001), c011 + t.x * (c111 - c011));
    let (c0, c1) = (c00 + t.y * (c10 - c00), c01 + t.y * (c11 - c01));
    c0 + t.z * (c1 - c0)
}
