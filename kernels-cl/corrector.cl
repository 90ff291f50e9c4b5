// Corrector (ALGORITHM.md section 4): MLS with mixed weights
// Q_i(t) = a1 q_i + a2 exp(-|p_i - (s + t n)|^2 / h^2), E(t) minimised by
// Brent's method with derivatives, then the covariance normal about the plane
// point, iterated; finally the local polynomial. Neighbours stay those of the
// ball of radius rho around the predictor's point s: the compacted
// candidates there (no volume is read).
// CPU twin: crates/pss-core/src/cpu/corrector.rs. Needs fit_poly from predictor.cl
// and the gathered neighbourhoods (Neighbours, FOR_NEIGHBOURS) of pss_math.h.

// The energy's terms per neighbour for one normal n (dbrent keeps n):
// z = <p - s, n>, the tangential Gaussian g = a2 exp(-(|p - s|^2 - z^2) /
// h^2) (0 for the lanes without a neighbour) and a = a1 q_i, so that E(t)
// takes one exponential per neighbour: q3 = g exp(-(z - t)^2 / h^2).
typedef struct { float z[MAX_NB], g[MAX_NB], a[MAX_NB]; } Terms;

inline void terms8(float3 n, float inv_h2, float a1, float a2, float8 dx, float8 dy, float8 dz,
                   float8 wi, int8 in, float8* z, float8* g, float8* a) {
    float8 dd = dx * dx + dy * dy + dz * dz;
    float8 zz = dx * n.x + dy * n.y + dz * n.z;
    *z = zz;
    *g = select((float8)(0.f), a2 * exp_neg(-(dd - zz * zz) * inv_h2), in);
    *a = a1 * wi;
}

inline void energy8(float8 z, float8 g, float8 a, float t, float inv_h2, float8* e, float8* de) {
    float8 delta = z - t;
    float8 d2 = delta * delta;
    float8 q3 = g * exp_neg(-d2 * inv_h2);
    float8 q = a + q3;
    *e += d2 * q;
    *de += 2.f * delta * (q3 * d2 * inv_h2 - q);
}

// The terms of the gathered neighbours for n (when they fit).
inline void fill_terms(__constant const Params* P, float3 n, Neighbours* nb, int count, Terms* tm) {
    float inv_h2 = 1.f / (P->h * P->h);
    float a1 = P->a1, a2 = 1.f - P->a1;
    for (int b = 0; b < count; b += LANES) {
        float8 z, g, a;
        int8 in = (int8)(0, 1, 2, 3, 4, 5, 6, 7) < (int8)(count - b);
        terms8(n, inv_h2, a1, a2, vload8(0, nb->x + b), vload8(0, nb->y + b),
               vload8(0, nb->z + b), vload8(0, nb->w + b), in, &z, &g, &a);
        vstore8(z, 0, tm->z + b); vstore8(g, 0, tm->g + b); vstore8(a, 0, tm->a + b);
    }
}

// E(t) and E'(t) over the fixed neighbourhood of s: from the terms when the
// neighbours fit, else from the neighbours gathered again (the same floats).
inline float2 energy(const Cands* C, __constant const Params* P,
                     float3 s, float3 n, Neighbours* nb, int count, int fits, Terms* tm, float t) {
    float inv_h2 = 1.f / (P->h * P->h);
    float a1 = P->a1, a2 = 1.f - P->a1;
    float8 e = 0.f, de = 0.f;
    if (fits) {
        for (int b = 0; b < count; b += LANES)
            energy8(vload8(0, tm->z + b), vload8(0, tm->g + b), vload8(0, tm->a + b), t, inv_h2, &e, &de);
    } else {
        FOR_NEIGHBOURS(dx, dy, dz, wi, in, {
            float8 z, g, a;
            terms8(n, inv_h2, a1, a2, dx, dy, dz, wi, in, &z, &g, &a);
            energy8(z, g, a, t, inv_h2, &e, &de);
        })
    }
    return (float2)(lanes_sum(e), lanes_sum(de));
}

// DBRENT_ITMAX: from Rust (pss_cl::source::shared_constants)

// Brent's method with derivatives (Numerical Recipes 10.3) on [lo_t, hi_t],
// started at x0, absolute tolerance tol.
inline float dbrent(const Cands* C, __constant const Params* P,
                    float3 s, float3 n, Neighbours* nb, int count, int fits, Terms* tm,
                    float lo_t, float x0, float hi_t, float tol) {
    if (fits) fill_terms(P, n, nb, count, tm);
    float a = lo_t, b = hi_t;
    float x = x0, v = x0, wv = x0;
    float2 fx2 = energy(C, P, s, n, nb, count, fits, tm, x);
    float fx = fx2.x, fw = fx, fv = fx;
    float dx = fx2.y, dw = dx, dv = dx;
    float d = 0.f, e = 0.f;
    for (int iter = 0; iter < DBRENT_ITMAX; ++iter) {
        float xm = 0.5f * (a + b);
        float tol1 = tol, tol2 = 2.f * tol;
        if (fabs(x - xm) <= tol2 - 0.5f * (b - a)) break;
        if (fabs(e) > tol1) {
            float d1 = 2.f * (b - a), d2 = d1;
            if (dw != dx) d1 = (wv - x) * dx / (dx - dw);
            if (dv != dx) d2 = (v - x) * dx / (dx - dv);
            float u1 = x + d1, u2 = x + d2;
            int ok1 = (a - u1) * (u1 - b) > 0.f && dx * d1 <= 0.f;
            int ok2 = (a - u2) * (u2 - b) > 0.f && dx * d2 <= 0.f;
            float olde = e;
            e = d;
            if (ok1 || ok2) {
                if (ok1 && ok2) d = fabs(d1) < fabs(d2) ? d1 : d2;
                else d = ok1 ? d1 : d2;
                if (fabs(d) <= fabs(0.5f * olde)) {
                    float u = x + d;
                    if (u - a < tol2 || b - u < tol2) d = copysign(tol1, xm - x);
                } else {
                    e = dx >= 0.f ? a - x : b - x;
                    d = 0.5f * e;
                }
            } else {
                e = dx >= 0.f ? a - x : b - x;
                d = 0.5f * e;
            }
        } else {
            e = dx >= 0.f ? a - x : b - x;
            d = 0.5f * e;
        }
        float u;
        float2 fu2;
        if (fabs(d) >= tol1) {
            u = x + d;
            fu2 = energy(C, P, s, n, nb, count, fits, tm, u);
        } else {
            u = x + copysign(tol1, d);
            fu2 = energy(C, P, s, n, nb, count, fits, tm, u);
            if (fu2.x > fx) break;
        }
        float fu = fu2.x, du = fu2.y;
        if (fu <= fx) {
            if (u >= x) a = x; else b = x;
            v = wv; fv = fw; dv = dw;
            wv = x; fw = fx; dw = dx;
            x = u; fx = fu; dx = du;
        } else {
            if (u < x) a = u; else b = u;
            if (fu <= fw || wv == x) {
                v = wv; fv = fw; dv = dw;
                wv = u; fw = fu; dw = du;
            } else if (fu < fv || v == x || v == wv) {
                v = u; fv = fu; dv = du;
            }
        }
    }
    return x;
}

inline int correct_one(const Cands* C, __constant const Params* P,
                       float3 s, float3 n0, float3* p_out, float3* n_out) {
    Neighbours nbs;
    Neighbours* nb = &nbs;
    int fits;
    int count = gather_hood(C, P, s, nb, &fits);
    Terms tms;
    float inv_h2 = 1.f / (P->h * P->h);
    float a1 = P->a1, a2 = 1.f - P->a1;
    float3 n = n0;
    float t = 0.f;
    float3 c = s;
    float3 ec = 0.f;  // c - s, as the loop computes it
    for (int it = 0; it < P->corr_iters; ++it) {
        float t_new = dbrent(C, P, s, n, nb, count, fits, &tms, -P->b, 0.f, P->b, P->eps_t);
        c = s + t_new * n;
        float3 e = t_new * n;
        ec = e;
        float8 cxx = 0.f, cxy = 0.f, cxz = 0.f, cyy = 0.f, cyz = 0.f, czz = 0.f;
        FOR_NEIGHBOURS(gx, gy, gz, wi, in, {
            float8 dx = gx - e.x, dy = gy - e.y, dz = gz - e.z;
            float8 q = select((float8)(0.f),
                              a1 * wi + a2 * exp_neg(-(dx * dx + dy * dy + dz * dz) * inv_h2), in);
            float8 qx = q * dx, qy = q * dy, qz = q * dz;
            cxx += qx * dx; cxy += qx * dy; cxz += qx * dz;
            cyy += qy * dy; cyz += qy * dz; czz += qz * dz;
        })
        Sym3 cov = {lanes_sum(cxx), lanes_sum(cxy), lanes_sum(cxz),
                    lanes_sum(cyy), lanes_sum(cyz), lanes_sum(czz)};
        if (count < P->min_neighbours) return 0;
        float3 n_new;
        if (!inverse_power(cov, n, &n_new)) return 0;
        n = n_new;
        float dt = fabs(t_new - t);
        t = t_new;
        if (dt < P->eps_t) break;
    }
    float coef[4];
    // Decision (ARCHITECTURE.md): the final polynomial uses the volume weights q alone.
    if (!fit_poly(C, P, s, ec, n, nb, count, fits, coef)) return 0;
    float3 p = c + coef[3] * n;
    if (!all(isfinite(p)) || length(p - s) > P->rho) return 0;
    *p_out = p;
    *n_out = n;
    return 1;
}

__kernel void corrector(__global const float* soa, __global const uint* cells, int4 grid,
                        __constant const Params* P,
                        __global const float4* pos, __global const float4* nrm,
                        __global float4* out_p, __global float4* out_n, uint count) {
    uint gid = get_global_id(0);
    if (gid >= count) return;
    Cands C = {soa, cells, grid};
    float3 s = pos[gid].xyz;
    float3 p, n;
    if (correct_one(&C, P, s, nrm[gid].xyz, &p, &n)) {
        out_p[gid] = (float4)(p, length(p - s));
        out_n[gid] = (float4)(n, 1.f);
    } else {
        out_p[gid] = (float4)(s, 0.f);
        out_n[gid] = (float4)(0.f);
    }
}
