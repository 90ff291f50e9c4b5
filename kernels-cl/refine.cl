// Refinement on the field values (docs/ALGORITHM.md section 4b), after the
// paper's stages: per point r, fit
//     V(x) - f ~ c0 + g.(x - r) + (x - r)^T H (x - r) / 2 + e x_n^2 |x_t|^2 + cubic
// (21 coefficients, x scaled by 1/h; refine_fit3) by weighted least squares
// over the voxels within rho = 2h of r, weights exp(-|x - r|^2 / h^2), then
// step to the zero along the quadric's own gradient, r -= c0 g / |g|^2, and
// refit, P->pred_iters times. The normal is -g / |g| (from high to low
// values). It removes the pull of a plane fitted to voxel centres in a shell
// towards the convex side. refine_fit (the quadric alone) serves the volume
// ray cast (raycast.cl).
// CPU twin: crates/pss-core/src/cpu/refine.rs.
//
// v      the volume's values (NaN for missing voxels), padded by LANES
// P      dims/spacing as the other stages (dims.w = the slab's first slice),
//        h and rho the refinement's, pred_iters its iterations
// iso    the iso-value f
// inv_scale  the values' scale in the fits (a power of two near 1 over
//        the data's largest distance from f)
// edge_ht, edge_wmax  the step fit's widest window and edge (ht 0: off)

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

// p = 1, x, x^2, .. (n powers, each the last times x).
inline void powers(float x, float* p, int n) {
    p[0] = 1.f;
#pragma unroll
    for (int a = 1; a < n; ++a) p[a] = p[a - 1] * x;
}

// A row's moments of x (row[e], x^e) into the slice's moments of x and y
// (x^e y^a, e + a <= deg, by e then a) by the row's powers of y.
inline void fold_y(float* slice, const float* row, const float* yp, int deg) {
    int m = 0;
#pragma unroll
    for (int e = 0; e <= deg; ++e)
#pragma unroll
        for (int a = 0; a <= deg - e; ++a) { slice[m] += yp[a] * row[e]; ++m; }
}

// A slice's moments of x and y into the ball's moments of x, y, z (ordered
// as mom3_at) by the slice's powers of z.
inline void fold_z(float* ball, const float* slice, const float* zp, int deg) {
    int m = 0, s = 0;
#pragma unroll
    for (int e = 0; e <= deg; ++e)
#pragma unroll
        for (int a = 0; a <= deg - e; ++a) {
#pragma unroll
            for (int cz = 0; cz <= deg - e - a; ++cz) { ball[m] += zp[cz] * slice[s]; ++m; }
            ++s;
        }
}

// The quadratic fit of V - f around r: coefficients c (x scaled by 1/h, the
// values less iso times inv_scale, a power of two near 1 over the data's
// range, so neither 1e30 nor 1e-30 leaves float32's range in the normal
// equations);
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
                      float inv_scale, float3 r, float* c) {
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
            float8 f = select((float8)(0.f), (vi - iso) * inv_scale, in);
            float8 x = dx * inv_h;
            float8 w1 = wt * x, w2 = w1 * x, w3 = w2 * x;
            m0 += wt; m1 += w1; m2 += w2; m3 += w3; m4 += w3 * x;
            f0 += wt * f; f1 += w1 * f; f2 += w2 * f;
            inside += in;
        }
        float mx[5] = {lanes_sum(m0), lanes_sum(m1), lanes_sum(m2), lanes_sum(m3), lanes_sum(m4)};
        float fx[3] = {lanes_sum(f0), lanes_sum(f1), lanes_sum(f2)};
        float yp[5];
        powers(dy * inv_h, yp, 5);
        fold_y(sw, mx, yp, 4);
        fold_y(sf, fx, yp, 2);
    }
    float zp[5];
    powers(dz * inv_h, zp, 5);
    fold_z(mw, sw, zp, 4);
    fold_z(mf, sf, zp, 2);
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

// EDGE_TERMS, EDGE_PACKED, EDGE_PASSES, EDGE_NORMAL, EDGE_QMAX, EDGE_YMAX,
// EDGE_MIN, EDGE_MAX, EDGE_SHARP, EDGE_WMIN, EDGE_BEND, EDGE_HT_MIN, EDGE_MOVE, EDGE_RECENTRE: from
// Rust (pss_cl::source::shared_constants)

// Index of (p, q), p <= q, in the upper triangle of an n x n matrix packed
// by rows.
inline int sym_at(int n, int p, int q) { return n * p - (p * (p - 1)) / 2 + (q - p); }

// sym10_solve for the edge fit's 9 unknowns.
inline int sym9_solve(const float* a, const float* b, float* c) {
    float l[EDGE_TERMS][EDGE_TERMS];
    float inv[EDGE_TERMS];
    for (int i = 0; i < EDGE_TERMS; ++i) {
        for (int j = 0; j <= i; ++j) {
            float s = a[sym_at(EDGE_TERMS, j, i)];
            for (int k = 0; k < j; ++k) s -= l[i][k] * l[j][k];
            if (i == j) {
                if (!(s > 1e-6f * a[sym_at(EDGE_TERMS, i, i)])) return 0;
                l[i][i] = sqrt(s);
                inv[i] = 1.f / l[i][i];
            } else {
                l[i][j] = s * inv[j];
            }
        }
    }
    float y[EDGE_TERMS];
    for (int i = 0; i < EDGE_TERMS; ++i) {
        float s = b[i];
        for (int k = 0; k < i; ++k) s -= l[i][k] * y[k];
        y[i] = s * inv[i];
    }
    for (int i = EDGE_TERMS - 1; i >= 0; --i) {
        float s = y[i];
        for (int k = i + 1; k < EDGE_TERMS; ++k) s -= l[k][i] * c[k];
        c[i] = s * inv[i];
    }
    for (int i = 0; i < EDGE_TERMS; ++i)
        if (!isfinite(c[i])) return 0;
    return 1;
}

// tanh(z) from exp_neg (the CPU twin computes it alike).
inline float tanh_fast(float z) {
    float e = exp_neg1(-2.f * fabs(z));
    float t = (1.f - e) / (1.f + e);
    return z < 0.f ? -t : t;
}

// tanh_fast for LANES values (the same operations).
inline float8 tanh_fast8(float8 z) {
    float8 e = exp_neg(-2.f * fabs(z));
    float8 t = (1.f - e) / (1.f + e);
    return select(t, -t, z < 0.f);
}

// The edge fit's window: per voxel (at most EDGE_MAX, in scan order) its
// distance s along the normal, tangential coordinates uu, vv over ht,
// weight and value; count of them, then zero weights up to the next
// multiple of LANES.
typedef struct {
    float s[EDGE_MAX], uu[EDGE_MAX], vv[EDGE_MAX], w[EDGE_MAX], val[EDGE_MAX];
    int count;
} EdgeWindow;

// The weighted squared residual of the profile x over the window, its
// normal matrix J^T W J (packed) and gradient J^T W e, the values scaled
// by inv_sc about iso.
// LANES voxels at a time: voxel i adds to lane i % LANES of each of the 45
// entries (in voxel order), and lanes_sum adds the lanes at the end, as the
// twin does; a few dozen vector operations per LANES voxels, where one
// voxel at a time took about 70 cycles each.
inline float edge_pass(const EdgeWindow* W, float iso, float inv_sc, const float* x, float* a,
                       float* g) {
    float8 am[EDGE_PACKED];
    float8 gm[EDGE_TERMS];
    float8 cm = (float8)(0.f);
#pragma unroll
    for (int m = 0; m < EDGE_PACKED; ++m) am[m] = (float8)(0.f);
#pragma unroll
    for (int p = 0; p < EDGE_TERMS; ++p) gm[p] = (float8)(0.f);
    for (int i = 0; i < W->count; i += LANES) {
        float8 s = vload8(0, W->s + i), uu = vload8(0, W->uu + i), vv = vload8(0, W->vv + i);
        float8 w = vload8(0, W->w + i), val = vload8(0, W->val + i);
        float8 height = x[3] + x[4] * uu + x[5] * vv + 0.5f * x[6] * uu * uu + x[7] * uu * vv
                        + 0.5f * x[8] * vv * vv;
        float8 sd = s - height;
        float8 t = tanh_fast8(sd * x[2]);
        float8 e = x[0] + x[1] * t - (val - iso) * inv_sc;
        float8 bs = x[1] * (1.f - t * t);
        float8 c = -bs * x[2];
        float8 j[EDGE_TERMS] = {(float8)(1.f), t, bs * sd, c, c * uu, c * vv,
                                0.5f * c * uu * uu, c * uu * vv, 0.5f * c * vv * vv};
        int m = 0;
#pragma unroll
        for (int p = 0; p < EDGE_TERMS; ++p) {
            float8 wj = w * j[p];
#pragma unroll
            for (int q = p; q < EDGE_TERMS; ++q) {
                am[m] += wj * j[q];
                ++m;
            }
            gm[p] += wj * e;
        }
        cm += w * e * e;
    }
#pragma unroll
    for (int m = 0; m < EDGE_PACKED; ++m) a[m] = lanes_sum(am[m]);
#pragma unroll
    for (int p = 0; p < EDGE_TERMS; ++p) g[p] = lanes_sum(gm[p]);
    return lanes_sum(cm);
}

// The mean values, in m, of the four slabs across the edge fit's window
// around c (frame n, t1, t2, 1 / ht: the voxels within EDGE_NORMAL along n
// and 2 ht across): s below -EDGE_NORMAL / 2, below 0, below
// EDGE_NORMAL / 2, and above; the outer two the step's levels, the inner
// two its width, the noise averaged out. LANES voxels of a row at a time,
// nothing stored: most points are refused on these means (a wide edge), so
// only a fitted window is gathered (edge_gather, the same voxels). 0 with
// fewer than EDGE_MIN voxels or more than EDGE_MAX, an empty slab or no step
// down along n.
inline int edge_slabs(__global const float* v, __constant const Params* P, float3 c, float3 n,
                      float3 t1, float3 t2, float inv_ht, float ht, float* m) {
    int3 lo, hi;
    ball_box(c, fmax(EDGE_NORMAL, sqrt(EDGE_QMAX) * ht), P, &lo, &hi);
    const int8 lane = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
    float mid = 0.5f * EDGE_NORMAL;
    float8 sum[4];
    int8 cnt[4];
#pragma unroll
    for (int b = 0; b < 4; ++b) {
        sum[b] = (float8)(0.f);
        cnt[b] = (int8)(0);
    }
    for (int k = lo.z; k <= hi.z; ++k) {
        float dz = (float)k * P->spacing.z - c.z;
        for (int j = lo.y; j <= hi.y; ++j) {
            float dy = (float)j * P->spacing.y - c.y;
            size_t row = voxel_index(0, j, k, P);
            for (int i = lo.x; i <= hi.x; i += LANES) {
                float8 val = vload8(0, v + row + (size_t)i);
                float8 dx = convert_float8((int8)(i) + lane) * P->spacing.x - c.x;
                float8 s = dx * n.x + dy * n.y + dz * n.z;
                float8 uu = (dx * t1.x + dy * t1.y + dz * t1.z) * inv_ht;
                float8 vv = (dx * t2.x + dy * t2.y + dz * t2.z) * inv_ht;
                float8 q = uu * uu + vv * vv;
                int8 in = islessequal(fabs(s), (float8)(EDGE_NORMAL))
                          & islessequal(q, (float8)(EDGE_QMAX)) & isfinite(val)
                          & (lane <= (int8)(hi.x - i));
                int8 b0 = s < -mid, b1 = s < 0.f, b2 = s < mid;
                int8 slab[4] = {in & b0, in & b1 & ~b0, in & b2 & ~b1, in & ~b2};
#pragma unroll
                for (int b = 0; b < 4; ++b) {
                    sum[b] += select((float8)(0.f), val, slab[b]);
                    cnt[b] -= slab[b];
                }
            }
        }
    }
    int tot[4];
#pragma unroll
    for (int b = 0; b < 4; ++b) {
        tot[b] = cnt[b].s0 + cnt[b].s1 + cnt[b].s2 + cnt[b].s3 + cnt[b].s4 + cnt[b].s5 + cnt[b].s6
                 + cnt[b].s7;
    }
    int count = tot[0] + tot[1] + tot[2] + tot[3];
    if (count < EDGE_MIN || count > EDGE_MAX || tot[0] == 0 || tot[1] == 0 || tot[2] == 0
        || tot[3] == 0)
        return 0;
    for (int b = 0; b < 4; ++b) m[b] = lanes_sum(sum[b]) / (float)tot[b];
    return m[0] - m[3] > 0.f;
}

// The edge fit's window around c (frame n, t1, t2, 1 / ht) into W: the
// voxels edge_slabs counts (at most EDGE_MAX), in scan order, with their
// weights, then voxels of no weight up to the next multiple of LANES.
inline void edge_gather(__global const float* v, __constant const Params* P, float iso,
                        float3 c, float3 n, float3 t1, float3 t2, float inv_ht, float ht,
                        EdgeWindow* W) {
    int3 lo, hi;
    ball_box(c, fmax(EDGE_NORMAL, sqrt(EDGE_QMAX) * ht), P, &lo, &hi);
    W->count = 0;
    for (int k = lo.z; k <= hi.z && W->count < EDGE_MAX; ++k) {
        float dz = (float)k * P->spacing.z - c.z;
        for (int j = lo.y; j <= hi.y && W->count < EDGE_MAX; ++j) {
            float dy = (float)j * P->spacing.y - c.y;
            size_t row = voxel_index(0, j, k, P);
            for (int i = lo.x; i <= hi.x && W->count < EDGE_MAX; ++i) {
                float dx = (float)i * P->spacing.x - c.x;
                float s = dx * n.x + dy * n.y + dz * n.z;
                if (!(fabs(s) <= EDGE_NORMAL)) continue;
                float uu = (dx * t1.x + dy * t1.y + dz * t1.z) * inv_ht;
                float vv = (dx * t2.x + dy * t2.y + dz * t2.z) * inv_ht;
                float q = uu * uu + vv * vv;
                float val = v[row + (size_t)i];
                if (!(q <= EDGE_QMAX) || !isfinite(val)) continue;
                int at = W->count;
                W->s[at] = s;
                W->uu[at] = uu;
                W->vv[at] = vv;
                W->w[at] = q;  // the weight below
                W->val[at] = val;
                W->count = at + 1;
            }
        }
    }
    // up to the next multiple of LANES (EDGE_MAX is one), voxels of no
    // weight (exp_neg of -1e30 is 0)
    int end = (W->count + LANES - 1) / LANES * LANES;
    for (int at = W->count; at < end; ++at) {
        W->s[at] = 0.f;
        W->uu[at] = 0.f;
        W->vv[at] = 0.f;
        W->w[at] = 1e30f;
        W->val[at] = iso;
    }
    for (int i = 0; i < end; i += LANES) vstore8(exp_neg(-vload8(0, W->w + i)), 0, W->w + i);
}

// The larger absolute eigenvalue of the symmetric 2x2 [a11 a12; a12 a22].
inline float sym2_max_abs(float a11, float a12, float a22) {
    float mean = 0.5f * (a11 + a22), diff = 0.5f * (a11 - a22);
    return fabs(mean) + sqrt(diff * diff + a12 * a12);
}

// The largest absolute principal curvature of bend in the plane of t1, t2.
inline float sharpest_bend(Sym3 b, float3 t1, float3 t2) {
    float3 m1 = (float3)(b.xx * t1.x + b.xy * t1.y + b.xz * t1.z,
                         b.xy * t1.x + b.yy * t1.y + b.yz * t1.z,
                         b.xz * t1.x + b.yz * t1.y + b.zz * t1.z);
    float3 m2 = (float3)(b.xx * t2.x + b.xy * t2.y + b.xz * t2.z,
                         b.xy * t2.x + b.yy * t2.y + b.yz * t2.z,
                         b.xz * t2.x + b.yz * t2.y + b.zz * t2.z);
    float a11 = t1.x * m1.x + t1.y * m1.y + t1.z * m1.z;
    float a12 = t1.x * m2.x + t1.y * m2.y + t1.z * m2.z;
    float a22 = t2.x * m2.x + t2.y * m2.y + t2.z * m2.z;
    return sym2_max_abs(a11, a12, a22);
}

// Fits V - f ~ sc (a + b tanh((s - height(u, v)) / w)) (docs/ALGORITHM.md
// section 4c) over the voxels within EDGE_NORMAL of r along n and 2 ht
// across, by Levenberg-Marquardt from a unit step of width 1 at r (the
// window first moved onto the step where the slabs place it more than
// EDGE_RECENTRE off); the profile's iso-crossing and the fitted surface's
// normal. 0 (keep the quadratic's point) with too few voxels, no step down
// along n, a wide edge, a width above wmax or below EDGE_WMIN, an iso-value near a plateau of
// the fit, a strong bend, or a move beyond EDGE_MOVE.
inline int edge_one(__global const float* v, __constant const Params* P, float iso, float ht_max,
                    float wmax, float3 r, float3 n, Sym3 bend, float3* p_out,
                    float3* n_out) {
    float3 t1, t2;
    frame_tangents(n, &t1, &t2);
    // the window's radius 2 ht within EDGE_BEND of the surface's smallest
    // radius of curvature, as the quadratic sees it
    float kappa = sharpest_bend(bend, t1, t2);
    float ht = fmin(ht_max, EDGE_BEND / (2.f * kappa));
    if (!(ht >= EDGE_HT_MIN)) return 0;
    float inv_ht = 1.f / ht;
    float lev[4];
    if (!edge_slabs(v, P, r, n, t1, t2, inv_ht, ht, lev)) return 0;
    // where a sharp step would sit: the inner slabs' share of the step is
    // (s0 + EDGE_NORMAL / 2) / (EDGE_NORMAL / 2); a window centred a voxel
    // off the step (an iso-value near one level) reads as a wide edge, so
    // it moves onto the step first
    float share = ((lev[1] - lev[3]) + (lev[2] - lev[3])) / (lev[0] - lev[3]);
    float s0 = clamp(0.5f * EDGE_NORMAL * (share - 1.f), -1.f, 1.f);
    float3 c = r;
    float shift = 0.f;
    if (fabs(s0) > EDGE_RECENTRE) {
        shift = s0;
        c = (float3)(r.x + s0 * n.x, r.y + s0 * n.y, r.z + s0 * n.z);
        if (!edge_slabs(v, P, c, n, t1, t2, inv_ht, ht, lev)) return 0;
    }
    float m0 = lev[0], m1 = lev[1], m2 = lev[2], m3 = lev[3];
    float step = 0.5f * (m0 - m3);
    if (!(m1 - m2 >= EDGE_SHARP * (m0 - m3))) return 0;
    EdgeWindow W;
    edge_gather(v, P, iso, c, n, t1, t2, inv_ht, ht, &W);
    float inv_sc = 1.f / step;
    float x[EDGE_TERMS];
    for (int i = 0; i < EDGE_TERMS; ++i) x[i] = 0.f;
    x[0] = (0.5f * (m0 + m3) - iso) * inv_sc;
    x[1] = -1.f;
    x[2] = 1.f;
    float a[EDGE_PACKED], g[EDGE_TERMS], ta[EDGE_PACKED], tg[EDGE_TERMS];
    float cost = edge_pass(&W, iso, inv_sc, x, a, g);
    float lambda = 1e-2f;
    for (int it = 1; it < EDGE_PASSES; ++it) {
        float m[EDGE_PACKED], rhs[EDGE_TERMS], dx[EDGE_TERMS];
        for (int i = 0; i < EDGE_PACKED; ++i) m[i] = a[i];
        for (int i = 0; i < EDGE_TERMS; ++i) {
            int d = sym_at(EDGE_TERMS, i, i);
            m[d] = a[d] * (1.f + lambda);
            rhs[i] = -g[i];
        }
        if (!sym9_solve(m, rhs, dx)) {
            lambda *= 10.f;
            continue;
        }
        float trial[EDGE_TERMS];
        for (int i = 0; i < EDGE_TERMS; ++i) trial[i] = x[i] + dx[i];
        if (!(trial[2] > 0.f)) {
            lambda *= 10.f;
            continue;
        }
        float c = edge_pass(&W, iso, inv_sc, trial, ta, tg);
        if (c < cost) {
            for (int i = 0; i < EDGE_TERMS; ++i) x[i] = trial[i];
            for (int i = 0; i < EDGE_PACKED; ++i) a[i] = ta[i];
            for (int i = 0; i < EDGE_TERMS; ++i) g[i] = tg[i];
            cost = c;
            lambda *= 0.2f;
        } else {
            lambda *= 10.f;
        }
    }
    float y = -x[0] / x[1];
    float width = 1.f / x[2];
    if (!(fabs(y) <= EDGE_YMAX) || !(width <= wmax) || !(width >= EDGE_WMIN)) return 0;
    // the fitted surface's sharpest bend: the window must stay well inside
    // its radius of curvature for the height's quadratic to hold
    float fitted = sym2_max_abs(x[6] * inv_ht * inv_ht, x[7] * inv_ht * inv_ht,
                                x[8] * inv_ht * inv_ht);
    if (!(2.f * ht * fitted <= 2.f * EDGE_BEND)) return 0;
    float z = y;
    for (int i = 0; i < 8; ++i) {
        float t = tanh_fast(z);
        z += (y - t) / (1.f - t * t);
    }
    float s = x[3] + z / x[2];
    if (!(fabs(shift + s) <= EDGE_MOVE)) return 0;
    *p_out = (float3)(c.x + s * n.x, c.y + s * n.y, c.z + s * n.z);
    float h1 = x[4] * inv_ht, h2 = x[5] * inv_ht;
    float3 m = (float3)(n.x - h1 * t1.x - h2 * t2.x, n.y - h1 * t1.y - h2 * t2.y,
                        n.z - h1 * t1.z - h2 * t2.z);
    float ml = sqrt(m.x * m.x + m.y * m.y + m.z * m.z);
    if (!(ml > 0.f)) return 0;
    *n_out = (float3)(m.x / ml, m.y / ml, m.z / ml);
    return 1;
}

// REFINE3_TERMS, REFINE3_PACKED, REFINE_CUBIC_PIVOT, REFINE_CUBIC_SPAN: from Rust
// (pss_cl::source::shared_constants)

// Solves the cubic fit's normal equations A c = b (A packed by rows, its
// terms the quadric's 10, the bend term, then the cubic's 10) by Cholesky,
// on as many leading terms as are well posed: a pivot of the quadric's not
// positive (relative to its diagonal, as sym10_solve) fails the fit; one of
// the bend term's below REFINE_CUBIC_PIVOT of its diagonal leaves the
// quadric alone, one of the cubic's the quadric and the bend term (the
// leading rows of the factor are the smaller systems' own factors). Returns
// the terms solved for (10, 11 or 21; 0 on failure), the others 0; cq the
// quadric's own solution (the leading 10 terms alone, from the same factor).
inline int sym21_solve(const float* a, const float* b, float* c, float* cq) {
    float l[REFINE3_TERMS][REFINE3_TERMS];
    float inv[REFINE3_TERMS];
    int k = REFINE3_TERMS;
    for (int i = 0; i < REFINE3_TERMS && k == REFINE3_TERMS; ++i) {
        for (int j = 0; j <= i; ++j) {
            float s = a[sym_at(REFINE3_TERMS, j, i)];
            for (int m = 0; m < j; ++m) s -= l[i][m] * l[j][m];
            if (i == j) {
                float tol = i < REFINE_TERMS ? 1e-6f : REFINE_CUBIC_PIVOT;
                if (!(s > tol * a[sym_at(REFINE3_TERMS, i, i)])) {
                    k = i < REFINE_TERMS ? 0 : (i == REFINE_TERMS ? REFINE_TERMS : REFINE_TERMS + 1);
                    break;
                }
                l[i][i] = sqrt(s);
                inv[i] = 1.f / l[i][i];
            } else {
                l[i][j] = s * inv[j];
            }
        }
    }
    if (k == 0) return 0;
    float y[REFINE3_TERMS];
    for (int i = 0; i < k; ++i) {
        float s = b[i];
        for (int m = 0; m < i; ++m) s -= l[i][m] * y[m];
        y[i] = s * inv[i];
    }
    for (int i = 0; i < REFINE3_TERMS; ++i) c[i] = 0.f;
    for (int i = k - 1; i >= 0; --i) {
        float s = y[i];
        for (int m = i + 1; m < k; ++m) s -= l[m][i] * c[m];
        c[i] = s * inv[i];
    }
    for (int i = REFINE_TERMS - 1; i >= 0; --i) {
        float s = y[i];
        for (int m = i + 1; m < REFINE_TERMS; ++m) s -= l[m][i] * cq[m];
        cq[i] = s * inv[i];
    }
    for (int i = 0; i < k; ++i)
        if (!isfinite(c[i])) return 0;
    for (int i = 0; i < REFINE_TERMS; ++i)
        if (!isfinite(cq[i])) return 0;
    return k;
}

// The refinement's fit of V - f around r (docs/ALGORITHM.md section 4b):
// refine_fit's quadric, the bend term x_n^2 |x_t|^2 (x_n along n, x_t
// across it: the values' third derivative across the surface times its
// curvature, which the quadric's constant would otherwise absorb as a pull
// towards the concave side growing as h^3), and the full cubic, x scaled
// by 1/h. Coefficients c: 1, x, y, z, x^2, y^2, z^2, xy, xz, yz, the bend
// term, x^3, x^2 y, x^2 z, x y^2, x y z, x z^2, y^3, y^2 z, y z^2, z^3.
// Returns the terms fitted (sym21_solve; 0: fewer than P->min_neighbours
// finite voxels or a singular quadric), cq the quadric's own coefficients
// (its gradient and Hessian vary less than the cubic's). As refine_fit, the rows keep per
// lane the weighted moments of x (to x^6, f x^0..3), and of the bend term
// T (w T x^0..3, w T^2, w T f), summed into the slice's and the ball's.
inline int refine_fit3(__global const float* v, __constant const Params* P, float iso,
                       float inv_scale, float3 r, float3 n, float* c, float* cq) {
    int3 lo, hi;
    ball_box(r, P->rho, P, &lo, &hi);
    float rho2 = P->rho * P->rho;
    float inv_h = 1.f / P->h;
    float inv_h2 = inv_h * inv_h;
    const int8 lane = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
    // the exponents of x, y, z in each term (the bend term's, index 10, unused)
    const int ex[REFINE3_TERMS] = {0, 1, 0, 0, 2, 0, 0, 1, 1, 0, 0, 3, 2, 2, 1, 1, 1, 0, 0, 0, 0};
    const int ey[REFINE3_TERMS] = {0, 0, 1, 0, 0, 2, 0, 1, 0, 1, 0, 0, 1, 0, 2, 1, 0, 3, 2, 1, 0};
    const int ez[REFINE3_TERMS] = {0, 0, 0, 1, 0, 0, 2, 0, 1, 1, 0, 0, 0, 1, 0, 1, 2, 0, 1, 2, 3};
    float mw[84], mf[20], mt[20];
    float mtt = 0.f, mtf = 0.f;
    for (int m = 0; m < 84; ++m) mw[m] = 0.f;
    for (int m = 0; m < 20; ++m) { mf[m] = 0.f; mt[m] = 0.f; }
    int8 inside = 0;
    for (int k = lo.z; k <= hi.z; ++k) {
    float dz = (float)k * P->spacing.z - r.z;
    if (dz * dz >= rho2) continue;
    float z = dz * inv_h;
    float sw[28], sf[10], st[10];
    float stt = 0.f, stf = 0.f;
    for (int m = 0; m < 28; ++m) sw[m] = 0.f;
    for (int m = 0; m < 10; ++m) { sf[m] = 0.f; st[m] = 0.f; }
    for (int j = lo.y; j <= hi.y; ++j) {
        float dy = (float)j * P->spacing.y - r.y;
        if (dy * dy + dz * dz >= rho2) continue;
        float y = dy * inv_h;
        // the row's part of x . n and |x|^2
        float yzn = n.y * y + n.z * z;
        float yz2 = y * y + z * z;
        size_t row = voxel_index(0, j, k, P);
        float8 m0 = 0.f, m1 = 0.f, m2 = 0.f, m3 = 0.f, m4 = 0.f, m5 = 0.f, m6 = 0.f;
        float8 f0 = 0.f, f1 = 0.f, f2 = 0.f, f3 = 0.f;
        float8 t0 = 0.f, t1 = 0.f, t2 = 0.f, t3 = 0.f, tt = 0.f, tf = 0.f;
        for (int i = lo.x; i <= hi.x; i += LANES) {
            float8 vi = vload8(0, v + row + (size_t)i);
            float8 px = convert_float8((int8)(i) + lane) * P->spacing.x;
            float8 dx = px - r.x;
            float8 dd = dx * dx + dy * dy + dz * dz;
            int8 in = isless(dd, (float8)(rho2)) & isfinite(vi) & (lane <= (int8)(hi.x - i));
            float8 wt = select((float8)(0.f), exp_neg(-dd * inv_h2), in);
            float8 f = select((float8)(0.f), (vi - iso) * inv_scale, in);
            float8 x = dx * inv_h;
            float8 w1 = wt * x, w2 = w1 * x, w3 = w2 * x, w4 = w3 * x, w5 = w4 * x;
            m0 += wt; m1 += w1; m2 += w2; m3 += w3; m4 += w4; m5 += w5; m6 += w5 * x;
            f0 += wt * f; f1 += w1 * f; f2 += w2 * f; f3 += w3 * f;
            float8 xn = n.x * x + yzn;
            float8 xn2 = xn * xn;
            float8 t = xn2 * (x * x + yz2 - xn2);
            float8 wt1 = wt * t;
            t0 += wt1; t1 += w1 * t; t2 += w2 * t; t3 += w3 * t;
            tt += wt1 * t; tf += wt1 * f;
            inside += in;
        }
        float mx[7] = {lanes_sum(m0), lanes_sum(m1), lanes_sum(m2), lanes_sum(m3),
                       lanes_sum(m4), lanes_sum(m5), lanes_sum(m6)};
        float fx[4] = {lanes_sum(f0), lanes_sum(f1), lanes_sum(f2), lanes_sum(f3)};
        float tx[4] = {lanes_sum(t0), lanes_sum(t1), lanes_sum(t2), lanes_sum(t3)};
        stt += lanes_sum(tt);
        stf += lanes_sum(tf);
        float yp[7];
        powers(y, yp, 7);
        fold_y(sw, mx, yp, 6);
        fold_y(sf, fx, yp, 3);
        fold_y(st, tx, yp, 3);
    }
    float zp[7];
    powers(z, zp, 7);
    fold_z(mw, sw, zp, 6);
    fold_z(mf, sf, zp, 3);
    fold_z(mt, st, zp, 3);
    mtt += stt;
    mtf += stf;
    }
    if (lanes_count(inside) < P->min_neighbours) return 0;
    // the normal equations: entry (p, q) the moment of the pair's exponents
    // (the bend term's from its own sums), entry p of the right-hand side
    // f's moment of term p
    float a[REFINE3_PACKED], b[REFINE3_TERMS];
    int m = 0;
    for (int p = 0; p < REFINE3_TERMS; ++p) {
        for (int q = p; q < REFINE3_TERMS; ++q) {
            if (p == REFINE_TERMS && q == REFINE_TERMS) a[m] = mtt;
            else if (p == REFINE_TERMS) a[m] = mt[mom3_at(3, ex[q], ey[q], ez[q])];
            else if (q == REFINE_TERMS) a[m] = mt[mom3_at(3, ex[p], ey[p], ez[p])];
            else a[m] = mw[mom3_at(6, ex[p] + ex[q], ey[p] + ey[q], ez[p] + ez[q])];
            ++m;
        }
        b[p] = p == REFINE_TERMS ? mtf : mf[mom3_at(3, ex[p], ey[p], ez[p])];
    }
    return sym21_solve(a, b, c, cq);
}

// Refines r (n0 the first fit's normal for the bend term, later fits the
// last gradient's; bend_out the last fit's value Hessian over the slope);
// 0 when a
// fit fails, the gradient vanishes, r leaves the ball of radius rho around
// where it started, or the data do not reach the iso-value near the final
// point: its trilinear value, at the fit's slope, lies more than h from
// the iso-value (a plateau near it, where the quadric found a zero the
// values lack).
inline int refine_one(__global const float* v, __constant const Params* P, float iso,
                      float inv_scale, float3 r0, float3 n0, float3* p_out, float3* n_out,
                      Sym3* bend_out) {
    float inv_h = 1.f / P->h;
    float3 r = r0;
    // the bend and cubic terms where the ball spans REFINE_CUBIC_SPAN
    // spacings or more along every axis (fewer planes: the cubic follows
    // the sampling of a sharp edge)
    float smax = fmax(P->spacing.x, fmax(P->spacing.y, P->spacing.z));
    int quadric_only = !(P->rho >= REFINE_CUBIC_SPAN * smax);
    float3 g = (float3)(0.f);
    // the bend term's normal: unit, or 0 (the term then left out)
    float nl = sqrt(n0.x * n0.x + n0.y * n0.y + n0.z * n0.z);
    float3 n = nl > 0.f && isfinite(nl) ? (float3)(n0.x / nl, n0.y / nl, n0.z / nl) : (float3)(0.f);
    Sym3 hess = sym3_zero();
    for (int it = 0; it < P->pred_iters; ++it) {
        // the value from the whole fit, the slope and bend from the quadric's;
        // the first of several rounds fits the quadric alone (it only has to
        // bring the point near the zero)
        float c3[REFINE3_TERMS], c[REFINE_TERMS];
        if (quadric_only || (it == 0 && P->pred_iters > 1)) {
            if (!refine_fit(v, P, iso, inv_scale, r, c)) return 0;
            for (int t = 0; t < REFINE_TERMS; ++t) c3[t] = c[t];
        } else if (!refine_fit3(v, P, iso, inv_scale, r, n, c3, c)) {
            return 0;
        }
        float inv_h2 = inv_h * inv_h;
        hess.xx = 2.f * c[4] * inv_h2;
        hess.yy = 2.f * c[5] * inv_h2;
        hess.zz = 2.f * c[6] * inv_h2;
        hess.xy = c[7] * inv_h2;
        hess.xz = c[8] * inv_h2;
        hess.yz = c[9] * inv_h2;
        g = (float3)(c[1] * inv_h, c[2] * inv_h, c[3] * inv_h);
        float g2 = g.x * g.x + g.y * g.y + g.z * g.z;
        if (!(g2 > 0.f)) return 0;
        float il = 1.f / sqrt(g2);
        n = (float3)(g.x * il, g.y * il, g.z * il);
        if (quadric_only || (it == 0 && P->pred_iters > 1)) {
            // the quadric's own step
            float sq = c[0] / g2;
            r = (float3)(r.x - sq * g.x, r.y - sq * g.y, r.z - sq * g.z);
        } else {
            // Newton along the quadric's direction with the whole fit's
            // slope there (the quadric's own slope is biased low across a
            // tanh edge, which made the steps converge slowly)
            float sl = (c3[1] * n.x + c3[2] * n.y + c3[3] * n.z) * inv_h;
            if (!(sl > 0.f)) sl = g2 * il;
            float s = c3[0] / sl;
            r = (float3)(r.x - s * n.x, r.y - s * n.y, r.z - s * n.z);
        }
        float3 d = r - r0;
        if (!(d.x * d.x + d.y * d.y + d.z * d.z <= P->rho * P->rho)) return 0;
    }
    float gl = sqrt(g.x * g.x + g.y * g.y + g.z * g.z);
    float fv = trilinear(v, P, r);
    if (isfinite(fv) && !(fabs((fv - iso) * inv_scale) <= P->h * gl)) return 0;
    *p_out = r;
    *n_out = (float3)(-g.x / gl, -g.y / gl, -g.z / gl);
    bend_out->xx = hess.xx / gl;
    bend_out->xy = hess.xy / gl;
    bend_out->xz = hess.xz / gl;
    bend_out->yy = hess.yy / gl;
    bend_out->yz = hess.yz / gl;
    bend_out->zz = hess.zz / gl;
    return 1;
}

__kernel void refine(__global const float* v, __constant const Params* P,
                     __global const float4* pos, __global const float4* nrm,
                     __global float4* out_p, __global float4* out_n, uint count, float iso,
                     float inv_scale, float edge_ht, float edge_wmax) {
    uint gid = get_global_id(0);
    if (gid >= count) return;
    float3 r = pos[gid].xyz;
    float3 p, n;
    Sym3 bend;
    int ok = refine_one(v, P, iso, inv_scale, r, nrm[gid].xyz, &p, &n, &bend);
    float flag = 1.f;  // 2: placed by the step fit
    if (ok && edge_ht > 0.f) {
        float3 ep, en;
        if (edge_one(v, P, iso, edge_ht, edge_wmax, p, n, bend, &ep, &en)) {
            p = ep;
            n = en;
            flag = 2.f;
        }
    }
    if (ok) {
        float3 d = p - r;
        out_p[gid] = (float4)(p, sqrt(d.x * d.x + d.y * d.y + d.z * d.z));
        out_n[gid] = (float4)(n, flag);
    } else {
        out_p[gid] = (float4)(r, 0.f);
        out_n[gid] = (float4)(0.f);
    }
}
