// The device's float4 FMA peak, for the benchmark report's "against the
// machine's limit": every work item runs PEAK_CHAINS independent float4 fma
// chains of `rounds` steps (enough chains to hide the FMA latency of a CPU
// core from one work item), 2 * 4 * PEAK_CHAINS * rounds FLOPs per item. The
// chains converge to 1, so no value goes subnormal or infinite.
// CPU twin: crates/pss-core/src/cpu/peak.rs.

// PEAK_CHAINS: from Rust (pss_cl::source::shared_constants); the chains
// below are written out, so another count must change them too
#if PEAK_CHAINS != 8
#error "fma_peak writes out 8 chains"
#endif

__kernel void fma_peak(__global float4* out, uint rounds) {
    uint gid = get_global_id(0);
    float4 m = (float4)(0.9999f);
    float4 c = (float4)(1e-4f);
    float4 x0 = (float4)((float)(gid & 255u) * 1e-3f) + (float4)(0.f, 0.1f, 0.2f, 0.3f);
    float4 x1 = x0 + 1.f, x2 = x0 + 2.f, x3 = x0 + 3.f;
    float4 x4 = x0 + 4.f, x5 = x0 + 5.f, x6 = x0 + 6.f, x7 = x0 + 7.f;
    for (uint k = 0; k < rounds; ++k) {
        x0 = fma(x0, m, c); x1 = fma(x1, m, c); x2 = fma(x2, m, c); x3 = fma(x3, m, c);
        x4 = fma(x4, m, c); x5 = fma(x5, m, c); x6 = fma(x6, m, c); x7 = fma(x7, m, c);
    }
    out[gid] = ((x0 + x1) + (x2 + x3)) + ((x4 + x5) + (x6 + x7));
}
