//! Twin of `kernels-cl/corrector.cl`: MLS with mixed weights, Brent's method
//! with derivatives on E(t), covariance normal (ALGORITHM.md section 4).

use super::common::{ball_box, inverse_power, voxel_index, voxel_pos, Sym3};
use super::predictor::fit_poly;
use crate::Params;
use glam::{IVec3, Vec3, Vec4};

/// Most neighbours gathered into private memory (`MAX_NB` in corrector.cl).
pub const MAX_NB: usize = 192;

/// Gathers the neighbourhood of `s` as `(p - s, weight)`; `-1` when it has
/// more than [`MAX_NB`] voxels (then [`for_neighbours`] scans the volume).
pub fn gather(
    w: &[f32],
    p: &Params,
    s: Vec3,
    lo: IVec3,
    hi: IVec3,
    nb: &mut [Vec4; MAX_NB],
) -> i32 {
    let rho2 = p.rho * p.rho;
    let mut count = 0;
    for k in lo.z..=hi.z {
        for j in lo.y..=hi.y {
            for i in lo.x..=hi.x {
                let wi = w[voxel_index(i, j, k, p)];
                if !(wi > 0.0) {
                    continue;
                }
                let d = voxel_pos(i, j, k, p) - s;
                if d.dot(d) >= rho2 {
                    continue;
                }
                if count == MAX_NB {
                    return -1;
                }
                nb[count] = d.extend(wi);
                count += 1;
            }
        }
    }
    count as i32
}

/// Twin of the `FOR_NEIGHBOURS` macro: `f(p_i - s, q_i)` for every neighbour, in scan order.
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn for_neighbours(
    w: &[f32],
    p: &Params,
    s: Vec3,
    lo: IVec3,
    hi: IVec3,
    nb: &[Vec4; MAX_NB],
    count: i32,
    mut f: impl FnMut(Vec3, f32),
) {
    if count >= 0 {
        for m in &nb[..count as usize] {
            f(m.truncate(), m.w);
        }
    } else {
        let rho2 = p.rho * p.rho;
        for k in lo.z..=hi.z {
            for j in lo.y..=hi.y {
                for i in lo.x..=hi.x {
                    let wi = w[voxel_index(i, j, k, p)];
                    if !(wi > 0.0) {
                        continue;
                    }
                    let d = voxel_pos(i, j, k, p) - s;
                    if d.dot(d) >= rho2 {
                        continue;
                    }
                    f(d, wi);
                }
            }
        }
    }
}

/// `E(t)` and `E'(t)` over the fixed neighbourhood of `s`.
#[allow(clippy::too_many_arguments)]
pub fn energy(
    w: &[f32],
    p: &Params,
    s: Vec3,
    n: Vec3,
    lo: IVec3,
    hi: IVec3,
    nb: &[Vec4; MAX_NB],
    count: i32,
    t: f32,
) -> (f32, f32) {
    let inv_h2 = 1.0 / (p.h * p.h);
    let (a1, a2) = (p.a1, 1.0 - p.a1);
    let (mut e, mut de) = (0.0f32, 0.0f32);
    for_neighbours(w, p, s, lo, hi, nb, count, |d, wi| {
        let dd = d.dot(d);
        let z = d.dot(n);
        let delta = z - t;
        let dist2 = dd - 2.0 * t * z + t * t;
        let q3 = a2 * (-dist2 * inv_h2).exp();
        let q = a1 * wi + q3;
        e += delta * delta * q;
        de += 2.0 * delta * (q3 * delta * delta * inv_h2 - q);
    });
    (e, de)
}

pub const DBRENT_ITMAX: usize = 32;

/// Brent's method with derivatives (Numerical Recipes 10.3) on
/// `[lo_t, hi_t]`, started at `x0`, absolute tolerance `tol`.
#[allow(clippy::too_many_arguments)]
pub fn dbrent(
    w: &[f32],
    p: &Params,
    s: Vec3,
    n: Vec3,
    lo: IVec3,
    hi: IVec3,
    nb: &[Vec4; MAX_NB],
    count: i32,
    lo_t: f32,
    x0: f32,
    hi_t: f32,
    tol: f32,
) -> f32 {
    let f = |t: f32| energy(w, p, s, n, lo, hi, nb, count, t);
    let (mut a, mut b) = (lo_t, hi_t);
    let (mut x, mut v, mut wv) = (x0, x0, x0);
    let (fx0, dx0) = f(x);
    let (mut fx, mut fw, mut fv) = (fx0, fx0, fx0);
    let (mut dx, mut dw, mut dv) = (dx0, dx0, dx0);
    let (mut d, mut e) = (0.0f32, 0.0f32);
    for _ in 0..DBRENT_ITMAX {
        let xm = 0.5 * (a + b);
        let (tol1, tol2) = (tol, 2.0 * tol);
        if (x - xm).abs() <= tol2 - 0.5 * (b - a) {
            break;
        }
        if e.abs() > tol1 {
            let mut d1 = 2.0 * (b - a);
            let mut d2 = d1;
            if dw != dx {
                d1 = (wv - x) * dx / (dx - dw);
            }
            if dv != dx {
                d2 = (v - x) * dx / (dx - dv);
            }
            let (u1, u2) = (x + d1, x + d2);
            let ok1 = (a - u1) * (u1 - b) > 0.0 && dx * d1 <= 0.0;
            let ok2 = (a - u2) * (u2 - b) > 0.0 && dx * d2 <= 0.0;
            let olde = e;
            e = d;
            if ok1 || ok2 {
                d = if ok1 && ok2 {
                    if d1.abs() < d2.abs() {
                        d1
                    } else {
                        d2
                    }
                } else if ok1 {
                    d1
                } else {
                    d2
                };
                if d.abs() <= (0.5 * olde).abs() {
                    let u = x + d;
                    if u - a < tol2 || b - u < tol2 {
                        d = tol1.copysign(xm - x);
                    }
                } else {
                    e = if dx >= 0.0 { a - x } else { b - x };
                    d = 0.5 * e;
                }
            } else {
                e = if dx >= 0.0 { a - x } else { b - x };
                d = 0.5 * e;
            }
        } else {
            e = if dx >= 0.0 { a - x } else { b - x };
            d = 0.5 * e;
        }
        let u;
        let (fu, du);
        if d.abs() >= tol1 {
            u = x + d;
            (fu, du) = f(u);
        } else {
            u = x + tol1.copysign(d);
            (fu, du) = f(u);
            if fu > fx {
                break;
            }
        }
        if fu <= fx {
            if u >= x {
                a = x;
            } else {
                b = x;
            }
            (v, fv, dv) = (wv, fw, dw);
            (wv, fw, dw) = (x, fx, dx);
            (x, fx, dx) = (u, fu, du);
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || wv == x {
                (v, fv, dv) = (wv, fw, dw);
                (wv, fw, dw) = (u, fu, du);
            } else if fu < fv || v == x || v == wv {
                (v, fv, dv) = (u, fu, du);
            }
        }
    }
    let _ = fv;
    x
}

/// Corrects one predictor point `s` with normal `n0`: returns `(point, n)`.
pub fn correct_one(w: &[f32], p: &Params, s: Vec3, n0: Vec3) -> Option<(Vec3, Vec3)> {
    let (lo, hi) = ball_box(s, p.rho, p);
    let mut nb = [Vec4::ZERO; MAX_NB];
    let count = gather(w, p, s, lo, hi, &mut nb);
    let inv_h2 = 1.0 / (p.h * p.h);
    let (a1, a2) = (p.a1, 1.0 - p.a1);
    let mut n = n0;
    let mut t = 0.0f32;
    let mut c = s;
    for _ in 0..p.corr_iters {
        let t_new = dbrent(w, p, s, n, lo, hi, &nb, count, -p.b, 0.0, p.b, p.eps_t);
        c = s + t_new * n;
        let e = t_new * n;
        let mut cov = Sym3::default();
        let mut used = 0;
        for_neighbours(w, p, s, lo, hi, &nb, count, |ds, wi| {
            let d = ds - e;
            let q = a1 * wi + a2 * (-d.dot(d) * inv_h2).exp();
            cov.add_outer(d, q);
            used += 1;
        });
        if used < p.min_neighbours {
            return None;
        }
        n = inverse_power(cov, n)?;
        let dt = (t_new - t).abs();
        t = t_new;
        if dt < p.eps_t {
            break;
        }
    }
    // Decision (ARCHITECTURE.md): the final polynomial uses the volume weights q alone.
    let out = c + fit_poly(w, p, c, n, 1.0)?[3] * n;
    (out.is_finite() && (out - s).length() <= p.rho).then_some((out, n))
}

/// Same contract as the `corrector` kernel (see [`super::predictor::predictor`]).
pub fn corrector(
    w: &[f32],
    p: &Params,
    pos: &[[f32; 4]],
    nrm: &[[f32; 4]],
    out_p: &mut [[f32; 4]],
    out_n: &mut [[f32; 4]],
) {
    super::common::per_point(pos, nrm, out_p, out_n, |r, n0| correct_one(w, p, r, n0))
}
