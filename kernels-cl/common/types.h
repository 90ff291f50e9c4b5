// Types shared between host and kernels.
// Keep in sync with crates/pss-core/src/params.rs (`Params`); the test
// `layout_params` checks sizeof and every field offset on each device.
// Host twins do not fuse multiply-adds; neither may the kernels, for parity.
#pragma OPENCL FP_CONTRACT OFF

#ifndef PSS_TYPES_H
#define PSS_TYPES_H

typedef struct {
    int4   dims;            // nx, ny, nz, 0 (voxels)
    float4 spacing;         // sx, sy, sz, 0 (world units)
    float  h;               // smoothing length (world units)
    float  rho;             // neighbourhood radius (world units)
    float  a1;              // corrector weight mix, a2 = 1 - a1
    float  b;               // corrector search half-interval (world units)
    float  eps_t;           // convergence bound on t (world units)
    int    pred_iters;      // predictor iterations
    int    corr_iters;      // corrector iterations
    int    min_neighbours;  // fewer neighbours than this: degenerate
} Params;                   // 64 bytes

#endif
