//! Twin of `kernels-cl/math_probe.cl`: the shared math of the kernels
//! evaluated on arbitrary inputs, for the parity tests (`tests/parity.rs`),
//! through the same twins the stages use.
//!
//! Item `gid` reads [`MATH_PROBE_IN`] floats `a` and writes
//! [`MATH_PROBE_OUT`] (0 where a function reports no result):
//!
//! | out       | what                                                          |
//! |-----------|---------------------------------------------------------------|
//! | 0..8      | `exp_neg` of `a[0..8]` (float8 lanes)                         |
//! | 8         | `exp_neg1(a[0])`                                              |
//! | 9..12, 12 | `inverse_power` of the covariance of the offsets `off(j)`, j < 5, from `(a[15], a[0], a[1])`; its flag |
//! | 13..17, 17| `poly4_solve` of the samples `(a[j], a[j + 8], a[(j + 4) % 16])`, j < 8, weights 1; its flag |
//! | 18..28, 28| `sym10_solve` of the quadratic's 10 monomials at `off(j)`, j < 16, values `a[(j + 3) % 16]`; its flag |
//! | 29..38, 38| `sym9_solve` of the first 9 of them; its flag                  |
//! | 39, 40    | `ray_poly_roots` of the ray from `a[0..3]` along `a[3..6]` and the frame at `a[6..9]`, normal `a[9..12]`, coefficients `a[12..16]`, `1 / h` |
//! | 41        | `ray_poly` of the same, `s_min = a[4]`                        |
//! | 42        | `dbrent` over `1 + gid % 16` neighbours at `off(j)`, weights `|a[(j + 3) % 16]|`, about the origin along one of three unit normals (`gid % 3`), on `[-b, b]` from 0 to `eps_t` |
//!
//! where `off(j) = (a[j], a[(j + 5) % 16], a[(j + 11) % 16])`; `exp_neg`'s
//! inputs should lie in its domain (`x <= 0`, and below 88 at most).

use super::common::{exp_neg, inverse_power, Hood, Neighbours, Poly4, Sym3};
use super::corrector::{dbrent, Terms};
use super::refine::{
    sym10_at, sym10_solve, sym9_solve, sym_at, EDGE_PACKED, EDGE_TERMS, REFINE_PACKED, REFINE_TERMS,
};
use super::render::{ray_poly, ray_poly_roots};
use crate::candidates::Candidates;
use crate::Params;
use glam::{Vec3, Vec4};

/// Floats read per item (`MATH_PROBE_IN` in the kernel).
pub const MATH_PROBE_IN: usize = 16;
/// Floats written per item (`MATH_PROBE_OUT`).
pub const MATH_PROBE_OUT: usize = 43;

/// The unit normals of `dbrent`'s items, by `gid % 3`.
const NORMALS: [[f32; 3]; 3] = [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.36, 0.48, 0.8]];

/// Same contract as the `math_probe` kernel: `x` holds [`MATH_PROBE_IN`]
/// floats per item, `out` [`MATH_PROBE_OUT`], `p` gives `h`, `a1`, `b` and
/// `eps_t`.
pub fn math_probe(x: &[f32], p: &Params, out: &mut [f32]) {
    assert_eq!(x.len() % MATH_PROBE_IN, 0);
    let n = x.len() / MATH_PROBE_IN;
    assert_eq!(out.len(), n * MATH_PROBE_OUT);
    for (gid, (a, o)) in x
        .chunks_exact(MATH_PROBE_IN)
        .zip(out.chunks_exact_mut(MATH_PROBE_OUT))
        .enumerate()
    {
        o.copy_from_slice(&math_probe_one(gid, a.try_into().unwrap(), p));
    }
}

/// One item of [`math_probe`].
pub fn math_probe_one(gid: usize, a: &[f32; MATH_PROBE_IN], p: &Params) -> [f32; MATH_PROBE_OUT] {
    let mut o = [0f32; MATH_PROBE_OUT];
    let off = |j: usize| Vec3::new(a[j], a[(j + 5) % 16], a[(j + 11) % 16]);
    for l in 0..8 {
        o[l] = exp_neg(a[l]);
    }
    o[8] = exp_neg(a[0]);

    let mut c = Sym3::default();
    for j in 0..5 {
        c.add_outer(off(j), 1.0);
    }
    if let Some(v) = inverse_power(c, Vec3::new(a[15], a[0], a[1])) {
        o[9..13].copy_from_slice(&[v.x, v.y, v.z, 1.0]);
    }

    let mut poly = Poly4::default();
    for j in 0..8 {
        poly.add(a[j], a[j + 8], a[(j + 4) % 16], 1.0);
    }
    if let Some(coef) = poly.solve() {
        o[13..17].copy_from_slice(&coef);
        o[17] = 1.0;
    }

    let mut m10 = [0f32; REFINE_PACKED];
    let mut b10 = [0f32; REFINE_TERMS];
    let mut m9 = [0f32; EDGE_PACKED];
    let mut b9 = [0f32; EDGE_TERMS];
    for j in 0..16 {
        let q = off(j);
        let f = a[(j + 3) % 16];
        let t = [
            1.0,
            q.x,
            q.y,
            q.z,
            q.x * q.x,
            q.y * q.y,
            q.z * q.z,
            q.x * q.y,
            q.x * q.z,
            q.y * q.z,
        ];
        for r in 0..REFINE_TERMS {
            for s in r..REFINE_TERMS {
                m10[sym10_at(r, s)] += t[r] * t[s];
            }
            b10[r] += t[r] * f;
        }
        for r in 0..EDGE_TERMS {
            for s in r..EDGE_TERMS {
                m9[sym_at(EDGE_TERMS, r, s)] += t[r] * t[s];
            }
            b9[r] += t[r] * f;
        }
    }
    if let Some(c10) = sym10_solve(&m10, &b10) {
        o[18..28].copy_from_slice(&c10);
        o[28] = 1.0;
    }
    if let Some(c9) = sym9_solve(&m9, &b9) {
        o[29..38].copy_from_slice(&c9);
        o[38] = 1.0;
    }

    let v3 = |k: usize| Vec3::new(a[k], a[k + 1], a[k + 2]);
    let (ro, rd, rq, rn) = (v3(0), v3(3), v3(6), v3(9));
    let rc = Vec4::new(a[12], a[13], a[14], a[15]);
    let inv_h = 1.0 / p.h;
    (o[39], o[40]) = ray_poly_roots(ro, rd, rq, rn, rc, inv_h);
    o[41] = ray_poly(ro, rd, rq, rn, rc, inv_h, a[4]);

    let count = 1 + gid % 16;
    let mut nb = Neighbours::default();
    for j in 0..count {
        let q = off(j);
        (nb.x[j], nb.y[j], nb.z[j], nb.w[j]) = (q.x, q.y, q.z, a[(j + 3) % 16].abs());
    }
    let mut hood = Hood {
        nb,
        count: count as i32,
        fits: true,
    };
    let n = Vec3::from_array(NORMALS[gid % 3]);
    let mut tm = Terms::default();
    o[42] = dbrent(
        &Candidates::default(),
        p,
        Vec3::ZERO,
        n,
        &mut hood,
        &mut tm,
        -p.b,
        0.0,
        p.b,
        p.eps_t,
    );
    o
}
