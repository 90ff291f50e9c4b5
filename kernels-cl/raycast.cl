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

// RAYCAST_REFINE: from Rust (pss_cl::source::shared_constants)
// RAYCAST_CYCLE: from Rust (pss_cl::source::shared_constants)
// Most march steps per ray: the box diagonal over the step, plus 2, and never
// more than this. A far eye makes s + step round to s; the count still ends
// the march. CPU twin: RAYCAST_MAX_STEPS in raycast.rs.
// RAYCAST_MAX_STEPS: from Rust (pss_cl::source::shared_constants)

// Unit direction of decreasing value at r (central differences of the
// trilinear field, half a spacing each way); 0 when flat or undefined.
inline float3 down_gradient(__global const float* f, __constant const Params* P, float3 r) {
    float3 sp = P->spacing.xyz;
    float3 g = (float3)(
        trilinear(f, P, r + (float3)(0.5f * sp.x, 0.f, 0.f)) - trilinear(f, P, r - (float3)(0.5f * sp.x, 0.f, 0.f)),
        trilinear(f, P, r + (float3)(0.f, 0.5f * sp.y, 0.f)) - trilinear(f, P, r - (float3)(0.f, 0.5f * sp.y, 0.f)),
        trilinear(f, P, r + (float3)(0.f, 0.f, 0.5f * sp.z)) - trilinear(f, P, r - (float3)(0.f, 0.f, 0.5f * sp.z))) / sp;
    float len = length(g);
    if (!(len > 0.f) || !isfinite(len)) return (float3)(0.f);
    return -g / len;
}

inline int raycast_one(__global const float* f, const Cands* C,
                       __constant const Params* P, __constant const RenderParams* R,
                       float iso, float tau, float3 o, float3 d,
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
        int cross = !isnan(prev) && (prev - iso) * (v - iso) < 0.f;
        if (cand || cross) {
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

__kernel void raycast(__global const float* f,
                      __global const float* soa, __global const uint* cells, int4 grid,
                      __constant const Params* P, __constant const RenderParams* R,
                      float iso, float tau,
                      __global uint* image, __global float4* hit_p, __global float4* hit_n,
                      uint first, uint count) {
    uint gid = get_global_id(0);
    if (gid >= count) return;
    float3 o, d;
    camera_ray(R, first + gid, &o, &d);
    float s; float3 n; int it;
    Cands C = {soa, cells, grid};
    if (!raycast_one(f, &C, P, R, iso, tau, o, d, &s, &n, &it)) {
        image[gid] = 0u;
        hit_p[gid] = (float4)(0.f);
        hit_n[gid] = (float4)(0.f);
        return;
    }
    float3 p = o + s * d;
    float3 col = phong((float3)(0.85f, 0.82f, 0.75f), p, n, d, R->light.xyz, 1.f);
    image[gid] = pack_rgba(col, 1.f);
    hit_p[gid] = (float4)(p, 1.f);
    hit_n[gid] = (float4)(n, (float)it);
}
