//! Twin of `kernels-cl/refine.cl`: the refinement on the field values
//! (docs/ALGORITHM.md section 4b). A quadratic `V - f ~ c0 + g.(x - r) +
//! (x - r)^T H (x - r) / 2` is fitted by weighted least squares over the
//! voxels within `rho = 2h` of `r` (weights `exp(-|x - r|^2 / h^2)`), and
//! `r` steps to its zero along the gradient, `P.pred_iters` times.

use super::common::{ball_box, exp_neg, lanes_sum, per_point, trilinear, voxel_index, Lanes};
use crate::grid::LANES;
use crate::Params;
use glam::Vec3;

/// Coefficients of the quadratic: 1, x, y, z, x^2, y^2, z^2, xy, xz, yz.
pub const REFINE_TERMS: usize = 10;
/// Entries of its symmetric normal matrix (upper triangle, by rows).
pub const REFINE_PACKED: usize = 55;

/// Twin of `sym10_at`: index of (p, q), p <= q, in the packed upper triangle.
#[inline]
pub fn sym10_at(p: usize, q: usize) -> usize {
    10 * p - (p * p.saturating_sub(1)) / 2 + (q - p)
}

/// Twin of `sym10_solve`: Cholesky of the packed symmetric matrix, `None`
/// when a pivot is not positive (relative to its diagonal) or a coefficient
/// is not finite.
pub fn sym10_solve(
    a: &[f32; REFINE_PACKED],
    b: &[f32; REFINE_TERMS],
) -> Option<[f32; REFINE_TERMS]> {
    let mut l = [[0f32; REFINE_TERMS]; REFINE_TERMS];
    // each pivot's reciprocal, taken once
    let mut inv = [0f32; REFINE_TERMS];
    for i in 0..REFINE_TERMS {
        for j in 0..=i {
            let mut s = a[sym10_at(j, i)];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if !(s > 1e-6 * a[sym10_at(i, i)]) {
                    return None;
                }
                l[i][i] = s.sqrt();
                inv[i] = 1.0 / l[i][i];
            } else {
                l[i][j] = s * inv[j];
            }
        }
    }
    let mut y = [0f32; REFINE_TERMS];
    for i in 0..REFINE_TERMS {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * y[k];
        }
        y[i] = s * inv[i];
    }
    let mut c = [0f32; REFINE_TERMS];
    for i in (0..REFINE_TERMS).rev() {
        let mut s = y[i];
        for k in i + 1..REFINE_TERMS {
            s -= l[k][i] * c[k];
        }
        c[i] = s * inv[i];
    }
    c.iter().all(|x| x.is_finite()).then_some(c)
}

/// Twin of `mom3_at`: index of the moment `x^e y^a z^c` (`e + a + c <=
/// deg`) among those of degree `<= deg`, ordered by e, then a, then c.
pub fn mom3_at(deg: usize, e: usize, a: usize, c: usize) -> usize {
    let mut m = 0;
    for e2 in 0..e {
        m += (deg - e2 + 1) * (deg - e2 + 2) / 2;
    }
    for a2 in 0..a {
        m += deg - e - a2 + 1;
    }
    m + c
}

/// Twin of `refine_fit`: the quadratic's coefficients around `r` (x scaled
/// by 1/h), `LANES` voxels of a row at a time; per row the weighted moments
/// of x per lane, multiplied into the slice's moments of x and y by the
/// row's powers of y, and at the slice's end into the moments of x, y, z
/// by its powers of z; the normal equations are read from the moments.
pub fn refine_fit(v: &[f32], p: &Params, iso: f32, r: Vec3) -> Option<[f32; REFINE_TERMS]> {
    // the exponents of x, y, z in each term 1, x, y, z, x^2, y^2, z^2, xy, xz, yz
    const EX: [usize; REFINE_TERMS] = [0, 1, 0, 0, 2, 0, 0, 1, 1, 0];
    const EY: [usize; REFINE_TERMS] = [0, 0, 1, 0, 0, 2, 0, 1, 0, 1];
    const EZ: [usize; REFINE_TERMS] = [0, 0, 0, 1, 0, 0, 2, 0, 1, 1];
    let (lo, hi) = ball_box(r, p.rho, p);
    let rho2 = p.rho * p.rho;
    let inv_h = 1.0 / p.h;
    let inv_h2 = inv_h * inv_h;
    let mut mw = [0f32; 35];
    let mut mf = [0f32; 10];
    let mut inside = 0usize;
    for k in lo.z..=hi.z {
        let dz = k as f32 * p.spacing[2] - r.z;
        if dz * dz >= rho2 {
            continue;
        }
        let mut sw = [0f32; 15];
        let mut sf = [0f32; 6];
        for j in lo.y..=hi.y {
            let dy = j as f32 * p.spacing[1] - r.y;
            if dy * dy + dz * dz >= rho2 {
                continue;
            }
            let row = voxel_index(0, j, k, p);
            let mut mm = [[0f32; LANES]; 5];
            let mut fm = [[0f32; LANES]; 3];
            for i in (lo.x..=hi.x).step_by(LANES) {
                for l in 0..LANES {
                    let on_row = i + (l as i32) <= hi.x;
                    let vi = if on_row { v[row + i as usize + l] } else { 0.0 };
                    let px = (i + l as i32) as f32 * p.spacing[0];
                    let dx = px - r.x;
                    let dd = dx * dx + dy * dy + dz * dz;
                    let is_in = dd < rho2 && vi.is_finite() && on_row;
                    let wt = if is_in { exp_neg(-dd * inv_h2) } else { 0.0 };
                    let f = if is_in { vi - iso } else { 0.0 };
                    let x = dx * inv_h;
                    let (w1, w2) = (wt * x, wt * x * x);
                    let w3 = w2 * x;
                    mm[0][l] += wt;
                    mm[1][l] += w1;
                    mm[2][l] += w2;
                    mm[3][l] += w3;
                    mm[4][l] += w3 * x;
                    fm[0][l] += wt * f;
                    fm[1][l] += w1 * f;
                    fm[2][l] += w2 * f;
                    inside += is_in as usize;
                }
            }
            let mx = mm.map(|m| lanes_sum(&m as &Lanes));
            let fx = fm.map(|m| lanes_sum(&m as &Lanes));
            let y = dy * inv_h;
            let y2 = y * y;
            let y3 = y2 * y;
            let yp = [1.0, y, y2, y3, y3 * y];
            let mut m = 0;
            for e in 0..=4 {
                for a in 0..=4 - e {
                    sw[m] += yp[a] * mx[e];
                    m += 1;
                }
            }
            m = 0;
            for e in 0..=2 {
                for a in 0..=2 - e {
                    sf[m] += yp[a] * fx[e];
                    m += 1;
                }
            }
        }
        let z = dz * inv_h;
        let z2 = z * z;
        let z3 = z2 * z;
        let zp = [1.0, z, z2, z3, z3 * z];
        let (mut m, mut s) = (0, 0);
        for e in 0..=4 {
            for a in 0..=4 - e {
                for c in 0..=4 - e - a {
                    mw[m] += zp[c] * sw[s];
                    m += 1;
                }
                s += 1;
            }
        }
        (m, s) = (0, 0);
        for e in 0..=2 {
            for a in 0..=2 - e {
                for c in 0..=2 - e - a {
                    mf[m] += zp[c] * sf[s];
                    m += 1;
                }
                s += 1;
            }
        }
    }
    if (inside as i32) < p.min_neighbours {
        return None;
    }
    // the normal equations: entry (p, q) is the moment of the pair's
    // exponents, entry p of the right-hand side f's moment of term p
    let mut a = [0f32; REFINE_PACKED];
    let mut b = [0f32; REFINE_TERMS];
    let mut m = 0;
    for pi in 0..REFINE_TERMS {
        for q in pi..REFINE_TERMS {
            a[m] = mw[mom3_at(4, EX[pi] + EX[q], EY[pi] + EY[q], EZ[pi] + EZ[q])];
            m += 1;
        }
        b[pi] = mf[mom3_at(2, EX[pi], EY[pi], EZ[pi])];
    }
    sym10_solve(&a, &b)
}

/// Twin of `refine_one`: the refined point and its normal (from high to low
/// values), `None` when a fit fails, the gradient vanishes, the point
/// leaves the ball of radius rho around where it started, or its trilinear
/// value lies more than 2h (at the fit's slope) from the iso-value.
pub fn refine_one(v: &[f32], p: &Params, iso: f32, r0: Vec3) -> Option<(Vec3, Vec3)> {
    let inv_h = 1.0 / p.h;
    let mut r = r0;
    let mut g = Vec3::ZERO;
    for _ in 0..p.pred_iters {
        let c = refine_fit(v, p, iso, r)?;
        g = Vec3::new(c[1] * inv_h, c[2] * inv_h, c[3] * inv_h);
        let g2 = g.x * g.x + g.y * g.y + g.z * g.z;
        if !(g2 > 0.0) {
            return None;
        }
        let s = c[0] / g2;
        r = Vec3::new(r.x - s * g.x, r.y - s * g.y, r.z - s * g.z);
        let d = r - r0;
        if !(d.x * d.x + d.y * d.y + d.z * d.z <= p.rho * p.rho) {
            return None;
        }
    }
    let gl = (g.x * g.x + g.y * g.y + g.z * g.z).sqrt();
    // the data must reach the iso-value near the point (not a plateau near it)
    let fv = trilinear(v, p, r);
    if fv.is_finite() && !((fv - iso).abs() <= 2.0 * p.h * gl) {
        return None;
    }
    Some((r, Vec3::new(-g.x / gl, -g.y / gl, -g.z / gl)))
}

/// Twin of the `refine` kernel over all items: `out_p.w` the distance
/// moved, `out_n.w` 1 for a valid point (0, point kept, for a dropped one).
pub fn refine(
    v: &[f32],
    p: &Params,
    iso: f32,
    pos: &[[f32; 4]],
    nrm: &[[f32; 4]],
    out_p: &mut [[f32; 4]],
    out_n: &mut [[f32; 4]],
) {
    per_point(pos, nrm, out_p, out_n, |r, _, _| refine_one(v, p, iso, r));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_indices_cover_the_upper_triangle_once() {
        let mut seen = [false; REFINE_PACKED];
        let mut m = 0;
        for p in 0..REFINE_TERMS {
            for q in p..REFINE_TERMS {
                assert_eq!(sym10_at(p, q), m, "({p}, {q})");
                assert!(!seen[m]);
                seen[m] = true;
                m += 1;
            }
        }
        assert!(seen.iter().all(|&s| s));
    }

    #[test]
    fn cholesky_solves_a_known_system_and_refuses_a_singular_one() {
        // A = M^T M + I for a fixed M, b = A x for a known x
        let mut full = [[0f64; REFINE_TERMS]; REFINE_TERMS];
        for (i, row) in full.iter_mut().enumerate() {
            for (j, e) in row.iter_mut().enumerate() {
                let s: f64 = (0..REFINE_TERMS)
                    .map(|k| ((k * 7 + i * 3) % 5) as f64 * ((k * 7 + j * 3) % 5) as f64 * 0.1)
                    .sum();
                *e = s + if i == j { 1.0 } else { 0.0 };
            }
        }
        let x: [f64; REFINE_TERMS] = std::array::from_fn(|i| i as f64 - 4.5);
        let mut a = [0f32; REFINE_PACKED];
        for p in 0..REFINE_TERMS {
            for q in p..REFINE_TERMS {
                a[sym10_at(p, q)] = full[p][q] as f32;
            }
        }
        let b: [f32; REFINE_TERMS] = std::array::from_fn(|i| {
            (0..REFINE_TERMS).map(|j| full[i][j] * x[j]).sum::<f64>() as f32
        });
        let c = sym10_solve(&a, &b).unwrap();
        for i in 0..REFINE_TERMS {
            assert!(
                (c[i] as f64 - x[i]).abs() < 1e-3,
                "{i}: {} vs {}",
                c[i],
                x[i]
            );
        }
        let mut singular = a;
        for q in 0..REFINE_TERMS {
            singular[sym10_at(q.min(3), q.max(3))] = 0.0;
        }
        assert!(sym10_solve(&singular, &b).is_none());
    }

    /// The moments' indices are the loops' order: 0, 1, .. with no gap.
    #[test]
    fn moment_indices_follow_the_loops() {
        for deg in [2, 4] {
            let mut m = 0;
            for e in 0..=deg {
                for a in 0..=deg - e {
                    for c in 0..=deg - e - a {
                        assert_eq!(mom3_at(deg, e, a, c), m, "deg {deg}: {e} {a} {c}");
                        m += 1;
                    }
                }
            }
            assert_eq!(m, if deg == 4 { 35 } else { 10 });
        }
    }
}
