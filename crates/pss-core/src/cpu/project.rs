//! Twin of `kernels-cl/project.cl`: iterated MLS projection of points onto
//! the PSS of a cloud, with range queries on the uniform grid.

use super::common::{frame_tangents, inverse_power, xyz, Poly4, Sym3};
use crate::CloudParams;
use glam::{IVec3, Vec3, Vec4};

/// Twin of `FOR_RANGE`: `f(p_j - r, |p_j - r|^2)` for every point within rho of `r`.
#[inline]
pub fn for_range(
    pts: &[[f32; 4]],
    start: &[u32],
    g: &CloudParams,
    r: Vec3,
    mut f: impl FnMut(Vec3, f32),
) {
    let o = Vec3::new(g.origin[0], g.origin[1], g.origin[2]);
    let cell = g.origin[3];
    let rho2 = g.rho * g.rho;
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
    for cz in lo.z..=hi.z {
        for cy in lo.y..=hi.y {
            let row = ((cz * g.dims[1] + cy) * g.dims[0]) as usize;
            let (b, e) = (start[row + lo.x as usize], start[row + hi.x as usize + 1]);
            for p in &pts[b as usize..e as usize] {
                let d = xyz(*p) - r;
                let dd = d.dot(d);
                if dd >= rho2 {
                    continue;
                }
                f(d, dd);
            }
        }
    }
}

/// Neighbours a local fit keeps between its two passes (`FIT_NB` in project.cl).
pub const FIT_NB: usize = 256;

/// The local PSS fit at `r`: normal (started from `n_prev`) and polynomial
/// coefficients `(A, B, C, D)` in coordinates scaled by 1/h.
pub fn local_fit(
    pts: &[[f32; 4]],
    start: &[u32],
    g: &CloudParams,
    r: Vec3,
    n_prev: Vec3,
) -> Option<(Vec3, [f32; 4])> {
    let inv_h2 = 1.0 / (g.h * g.h);
    let inv_h = 1.0 / g.h;
    // the first pass keeps (p - r, weight) of up to FIT_NB neighbours
    let mut nb = [Vec4::ZERO; FIT_NB];
    let mut cov = Sym3::default();
    let mut count = 0usize;
    for_range(pts, start, g, r, |d, dd| {
        let wq = (-dd * inv_h2).exp();
        cov.add_outer(d, wq);
        if count < FIT_NB {
            nb[count] = d.extend(wq);
        }
        count += 1;
    });
    if (count as i32) < g.min_neighbours {
        return None;
    }
    let n = inverse_power(cov, n_prev)?;
    let (u, v) = frame_tangents(n);
    let mut acc = Poly4::default();
    if count <= FIT_NB {
        for m in &nb[..count] {
            let d = m.truncate();
            acc.add(d.dot(u) * inv_h, d.dot(v) * inv_h, d.dot(n), m.w);
        }
    } else {
        for_range(pts, start, g, r, |d, dd| {
            acc.add(
                d.dot(u) * inv_h,
                d.dot(v) * inv_h,
                d.dot(n),
                (-dd * inv_h2).exp(),
            );
        });
    }
    Some((n, acc.solve()?))
}

/// Projects `r0` (orientation `hint`, zero for none): returns `(point, n)`.
pub fn project_one(
    pts: &[[f32; 4]],
    start: &[u32],
    g: &CloudParams,
    r0: Vec3,
    hint: Vec3,
) -> Option<(Vec3, Vec3)> {
    let mut r = r0;
    let mut n = if hint.dot(hint) > 0.0 { hint } else { Vec3::Z };
    for _ in 0..g.iterations {
        let (m, coef) = local_fit(pts, start, g, r, n)?;
        n = m;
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
    pts: &[[f32; 4]],
    start: &[u32],
    g: &CloudParams,
    pos: &[[f32; 4]],
    hint: &[[f32; 4]],
    out_p: &mut [[f32; 4]],
    out_n: &mut [[f32; 4]],
) {
    super::common::per_point(pos, hint, out_p, out_n, |r, n0| {
        project_one(pts, start, g, r, n0)
    })
}
