// Refinement on the field values (docs/ALGORITHM.md section 4b), after the
// paper's stages: per point r, fit
//     V(x) - f ~ c0 + g.(x - r) + (x - r)^T H (x - r) / 2
// (10 coefficients, x scaled by 1/h) by weighted least squares over the
// voxels within rho = 2h of r, weights exp(-|x - r|^2 / h^2), then step to
// the zero along the gradient, r -= c0 g / |g|^2, and refit, P->pred_iters
// times. The normal is -g / |g| (from high to low values). It removes the
// pull of a plane fitted to voxel centres in a shell towards the convex side.
// CPU twin: crates/pss-core/src/cpu/refine.rs.
//
// v      the volume's values (NaN for missing voxels), padded by LANES
// P      dims/spacing as the other stages (dims.w = the slab's first slice),
//        h and rho the refinement's, pred_iters its iterations
// iso    the iso-value f

// REFINE_TERMS: from Rust (pss_cl::source::shared_constants)
// REFINE_PACKED: from Rust (pss_cl::source::shared_constants)

// Index of (p, q), p <= q, in the upper triangle packed by rows.
inline int sym10_at(int p, int q) { return 10 * p - (p * (p - 1)) / 2 + (q - p); }

// Solves A c = b for the symmetric positive definite A (packed upper
// triangle) by Cholesky; 0 when a pivot is not positive (relative to its
// diagonal) or a coefficient is not finite. Each pivot's reciprocal is
// taken once (10 divisions, not 65); the loops have fixed bounds and are
// unrolled, so l stays in registers.
inline int sym10_solve(const float* a, const float* b, float* c) {
    float l[REFINE_TERMS][REFINE_TERMS];
    float inv[REFINE_TERMS];
#pragma unroll
    for (int i = 0; i < REFINE_TERMS; ++i) {
#pragma unroll
        for (int j = 0; j <= i; ++j) {
            float s = a[sym10_at(j, i)];
#pragma unroll
            for (int k = 0; k < j; ++k) s -= l[i][k] * l[j][k];
            if (i == j) {
                if (!(s > 1e-6f * a[sym10_at(i, i)])) return 0;
                l[i][i] = sqrt(s);
                inv[i] = 1.f / l[i][i];
            } else {
                l[i][j] = s * inv[j];
            }
        }
    }
    float y[REFINE_TERMS];
#pragma unroll
    for (int i = 0; i < REFINE_TERMS; ++i) {
        float s = b[i];
#pragma unroll
        for (int k = 0; k < i; ++k) s -= l[i][k] * y[k];
        y[i] = s * inv[i];
    }
#pragma unroll
    for (int i = REFINE_TERMS - 1; i >= 0; --i) {
        float s = y[i];
#pragma unroll
        for (int k = i + 1; k < REFINE_TERMS; ++k) s -= l[k][i] * c[k];
        c[i] = s * inv[i];
    }
    for (int i = 0; i < REFINE_TERMS; ++i)
        if (!isfinite(c[i])) return 0;
    return 1;
}

// Index of the moment x^e y^a z^c (e + a + c <= deg) among those of degree
// <= deg, ordered by e, then a, then c.
inline int mom3_at(int deg, int e, int a, int c) {
    int m = 0;
    for (int e2 = 0; e2 < e; ++e2) m += (deg - e2 + 1) * (deg - e2 + 2) / 2;
    for (int a2 = 0; a2 < a; ++a2) m += deg - e - a2 + 1;
    return m + c;
}

// The quadratic fit of V - f around r: coefficients c (x scaled by 1/h);
// 0 with fewer than P->min_neighbours finite voxels or a singular system.
// Walks the ball's rows LANES voxels at a time (rows it misses skipped).
// Along a row y and z are fixed, so the row keeps per lane only the
// weighted moments of x (x^0..x^4, and f x^0..x^2); at the row's end they
// are summed over the lanes and multiplied into the slice's moments of x
// and y (x^e y^a, e + a <= 4; f x^e y^a, e + a <= 2), and at the slice's end
// into the moments of x, y, z (35 and 10): the normal equations' entries
// are moments (the term pair's exponents added), so each row costs 21
// products instead of 65.
inline int refine_fit(__global const float* v, __constant const Params* P, float iso,
                      float3 r, float* c) {
    int3 lo, hi;
    ball_box(r, P->rho, P, &lo, &hi);
    float rho2 = P->rho * P->rho;
    float inv_h = 1.f / P->h;
    float inv_h2 = inv_h * inv_h;
    const int8 lane = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
    // the exponents of x, y, z in each term 1, x, y, z, x^2, y^2, z^2, xy, xz, yz
    const int ex[REFINE_TERMS] = {0, 1, 0, 0, 2, 0, 0, 1, 1, 0};
    const int ey[REFINE_TERMS] = {0, 0, 1, 0, 0, 2, 0, 1, 0, 1};
    const int ez[REFINE_TERMS] = {0, 0, 0, 1, 0, 0, 2, 0, 1, 1};
    float mw[35], mf[10];
    for (int m = 0; m < 35; ++m) mw[m] = 0.f;
    for (int m = 0; m < 10; ++m) mf[m] = 0.f;
    int8 inside = 0;
    for (int k = lo.z; k <= hi.z; ++k) {
    float dz = (float)k * P->spacing.z - r.z;
    if (dz * dz >= rho2) continue;
    float sw[15], sf[6];
    for (int m = 0; m < 15; ++m) sw[m] = 0.f;
    for (int m = 0; m < 6; ++m) sf[m] = 0.f;
    for (int j = lo.y; j <= hi.y; ++j) {
        float dy = (float)j * P->spacing.y - r.y;
        if (dy * dy + dz * dz >= rho2) continue;
        size_t row = voxel_index(0, j, k, P);
        float8 m0 = 0.f, m1 = 0.f, m2 = 0.f, m3 = 0.f, m4 = 0.f;
        float8 f0 = 0.f, f1 = 0.f, f2 = 0.f;
        for (int i = lo.x; i <= hi.x; i += LANES) {
            float8 vi = vload8(0, v + row + (size_t)i);
            float8 px = convert_float8((int8)(i) + lane) * P->spacing.x;
            float8 dx = px - r.x;
            float8 dd = dx * dx + dy * dy + dz * dz;
            int8 in = isless(dd, (float8)(rho2)) & isfinite(vi) & (lane <= (int8)(hi.x - i));
            float8 wt = select((float8)(0.f), exp_neg(-dd * inv_h2), in);
            float8 f = select((float8)(0.f), vi - iso, in);
            float8 x = dx * inv_h;
            float8 w1 = wt * x, w2 = w1 * x, w3 = w2 * x;
            m0 += wt; m1 += w1; m2 += w2; m3 += w3; m4 += w3 * x;
            f0 += wt * f; f1 += w1 * f; f2 += w2 * f;
            inside += in;
        }
        float mx[5] = {lanes_sum(m0), lanes_sum(m1), lanes_sum(m2), lanes_sum(m3), lanes_sum(m4)};
        float fx[3] = {lanes_sum(f0), lanes_sum(f1), lanes_sum(f2)};
        float y = dy * inv_h;
        float y2 = y * y;
        float y3 = y2 * y;
        float yp[5] = {1.f, y, y2, y3, y3 * y};
        int m = 0;
#pragma unroll
        for (int e = 0; e <= 4; ++e)
#pragma unroll
            for (int a = 0; a <= 4 - e; ++a) { sw[m] += yp[a] * mx[e]; ++m; }
        m = 0;
#pragma unroll
        for (int e = 0; e <= 2; ++e)
#pragma unroll
            for (int a = 0; a <= 2 - e; ++a) { sf[m] += yp[a] * fx[e]; ++m; }
    }
    float z = dz * inv_h;
    float z2 = z * z;
    float z3 = z2 * z;
    float zp[5] = {1.f, z, z2, z3, z3 * z};
    int m = 0, s = 0;
#pragma unroll
    for (int e = 0; e <= 4; ++e)
#pragma unroll
        for (int a = 0; a <= 4 - e; ++a) {
#pragma unroll
            for (int cz = 0; cz <= 4 - e - a; ++cz) { mw[m] += zp[cz] * sw[s]; ++m; }
            ++s;
        }
    m = 0;
    s = 0;
#pragma unroll
    for (int e = 0; e <= 2; ++e)
#pragma unroll
        for (int a = 0; a <= 2 - e; ++a) {
#pragma unroll
            for (int cz = 0; cz <= 2 - e - a; ++cz) { mf[m] += zp[cz] * sf[s]; ++m; }
            ++s;
        }
    }
    if (lanes_count(inside) < P->min_neighbours) return 0;
    // the normal equations: entry (p, q) is the moment of the pair's
    // exponents, entry p of the right-hand side f's moment of term p
    float a[REFINE_PACKED], b[REFINE_TERMS];
    int m = 0;
#pragma unroll
    for (int p = 0; p < REFINE_TERMS; ++p) {
#pragma unroll
        for (int q = p; q < REFINE_TERMS; ++q) {
            a[m] = mw[mom3_at(4, ex[p] + ex[q], ey[p] + ey[q], ez[p] + ez[q])];
            ++m;
        }
        b[p] = mf[mom3_at(2, ex[p], ey[p], ez[p])];
    }
    return sym10_solve(a, b, c);
}

// Refines r (first normal n0 unused: the fit gives the gradient); 0 when a
// fit fails, the gradient vanishes, r leaves the ball of radius rho around
// where it started, or the data do not reach the iso-value near the final
// point: its trilinear value, at the fit's slope, lies more than 2h from
// the iso-value (a plateau near it, where the quadric found a zero the
// values lack).
inline int refine_one(__global const float* v, __constant const Params* P, float iso,
                      float3 r0, float3* p_out, float3* n_out) {
    float inv_h = 1.f / P->h;
    float3 r = r0;
    float3 g = (float3)(0.f);
    for (int it = 0; it < P->pred_iters; ++it) {
        float c[REFINE_TERMS];
        if (!refine_fit(v, P, iso, r, c)) return 0;
        g = (float3)(c[1] * inv_h, c[2] * inv_h, c[3] * inv_h);
        float g2 = g.x * g.x + g.y * g.y + g.z * g.z;
        if (!(g2 > 0.f)) return 0;
        float s = c[0] / g2;
        r = (float3)(r.x - s * g.x, r.y - s * g.y, r.z - s * g.z);
        float3 d = r - r0;
        if (!(d.x * d.x + d.y * d.y + d.z * d.z <= P->rho * P->rho)) return 0;
    }
    float gl = sqrt(g.x * g.x + g.y * g.y + g.z * g.z);
    float fv = trilinear(v, P, r);
    if (isfinite(fv) && !(fabs(fv - iso) <= 2.f * P->h * gl)) return 0;
    *p_out = r;
    *n_out = (float3)(-g.x / gl, -g.y / gl, -g.z / gl);
    return 1;
}

__kernel void refine(__global const float* v, __constant const Params* P,
                     __global const float4* pos, __global const float4* nrm,
                     __global float4* out_p, __global float4* out_n, uint count, float iso) {
    uint gid = get_global_id(0);
    if (gid >= count) return;
    float3 r = pos[gid].xyz;
    float3 p, n;
    (void)nrm;
    if (refine_one(v, P, iso, r, &p, &n)) {
        float3 d = p - r;
        out_p[gid] = (float4)(p, sqrt(d.x * d.x + d.y * d.y + d.z * d.z));
        out_n[gid] = (float4)(n, 1.f);
    } else {
        out_p[gid] = (float4)(r, 0.f);
        out_n[gid] = (float4)(0.f);
    }
}
