// Projection of points onto the PSS of a cloud (ALGORITHM.md section 6,
// steps 2-3, iterated): at r, the covariance of the range query
// |p_j - r| < rho with weights q3 = exp(-|p_j - r|^2 / h^2) gives the normal;
// the WLS polynomial in (r, n) gives the projection r + D n. This is the
// operator MeshLab calls MLS projection. CPU twin: crates/pss-core/src/cpu/project.rs.
//
// soa     the cloud sorted by grid cell, as three padded coordinate arrays
//         (all x, then all y, then all z; each G->dims.w floats)
// start   cells + 1 offsets into the arrays
// pos     points to project; .w = the query's own h (adaptive smoothing
//         length, kernel units; 0: the cloud's G->h)
// hint    orientation hints (input normals, or away from the centroid);
//         .w = the query's own rho (0: G->rho)
// out_p   projected point; .w = distance moved
// out_n   unit normal; .w = 1 when valid, 0 when dropped
//
// Range queries read LANES consecutive points of a cell row per step (one
// work item, float8 arithmetic), so a CPU device runs them on its SIMD
// units without vectorising across work items, which diverge here.

inline float3 cloud_point(__global const float* soa, __constant const CloudParams* G, uint i) {
    uint s = (uint)G->dims.w;
    return (float3)(soa[i], soa[s + i], soa[2u * s + i]);
}

// Distance from c to the slab of cells k along one axis (the border slabs
// reach to infinity: points outside the grid are stored in them).
inline float slab_gap(float c, float o, float cell, int k, int top) {
    float lo = k == 0 ? -INFINITY : o + (float)k * cell;
    float hi = k == top ? INFINITY : o + (float)(k + 1) * cell;
    return fmax(fmax(lo - c, c - hi), 0.f);
}

// Runs the body (the last argument) for LANES consecutive points of the cloud at a time, with
// DX, DY, DZ = p_j - r and DD = |p_j - r|^2 (float8) and IN (int8, -1 for
// the points within RHO of r; DX, DY, DZ are 0 in the other lanes).
#define FOR_RANGE(R, RHO, DX, DY, DZ, DD, IN, ...)                                   \
    {                                                                                \
        float3 o_ = G->origin.xyz;                                                   \
        float cell_ = G->origin.w;                                                   \
        float rq_ = (RHO);                                                           \
        float rho2_ = rq_ * rq_;                                                     \
        uint s_ = (uint)G->dims.w;                                                   \
        int3 top_ = G->dims.xyz - 1;                                                 \
        int3 lo_ = clamp(convert_int3(floor(clamp((R - rq_ - o_) / cell_,            \
                         -1.f, (float)(1 << 30)))), (int3)(0), top_);                \
        int3 hi_ = clamp(convert_int3(floor(clamp((R + rq_ - o_) / cell_,            \
                         -1.f, (float)(1 << 30)))), (int3)(0), top_);                \
        const int8 lane_ = (int8)(0, 1, 2, 3, 4, 5, 6, 7);                           \
        float reach2_ = (rq_ * 1.0001f) * (rq_ * 1.0001f);                           \
        for (int cz_ = lo_.z; cz_ <= hi_.z; ++cz_)                                   \
        for (int cy_ = lo_.y; cy_ <= hi_.y; ++cy_) {                                 \
            /* the part of the cell row within rho of R */                           \
            float gz_ = slab_gap(R.z, o_.z, cell_, cz_, top_.z);                     \
            float gy_ = slab_gap(R.y, o_.y, cell_, cy_, top_.y);                     \
            float rest_ = reach2_ - gz_ * gz_ - gy_ * gy_;                           \
            if (rest_ < 0.f) continue;                                               \
            float wx_ = sqrt(rest_);                                                 \
            int x0_ = clamp((int)floor(clamp((R.x - wx_ - o_.x) / cell_,             \
                            -1.f, (float)(1 << 30))), lo_.x, hi_.x);                 \
            int x1_ = clamp((int)floor(clamp((R.x + wx_ - o_.x) / cell_,             \
                            -1.f, (float)(1 << 30))), lo_.x, hi_.x);                 \
            int row_ = (cz_ * G->dims.y + cy_) * G->dims.x;                          \
            uint b_ = start[row_ + x0_], e_ = start[row_ + x1_ + 1];                 \
            for (uint j_ = b_; j_ < e_; j_ += LANES) {                               \
                float8 DX = vload8(0, soa + j_) - R.x;                               \
                float8 DY = vload8(0, soa + s_ + j_) - R.y;                          \
                float8 DZ = vload8(0, soa + 2u * s_ + j_) - R.z;                     \
                float8 DD = DX * DX + DY * DY + DZ * DZ;                             \
                int8 IN = (DD < (float8)(rho2_)) & (lane_ < (int8)((int)(e_ - j_))); \
                DX = select((float8)(0.f), DX, IN);                                  \
                DY = select((float8)(0.f), DY, IN);                                  \
                DZ = select((float8)(0.f), DZ, IN);                                  \
                __VA_ARGS__                                                          \
            }                                                                        \
        }                                                                            \
    }

// The local PSS fit at r (section 6, steps 2-3): the q3-weighted covariance
// of the range query gives the normal n (started from and oriented like
// n_prev), then the WLS polynomial in the frame (r, n) gives coef = (A, B,
// C, D) in coordinates scaled by 1/h; both passes read the grid within rho.
// Returns 0 when degenerate.
inline int local_fit(__global const float* soa, __global const uint* start,
                     __constant const CloudParams* G, float h, float rho, float3 r,
                     float3 n_prev, float3* n_out, float* coef) {
    float inv_h2 = 1.f / (h * h);
    float inv_h = 1.f / h;
    float8 cxx = 0.f, cxy = 0.f, cxz = 0.f, cyy = 0.f, cyz = 0.f, czz = 0.f;
    int8 in_range = 0;
    FOR_RANGE(r, rho, dx, dy, dz, dd, in, {
        float8 w = select((float8)(0.f), exp_neg(-dd * inv_h2), in);
        float8 wx = w * dx, wy = w * dy, wz = w * dz;
        cxx += wx * dx; cxy += wx * dy; cxz += wx * dz;
        cyy += wy * dy; cyz += wy * dz; czz += wz * dz;
        in_range += in;
    })
    int count = lanes_count(in_range);
    if (count < G->min_neighbours) return 0;
    Sym3 cov = {lanes_sum(cxx), lanes_sum(cxy), lanes_sum(cxz),
                lanes_sum(cyy), lanes_sum(cyz), lanes_sum(czz)};
    float3 n;
    if (!inverse_power(cov, n_prev, &n)) return 0;
    float3 u, v;
    frame_tangents(n, &u, &v);
    Poly4x8 acc;
    for (int i = 0; i < 10; ++i) acc.m[i] = 0.f;
    for (int i = 0; i < 4; ++i) acc.r[i] = 0.f;
    FOR_RANGE(r, rho, dx, dy, dz, dd, in, {
        float8 w = select((float8)(0.f), exp_neg(-dd * inv_h2), in);
        float8 x = (dx * u.x + dy * u.y + dz * u.z) * inv_h;
        float8 y = (dx * v.x + dy * v.y + dz * v.z) * inv_h;
        float8 z = dx * n.x + dy * n.y + dz * n.z;
        poly4x8_add(&acc, x, y, z, w);
    })
    Poly4 sum;
    for (int i = 0; i < 10; ++i) sum.m[i] = lanes_sum(acc.m[i]);
    for (int i = 0; i < 4; ++i) sum.r[i] = lanes_sum(acc.r[i]);
    if (!poly4_solve(sum, coef)) return 0;
    *n_out = n;
    return 1;
}

inline int project_one(__global const float* soa, __global const uint* start,
                       __constant const CloudParams* G, float h, float rho, float3 r0,
                       float3 hint, float3* p_out, float3* n_out) {
    float3 r = r0;
    float3 n = dot(hint, hint) > 0.f ? hint : (float3)(0.f, 0.f, 1.f);
    for (int it = 0; it < G->iterations; ++it) {
        float coef[4];
        if (!local_fit(soa, start, G, h, rho, r, n, &n, coef)) return 0;
        r = r + coef[3] * n;
    }
    if (!all(isfinite(r)) || length(r - r0) > rho) return 0;
    // the orientation follows the hint when there is one
    if (dot(hint, hint) > 0.f && dot(n, hint) < 0.f) n = -n;
    *p_out = r;
    *n_out = n;
    return 1;
}

__kernel void project(__global const float* soa, __global const uint* start,
                      __constant const CloudParams* G,
                      __global const float4* pos, __global const float4* hint,
                      __global float4* out_p, __global float4* out_n, uint count) {
    uint gid = get_global_id(0);
    if (gid >= count) return;
    float4 q = pos[gid], hn = hint[gid];
    float3 r = q.xyz;
    float h = q.w > 0.f ? q.w : G->h, rho = hn.w > 0.f ? hn.w : G->rho;
    float3 p, n;
    if (project_one(soa, start, G, h, rho, r, hn.xyz, &p, &n)) {
        out_p[gid] = (float4)(p, length(p - r));
        out_n[gid] = (float4)(n, 1.f);
    } else {
        out_p[gid] = (float4)(r, 0.f);
        out_n[gid] = (float4)(0.f);
    }
}
