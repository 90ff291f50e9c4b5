// A probe of the shared math for the parity tests (tests/parity.rs): item
// gid evaluates exp_neg, inverse_power, poly4_solve, sym10_solve,
// sym9_solve, ray_poly_roots, ray_poly and dbrent (pss_math.h, refine.cl,
// render.cl, corrector.cl) on inputs made from its MATH_PROBE_IN floats and
// writes MATH_PROBE_OUT floats, 0 where a function gives no result. The
// table of inputs and outputs: the CPU twin,
// crates/pss-core/src/cpu/math_probe.rs. P gives h, a1, b and eps_t.
// MATH_PROBE_IN, MATH_PROBE_OUT: from Rust (pss_cl::source::shared_constants)

__kernel void math_probe(__global const float* x, __constant const Params* P,
                         __global float* out, uint count) {
    uint gid = get_global_id(0);
    if (gid >= count) return;
    float a[MATH_PROBE_IN];
    for (int k = 0; k < MATH_PROBE_IN; ++k) a[k] = x[(size_t)gid * MATH_PROBE_IN + k];
    float o[MATH_PROBE_OUT];
    for (int k = 0; k < MATH_PROBE_OUT; ++k) o[k] = 0.f;
#define OFF(j) (float3)(a[(j)], a[((j) + 5) % 16], a[((j) + 11) % 16])

    vstore8(exp_neg(vload8(0, a)), 0, o);
    o[8] = exp_neg1(a[0]);

    Sym3 c = sym3_zero();
    for (int j = 0; j < 5; ++j) sym3_add_outer(&c, OFF(j), 1.f);
    float3 v;
    if (inverse_power(c, (float3)(a[15], a[0], a[1]), &v)) {
        o[9] = v.x; o[10] = v.y; o[11] = v.z; o[12] = 1.f;
    }

    Poly4 poly = poly4_zero();
    for (int j = 0; j < 8; ++j) poly4_add(&poly, a[j], a[j + 8], a[(j + 4) % 16], 1.f);
    float coef[4];
    if (poly4_solve(poly, coef)) {
        for (int k = 0; k < 4; ++k) o[13 + k] = coef[k];
        o[17] = 1.f;
    }

    float m10[REFINE_PACKED], b10[REFINE_TERMS], c10[REFINE_TERMS];
    float m9[EDGE_PACKED], b9[EDGE_TERMS], c9[EDGE_TERMS];
    for (int k = 0; k < REFINE_PACKED; ++k) m10[k] = 0.f;
    for (int k = 0; k < REFINE_TERMS; ++k) b10[k] = 0.f;
    for (int k = 0; k < EDGE_PACKED; ++k) m9[k] = 0.f;
    for (int k = 0; k < EDGE_TERMS; ++k) b9[k] = 0.f;
    for (int j = 0; j < 16; ++j) {
        float3 q = OFF(j);
        float f = a[(j + 3) % 16];
        float t[REFINE_TERMS] = {1.f, q.x, q.y, q.z, q.x * q.x, q.y * q.y, q.z * q.z,
                                 q.x * q.y, q.x * q.z, q.y * q.z};
        for (int r = 0; r < REFINE_TERMS; ++r) {
            for (int s = r; s < REFINE_TERMS; ++s) m10[sym10_at(r, s)] += t[r] * t[s];
            b10[r] += t[r] * f;
        }
        for (int r = 0; r < EDGE_TERMS; ++r) {
            for (int s = r; s < EDGE_TERMS; ++s) m9[sym_at(EDGE_TERMS, r, s)] += t[r] * t[s];
            b9[r] += t[r] * f;
        }
    }
    if (sym10_solve(m10, b10, c10)) {
        for (int k = 0; k < REFINE_TERMS; ++k) o[18 + k] = c10[k];
        o[28] = 1.f;
    }
    if (sym9_solve(m9, b9, c9)) {
        for (int k = 0; k < EDGE_TERMS; ++k) o[29 + k] = c9[k];
        o[38] = 1.f;
    }

    float3 ro = (float3)(a[0], a[1], a[2]), rd = (float3)(a[3], a[4], a[5]);
    float3 rq = (float3)(a[6], a[7], a[8]), rn = (float3)(a[9], a[10], a[11]);
    float4 rc = (float4)(a[12], a[13], a[14], a[15]);
    float inv_h = 1.f / P->h;
    float2 roots = ray_poly_roots(ro, rd, rq, rn, rc, inv_h);
    o[39] = roots.x; o[40] = roots.y;
    o[41] = ray_poly(ro, rd, rq, rn, rc, inv_h, a[4]);

    int nbs = 1 + (int)(gid % 16u);
    Neighbours nb;
    for (int j = 0; j < 16; ++j) {
        float3 q = OFF(j);
        int in = j < nbs;
        nb.x[j] = in ? q.x : 0.f; nb.y[j] = in ? q.y : 0.f; nb.z[j] = in ? q.z : 0.f;
        nb.w[j] = in ? fabs(a[(j + 3) % 16]) : 0.f;
    }
    float3 n = gid % 3u == 0u ? (float3)(0.f, 0.f, 1.f)
             : gid % 3u == 1u ? (float3)(0.6f, 0.f, 0.8f) : (float3)(0.36f, 0.48f, 0.8f);
    // the neighbours fit (fits = 1): dbrent reads no candidate
    Cands C = {0, 0, (int4)(0)};
    Terms tm;
    o[42] = dbrent(&C, P, (float3)(0.f), n, &nb, nbs, 1, &tm, -P->b, 0.f, P->b, P->eps_t);
#undef OFF

    for (int k = 0; k < MATH_PROBE_OUT; ++k) out[(size_t)gid * MATH_PROBE_OUT + k] = o[k];
}
