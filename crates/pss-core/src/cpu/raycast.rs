//! Twin of `kernels-cl/raycast.cl`: ray casting a volume's PSS.

use super::common::{trilinear, xyz};
use super::predictor::predict_frame;
use super::refine::{refine_fit, REFINE_TERMS};
use super::render::{camera_ray, pack_rgba, phong, ray_poly};
use crate::candidates::Candidates;
use crate::{Params, RenderParams, SHADOWS};
use glam::{IVec3, Vec3, Vec4};
use rayon::prelude::*;

pub const RAYCAST_REFINE: i32 = 8;
/// A refinement that has not converged after [`RAYCAST_REFINE`] steps but
/// whose last half stayed within this many h of the surface (along its
/// normal) hits at its middle (`RAYCAST_CYCLE` in raycast.cl).
/// 0.05 until session 11: on thick slices (the MNI brain at 1, 1, 5 mm) the
/// predictor's neighbourhood changes by a slice as the point moves, its
/// points cycle 0.1-0.3 h apart, and the rays so rejected went on to a
/// surface behind (see-through 3.6-16.7% of the pixels -> 3.5-7.5%; the
/// isotropic brain 1.1-3.0% -> 0.7-2.2%).
pub const RAYCAST_CYCLE: f32 = 0.5;
/// Most march steps per ray (`RAYCAST_MAX_STEPS` in raycast.cl): the box
/// diagonal over the step, plus 2, and never more than this. A far eye makes
/// `s + step` round to `s`; the count still ends the march.
pub const RAYCAST_MAX_STEPS: i32 = 65536;

/// The trilinear field's gradient at `r` (central differences, half a
/// spacing each way; `value_gradient` in raycast.cl).
pub fn value_gradient(f: &[f32], p: &Params, r: Vec3) -> Vec3 {
    let sp = Vec3::new(p.spacing[0], p.spacing[1], p.spacing[2]);
    Vec3::new(
        trilinear(f, p, r + Vec3::new(0.5 * sp.x, 0.0, 0.0))
            - trilinear(f, p, r - Vec3::new(0.5 * sp.x, 0.0, 0.0)),
        trilinear(f, p, r + Vec3::new(0.0, 0.5 * sp.y, 0.0))
            - trilinear(f, p, r - Vec3::new(0.0, 0.5 * sp.y, 0.0)),
        trilinear(f, p, r + Vec3::new(0.0, 0.0, 0.5 * sp.z))
            - trilinear(f, p, r - Vec3::new(0.0, 0.0, 0.5 * sp.z)),
    ) / sp
}

/// Unit direction of decreasing value at `r`; zero when flat or undefined.
pub fn down_gradient(f: &[f32], p: &Params, r: Vec3) -> Vec3 {
    let g = value_gradient(f, p, r);
    let len = g.length();
    if !(len > 0.0) || !len.is_finite() {
        return Vec3::ZERO;
    }
    -g / len
}

/// The root nearest 0 of the ray's quadratic in the quadric `c` (the
/// refinement's fit about `o + sr d`, x over h): the ray meets its zero set
/// at `sr + tq h` (`ray_quadric` in raycast.cl).
pub fn ray_quadric(c: &[f32; REFINE_TERMS], d: Vec3) -> Option<f32> {
    let a = c[4] * d.x * d.x
        + c[5] * d.y * d.y
        + c[6] * d.z * d.z
        + c[7] * d.x * d.y
        + c[8] * d.x * d.z
        + c[9] * d.y * d.z;
    let b = c[1] * d.x + c[2] * d.y + c[3] * d.z;
    let cc = c[0];
    let disc = b * b - 4.0 * a * cc;
    if !(disc >= 0.0) {
        return None;
    }
    let q = -0.5 * (b + disc.sqrt().copysign(b));
    let (t1, t2) = (q / a, cc / q);
    let t = if t2.abs() <= t1.abs() { t2 } else { t1 };
    t.is_finite().then_some(t)
}

/// The refinement's hit near `sr` and its normal facing the ray (`refine_hit`
/// in raycast.cl): `q.pred_iters` rounds of fit and step to the fit's
/// crossing with the ray.
#[allow(clippy::too_many_arguments)]
pub fn refine_hit(
    f: &[f32],
    p: &Params,
    q: &Params,
    iso: f32,
    inv_scale: f32,
    o: Vec3,
    d: Vec3,
    t0: f32,
    mut sr: f32,
) -> Option<(f32, Vec3)> {
    let mut gu = Vec3::ZERO;
    for _ in 0..q.pred_iters {
        let r = o + sr * d;
        let c = refine_fit(f, q, iso, inv_scale, r)?;
        let tq = ray_quadric(&c, d)?;
        if !(tq.abs() * q.h <= q.rho) {
            return None;
        }
        sr += tq * q.h;
        let u = tq * d;
        gu = Vec3::new(
            c[1] + 2.0 * c[4] * u.x + c[7] * u.y + c[8] * u.z,
            c[2] + c[7] * u.x + 2.0 * c[5] * u.y + c[9] * u.z,
            c[3] + c[8] * u.x + c[9] * u.y + 2.0 * c[6] * u.z,
        );
    }
    let gl = (gu.x * gu.x + gu.y * gu.y + gu.z * gu.z).sqrt() / q.h;
    if !(gl > 0.0) || !(sr >= t0) {
        return None;
    }
    let fv = trilinear(f, p, o + sr * d);
    if fv.is_finite() && !(((fv - iso) * inv_scale).abs() <= 2.0 * q.h * gl) {
        return None;
    }
    // the values cross the iso-value within h of the hit along the ray
    let va = trilinear(f, p, o + (sr - q.h) * d);
    let vb = trilinear(f, p, o + (sr + q.h) * d);
    if va.is_finite() && vb.is_finite() && (va - iso) * (vb - iso) > 0.0 {
        return None;
    }
    let mut n = -gu / (gl * q.h);
    if n.dot(d) > 0.0 {
        n = -n;
    }
    Some((sr, n))
}

/// Where the trilinear values cross `iso` between `s_a` (value `va`) and
/// `s_b`: 16 bisections; with the trilinear field's normal facing the ray
/// (`trilinear_crossing` in raycast.cl).
#[allow(clippy::too_many_arguments)]
pub fn trilinear_crossing(
    f: &[f32],
    p: &Params,
    iso: f32,
    o: Vec3,
    d: Vec3,
    mut s_a: f32,
    mut va: f32,
    mut s_b: f32,
) -> (f32, Vec3) {
    for _ in 0..16 {
        let sm = 0.5 * (s_a + s_b);
        let vm = trilinear(f, p, o + sm * d);
        if !((vm - iso) * (va - iso) > 0.0) {
            s_b = sm;
        } else {
            s_a = sm;
            va = vm;
        }
    }
    let s = 0.5 * (s_a + s_b);
    let mut n = down_gradient(f, p, o + s * d);
    if n.dot(d) > 0.0 {
        n = -n;
    }
    (s, n)
}

/// The trilinear field's slope at `r` (`value_slope` in raycast.cl).
pub fn value_slope(f: &[f32], p: &Params, r: Vec3) -> f32 {
    let g = value_gradient(f, p, r);
    (g.x * g.x + g.y * g.y + g.z * g.z).sqrt()
}

/// First hit of the ray: `(s, n facing the origin, iterations)`.
#[allow(clippy::too_many_arguments)]
pub fn raycast_one(
    f: &[f32],
    cs: &Candidates,
    p: &Params,
    q: &Params,
    r: &RenderParams,
    iso: f32,
    tau: f32,
    inv_scale: f32,
    o: Vec3,
    d: Vec3,
) -> Option<(f32, Vec3, i32)> {
    let top = (IVec3::new(p.dims[0], p.dims[1], p.dims[2]) - 1).as_vec3()
        * Vec3::new(p.spacing[0], p.spacing[1], p.spacing[2]);
    let inv = Vec3::ONE / d;
    let (ta, tb) = (-o * inv, (top - o) * inv);
    let (lo3, hi3) = (ta.min(tb), ta.max(tb));
    let t0 = lo3.x.max(lo3.y).max(lo3.z).max(0.0);
    let t1 = hi3.x.min(hi3.y).min(hi3.z);
    if !(t0 <= t1) {
        return None;
    }
    let step = r.b;
    let inv_h = 1.0 / p.h;
    let (mut prev, mut s_prev) = (f32::NAN, t0);
    let max_steps =
        ((top.dot(top).sqrt() / step).ceil() + 2.0).min(RAYCAST_MAX_STEPS as f32) as i32;
    let mut steps = 0;
    let mut s = t0;
    while s <= t1 && steps < max_steps {
        let v = trilinear(f, p, o + s * d);
        if v.is_nan() {
            prev = f32::NAN;
            s += step;
            steps += 1;
            continue;
        }
        let mut cand = (iso - v).abs() < tau;
        // the refinement fits only where the surface may lie within a step
        if cand && q.pred_iters > 0 {
            cand = !((iso - v).abs() > step * value_slope(f, p, o + s * d));
        }
        let cross = !prev.is_nan() && (prev - iso) * (v - iso) < 0.0;
        if (cand || cross) && q.pred_iters > 0 {
            let sr = if cross && !cand {
                s_prev + (s - s_prev) * (prev - iso) / (prev - v)
            } else {
                s
            };
            if let Some((sh, n)) = refine_hit(f, p, q, iso, inv_scale, o, d, t0, sr) {
                return Some((sh, n, q.pred_iters));
            }
            if cross {
                let (sh, n) = trilinear_crossing(f, p, iso, o, d, s_prev, prev, s);
                return Some((sh, n, 0));
            }
        } else if cand || cross {
            let mut sr = if cross && !cand {
                s_prev + (s - s_prev) * (prev - iso) / (prev - v)
            } else {
                s
            };
            let mut s_back = f32::INFINITY;
            let (mut s_lo, mut s_hi) = (f32::INFINITY, f32::NEG_INFINITY);
            let mut cos_nd = 1.0f32;
            let mut it = 0;
            while it < RAYCAST_REFINE {
                let rr = o + sr * d;
                let n0 = down_gradient(f, p, rr);
                if n0.dot(n0) == 0.0 {
                    break;
                }
                let Some((q, mut n, coef)) = predict_frame(cs, p, rr, n0, 0.0) else {
                    break;
                };
                let g = q + coef[3] * n;
                if (g - rr).length() <= r.eps_hit {
                    if n.dot(d) > 0.0 {
                        n = -n;
                    }
                    return Some((sr, n, it + 1));
                }
                let s_new = ray_poly(o, d, q, n, Vec4::from_array(coef), inv_h, sr - step);
                if !((s_new - sr).abs() <= step) {
                    break;
                }
                // a ray point that stops moving or returns to where it was
                // two steps ago (a 2-cycle straddling the surface)
                let still = (s_new - sr).abs() <= r.eps_hit;
                let cycle = (s_new - s_back).abs() <= r.eps_hit;
                if still || cycle {
                    if n.dot(d) > 0.0 {
                        n = -n;
                    }
                    return Some((if still { s_new } else { 0.5 * (s_new + sr) }, n, it + 1));
                }
                s_back = sr;
                sr = s_new;
                if 2 * it >= RAYCAST_REFINE {
                    s_lo = s_lo.min(sr);
                    s_hi = s_hi.max(sr);
                }
                cos_nd = n.dot(d).abs();
                it += 1;
            }
            // a longer cycle that stays within RAYCAST_CYCLE h of the surface
            // (measured along its normal): its middle is the hit
            if it == RAYCAST_REFINE && (s_hi - s_lo) * cos_nd.max(0.2) <= RAYCAST_CYCLE * p.h {
                let rr = o + 0.5 * (s_lo + s_hi) * d;
                let n0 = down_gradient(f, p, rr);
                if n0.dot(n0) > 0.0 {
                    if let Some((_, mut n, _)) = predict_frame(cs, p, rr, n0, 0.0) {
                        if n.dot(d) > 0.0 {
                            n = -n;
                        }
                        return Some((0.5 * (s_lo + s_hi), n, it));
                    }
                }
            }
        }
        prev = v;
        s_prev = s;
        s += step;
        steps += 1;
    }
    None
}

/// The shadow ray of a hit `hit` with normal `n` facing the camera
/// (`volume_lit` in raycast.cl): 0 when the march from a step `b` off the
/// hit toward the light meets the surface before the light.
#[allow(clippy::too_many_arguments)]
pub fn volume_lit(
    f: &[f32],
    cs: &Candidates,
    p: &Params,
    q: &Params,
    r: &RenderParams,
    iso: f32,
    tau: f32,
    inv_scale: f32,
    hit: Vec3,
    n: Vec3,
) -> f32 {
    let to_l = xyz(r.light) - hit;
    let dist = to_l.length();
    let l = to_l / dist;
    if !(n.dot(l) > 0.0) {
        return 1.0;
    }
    let off = r.b;
    match raycast_one(f, cs, p, q, r, iso, tau, inv_scale, hit + off * n, l) {
        Some((s, _, _)) if s + off < dist => 0.0,
        _ => 1.0,
    }
}

/// Same contract as the `raycast` kernel: pixels `first..first + image.len()`.
#[allow(clippy::too_many_arguments)]
pub fn raycast(
    f: &[f32],
    cs: &Candidates,
    p: &Params,
    q: &Params,
    r: &RenderParams,
    iso: f32,
    tau: f32,
    inv_scale: f32,
    first: u32,
    image: &mut [u32],
    hit_p: &mut [[f32; 4]],
    hit_n: &mut [[f32; 4]],
) {
    image
        .par_iter_mut()
        .zip(hit_p.par_iter_mut())
        .zip(hit_n.par_iter_mut())
        .enumerate()
        .for_each(|(gid, ((im, hp), hn))| {
            let (o, d) = camera_ray(r, first + gid as u32);
            match raycast_one(f, cs, p, q, r, iso, tau, inv_scale, o, d) {
                Some((s, n, it)) => {
                    let hit = o + s * d;
                    let lit = if r.size[2] & SHADOWS != 0 {
                        volume_lit(f, cs, p, q, r, iso, tau, inv_scale, hit, n)
                    } else {
                        1.0
                    };
                    *im = pack_rgba(
                        phong(Vec3::new(0.85, 0.82, 0.75), hit, n, d, xyz(r.light), lit),
                        1.0,
                    );
                    let q = hit;
                    *hp = [q.x, q.y, q.z, 1.0];
                    *hn = [n.x, n.y, n.z, it as f32];
                }
                None => {
                    *im = 0;
                    *hp = [0.0; 4];
                    *hn = [0.0; 4];
                }
            }
        });
}
