//! Twin of `kernels-cl/raycast.cl`: ray casting a volume's PSS.

use super::common::{trilinear, xyz};
use super::predictor::predict_frame;
use super::render::{camera_ray, pack_rgba, phong, ray_poly};
use crate::candidates::Candidates;
use crate::{Params, RenderParams};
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

/// Unit direction of decreasing value at `r`; zero when flat or undefined.
pub fn down_gradient(f: &[f32], p: &Params, r: Vec3) -> Vec3 {
    let sp = Vec3::new(p.spacing[0], p.spacing[1], p.spacing[2]);
    let g = Vec3::new(
        trilinear(f, p, r + Vec3::new(0.5 * sp.x, 0.0, 0.0))
            - trilinear(f, p, r - Vec3::new(0.5 * sp.x, 0.0, 0.0)),
        trilinear(f, p, r + Vec3::new(0.0, 0.5 * sp.y, 0.0))
            - trilinear(f, p, r - Vec3::new(0.0, 0.5 * sp.y, 0.0)),
        trilinear(f, p, r + Vec3::new(0.0, 0.0, 0.5 * sp.z))
            - trilinear(f, p, r - Vec3::new(0.0, 0.0, 0.5 * sp.z)),
    ) / sp;
    let len = g.length();
    if !(len > 0.0) || !len.is_finite() {
        return Vec3::ZERO;
    }
    -g / len
}

/// First hit of the ray: `(s, n facing the origin, iterations)`.
#[allow(clippy::too_many_arguments)]
pub fn raycast_one(
    f: &[f32],
    cs: &Candidates,
    p: &Params,
    r: &RenderParams,
    iso: f32,
    tau: f32,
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
        let cand = (iso - v).abs() < tau;
        let cross = !prev.is_nan() && (prev - iso) * (v - iso) < 0.0;
        if cand || cross {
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

/// Same contract as the `raycast` kernel: pixels `first..first + image.len()`.
#[allow(clippy::too_many_arguments)]
pub fn raycast(
    f: &[f32],
    cs: &Candidates,
    p: &Params,
    r: &RenderParams,
    iso: f32,
    tau: f32,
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
            match raycast_one(f, cs, p, r, iso, tau, o, d) {
                Some((s, n, it)) => {
                    let q = o + s * d;
                    *im = pack_rgba(
                        phong(Vec3::new(0.85, 0.82, 0.75), q, n, d, xyz(r.light), 1.0),
                        1.0,
                    );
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
