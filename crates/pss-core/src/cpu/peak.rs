//! Twin of `kernels-cl/peak.cl`: the float4 FMA chains of the peak probe.

/// Independent chains per work item (`PEAK_CHAINS`).
pub const PEAK_CHAINS: usize = 8;

/// FLOPs of one work item of `fma_peak` with `rounds` steps.
pub fn peak_flops(rounds: u32) -> u64 {
    2 * 4 * PEAK_CHAINS as u64 * rounds as u64
}

/// Same contract as the `fma_peak` kernel, for work items `0..out.len()`.
pub fn fma_peak(out: &mut [[f32; 4]], rounds: u32) {
    let add = |a: [f32; 4], b: [f32; 4]| [0, 1, 2, 3].map(|l| a[l] + b[l]);
    for (gid, o) in out.iter_mut().enumerate() {
        let base = (gid as u32 & 255) as f32 * 1e-3;
        let x0 = [base, base + 0.1, base + 0.2, base + 0.3];
        let mut x: [[f32; 4]; PEAK_CHAINS] = std::array::from_fn(|k| x0.map(|v| v + k as f32));
        for _ in 0..rounds {
            for chain in x.iter_mut() {
                *chain = chain.map(|v| v.mul_add(0.9999, 1e-4));
            }
        }
        *o = add(
            add(add(x[0], x[1]), add(x[2], x[3])),
            add(add(x[4], x[5]), add(x[6], x[7])),
        );
    }
}
