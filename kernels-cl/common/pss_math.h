// Geometry building blocks shared by the kernels (ALGORITHM.md section 1).
// CPU twins: crates/pss-core/src/cpu/common.rs, same names and shapes.
#ifndef PSS_MATH_H
#define PSS_MATH_H

// Symmetric 3x3 matrix: xx, xy, xz, yy, yz, zz.
typedef struct { float xx, xy, xz, yy, yz, zz; } Sym3;

inline Sym3 sym3_zero(void) { Sym3 c = {0.f, 0.f, 0.f, 0.f, 0.f, 0.f}; return c; }

inline void sym3_add_outer(Sym3* c, float3 d, float w) {
    c->xx += w * d.x * d.x; c->xy += w * d.x * d.y; c->xz += w * d.x * d.z;
    c->yy += w * d.y * d.y; c->yz += w * d.y * d.z; c->zz += w * d.z * d.z;
}

// Orthonormal tangents of a unit normal (Duff et al. 2017).
inline void frame_tangents(float3 n, float3* u, float3* v) {
    float sgn = n.z >= 0.f ? 1.f : -1.f;
    float a = -1.f / (sgn + n.z);
    float b = n.x * n.y * a;
    *u = (float3)(1.f + sgn * n.x * n.x * a, sgn * b, -sgn * n.x);
    *v = (float3)(b, sgn + n.y * n.y * a, -n.y);
}

// Smallest eigenvector of c by the inverse power method, started from (and
// oriented like) `prev`. Each step multiplies by the adjugate of the shifted
// matrix, which is the inverse up to a scale. Returns 0 when degenerate.
// INV_POWER_STEPS: from Rust (pss_cl::source::shared_constants)
inline int inverse_power(Sym3 c, float3 prev, float3* out) {
    float tr = c.xx + c.yy + c.zz;
    if (!(tr > 0.f) || !isfinite(tr)) return 0;
    float s = 1e-6f * tr;
    float a = c.xx + s, d = c.yy + s, f = c.zz + s;
    float b = c.xy, e = c.yz, cc = c.xz;
    // adjugate of [[a b cc][b d e][cc e f]] (symmetric)
    float i00 = d * f - e * e, i01 = cc * e - b * f, i02 = b * e - cc * d;
    float i11 = a * f - cc * cc, i12 = b * cc - a * e, i22 = a * d - b * b;
    // a start with a small generic component: a start exactly orthogonal to
    // the normal (a plane's points "away from the centroid" lie in the plane)
    // would never turn towards it
    float3 x = prev + (float3)(2.67261e-4f, 5.34522e-4f, 8.01784e-4f);
    for (int k = 0; k < INV_POWER_STEPS; ++k) {
        float3 y = (float3)(i00 * x.x + i01 * x.y + i02 * x.z,
                            i01 * x.x + i11 * x.y + i12 * x.z,
                            i02 * x.x + i12 * x.y + i22 * x.z);
        float len = sqrt(dot(y, y));
        if (!(len > 0.f) || !isfinite(len)) return 0;
        x = y / len;
    }
    if (dot(x, prev) < 0.f) x = -x;
    *out = x;
    return 1;
}

// Normal equations of g(x,y) = A x^2 + B y^2 + C xy + D, in coordinates
// scaled by 1/h: m is the upper triangle of the 4x4 matrix, row-major.
typedef struct { float m[10]; float r[4]; } Poly4;

inline Poly4 poly4_zero(void) {
    Poly4 p;
    for (int i = 0; i < 10; ++i) p.m[i] = 0.f;
    for (int i = 0; i < 4; ++i) p.r[i] = 0.f;
    return p;
}

inline void poly4_add(Poly4* p, float x, float y, float z, float w) {
    float a[4] = {x * x, y * y, x * y, 1.f};
    int k = 0;
    for (int i = 0; i < 4; ++i) {
        for (int j = i; j < 4; ++j) { p->m[k] += w * a[i] * a[j]; ++k; }
        p->r[i] += w * z * a[i];
    }
}

// Cholesky solve with a small ridge; coef = (A, B, C, D) in scaled units.
// Returns 0 when the system is not positive definite.
inline int poly4_solve(Poly4 p, float* coef) {
    float l[4][4];
    float ridge = 1e-6f * (p.m[0] + p.m[4] + p.m[7] + p.m[9]);
    int k = 0;
    float a[4][4];
    for (int i = 0; i < 4; ++i) {
        for (int j = i; j < 4; ++j) { a[i][j] = p.m[k]; a[j][i] = p.m[k]; ++k; }
        a[i][i] += ridge;
    }
    for (int j = 0; j < 4; ++j) {
        float s = a[j][j];
        for (int q = 0; q < j; ++q) s -= l[j][q] * l[j][q];
        if (!(s > 0.f)) return 0;
        float ljj = sqrt(s);
        l[j][j] = ljj;
        for (int i = j + 1; i < 4; ++i) {
            float t = a[i][j];
            for (int q = 0; q < j; ++q) t -= l[i][q] * l[j][q];
            l[i][j] = t / ljj;
        }
    }
    float y[4];
    for (int i = 0; i < 4; ++i) {
        float t = p.r[i];
        for (int q = 0; q < i; ++q) t -= l[i][q] * y[q];
        y[i] = t / l[i][i];
    }
    for (int i = 3; i >= 0; --i) {
        float t = y[i];
        for (int q = i + 1; q < 4; ++q) t -= l[q][i] * coef[q];
        coef[i] = t / l[i][i];
    }
    for (int i = 0; i < 4; ++i) if (!isfinite(coef[i])) return 0;
    return 1;
}

// Lane arithmetic: loops that walk a row of voxels or of cloud points read
// LANES consecutive items per step (float8, one work item), so a CPU device
// runs them on its SIMD units without vectorising across work items, and
// keep their sums per lane.
// LANES: from Rust (pss_cl::source::shared_constants)

// Sum of the lanes, in a fixed order: (v0 + v4) + (v2 + v6), (v1 + v5) + (v3 + v7).
inline float lanes_sum(float8 v) {
    float4 a = v.lo + v.hi;
    float2 b = a.lo + a.hi;
    return b.x + b.y;
}

// How many lanes of a mask (-1 per true lane) are set.
inline int lanes_count(int8 m) {
    return -(m.s0 + m.s1 + m.s2 + m.s3 + m.s4 + m.s5 + m.s6 + m.s7);
}

// exp(x) for x <= 0, to ~4e-7 relative, and 0 below -64 ln 2 (-44.4):
// 2^(x log2 e) as 2^k times the Cephes exp2f polynomial on [-1/2, 1/2],
// evaluated by Estrin's scheme (short dependency chains). The cut keeps
// every value normal: subnormal results (as the library exp gives for the
// far lanes that the range test then drops) cost x86 a microcode assist per
// lane. The library exp of float8 was half of the range query's time on
// PoCL; this is a few vector instructions, and the CPU twin repeats it
// operation by operation.
// EXP_NEG_LOG2E, EXP_NEG_P1 .. EXP_NEG_P6: from Rust (pss_cl::source::shared_constants)
inline float8 exp_neg(float8 x) {
    float8 t = fmax(x * EXP_NEG_LOG2E, (float8)(-64.f));
    float8 kf = (t + 12582912.f) - 12582912.f;  // round to nearest, as the twin does
    int8 k = convert_int8(kf);
    float8 f = t - kf;
    float8 f2 = f * f;
    float8 f4 = f2 * f2;
    float8 a = 1.f + EXP_NEG_P1 * f;
    float8 b = EXP_NEG_P2 + EXP_NEG_P3 * f;
    float8 c = EXP_NEG_P4 + EXP_NEG_P5 * f;
    float8 p = (a + f2 * b) + f4 * (c + f2 * EXP_NEG_P6);
    return select(p * as_float8((k + 127) << 23), (float8)(0.f), k <= -64);
}

// exp_neg for one value (the same operations).
inline float exp_neg1(float x) {
    float t = fmax(x * EXP_NEG_LOG2E, -64.f);
    float kf = (t + 12582912.f) - 12582912.f;
    int k = convert_int(kf);
    float f = t - kf;
    float f2 = f * f;
    float f4 = f2 * f2;
    float a = 1.f + EXP_NEG_P1 * f;
    float b = EXP_NEG_P2 + EXP_NEG_P3 * f;
    float c = EXP_NEG_P4 + EXP_NEG_P5 * f;
    float p = (a + f2 * b) + f4 * (c + f2 * EXP_NEG_P6);
    return k <= -64 ? 0.f : p * as_float((k + 127) << 23);
}

// The normal equations of Poly4, one per lane.
typedef struct { float8 m[10]; float8 r[4]; } Poly4x8;

inline void poly4x8_add(Poly4x8* p, float8 x, float8 y, float8 z, float8 w) {
    float8 a[4] = {x * x, y * y, x * y, (float8)(1.f)};
    int k = 0;
    for (int i = 0; i < 4; ++i) {
        for (int j = i; j < 4; ++j) { p->m[k] += w * a[i] * a[j]; ++k; }
        p->r[i] += w * z * a[i];
    }
}

// Compacted candidates (crates/pss-core/src/candidates.rs): the voxels with
// a weight, rows grouped in bundles of CAND_BY x CAND_BZ (y, z), each bundle
// sorted by x and cut into cells of 2^g.x voxels along x (g.x = 3 or 4).
// `cells` has 3 words per cell: the offset of its first candidate, then 8
// bytes (little-endian): how many of its candidates lie in its first 1, 2,
// .. 8 eighths along x, so a run's ends are exact to an eighth of a cell.
// `soa` holds x, y, z, w (positions in voxel units, as voxel_pos computes
// them), each array g.y floats long and zero padded, so a run reads LANES at
// a time from any offset. g.z is the first z bundle held (global; a brick's
// bundles are a range of the whole volume's), g.w how many.
// CAND_BY: from Rust (pss_cl::source::shared_constants)
// CAND_BZ: from Rust (pss_cl::source::shared_constants)

typedef struct {
    __global const float* soa;
    __global const uint* cells;
    int4 g;
} Cands;

// How many candidates of cell c lie in its first 1 + e eighths.
inline uint cell_eighths(const Cands* C, int c, int e) {
    return (uint)((__global const uchar*)(C->cells + 3 * c + 1))[e];
}

// A walk over the runs of candidates that may lie in the ball of radius rad
// around c: bundle by bundle (z, then y), those the ball reaches, each
// bundle's run cut to the x interval of the ball's chord through it.
typedef struct {
    float3 c;
    float reach2;
    float inv_sx;
    int by, bz, by_lo, by_hi, bz_hi;
    uint i, e;  // the current run [i, e)
} Walk;

// Starts a walk. The reach is rad * 1.0001, so rounding never cuts a
// neighbour (|p - c| < rad) off a run; the neighbour tests are exact.
__attribute__((always_inline))
inline void walk_init(const Cands* C, __constant const Params* P, float3 c, float rad, Walk* W) {
    float3 sp = P->spacing.xyz;
    float reach = rad * 1.0001f;
    int3 lo = convert_int3(floor(clamp((c - reach) / sp, -1.f, (float)(1 << 30))));
    int3 hi = convert_int3(floor(clamp((c + reach) / sp, -1.f, (float)(1 << 30))));
    lo = max(lo, (int3)(0));
    hi = max(hi, (int3)(0));
    W->c = c;
    W->reach2 = reach * reach;
    W->inv_sx = 1.f / sp.x;
    W->by_lo = min(lo.y, P->dims.y - 1) / CAND_BY;
    W->by_hi = min(hi.y, P->dims.y - 1) / CAND_BY;
    W->bz = max(lo.z / CAND_BZ, C->g.z);
    W->bz_hi = min(hi.z / CAND_BZ, C->g.z + C->g.w - 1);
    W->by = W->by_lo - 1;
    W->i = 0u;
    W->e = 0u;
}

// Moves the walk to its next run that holds candidates; 0 at the end. The
// run's ends come from the chord's ends times 1/sx, clamped to >= 0 and
// truncated (the reach's margin keeps them conservative), through the
// cells' eighths.
__attribute__((always_inline))
inline int walk_span(const Cands* C, __constant const Params* P, Walk* W) {
    float3 sp = P->spacing.xyz;
    int cx = ((P->dims.x - 1) >> C->g.x) + 1;
    int cy = (P->dims.y + CAND_BY - 1) / CAND_BY;
    for (;;) {
        if (W->bz > W->bz_hi) return 0;  // ended (and stays so)
        if (++W->by > W->by_hi) {
            W->by = W->by_lo;
            if (++W->bz > W->bz_hi) return 0;
        }
        // the distance from c to the bundle's rows, along y and z
        float y0 = (float)(W->by * CAND_BY) * sp.y;
        float y1 = (float)(W->by * CAND_BY + CAND_BY - 1) * sp.y;
        float z0 = (float)(W->bz * CAND_BZ) * sp.z;
        float z1 = (float)(W->bz * CAND_BZ + CAND_BZ - 1) * sp.z;
        float gy = fmax(fmax(y0 - W->c.y, W->c.y - y1), 0.f);
        float gz = fmax(fmax(z0 - W->c.z, W->c.z - z1), 0.f);
        float rest = W->reach2 - gy * gy - gz * gz;
        if (rest < 0.f) continue;
        float wx = sqrt(rest);
        float xlo = W->c.x - wx, xhi = W->c.x + wx;
        int x0 = min((int)clamp(xlo * W->inv_sx, 0.f, (float)(1 << 30)), P->dims.x - 1);
        int x1 = min((int)clamp(xhi * W->inv_sx, 0.f, (float)(1 << 30)), P->dims.x - 1);
        int row = ((W->bz - C->g.z) * cy + W->by) * cx;
        int c0 = row + (x0 >> C->g.x), c1 = row + (x1 >> C->g.x);
        int e0 = (x0 >> (C->g.x - 3)) & 7, e1 = (x1 >> (C->g.x - 3)) & 7;
        uint i = C->cells[3 * c0] + (e0 > 0 ? cell_eighths(C, c0, e0 - 1) : 0u);
        uint e = C->cells[3 * c1] + cell_eighths(C, c1, e1);
        if (i >= e) continue;
        W->i = i;
        W->e = e;
        return 1;
    }
}

// The fixed neighbourhood of a point s (the predictor's voxel, the
// corrector's start): the candidates within rho of it, gathered from the
// compacted candidates into private memory as offsets p - s and weights, one array per coordinate
// (read LANES at a time), densely: the m-th neighbour of the walk is in
// lane m % LANES. Up to MAX_NB neighbours are gathered once and reused by
// every pass; a larger neighbourhood is gathered again, MAX_NB at a time,
// by each pass. MAX_NB is a multiple of LANES, so the chunks put every
// neighbour in the same lane as one buffer would: the sums, and the
// results, do not depend on MAX_NB. Sized by measurement (ARCHITECTURE.md):
// at the default h = 2 (rho = 4) the MNI brain's neighbourhoods hold at
// most 285 candidates (iso 90 and 130; 192, the old bound, held 86% and
// 68% of them), so 288 gathers every one once (4.6 KB of private memory).
// MAX_NB: from Rust (pss_cl::source::shared_constants)

// A variable permutation of a float8's lanes (PERM: lane indices 0..7),
// and the lanes of an int8 mask (-1 or 0) as the bits of an int: on x86
// devices with AVX2 (PoCL) one vpermps and one vmovmskps, which `shuffle`
// and the portable sum do not become there (shuffle goes through the
// stack, lane by lane). The same values on every device (PSS_PORTABLE
// builds without the builtins: tests/parity.rs compares).
#if defined(__AVX2__) && defined(__has_builtin) && !defined(PSS_PORTABLE)
#if __has_builtin(__builtin_ia32_permvarsf256) && __has_builtin(__builtin_ia32_movmskps256)
#define PSS_PERMUTE8(V, PERM) __builtin_ia32_permvarsf256((V), as_int8(PERM))
#define PSS_LANE_BITS(IN) __builtin_ia32_movmskps256(as_float8(IN))
#endif
#endif
#ifndef PSS_PERMUTE8
#define PSS_PERMUTE8(V, PERM) shuffle((V), (PERM))
#define PSS_LANE_BITS(IN)                                                           \
    (((IN).s0 & 1) | ((IN).s1 & 2) | ((IN).s2 & 4) | ((IN).s3 & 8) | ((IN).s4 & 16) | \
     ((IN).s5 & 32) | ((IN).s6 & 64) | ((IN).s7 & 128))
#endif

typedef struct { float x[MAX_NB], y[MAX_NB], z[MAX_NB], w[MAX_NB]; } Neighbours;

// Gathers the next neighbours of the walk W around s into nb, at most
// MAX_NB (zeros after them up to the next step of LANES); returns how many.
inline int gather_next(const Cands* C, __constant const Params* P, float3 s,
                       Walk* W, Neighbours* nb) {
    const int8 lane = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
    float rho2 = P->rho * P->rho;
    uint st = (uint)C->g.y;
    int count = 0;
    for (;;) {
        if (W->i >= W->e && !walk_span(C, P, W)) break;
        uint j = W->i;
        float8 dx = vload8(0, C->soa + j) - s.x;
        float8 dy = vload8(0, C->soa + st + j) - s.y;
        float8 dz = vload8(0, C->soa + 2u * st + j) - s.z;
        float8 wi = vload8(0, C->soa + 3u * st + j);
        float8 dd = dx * dx + dy * dy + dz * dz;
        int8 in = isless(dd, (float8)(rho2)) & (lane < (int8)((int)(W->e - j)));
        if (count + LANES <= MAX_NB) {
            // room for the whole step: its neighbours moved to the front of
            // each vector (PSS_COMPACT, from Rust) and the vectors stored
            // whole at the count; what lies past the count is overwritten or
            // zeroed below
            int bits = PSS_LANE_BITS(in);
            uint8 perm = ((uint8)(PSS_COMPACT[bits]) >> (uint8)(0, 4, 8, 12, 16, 20, 24, 28)) & (uint8)(7u);
            vstore8(PSS_PERMUTE8(dx, perm), 0, nb->x + count);
            vstore8(PSS_PERMUTE8(dy, perm), 0, nb->y + count);
            vstore8(PSS_PERMUTE8(dz, perm), 0, nb->z + count);
            vstore8(PSS_PERMUTE8(wi, perm), 0, nb->w + count);
            count += popcount(bits);
            W->i = j + LANES;
            continue;
        }
        float tx[LANES], ty[LANES], tz[LANES], tw[LANES];
        int ti[LANES];
        vstore8(dx, 0, tx); vstore8(dy, 0, ty); vstore8(dz, 0, tz); vstore8(wi, 0, tw);
        vstore8(in, 0, ti);
        int l = 0;
        for (; l < LANES; ++l) {
            if (!ti[l]) continue;
            if (count == MAX_NB) break;
            nb->x[count] = tx[l]; nb->y[count] = ty[l]; nb->z[count] = tz[l]; nb->w[count] = tw[l];
            ++count;
        }
        if (l < LANES) {  // full: the walk resumes at lane l
            W->i = j + (uint)l;
            return count;
        }
        W->i = j + LANES;
    }
    for (int m = count; m < ((count + LANES - 1) / LANES) * LANES; ++m) {
        nb->x[m] = 0.f; nb->y[m] = 0.f; nb->z[m] = 0.f; nb->w[m] = 0.f;
    }
    return count;
}

// Runs the body (the last argument) for every neighbour of s, LANES at a
// time: DX, DY, DZ = p_i - s, WI = q_i (0 past the end) and IN (-1 for
// the lanes that hold a neighbour). `fits`: nb holds all `count` of them;
// else they are gathered again here, chunk by chunk. Needs C, P, s, nb,
// count and fits in scope.
#define FOR_NEIGHBOURS(DX, DY, DZ, WI, IN, ...)                              \
    {                                                                        \
        Walk w_;                                                             \
        int k_ = count;                                                      \
        if (!fits) {                                                         \
            walk_init(C, P, s, P->rho, &w_);                                 \
            k_ = gather_next(C, P, s, &w_, nb);                              \
        }                                                                    \
        while (k_ > 0) {                                                     \
            for (int b_ = 0; b_ < k_; b_ += LANES) {                         \
                float8 DX = vload8(0, nb->x + b_);                           \
                float8 DY = vload8(0, nb->y + b_);                           \
                float8 DZ = vload8(0, nb->z + b_);                           \
                float8 WI = vload8(0, nb->w + b_);                           \
                int8 IN = (int8)(0, 1, 2, 3, 4, 5, 6, 7) < (int8)(k_ - b_);  \
                __VA_ARGS__                                                  \
            }                                                                \
            if (fits) break;                                                 \
            k_ = gather_next(C, P, s, &w_, nb);                              \
        }                                                                    \
    }

// Gathers the neighbourhood of s into nb (gather_next until the walk ends)
// and returns how many neighbours it holds; *fits is 0 when they are more
// than MAX_NB, and FOR_NEIGHBOURS then gathers them again, chunk by chunk.
inline int gather_hood(const Cands* C, __constant const Params* P, float3 s,
                       Neighbours* nb, int* fits) {
    Walk w;
    walk_init(C, P, s, P->rho, &w);
    int count = gather_next(C, P, s, &w, nb);
    *fits = 1;
    for (int k; (k = gather_next(C, P, s, &w, nb)) > 0;) {
        count += k;
        *fits = 0;
    }
    return count;
}

// Voxel index box that holds the ball |p - c| < rad, clamped to the slices
// the weight buffer holds (dims.w .. dims.w + dims.z - 1; all of them when
// the volume is one brick). The predictor and corrector gather compacted
// candidates instead (Walk, gather_next); kept for kernels that read a dense
// volume.
inline void ball_box(float3 c, float rad, __constant const Params* P, int3* lo, int3* hi) {
    float3 sp = P->spacing.xyz;
    float3 a = floor((c - rad) / sp);
    float3 b = ceil((c + rad) / sp);
    int3 first = (int3)(0, 0, P->dims.w);
    int3 end = first + P->dims.xyz;
    *lo = max(convert_int3(max(a, (float3)(-1.f))), first);
    *hi = min(convert_int3(min(b, convert_float3(end))), end - 1);
}

inline float3 voxel_pos(int i, int j, int k, __constant const Params* P) {
    return (float3)((float)i * P->spacing.x, (float)j * P->spacing.y, (float)k * P->spacing.z);
}

// Index of voxel (i, j, k) (global indices) in the weight buffer, which
// starts at slice dims.w: positions stay global, so a brick computes with the
// same floats as the whole volume.
inline size_t voxel_index(int i, int j, int k, __constant const Params* P) {
    return ((size_t)(k - P->dims.w) * (size_t)P->dims.y + (size_t)j) * (size_t)P->dims.x + (size_t)i;
}

// Trilinear value at r (voxel units from the origin) of a buffer that holds
// the slices dims.w .. dims.w + dims.z - 1 (all of them: dims.w = 0); NAN
// outside them or next to a missing voxel. Shared by the ray caster and the
// refinement.
inline float trilinear(__global const float* f, __constant const Params* P, float3 r) {
    float3 g = r / P->spacing.xyz;
    int3 first = (int3)(0, 0, P->dims.w);
    int3 last = first + P->dims.xyz - 1;
    if (any(g < convert_float3(first)) || any(g > convert_float3(last))) return NAN;
    int3 i0 = clamp(convert_int3(floor(g)), first, max(last - 1, first));
    int3 i1 = min(i0 + 1, last);
    float3 t = g - convert_float3(i0);
    float c000 = f[voxel_index(i0.x, i0.y, i0.z, P)], c100 = f[voxel_index(i1.x, i0.y, i0.z, P)];
    float c010 = f[voxel_index(i0.x, i1.y, i0.z, P)], c110 = f[voxel_index(i1.x, i1.y, i0.z, P)];
    float c001 = f[voxel_index(i0.x, i0.y, i1.z, P)], c101 = f[voxel_index(i1.x, i0.y, i1.z, P)];
    float c011 = f[voxel_index(i0.x, i1.y, i1.z, P)], c111 = f[voxel_index(i1.x, i1.y, i1.z, P)];
    float c00 = c000 + t.x * (c100 - c000), c10 = c010 + t.x * (c110 - c010);
    float c01 = c001 + t.x * (c101 - c001), c11 = c011 + t.x * (c111 - c011);
    float c0 = c00 + t.y * (c10 - c00), c1 = c01 + t.y * (c11 - c01);
    return c0 + t.z * (c1 - c0);
}

#endif
