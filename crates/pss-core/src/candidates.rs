//! Compacted candidates: the voxels with a weight (> 0, the kernels'
//! neighbours), sorted into cells, so that the volume kernels read the
//! neighbours of a ball 8 at a time instead of every voxel of its box.
//!
//! Layout. Rows of voxels (fixed y and z) are grouped into bundles of
//! [`BUNDLE`] x [`BUNDLE`] rows; a bundle's candidates are sorted by x (then
//! z, then y), so the candidates of a bundle within an x interval are one
//! contiguous run. Bundles are stored z bundle by z bundle, y bundle by y
//! bundle, and each bundle is split into cells of `2^shift` voxels along x
//! whose offsets (`start`, cells + 1 of them) find a run's ends to the cell;
//! the kernels trim the ends to the exact interval by x. The positions
//! (`i * sx`, `j * sy`, `k * sz` in voxel units, as `voxel_pos` computes them)
//! and weights are four arrays (`soa`: all x, all y, all z, all w, each
//! [`lane_stride`]`(n)` long, zero padded), so a run can be read 8 at a
//! time from any offset.
//!
//! Memory: 16 bytes per candidate plus 4 bytes per cell; the cell width
//! grows (from 8 voxels) until the cells are at most `max(2 n, 32^3)` or one
//! per bundle, so the structure costs O(candidates), not O(voxels).
//!
//! Bricks: bundles lie on the global lattice, so the bundles that overlap a z
//! slab are one contiguous range of the whole volume's arrays
//! ([`Candidates::brick`]); a query of the slab's core reads exactly the
//! runs, in the same order, that it reads in the whole volume.

use crate::grid::lane_stride;
use crate::Params;
use rayon::prelude::*;

/// Rows per bundle along y and along z (`CAND_BUNDLE` in pss_math.h).
pub const BUNDLE: i32 = 2;
/// log2 of the smallest cell width along x.
pub const MIN_SHIFT: i32 = 3;

/// The compacted candidates of a volume or of one z slab of it.
#[derive(Clone, Debug, Default)]
pub struct Candidates {
    /// log2 of the cell width along x (voxels).
    pub shift: i32,
    /// Cells along x per bundle, bundles along y, bundles along z (here).
    pub cells: [i32; 3],
    /// The first z bundle held (global index; 0 for a whole volume).
    pub first_bz: i32,
    /// `cells + 1` offsets into the arrays, cell by cell.
    pub start: Vec<u32>,
    /// x, y, z, w of the candidates, each array `stride` long.
    pub soa: Vec<f32>,
    /// Length of each array of `soa`: [`lane_stride`] of the count.
    pub stride: usize,
}

/// Cells along x, bundles along y and z of a `dims` volume with cells of `2^shift`.
fn cell_dims(dims: [i32; 3], shift: i32) -> [i32; 3] {
    [
        ((dims[0] - 1) >> shift) + 1,
        (dims[1] + BUNDLE - 1) / BUNDLE,
        (dims[2] + BUNDLE - 1) / BUNDLE,
    ]
}

impl Candidates {
    /// The candidates of the weight volume `w` (`p.dims` its size, `p.dims[3]`
    /// = 0: a whole volume), positions in `p.spacing`.
    pub fn build(w: &[f32], p: &Params) -> Candidates {
        let dims = [p.dims[0], p.dims[1], p.dims[2]].map(|d| d.max(1));
        let [nx, ny, nz] = dims.map(|d| d as usize);
        assert_eq!(w.len(), nx * ny * nz, "weights of {dims:?} voxels");
        let n = w.par_iter().filter(|&&x| x > 0.0).count();
        let cap = (2 * n).max(32 * 32 * 32) as u64;
        let mut shift = MIN_SHIFT;
        let count = |s: i32| {
            cell_dims(dims, s)
                .iter()
                .map(|&c| c as u64)
                .product::<u64>()
        };
        while count(shift) > cap && (nx - 1) >> shift > 0 {
            shift += 1;
        }
        let cells = cell_dims(dims, shift);
        let (cx, cy) = (cells[0] as usize, cells[1] as usize);
        let sp = [p.spacing[0], p.spacing[1], p.spacing[2]];
        let b = BUNDLE as usize;
        // one z bundle at a time: its candidates and its cells' counts
        let parts: Vec<(Vec<[f32; 4]>, Vec<u32>)> = (0..cells[2] as usize)
            .into_par_iter()
            .map(|bz| {
                let mut pts = Vec::new();
                let mut counts = vec![0u32; cx * cy];
                for by in 0..cy {
                    for i in 0..nx {
                        for k in bz * b..(bz * b + b).min(nz) {
                            for j in by * b..(by * b + b).min(ny) {
                                let wi = w[(k * ny + j) * nx + i];
                                if wi > 0.0 {
                                    // exactly the kernels' voxel_pos
                                    pts.push([
                                        i as f32 * sp[0],
                                        j as f32 * sp[1],
                                        k as f32 * sp[2],
                                        wi,
                                    ]);
                                    counts[by * cx + (i >> shift)] += 1;
                                }
                            }
                        }
                    }
                }
                (pts, counts)
            })
            .collect();
        let stride = lane_stride(n);
        let mut soa = vec![0f32; 4 * stride];
        let mut start = Vec::with_capacity(cx * cy * cells[2] as usize + 1);
        start.push(0u32);
        let mut m = 0usize;
        for (pts, counts) in &parts {
            for c in counts {
                start.push(start.last().unwrap() + c);
            }
            for q in pts {
                for a in 0..4 {
                    soa[a * stride + m] = q[a];
                }
                m += 1;
            }
        }
        debug_assert_eq!(m, n);
        Candidates {
            shift,
            cells,
            first_bz: 0,
            start,
            soa,
            stride,
        }
    }

    /// How many candidates there are.
    pub fn len(&self) -> usize {
        self.start.last().copied().unwrap_or(0) as usize - self.start[0] as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The candidates of the z bundles that overlap the slices `slab.0 ..
    /// slab.1` (a contiguous range of these arrays, offsets rebased).
    pub fn brick(&self, slab: (usize, usize)) -> Candidates {
        let b = BUNDLE as usize;
        let first = self.first_bz as usize;
        let bz0 = (slab.0 / b).max(first);
        let bz1 = slab
            .1
            .div_ceil(b)
            .min(first + self.cells[2] as usize)
            .max(bz0);
        let per = (self.cells[0] * self.cells[1]) as usize;
        let (c0, c1) = ((bz0 - first) * per, (bz1 - first) * per);
        let (a, e) = (self.start[c0], self.start[c1]);
        let n = (e - a) as usize;
        let stride = lane_stride(n);
        let mut soa = vec![0f32; 4 * stride];
        for k in 0..4 {
            let from = k * self.stride + a as usize;
            soa[k * stride..k * stride + n].copy_from_slice(&self.soa[from..from + n]);
        }
        Candidates {
            shift: self.shift,
            cells: [self.cells[0], self.cells[1], (bz1 - bz0) as i32],
            first_bz: bz0 as i32,
            start: self.start[c0..=c1].iter().map(|s| s - a).collect(),
            soa,
            stride,
        }
    }

    /// The kernels' `int4 grid` argument: log2 of the x cell width, the
    /// arrays' stride, the first z bundle, the z bundles held.
    pub fn grid(&self) -> [i32; 4] {
        [self.shift, self.stride as i32, self.first_bz, self.cells[2]]
    }

    /// Bytes the arrays take (device and host alike).
    pub fn bytes(&self) -> usize {
        4 * (self.soa.len() + self.start.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(dims: [i32; 3]) -> Params {
        Params {
            dims: [dims[0], dims[1], dims[2], 0],
            spacing: [1.0, 1.25, 0.8, 0.0],
            rho: 4.0,
            ..Default::default()
        }
    }

    #[test]
    fn every_candidate_once_in_its_cell_sorted_by_x_and_bricks_are_ranges() {
        let dims = [37, 21, 19];
        let p = params(dims);
        let n = (dims[0] * dims[1] * dims[2]) as usize;
        let w: Vec<f32> = (0..n)
            .map(|i| {
                if (i * 7919) % 13 < 4 {
                    0.5 + (i % 5) as f32
                } else {
                    0.0
                }
            })
            .collect();
        let c = Candidates::build(&w, &p);
        assert_eq!(c.len(), w.iter().filter(|&&x| x > 0.0).count());
        let s = c.stride;
        let mut seen = vec![false; n];
        for cell in 0..c.start.len() - 1 {
            let cx = cell as i32 % c.cells[0];
            let by = (cell as i32 / c.cells[0]) % c.cells[1];
            let bz = cell as i32 / (c.cells[0] * c.cells[1]);
            let mut last_x = -1.0;
            for m in c.start[cell] as usize..c.start[cell + 1] as usize {
                let i = c.soa[m].round() as i32;
                let j = (c.soa[s + m] / 1.25).round() as i32;
                let k = (c.soa[2 * s + m] / 0.8).round() as i32;
                assert_eq!((i >> c.shift, j / BUNDLE, k / BUNDLE), (cx, by, bz));
                assert!(c.soa[m] >= last_x, "sorted by x within the bundle");
                last_x = c.soa[m];
                let idx = ((k * dims[1] + j) * dims[0] + i) as usize;
                assert_eq!(c.soa[3 * s + m], w[idx]);
                assert!(!seen[idx]);
                seen[idx] = true;
            }
        }
        let b = c.brick((5, 12));
        assert_eq!((b.first_bz, b.cells[2]), (2, 4));
        let a = c.start[(2 * c.cells[0] * c.cells[1]) as usize] as usize;
        for m in 0..b.len() {
            for k in 0..4 {
                assert_eq!(b.soa[k * b.stride + m], c.soa[k * s + a + m]);
            }
        }
        // a brick of a brick is a brick of the whole
        let bb = b.brick((6, 9));
        let cb = c.brick((6, 9));
        assert_eq!(
            (bb.first_bz, bb.cells, &bb.start),
            (cb.first_bz, cb.cells, &cb.start)
        );
        assert_eq!(bb.soa, cb.soa);
    }

    #[test]
    fn cells_are_capped_by_the_candidates() {
        let dims = [300, 200, 100];
        let p = params(dims);
        let mut w = vec![0f32; 300 * 200 * 100];
        w[12345] = 1.0;
        let c = Candidates::build(&w, &p);
        assert!(
            c.start.len() - 1 <= (32 * 32 * 32usize).max((100 / 2) * (200 / 2)),
            "{} cells",
            c.start.len() - 1
        );
        assert_eq!(c.len(), 1);
    }
}
