//! Twin of `kernels-cl/corrector.cl`: MLS with mixed weights, Brent's method
//! with derivatives on E(t), covariance normal (ALGORITHM.md section 4).

use super::common::{exp_neg, inverse_power, lanes_sum, Sym3};
pub use super::common::{for_neighbours, gather_next, Hood, Neighbours, MAX_NB};
use super::predictor::fit_poly;
use crate::candidates::Candidates;
use crate::grid::LANES;
use crate::Params;
use glam::Vec3;

/// Twin of `Terms`: per gathered neighbour, for one normal `n`, `z = <p -
/// s, n>`, `g = a2 exp(-(|p - s|^2 - z^2) / h^2)` (0 past the count) and `a =
/// a1 q_i`.
pub struct Terms {
    pub z: [f32; MAX_NB],
    pub g: [f32; MAX_NB],
    pub a: [f32; MAX_NB],
}

impl Default for Terms {
    fn default() -> Self {
        Terms {
            z: [0.0; MAX_NB],
            g: [0.0; MAX_NB],
            a: [0.0; MAX_NB],
        }
    }
}

/// Twin of `terms8`, one lane: `(z, g, a)`.
#[inline]
fn terms1(
    n: Vec3,
    inv_h2: f32,
    (a1, a2): (f32, f32),
    d: [f32; 3],
    wi: f32,
    inside: f32,
) -> [f32; 3] {
    let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let z = d[0] * n.x + d[1] * n.y + d[2] * n.z;
    [z, a2 * exp_neg(-(dd - z * z) * inv_h2) * inside, a1 * wi]
}

/// Twin of `energy8`, one lane: adds to `e` and `de`.
#[inline]
fn energy1([z, g, a]: [f32; 3], t: f32, inv_h2: f32, e: &mut f32, de: &mut f32) {
    let delta = z - t;
    let d2 = delta * delta;
    let q3 = g * exp_neg(-d2 * inv_h2);
    let q = a + q3;
    *e += d2 * q;
    *de += 2.0 * delta * (q3 * d2 * inv_h2 - q);
}

/// Twin of `fill_terms`: the terms of the gathered neighbours for `n`.
pub fn fill_terms(p: &Params, n: Vec3, hood: &Hood, tm: &mut Terms) {
    let inv_h2 = 1.0 / (p.h * p.h);
    let mix = (p.a1, 1.0 - p.a1);
    let count = hood.count.max(0) as usize;
    let nb = &hood.nb;
    for m in 0..count.div_ceil(LANES) * LANES {
        let inside = if m < count { 1.0 } else { 0.0 };
        [tm.z[m], tm.g[m], tm.a[m]] =
            terms1(n, inv_h2, mix, [nb.x[m], nb.y[m], nb.z[m]], nb.w[m], inside);
    }
}

/// `E(t)` and `E'(t)` over the fixed neighbourhood of `s`: from the terms
/// when the neighbours fit, else from the neighbours gathered again.
#[allow(clippy::too_many_arguments)]
pub fn energy(
    cs: &Candidates,
    p: &Params,
    s: Vec3,
    n: Vec3,
    hood: &mut Hood,
    tm: &Terms,
    t: f32,
) -> (f32, f32) {
    let inv_h2 = 1.0 / (p.h * p.h);
    let mix = (p.a1, 1.0 - p.a1);
    let (mut e, mut de) = ([0f32; LANES], [0f32; LANES]);
    if hood.fits {
        let count = hood.count.max(0) as usize;
        for b in (0..count).step_by(LANES) {
            for l in 0..LANES {
                let m = b + l;
                energy1(
                    [tm.z[m], tm.g[m], tm.a[m]],
                    t,
                    inv_h2,
                    &mut e[l],
                    &mut de[l],
                );
            }
        }
    } else {
        for_neighbours(cs, p, s, hood, |dx, dy, dz, wi, inside| {
            for l in 0..LANES {
                let k = terms1(n, inv_h2, mix, [dx[l], dy[l], dz[l]], wi[l], inside[l]);
                energy1(k, t, inv_h2, &mut e[l], &mut de[l]);
            }
        });
    }
    (lanes_sum(&e), lanes_sum(&de))
}

pub const DBRENT_ITMAX: usize = 32;

/// Brent's method with derivatives (Numerical Recipes 10.3) on
/// `[lo_t, hi_t]`, started at `x0`, absolute tolerance `tol`.
#[allow(clippy::too_many_arguments)]
pub fn dbrent(
    cs: &Candidates,
    p: &Params,
    s: Vec3,
    n: Vec3,
    hood: &mut Hood,
    tm: &mut Terms,
    lo_t: f32,
    x0: f32,
    hi_t: f32,
    tol: f32,
) -> f32 {
    if hood.fits {
        fill_terms(p, n, hood, tm);
    }
    let tm = &*tm;
    let mut f = |t: f32| energy(cs, p, s, n, hood, tm, t);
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
pub fn correct_one(cs: &Candidates, p: &Params, s: Vec3, n0: Vec3) -> Option<(Vec3, Vec3)> {
    let mut hood = Hood::gather(cs, p, s);
    let mut tm = Terms::default();
    let count = hood.count;
    let inv_h2 = 1.0 / (p.h * p.h);
    let (a1, a2) = (p.a1, 1.0 - p.a1);
    let mut n = n0;
    let mut t = 0.0f32;
    let mut c = s;
    // c - s, as the loop computes it
    let mut ec = Vec3::ZERO;
    for _ in 0..p.corr_iters {
        let t_new = dbrent(cs, p, s, n, &mut hood, &mut tm, -p.b, 0.0, p.b, p.eps_t);
        c = s + t_new * n;
        let e = t_new * n;
        ec = e;
        let mut cl = [[0f32; LANES]; 6];
        for_neighbours(cs, p, s, &mut hood, |gx, gy, gz, wi, inside| {
            for l in 0..LANES {
                let (dx, dy, dz) = (gx[l] - e.x, gy[l] - e.y, gz[l] - e.z);
                let q = (a1 * wi[l] + a2 * exp_neg(-(dx * dx + dy * dy + dz * dz) * inv_h2))
                    * inside[l];
                let (qx, qy, qz) = (q * dx, q * dy, q * dz);
                cl[0][l] += qx * dx;
                cl[1][l] += qx * dy;
                cl[2][l] += qx * dz;
                cl[3][l] += qy * dy;
                cl[4][l] += qy * dz;
                cl[5][l] += qz * dz;
            }
        });
        let [xx, xy, xz, yy, yz, zz] = cl.map(|v| lanes_sum(&v));
        let cov = Sym3 {
            xx,
            xy,
            xz,
            yy,
            yz,
            zz,
        };
        if count < p.min_neighbours {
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
    let out = c + fit_poly(cs, p, s, ec, n, &mut hood)?[3] * n;
    (out.is_finite() && (out - s).length() <= p.rho).then_some((out, n))
}

/// Same contract as the `corrector` kernel (see [`super::predictor::predictor`]).
pub fn corrector(
    cs: &Candidates,
    p: &Params,
    pos: &[[f32; 4]],
    nrm: &[[f32; 4]],
    out_p: &mut [[f32; 4]],
    out_n: &mut [[f32; 4]],
) {
    super::common::per_point(pos, nrm, out_p, out_n, |r, n0, _| correct_one(cs, p, r, n0))
}
