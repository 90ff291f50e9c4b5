//! A bounding volume hierarchy over a triangle mesh, for ray casting the mesh
//! itself: the ground truth that the ray-traced PSS of the mesh's vertices is
//! compared with (`pss bench truth`, `tests/truth.rs`).
//!
//! Built by median splits of the triangles' centroids along the longest axis
//! of their bounds, 4 triangles or fewer per leaf; traversed nearest child
//! first with a stack. Rays and triangles in f32 (Moeller-Trumbore with the
//! determinant tested against a relative bound), so a ray through an edge
//! shared by two triangles hits one of them.

use glam::Vec3A;

const LEAF: usize = 4;

#[derive(Clone, Copy, Debug)]
struct Node {
    lo: Vec3A,
    hi: Vec3A,
    /// Leaf: the first triangle of `order`; inner: the first child (the
    /// second is `first + 1`).
    first: u32,
    /// Triangles of a leaf; 0 for an inner node.
    count: u32,
}

/// A triangle mesh's BVH.
pub struct TriBvh {
    nodes: Vec<Node>,
    /// Triangle corners, in leaf order.
    tris: Vec<[Vec3A; 3]>,
    /// The mesh's index of each triangle of `tris`.
    order: Vec<u32>,
}

/// The nearest hit of a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriHit {
    /// Ray parameter (distance along a unit direction).
    pub t: f32,
    /// The triangle's index in the mesh.
    pub tri: u32,
    /// Unit geometric normal, facing the ray's origin.
    pub normal: [f32; 3],
}

impl TriBvh {
    /// Builds the hierarchy; triangles with an index out of range or a
    /// non-finite corner are left out.
    pub fn new(pos: &[[f32; 3]], tri: &[[u32; 3]]) -> TriBvh {
        let mut items: Vec<(u32, [Vec3A; 3], Vec3A)> = tri
            .iter()
            .enumerate()
            .filter_map(|(t, f)| {
                let c = f.map(|i| pos.get(i as usize).map(|p| Vec3A::from_array(*p)));
                match c {
                    [Some(a), Some(b), Some(c)] if (a + b + c).is_finite() => {
                        Some((t as u32, [a, b, c], (a + b + c) / 3.0))
                    }
                    _ => None,
                }
            })
            .collect();
        let mut nodes = vec![Node {
            lo: Vec3A::ZERO,
            hi: Vec3A::ZERO,
            first: 0,
            count: 0,
        }];
        // (node, begin, end) still to split
        let mut todo = vec![(0usize, 0usize, items.len())];
        while let Some((ni, b, e)) = todo.pop() {
            let (mut lo, mut hi) = (Vec3A::splat(f32::INFINITY), Vec3A::splat(f32::NEG_INFINITY));
            let (mut clo, mut chi) = (lo, hi);
            for it in &items[b..e] {
                for c in it.1 {
                    lo = lo.min(c);
                    hi = hi.max(c);
                }
                clo = clo.min(it.2);
                chi = chi.max(it.2);
            }
            nodes[ni].lo = lo;
            nodes[ni].hi = hi;
            let ext = chi - clo;
            if e - b <= LEAF || ext.max_element() <= 0.0 {
                nodes[ni].first = b as u32;
                nodes[ni].count = (e - b) as u32;
                continue;
            }
            let axis = if ext.x >= ext.y && ext.x >= ext.z {
                0
            } else if ext.y >= ext.z {
                1
            } else {
                2
            };
            let mid = (b + e) / 2;
            items[b..e].select_nth_unstable_by(mid - b, |p, q| p.2[axis].total_cmp(&q.2[axis]));
            let first = nodes.len();
            for _ in 0..2 {
                nodes.push(Node {
                    lo: Vec3A::ZERO,
                    hi: Vec3A::ZERO,
                    first: 0,
                    count: 0,
                });
            }
            nodes[ni].first = first as u32;
            nodes[ni].count = 0;
            todo.push((first, b, mid));
            todo.push((first + 1, mid, e));
        }
        TriBvh {
            nodes,
            tris: items.iter().map(|it| it.1).collect(),
            order: items.iter().map(|it| it.0).collect(),
        }
    }

    /// Triangles held.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// The nearest hit with `t_min < t < t_max` of the ray `o + t d` (`d`
    /// need not be unit; `t` is in its units).
    pub fn intersect(&self, o: [f32; 3], d: [f32; 3], t_min: f32, t_max: f32) -> Option<TriHit> {
        if self.tris.is_empty() {
            return None;
        }
        let (o, d) = (Vec3A::from_array(o), Vec3A::from_array(d));
        let inv = d.recip();
        let mut best = t_max;
        let mut hit: Option<(usize, Vec3A)> = None;
        let mut stack = [0u32; 64];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let n = &self.nodes[stack[top] as usize];
            if n.count > 0 {
                let f = n.first as usize;
                for k in f..f + n.count as usize {
                    if let Some((t, g)) = ray_triangle(o, d, &self.tris[k], t_min, best) {
                        best = t;
                        hit = Some((k, g));
                    }
                }
                continue;
            }
            let (a, b) = (n.first, n.first + 1);
            let ta = slab(&self.nodes[a as usize], o, inv, t_min, best);
            let tb = slab(&self.nodes[b as usize], o, inv, t_min, best);
            // the nearer child is popped first
            let (near, far, tn, tf) = if ta <= tb {
                (a, b, ta, tb)
            } else {
                (b, a, tb, ta)
            };
            if tf.is_finite() && top < stack.len() {
                stack[top] = far;
                top += 1;
            }
            if tn.is_finite() && top < stack.len() {
                stack[top] = near;
                top += 1;
            }
        }
        hit.map(|(k, g)| {
            let g = g.normalize_or_zero();
            let g = if g.dot(d) > 0.0 { -g } else { g };
            TriHit {
                t: best,
                tri: self.order[k],
                normal: g.to_array(),
            }
        })
    }
}

impl TriBvh {
    /// The distance from `p` to the nearest triangle, when it is below
    /// `max` (else `None`).
    pub fn distance(&self, p: [f32; 3], max: f32) -> Option<f32> {
        if self.tris.is_empty() {
            return None;
        }
        let p = Vec3A::from_array(p);
        let mut best2 = max * max;
        let mut found = false;
        let mut stack = [0u32; 64];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let n = &self.nodes[stack[top] as usize];
            if box_distance2(n, p) >= best2 {
                continue;
            }
            if n.count > 0 {
                let f = n.first as usize;
                for t in &self.tris[f..f + n.count as usize] {
                    let d2 = (closest_on_triangle(p, t) - p).length_squared();
                    if d2 < best2 {
                        best2 = d2;
                        found = true;
                    }
                }
                continue;
            }
            for c in [n.first, n.first + 1] {
                if top < stack.len() {
                    stack[top] = c;
                    top += 1;
                }
            }
        }
        found.then(|| best2.sqrt())
    }
}

fn box_distance2(n: &Node, p: Vec3A) -> f32 {
    let d = (n.lo - p).max(p - n.hi).max(Vec3A::ZERO);
    d.length_squared()
}

/// The point of triangle `t` nearest to `p` (Ericson, Real-Time Collision
/// Detection, 5.1.5).
fn closest_on_triangle(p: Vec3A, t: &[Vec3A; 3]) -> Vec3A {
    let (a, b, c) = (t[0], t[1], t[2]);
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// Entry parameter of the ray into the node's box within `(t_min, t_max)`;
/// infinity when it misses.
fn slab(n: &Node, o: Vec3A, inv: Vec3A, t_min: f32, t_max: f32) -> f32 {
    let a = (n.lo - o) * inv;
    let b = (n.hi - o) * inv;
    // 0 * inf = NaN on an axis-parallel ray through a face: min/max drop NaN
    let t0 = a.min(b).max_element().max(t_min);
    let t1 = a.max(b).min_element().min(t_max);
    if t0 <= t1 {
        t0
    } else {
        f32::INFINITY
    }
}

/// Moeller-Trumbore: the hit parameter in `(t_min, t_max)` and the
/// (unnormalised) geometric normal.
fn ray_triangle(
    o: Vec3A,
    d: Vec3A,
    t: &[Vec3A; 3],
    t_min: f32,
    t_max: f32,
) -> Option<(f32, Vec3A)> {
    let e1 = t[1] - t[0];
    let e2 = t[2] - t[0];
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() <= 1e-12 * e1.length() * e2.length() * d.length() || det == 0.0 {
        return None;
    }
    let inv = 1.0 / det;
    let s = o - t[0];
    let u = s.dot(p) * inv;
    if !(-1e-6..=1.0 + 1e-6).contains(&u) {
        return None;
    }
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    if v < -1e-6 || u + v > 1.0 + 1e-6 {
        return None;
    }
    let tt = e2.dot(q) * inv;
    if tt > t_min && tt < t_max {
        Some((tt, e1.cross(e2)))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An octahedron hit from every axis direction at the right distance,
    /// and rays beside it missing.
    #[test]
    fn octahedron_hits_and_misses() {
        let pos = [
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
        ];
        let mut tri = Vec::new();
        for &(a, b) in &[(0u32, 2u32), (2, 1), (1, 3), (3, 0)] {
            tri.push([a, b, 4]);
            tri.push([b, a, 5]);
        }
        let bvh = TriBvh::new(&pos, &tri);
        assert_eq!(bvh.len(), 8);
        for a in 0..3 {
            for s in [-1.0f32, 1.0] {
                let mut o = [0.1f32, 0.05, -0.07];
                o[a] = 5.0 * s;
                let mut d = [0.0f32; 3];
                d[a] = -s;
                let h = bvh.intersect(o, d, 0.0, f32::INFINITY).expect("hit");
                // |x| + |y| + |z| = 1 on the face
                let other: f32 = (0..3).filter(|&b| b != a).map(|b| o[b].abs()).sum();
                assert!(
                    (h.t - (5.0 - (1.0 - other))).abs() < 1e-5,
                    "axis {a} side {s}: t {}",
                    h.t
                );
                assert!(
                    h.normal[a] * s > 0.5,
                    "normal faces the eye: {:?}",
                    h.normal
                );
            }
        }
        assert!(bvh
            .intersect([2.0, 2.0, 5.0], [0.0, 0.0, -1.0], 0.0, f32::INFINITY)
            .is_none());
        // distances: to a face (along its normal), to a vertex, and beyond the bound
        let face = bvh.distance([1.0, 1.0, 1.0], 10.0).unwrap();
        assert!((face - (3.0 - 1.0) / 3f32.sqrt()).abs() < 1e-5, "{face}");
        let vertex = bvh.distance([3.0, 0.0, 0.0], 10.0).unwrap();
        assert!((vertex - 2.0).abs() < 1e-6, "{vertex}");
        assert!(bvh.distance([3.0, 0.0, 0.0], 1.5).is_none());
        // the far limit cuts the hit off
        assert!(bvh
            .intersect([0.0, 0.0, 5.0], [0.0, 0.0, -1.0], 0.0, 3.0)
            .is_none());
    }

    /// Many triangles (a fine grid): the hierarchy finds the same nearest hit
    /// as testing every triangle.
    #[test]
    fn matches_brute_force_on_a_wavy_sheet() {
        let n = 40;
        let mut pos = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                let (x, y) = (i as f32 / n as f32, j as f32 / n as f32);
                pos.push([x, y, 0.1 * (7.0 * x).sin() * (5.0 * y).cos()]);
            }
        }
        let mut tri = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let a = (j * (n + 1) + i) as u32;
                let b = a + 1;
                let c = a + (n + 1) as u32;
                tri.push([a, b, c + 1]);
                tri.push([a, c + 1, c]);
            }
        }
        let bvh = TriBvh::new(&pos, &tri);
        let all: Vec<[Vec3A; 3]> = tri
            .iter()
            .map(|f| f.map(|i| Vec3A::from_array(pos[i as usize])))
            .collect();
        for k in 0..200 {
            let a = k as f32 * 0.731;
            let o = [0.5 + 0.9 * a.cos(), 0.5 + 0.9 * a.sin(), 0.6];
            let target = Vec3A::new(
                0.5 + 0.4 * (3.0 * a).sin(),
                0.5 + 0.4 * (2.0 * a).cos(),
                0.0,
            );
            let d = (target - Vec3A::from_array(o)).normalize();
            let brute = all
                .iter()
                .filter_map(|t| ray_triangle(Vec3A::from_array(o), d, t, 0.0, f32::INFINITY))
                .map(|h| h.0)
                .fold(f32::INFINITY, f32::min);
            let got = bvh
                .intersect(o, d.to_array(), 0.0, f32::INFINITY)
                .map_or(f32::INFINITY, |h| h.t);
            assert_eq!(got, brute, "ray {k}");
        }
    }
}
