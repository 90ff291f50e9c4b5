// Types shared between host and kernels. Lengths are in kernel units: for
// volumes voxel units (world / the geometric mean spacing, from the volume
// origin), for clouds mean sample spacings from the cloud's box centre; the
// host maps world values in and results out in f64 (crates/pss/src/normalise.rs).
// Keep in sync with crates/pss-core/src/params.rs (`Params`); the test
// `layout_params` checks sizeof and every field offset on each device.
// Host twins do not fuse multiply-adds; neither may the kernels, for parity.
#pragma OPENCL FP_CONTRACT OFF

#ifndef PSS_TYPES_H
#define PSS_TYPES_H

typedef struct {
    int4   dims;            // nx, ny, nz of the volume or slab (voxels), w = its first slice (bricks; 0 for the ray caster)
    float4 spacing;         // sx, sy, sz, 0 (voxel units, near 1)
    float  h;               // smoothing length (voxel units)
    float  rho;             // neighbourhood radius (voxel units)
    float  a1;              // corrector weight mix, a2 = 1 - a1
    float  b;               // corrector search half-interval (voxel units)
    float  eps_t;           // convergence bound on t (voxel units)
    int    pred_iters;      // predictor iterations
    int    corr_iters;      // corrector iterations
    int    min_neighbours;  // fewer neighbours than this: degenerate
} Params;                   // 64 bytes

// Point-cloud kernels: the uniform grid and the PSS parameters.
// Keep in sync with crates/pss-core/src/params.rs (`CloudParams`).
typedef struct {
    float4 origin;          // grid origin xyz (kernel units), w = cell size
    int4   dims;            // cells per axis, w = stride of the coordinate arrays
    float  h;               // smoothing length (kernel units)
    float  rho;             // range query radius (kernel units)
    int    iterations;      // projection iterations
    int    min_neighbours;  // fewer neighbours than this: degenerate
    uint4  levels;          // x, y: this grid's offsets into the concatenated
                            // coordinate arrays and cell starts; z: the grids
                            // in the array (adaptive h: one per level, 0 = 1)
} CloudParams;              // 64 bytes

// Ray tracing: camera, light and the ray-surface parameters.
// Keep in sync with crates/pss-core/src/params.rs (`RenderParams`).
typedef struct {
    float4 eye;             // xyz, w = tan(fov / 2)
    float4 u;               // camera right, w = W / H
    float4 v;               // camera up
    float4 w;               // camera forward
    float4 light;           // point light xyz
    int4   size;            // W, H, flags (1 reflect, 2 shadows), max restarts
    float  b;               // ball radius of the samples' polynomials
    float  eps_hit;         // |D| below this: the ray point is on the PSS
    float  reflectivity;    // share of the reflected colour
    int    pad;
} RenderParams;             // 112 bytes

#endif
