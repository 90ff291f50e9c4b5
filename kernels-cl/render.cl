// Ray tracing the PSS of a point cloud (ALGORITHM.md section 6).
// CPU twin: crates/pss-core/src/cpu/render.rs.
//
// point_frame: per sample p_i, the local fit at p_i (normal n_i and
//   polynomial g_i), oriented by the hint. Stored as float4 (n_i, ratio) and
//   float4 (A, B, C, D); ratio is the sample's h over the cloud's (1, or
//   more under --adaptive-h: hint.w), 0 for a sample with no frame.
//   ball_ratio (per sample, from the host): its ball's radius over b, which
//   is its h ratio but on a thin part or a tight bend, where the fit's h
//   shrank and the ball keeps the size its spacing gives
//   (pss::project::bend_ratios).
//
// G is an array of grids (CloudParams.levels.z of them, 0 meaning 1): G[0]
// the cloud's, whose cells the ball grid shares; under --adaptive-h G[L]
// holds the same points in cells 2^L times larger, and a fit with a
// sample's h reads the level L of its ratio (level_of), so a query reads as
// many cells whatever its h.
// render: per pixel, the primary ray of the camera; step 1 walks the ball
//   grid (each sample's ball of radius b registered in every cell it
//   overlaps) in 3D DDA order for the nearest intersection with the g_i
//   inside their balls; steps 2-4 refine it with local fits at the ray
//   point; secondary rays (reflection, shadow) get the same full treatment.

// The grid a fit with h = ratio * G->h reads: level L, the least with
// ratio <= 2^L (level 0 without --adaptive-h).
inline __constant const CloudParams* level_of(__constant const CloudParams* G, float ratio) {
    int top = max((int)G->levels.z, 1) - 1;
    int L = 0;
    while (L < top && ratio > (float)(1 << L)) ++L;
    return G + L;
}

// local_fit with a sample's h and rho (ratio times the cloud's) on the
// grid of its level.
inline int sample_fit(__global const float* soa, __global const uint* start,
                      __constant const CloudParams* G, float ratio, float3 r,
                      float3 n_prev, float3* n_out, float* coef) {
    __constant const CloudParams* GL = level_of(G, ratio);
    return local_fit(soa + GL->levels.x, start + GL->levels.y, GL, G->h * ratio,
                     G->rho * ratio, r, n_prev, n_out, coef);
}

inline int point_frame_one(__global const float* soa, __global const uint* start,
                           __constant const CloudParams* G, float3 p, float4 hint,
                           float3* n_out, float* coef) {
    // the inverse power method orients n like its start, the hint, before
    // the polynomial is fitted in the frame of n
    float3 h3 = hint.xyz;
    float3 n0 = dot(h3, h3) > 0.f ? h3 : (float3)(0.f, 0.f, 1.f);
    return sample_fit(soa, start, G, hint.w > 0.f ? hint.w : 1.f, p, n0, n_out, coef);
}

__kernel void point_frame(__global const float* soa, __global const uint* start,
                          __constant const CloudParams* G, __global const float4* hint,
                          __global float4* frame_n, __global float4* frame_c, uint count) {
    uint gid = get_global_id(0);
    if (gid >= count) return;
    float3 n;
    float coef[4];
    float4 hn = hint[gid];
    if (point_frame_one(soa, start, G, cloud_point(soa, G, gid), hn, &n, coef)) {
        frame_n[gid] = (float4)(n, hn.w > 0.f ? hn.w : 1.f);
        frame_c[gid] = (float4)(coef[0], coef[1], coef[2], coef[3]);
    } else {
        frame_n[gid] = (float4)(0.f);
        frame_c[gid] = (float4)(0.f);
    }
}

// Both roots s of the ray o + s d and g(x, y) = z of the frame (q, n) with
// coefficients c (x, y scaled by 1/h), in order; INFINITY for a missing one.
inline float2 ray_poly_roots(float3 o, float3 d, float3 q, float3 n, float4 c, float inv_h) {
    float3 u, v;
    frame_tangents(n, &u, &v);
    float3 e = o - q;
    float x0 = dot(e, u) * inv_h, y0 = dot(e, v) * inv_h, z0 = dot(e, n);
    float dx = dot(d, u) * inv_h, dy = dot(d, v) * inv_h, dz = dot(d, n);
    float a2 = c.x * dx * dx + c.y * dy * dy + c.z * dx * dy;
    float a1 = 2.f * c.x * x0 * dx + 2.f * c.y * y0 * dy + c.z * (x0 * dy + y0 * dx) - dz;
    float a0 = c.x * x0 * x0 + c.y * y0 * y0 + c.z * x0 * y0 + c.w - z0;
    float s1, s2;
    if (fabs(a2) * 1e6f <= fabs(a1)) {
        if (a1 == 0.f) return (float2)(INFINITY);
        s1 = -a0 / a1;
        s2 = INFINITY;
    } else {
        float disc = a1 * a1 - 4.f * a2 * a0;
        if (disc < 0.f) return (float2)(INFINITY);
        float sq = sqrt(disc);
        float qq = -0.5f * (a1 + (a1 >= 0.f ? sq : -sq));
        s1 = qq / a2;
        s2 = qq != 0.f ? a0 / qq : INFINITY;
    }
    return (float2)(fmin(s1, s2), fmax(s1, s2));
}

// Smallest s > s_min where the ray meets the polynomial; INFINITY when none.
inline float ray_poly(float3 o, float3 d, float3 q, float3 n, float4 c, float inv_h, float s_min) {
    float2 r = ray_poly_roots(o, d, q, n, c, inv_h);
    if (r.x > s_min) return r.x;
    if (r.y > s_min) return r.y;
    return INFINITY;
}

// The smallest root s > s_min whose point lies inside the ball of squared
// radius b2 around q (the nearer root of the quadratic often lies outside
// the ball while the other is the surface); INFINITY when none.
inline float ray_poly_in_ball(float3 o, float3 d, float3 q, float3 n, float4 c, float inv_h,
                              float s_min, float b2) {
    float2 r = ray_poly_roots(o, d, q, n, c, inv_h);
    float3 e = o + r.x * d - q;
    if (r.x > s_min && dot(e, e) < b2) return r.x;
    e = o + r.y * d - q;
    if (r.y > s_min && dot(e, e) < b2) return r.y;
    return INFINITY;
}

// Step 1: the nearest ball-bounded polynomial hit in (s_min, s_max) by 3D DDA.
inline int first_hit(__global const float* soa, __global const uint* balls, __global const uint* ball_start,
                     __global const float4* frame_n, __global const float4* frame_c,
                     __global const float* ball_ratio,
                     __constant const CloudParams* G, __constant const RenderParams* R,
                     float3 o, float3 d, float s_min, float s_max, float* s_out) {
    float3 org = G->origin.xyz;
    float cell = G->origin.w;
    int3 dims = G->dims.xyz;
    float3 top = org + convert_float3(dims) * cell;
    float3 inv = 1.f / d;   // +-INFINITY on axis-parallel rays
    float3 ta = (org - o) * inv, tb = (top - o) * inv;
    float3 tmin3 = fmin(ta, tb), tmax3 = fmax(ta, tb);
    float t0 = fmax(fmax(fmax(tmin3.x, tmin3.y), tmin3.z), s_min);
    float t1 = fmin(fmin(fmin(tmax3.x, tmax3.y), tmax3.z), s_max);
    if (!(t0 <= t1)) return -1;
    float3 p = o + t0 * d;
    int3 c = clamp(convert_int3(floor((p - org) / cell)), (int3)(0), dims - 1);
    int3 step = (int3)(d.x > 0.f ? 1 : -1, d.y > 0.f ? 1 : -1, d.z > 0.f ? 1 : -1);
    float3 next = org + (convert_float3(c) + (float3)(d.x > 0.f ? 1.f : 0.f, d.y > 0.f ? 1.f : 0.f, d.z > 0.f ? 1.f : 0.f)) * cell;
    float3 tmax = (next - o) * inv;
    float3 tdelta = fabs(cell * inv);
    float best = INFINITY;
    int bi = -1;
    for (int guard = 0; guard < 4 * (dims.x + dims.y + dims.z); ++guard) {
        int cid = (c.z * dims.y + c.y) * dims.x + c.x;
        for (uint k = ball_start[cid]; k < ball_start[cid + 1]; ++k) {
            uint i = balls[k];
            float4 fn = frame_n[i];
            if (!(fn.w > 0.f)) continue;
            float3 q = cloud_point(soa, G, i);
            // the sample's ball (radius b times its ball ratio)
            float rb = R->b * ball_ratio[i];
            float b2 = rb * rb;
            // a ray that passes the ball by cannot meet its polynomial inside it
            float3 eq = q - o;
            float3 off = eq - dot(eq, d) * d;  // not |eq|^2 - along^2: that cancels
            if (dot(off, off) > b2 * 1.0001f) continue;
            float s = ray_poly_in_ball(o, d, q, fn.xyz, frame_c[i], 1.f / (G->h * fn.w), s_min, b2);
            if (!(s < best) || s > s_max) continue;
            best = s;
            bi = (int)i;
        }
        float t_exit = fmin(fmin(tmax.x, tmax.y), tmax.z);
        if (best <= t_exit || t_exit > t1) break;
        if (tmax.x <= tmax.y && tmax.x <= tmax.z) { c.x += step.x; tmax.x += tdelta.x; }
        else if (tmax.y <= tmax.z) { c.y += step.y; tmax.y += tdelta.y; }
        else { c.z += step.z; tmax.z += tdelta.z; }
        if (any(c < (int3)(0)) || any(c >= dims)) break;
    }
    *s_out = best;
    return bi;
}

// The full intersection of section 6: step 1, then refinement by local fits.
// Returns the sample index of the hit (or -1), its ray parameter, its normal
// and the iterations used.
inline int trace_ray(__global const float* soa, __global const uint* start,
                     __global const uint* balls, __global const uint* ball_start,
                     __global const float4* frame_n, __global const float4* frame_c,
                     __global const float* ball_ratio,
                     __constant const CloudParams* G, __constant const RenderParams* R,
                     float3 o, float3 d, float s_min, float s_max,
                     float* s_out, float3* n_out, int* iters_out) {
    for (int restart = 0; restart < R->size.w; ++restart) {
        float s;
        int i = first_hit(soa, balls, ball_start, frame_n, frame_c, ball_ratio, G, R, o, d, s_min, s_max, &s);
        if (i < 0) return -1;
        float3 q = cloud_point(soa, G, i);
        float4 fn = frame_n[i];
        float3 n = fn.xyz;
        // the refinement keeps the hit sample's h and its ball
        float ratio = fn.w;
        float inv_h = 1.f / (G->h * ratio);
        float bi = R->b * ball_ratio[i];
        float b2 = bi * bi;
        float eps = R->eps_hit * ratio;
        int left = 0;
        int it = 0;
        for (; it < G->iterations; ++it) {
            float3 r = o + s * d;
            float coef[4];
            float3 m;
            if (!sample_fit(soa, start, G, ratio, r, n, &m, coef)) { left = 1; break; }
            n = m;
            if (fabs(coef[3]) < eps) { ++it; break; }
            float s_new = ray_poly(o, d, r, n, (float4)(coef[0], coef[1], coef[2], coef[3]), inv_h, s_min);
            float3 e = o + s_new * d - q;
            if (!(s_new <= s_max) || dot(e, e) >= b2) { left = 1; break; }
            s = s_new;
        }
        if (left) {
            // the refinement left the sample's ball: look again past this point
            s_min = s;
            continue;
        }
        // normals face the ray's origin
        if (dot(n, d) > 0.f) n = -n;
        *s_out = s;
        *n_out = n;
        *iters_out = it;
        return i;
    }
    return -1;
}

inline uint pack_rgba(float3 c, float a) {
    uint r = (uint)(clamp(c.x, 0.f, 1.f) * 255.f + 0.5f);
    uint g = (uint)(clamp(c.y, 0.f, 1.f) * 255.f + 0.5f);
    uint b = (uint)(clamp(c.z, 0.f, 1.f) * 255.f + 0.5f);
    uint al = (uint)(clamp(a, 0.f, 1.f) * 255.f + 0.5f);
    return r | (g << 8) | (b << 16) | (al << 24);
}

inline float3 albedo(__global const uint* colors, int i) {
    uint c = colors[i];
    return (float3)((float)(c & 255u), (float)((c >> 8) & 255u), (float)((c >> 16) & 255u)) / 255.f;
}

// AMBIENT: from Rust (pss_cl::source::shared_constants)
// HEADLIGHT: from Rust (pss_cl::source::shared_constants)

// Phong with a point light and a dim headlight; n faces the viewer; `lit` 0
// in shadow (the headlight casts none).
inline float3 phong(float3 base, float3 p, float3 n, float3 d, float3 light, float lit) {
    float3 l = normalize(light - p);
    float diff = fmax(dot(n, l), 0.f);
    float3 h = normalize(l - d);
    float spec = diff > 0.f ? pown(fmax(dot(n, h), 0.f), 32) : 0.f;
    // a dim headlight (the eye's own light) keeps every surface the ray
    // sees above black, whatever the point light's position
    float head = fmax(dot(n, -d), 0.f);
    return base * (AMBIENT + HEADLIGHT * head + (1.f - AMBIENT - HEADLIGHT) * diff * lit) + (float3)(0.25f * spec * lit);
}

// Phong with a point light, two-sided; the shadow ray (when asked) is traced
// with the full projection.
inline float3 shade(__global const float* soa, __global const uint* start,
                    __global const uint* balls, __global const uint* ball_start,
                    __global const float4* frame_n, __global const float4* frame_c,
                    __global const float* ball_ratio, __global const uint* colors,
                    __constant const CloudParams* G, __constant const RenderParams* R,
                    float3 p, float3 n, float3 d, int i) {
    float3 to_l = R->light.xyz - p;
    float dist = length(to_l);
    float3 l = to_l / dist;
    float lit = 1.f;
    if ((R->size.z & 2) && dot(n, l) > 0.f) {
        float s; float3 m; int it;
        float off = 0.5f * R->b * ball_ratio[i];
        if (trace_ray(soa, start, balls, ball_start, frame_n, frame_c, ball_ratio, G, R, p + off * n, l, 0.f, dist, &s, &m, &it) >= 0) lit = 0.f;
    }
    return phong(albedo(colors, i), p, n, d, R->light.xyz, lit);
}

// The camera ray of pixel `pix` (i from the left, j from the top).
inline void camera_ray(__constant const RenderParams* R, uint pix, float3* o, float3* d) {
    int W = R->size.x, H = R->size.y;
    int pi = (int)(pix % (uint)W), pj = (int)(pix / (uint)W);
    float x = (2.f * ((float)pi + 0.5f) / (float)W - 1.f) * R->eye.w * R->u.w;
    float y = (1.f - 2.f * ((float)pj + 0.5f) / (float)H) * R->eye.w;
    *o = R->eye.xyz;
    *d = normalize(R->w.xyz + x * R->u.xyz + y * R->v.xyz);
}

__kernel void render(__global const float* soa, __global const uint* start,
                     __global const uint* balls, __global const uint* ball_start,
                     __global const float4* frame_n, __global const float4* frame_c,
                     __global const float* ball_ratio, __global const uint* colors,
                     __constant const CloudParams* G, __constant const RenderParams* R,
                     __global uint* image, __global float4* hit_p, __global float4* hit_n,
                     uint first, uint count) {
    uint gid = get_global_id(0);
    if (gid >= count) return;
    float3 o, d;
    camera_ray(R, first + gid, &o, &d);
    float s; float3 n; int it;
    int i = trace_ray(soa, start, balls, ball_start, frame_n, frame_c, ball_ratio, G, R, o, d, 0.f, INFINITY, &s, &n, &it);
    if (i < 0) {
        image[gid] = 0u;
        hit_p[gid] = (float4)(0.f);
        hit_n[gid] = (float4)(0.f);
        return;
    }
    float3 p = o + s * d;
    float3 col = shade(soa, start, balls, ball_start, frame_n, frame_c, ball_ratio, colors, G, R, p, n, d, i);
    if (R->size.z & 1) {
        float3 rd = d - 2.f * dot(d, n) * n;
        float s2; float3 n2; int it2;
        float off = 0.5f * R->b * ball_ratio[i];
        int i2 = trace_ray(soa, start, balls, ball_start, frame_n, frame_c, ball_ratio, G, R, p + off * n, rd, 0.f, INFINITY, &s2, &n2, &it2);
        if (i2 >= 0) {
            float3 p2 = p + off * n + s2 * rd;
            float3 c2 = shade(soa, start, balls, ball_start, frame_n, frame_c, ball_ratio, colors, G, R, p2, n2, rd, i2);
            col = mix(col, c2, R->reflectivity);
        }
    }
    image[gid] = pack_rgba(col, 1.f);
    hit_p[gid] = (float4)(p, 1.f);
    hit_n[gid] = (float4)(n, (float)it);
}
