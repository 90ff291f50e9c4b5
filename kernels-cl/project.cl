// Projection of points onto the PSS of a cloud (ALGORITHM.md section 6,
// steps 2-3, iterated): at r, the covariance of the range query
// |p_j - r| < rho with weights q3 = exp(-|p_j - r|^2 / h^2) gives the normal;
// the WLS polynomial in (r, n) gives the projection r + D n. This is the
// operator MeshLab calls MLS projection. CPU twin: crates/pss-core/src/cpu/project.rs.
//
// pts     the cloud sorted by grid cell (.w unused)
// start   cells + 1 offsets into pts
// pos     points to project
// hint    orientation hints (input normals, or away from the centroid)
// out_p   projected point; .w = distance moved
// out_n   unit normal; .w = 1 when valid, 0 when dropped

// Runs BODY with D = p_j - r and DD = |D|^2 for every cloud point within rho of r.
#define FOR_RANGE(R, D, DD, BODY)                                                    \
    {                                                                                \
        float3 o_ = G->origin.xyz;                                                   \
        float cell_ = G->origin.w;                                                   \
        float rho2_ = G->rho * G->rho;                                               \
        int3 top_ = G->dims.xyz - 1;                                                 \
        int3 lo_ = clamp(convert_int3(floor(clamp((R - G->rho - o_) / cell_,         \
                         -1.f, (float)(1 << 30)))), (int3)(0), top_);                \
        int3 hi_ = clamp(convert_int3(floor(clamp((R + G->rho - o_) / cell_,         \
                         -1.f, (float)(1 << 30)))), (int3)(0), top_);                \
        for (int cz_ = lo_.z; cz_ <= hi_.z; ++cz_)                                   \
        for (int cy_ = lo_.y; cy_ <= hi_.y; ++cy_) {                                 \
            int row_ = (cz_ * G->dims.y + cy_) * G->dims.x;                          \
            uint b_ = start[row_ + lo_.x], e_ = start[row_ + hi_.x + 1];             \
            for (uint j_ = b_; j_ < e_; ++j_) {                                      \
                float3 D = pts[j_].xyz - R;                                          \
                float DD = dot(D, D);                                                \
                if (DD >= rho2_) continue;                                           \
                BODY                                                                 \
            }                                                                        \
        }                                                                            \
    }

// Neighbours a local fit keeps between its two passes.
#define FIT_NB 256

// The local PSS fit at r (section 6, steps 2-3): the q3-weighted covariance
// of the range query gives the normal n (started from and oriented like
// n_prev), then the WLS polynomial in the frame (r, n) gives coef = (A, B,
// C, D) in coordinates scaled by 1/h. Returns 0 when degenerate.
inline int local_fit(__global const float4* pts, __global const uint* start,
                     __constant const CloudParams* G, float3 r, float3 n_prev,
                     float3* n_out, float* coef) {
    float inv_h2 = 1.f / (G->h * G->h);
    float inv_h = 1.f / G->h;
    // the first pass keeps (p - r, weight) of up to FIT_NB neighbours in
    // private memory, so the second pass reads neither the grid nor exp again
    float4 nb[FIT_NB];
    Sym3 cov = sym3_zero();
    int count = 0;
    FOR_RANGE(r, d, dd, {
        float wq = exp(-dd * inv_h2);
        sym3_add_outer(&cov, d, wq);
        if (count < FIT_NB) nb[count] = (float4)(d, wq);
        ++count;
    })
    if (count < G->min_neighbours) return 0;
    float3 n;
    if (!inverse_power(cov, n_prev, &n)) return 0;
    float3 u, v;
    frame_tangents(n, &u, &v);
    Poly4 acc = poly4_zero();
    if (count <= FIT_NB) {
        for (int m = 0; m < count; ++m) {
            float3 d = nb[m].xyz;
            poly4_add(&acc, dot(d, u) * inv_h, dot(d, v) * inv_h, dot(d, n), nb[m].w);
        }
    } else {
        FOR_RANGE(r, d, dd, {
            poly4_add(&acc, dot(d, u) * inv_h, dot(d, v) * inv_h, dot(d, n), exp(-dd * inv_h2));
        })
    }
    if (!poly4_solve(acc, coef)) return 0;
    *n_out = n;
    return 1;
}

inline int project_one(__global const float4* pts, __global const uint* start,
                       __constant const CloudParams* G, float3 r0, float3 hint,
                       float3* p_out, float3* n_out) {
    float3 r = r0;
    float3 n = dot(hint, hint) > 0.f ? hint : (float3)(0.f, 0.f, 1.f);
    for (int it = 0; it < G->iterations; ++it) {
        float coef[4];
        if (!local_fit(pts, start, G, r, n, &n, coef)) return 0;
        r = r + coef[3] * n;
    }
    if (!all(isfinite(r)) || length(r - r0) > G->rho) return 0;
    // the orientation follows the hint when there is one
    if (dot(hint, hint) > 0.f && dot(n, hint) < 0.f) n = -n;
    *p_out = r;
    *n_out = n;
    return 1;
}

__kernel void project(__global const float4* pts, __global const uint* start,
                      __constant const CloudParams* G,
                      __global const float4* pos, __global const float4* hint,
                      __global float4* out_p, __global float4* out_n, uint count) {
    uint gid = get_global_id(0);
    if (gid >= count) return;
    float3 r = pos[gid].xyz;
    float3 p, n;
    if (project_one(pts, start, G, r, hint[gid].xyz, &p, &n)) {
        out_p[gid] = (float4)(p, length(p - r));
        out_n[gid] = (float4)(n, 1.f);
    } else {
        out_p[gid] = (float4)(r, 0.f);
        out_n[gid] = (float4)(0.f);
    }
}
