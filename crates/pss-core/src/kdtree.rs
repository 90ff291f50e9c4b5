//! A static k-d tree for the k nearest neighbours of every point of a
//! cloud, whose cost follows the number of points and not how their density
//! varies: a grid of fixed cells searched ring by ring took 26 s on a
//! 216,000-point lidar sweep whose density falls as 1/r^2 from the scanner
//! (full cells near it, 64 rings of empty ones far out), against 0.2 s here.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Ranges of at most this many points are leaves, searched point by point.
const LEAF: usize = 8;

/// The tree over `pos`: `idx` holds the point indices so that every range
/// `lo..hi` of a node has its median (by the node's axis) at `(lo + hi) / 2`,
/// the smaller ones before it and the larger after; `axis[mid]` is the axis
/// the node at `mid` splits.
pub struct KdTree<'a> {
    pos: &'a [[f32; 3]],
    idx: Vec<u32>,
    axis: Vec<u8>,
}

/// A candidate neighbour, ordered by squared distance then index (the
/// order [`KdTree::nearest`] returns them in).
#[derive(Clone, Copy, PartialEq)]
struct Cand(f32, u32);

impl Eq for Cand {}

impl Ord for Cand {
    fn cmp(&self, o: &Self) -> Ordering {
        self.0.total_cmp(&o.0).then(self.1.cmp(&o.1))
    }
}

impl PartialOrd for Cand {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

fn dist2(p: &[f32; 3], q: &[f32; 3]) -> f32 {
    (0..3).map(|a| (q[a] - p[a]).powi(2)).sum::<f32>()
}

impl<'a> KdTree<'a> {
    /// Builds the tree (each range split along its box's longest side).
    pub fn new(pos: &'a [[f32; 3]]) -> Self {
        let mut t = KdTree {
            pos,
            idx: (0..pos.len() as u32).collect(),
            axis: vec![0; pos.len()],
        };
        t.build(0, pos.len());
        t
    }

    fn build(&mut self, lo: usize, hi: usize) {
        if hi - lo <= LEAF {
            return;
        }
        let (mut min, mut max) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for &i in &self.idx[lo..hi] {
            let p = self.pos[i as usize];
            for a in 0..3 {
                min[a] = min[a].min(p[a]);
                max[a] = max[a].max(p[a]);
            }
        }
        let a = (0..3)
            .max_by(|&x, &y| (max[x] - min[x]).total_cmp(&(max[y] - min[y])))
            .unwrap_or(0);
        let mid = (lo + hi) / 2;
        let pos = self.pos;
        self.idx[lo..hi].select_nth_unstable_by(mid - lo, |&i, &j| {
            pos[i as usize][a].total_cmp(&pos[j as usize][a])
        });
        self.axis[mid] = a as u8;
        self.build(lo, mid);
        self.build(mid + 1, hi);
    }

    /// The `k` points nearest `p` other than `skip` (fewer when the cloud
    /// holds fewer), nearest first; ties by index.
    pub fn nearest(&self, p: &[f32; 3], k: usize, skip: u32) -> Vec<u32> {
        let mut heap = BinaryHeap::with_capacity(k + 1);
        if k > 0 {
            self.search(0, self.idx.len(), p, k, skip, &mut heap);
        }
        heap.into_sorted_vec().into_iter().map(|c| c.1).collect()
    }

    /// Calls `f` with every point closer to `p` than `r` (the squared
    /// distances compared), in no particular order.
    pub fn within(&self, p: &[f32; 3], r: f32, mut f: impl FnMut(u32)) {
        self.visit(0, self.idx.len(), p, r * r, &mut f);
    }

    fn visit(&self, lo: usize, hi: usize, p: &[f32; 3], r2: f32, f: &mut impl FnMut(u32)) {
        if hi - lo <= LEAF {
            for &j in &self.idx[lo..hi] {
                if dist2(p, &self.pos[j as usize]) < r2 {
                    f(j);
                }
            }
            return;
        }
        let mid = (lo + hi) / 2;
        let j = self.idx[mid];
        if dist2(p, &self.pos[j as usize]) < r2 {
            f(j);
        }
        let a = self.axis[mid] as usize;
        let diff = p[a] - self.pos[j as usize][a];
        // the points before `mid` lie at or below the split, those after at
        // or above it
        if diff <= 0.0 || diff * diff < r2 {
            self.visit(lo, mid, p, r2, f);
        }
        if diff >= 0.0 || diff * diff < r2 {
            self.visit(mid + 1, hi, p, r2, f);
        }
    }

    fn offer(&self, j: u32, p: &[f32; 3], k: usize, skip: u32, heap: &mut BinaryHeap<Cand>) {
        if j == skip {
            return;
        }
        let c = Cand(dist2(p, &self.pos[j as usize]), j);
        if heap.len() < k {
            heap.push(c);
        } else if heap.peek().is_some_and(|w| c < *w) {
            heap.pop();
            heap.push(c);
        }
    }

    fn search(
        &self,
        lo: usize,
        hi: usize,
        p: &[f32; 3],
        k: usize,
        skip: u32,
        heap: &mut BinaryHeap<Cand>,
    ) {
        if hi - lo <= LEAF {
            for &j in &self.idx[lo..hi] {
                self.offer(j, p, k, skip, heap);
            }
            return;
        }
        let mid = (lo + hi) / 2;
        let j = self.idx[mid];
        self.offer(j, p, k, skip, heap);
        let a = self.axis[mid] as usize;
        let diff = p[a] - self.pos[j as usize][a];
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(near.0, near.1, p, k, skip, heap);
        // a point beyond the split plane is at least |diff| away (the
        // rounded squares are monotonic): at a tie it may still win by index
        if heap.len() < k || heap.peek().is_some_and(|w| diff * diff <= w.0) {
            self.search(far.0, far.1, p, k, skip, heap);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_matches_brute_force() {
        let mut pos: Vec<[f32; 3]> = (0..343)
            .map(|i| [(i % 7) as f32, ((i / 7) % 7) as f32, (i / 49) as f32 * 0.5])
            .collect();
        pos.extend_from_slice(&[[3.0, 3.0, 1.5]; 5]);
        pos.push([1e6, 0.0, 0.0]);
        let t = KdTree::new(&pos);
        for p in pos.iter().step_by(7) {
            for r in [0.0, 0.5, 1.0, 1.01, 2.3, 10.0] {
                let mut got = Vec::new();
                t.within(p, r, |j| got.push(j));
                got.sort();
                let want: Vec<u32> = (0..pos.len() as u32)
                    .filter(|&j| dist2(p, &pos[j as usize]) < r * r)
                    .collect();
                assert_eq!(got, want, "{p:?} r {r}");
            }
        }
    }

    #[test]
    fn nearest_matches_brute_force_with_ties_and_repeats() {
        // a lattice (many equal distances), repeated points and a far one
        let mut pos: Vec<[f32; 3]> = (0..343)
            .map(|i| [(i % 7) as f32, ((i / 7) % 7) as f32, (i / 49) as f32])
            .collect();
        pos.extend_from_slice(&[[3.0, 3.0, 3.0]; 5]);
        pos.push([1e6, 0.0, 0.0]);
        let t = KdTree::new(&pos);
        for (i, p) in pos.iter().enumerate() {
            for k in [0, 1, 8, 30] {
                let mut all: Vec<Cand> = (0..pos.len() as u32)
                    .filter(|&j| j as usize != i)
                    .map(|j| Cand(dist2(p, &pos[j as usize]), j))
                    .collect();
                all.sort();
                let want: Vec<u32> = all.iter().take(k).map(|c| c.1).collect();
                assert_eq!(t.nearest(p, k, i as u32), want, "point {i}, k {k}");
            }
        }
    }
}
