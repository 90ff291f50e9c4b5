//! Twin of `kernels-cl/project.cl`: iterated MLS projection of points onto
//! the PSS of a cloud, with range queries on the uniform grid.

use super::common::{frame_tangents, inverse_power, Poly4, Sym3};
use super::flops::{self, add};
use crate::grid::LANES;
use crate::CloudParams;
use glam::{IVec3, Vec3};

/// One value per lane of a range-query step (`float8` in project.cl).
pub type Lanes = [f32; LANES];

/// Twin of `cloud_point`: point `i` of the coordinate arrays `soa`.
#[inline]
pub fn cloud_point(soa: &[f32], g: &CloudParams, i: usize) -> Vec3 {
    let s = g.dims[3] as usize;
    Vec3::new(soa[i], soa[s + i], soa[2 * s + i])
}

/// Twin of `lanes_sum`: `(v0 + v4) + (v2 + v6)` plus `(v1 + v5) + (v3 + v7)`.
#[inline]
pub fn lanes_sum(v: &Lanes) -> f32 {
    let a = [v[0] + v[4], v[1] + v[5], v[2] + v[6], v[3] + v[7]];
    let b = [a[0] + a[2], a[1] + a[3]];
    b[0] + b[1]
}

/// Twin of `FOR_RANGE`: `f(dx, dy, dz, dd, inside)` for [`LANES`]
/// consecutive points at a time, with `d = p_j - r` and `inside` 1 for the
/// points within rho of `r`, 0 for the others (whose `d` is zeroed). Written
/// without branches per lane, so the compiler vectorises it like the kernel.
#[inline]
pub fn for_range(
    soa: &[f32],
    start: &[u32],
    g: &CloudParams,
    r: Vec3,
    mut f: impl FnMut(&Lanes, &Lanes, &Lanes, &Lanes, &Lanes),
) {
    let o = Vec3::new(g.origin[0], g.origin[1], g.origin[2]);
    let cell = g.origin[3];
    let rho2 = g.rho * g.rho;
    let s = g.dims[3] as usize;
    let top = IVec3::new(g.dims[0], g.dims[1], g.dims[2]) - 1;
    let lo = ((r - g.rho - o) / cell)
        .clamp(Vec3::splat(-1.0), Vec3::splat((1 << 30) as f32))
        .floor()
        .as_ivec3()
        .clamp(IVec3::ZERO, top);
    let hi = ((r + g.rho - o) / cell)
        .clamp(Vec3::splat(-1.0), Vec3::splat((1 << 30) as f32))
        .floor()
        .as_ivec3()
        .clamp(IVec3::ZERO, top);
    add(flops::RANGE_SETUP);
    let reach2 = (g.rho * 1.0001) * (g.rho * 1.0001);
    let cell_x = |x: f32| {
        ((x - o.x) / cell)
            .clamp(-1.0, (1 << 30) as f32)
            .floor()
            .clamp(lo.x as f32, hi.x as f32) as usize
    };
    for cz in lo.z..=hi.z {
        for cy in lo.y..=hi.y {
            // the part of the cell row within rho of r
            let gz = slab_gap(r.z, o.z, cell, cz, top.z);
            let gy = slab_gap(r.y, o.y, cell, cy, top.y);
            let rest = reach2 - gz * gz - gy * gy;
            add(flops::RANGE_ROW);
            if rest < 0.0 {
                continue;
            }
            add(flops::RANGE_ROW_SPAN);
            let wx = rest.sqrt();
            let (x0, x1) = (cell_x(r.x - wx), cell_x(r.x + wx));
            let row = ((cz * g.dims[1] + cy) * g.dims[0]) as usize;
            let (b, e) = (start[row + x0] as usize, start[row + x1 + 1] as usize);
            for j in (b..e).step_by(LANES) {
                let (xs, ys, zs) = (
                    &soa[j..j + LANES],
                    &soa[s + j..s + j + LANES],
                    &soa[2 * s + j..2 * s + j + LANES],
                );
                let mut dx = [0f32; LANES];
                let mut dy = [0f32; LANES];
                let mut dz = [0f32; LANES];
                let mut dd = [0f32; LANES];
                let mut inside = [0f32; LANES];
                for l in 0..LANES {
                    let (x, y, z) = (xs[l] - r.x, ys[l] - r.y, zs[l] - r.z);
                    dd[l] = x * x + y * y + z * z;
                    let m = dd[l] < rho2 && j + l < e;
                    inside[l] = if m { 1.0 } else { 0.0 };
                    dx[l] = x * inside[l];
                    dy[l] = y * inside[l];
                    dz[l] = z * inside[l];
                }
                add(flops::RANGE_STEP);
                f(&dx, &dy, &dz, &dd, &inside);
            }
        }
    }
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

/// Twin of `exp_neg`: `exp(x)` for `x <= 0` to about 4e-7 relative, 0 below
/// -64 ln 2, by the same operations as the kernel.
#[inline]
pub fn exp_neg(x: f32) -> f32 {
    let t = (x * 1.442_695_f32).max(-64.0);
    // round to nearest (even) by the 1.5 * 2^23 trick: no SSE4.1 needed
    let k = (t + 12_582_912.0) - 12_582_912.0;
    let f = t - k;
    let f2 = f * f;
    let f4 = f2 * f2;
    let a = 1.0 + 6.931_472e-1 * f;
    let b = 2.402_264_8e-1 + 5.550_332_5e-2 * f;
    let c = 9.618_437e-3 + 1.339_887_4e-3 * f;
    let p = (a + f2 * b) + f4 * (c + f2 * 1.535_336_2e-4);
    let v = p * f32::from_bits(((k as i32 + 127) << 23) as u32);
    if k <= -64.0 {
        0.0
    } else {
        v
    }
}

/// Twin of `slab_gap`: distance from `c` to the slab of cells `k` along one
/// axis (the border slabs reach to infinity).
#[inline]
pub fn slab_gap(c: f32, o: f32, cell: f32, k: i32, top: i32) -> f32 {
    let lo = if k == 0 {
        f32::NEG_INFINITY
    } else {
        o + k as f32 * cell
    };
    let hi = if k == top {
        f32::INFINITY
    } else {
        o + (k + 1) as f32 * cell
    };
    (lo - c).max(c - hi).max(0.0)
}

/// The local PSS fit at `r`: normal (started from `n_prev`) and polynomial
/// coefficients `(A, B, C, D)` in coordinates scaled by 1/h.
pub fn local_fit(
    soa: &[f32],
    start: &[u32],
    g: &CloudParams,
    r: Vec3,
    n_prev: Vec3,
) -> Option<(Vec3, [f32; 4])> {
    let inv_h2 = 1.0 / (g.h * g.h);
    let inv_h = 1.0 / g.h;
    let mut c = [[0f32; LANES]; 6];
    let mut inside = [0f32; LANES];
    add(flops::FIT_FIXED);
    for_range(soa, start, g, r, |dx, dy, dz, dd, m| {
        add(flops::FIT_PASS1_STEP);
        for l in 0..LANES {
            let w = exp_neg(-dd[l] * inv_h2) * m[l];
            let (wx, wy, wz) = (w * dx[l], w * dy[l], w * dz[l]);
            c[0][l] += wx * dx[l];
            c[1][l] += wx * dy[l];
            c[2][l] += wx * dz[l];
            c[3][l] += wy * dy[l];
            c[4][l] += wy * dz[l];
            c[5][l] += wz * dz[l];
            inside[l] += m[l];
        }
    });
    let count = inside.iter().sum::<f32>() as i32;
    if count < g.min_neighbours {
        return None;
    }
    let [xx, xy, xz, yy, yz, zz] = c.map(|v| lanes_sum(&v));
    let cov = Sym3 {
        xx,
        xy,
        xz,
        yy,
        yz,
        zz,
    };
    let n = inverse_power(cov, n_prev)?;
    let (u, v) = frame_tangents(n);
    let mut acc = Poly4x8::default();
    for_range(soa, start, g, r, |dx, dy, dz, dd, m| {
        add(flops::FIT_PASS2_STEP);
        let mut x = [0f32; LANES];
        let mut y = [0f32; LANES];
        let mut z = [0f32; LANES];
        let mut w = [0f32; LANES];
        for l in 0..LANES {
            x[l] = (dx[l] * u.x + dy[l] * u.y + dz[l] * u.z) * inv_h;
            y[l] = (dx[l] * v.x + dy[l] * v.y + dz[l] * v.z) * inv_h;
            z[l] = dx[l] * n.x + dy[l] * n.y + dz[l] * n.z;
            w[l] = exp_neg(-dd[l] * inv_h2) * m[l];
        }
        acc.add(&x, &y, &z, &w);
    });
    Some((n, acc.sum().solve()?))
}

/// Projects `r0` (orientation `hint`, zero for none): returns `(point, n)`.
pub fn project_one(
    soa: &[f32],
    start: &[u32],
    g: &CloudParams,
    r0: Vec3,
    hint: Vec3,
) -> Option<(Vec3, Vec3)> {
    let mut r = r0;
    let mut n = if hint.dot(hint) > 0.0 { hint } else { Vec3::Z };
    for _ in 0..g.iterations {
        let (m, coef) = local_fit(soa, start, g, r, n)?;
        n = m;
        add(flops::PROJECT_STEP);
        r += coef[3] * n;
    }
    if !r.is_finite() || (r - r0).length() > g.rho {
        return None;
    }
    if hint.dot(hint) > 0.0 && n.dot(hint) < 0.0 {
        n = -n;
    }
    Some((r, n))
}

/// Same contract as the `project` kernel.
pub fn project(
    soa: &[f32],
    start: &[u32],
    g: &CloudParams,
    pos: &[[f32; 4]],
    hint: &[[f32; 4]],
    out_p: &mut [[f32; 4]],
    out_n: &mut [[f32; 4]],
) {
    super::common::per_point(pos, hint, out_p, out_n, |r, n0| {
        project_one(soa, start, g, r, n0)
    })
}
