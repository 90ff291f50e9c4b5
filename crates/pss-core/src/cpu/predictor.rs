//! Twin of `kernels-cl/predictor.cl`: WLS plane + covariance normal, then the
//! local polynomial (ALGORITHM.md section 3).

use super::common::{
    exp_neg, for_cand_lanes, frame_tangents, inverse_power, lanes_sum, Poly4x8, Sym3,
};
use super::flops::{self, add, add_lanes};
use crate::candidates::Candidates;
use crate::grid::LANES;
use crate::Params;
use glam::Vec3;

/// Fits `g` in the frame `(q, n)` over the ball of radius `rho` around `q`
/// with weights `a1 w_i + (1 - a1) q3`; returns `(A, B, C, D)`, x and y scaled by 1/h.
pub fn fit_poly(cs: &Candidates, p: &Params, q: Vec3, n: Vec3, a1: f32) -> Option<[f32; 4]> {
    let (u, v) = frame_tangents(n);
    let inv_h = 1.0 / p.h;
    let inv_h2 = inv_h * inv_h;
    let a2 = 1.0 - a1;
    let mut acc = Poly4x8::default();
    let mut count = 0;
    add(flops::FIT_POLY_FIXED);
    for_cand_lanes(cs, p, q, |b| {
        let (mut x, mut y, mut z, mut qw) =
            ([0f32; LANES], [0f32; LANES], [0f32; LANES], [0f32; LANES]);
        for l in 0..LANES {
            let (dx, dy, dz) = (b.dx[l], b.dy[l], b.dz[l]);
            let wl = if a2 == 0.0 {
                b.wi[l]
            } else {
                a1 * b.wi[l] + a2 * exp_neg(-b.dd[l] * inv_h2)
            };
            qw[l] = if b.inside[l] { wl } else { 0.0 };
            x[l] = (dx * u.x + dy * u.y + dz * u.z) * inv_h;
            y[l] = (dx * v.x + dy * v.y + dz * v.z) * inv_h;
            z[l] = dx * n.x + dy * n.y + dz * n.z;
        }
        let active = b.inside.iter().filter(|&&m| m).count();
        count += active as i32;
        add_lanes(
            if a2 == 0.0 {
                flops::FIT_POLY_LANE_UNMIXED
            } else {
                flops::FIT_POLY_LANE
            },
            active as u64,
        );
        acc.add(&x, &y, &z, &qw);
    });
    if count < p.min_neighbours {
        return None;
    }
    acc.sum().solve()
}

/// The predictor's frame for `r`: plane point `q`, normal `n`, polynomial coefficients.
pub fn predict_frame(
    cs: &Candidates,
    p: &Params,
    r: Vec3,
    n0: Vec3,
) -> Option<(Vec3, Vec3, [f32; 4])> {
    let mut n = n0;
    let mut t = 0.0f32;
    for _ in 0..p.pred_iters {
        add(flops::PRED_ITERATION);
        let q = r + t * n;
        let mut sw8 = [0f32; LANES];
        let mut s1x = [0f32; LANES];
        let mut s1y = [0f32; LANES];
        let mut s1z = [0f32; LANES];
        let mut c = [[0f32; LANES]; 6];
        let mut count = 0;
        for_cand_lanes(cs, p, q, |b| {
            for l in 0..LANES {
                let wm = if b.inside[l] { b.wi[l] } else { 0.0 };
                let (dx, dy, dz) = (b.px[l] - r.x, b.py[l] - r.y, b.pz[l] - r.z);
                let (wx, wy, wz) = (wm * dx, wm * dy, wm * dz);
                sw8[l] += wm;
                s1x[l] += wx;
                s1y[l] += wy;
                s1z[l] += wz;
                c[0][l] += wx * dx;
                c[1][l] += wx * dy;
                c[2][l] += wx * dz;
                c[3][l] += wy * dy;
                c[4][l] += wy * dz;
                c[5][l] += wz * dz;
            }
            let active = b.inside.iter().filter(|&&m| m).count();
            count += active as i32;
            add_lanes(flops::PRED_LANE, active as u64);
        });
        let sw = lanes_sum(&sw8);
        let s1 = Vec3::new(lanes_sum(&s1x), lanes_sum(&s1y), lanes_sum(&s1z));
        let [xx, xy, xz, yy, yz, zz] = c.map(|v| lanes_sum(&v));
        let s2 = Sym3 {
            xx,
            xy,
            xz,
            yy,
            yz,
            zz,
        };
        if count < p.min_neighbours || !(sw > 0.0) {
            return None;
        }
        let t_new = n.dot(s1) / sw;
        // the plane must stay inside the neighbourhood (this also bounds the
        // halo that bricks need: every neighbour lies within 2 rho of r)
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
    Some((q, n, fit_poly(cs, p, q, n, 1.0)?))
}

/// Projects one candidate `r` with initial normal `n0`: returns `(P(r), n)`.
pub fn predict_one(cs: &Candidates, p: &Params, r: Vec3, n0: Vec3) -> Option<(Vec3, Vec3)> {
    let (q, n, coef) = predict_frame(cs, p, r, n0)?;
    add(flops::PREDICT_ONE);
    let out = q + coef[3] * n;
    (out.is_finite() && (out - r).length() <= p.rho).then_some((out, n))
}

/// Same contract as the `predictor` kernel: `out_p.w` is the distance moved,
/// `out_n.w` is 1 for a valid point and 0 for a dropped one.
pub fn predictor(
    cs: &Candidates,
    p: &Params,
    pos: &[[f32; 4]],
    nrm: &[[f32; 4]],
    out_p: &mut [[f32; 4]],
    out_n: &mut [[f32; 4]],
) {
    super::common::per_point(pos, nrm, out_p, out_n, |r, n0, _| predict_one(cs, p, r, n0))
}
