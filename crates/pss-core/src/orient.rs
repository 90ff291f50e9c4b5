//! Consistent normal orientation over a cloud (Hoppe et al. 1992): the
//! `k` nearest neighbours of every point form a graph, its minimum spanning
//! tree under the cost `1 - |n_i . n_j|` is walked from the topmost point
//! (whose normal is turned to +Z, out of the box), and each normal is flipped
//! to agree with its parent's. Unlike "away from the centroid", this orients
//! the inner sides of legs, handles and concave parts consistently, which a
//! signed implicit function (`pss::meshing::implicit_mesh`) needs.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// The `k` nearest other points of every point (fewer when the cloud is
/// smaller), nearest first (ties by index), by a k-d tree
/// ([`crate::kdtree::KdTree`]).
pub fn knn(pos: &[[f32; 3]], k: usize) -> Vec<Vec<u32>> {
    use rayon::prelude::*;
    let tree = crate::kdtree::KdTree::new(pos);
    let k = k.min(pos.len().saturating_sub(1));
    pos.par_iter()
        .enumerate()
        .map(|(i, p)| tree.nearest(p, k, i as u32))
        .collect()
}

#[derive(PartialEq)]
struct Edge {
    cost: f32,
    to: u32,
    from: u32,
}

impl Eq for Edge {}

impl Ord for Edge {
    fn cmp(&self, o: &Self) -> Ordering {
        // a min-heap on the cost; ties by index, so the walk is deterministic
        o.cost
            .total_cmp(&self.cost)
            .then(o.to.cmp(&self.to))
            .then(o.from.cmp(&self.from))
    }
}

impl PartialOrd for Edge {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// Flips normals so that neighbours agree: Prim's minimum spanning tree of
/// the symmetric `k`-nearest-neighbour graph, from the topmost point of each
/// connected part (its normal turned to +Z). Zero normals (no fit) take
/// their parent's orientation and stay zero. Returns how many were flipped.
pub fn orient_normals(pos: &[[f32; 3]], nrm: &mut [[f32; 3]], neighbours: &[Vec<u32>]) -> usize {
    let n = pos.len();
    // symmetric adjacency
    let mut adj: Vec<Vec<u32>> = neighbours.to_vec();
    for (i, nb) in neighbours.iter().enumerate() {
        for &j in nb {
            adj[j as usize].push(i as u32);
        }
    }
    for a in &mut adj {
        a.sort_unstable();
        a.dedup();
    }
    let dot = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let mut done = vec![false; n];
    let mut flipped = 0;
    // parts seeded from the topmost point not yet reached
    let mut by_z: Vec<u32> = (0..n as u32).collect();
    by_z.sort_by(|&a, &b| {
        pos[b as usize][2]
            .total_cmp(&pos[a as usize][2])
            .then(a.cmp(&b))
    });
    let mut heap = BinaryHeap::new();
    for &seed in &by_z {
        if done[seed as usize] {
            continue;
        }
        let s = seed as usize;
        if nrm[s][2] < 0.0 {
            nrm[s] = nrm[s].map(|x| -x);
            flipped += 1;
        }
        done[s] = true;
        let push = |heap: &mut BinaryHeap<Edge>, i: u32, nrm: &[[f32; 3]], done: &[bool]| {
            for &j in &adj[i as usize] {
                if !done[j as usize] {
                    let c = 1.0 - dot(nrm[i as usize], nrm[j as usize]).abs();
                    heap.push(Edge {
                        cost: c,
                        to: j,
                        from: i,
                    });
                }
            }
        };
        push(&mut heap, seed, nrm, &done);
        while let Some(Edge { to, from, .. }) = heap.pop() {
            let (t, f) = (to as usize, from as usize);
            if done[t] {
                continue;
            }
            done[t] = true;
            if dot(nrm[f], nrm[t]) < 0.0 {
                nrm[t] = nrm[t].map(|x| -x);
                flipped += 1;
            }
            push(&mut heap, to, nrm, &done);
        }
    }
    flipped
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A torus (a non-convex, genus-1 cloud) with randomly flipped normals:
    /// after orientation every normal points out of the tube, where "away
    /// from the centroid" points into it on the inner half.
    #[test]
    fn a_torus_with_random_signs_comes_out_consistent() {
        let (big, small) = (3.0f32, 1.0f32);
        let (mut pos, mut nrm) = (Vec::new(), Vec::new());
        let mut seed = 11u32;
        for a in 0..120 {
            for b in 0..40 {
                let (u, v) = (
                    a as f32 / 120.0 * std::f32::consts::TAU,
                    b as f32 / 40.0 * std::f32::consts::TAU,
                );
                let c = [u.cos(), u.sin(), 0.0];
                let n = [v.cos() * c[0], v.cos() * c[1], v.sin()];
                pos.push([
                    big * c[0] + small * n[0],
                    big * c[1] + small * n[1],
                    small * n[2],
                ]);
                seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
                let s = if seed >> 31 == 1 { -1.0 } else { 1.0 };
                nrm.push(n.map(|x| x * s));
            }
        }
        let nb = knn(&pos, 8);
        assert!(nb.iter().all(|v| v.len() == 8));
        // the nearest neighbours of a point are the grid's neighbours on the torus
        let flipped = orient_normals(&pos, &mut nrm, &nb);
        assert!(flipped > 1000, "{flipped}");
        for (p, n) in pos.iter().zip(&nrm) {
            let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
            let out = [p[0] - big * p[0] / r, p[1] - big * p[1] / r, p[2]];
            let d = out[0] * n[0] + out[1] * n[1] + out[2] * n[2];
            assert!(d > 0.0, "normal {n:?} at {p:?} points into the tube");
        }
    }

    #[test]
    fn knn_matches_brute_force() {
        let mut pos = Vec::new();
        let mut s = 5u32;
        for _ in 0..500 {
            let mut c = [0f32; 3];
            for x in &mut c {
                s = s.wrapping_mul(1664525).wrapping_add(1013904223);
                *x = (s >> 8) as f32 / (1u32 << 24) as f32 * 10.0;
            }
            pos.push(c);
        }
        let nb = knn(&pos, 6);
        for (i, p) in pos.iter().enumerate() {
            let mut d: Vec<(f32, u32)> = pos
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(j, q)| ((0..3).map(|a| (q[a] - p[a]).powi(2)).sum::<f32>(), j as u32))
                .collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let want: Vec<u32> = d.iter().take(6).map(|x| x.1).collect();
            assert_eq!(nb[i], want, "point {i}");
        }
    }
}
