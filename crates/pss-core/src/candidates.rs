//! Compacted candidates: the voxels with a weight (> 0, the kernels'
//! neighbours), sorted into cells, so that the volume kernels read the
//! neighbours of a ball 8 at a time instead of every voxel of its box.
//!
//! Layout. Rows of voxels (fixed y and z) are grouped into bundles of
//! [`BY`] x [`BZ`] rows; a bundle's candidates are sorted by x (then
//! z, then y), so the candidates of a bundle within an x interval are one
//! contiguous run. Bundles are stored z bundle by z bundle, y bundle by y
//! bundle, and each bundle is split into cells of `2^shift` voxels along x
//! (8, or 16 when 8 would make more cells than twice the candidates), each
//! cell 3 words in `cells`: the offset of its first candidate, then 8 bytes
//! (little-endian in 2 words): how many of its candidates lie in its first
//! 1, 2, .. 8 eighths along x. So the ends of a run come from two cells,
//! exact to the voxel (shift 3) or to 2 voxels (shift 4). The positions
//! (`i * sx`, `j * sy`, `k * sz` in voxel units, as `voxel_pos` computes them)
//! and weights are four arrays (`soa`: all x, all y, all z, all w, each
//! [`lane_stride`]`(n)` long, zero padded), so a run can be read 8 at a
//! time from any offset.
//!
//! Memory: 16 bytes per candidate plus 12 bytes per cell, at most one cell
//! per 64 voxels and, when there are few candidates, one per 128: 0.1 to 0.2
//! bytes per voxel where the dense weight volume takes 4, so the structure
//! follows the candidates (1.7 MB of cells and 2.6 MB of candidates for the
//! MNI brain at iso 90, against 35 MB of weights).
//!
//! Bricks: bundles lie on the global lattice, so the bundles that overlap a z
//! slab are one contiguous range of the whole volume's arrays
//! ([`Candidates::brick`]); a query of the slab's core reads exactly the
//! runs, in the same order, that it reads in the whole volume.

use crate::grid::lane_stride;
use crate::Params;
use rayon::prelude::*;

/// Rows per bundle along y (`CAND_BY` in pss_math.h).
pub const BY: i32 = 4;
/// Rows per bundle along z (`CAND_BZ` in pss_math.h).
pub const BZ: i32 = 2;
// a bundle's rows are numbered in 8 bits (CandidatesBuilder::add)
const _: () = assert!(BY * BZ <= 256);
/// log2 of the cell width along x: 8 voxels, or 16 when there are few candidates.
pub const MIN_SHIFT: i32 = 3;
pub const MAX_SHIFT: i32 = 4;
/// Words per cell in [`Candidates::cells`].
pub const CELL_WORDS: usize = 3;

/// The compacted candidates of a volume or of one z slab of it.
#[derive(Clone, Debug, Default)]
pub struct Candidates {
    /// log2 of the cell width along x (voxels).
    pub shift: i32,
    /// Cells along x per bundle, bundles along y, bundles along z (here).
    pub dims: [i32; 3],
    /// The first z bundle held (global index; 0 for a whole volume).
    pub first_bz: i32,
    /// [`CELL_WORDS`] words per cell (the offset of its first candidate and
    /// its eighths' counts as bytes), then the count of candidates.
    pub cells: Vec<u32>,
    /// x, y, z, w of the candidates, each array `stride` long.
    pub soa: Vec<f32>,
    /// Length of each array of `soa`: [`lane_stride`] of the count.
    pub stride: usize,
}

/// Cells along x, bundles along y and z of a `dims` volume with cells of `2^shift`.
fn cell_dims(dims: [i32; 3], shift: i32) -> [i32; 3] {
    [
        ((dims[0] - 1) >> shift) + 1,
        (dims[1] + BY - 1) / BY,
        (dims[2] + BZ - 1) / BZ,
    ]
}

impl Candidates {
    /// The candidates of the weight volume `w` (`p.dims` its size, `p.dims[3]`
    /// = 0: a whole volume), positions in `p.spacing`.
    pub fn build(w: &[f32], p: &Params) -> Candidates {
        let mut b = CandidatesBuilder::new(p);
        b.add(w, 0, b.nz);
        b.finish()
    }

    /// The offset of cell `c`'s first candidate (`c` may be the cell count).
    fn offset(&self, c: usize) -> u32 {
        self.cells[CELL_WORDS * c]
    }

    /// How many candidates there are in the first `1 + e` eighths of cell `c`.
    pub fn eighths(&self, c: usize, e: usize) -> u32 {
        let w = self.cells[CELL_WORDS * c + 1 + e / 4];
        w.to_le_bytes()[e % 4] as u32
    }

    /// How many candidates there are.
    pub fn len(&self) -> usize {
        (self.cells.last().copied().unwrap_or(0) - self.cells[0]) as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The candidates of the z bundles that overlap the slices `slab.0 ..
    /// slab.1` (a contiguous range of these arrays, offsets rebased).
    pub fn brick(&self, slab: (usize, usize)) -> Candidates {
        let b = BZ as usize;
        let first = self.first_bz as usize;
        let bz0 = (slab.0 / b).max(first);
        let bz1 = slab
            .1
            .div_ceil(b)
            .min(first + self.dims[2] as usize)
            .max(bz0);
        let per = (self.dims[0] * self.dims[1]) as usize;
        let (c0, c1) = ((bz0 - first) * per, (bz1 - first) * per);
        let (a, e) = (self.offset(c0), self.offset(c1));
        let n = (e - a) as usize;
        let stride = lane_stride(n);
        let mut soa = vec![0f32; 4 * stride];
        for k in 0..4 {
            let from = k * self.stride + a as usize;
            soa[k * stride..k * stride + n].copy_from_slice(&self.soa[from..from + n]);
        }
        let mut cells = self.cells[CELL_WORDS * c0..=CELL_WORDS * c1].to_vec();
        for c in 0..=c1 - c0 {
            cells[CELL_WORDS * c] -= a;
        }
        Candidates {
            shift: self.shift,
            dims: [self.dims[0], self.dims[1], (bz1 - bz0) as i32],
            first_bz: bz0 as i32,
            cells,
            soa,
            stride,
        }
    }

    /// The kernels' `int4 grid` argument: log2 of the x cell width, the
    /// arrays' stride, the first z bundle, the z bundles held.
    pub fn grid(&self) -> [i32; 4] {
        [self.shift, self.stride as i32, self.first_bz, self.dims[2]]
    }

    /// Bytes the arrays take (device and host alike).
    pub fn bytes(&self) -> usize {
        4 * (self.soa.len() + self.cells.len())
    }
}

/// One z bundle's candidates (x, y, z, w), their x indices, and where each
/// y bundle's run starts.
type ZBundle = (Vec<[f32; 4]>, Vec<u32>, Vec<u32>);

/// Builds [`Candidates`] from weights handed over slab by slab, in z order
/// (so that no weight volume of the whole needs to exist): the same arrays,
/// bit for bit, as [`Candidates::build`] on the whole volume's weights.
pub struct CandidatesBuilder {
    dims: [i32; 3],
    nz: usize,
    sp: [f32; 3],
    /// Per z bundle: its candidates (x, y, z, w), their x indices, and where
    /// each y bundle's run starts (`cy + 1` offsets).
    parts: Vec<ZBundle>,
    /// Slices handed over so far.
    done: usize,
    /// The first z bundle held: the bundles skipped before any was handed
    /// over are not stored ([`Self::skip`]).
    first_bz: usize,
}

impl CandidatesBuilder {
    /// For a volume of `p.dims` voxels with spacing `p.spacing`.
    pub fn new(p: &Params) -> CandidatesBuilder {
        let dims = [p.dims[0], p.dims[1], p.dims[2]].map(|d| d.max(1));
        assert!(dims[0] <= 1 << 30, "x index fits the kernels' float bounds");
        CandidatesBuilder {
            dims,
            nz: dims[2] as usize,
            sp: [p.spacing[0], p.spacing[1], p.spacing[2]],
            parts: Vec::new(),
            done: 0,
            first_bz: 0,
        }
    }

    /// Candidates so far.
    pub fn len(&self) -> usize {
        self.parts.iter().map(|p| p.0.len()).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Hands over the weights `w` of the slices `k0 .. k1`: `k0` is the
    /// count handed over so far, and `k1` is a multiple of [`BZ`] or the
    /// last slice (a slab holds whole z bundles).
    pub fn add(&mut self, w: &[f32], k0: usize, k1: usize) {
        let [nx, ny, nz] = self.dims.map(|d| d as usize);
        let bz_ = BZ as usize;
        assert!(
            k0 == self.done && k0 <= k1 && k1 <= nz,
            "slices {k0}..{k1} after {}",
            self.done
        );
        assert!(
            k1.is_multiple_of(bz_) || k1 == nz,
            "slices {k0}..{k1} end inside a z bundle"
        );
        assert_eq!(w.len(), nx * ny * (k1 - k0), "weights of slices {k0}..{k1}");
        let sp = self.sp;
        let by_ = BY as usize;
        let cy = ny.div_ceil(by_);
        let parts: Vec<_> = (k0 / bz_..k1.div_ceil(bz_))
            .into_par_iter()
            .map(|bz| {
                let mut pts = Vec::new();
                let mut ix = Vec::new();
                let mut rows = Vec::with_capacity(cy + 1);
                // the bundle's candidates in the order x, then z, then y:
                // its rows scanned along x (contiguous), then sorted by
                // that key (unique)
                let mut found: Vec<(u64, f32)> = Vec::new();
                for by in 0..cy {
                    rows.push(pts.len() as u32);
                    found.clear();
                    for k in bz * bz_..(bz * bz_ + bz_).min(nz) {
                        for j in by * by_..(by * by_ + by_).min(ny) {
                            let at = ((k - k0) * ny + j) * nx;
                            let sub = ((k - bz * bz_) * by_ + (j - by * by_)) as u64;
                            for (i, &wi) in w[at..at + nx].iter().enumerate() {
                                if wi > 0.0 {
                                    found.push(((i as u64) << 8 | sub, wi));
                                }
                            }
                        }
                    }
                    found.sort_unstable_by_key(|f| f.0);
                    for &(key, wi) in &found {
                        let (i, sub) = ((key >> 8) as usize, (key & 255) as usize);
                        let (k, j) = (bz * bz_ + sub / by_, by * by_ + sub % by_);
                        // exactly the kernels' voxel_pos
                        pts.push([i as f32 * sp[0], j as f32 * sp[1], k as f32 * sp[2], wi]);
                        ix.push(i as u32);
                    }
                }
                rows.push(pts.len() as u32);
                (pts, ix, rows)
            })
            .collect();
        self.parts.extend(parts);
        self.done = k1;
    }

    /// Hands over the slices `done .. k1` as holding no candidate (slices
    /// that no sample reaches), without weights; `k1` as in [`Self::add`].
    /// Skipped before anything was handed over, they are not held at all:
    /// the candidates start at that z bundle (`Candidates::first_bz`), so a
    /// placed slab's structure follows the slab, not the whole volume.
    pub fn skip(&mut self, k1: usize) {
        let [_, ny, nz] = self.dims.map(|d| d as usize);
        let bz_ = BZ as usize;
        assert!(
            self.done <= k1 && k1 <= nz && (k1.is_multiple_of(bz_) || k1 == nz),
            "skipping to slice {k1} after {}",
            self.done
        );
        if self.parts.is_empty() {
            self.first_bz = k1.div_ceil(bz_);
        } else {
            let cy = ny.div_ceil(BY as usize);
            for _ in self.done / bz_..k1.div_ceil(bz_) {
                self.parts.push((Vec::new(), Vec::new(), vec![0; cy + 1]));
            }
        }
        self.done = k1;
    }

    /// The candidates of every slice handed over (all of the volume's).
    pub fn finish(self) -> Candidates {
        assert_eq!(self.done, self.nz, "every slice handed over");
        let dims = self.dims;
        let n = self.len();
        let cap = (2 * n).max(32 * 32 * 32) as u64;
        let held = self.parts.len() as u64;
        let count = |s: i32| {
            let c = cell_dims(dims, s);
            c[0] as u64 * c[1] as u64 * held
        };
        let shift = if count(MIN_SHIFT) > cap {
            MAX_SHIFT
        } else {
            MIN_SHIFT
        };
        let mut cd = cell_dims(dims, shift);
        cd[2] = self.parts.len() as i32;
        let (cx, cy) = (cd[0] as usize, cd[1] as usize);
        let sub = shift - 3; // an eighth of a cell is 2^sub voxels
                             // each z bundle's cells' counts per eighth
        let counts: Vec<Vec<[u32; 8]>> = self
            .parts
            .par_iter()
            .map(|(_, ix, rows)| {
                let mut counts = vec![[0u32; 8]; cx * cy];
                for by in 0..cy {
                    for &i in &ix[rows[by] as usize..rows[by + 1] as usize] {
                        counts[by * cx + (i >> shift) as usize][((i >> sub) & 7) as usize] += 1;
                    }
                }
                counts
            })
            .collect();
        let stride = lane_stride(n);
        let mut soa = vec![0f32; 4 * stride];
        let mut cells = Vec::with_capacity(CELL_WORDS * cx * cy * cd[2] as usize + 1);
        let mut m = 0usize;
        let mut at = 0u32;
        for ((pts, _, _), counts) in self.parts.iter().zip(&counts) {
            for c in counts {
                // the eighths' counts, inclusive prefix sums, as bytes
                let mut b = [0u8; 8];
                let mut acc = 0u32;
                for e in 0..8 {
                    acc += c[e];
                    b[e] = u8::try_from(acc).expect("at most 8 x 16 candidates per cell");
                }
                cells.push(at);
                cells.push(u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
                cells.push(u32::from_le_bytes([b[4], b[5], b[6], b[7]]));
                at += acc;
            }
            for q in pts {
                for a in 0..4 {
                    soa[a * stride + m] = q[a];
                }
                m += 1;
            }
        }
        cells.push(at);
        debug_assert_eq!(m, n);
        Candidates {
            shift,
            dims: cd,
            first_bz: self.first_bz as i32,
            cells,
            soa,
            stride,
        }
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
        let ncell = (c.cells.len() - 1) / CELL_WORDS;
        for cell in 0..ncell {
            let cx = cell as i32 % c.dims[0];
            let by = (cell as i32 / c.dims[0]) % c.dims[1];
            let bz = cell as i32 / (c.dims[0] * c.dims[1]);
            let mut last_x = -1.0;
            let (a, e) = (c.offset(cell) as usize, c.offset(cell + 1) as usize);
            assert_eq!(c.eighths(cell, 7) as usize, e - a);
            for m in a..e {
                let i = c.soa[m].round() as i32;
                let j = (c.soa[s + m] / 1.25).round() as i32;
                let k = (c.soa[2 * s + m] / 0.8).round() as i32;
                assert_eq!((i >> c.shift, j / BY, k / BZ), (cx, by, bz));
                // the eighths' counts place it
                let eighth = ((i >> (c.shift - 3)) & 7) as usize;
                let before = if eighth == 0 {
                    0
                } else {
                    c.eighths(cell, eighth - 1)
                };
                assert!((m - a) as u32 >= before && ((m - a) as u32) < c.eighths(cell, eighth));
                assert!(c.soa[m] >= last_x, "sorted by x within the bundle");
                last_x = c.soa[m];
                let idx = ((k * dims[1] + j) * dims[0] + i) as usize;
                assert_eq!(c.soa[3 * s + m], w[idx]);
                assert!(!seen[idx]);
                seen[idx] = true;
            }
        }
        let b = c.brick((5, 12));
        assert_eq!((b.first_bz, b.dims[2]), (2, 4));
        let a = c.offset((2 * c.dims[0] * c.dims[1]) as usize) as usize;
        for m in 0..b.len() {
            for k in 0..4 {
                assert_eq!(b.soa[k * b.stride + m], c.soa[k * s + a + m]);
            }
        }
        // a brick of a brick is a brick of the whole
        let bb = b.brick((6, 9));
        let cb = c.brick((6, 9));
        assert_eq!(
            (bb.first_bz, bb.dims, &bb.cells),
            (cb.first_bz, cb.dims, &cb.cells)
        );
        assert_eq!(bb.soa, cb.soa);
    }

    /// Weights handed over in slabs of whole z bundles (uneven, the last
    /// one ending at the volume's end) give the arrays of the whole, bit for
    /// bit, for both cell widths.
    #[test]
    fn slab_by_slab_is_the_whole() {
        let mut shifts = Vec::new();
        for (dims, every) in [([37, 21, 19], 3), ([1024, 64, 40], 997)] {
            let p = params(dims);
            let n = (dims[0] * dims[1] * dims[2]) as usize;
            let w: Vec<f32> = (0..n)
                .map(|i| {
                    if (i * 7919) % every == 0 {
                        0.25 + (i % 7) as f32
                    } else {
                        0.0
                    }
                })
                .collect();
            let whole = Candidates::build(&w, &p);
            let plane = (dims[0] * dims[1]) as usize;
            let mut b = CandidatesBuilder::new(&p);
            let mut k = 0;
            for step in [4usize, 2, 6].iter().cycle() {
                let end = (k + step).min(dims[2] as usize);
                b.add(&w[k * plane..end * plane], k, end);
                k = end;
                if k == dims[2] as usize {
                    break;
                }
            }
            let parts = b.finish();
            assert_eq!(
                (parts.shift, parts.dims, parts.stride),
                (whole.shift, whole.dims, whole.stride)
            );
            assert_eq!(parts.cells, whole.cells);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&parts.soa), bits(&whole.soa));
            shifts.push(whole.shift);
        }
        assert_eq!(shifts, [MIN_SHIFT, MAX_SHIFT]);
    }

    #[test]
    fn few_candidates_make_wider_cells() {
        let dims = [300, 200, 100];
        let p = params(dims);
        let mut w = vec![0f32; 300 * 200 * 100];
        w[12345] = 1.0;
        let c = Candidates::build(&w, &p);
        assert_eq!(c.shift, MAX_SHIFT, "few candidates: cells of 16 voxels");
        assert_eq!((c.cells.len() - 1) / CELL_WORDS, 19 * 50 * 50);
        assert_eq!(c.len(), 1);
    }
}
