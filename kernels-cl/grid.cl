// Building the uniform grid on the device (count, host prefix sum, scatter),
// the alternative to `pss_core::grid::Grid::build` on the host.
// CPU twin: crates/pss-core/src/cpu/grid.rs.
//
// grid_count:   each point's cell (clamped, as Grid::cell_of), and a count per cell.
// grid_scatter: each point written to its cell's next free slot; .w holds the
//               point's input index as bits. The order inside a cell depends on
//               the device's atomics; the set of points per cell does not.

inline uint cell_index_of(__constant const CloudParams* G, float3 p) {
    float3 g = floor((p - G->origin.xyz) / G->origin.w);
    int3 top = G->dims.xyz - 1;
    int3 c = convert_int3(clamp(g, (float3)(0.f), convert_float3(top)));
    return (uint)((c.z * G->dims.y + c.y) * G->dims.x + c.x);
}

__kernel void grid_count(__global const float4* pos, __constant const CloudParams* G,
                         __global uint* cell_of, __global volatile uint* counts, uint n) {
    uint gid = get_global_id(0);
    if (gid >= n) return;
    uint c = cell_index_of(G, pos[gid].xyz);
    cell_of[gid] = c;
    atomic_inc(&counts[c]);
}

__kernel void grid_scatter(__global const float4* pos, __global const uint* cell_of,
                           __global volatile uint* fill, __global float4* sorted, uint n) {
    uint gid = get_global_id(0);
    if (gid >= n) return;
    uint k = atomic_inc(&fill[cell_of[gid]]);
    sorted[k] = (float4)(pos[gid].xyz, as_float(gid));
}
