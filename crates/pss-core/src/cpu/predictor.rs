//! Twin of `kernels-cl/predictor.cl`: WLS plane + covariance normal, then the
//! local polynomial (ALGORITHM.md section 3).

use super::common::{
    for_neighbours, frame_tangents, inverse_power, lanes_sum, Hood, Poly4x8, Sym3,
};
use super::flops::{self, add, add_lanes};
use crate::candidates::Candidates;
use crate::grid::LANES;
use crate::Params;
use glam::Vec3;

/// Fits `g` in the frame `(s + e, n)` over the neighbours of the gathered
/// neighbourhood of `s` (`hood`, offsets `p - s`) that lie within `rho` of
/// `s + e`, with the voxels' weights; returns `(A, B, C, D)`, x and y
/// scaled by 1/h.
pub fn fit_poly(
    cs: &Candidates,
    p: &Params,
    s: Vec3,
    e: Vec3,
    n: Vec3,
    hood: &mut Hood,
) -> Option<[f32; 4]> {
    let (u, v) = frame_tangents(n);
    let inv_h = 1.0 / p.h;
    let rho2 = p.rho * p.rho;
    let mut acc = Poly4x8::default();
    add(flops::FIT_POLY_FIXED);
    for_neighbours(cs, p, s, hood, |gx, gy, gz, wi, inside| {
        let (mut x, mut y, mut z, mut qw) =
            ([0f32; LANES], [0f32; LANES], [0f32; LANES], [0f32; LANES]);
        for l in 0..LANES {
            let (dx, dy, dz) = (gx[l] - e.x, gy[l] - e.y, gz[l] - e.z);
            let dd = dx * dx + dy * dy + dz * dz;
            qw[l] = if inside[l] > 0.0 && dd < rho2 {
                wi[l]
            } else {
                0.0
            };
            x[l] = (dx * u.x + dy * u.y + dz * u.z) * inv_h;
            y[l] = (dx * v.x + dy * v.y + dz * v.z) * inv_h;
            z[l] = dx * n.x + dy * n.y + dz * n.z;
        }
        add_lanes(flops::FIT_POLY_LANE, inside.iter().sum::<f32>() as u64);
        acc.add(&x, &y, &z, &qw);
    });
    if hood.count < p.min_neighbours {
        return None;
    }
    acc.sum().solve()
}

/// The predictor's frame for `r`: plane point `q`, normal `n`, polynomial
/// coefficients, over the ball of radius `rho` around `s = r + t0 n0`
/// (`t0` the first-order distance to the surface along `n0`), gathered once.
pub fn predict_frame(
    cs: &Candidates,
    p: &Params,
    r: Vec3,
    n0: Vec3,
    t0: f32,
) -> Option<(Vec3, Vec3, [f32; 4])> {
    let s = r + t0 * n0;
    let mut hood = Hood::gather(cs, p, s);
    if hood.count < p.min_neighbours {
        return None;
    }
    add(flops::PRED_MOMENTS);
    let mut sw8 = [0f32; LANES];
    let mut s1x = [0f32; LANES];
    let mut s1y = [0f32; LANES];
    let mut s1z = [0f32; LANES];
    let mut c = [[0f32; LANES]; 6];
    for_neighbours(cs, p, s, &mut hood, |dx, dy, dz, wi, inside| {
        for l in 0..LANES {
            let wm = if inside[l] > 0.0 { wi[l] } else { 0.0 };
            let (wx, wy, wz) = (wm * dx[l], wm * dy[l], wm * dz[l]);
            sw8[l] += wm;
            s1x[l] += wx;
            s1y[l] += wy;
            s1z[l] += wz;
            c[0][l] += wx * dx[l];
            c[1][l] += wx * dy[l];
            c[2][l] += wx * dz[l];
            c[3][l] += wy * dy[l];
            c[4][l] += wy * dz[l];
            c[5][l] += wz * dz[l];
        }
        add_lanes(flops::PRED_LANE, inside.iter().sum::<f32>() as u64);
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
    if !(sw > 0.0) {
        return None;
    }
    let mut n = n0;
    let mut t = 0.0f32;
    for _ in 0..p.pred_iters {
        add(flops::PRED_ITERATION);
        let t_new = n.dot(s1) / sw;
        // the plane must stay inside the neighbourhood (this also bounds the
        // halo that bricks need: every neighbour lies within 2 rho of s)
        if !(t_new.abs() <= p.rho) {
            return None;
        }
        // covariance about q_new = s + t_new n from the raw moments about s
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
    let e = t * n;
    let coef = fit_poly(cs, p, s, e, n, &mut hood)?;
    Some((s + e, n, coef))
}

/// Projects one candidate `r` with initial normal `n0`: returns `(P(r), n)`.
pub fn predict_one(
    cs: &Candidates,
    p: &Params,
    r: Vec3,
    n0: Vec3,
    t0: f32,
) -> Option<(Vec3, Vec3)> {
    let (q, n, coef) = predict_frame(cs, p, r, n0, t0)?;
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
    super::common::per_point(pos, nrm, out_p, out_n, |r, n0, gid| {
        predict_one(cs, p, r, n0, nrm[gid][3])
    })
}
