//! Twin of `kernels-cl/predictor.cl`: WLS plane + covariance normal, then the
//! local polynomial (ALGORITHM.md section 3).

use super::common::{ball_box, frame_tangents, inverse_power, voxel_index, voxel_pos, Poly4, Sym3};
use super::flops::{self, add};
use crate::Params;
use glam::Vec3;

/// Fits `g` in the frame `(q, n)` over the ball of radius `rho` around `q`
/// with weights `a1 w_i + (1 - a1) q3`; returns `(A, B, C, D)`, x and y scaled by 1/h.
pub fn fit_poly(w: &[f32], p: &Params, q: Vec3, n: Vec3, a1: f32) -> Option<[f32; 4]> {
    let (u, v) = frame_tangents(n);
    let (lo, hi) = ball_box(q, p.rho, p);
    let rho2 = p.rho * p.rho;
    let inv_h = 1.0 / p.h;
    let inv_h2 = inv_h * inv_h;
    let a2 = 1.0 - a1;
    let mut acc = Poly4::default();
    let mut count = 0;
    add(flops::FIT_POLY_FIXED);
    for k in lo.z..=hi.z {
        for j in lo.y..=hi.y {
            for i in lo.x..=hi.x {
                let wi = w[voxel_index(i, j, k, p)];
                if !(wi > 0.0) {
                    continue;
                }
                add(flops::VOXEL_TEST);
                let d = voxel_pos(i, j, k, p) - q;
                let dd = d.dot(d);
                if dd >= rho2 {
                    continue;
                }
                add(flops::FIT_POLY_VOXEL);
                let qw = a1 * wi + a2 * (-dd * inv_h2).exp();
                acc.add(d.dot(u) * inv_h, d.dot(v) * inv_h, d.dot(n), qw);
                count += 1;
            }
        }
    }
    if count < p.min_neighbours {
        return None;
    }
    acc.solve()
}

/// The predictor's frame for `r`: plane point `q`, normal `n`, polynomial coefficients.
pub fn predict_frame(w: &[f32], p: &Params, r: Vec3, n0: Vec3) -> Option<(Vec3, Vec3, [f32; 4])> {
    let mut n = n0;
    let mut t = 0.0f32;
    let rho2 = p.rho * p.rho;
    for _ in 0..p.pred_iters {
        add(flops::PRED_ITERATION);
        let q = r + t * n;
        let (lo, hi) = ball_box(q, p.rho, p);
        let mut sw = 0.0f32;
        let mut s1 = Vec3::ZERO;
        let mut s2 = Sym3::default();
        let mut count = 0;
        for k in lo.z..=hi.z {
            for j in lo.y..=hi.y {
                for i in lo.x..=hi.x {
                    let wi = w[voxel_index(i, j, k, p)];
                    if !(wi > 0.0) {
                        continue;
                    }
                    add(flops::VOXEL_TEST);
                    let pos = voxel_pos(i, j, k, p);
                    let dq = pos - q;
                    if dq.dot(dq) >= rho2 {
                        continue;
                    }
                    add(flops::PRED_MOMENTS);
                    let d = pos - r;
                    sw += wi;
                    s1 += wi * d;
                    s2.add_outer(d, wi);
                    count += 1;
                }
            }
        }
        if count < p.min_neighbours || !(sw > 0.0) {
            return None;
        }
        let t_new = n.dot(s1) / sw;
        // the plane must stay inside the neighbourhood (this also bounds the
        // halo that bricks need: every voxel read lies within 2 rho of r)
        if !(t_new.abs() <= p.rho) {
            return None;
        }
        // covariance about q_new = r + t_new n from the raw moments about r
        let e = t_new * n;
        let c = Sym3 {
            xx: s2.xx - 2.0 * s1.x * e.x + sw * e.x * e.x,
            yy: s2.yy - 2.0 * s1.y * e.y + sw * e.y * e.y,
            zz: s2.zz - 2.0 * s1.z * e.z + sw * e.z * e.z,
            xy: s2.xy - s1.x * e.y - e.x * s1.y + sw * e.x * e.y,
            xz: s2.xz - s1.x * e.z - e.x * s1.z + sw * e.x * e.z,
            yz: s2.yz - s1.y * e.z - e.y * s1.z + sw * e.y * e.z,
        };
        let n_new = inverse_power(c, n)?;
        let dt = (t_new - t).abs();
        t = t_new;
        n = n_new;
        if dt < p.eps_t {
            break;
        }
    }
    let q = r + t * n;
    Some((q, n, fit_poly(w, p, q, n, 1.0)?))
}

/// Projects one candidate `r` with initial normal `n0`: returns `(P(r), n)`.
pub fn predict_one(w: &[f32], p: &Params, r: Vec3, n0: Vec3) -> Option<(Vec3, Vec3)> {
    let (q, n, coef) = predict_frame(w, p, r, n0)?;
    add(flops::PREDICT_ONE);
    let out = q + coef[3] * n;
    (out.is_finite() && (out - r).length() <= p.rho).then_some((out, n))
}

/// Same contract as the `predictor` kernel: `out_p.w` is the distance moved,
/// `out_n.w` is 1 for a valid point and 0 for a dropped one.
pub fn predictor(
    w: &[f32],
    p: &Params,
    pos: &[[f32; 4]],
    nrm: &[[f32; 4]],
    out_p: &mut [[f32; 4]],
    out_n: &mut [[f32; 4]],
) {
    super::common::per_point(pos, nrm, out_p, out_n, |r, n0| predict_one(w, p, r, n0))
}
