//! Twin of `kernels-cl/grid.cl`: the grid built by count and scatter.

use crate::CloudParams;

/// The cell of `p`, clamped to the grid (as `Grid::cell_of`).
pub fn cell_index_of(g: &CloudParams, p: [f32; 3]) -> u32 {
    let c: [i32; 3] = std::array::from_fn(|a| {
        ((p[a] - g.origin[a]) / g.origin[3])
            .floor()
            .clamp(0.0, (g.dims[a] - 1) as f32) as i32
    });
    ((c[2] * g.dims[1] + c[1]) * g.dims[0] + c[0]) as u32
}

/// Same contract as `grid_count`.
pub fn grid_count(pos: &[[f32; 4]], g: &CloudParams, cell_of: &mut [u32], counts: &mut [u32]) {
    for (gid, p) in pos.iter().enumerate() {
        let c = cell_index_of(g, [p[0], p[1], p[2]]);
        cell_of[gid] = c;
        counts[c as usize] += 1;
    }
}

/// Same contract as `grid_scatter` (in input order within a cell).
pub fn grid_scatter(pos: &[[f32; 4]], cell_of: &[u32], fill: &mut [u32], sorted: &mut [[f32; 4]]) {
    for (gid, p) in pos.iter().enumerate() {
        let k = &mut fill[cell_of[gid] as usize];
        sorted[*k as usize] = [p[0], p[1], p[2], f32::from_bits(gid as u32)];
        *k += 1;
    }
}

/// Exclusive prefix sum: `counts` (one per cell) to `cells + 1` offsets.
pub fn offsets(counts: &[u32]) -> Vec<u32> {
    let mut start = Vec::with_capacity(counts.len() + 1);
    let mut acc = 0u32;
    start.push(0);
    for &c in counts {
        acc += c;
        start.push(acc);
    }
    start
}
