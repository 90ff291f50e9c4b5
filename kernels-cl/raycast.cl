// Ray casting the PSS of a volume (ALGORITHM.md section 5): march each ray
// with step b = 0.75 h; at a sample that passes the candidate test
// (trilinear value within tau of the iso-value), or where the value crosses
// the iso-value between two samples (so thin bands are not stepped over),
// project the point with the predictor; accept it when the projection moves
// it less than eps_hit, else intersect the ray with the local polynomial and,
// inside the ball of radius b, project again, until the ray point stops
// moving (by less than eps_hit). The first hit is the visible one.
// The predictor reads the compacted candidates of the whole volume (Cands);
// the march reads the values f. CPU twin: crates/pss-core/src/cpu/raycast.rs.
//
// With the refinement (Q->pred_iters > 0, `--stage refine`, the default of
// `pss render VOLUME`) the hit is instead where the ray meets the zero set
// of the refinement's quadratic fit to the values (refine.cl, section 4b):
// fit at the ray point, solve the ray's quadratic, refit there, Q->pred_iters
// times; the surface `pss extract` writes by default, and on thick slices a
// ball that spans several slices where the predictor's plane has one or two.
// Where the fit fails and the values cross the iso-value between two
// samples, the hit is the trilinear crossing: a ray that crosses the
// surface is never let through it.

// RAYCAST_REFINE: from Rust (pss_cl::source::shared_constants)
// RAYCAST_CYCLE: from Rust (pss_cl::source::shared_constants)
// Most march steps per ray: the box diagonal over the step, plus 2, and never
// more than this. A far eye makes s + step round to s; the count still ends
// the march. CPU twin: RAYCAST_MAX_STEPS in raycast.rs.
// RAYCAST_MAX_STEPS: from Rust (pss_cl::source::shared_constants)

// The trilinear field's gradient at r (central differences, half a spacing
// each way), value units per kernel unit.
inline float3 value_gradient(__global const float* f, __constant const Params* P, float3 r) {
    float3 sp = P->spacing.xyz;
    return (float3)(
        trilinear(f, P, r + (float3)(0.5f * sp.x, 0.f, 0.f)) - trilinear(f, P, r - (float3)(0.5f * sp.x, 0.f, 0.f)),
        trilinear(f, P, r + (float3)(0.f, 0.5f * sp.y, 0.f)) - trilinear(f, P, r - (float3)(0.f, 0.5f * sp.y, 0.f)),
        trilinear(f, P, r + (float3)(0.f, 0.f, 0.5f * sp.z)) - trilinear(f, P, r - (float3)(0.f, 0.f, 0.5f * sp.z))) / sp;
}

// Unit direction of decreasing value at r; 0 when flat or undefined.
inline float3 down_gradient(__global const float* f, __constant const Params* P, float3 r) {
    float3 g = value_gradient(f, P, r);
    float len = length(g);
    if (!(len > 0.f) || !isfinite(len)) return (float3)(0.f);
    return -g / len;
}

// The ray o + s d (d unit) meets the quadric c (refine_fit's coefficients
// about r = o + sr d, x scaled by 1 / h) at s = sr + tq h: the root of
// A tq^2 + B tq + C nearest 0; 0 when it has no real root.
inline int ray_quadric(const float* c, float3 d, float* tq) {
    float A = c[4] * d.x * d.x + c[5] * d.y * d.y + c[6] * d.z * d.z + c[7] * d.x * d.y
              + c[8] * d.x * d.z + c[9] * d.y * d.z;
    float B = c[1] * d.x + c[2] * d.y + c[3] * d.z;
    float C = c[0];
    float disc = B * B - 4.f * A * C;
    if (!(disc >= 0.f)) return 0;
    float q = -0.5f * (B + copysign(sqrt(disc), B));
    float t1 = q / A, t2 = C / q;
    float t = fabs(t2) <= fabs(t1) ? t2 : t1;
    if (!isfinite(t)) return 0;
    *tq = t;
    return 1;
}

// The refinement's hit near sr: Q->pred_iters rounds of fit at the ray point
// and step to the fit's crossing with the ray, each within Q->rho; the
// normal the fit's gradient at the crossing (from high to low values, turned
// to face the ray). 0 when a fit fails, the ray misses a fit's zero set or
// leaves its ball, the hit lies before t0, or the data do not reach the
// iso-value there (as refine_one: the trilinear value, at the fit's slope,
// more than 2h from it).
inline int refine_hit(__global const float* f, __constant const Params* P,
                      __constant const Params* Q, float iso, float inv_scale, float3 o,
                      float3 d, float t0, float sr, float* s_out, float3* n_out) {
    float3 gu = (float3)(0.f);
    for (int it = 0; it < Q->pred_iters; ++it) {
        float3 r = o + sr * d;
        float c[REFINE_TERMS];
        if (!refine_fit(f, Q, iso, inv_scale, r, c)) return 0;
        float tq;
        if (!ray_quadric(c, d, &tq)) return 0;
        if (!(fabs(tq) * Q->h <= Q->rho)) return 0;
        sr += tq * Q->h;
        float3 u = tq * d;
        gu = (float3)(c[1] + 2.f * c[4] * u.x + c[7] * u.y + c[8] * u.z,
                      c[2] + c[7] * u.x + 2.f * c[5] * u.y + c[9] * u.z,
                      c[3] + c[8] * u.x + c[9] * u.y + 2.f * c[6] * u.z);
    }
    float gl = sqrt(gu.x * gu.x + gu.y * gu.y + gu.z * gu.z) / Q->h;
    if (!(gl > 0.f) || !(sr >= t0)) return 0;
    float fv = trilinear(f, P, o + sr * d);
    if (isfinite(fv) && !(fabs((fv - iso) * inv_scale) <= 2.f * Q->h * gl)) return 0;
    // the values cross the iso-value within h of the hit along the ray (a
    // fit's zero set also curves away from the data: a ray leaving the
    // surface can meet it again where the values never return)
    float va = trilinear(f, P, o + (sr - Q->h) * d), vb = trilinear(f, P, o + (sr + Q->h) * d);
    if (isfinite(va) && isfinite(vb) && (va - iso) * (vb - iso) > 0.f) return 0;
    float3 n = -gu / (gl * Q->h);
    if (dot(n, d) > 0.f) n = -n;
    *s_out = sr;
    *n_out = n;
    return 1;
}

// Where the trilinear values cross iso between s_a (value va) and s_b
// (value vb): 16 bisections; the normal the trilinear field's, facing the
// ray.
inline float3 trilinear_crossing(__global const float* f, __constant const Params* P, float iso,
                                 float3 o, float3 d, float s_a, float va, float s_b,
                                 float* s_out) {
    for (int i = 0; i < 16; ++i) {
        float sm = 0.5f * (s_a + s_b);
        float vm = trilinear(f, P, o + sm * d);
        if (!((vm - iso) * (va - iso) > 0.f)) {
            s_b = sm;
        } else {
            s_a = sm;
            va = vm;
        }
    }
    float s = 0.5f * (s_a + s_b);
    float3 n = down_gradient(f, P, o + s * d);
    if (dot(n, d) > 0.f) n = -n;
    *s_out = s;
    return n;
}

// The trilinear field's slope at r (value_gradient's length).
inline float value_slope(__global const float* f, __constant const Params* P, float3 r) {
    float3 g = value_gradient(f, P, r);
    return sqrt(g.x * g.x + g.y * g.y + g.z * g.z);
}

inline int raycast_one(__global const float* f, const Cands* C,
                       __constant const Params* P, __constant const Params* Q,
                       __constant const RenderParams* R, float iso, float tau,
                       float inv_scale, float3 o, float3 d,
                       float* s_out, float3* n_out, int* iters_out) {
    float3 top = convert_float3(P->dims.xyz - 1) * P->spacing.xyz;
    float3 inv = 1.f / d;
    float3 ta = -o * inv, tb = (top - o) * inv;
    float3 lo3 = fmin(ta, tb), hi3 = fmax(ta, tb);
    float t0 = fmax(fmax(fmax(lo3.x, lo3.y), lo3.z), 0.f);
    float t1 = fmin(fmin(hi3.x, hi3.y), hi3.z);
    if (!(t0 <= t1)) return 0;
    float step = R->b;
    float inv_h = 1.f / P->h;
    float prev = NAN, s_prev = t0;
    int max_steps = (int)fmin(ceil(sqrt(dot(top, top)) / step) + 2.f, (float)RAYCAST_MAX_STEPS);
    int steps = 0;
    for (float s = t0; s <= t1 && steps < max_steps; s += step, ++steps) {
        float v = trilinear(f, P, o + s * d);
        if (isnan(v)) { prev = NAN; continue; }
        int cand = fabs(iso - v) < tau;
        // the refinement fits only where the surface may lie within a step
        // by the values' slope: in a flat background within tau of the
        // iso-value (an iso-value near the data's minimum) every sample
        // passed the band and cost a fit (20-30x slower)
        if (cand && Q->pred_iters > 0) cand = !(fabs(iso - v) > step * value_slope(f, P, o + s * d));
        int cross = !isnan(prev) && (prev - iso) * (v - iso) < 0.f;
        if ((cand || cross) && Q->pred_iters > 0) {
            float sr = cross && !cand ? s_prev + (s - s_prev) * (prev - iso) / (prev - v) : s;
            if (refine_hit(f, P, Q, iso, inv_scale, o, d, t0, sr, s_out, n_out)) {
                *iters_out = Q->pred_iters;
                return 1;
            }
            if (cross) {
                *n_out = trilinear_crossing(f, P, iso, o, d, s_prev, prev, s, s_out);
                *iters_out = 0;
                return 1;
            }
        } else if (cand || cross) {
            float sr = cross && !cand ? s_prev + (s - s_prev) * (prev - iso) / (prev - v) : s;
            float s_back = INFINITY;
            float s_lo = INFINITY, s_hi = -INFINITY;
            float cos_nd = 1.f;
            int it = 0;
            for (; it < RAYCAST_REFINE; ++it) {
                float3 r = o + sr * d;
                float3 n0 = down_gradient(f, P, r);
                if (dot(n0, n0) == 0.f) break;
                float3 q, n;
                float coef[4];
                if (!predict_frame(C, P, r, n0, 0.f, &q, &n, coef)) break;
                float3 g = q + coef[3] * n;
                if (length(g - r) <= R->eps_hit) {
                    if (dot(n, d) > 0.f) n = -n;
                    *s_out = sr;
                    *n_out = n;
                    *iters_out = it + 1;
                    return 1;
                }
                float s_new = ray_poly(o, d, q, n, (float4)(coef[0], coef[1], coef[2], coef[3]), inv_h, sr - step);
                if (!(fabs(s_new - sr) <= step)) break;
                // The predictor is not idempotent (its neighbourhood changes in
                // steps as the point moves): a ray point that stops moving, or
                // that returns to where it was two steps ago (a 2-cycle
                // straddling the surface), is on the surface too.
                int still = fabs(s_new - sr) <= R->eps_hit;
                int cycle = fabs(s_new - s_back) <= R->eps_hit;
                if (still || cycle) {
                    if (dot(n, d) > 0.f) n = -n;
                    *s_out = still ? s_new : 0.5f * (s_new + sr);
                    *n_out = n;
                    *iters_out = it + 1;
                    return 1;
                }
                s_back = sr;
                sr = s_new;
                if (2 * it >= RAYCAST_REFINE) { s_lo = fmin(s_lo, sr); s_hi = fmax(s_hi, sr); }
                cos_nd = fabs(dot(n, d));
            }
            // a longer cycle that stays within RAYCAST_CYCLE h of the surface
            // (measured along its normal): its middle is the hit
            if (it == RAYCAST_REFINE && (s_hi - s_lo) * fmax(cos_nd, 0.2f) <= RAYCAST_CYCLE * P->h) {
                float3 r = o + 0.5f * (s_lo + s_hi) * d;
                float3 q, n;
                float coef[4];
                float3 n0 = down_gradient(f, P, r);
                if (dot(n0, n0) > 0.f && predict_frame(C, P, r, n0, 0.f, &q, &n, coef)) {
                    if (dot(n, d) > 0.f) n = -n;
                    *s_out = 0.5f * (s_lo + s_hi);
                    *n_out = n;
                    *iters_out = it;
                    return 1;
                }
            }
        }
        prev = v;
        s_prev = s;
    }
    return 0;
}

// The shadow ray (`--shadows`): 0 when the march from a step b off the hit
// p (along n, which faces the camera) toward the light hits the surface
// before the light, else 1. A light behind the surface as seen (n . l <= 0)
// lights nothing there anyway.
inline float volume_lit(__global const float* f, const Cands* C, __constant const Params* P,
                        __constant const Params* Q, __constant const RenderParams* R, float iso,
                        float tau, float inv_scale, float3 p, float3 n) {
    float3 to_l = R->light.xyz - p;
    float dist = length(to_l);
    float3 l = to_l / dist;
    if (!(dot(n, l) > 0.f)) return 1.f;
    float off = R->b;
    float s;
    float3 m;
    int it;
    if (raycast_one(f, C, P, Q, R, iso, tau, inv_scale, p + off * n, l, &s, &m, &it)
        && s + off < dist)
        return 0.f;
    return 1.f;
}

__kernel void raycast(__global const float* f,
                      __global const float* soa, __global const uint* cells, int4 grid,
                      __constant const Params* P, __constant const Params* Q,
                      __constant const RenderParams* R, float iso, float tau, float inv_scale,
                      __global uint* image, __global float4* hit_p, __global float4* hit_n,
                      uint first, uint count) {
    uint gid = get_global_id(0);
    if (gid >= count) return;
    float3 o, d;
    camera_ray(R, first + gid, &o, &d);
    float s; float3 n; int it;
    Cands C = {soa, cells, grid};
    if (!raycast_one(f, &C, P, Q, R, iso, tau, inv_scale, o, d, &s, &n, &it)) {
        image[gid] = 0u;
        hit_p[gid] = (float4)(0.f);
        hit_n[gid] = (float4)(0.f);
        return;
    }
    float3 p = o + s * d;
    float lit = 1.f;
    if (R->size.z & 2) lit = volume_lit(f, &C, P, Q, R, iso, tau, inv_scale, p, n);
    float3 col = phong((float3)(0.85f, 0.82f, 0.75f), p, n, d, R->light.xyz, lit);
    image[gid] = pack_rgba(col, 1.f);
    hit_p[gid] = (float4)(p, 1.f);
    hit_n[gid] = (float4)(n, (float)it);
}
