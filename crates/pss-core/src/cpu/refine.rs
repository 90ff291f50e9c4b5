//! Twin of `kernels-cl/refine.cl`: the refinement on the field values
//! (docs/ALGORITHM.md section 4b). A quadratic `V - f ~ c0 + g.(x - r) +
//! (x - r)^T H (x - r) / 2` is fitted by weighted least squares over the
//! voxels within `rho = 2h` of `r` (weights `exp(-|x - r|^2 / h^2)`), and
//! `r` steps to its zero along the gradient, `P.pred_iters` times.

use super::common::{
    ball_box, exp_neg, frame_tangents, lanes_sum, per_point_flagged, trilinear, voxel_index, Lanes,
    Sym3,
};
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
    sym_solve(a, b)
}

/// [`sym10_solve`] for `N` unknowns, the matrix packed by rows in
/// `N (N + 1) / 2` entries: both kernels' solvers (`sym10_solve`,
/// `sym9_solve`) run these operations in this order.
pub fn sym_solve<const N: usize>(a: &[f32], b: &[f32; N]) -> Option<[f32; N]> {
    assert_eq!(a.len(), N * (N + 1) / 2);
    let (rows, l, inv) = cholesky::<N>(a, |_| 1e-6);
    if rows < N {
        return None;
    }
    let y = forward(&l, &inv, b, N);
    let mut c = [0f32; N];
    back(&l, &inv, &y, &mut c, N);
    c.iter().all(|x| x.is_finite()).then_some(c)
}

/// The Cholesky factor of the packed symmetric `N x N` matrix `a`, row by
/// row until the first pivot `i` not above `tol(i)` of its diagonal: the
/// rows factored (`N` when all were), the factor and each pivot's
/// reciprocal (taken once). The kernels' solvers run these operations in
/// this order.
fn cholesky<const N: usize>(
    a: &[f32],
    tol: impl Fn(usize) -> f32,
) -> (usize, [[f32; N]; N], [f32; N]) {
    let mut l = [[0f32; N]; N];
    let mut inv = [0f32; N];
    for i in 0..N {
        for j in 0..=i {
            let mut s = a[sym_at(N, j, i)];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if !(s > tol(i) * a[sym_at(N, i, i)]) {
                    return (i, l, inv);
                }
                l[i][i] = s.sqrt();
                inv[i] = 1.0 / l[i][i];
            } else {
                l[i][j] = s * inv[j];
            }
        }
    }
    (N, l, inv)
}

/// Forward substitution `L y = b` over the leading `k` unknowns.
fn forward<const N: usize>(l: &[[f32; N]; N], inv: &[f32; N], b: &[f32], k: usize) -> [f32; N] {
    let mut y = [0f32; N];
    for i in 0..k {
        let mut s = b[i];
        for m in 0..i {
            s -= l[i][m] * y[m];
        }
        y[i] = s * inv[i];
    }
    y
}

/// Back substitution `L^T c = y` over the leading `k` unknowns (`c[..k]`).
fn back<const N: usize>(l: &[[f32; N]; N], inv: &[f32; N], y: &[f32; N], c: &mut [f32], k: usize) {
    for i in (0..k).rev() {
        let mut s = y[i];
        for m in i + 1..k {
            s -= l[m][i] * c[m];
        }
        c[i] = s * inv[i];
    }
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

/// Twin of `powers`: `1, x, x^2, ..` (each the last times x).
fn powers<const M: usize>(x: f32) -> [f32; M] {
    let mut p = [1f32; M];
    for a in 1..M {
        p[a] = p[a - 1] * x;
    }
    p
}

/// Twin of `fold_y`: a row's moments of x (`row[e]`, x^e) into the slice's
/// moments of x and y (`x^e y^a`, `e + a <= deg`, by e then a) by the row's
/// powers of y.
fn fold_y(slice: &mut [f32], row: &[f32], yp: &[f32], deg: usize) {
    let mut m = 0;
    for e in 0..=deg {
        for a in 0..=deg - e {
            slice[m] += yp[a] * row[e];
            m += 1;
        }
    }
}

/// Twin of `fold_z`: a slice's moments of x and y into the ball's moments
/// of x, y, z (ordered as [`mom3_at`]) by the slice's powers of z.
fn fold_z(ball: &mut [f32], slice: &[f32], zp: &[f32], deg: usize) {
    let (mut m, mut s) = (0, 0);
    for e in 0..=deg {
        for a in 0..=deg - e {
            for c in 0..=deg - e - a {
                ball[m] += zp[c] * slice[s];
                m += 1;
            }
            s += 1;
        }
    }
}

/// Twin of `refine_fit`: the quadratic's coefficients around `r` (x scaled
/// by 1/h, the values less `iso` times `inv_scale`, a power of two near 1
/// over the data's range, so neither 1e30 nor 1e-30 leaves float32's range
/// in the normal equations), `LANES` voxels of a row at a time; per row the weighted moments
/// of x per lane, multiplied into the slice's moments of x and y by the
/// row's powers of y, and at the slice's end into the moments of x, y, z
/// by its powers of z; the normal equations are read from the moments.
pub fn refine_fit(
    v: &[f32],
    p: &Params,
    iso: f32,
    inv_scale: f32,
    r: Vec3,
) -> Option<[f32; REFINE_TERMS]> {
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
                    let f = if is_in { (vi - iso) * inv_scale } else { 0.0 };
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
            let yp: [f32; 5] = powers(dy * inv_h);
            fold_y(&mut sw, &mx, &yp, 4);
            fold_y(&mut sf, &fx, &yp, 2);
        }
        let zp: [f32; 5] = powers(dz * inv_h);
        fold_z(&mut mw, &sw, &zp, 4);
        fold_z(&mut mf, &sf, &zp, 2);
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

/// Terms of the refinement's fit ([`refine_fit3`]): the quadric's 10, the
/// bend term `x_n^2 |x_t|^2`, the cubic's 10.
pub const REFINE3_TERMS: usize = 21;
/// Entries of its symmetric normal matrix (upper triangle, by rows).
pub const REFINE3_PACKED: usize = REFINE3_TERMS * (REFINE3_TERMS + 1) / 2;
/// A pivot of the bend or cubic terms below this fraction of its diagonal
/// leaves them out of the fit ([`sym21_solve`]): on slices thicker than
/// about h the ball holds three planes or fewer along that axis, where `z^3`
/// is `z` times a constant. A well-sampled ball's pivots are 0.1 or more.
pub const REFINE_CUBIC_PIVOT: f32 = 1e-4;

/// The refinement fits the bend and cubic terms only where its ball's radius
/// is at least this many of the coarsest spacings (five planes or more
/// along every axis wherever the point sits): on thicker slices the cubic
/// followed a sharp edge's sampling (a clean torus, edge 1 voxel, spacing 1,
/// 1, 2: 0.035 voxel RMS against the quadric's 0.007). Just under 2.5, so
/// that `h` = 1.25 on isotropic voxels (`rho` shrunk by 5e-6) passes.
pub const REFINE_CUBIC_SPAN: f32 = 2.49;

/// Twin of `sym21_solve`: Cholesky of the packed normal equations of
/// [`refine_fit3`] on as many leading terms as are well posed (a quadric
/// pivot not positive fails, as [`sym10_solve`]; one of the bend term's
/// below [`REFINE_CUBIC_PIVOT`] of its diagonal leaves the quadric, one of
/// the cubic's the quadric and the bend term): the terms solved for (10, 11
/// or 21), the coefficients (the others 0) and the quadric's own solution
/// (the leading 10 terms alone, from the same factor).
pub fn sym21_solve(a: &[f32; REFINE3_PACKED], b: &[f32; REFINE3_TERMS]) -> Option<Fit3> {
    const N: usize = REFINE3_TERMS;
    let tol = |i: usize| {
        if i < REFINE_TERMS {
            1e-6
        } else {
            REFINE_CUBIC_PIVOT
        }
    };
    let (rows, l, inv) = cholesky::<N>(a, tol);
    let k = match rows {
        N => N,
        i if i < REFINE_TERMS => return None,
        REFINE_TERMS => REFINE_TERMS,
        _ => REFINE_TERMS + 1,
    };
    let y = forward(&l, &inv, b, k);
    let mut c = [0f32; N];
    back(&l, &inv, &y, &mut c, k);
    let mut cq = [0f32; REFINE_TERMS];
    back(&l, &inv, &y, &mut cq, REFINE_TERMS);
    (c[..k].iter().all(|x| x.is_finite()) && cq.iter().all(|x| x.is_finite())).then_some(Fit3 {
        terms: k,
        c,
        quadric: cq,
    })
}

/// [`refine_fit3`]'s solution: the terms fitted, their coefficients and the
/// quadric's own (its gradient and Hessian vary less than the cubic's).
#[derive(Clone, Copy, Debug)]
pub struct Fit3 {
    pub terms: usize,
    pub c: [f32; REFINE3_TERMS],
    pub quadric: [f32; REFINE_TERMS],
}

/// Twin of `refine_fit3`: the refinement's fit of `V - f` around `r`, the
/// quadric of [`refine_fit`], the bend term `x_n^2 |x_t|^2` (`x_n` along the
/// unit `n`, or no term with `n` 0) and the full cubic (x scaled by 1/h;
/// coefficients 1, x, y, z, x^2, y^2, z^2, xy, xz, yz, the bend term,
/// x^3, x^2 y, x^2 z, x y^2, x y z, x z^2, y^3, y^2 z, y z^2, z^3), the
/// terms fitted as [`sym21_solve`]. Per row the lanes' moments of x to x^6,
/// of f x^0..3 and of the bend term T (w T x^0..3, w T^2, w T f), summed
/// into the slice's and the ball's as [`refine_fit`] does.
pub fn refine_fit3(
    v: &[f32],
    p: &Params,
    iso: f32,
    inv_scale: f32,
    r: Vec3,
    n: Vec3,
) -> Option<Fit3> {
    const N: usize = REFINE3_TERMS;
    const B: usize = REFINE_TERMS;
    const EX: [usize; N] = [
        0, 1, 0, 0, 2, 0, 0, 1, 1, 0, 0, 3, 2, 2, 1, 1, 1, 0, 0, 0, 0,
    ];
    const EY: [usize; N] = [
        0, 0, 1, 0, 0, 2, 0, 1, 0, 1, 0, 0, 1, 0, 2, 1, 0, 3, 2, 1, 0,
    ];
    const EZ: [usize; N] = [
        0, 0, 0, 1, 0, 0, 2, 0, 1, 1, 0, 0, 0, 1, 0, 1, 2, 0, 1, 2, 3,
    ];
    let (lo, hi) = ball_box(r, p.rho, p);
    let rho2 = p.rho * p.rho;
    let inv_h = 1.0 / p.h;
    let inv_h2 = inv_h * inv_h;
    let mut mw = [0f32; 84];
    let mut mf = [0f32; 20];
    let mut mt = [0f32; 20];
    let (mut mtt, mut mtf) = (0f32, 0f32);
    let mut inside = 0usize;
    for k in lo.z..=hi.z {
        let dz = k as f32 * p.spacing[2] - r.z;
        if dz * dz >= rho2 {
            continue;
        }
        let z = dz * inv_h;
        let mut sw = [0f32; 28];
        let mut sf = [0f32; 10];
        let mut st = [0f32; 10];
        let (mut stt, mut stf) = (0f32, 0f32);
        for j in lo.y..=hi.y {
            let dy = j as f32 * p.spacing[1] - r.y;
            if dy * dy + dz * dz >= rho2 {
                continue;
            }
            let y = dy * inv_h;
            let yzn = n.y * y + n.z * z;
            let yz2 = y * y + z * z;
            let row = voxel_index(0, j, k, p);
            let mut mm = [[0f32; LANES]; 7];
            let mut fm = [[0f32; LANES]; 4];
            let mut tm = [[0f32; LANES]; 6];
            for i in (lo.x..=hi.x).step_by(LANES) {
                for l in 0..LANES {
                    let on_row = i + (l as i32) <= hi.x;
                    let vi = if on_row { v[row + i as usize + l] } else { 0.0 };
                    let px = (i + l as i32) as f32 * p.spacing[0];
                    let dx = px - r.x;
                    let dd = dx * dx + dy * dy + dz * dz;
                    let is_in = dd < rho2 && vi.is_finite() && on_row;
                    let wt = if is_in { exp_neg(-dd * inv_h2) } else { 0.0 };
                    let f = if is_in { (vi - iso) * inv_scale } else { 0.0 };
                    let x = dx * inv_h;
                    let w1 = wt * x;
                    let w2 = w1 * x;
                    let w3 = w2 * x;
                    let w4 = w3 * x;
                    let w5 = w4 * x;
                    for (e, we) in [wt, w1, w2, w3, w4, w5, w5 * x].into_iter().enumerate() {
                        mm[e][l] += we;
                    }
                    fm[0][l] += wt * f;
                    fm[1][l] += w1 * f;
                    fm[2][l] += w2 * f;
                    fm[3][l] += w3 * f;
                    let xn = n.x * x + yzn;
                    let xn2 = xn * xn;
                    let t = xn2 * (x * x + yz2 - xn2);
                    let wt1 = wt * t;
                    tm[0][l] += wt1;
                    tm[1][l] += w1 * t;
                    tm[2][l] += w2 * t;
                    tm[3][l] += w3 * t;
                    tm[4][l] += wt1 * t;
                    tm[5][l] += wt1 * f;
                    inside += is_in as usize;
                }
            }
            let mx = mm.map(|m| lanes_sum(&m as &Lanes));
            let fx = fm.map(|m| lanes_sum(&m as &Lanes));
            let tx = tm.map(|m| lanes_sum(&m as &Lanes));
            stt += tx[4];
            stf += tx[5];
            let yp: [f32; 7] = powers(y);
            fold_y(&mut sw, &mx, &yp, 6);
            fold_y(&mut sf, &fx, &yp, 3);
            fold_y(&mut st, &tx, &yp, 3);
        }
        let zp: [f32; 7] = powers(z);
        fold_z(&mut mw, &sw, &zp, 6);
        fold_z(&mut mf, &sf, &zp, 3);
        fold_z(&mut mt, &st, &zp, 3);
        mtt += stt;
        mtf += stf;
    }
    if (inside as i32) < p.min_neighbours {
        return None;
    }
    let mut a = [0f32; REFINE3_PACKED];
    let mut b = [0f32; N];
    let mut m = 0;
    for pi in 0..N {
        for q in pi..N {
            a[m] = match (pi, q) {
                (B, B) => mtt,
                (B, q) => mt[mom3_at(3, EX[q], EY[q], EZ[q])],
                (pi, B) => mt[mom3_at(3, EX[pi], EY[pi], EZ[pi])],
                _ => mw[mom3_at(6, EX[pi] + EX[q], EY[pi] + EY[q], EZ[pi] + EZ[q])],
            };
            m += 1;
        }
        b[pi] = if pi == B {
            mtf
        } else {
            mf[mom3_at(3, EX[pi], EY[pi], EZ[pi])]
        };
    }
    sym21_solve(&a, &b)
}

/// Twin of `refine_one`: the refined point and its normal (from high to low
/// values), `None` when a fit fails, the gradient vanishes, the point
/// leaves the ball of radius rho around where it started, or its trilinear
/// value lies more than h (at the fit's slope) from the iso-value. Then,
/// with `edge.ht > 0`, the edge profile's fit ([`edge_one`]) where it
/// holds; the third value tells whether it did.
pub fn refine_one(
    v: &[f32],
    p: &Params,
    iso: f32,
    inv_scale: f32,
    edge: Edge,
    r0: Vec3,
    n0: Vec3,
) -> Option<(Vec3, Vec3, bool)> {
    let (r, n, bend) = refine_quadric(v, p, iso, inv_scale, r0, n0)?;
    if edge.ht > 0.0 {
        if let Some((q, m)) = edge_one(v, p, iso, edge, r, n, bend) {
            return Some((q, m, true));
        }
    }
    Some((r, n, false))
}

/// Twin of `refine_one`'s fit-and-step iterations: the point, the normal
/// and the value Hessian over the slope (the level set's curvature seen
/// along the tangents) of the last fit.
pub fn refine_quadric(
    v: &[f32],
    p: &Params,
    iso: f32,
    inv_scale: f32,
    r0: Vec3,
    n0: Vec3,
) -> Option<(Vec3, Vec3, Sym3)> {
    let inv_h = 1.0 / p.h;
    let mut r = r0;
    // the bend and cubic terms where the ball spans REFINE_CUBIC_SPAN
    // spacings or more along every axis (fewer planes: the cubic follows the
    // sampling of a sharp edge)
    let smax = p.spacing[0].max(p.spacing[1].max(p.spacing[2]));
    let quadric_only = !(p.rho >= REFINE_CUBIC_SPAN * smax);
    let mut g = Vec3::ZERO;
    // the bend term's normal: unit, or 0 (the term then left out)
    let nl = (n0.x * n0.x + n0.y * n0.y + n0.z * n0.z).sqrt();
    let mut n = if nl > 0.0 && nl.is_finite() {
        Vec3::new(n0.x / nl, n0.y / nl, n0.z / nl)
    } else {
        Vec3::ZERO
    };
    let mut hess = Sym3::default();
    for it in 0..p.pred_iters {
        // the value from the whole fit, the slope and bend from the quadric's;
        // the first of several rounds fits the quadric alone (it only has to
        // bring the point near the zero: the same RMS on the sweep, 40% less
        // work)
        let fit = if quadric_only || (it == 0 && p.pred_iters > 1) {
            let q = refine_fit(v, p, iso, inv_scale, r)?;
            let mut c = [0f32; REFINE3_TERMS];
            c[..REFINE_TERMS].copy_from_slice(&q);
            Fit3 {
                terms: REFINE_TERMS,
                c,
                quadric: q,
            }
        } else {
            refine_fit3(v, p, iso, inv_scale, r, n)?
        };
        let c = fit.quadric;
        let inv_h2 = inv_h * inv_h;
        hess = Sym3 {
            xx: 2.0 * c[4] * inv_h2,
            yy: 2.0 * c[5] * inv_h2,
            zz: 2.0 * c[6] * inv_h2,
            xy: c[7] * inv_h2,
            xz: c[8] * inv_h2,
            yz: c[9] * inv_h2,
        };
        g = Vec3::new(c[1] * inv_h, c[2] * inv_h, c[3] * inv_h);
        let g2 = g.x * g.x + g.y * g.y + g.z * g.z;
        if !(g2 > 0.0) {
            return None;
        }
        let il = 1.0 / g2.sqrt();
        n = Vec3::new(g.x * il, g.y * il, g.z * il);
        if quadric_only || (it == 0 && p.pred_iters > 1) {
            // the quadric's own step
            let sq = c[0] / g2;
            r = Vec3::new(r.x - sq * g.x, r.y - sq * g.y, r.z - sq * g.z);
        } else {
            // Newton along the quadric's direction with the whole fit's
            // slope there (the quadric's own slope is biased low across a
            // tanh edge, which made the steps converge slowly)
            let c3 = fit.c;
            let mut sl = (c3[1] * n.x + c3[2] * n.y + c3[3] * n.z) * inv_h;
            if !(sl > 0.0) {
                sl = g2 * il;
            }
            let s = c3[0] / sl;
            r = Vec3::new(r.x - s * n.x, r.y - s * n.y, r.z - s * n.z);
        }
        let d = r - r0;
        if !(d.x * d.x + d.y * d.y + d.z * d.z <= p.rho * p.rho) {
            return None;
        }
    }
    let gl = (g.x * g.x + g.y * g.y + g.z * g.z).sqrt();
    // the data must reach the iso-value near the point (not a plateau near it)
    let fv = trilinear(v, p, r);
    if fv.is_finite() && !(((fv - iso) * inv_scale).abs() <= p.h * gl) {
        return None;
    }
    let bend = Sym3 {
        xx: hess.xx / gl,
        xy: hess.xy / gl,
        xz: hess.xz / gl,
        yy: hess.yy / gl,
        yz: hess.yz / gl,
        zz: hess.zz / gl,
    };
    Some((r, Vec3::new(-g.x / gl, -g.y / gl, -g.z / gl), bend))
}

/// Twin of the `refine` kernel over all items: `out_p.w` the distance
/// moved, `out_n.w` 1 for a refined point, 2 for one the step fit placed
/// (0, point kept, for a failed one).
#[allow(clippy::too_many_arguments)]
pub fn refine(
    v: &[f32],
    p: &Params,
    iso: f32,
    inv_scale: f32,
    edge: Edge,
    pos: &[[f32; 4]],
    nrm: &[[f32; 4]],
    out_p: &mut [[f32; 4]],
    out_n: &mut [[f32; 4]],
) {
    per_point_flagged(pos, nrm, out_p, out_n, |r, n, _| {
        refine_one(v, p, iso, inv_scale, edge, r, n)
            .map(|(q, n, stepped)| (q, n, if stepped { 2.0 } else { 1.0 }))
    });
}

/// The edge profile's unknowns (docs/ALGORITHM.md section 4c): the level
/// `a` and half-step `b` (in units of the window's half range), the inverse
/// width `1/w`, the surface's offset `delta` along the normal, its slopes
/// `theta1, theta2` and curvatures `k11, k12, k22` (tangential coordinates
/// scaled by `1/ht`).
pub const EDGE_TERMS: usize = 9;
/// Entries of its symmetric normal matrix (upper triangle, by rows).
pub const EDGE_PACKED: usize = 45;
/// Passes over the window: one at the start, one at each trial step of
/// Levenberg-Marquardt.
pub const EDGE_PASSES: i32 = 4;
/// The window's half thickness along the normal (voxel units).
pub const EDGE_NORMAL: f32 = 3.0;
/// The window's tangential cut: `(u^2 + v^2) / ht^2 <= EDGE_QMAX`.
pub const EDGE_QMAX: f32 = 4.0;
/// The fit is taken only where the iso-value lies within this fraction of
/// the fitted step's half-height from its middle (not near a plateau, where
/// the crossing hangs on the profile's tails).
pub const EDGE_YMAX: f32 = 0.8;
/// The window's radius `2 ht` is at most this share of the surface's
/// smallest radius of curvature (by the quadratic's Hessian; a fit whose own
/// surface bends twice as much is not taken).
pub const EDGE_BEND: f32 = 0.7;
/// The narrowest window worth fitting (`ht`, voxel units): a narrower one
/// holds too few voxels to beat the quadratic.
pub const EDGE_HT_MIN: f32 = 1.5;
/// The widest window (`ht`, voxel units): it holds about `2 pi EDGE_NORMAL
/// EDGE_QMAX ht^2` = 924 voxels, within [`EDGE_MAX`]; a wider one would be
/// cut in scan order, one-sided.
pub const EDGE_HT_MAX: f32 = 3.5;
/// The window moves onto the step first where the slabs place it farther
/// than this from the quadratic's point (voxel units): an iso-value near
/// one level puts the quadratic's point up to a voxel off a sharp step,
/// where the slab test reads a wide edge. At 0.25 it moved centred edges
/// too, for the worse.
pub const EDGE_RECENTRE: f32 = 0.5;
/// The farthest the fit may move the quadratic's point (voxel units). On a
/// centred edge its corrections are hundredths of a voxel, at an iso-value
/// off the step's middle tenths; farther ones were fits that had not
/// converged to a wide edge's width.
pub const EDGE_MOVE: f32 = 0.5;
/// Voxels a fit needs, at least (three per unknown and more).
pub const EDGE_MIN: i32 = 30;
/// Voxels a fit reads, at most (the window holds about `2 pi EDGE_NORMAL
/// EDGE_QMAX ht^2` voxels: 680 at `ht` = 3).
pub const EDGE_MAX: usize = 1024;
/// No fit where the step across the window's two inner slabs (`s` in
/// `-EDGE_NORMAL / 2 .. 0` and `0 .. EDGE_NORMAL / 2`, their mean values)
/// is less than this share of the step across the outer two: for a tanh
/// edge of width `w` it is 0.77 at `w` = 0.5, 0.59 at 1, 0.43 at 2, 0.40 at
/// 2.5 and 1/3 on a linear ramp, so the fit runs where `w` is about 1.75 or
/// less (and [`Edge::wmax`] then holds the fitted width).
pub const EDGE_SHARP: f32 = 0.46;

/// No fit's point stands whose fitted width is below this (voxel units):
/// a step narrower than a third of a voxel falls between two samples,
/// where no profile places it, and the fits then followed the noise and
/// the staircase (a noisy label mask 0.145 voxel RMS with them, 0.068
/// without; docs/ALGORITHM.md section 4c).
pub const EDGE_WMIN: f32 = 0.35;

/// The edge profile fit's settings: `ht` its tangential Gaussian width
/// (voxel units; 0 turns it off), `wmax` the widest edge it is taken for.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C)]
pub struct Edge {
    pub ht: f32,
    pub wmax: f32,
}

impl Edge {
    /// No edge profile fit: the quadratic's result stands.
    pub const OFF: Edge = Edge { ht: 0.0, wmax: 0.0 };
}

/// Twin of `sym_at`: index of (p, q), p <= q, in the upper triangle of an
/// `n` x `n` matrix packed by rows.
#[inline]
pub fn sym_at(n: usize, p: usize, q: usize) -> usize {
    n * p - (p * p.saturating_sub(1)) / 2 + (q - p)
}

/// Twin of `sym9_solve`: [`sym_solve`] for the edge fit's 9 unknowns.
pub fn sym9_solve(a: &[f32; EDGE_PACKED], b: &[f32; EDGE_TERMS]) -> Option<[f32; EDGE_TERMS]> {
    sym_solve(a, b)
}

/// Twin of `tanh_fast`: `tanh(z)` from [`exp_neg`] (as the kernel computes it).
#[inline]
pub fn tanh_fast(z: f32) -> f32 {
    let e = exp_neg(-2.0 * z.abs());
    let t = (1.0 - e) / (1.0 + e);
    if z < 0.0 {
        -t
    } else {
        t
    }
}

/// The edge fit's window: per voxel (at most [`EDGE_MAX`], in scan order)
/// its distance `s` along the normal, tangential coordinates `uu, vv` over
/// `ht`, weight and value; `count` of them, then zero weights up to the
/// next multiple of `LANES`.
struct EdgeWindow {
    s: [f32; EDGE_MAX],
    uu: [f32; EDGE_MAX],
    vv: [f32; EDGE_MAX],
    w: [f32; EDGE_MAX],
    val: [f32; EDGE_MAX],
    count: usize,
}

/// Twin of `sym2_max_abs`: the larger absolute eigenvalue of the symmetric
/// 2x2 `[a11 a12; a12 a22]`.
#[inline]
pub fn sym2_max_abs(a11: f32, a12: f32, a22: f32) -> f32 {
    let (mean, diff) = (0.5 * (a11 + a22), 0.5 * (a11 - a22));
    mean.abs() + (diff * diff + a12 * a12).sqrt()
}

/// Twin of `sharpest_bend`: the largest absolute principal curvature of
/// `b` in the plane of `t1, t2`.
pub fn sharpest_bend(b: Sym3, t1: Vec3, t2: Vec3) -> f32 {
    let mul = |t: Vec3| {
        Vec3::new(
            b.xx * t.x + b.xy * t.y + b.xz * t.z,
            b.xy * t.x + b.yy * t.y + b.yz * t.z,
            b.xz * t.x + b.yz * t.y + b.zz * t.z,
        )
    };
    let (m1, m2) = (mul(t1), mul(t2));
    let a11 = t1.x * m1.x + t1.y * m1.y + t1.z * m1.z;
    let a12 = t1.x * m2.x + t1.y * m2.y + t1.z * m2.z;
    let a22 = t2.x * m2.x + t2.y * m2.y + t2.z * m2.z;
    sym2_max_abs(a11, a12, a22)
}

/// Twin of `edge_slabs`: the mean values of the four slabs across the edge
/// fit's window around `c` (frame `n, t1, t2, 1 / ht`): `s` below
/// `-EDGE_NORMAL / 2`, below 0, below `EDGE_NORMAL / 2`, and above (the
/// outer two the step's levels, the inner two its width), `LANES` voxels of
/// a row at a time as the kernel sums them, nothing stored; `None` with
/// fewer than [`EDGE_MIN`] voxels or more than [`EDGE_MAX`], an empty slab
/// or no step down along `n`.
fn edge_slabs(
    v: &[f32],
    p: &Params,
    c: Vec3,
    (n, t1, t2, inv_ht): (Vec3, Vec3, Vec3, f32),
    ht: f32,
) -> Option<[f32; 4]> {
    let reach = EDGE_NORMAL.max(EDGE_QMAX.sqrt() * ht);
    let (lo, hi) = ball_box(c, reach, p);
    let mid = 0.5 * EDGE_NORMAL;
    let (mut sum, mut cnt) = ([[0f32; LANES]; 4], [0i32; 4]);
    for k in lo.z..=hi.z {
        let dz = k as f32 * p.spacing[2] - c.z;
        for j in lo.y..=hi.y {
            let dy = j as f32 * p.spacing[1] - c.y;
            let row = voxel_index(0, j, k, p);
            for i in (lo.x..=hi.x).step_by(LANES) {
                for l in 0..LANES {
                    let on_row = i + (l as i32) <= hi.x;
                    let val = if on_row { v[row + i as usize + l] } else { 0.0 };
                    let dx = (i + l as i32) as f32 * p.spacing[0] - c.x;
                    let s = dx * n.x + dy * n.y + dz * n.z;
                    let uu = (dx * t1.x + dy * t1.y + dz * t1.z) * inv_ht;
                    let vv = (dx * t2.x + dy * t2.y + dz * t2.z) * inv_ht;
                    let q = uu * uu + vv * vv;
                    let inside =
                        s.abs() <= EDGE_NORMAL && q <= EDGE_QMAX && val.is_finite() && on_row;
                    let (b0, b1, b2) = (s < -mid, s < 0.0, s < mid);
                    let slab = [
                        inside && b0,
                        inside && b1 && !b0,
                        inside && b2 && !b1,
                        inside && !b2,
                    ];
                    for b in 0..4 {
                        sum[b][l] += if slab[b] { val } else { 0.0 };
                        cnt[b] += slab[b] as i32;
                    }
                }
            }
        }
    }
    let count: i32 = cnt.iter().sum();
    if count < EDGE_MIN || count > EDGE_MAX as i32 || cnt.contains(&0) {
        return None;
    }
    let m: [f32; 4] = std::array::from_fn(|b| lanes_sum(&sum[b]) / cnt[b] as f32);
    (m[0] - m[3] > 0.0).then_some(m)
}

/// Twin of `edge_gather`: the edge fit's window around `c` into `win`: the
/// voxels [`edge_slabs`] counts (at most [`EDGE_MAX`]), in scan order, with
/// their weights, then voxels of no weight up to the next multiple of
/// `LANES`.
fn edge_gather(
    v: &[f32],
    p: &Params,
    iso: f32,
    c: Vec3,
    (n, t1, t2, inv_ht): (Vec3, Vec3, Vec3, f32),
    ht: f32,
    win: &mut EdgeWindow,
) {
    let reach = EDGE_NORMAL.max(EDGE_QMAX.sqrt() * ht);
    let (lo, hi) = ball_box(c, reach, p);
    win.count = 0;
    'scan: for k in lo.z..=hi.z {
        let dz = k as f32 * p.spacing[2] - c.z;
        for j in lo.y..=hi.y {
            let dy = j as f32 * p.spacing[1] - c.y;
            let row = voxel_index(0, j, k, p);
            for i in lo.x..=hi.x {
                if win.count == EDGE_MAX {
                    break 'scan;
                }
                let dx = i as f32 * p.spacing[0] - c.x;
                let s = dx * n.x + dy * n.y + dz * n.z;
                if !(s.abs() <= EDGE_NORMAL) {
                    continue;
                }
                let uu = (dx * t1.x + dy * t1.y + dz * t1.z) * inv_ht;
                let vv = (dx * t2.x + dy * t2.y + dz * t2.z) * inv_ht;
                let q = uu * uu + vv * vv;
                let val = v[row + i as usize];
                if !(q <= EDGE_QMAX) || !val.is_finite() {
                    continue;
                }
                let at = win.count;
                (win.s[at], win.uu[at], win.vv[at]) = (s, uu, vv);
                // the weight below
                (win.w[at], win.val[at]) = (q, val);
                win.count += 1;
            }
        }
    }
    // up to the next multiple of LANES (EDGE_MAX is one), voxels of no
    // weight (exp_neg of -1e30 is 0)
    let end = win.count.next_multiple_of(LANES);
    for at in win.count..end {
        (win.s[at], win.uu[at], win.vv[at], win.w[at], win.val[at]) = (0.0, 0.0, 0.0, 1e30, iso);
    }
    for w in &mut win.w[..end] {
        *w = exp_neg(-*w);
    }
}

/// Twin of `edge_pass`: the weighted squared residual of the profile `x`
/// over the window, its normal matrix `J^T W J` (packed) and gradient `J^T
/// W e`, the values scaled by `inv_sc` about `iso`; voxel `i` adds to lane
/// `i % LANES` of each entry, in voxel order, and [`lanes_sum`] adds the
/// lanes, as the kernel's float8 loop does.
fn edge_pass(
    win: &EdgeWindow,
    iso: f32,
    inv_sc: f32,
    x: &[f32; EDGE_TERMS],
    a: &mut [f32; EDGE_PACKED],
    g: &mut [f32; EDGE_TERMS],
) -> f32 {
    let mut am = [[0f32; LANES]; EDGE_PACKED];
    let mut gm = [[0f32; LANES]; EDGE_TERMS];
    let mut cm = [0f32; LANES];
    // per lane first, then the sums lane by lane (loops the compiler
    // vectorises)
    for i in (0..win.count).step_by(LANES) {
        let at = |a: &[f32; EDGE_MAX]| -> Lanes { std::array::from_fn(|l| a[i + l]) };
        let (w, val) = (at(&win.w), at(&win.val));
        let (s, uu, vv) = (at(&win.s), at(&win.uu), at(&win.vv));
        let mut j = [[0f32; LANES]; EDGE_TERMS];
        let mut e = [0f32; LANES];
        for l in 0..LANES {
            let (uu, vv) = (uu[l], vv[l]);
            let height = x[3]
                + x[4] * uu
                + x[5] * vv
                + 0.5 * x[6] * uu * uu
                + x[7] * uu * vv
                + 0.5 * x[8] * vv * vv;
            let sd = s[l] - height;
            let t = tanh_fast(sd * x[2]);
            e[l] = x[0] + x[1] * t - (val[l] - iso) * inv_sc;
            let bs = x[1] * (1.0 - t * t);
            let c = -bs * x[2];
            let jl = [
                1.0,
                t,
                bs * sd,
                c,
                c * uu,
                c * vv,
                0.5 * c * uu * uu,
                c * uu * vv,
                0.5 * c * vv * vv,
            ];
            for pi in 0..EDGE_TERMS {
                j[pi][l] = jl[pi];
            }
        }
        let mut m = 0;
        for pi in 0..EDGE_TERMS {
            let wj: Lanes = std::array::from_fn(|l| w[l] * j[pi][l]);
            for q in pi..EDGE_TERMS {
                for l in 0..LANES {
                    am[m][l] += wj[l] * j[q][l];
                }
                m += 1;
            }
            for l in 0..LANES {
                gm[pi][l] += wj[l] * e[l];
            }
        }
        for l in 0..LANES {
            cm[l] += w[l] * e[l] * e[l];
        }
    }
    for m in 0..EDGE_PACKED {
        a[m] = lanes_sum(&am[m]);
    }
    for pi in 0..EDGE_TERMS {
        g[pi] = lanes_sum(&gm[pi]);
    }
    lanes_sum(&cm)
}

/// Twin of `edge_one`: fits `V - f ~ sc (a + b tanh((s - height(u, v)) /
/// w))` (docs/ALGORITHM.md section 4c) over the voxels within `EDGE_NORMAL`
/// of `r` along `n` and `2 ht` across, by Levenberg-Marquardt from a unit
/// step of width 1 at `r` (the window first moved onto the step where the
/// slabs place it more than [`EDGE_RECENTRE`] off), and returns the
/// profile's iso-crossing with the fitted surface's normal. `None` (keep the
/// quadratic's point) with too few voxels, no step down along `n`, a wide
/// edge, a failed fit, a width above `edge.wmax` or below [`EDGE_WMIN`], an iso-value near a
/// plateau of the fit, a strong bend, or a move beyond [`EDGE_MOVE`].
pub fn edge_one(
    v: &[f32],
    p: &Params,
    iso: f32,
    edge: Edge,
    r: Vec3,
    n: Vec3,
    bend: Sym3,
) -> Option<(Vec3, Vec3)> {
    let (t1, t2) = frame_tangents(n);
    // the window's radius 2 ht within EDGE_BEND of the surface's smallest
    // radius of curvature, as the quadratic sees it
    let kappa = sharpest_bend(bend, t1, t2);
    let ht = edge.ht.min(EDGE_BEND / (2.0 * kappa));
    if !(ht >= EDGE_HT_MIN) {
        return None;
    }
    let inv_ht = 1.0 / ht;
    let frame = (n, t1, t2, inv_ht);
    let mut m = edge_slabs(v, p, r, frame, ht)?;
    // where a sharp step would sit: the inner slabs' share of the step is
    // (s0 + EDGE_NORMAL / 2) / (EDGE_NORMAL / 2); a window centred a voxel
    // off the step (an iso-value near one level) reads as a wide edge, so
    // it moves onto the step first
    let share = ((m[1] - m[3]) + (m[2] - m[3])) / (m[0] - m[3]);
    let s0 = (0.5 * EDGE_NORMAL * (share - 1.0)).clamp(-1.0, 1.0);
    let (mut c, mut shift) = (r, 0.0f32);
    if s0.abs() > EDGE_RECENTRE {
        shift = s0;
        c = Vec3::new(r.x + s0 * n.x, r.y + s0 * n.y, r.z + s0 * n.z);
        m = edge_slabs(v, p, c, frame, ht)?;
    }
    let half = 0.5 * (m[0] - m[3]);
    if !(m[1] - m[2] >= EDGE_SHARP * (m[0] - m[3])) {
        return None;
    }
    let mut win = EdgeWindow {
        s: [0.0; EDGE_MAX],
        uu: [0.0; EDGE_MAX],
        vv: [0.0; EDGE_MAX],
        w: [0.0; EDGE_MAX],
        val: [0.0; EDGE_MAX],
        count: 0,
    };
    edge_gather(v, p, iso, c, frame, ht, &mut win);
    let inv_sc = 1.0 / half;
    // from high values to low along n: a step down of width 1
    let mut x = [0f32; EDGE_TERMS];
    x[0] = (0.5 * (m[0] + m[3]) - iso) * inv_sc;
    x[1] = -1.0;
    x[2] = 1.0;
    let mut a = [0f32; EDGE_PACKED];
    let mut g = [0f32; EDGE_TERMS];
    let mut cost = edge_pass(&win, iso, inv_sc, &x, &mut a, &mut g);
    let mut lambda = 1e-2f32;
    let (mut ta, mut tg) = ([0f32; EDGE_PACKED], [0f32; EDGE_TERMS]);
    for _ in 1..EDGE_PASSES {
        let mut m = a;
        let mut rhs = [0f32; EDGE_TERMS];
        for i in 0..EDGE_TERMS {
            let d = sym_at(EDGE_TERMS, i, i);
            m[d] = a[d] * (1.0 + lambda);
            rhs[i] = -g[i];
        }
        let Some(dx) = sym9_solve(&m, &rhs) else {
            lambda *= 10.0;
            continue;
        };
        let mut trial = x;
        for i in 0..EDGE_TERMS {
            trial[i] += dx[i];
        }
        if !(trial[2] > 0.0) {
            lambda *= 10.0;
            continue;
        }
        let c = edge_pass(&win, iso, inv_sc, &trial, &mut ta, &mut tg);
        if c < cost {
            (x, a, g, cost) = (trial, ta, tg, c);
            lambda *= 0.2;
        } else {
            lambda *= 10.0;
        }
    }
    // the iso-value's place on the fitted step: tanh(z) = y by Newton from
    // z = y (tanh is concave there, so z rises to the root)
    let y = -x[0] / x[1];
    let width = 1.0 / x[2];
    if !(y.abs() <= EDGE_YMAX) || !(width <= edge.wmax) || !(width >= EDGE_WMIN) {
        return None;
    }
    // the fitted surface's sharpest bend: the window must stay well inside
    // its radius of curvature for the height's quadratic to hold
    let fitted = sym2_max_abs(
        x[6] * inv_ht * inv_ht,
        x[7] * inv_ht * inv_ht,
        x[8] * inv_ht * inv_ht,
    );
    if !(2.0 * ht * fitted <= 2.0 * EDGE_BEND) {
        return None;
    }
    let mut z = y;
    for _ in 0..8 {
        let t = tanh_fast(z);
        z += (y - t) / (1.0 - t * t);
    }
    let s = x[3] + z / x[2];
    let moved = shift + s;
    if !(moved.abs() <= EDGE_MOVE) {
        return None;
    }
    let q = Vec3::new(c.x + s * n.x, c.y + s * n.y, c.z + s * n.z);
    // the fitted surface's normal: n less the height's slope along t1, t2
    let (h1, h2) = (x[4] * inv_ht, x[5] * inv_ht);
    let m = Vec3::new(
        n.x - h1 * t1.x - h2 * t2.x,
        n.y - h1 * t1.y - h2 * t2.y,
        n.z - h1 * t1.z - h2 * t2.z,
    );
    let ml = (m.x * m.x + m.y * m.y + m.z * m.z).sqrt();
    if !(ml > 0.0) {
        return None;
    }
    Some((q, Vec3::new(m.x / ml, m.y / ml, m.z / ml)))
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

    /// A field that is a cubic polynomial around `r` is fitted exactly
    /// (every coefficient, the bend term 0) with all 21 terms; on slices so
    /// thick that the ball holds three of them the cubic terms are left out
    /// and the quadric part still fits; the quadric's own solution is the
    /// 10-term fit's.
    #[test]
    fn the_cubic_fit_recovers_a_cubic_and_drops_terms_on_thick_slices() {
        const EX: [i32; 20] = [0, 1, 0, 0, 2, 0, 0, 1, 1, 0, 3, 2, 2, 1, 1, 1, 0, 0, 0, 0];
        const EY: [i32; 20] = [0, 0, 1, 0, 0, 2, 0, 1, 0, 1, 0, 1, 0, 2, 1, 0, 3, 2, 1, 0];
        const EZ: [i32; 20] = [0, 0, 0, 1, 0, 0, 2, 0, 1, 1, 0, 0, 1, 0, 1, 2, 0, 1, 2, 3];
        // coefficients of the field in units of x / h (the fit's frame)
        let coef: [f64; 20] = std::array::from_fn(|t| ((t * 37 + 11) % 17) as f64 / 17.0 - 0.4);
        let h = 2.0f32;
        let r = Vec3::new(8.3, 7.6, 8.1);
        let field = |sz: f32, n: [i32; 3]| {
            let mut v = Vec::new();
            for k in 0..n[2] {
                for j in 0..n[1] {
                    for i in 0..n[0] {
                        let x = [i as f32 - r.x, j as f32 - r.y, k as f32 * sz - r.z]
                            .map(|d| d as f64 / h as f64);
                        let f: f64 = (0..20)
                            .map(|t| {
                                coef[t] * x[0].powi(EX[t]) * x[1].powi(EY[t]) * x[2].powi(EZ[t])
                            })
                            .sum();
                        v.push((10.0 + f) as f32);
                    }
                }
            }
            v
        };
        let params = |sz: f32, n: [i32; 3]| Params {
            dims: [n[0], n[1], n[2], 0],
            spacing: [1.0, 1.0, sz, 0.0],
            h,
            rho: 2.0 * h * (1.0 - 5e-6),
            min_neighbours: 20,
            ..Default::default()
        };
        let n = [17, 17, 17];
        let v = field(1.0, n);
        let fit = refine_fit3(&v, &params(1.0, n), 10.0, 1.0, r, Vec3::Z).unwrap();
        assert_eq!(fit.terms, REFINE3_TERMS);
        // the fit's order: the quadric, the bend term, the cubic
        let at = |t: usize| if t < 10 { t } else { t + 1 };
        for t in 0..20 {
            let want = coef[t];
            assert!(
                (fit.c[at(t)] as f64 - want).abs() < 2e-3,
                "term {t}: {} vs {want}",
                fit.c[at(t)]
            );
        }
        assert!(fit.c[10].abs() < 2e-3, "bend term {}", fit.c[10]);
        let quadric = refine_fit(&v, &params(1.0, n), 10.0, 1.0, r).unwrap();
        for t in 0..REFINE_TERMS {
            assert!(
                (fit.quadric[t] - quadric[t]).abs() < 1e-4,
                "quadric term {t}"
            );
        }
        // slices 3 apart: the ball of radius 4 holds three planes
        let n = [17, 17, 6];
        let v = field(3.0, n);
        let fit = refine_fit3(&v, &params(3.0, n), 10.0, 1.0, r, Vec3::Z).unwrap();
        assert!(fit.terms < REFINE3_TERMS, "{} terms", fit.terms);
        assert!(fit.c[11..].iter().all(|&c| c == 0.0));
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
