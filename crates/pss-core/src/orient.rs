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

/// Fewest samples of a part that may enclose others in [`nest_parts`]: a
/// closed surface around another holds many more.
pub const MIN_ENCLOSER: usize = 200;

/// Directions of the rays [`nest_parts`] casts from a part to find what
/// encloses it: the 6 axes and the 8 diagonals.
pub const NEST_DIRS: usize = 14;

/// Rays of the [`NEST_DIRS`] that must meet a part for it to enclose a
/// point: all but one, so that one ray through a hole in a scanned shell
/// does not open it.
pub const NEST_HITS: usize = NEST_DIRS - 1;

/// Turns the normals of parts nested inside others an odd number of times
/// (the even-odd rule): [`orient_normals`] turns every connected part of the
/// neighbour graph out of its own top, so a cavity's wall (the inner sphere
/// of a hollow ball, a pipe's inner wall when apart from the outer) faced
/// out of the cavity, into the material. A signed field between two such
/// walls changes sign half way and the implicit mesher drew a third surface
/// there (two spheres 8 spacings apart: 3 components). A part encloses
/// another when [`NEST_HITS`] of [`NEST_DIRS`] rays from the other's sample
/// nearest its centroid pass within `2 spacing` of its samples, beyond that
/// distance from the start. Parts of fewer than [`MIN_ENCLOSER`] samples
/// enclose nothing.
pub fn nest_parts(
    pos: &[[f32; 3]],
    nrm: &mut [[f32; 3]],
    neighbours: &[Vec<u32>],
    spacing: &[f32],
) -> Nesting {
    use rayon::prelude::*;
    let n = pos.len();
    // the connected parts of the symmetric graph
    let mut sets = crate::union_find::UnionFind::new(n);
    for (i, nb) in neighbours.iter().enumerate() {
        for &j in nb {
            sets.union(i, j as usize);
        }
    }
    let mut parts: std::collections::BTreeMap<u32, Vec<u32>> = Default::default();
    for (i, r) in sets.names().into_iter().enumerate() {
        parts.entry(r).or_default().push(i as u32);
    }
    let parts: Vec<Vec<u32>> = parts.into_values().collect();
    let sizes: Vec<usize> = parts.iter().map(|m| m.len()).collect();
    if parts.len() < 2 {
        return Nesting {
            depth: vec![0; n],
            sizes,
        };
    }
    let bbox = |m: &[u32]| {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for &i in m {
            for a in 0..3 {
                lo[a] = lo[a].min(pos[i as usize][a]);
                hi[a] = hi[a].max(pos[i as usize][a]);
            }
        }
        (lo, hi)
    };
    let boxes: Vec<([f32; 3], [f32; 3])> = parts.iter().map(|m| bbox(m)).collect();
    // each part's start: its sample nearest its centroid (on the part, so
    // inside whatever encloses the part, however bent that is)
    let start: Vec<[f32; 3]> = parts
        .iter()
        .map(|m| {
            let mut c = [0f64; 3];
            for &i in m {
                for a in 0..3 {
                    c[a] += pos[i as usize][a] as f64 / m.len() as f64;
                }
            }
            let d2 = |i: u32| {
                (0..3)
                    .map(|a| (pos[i as usize][a] as f64 - c[a]).powi(2))
                    .sum::<f64>()
            };
            let best = m
                .iter()
                .copied()
                .min_by(|&a, &b| d2(a).total_cmp(&d2(b)))
                .unwrap_or(m[0]);
            pos[best as usize]
        })
        .collect();
    let dirs: [[f32; 3]; NEST_DIRS] = {
        let d = 1.0 / 3f32.sqrt();
        [
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
            [d, d, d],
            [d, d, -d],
            [d, -d, d],
            [d, -d, -d],
            [-d, d, d],
            [-d, d, -d],
            [-d, -d, d],
            [-d, -d, -d],
        ]
    };
    let encloses = |c: usize, p: [f32; 3]| -> bool {
        let m = &parts[c];
        let mut sp: Vec<f32> = m
            .iter()
            .map(|&i| spacing[i as usize])
            .filter(|x| x.is_finite())
            .collect();
        if sp.is_empty() {
            return false;
        }
        let mid = sp.len() / 2;
        let r = 2.0 * *sp.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
        let mut hit = [false; NEST_DIRS];
        for &i in m {
            let q = pos[i as usize];
            let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
            let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if dd <= r * r {
                continue;
            }
            for (h, u) in hit.iter_mut().zip(&dirs) {
                let t = d[0] * u[0] + d[1] * u[1] + d[2] * u[2];
                if t > 0.0 && dd - t * t < r * r {
                    *h = true;
                }
            }
        }
        hit.iter().filter(|&&h| h).count() >= NEST_HITS
    };
    let inside =
        |b: ([f32; 3], [f32; 3]), p: [f32; 3]| (0..3).all(|a| b.0[a] < p[a] && p[a] < b.1[a]);
    let depth: Vec<u32> = (0..parts.len())
        .into_par_iter()
        .map(|d| {
            (0..parts.len())
                .filter(|&c| c != d && parts[c].len() >= MIN_ENCLOSER)
                .filter(|&c| inside(boxes[c], start[d]) && encloses(c, start[d]))
                .count() as u32
        })
        .collect();
    let mut out = vec![0u32; n];
    for (m, &k) in parts.iter().zip(&depth) {
        for &i in m {
            out[i as usize] = k;
            if k % 2 == 1 {
                nrm[i as usize] = nrm[i as usize].map(|x| -x);
            }
        }
    }
    Nesting { depth: out, sizes }
}

/// What [`nest_parts`] found.
#[derive(Clone, Debug, Default)]
pub struct Nesting {
    /// Each sample's nesting depth: how many parts enclose its part.
    pub depth: Vec<u32>,
    /// The samples of each connected part of the neighbour graph.
    pub sizes: Vec<usize>,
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

    fn sphere(c: [f32; 3], r: f32, n: usize, out: &mut Vec<[f32; 3]>) {
        for i in 0..n {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let t = std::f32::consts::PI * (3.0 - 5f32.sqrt()) * i as f32;
            let q = (1.0 - z * z).sqrt();
            out.push([c[0] + r * q * t.cos(), c[1] + r * q * t.sin(), c[2] + r * z]);
        }
    }

    /// Three nested spheres are at depths 0, 1 and 2 (the middle one turned
    /// to face its cavity); a sphere beside them and one under a wide open
    /// sheet (a part that rays from below escape sideways) are at depth 0.
    #[test]
    fn nesting_follows_the_even_odd_rule() {
        let mut pos = Vec::new();
        let mut parts = Vec::new();
        let mut add = |pos: &mut Vec<[f32; 3]>, f: &dyn Fn(&mut Vec<[f32; 3]>)| {
            let a = pos.len();
            f(pos);
            parts.push(a..pos.len());
        };
        add(&mut pos, &|p| sphere([0.0; 3], 1.0, 4000, p));
        add(&mut pos, &|p| sphere([0.0; 3], 0.7, 2000, p));
        add(&mut pos, &|p| sphere([0.0; 3], 0.4, 700, p));
        add(&mut pos, &|p| sphere([3.0, 0.0, 0.0], 0.5, 1000, p));
        add(&mut pos, &|p| sphere([0.0, 4.0, 0.0], 0.3, 400, p));
        add(&mut pos, &|p| {
            for i in 0..60 {
                for j in 0..60 {
                    p.push([-1.5 + i as f32 * 0.05, 2.5 + j as f32 * 0.05, 0.6]);
                }
            }
        });
        let nb = knn(&pos, 8);
        let spacing: Vec<f32> = nb
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let q = pos[*n.last().unwrap() as usize];
                let p = pos[i];
                ((0..3).map(|a| (q[a] - p[a]).powi(2)).sum::<f32>()).sqrt() / 2.0
            })
            .collect();
        let mut nrm = vec![[0.0, 0.0, 1.0]; pos.len()];
        let nest = nest_parts(&pos, &mut nrm, &nb, &spacing);
        let depth: Vec<u32> = parts.iter().map(|r| nest.depth[r.start]).collect();
        assert_eq!(depth, [0, 1, 2, 0, 0, 0]);
        assert_eq!(nest.sizes.len(), 6);
        for (r, d) in parts.iter().zip(&depth) {
            let z = if d % 2 == 1 { -1.0 } else { 1.0 };
            assert!(nrm[r.clone()].iter().all(|n| n[2] == z), "depth {d}");
        }
    }
}
