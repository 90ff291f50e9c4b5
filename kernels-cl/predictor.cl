// Predictor (ALGORITHM.md section 3): WLS plane + covariance normal, then a
// local polynomial, per candidate voxel. CPU twin: crates/pss-core/src/cpu/predictor.rs.
//
// soa, cells, grid  the compacted candidates (Cands in pss_math.h): the
//        voxels with a weight (q1 or q2), the only neighbours
// pos    candidate positions r (voxel units relative to the volume origin:
//        the host divides world lengths by the voxel unit, see types.h)
// nrm    initial unit normals (from the gradient); .w = t0, the first-order
//        distance along them to the surface (0 where unknown)
// out_p  projected point P(r); .w = distance moved |P(r) - r|
// out_n  unit normal at P(r); .w = 1 when valid, 0 when dropped

// Fits g in the frame (s + e, n) over the neighbours of the gathered
// neighbourhood of s (nb, count, fits as gather_hood gives them: offsets
// p - s) that lie within rho of s + e, with the voxels' weights q_i; writes
// coef = (A, B, C, D), x and y scaled by 1/h. Shared by the predictor, the
// corrector and the volume ray caster. One walk per point: the frame's
// origin has moved from s by e (the plane's or the corrector's offset, a
// fraction of a voxel where s lies on the surface), and the fit keeps the
// part of the ball around s + e that the ball around s holds.
inline int fit_poly(const Cands* C, __constant const Params* P, float3 s, float3 e, float3 n,
                    Neighbours* nb, int count, int fits, float* coef) {
    float3 u, v;
    frame_tangents(n, &u, &v);
    float inv_h = 1.f / P->h;
    Poly4x8 acc;
    for (int m = 0; m < 10; ++m) acc.m[m] = 0.f;
    for (int m = 0; m < 4; ++m) acc.r[m] = 0.f;
    float rho2 = P->rho * P->rho;
    FOR_NEIGHBOURS(gx, gy, gz, wi, in, {
        float8 dx = gx - e.x, dy = gy - e.y, dz = gz - e.z;
        float8 qw = select((float8)(0.f), wi, in & isless(dx * dx + dy * dy + dz * dz, (float8)(rho2)));
        float8 x = (dx * u.x + dy * u.y + dz * u.z) * inv_h;
        float8 y = (dx * v.x + dy * v.y + dz * v.z) * inv_h;
        float8 z = dx * n.x + dy * n.y + dz * n.z;
        poly4x8_add(&acc, x, y, z, qw);
    })
    if (count < P->min_neighbours) return 0;
    Poly4 sum;
    for (int m = 0; m < 10; ++m) sum.m[m] = lanes_sum(acc.m[m]);
    for (int m = 0; m < 4; ++m) sum.r[m] = lanes_sum(acc.r[m]);
    return poly4_solve(sum, coef);
}

// The predictor's frame for r: plane point q, normal n and the polynomial
// coefficients in the frame (q, n). The neighbourhood is the ball of radius
// rho around s = r + t0 n0, t0 the first-order distance to the surface
// along n0 (the distance band's (V - f) / |grad V|; 0 where unknown), so that
// it is centred on the surface as the ball around the plane point is. It is
// gathered once: the weighted moments about s are the same for every
// iteration, which moves the plane's offset t (from s) and normal n only.
inline int predict_frame(const Cands* C, __constant const Params* P,
                         float3 r, float3 n0, float t0, float3* q_out, float3* n_out, float* coef) {
    Neighbours nbs;
    Neighbours* nb = &nbs;
    float3 s = r + t0 * n0;
    int fits;
    int count = gather_hood(C, P, s, nb, &fits);
    if (count < P->min_neighbours) return 0;
    float8 sw8 = 0.f, s1x = 0.f, s1y = 0.f, s1z = 0.f;
    float8 cxx = 0.f, cxy = 0.f, cxz = 0.f, cyy = 0.f, cyz = 0.f, czz = 0.f;
    FOR_NEIGHBOURS(dx, dy, dz, wi, in, {
        float8 wm = select((float8)(0.f), wi, in);
        float8 wx = wm * dx, wy = wm * dy, wz = wm * dz;
        sw8 += wm; s1x += wx; s1y += wy; s1z += wz;
        cxx += wx * dx; cxy += wx * dy; cxz += wx * dz;
        cyy += wy * dy; cyz += wy * dz; czz += wz * dz;
    })
    float sw = lanes_sum(sw8);
    float3 s1 = (float3)(lanes_sum(s1x), lanes_sum(s1y), lanes_sum(s1z));
    Sym3 s2 = {lanes_sum(cxx), lanes_sum(cxy), lanes_sum(cxz),
               lanes_sum(cyy), lanes_sum(cyz), lanes_sum(czz)};
    if (!(sw > 0.f)) return 0;
    float3 n = n0;
    float t = 0.f;
    for (int it = 0; it < P->pred_iters; ++it) {
        float t_new = dot(n, s1) / sw;
        // the plane must stay inside the neighbourhood (this also bounds the
        // halo that bricks need: every neighbour lies within 2 rho of s)
        if (!(fabs(t_new) <= P->rho)) return 0;
        // covariance about q_new = s + t_new n from the raw moments about s
        float3 e = t_new * n;
        Sym3 c;
        c.xx = s2.xx - 2.f * s1.x * e.x + sw * e.x * e.x;
        c.yy = s2.yy - 2.f * s1.y * e.y + sw * e.y * e.y;
        c.zz = s2.zz - 2.f * s1.z * e.z + sw * e.z * e.z;
        c.xy = s2.xy - s1.x * e.y - e.x * s1.y + sw * e.x * e.y;
        c.xz = s2.xz - s1.x * e.z - e.x * s1.z + sw * e.x * e.z;
        c.yz = s2.yz - s1.y * e.z - e.y * s1.z + sw * e.y * e.z;
        float3 n_new;
        if (!inverse_power(c, n, &n_new)) return 0;
        float dt = fabs(t_new - t);
        t = t_new;
        n = n_new;
        if (dt < P->eps_t) break;
    }
    float3 e = t * n;
    if (!fit_poly(C, P, s, e, n, nb, count, fits, coef)) return 0;
    *q_out = s + e;
    *n_out = n;
    return 1;
}

inline int predict_one(const Cands* C, __constant const Params* P,
                       float3 r, float3 n0, float t0, float3* p_out, float3* n_out) {
    float3 q, n;
    float coef[4];
    if (!predict_frame(C, P, r, n0, t0, &q, &n, coef)) return 0;
    float3 p = q + coef[3] * n;
    if (!all(isfinite(p)) || length(p - r) > P->rho) return 0;
    *p_out = p;
    *n_out = n;
    return 1;
}

__kernel void predictor(__global const float* soa, __global const uint* cells, int4 grid,
                        __constant const Params* P,
                        __global const float4* pos, __global const float4* nrm,
                        __global float4* out_p, __global float4* out_n, uint count) {
    uint gid = get_global_id(0);
    if (gid >= count) return;
    Cands C = {soa, cells, grid};
    float3 r = pos[gid].xyz;
    float3 p, n;
    float4 n0 = nrm[gid];
    if (predict_one(&C, P, r, n0.xyz, n0.w, &p, &n)) {
        out_p[gid] = (float4)(p, length(p - r));
        out_n[gid] = (float4)(n, 1.f);
    } else {
        out_p[gid] = (float4)(r, 0.f);
        out_n[gid] = (float4)(0.f);
    }
}
