// Corrector (ALGORITHM.md section 4): MLS with mixed weights
// Q_i(t) = a1 q_i + a2 exp(-|p_i - (s + t n)|^2 / h^2), E(t) minimised by
// Brent's method with derivatives, then the covariance normal about the plane
// point, iterated; finally the local polynomial. Neighbours stay those of the
// ball of radius rho around the predictor's point s.
// CPU twin: crates/pss-core/src/cpu/corrector.rs. Needs fit_poly from predictor.cl.

// The fixed neighbourhood of s: gathered once into private memory as
// offsets p - s and weights, one array per coordinate (read LANES at a time),
// when it has at most MAX_NB voxels (count >= 0); otherwise scanned from the
// volume each time, one voxel at a time (count = -1).
#define MAX_NB 192

typedef struct { float x[MAX_NB], y[MAX_NB], z[MAX_NB], w[MAX_NB]; } Neighbours;

// Runs BODY with D = p_i - s and WI = q_i for every neighbour of s in scan
// order: to gather them, and when there were too many to gather.
#define FOR_SCANNED(D, WI, BODY)                                             \
    {                                                                        \
        float rho2_ = P->rho * P->rho;                                       \
        for (int k_ = lo.z; k_ <= hi.z; ++k_)                                \
        for (int j_ = lo.y; j_ <= hi.y; ++j_)                                \
        for (int i_ = lo.x; i_ <= hi.x; ++i_) {                              \
            float WI = w[voxel_index(i_, j_, k_, P)];                        \
            if (!(WI > 0.f)) continue;                                       \
            float3 D = voxel_pos(i_, j_, k_, P) - s;                         \
            if (dot(D, D) >= rho2_) continue;                                \
            BODY                                                             \
        }                                                                    \
    }

inline int gather(__global const float* w, __constant const Params* P,
                  float3 s, int3 lo, int3 hi, Neighbours* nb) {
    int count = 0;
    FOR_SCANNED(d, wi, {
        if (count == MAX_NB) return -1;
        nb->x[count] = d.x; nb->y[count] = d.y; nb->z[count] = d.z; nb->w[count] = wi;
        ++count;
    })
    // zeros up to the next step of LANES (MAX_NB is a multiple of LANES)
    for (int m = count; m < ((count + LANES - 1) / LANES) * LANES; ++m) {
        nb->x[m] = 0.f; nb->y[m] = 0.f; nb->z[m] = 0.f; nb->w[m] = 0.f;
    }
    return count;
}

// Runs the body (the last argument) for the gathered neighbours LANES at a
// time: DX, DY, DZ = p_i - s, WI = q_i (0 past the end) and IN (-1 for
// the lanes that hold a neighbour).
#define FOR_GATHERED(DX, DY, DZ, WI, IN, ...)                                \
    for (int b_ = 0; b_ < count; b_ += LANES) {                              \
        float8 DX = vload8(0, nb->x + b_);                                   \
        float8 DY = vload8(0, nb->y + b_);                                   \
        float8 DZ = vload8(0, nb->z + b_);                                   \
        float8 WI = vload8(0, nb->w + b_);                                   \
        int8 IN = (int8)(0, 1, 2, 3, 4, 5, 6, 7) < (int8)(count - b_);      \
        __VA_ARGS__                                                          \
    }

// E(t) and E'(t) over the fixed neighbourhood of s.
inline float2 energy(__global const float* w, __constant const Params* P,
                     float3 s, float3 n, int3 lo, int3 hi,
                     const Neighbours* nb, int count, float t) {
    float inv_h2 = 1.f / (P->h * P->h);
    float a1 = P->a1, a2 = 1.f - P->a1;
    if (count >= 0) {
        float8 e = 0.f, de = 0.f;
        FOR_GATHERED(dx, dy, dz, wi, in, {
            float8 dd = dx * dx + dy * dy + dz * dz;
            float8 z = dx * n.x + dy * n.y + dz * n.z;
            float8 delta = z - t;
            float8 dist2 = dd - 2.f * t * z + t * t;
            float8 q3 = select((float8)(0.f), a2 * exp_neg(-dist2 * inv_h2), in);
            float8 q = a1 * wi + q3;
            e += delta * delta * q;
            de += 2.f * delta * (q3 * delta * delta * inv_h2 - q);
        })
        return (float2)(lanes_sum(e), lanes_sum(de));
    }
    float e = 0.f, de = 0.f;
    FOR_SCANNED(d, wi, {
        float dd = dot(d, d);
        float z = dot(d, n);
        float delta = z - t;
        float dist2 = dd - 2.f * t * z + t * t;
        float q3 = a2 * exp(-dist2 * inv_h2);
        float q = a1 * wi + q3;
        e += delta * delta * q;
        de += 2.f * delta * (q3 * delta * delta * inv_h2 - q);
    })
    return (float2)(e, de);
}

#define DBRENT_ITMAX 32

// Brent's method with derivatives (Numerical Recipes 10.3) on [lo_t, hi_t],
// started at x0, absolute tolerance tol.
inline float dbrent(__global const float* w, __constant const Params* P,
                    float3 s, float3 n, int3 lo, int3 hi,
                    const Neighbours* nb, int count,
                    float lo_t, float x0, float hi_t, float tol) {
    float a = lo_t, b = hi_t;
    float x = x0, v = x0, wv = x0;
    float2 fx2 = energy(w, P, s, n, lo, hi, nb, count, x);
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
            fu2 = energy(w, P, s, n, lo, hi, nb, count, u);
        } else {
            u = x + copysign(tol1, d);
            fu2 = energy(w, P, s, n, lo, hi, nb, count, u);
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

inline int correct_one(__global const float* w, __constant const Params* P,
                       float3 s, float3 n0, float3* p_out, float3* n_out) {
    int3 lo, hi;
    ball_box(s, P->rho, P, &lo, &hi);
    Neighbours nbs;
    Neighbours* nb = &nbs;
    int count = gather(w, P, s, lo, hi, nb);
    float inv_h2 = 1.f / (P->h * P->h);
    float a1 = P->a1, a2 = 1.f - P->a1;
    float3 n = n0;
    float t = 0.f;
    float3 c = s;
    for (int it = 0; it < P->corr_iters; ++it) {
        float t_new = dbrent(w, P, s, n, lo, hi, nb, count, -P->b, 0.f, P->b, P->eps_t);
        c = s + t_new * n;
        float3 e = t_new * n;
        Sym3 cov = sym3_zero();
        int used = 0;
        if (count >= 0) {
            float8 cxx = 0.f, cxy = 0.f, cxz = 0.f, cyy = 0.f, cyz = 0.f, czz = 0.f;
            FOR_GATHERED(gx, gy, gz, wi, in, {
                float8 dx = gx - e.x, dy = gy - e.y, dz = gz - e.z;
                float8 q = select((float8)(0.f),
                                  a1 * wi + a2 * exp_neg(-(dx * dx + dy * dy + dz * dz) * inv_h2), in);
                float8 qx = q * dx, qy = q * dy, qz = q * dz;
                cxx += qx * dx; cxy += qx * dy; cxz += qx * dz;
                cyy += qy * dy; cyz += qy * dz; czz += qz * dz;
            })
            Sym3 sum = {lanes_sum(cxx), lanes_sum(cxy), lanes_sum(cxz),
                        lanes_sum(cyy), lanes_sum(cyz), lanes_sum(czz)};
            cov = sum;
            used = count;
        } else {
            FOR_SCANNED(ds, wi, {
                float3 d = ds - e;
                float q = a1 * wi + a2 * exp(-dot(d, d) * inv_h2);
                sym3_add_outer(&cov, d, q);
                ++used;
            })
        }
        if (used < P->min_neighbours) return 0;
        float3 n_new;
        if (!inverse_power(cov, n, &n_new)) return 0;
        n = n_new;
        float dt = fabs(t_new - t);
        t = t_new;
        if (dt < P->eps_t) break;
    }
    float coef[4];
    // Decision (ARCHITECTURE.md): the final polynomial uses the volume weights q alone.
    if (!fit_poly(w, P, c, n, 1.f, coef)) return 0;
    float3 p = c + coef[3] * n;
    if (!all(isfinite(p)) || length(p - s) > P->rho) return 0;
    *p_out = p;
    *n_out = n;
    return 1;
}

__kernel void corrector(__global const float* w, __constant const Params* P,
                        __global const float4* pos, __global const float4* nrm,
                        __global float4* out_p, __global float4* out_n, uint count) {
    uint gid = get_global_id(0);
    if (gid >= count) return;
    float3 s = pos[gid].xyz;
    float3 p, n;
    if (correct_one(w, P, s, nrm[gid].xyz, &p, &n)) {
        out_p[gid] = (float4)(p, length(p - s));
        out_n[gid] = (float4)(n, 1.f);
    } else {
        out_p[gid] = (float4)(s, 0.f);
        out_n[gid] = (float4)(0.f);
    }
}
