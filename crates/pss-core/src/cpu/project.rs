//! Twin of `kernels-cl/project.cl`: iterated MLS projection of points onto
//! the PSS of a cloud, with range queries on the uniform grid.

use super::common::{exp_neg, frame_tangents, inverse_power, lanes_sum, Lanes, Poly4x8, Sym3};
use super::flops::{self, add, add_lanes};
use crate::grid::LANES;
use crate::CloudParams;
use glam::{IVec3, Vec3};

/// Twin of `cloud_point`: point `i` of the coordinate arrays `soa`.
#[inline]
pub fn cloud_point(soa: &[f32], g: &CloudParams, i: usize) -> Vec3 {
    let s = g.dims[3] as usize;
    Vec3::new(soa[i], soa[s + i], soa[2 * s + i])
}

/// Twin of `FOR_RANGE`: `f(dx, dy, dz, dd, inside)` for [`LANES`]
/// consecutive points at a time, with `d = p_j - r` and `inside` 1 for the
/// points within `rho` of `r`, 0 for the others (whose `d` is zeroed).
/// Written without branches per lane, so the compiler vectorises it like the
/// kernel.
#[inline]
pub fn for_range(
    soa: &[f32],
    start: &[u32],
    g: &CloudParams,
    r: Vec3,
    rho: f32,
    mut f: impl FnMut(&Lanes, &Lanes, &Lanes, &Lanes, &Lanes),
) {
    let o = Vec3::new(g.origin[0], g.origin[1], g.origin[2]);
    let cell = g.origin[3];
    let rho2 = rho * rho;
    let s = g.dims[3] as usize;
    let top = IVec3::new(g.dims[0], g.dims[1], g.dims[2]) - 1;
    let lo = ((r - rho - o) / cell)
        .clamp(Vec3::splat(-1.0), Vec3::splat((1 << 30) as f32))
        .floor()
        .as_ivec3()
        .clamp(IVec3::ZERO, top);
    let hi = ((r + rho - o) / cell)
        .clamp(Vec3::splat(-1.0), Vec3::splat((1 << 30) as f32))
        .floor()
        .as_ivec3()
        .clamp(IVec3::ZERO, top);
    add(flops::RANGE_SETUP);
    let reach2 = (rho * 1.0001) * (rho * 1.0001);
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
                add_lanes(flops::RANGE_LANE, inside.iter().sum::<f32>() as u64);
                f(&dx, &dy, &dz, &dd, &inside);
            }
        }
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

/// The local PSS fit at `r` with smoothing length `h` over the points within
/// `rho`: normal (started from `n_prev`) and polynomial coefficients `(A, B,
/// C, D)` in coordinates scaled by 1/h.
pub fn local_fit(
    soa: &[f32],
    start: &[u32],
    g: &CloudParams,
    (h, rho): (f32, f32),
    r: Vec3,
    n_prev: Vec3,
) -> Option<(Vec3, [f32; 4])> {
    let inv_h2 = 1.0 / (h * h);
    let inv_h = 1.0 / h;
    let mut c = [[0f32; LANES]; 6];
    let mut inside = [0f32; LANES];
    add(flops::FIT_FIXED);
    for_range(soa, start, g, r, rho, |dx, dy, dz, dd, m| {
        add_lanes(flops::FIT_PASS1_LANE, m.iter().sum::<f32>() as u64);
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
    for_range(soa, start, g, r, rho, |dx, dy, dz, dd, m| {
        add_lanes(flops::FIT_PASS2_LANE, m.iter().sum::<f32>() as u64);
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

/// Projects `r0` (orientation `hint`, zero for none) with smoothing length
/// `h` and range `rho`: returns `(point, n)`.
pub fn project_one(
    soa: &[f32],
    start: &[u32],
    g: &CloudParams,
    (h, rho): (f32, f32),
    r0: Vec3,
    hint: Vec3,
) -> Option<(Vec3, Vec3)> {
    let mut r = r0;
    let mut n = if hint.dot(hint) > 0.0 { hint } else { Vec3::Z };
    for _ in 0..g.iterations {
        let (m, coef) = local_fit(soa, start, g, (h, rho), r, n)?;
        n = m;
        add(flops::PROJECT_STEP);
        r += coef[3] * n;
    }
    if !r.is_finite() || (r - r0).length() > rho {
        return None;
    }
    if hint.dot(hint) > 0.0 && n.dot(hint) < 0.0 {
        n = -n;
    }
    Some((r, n))
}

/// The support of the query `pos` with hint `hint`: `(h, rho)` from their
/// `w` (the query's own, adaptive), else the cloud's.
#[inline]
pub fn query_support(g: &CloudParams, pos: &[f32; 4], hint: &[f32; 4]) -> (f32, f32) {
    (
        if pos[3] > 0.0 { pos[3] } else { g.h },
        if hint[3] > 0.0 { hint[3] } else { g.rho },
    )
}

/// Same contract as the `project` kernel (`pos.w` and `hint.w`: the query's
/// own h and rho, 0 for the cloud's).
pub fn project(
    soa: &[f32],
    start: &[u32],
    g: &CloudParams,
    pos: &[[f32; 4]],
    hint: &[[f32; 4]],
    out_p: &mut [[f32; 4]],
    out_n: &mut [[f32; 4]],
) {
    super::common::per_point(pos, hint, out_p, out_n, |r, n0, i| {
        project_one(soa, start, g, query_support(g, &pos[i], &hint[i]), r, n0)
    })
}
