//! Twin of `kernels-cl/predictor.cl`: WLS plane + covariance normal, then the
//! local polynomial (ALGORITHM.md section 3).

use super::common::{
    ball_box, exp_neg, frame_tangents, inverse_power, lanes_sum, voxel_index, Lanes, Poly4x8, Sym3,
};
use super::flops::{self, add, add_lanes};
use crate::grid::LANES;
use crate::Params;
use glam::Vec3;

/// The weights of `LANES` voxels of a row from `i` (0 past `hi_x`, which
/// the kernel masks; it reads the padding there).
#[inline]
fn row_weights(w: &[f32], row: usize, i: i32, hi_x: i32) -> Lanes {
    std::array::from_fn(|l| {
        if i + (l as i32) <= hi_x {
            w[row + i as usize + l]
        } else {
            0.0
        }
    })
}

/// Fits `g` in the frame `(q, n)` over the ball of radius `rho` around `q`
/// with weights `a1 w_i + (1 - a1) q3`; returns `(A, B, C, D)`, x and y scaled by 1/h.
pub fn fit_poly(w: &[f32], p: &Params, q: Vec3, n: Vec3, a1: f32) -> Option<[f32; 4]> {
    let (u, v) = frame_tangents(n);
    let (lo, hi) = ball_box(q, p.rho, p);
    let rho2 = p.rho * p.rho;
    let inv_h = 1.0 / p.h;
    let inv_h2 = inv_h * inv_h;
    let a2 = 1.0 - a1;
    let mut acc = Poly4x8::default();
    let mut count = 0;
    add(flops::FIT_POLY_FIXED);
    for k in lo.z..=hi.z {
        for j in lo.y..=hi.y {
            let dy = j as f32 * p.spacing[1] - q.y;
            let dz = k as f32 * p.spacing[2] - q.z;
            add(flops::VOXEL_ROW);
            if dy * dy + dz * dz >= rho2 {
                continue; // the whole row is outside
            }
            let row = voxel_index(0, j, k, p);
            for i in (lo.x..=hi.x).step_by(LANES) {
                let wi = row_weights(w, row, i, hi.x);
                let before = count;
                let (mut x, mut y, mut z, mut qw) =
                    ([0f32; LANES], [0f32; LANES], [0f32; LANES], [0f32; LANES]);
                for l in 0..LANES {
                    let dx = (i + l as i32) as f32 * p.spacing[0] - q.x;
                    let dd = dx * dx + dy * dy + dz * dz;
                    let inside = wi[l] > 0.0 && dd < rho2;
                    let wl = a1 * wi[l] + a2 * exp_neg(-dd * inv_h2);
                    qw[l] = if inside { wl } else { 0.0 };
                    count += inside as i32;
                    x[l] = (dx * u.x + dy * u.y + dz * u.z) * inv_h;
                    y[l] = (dx * v.x + dy * v.y + dz * v.z) * inv_h;
                    z[l] = dx * n.x + dy * n.y + dz * n.z;
                }
                add_lanes(flops::FIT_POLY_LANE, (count - before) as u64);
                acc.add(&x, &y, &z, &qw);
            }
        }
    }
    if count < p.min_neighbours {
        return None;
    }
    acc.sum().solve()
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
        let mut sw8 = [0f32; LANES];
        let mut s1x = [0f32; LANES];
        let mut s1y = [0f32; LANES];
        let mut s1z = [0f32; LANES];
        let mut c = [[0f32; LANES]; 6];
        let mut count = 0;
        for k in lo.z..=hi.z {
            for j in lo.y..=hi.y {
                let (py, pz) = (j as f32 * p.spacing[1], k as f32 * p.spacing[2]);
                let (qy, qz) = (py - q.y, pz - q.z);
                add(flops::VOXEL_ROW);
                if qy * qy + qz * qz >= rho2 {
                    continue; // the whole row is outside
                }
                let (dy, dz) = (py - r.y, pz - r.z);
                let row = voxel_index(0, j, k, p);
                for i in (lo.x..=hi.x).step_by(LANES) {
                    let wi = row_weights(w, row, i, hi.x);
                    let before = count;
                    for l in 0..LANES {
                        let px = (i + l as i32) as f32 * p.spacing[0];
                        let qx = px - q.x;
                        let inside = wi[l] > 0.0 && qx * qx + qy * qy + qz * qz < rho2;
                        let wm = if inside { wi[l] } else { 0.0 };
                        count += inside as i32;
                        let dx = px - r.x;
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
                    add_lanes(flops::PRED_LANE, (count - before) as u64);
                }
            }
        }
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
