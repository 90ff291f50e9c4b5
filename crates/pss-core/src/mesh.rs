//! Triangle meshes: the type every mesh writer takes, and the classic
//! marching-cubes mesh of a volume.
//!
//! The marching cubes here derive each cube's polygons from its faces rather
//! than from the 256-case table: on every face the iso-line joins the edge
//! crossings (a face whose diagonal corners agree is resolved by the value at
//! its centre, so neighbouring cubes agree), each segment runs from the
//! crossing where the face boundary (counter-clockwise seen from outside the
//! cube) leaves the inside to the one where it comes back in, and the
//! segments chain into closed loops that are fanned into triangles. Vertices
//! are the linear interpolations on the grid edges, shared between cubes, so
//! the mesh is closed wherever the surface stays inside the volume.

use crate::Volume;
use std::collections::HashMap;

/// The cross product of triangle `t`'s edges (twice its area along its
/// normal), in f64.
pub fn triangle_cross(pos: &[[f32; 3]], t: [u32; 3]) -> [f64; 3] {
    let [a, b, c] = t.map(|i| pos[i as usize].map(|x| x as f64));
    let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    [
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    ]
}

/// An indexed triangle mesh in world units; triangles wind counter-clockwise
/// seen from the side the normals point to.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub pos: Vec<[f32; 3]>,
    pub nrm: Vec<[f32; 3]>,
    pub tri: Vec<[u32; 3]>,
}

impl Mesh {
    /// Counts edges by how many triangles use them: (boundary, non-manifold)
    /// edges, and whether every interior edge is used once in each direction.
    pub fn edge_report(&self) -> EdgeReport {
        let mut undirected: HashMap<(u32, u32), u32> = HashMap::new();
        let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &self.tri {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *undirected.entry((a.min(b), a.max(b))).or_default() += 1;
                *directed.entry((a, b)).or_default() += 1;
            }
        }
        let boundary = undirected.values().filter(|&&c| c == 1).count();
        let non_manifold = undirected.values().filter(|&&c| c > 2).count();
        let flipped = undirected
            .iter()
            .filter(|(&(a, b), &c)| {
                c == 2 && (directed.get(&(a, b)) != Some(&1) || directed.get(&(b, a)) != Some(&1))
            })
            .count();
        EdgeReport {
            edges: undirected.len(),
            boundary,
            non_manifold,
            inconsistent: flipped,
        }
    }
}

impl Mesh {
    /// Everything that keeps a mesh from being a clean closed surface, for
    /// the command's report and the tests: edges by use, zero-area and
    /// duplicate faces, coincident and unreferenced vertices, connected
    /// components (of the referenced vertices) and the Euler characteristic
    /// `V - E + F` (2 per closed genus-0 component).
    /// The piece (edge-connected component) of every vertex, named by one
    /// of its vertices (union-find over the triangles); an unreferenced
    /// vertex is a piece of its own.
    pub fn vertex_pieces(&self) -> Vec<u32> {
        let mut parent: Vec<u32> = (0..self.pos.len() as u32).collect();
        fn root(p: &mut [u32], mut i: u32) -> u32 {
            while p[i as usize] != i {
                p[i as usize] = p[p[i as usize] as usize];
                i = p[i as usize];
            }
            i
        }
        for t in &self.tri {
            let r0 = root(&mut parent, t[0]);
            for &k in &t[1..] {
                let rk = root(&mut parent, k);
                parent[rk as usize] = r0;
            }
        }
        (0..self.pos.len() as u32)
            .map(|i| root(&mut parent, i))
            .collect()
    }

    pub fn quality(&self) -> MeshQuality {
        let e = self.edge_report();
        let zero_area = self
            .tri
            .iter()
            .filter(|t| {
                let n = triangle_cross(&self.pos, **t);
                n == [0.0; 3] || t[0] == t[1] || t[1] == t[2] || t[0] == t[2]
            })
            .count();
        let mut faces: Vec<[u32; 3]> = self
            .tri
            .iter()
            .map(|t| {
                let mut s = *t;
                s.sort_unstable();
                s
            })
            .collect();
        faces.sort_unstable();
        let duplicate_faces = faces.windows(2).filter(|w| w[0] == w[1]).count();
        let mut used = vec![false; self.pos.len()];
        for t in &self.tri {
            for &i in t {
                used[i as usize] = true;
            }
        }
        let unreferenced = used.iter().filter(|&&u| !u).count();
        let mut at: Vec<[u32; 3]> = (0..self.pos.len())
            .filter(|&i| used[i])
            .map(|i| self.pos[i].map(f32::to_bits))
            .collect();
        at.sort_unstable();
        let coincident_vertices = at.windows(2).filter(|w| w[0] == w[1]).count();
        let piece = self.vertex_pieces();
        let components = (0..self.pos.len())
            .filter(|&i| used[i] && piece[i] == i as u32)
            .count();
        let referenced = self.pos.len() - unreferenced;
        MeshQuality {
            edges: e,
            zero_area,
            duplicate_faces,
            coincident_vertices,
            unreferenced,
            components,
            euler: referenced as i64 - e.edges as i64 + self.tri.len() as i64,
        }
    }
}

/// What [`Mesh::quality`] finds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MeshQuality {
    pub edges: EdgeReport,
    pub zero_area: usize,
    /// Faces with the same three vertices as another (either winding).
    pub duplicate_faces: usize,
    /// Referenced vertices at the same position as another.
    pub coincident_vertices: usize,
    pub unreferenced: usize,
    pub components: usize,
    pub euler: i64,
}

impl MeshQuality {
    /// Closed, manifold, consistently oriented, nothing degenerate.
    pub fn is_watertight(&self) -> bool {
        let e = self.edges;
        e.boundary == 0
            && e.non_manifold == 0
            && e.inconsistent == 0
            && self.zero_area == 0
            && self.duplicate_faces == 0
            && self.coincident_vertices == 0
            && self.unreferenced == 0
    }
}

/// Edge statistics of a mesh.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EdgeReport {
    pub edges: usize,
    /// Edges used by one triangle.
    pub boundary: usize,
    /// Edges used by more than two triangles.
    pub non_manifold: usize,
    /// Two-triangle edges not used once in each direction (flipped orientation).
    pub inconsistent: usize,
}

const CORNER: [[usize; 3]; 8] = [
    [0, 0, 0],
    [1, 0, 0],
    [0, 1, 0],
    [1, 1, 0],
    [0, 0, 1],
    [1, 0, 1],
    [0, 1, 1],
    [1, 1, 1],
];

/// The corners of each cube face, counter-clockwise seen from outside.
fn faces() -> [[usize; 4]; 6] {
    let mut out = [[0usize; 4]; 6];
    let mut f = 0;
    for axis in 0..3 {
        for side in 0..2 {
            let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
            let mut corners: Vec<usize> = (0..8).filter(|&k| CORNER[k][axis] == side).collect();
            // counter-clockwise around +axis, by angle in the (b, c) plane
            corners.sort_by(|&p, &q| {
                let ang = |k: usize| (CORNER[k][c] as f64 - 0.5).atan2(CORNER[k][b] as f64 - 0.5);
                ang(p).total_cmp(&ang(q))
            });
            if side == 0 {
                corners.reverse();
            }
            out[f] = [corners[0], corners[1], corners[2], corners[3]];
            f += 1;
        }
    }
    out
}

/// How close (as a fraction of the grid edge) a vertex may come to a sample.
const T_MARGIN: f32 = 1e-3;

/// Whether two cube edges (corner pairs) lie on a common cube face.
fn share_face(e: (usize, usize), f: (usize, usize)) -> bool {
    (0..3).any(|axis| {
        (0..2).any(|side| {
            [e.0, e.1, f.0, f.1]
                .iter()
                .all(|&c| CORNER[c][axis] == side)
        })
    })
}

/// The marching-cubes mesh of the iso-surface `f = iso` (inside: `f >= iso`);
/// normals from the Sobel gradient, pointing to lower values. NaN cubes are skipped.
pub fn marching_cubes(vol: &Volume, iso: f32) -> Mesh {
    let [nx, ny, nz] = vol.dims;
    let sp = vol.spacing;
    let o = vol.origin;
    let faces = faces();
    let mut mesh = Mesh::default();
    let mut ids: HashMap<(usize, usize), u32> = HashMap::new();
    let mut vertex = |mesh: &mut Mesh, a: [usize; 3], b: [usize; 3]| -> u32 {
        let ia = vol.index(a[0], a[1], a[2]);
        let ib = vol.index(b[0], b[1], b[2]);
        let key = (ia.min(ib), ia.max(ib));
        *ids.entry(key).or_insert_with(|| {
            let (fa, fb) = (vol.data[ia], vol.data[ib]);
            // kept off the corners: a sample exactly at the iso-value (an
            // integer iso on integer data) would put the vertices of all its
            // edges on one point, as coincident vertices and zero-area faces
            let t = ((iso - fa) / (fb - fa)).clamp(T_MARGIN, 1.0 - T_MARGIN) as f64;
            let p = [0, 1, 2]
                .map(|k| (o[k] + (a[k] as f64 + t * (b[k] as f64 - a[k] as f64)) * sp[k]) as f32);
            let ga = crate::weights::sobel_gradient(vol, a[0], a[1], a[2]);
            let gb = crate::weights::sobel_gradient(vol, b[0], b[1], b[2]);
            let g = [0, 1, 2].map(|k| ga[k] + t as f32 * (gb[k] - ga[k]));
            let l = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            mesh.pos.push(p);
            mesh.nrm.push(if l > 0.0 {
                g.map(|x| -x / l)
            } else {
                [0.0, 0.0, 1.0]
            });
            (mesh.pos.len() - 1) as u32
        })
    };
    for k in 0..nz.saturating_sub(1) {
        for j in 0..ny.saturating_sub(1) {
            for i in 0..nx.saturating_sub(1) {
                let at = |c: usize| [i + CORNER[c][0], j + CORNER[c][1], k + CORNER[c][2]];
                let val: [f32; 8] = std::array::from_fn(|c| {
                    let p = at(c);
                    vol.data[vol.index(p[0], p[1], p[2])]
                });
                if val.iter().any(|v| !v.is_finite()) {
                    continue;
                }
                let inside: [bool; 8] = val.map(|v| v >= iso);
                if inside.iter().all(|&x| x) || inside.iter().all(|&x| !x) {
                    continue;
                }
                // segments exit -> entry, keyed by their edge (corner pair)
                let mut next: Vec<((usize, usize), (usize, usize))> = Vec::with_capacity(6);
                for f in &faces {
                    let edge = |e: usize| (f[e], f[(e + 1) % 4]);
                    let crossings: Vec<usize> = (0..4)
                        .filter(|&e| inside[f[e]] != inside[f[(e + 1) % 4]])
                        .collect();
                    if crossings.is_empty() {
                        continue;
                    }
                    let exits: Vec<usize> = crossings
                        .iter()
                        .copied()
                        .filter(|&e| inside[f[e]])
                        .collect();
                    let entries: Vec<usize> = crossings
                        .iter()
                        .copied()
                        .filter(|&e| !inside[f[e]])
                        .collect();
                    let centre_inside = f.iter().map(|&c| val[c]).sum::<f32>() / 4.0 >= iso;
                    for &x in &exits {
                        // the entry that closes the stretch after (outside) or before (inside) this exit
                        let pick = if exits.len() == 1 || centre_inside {
                            *entries.iter().min_by_key(|&&n| (n + 4 - x) % 4).unwrap()
                        } else {
                            *entries.iter().min_by_key(|&&n| (x + 4 - n) % 4).unwrap()
                        };
                        next.push((edge(x), edge(pick)));
                    }
                }
                // chain into loops and fan them
                let key = |(a, b): (usize, usize)| (a.min(b), a.max(b));
                let mut used = vec![false; next.len()];
                for s in 0..next.len() {
                    if used[s] {
                        continue;
                    }
                    let mut lp = Vec::new();
                    let mut cur = s;
                    loop {
                        used[cur] = true;
                        lp.push(next[cur].0);
                        let to = key(next[cur].1);
                        match (0..next.len()).find(|&t| !used[t] && key(next[t].0) == to) {
                            Some(t) => cur = t,
                            None => break,
                        }
                    }
                    let vids: Vec<u32> = lp
                        .iter()
                        .map(|&(a, b)| vertex(&mut mesh, at(a), at(b)))
                        .collect();
                    let m = vids.len();
                    // a fan diagonal lying in a cube face could be drawn by the
                    // neighbouring cube too (non-manifold): fan from a vertex whose
                    // diagonals cross the cube's interior, else from the loop's centre
                    let root = (0..m).find(|&r| {
                        (2..m.saturating_sub(1)).all(|k| !share_face(lp[r], lp[(r + k) % m]))
                    });
                    match root {
                        Some(r) => {
                            for t in 1..m.saturating_sub(1) {
                                mesh.tri
                                    .push([vids[r], vids[(r + t + 1) % m], vids[(r + t) % m]]);
                            }
                        }
                        None => {
                            let c = mesh.pos.len() as u32;
                            let mut p = [0f32; 3];
                            let mut n = [0f32; 3];
                            for &v in &vids {
                                for a in 0..3 {
                                    p[a] += mesh.pos[v as usize][a] / m as f32;
                                    n[a] += mesh.nrm[v as usize][a];
                                }
                            }
                            let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                            mesh.pos.push(p);
                            mesh.nrm.push(if l > 0.0 {
                                n.map(|x| x / l)
                            } else {
                                [0.0, 0.0, 1.0]
                            });
                            for t in 0..m {
                                mesh.tri.push([c, vids[(t + 1) % m], vids[t]]);
                            }
                        }
                    }
                }
            }
        }
    }
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{Shape, Spec};

    fn check(shape: Shape) {
        let spec = Spec::cube(shape, 40);
        let vol = spec.sample();
        let m = marching_cubes(&vol, 127.5);
        let r = m.edge_report();
        assert!(m.tri.len() > 1000);
        assert_eq!(
            (r.boundary, r.non_manifold, r.inconsistent),
            (0, 0, 0),
            "{shape:?}: {r:?}"
        );
        // the triangles face the way the normals (to lower values) point
        let mut agree = 0;
        for t in &m.tri {
            let [a, b, c] = t.map(|i| m.pos[i as usize]);
            let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let n = [
                e1[1] * e2[2] - e1[2] * e2[1],
                e1[2] * e2[0] - e1[0] * e2[2],
                e1[0] * e2[1] - e1[1] * e2[0],
            ];
            let area = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            assert!(area > 0.0, "degenerate triangle {t:?}");
            let v = m.nrm[t[0] as usize];
            agree += (n[0] * v[0] + n[1] * v[1] + n[2] * v[2] > 0.0) as usize;
        }
        assert!(
            agree * 100 >= m.tri.len() * 99,
            "{shape:?}: {agree} of {} triangles face along the normals",
            m.tri.len()
        );
        for p in &m.pos {
            let d = spec
                .signed_distance([p[0] as f64, p[1] as f64, p[2] as f64])
                .unwrap();
            assert!(d.abs() < 0.1, "{shape:?}: vertex {p:?} is {d} voxels off");
        }
    }

    #[test]
    fn marching_cubes_of_a_sphere_and_a_torus_are_closed_and_oriented() {
        check(Shape::Sphere);
        check(Shape::Torus);
    }

    #[test]
    fn integer_iso_values_on_integer_data_give_no_degenerate_faces() {
        // u8 samples: many voxels hold exactly 127 or 128
        for iso in [127.0, 128.0] {
            let vol = Spec::cube(Shape::Torus, 40).sample();
            let exact = vol.data.iter().filter(|&&v| v == iso).count();
            assert!(exact > 10, "{exact} samples at {iso}");
            let q = marching_cubes(&vol, iso).quality();
            assert!(q.is_watertight(), "iso {iso}: {q:?}");
            assert_eq!((q.components, q.euler), (1, 0), "iso {iso}: {q:?}");
        }
        let q = marching_cubes(&Spec::cube(Shape::Sphere, 40).sample(), 128.0).quality();
        assert!(q.is_watertight(), "{q:?}");
        assert_eq!((q.components, q.euler), (1, 2), "{q:?}");
    }

    #[test]
    fn noisy_volumes_with_ambiguous_faces_stay_closed() {
        let vol = Spec {
            noise: 0.3,
            seed: 4,
            ..Spec::cube(Shape::Torus, 24)
        }
        .sample();
        let m = marching_cubes(&vol, 127.5);
        let r = m.edge_report();
        assert!(m.tri.len() > 1000);
        // the surface leaves the volume at its faces: only there may edges be open
        assert_eq!((r.non_manifold, r.inconsistent), (0, 0), "{r:?}");
        let [nx, ny, nz] = vol.dims;
        let on_border =
            |p: [f32; 3]| (0..3).any(|a| p[a] <= 0.0 || p[a] >= ([nx, ny, nz][a] - 1) as f32);
        let mut open = std::collections::HashMap::<(u32, u32), u32>::new();
        for t in &m.tri {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *open.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        for ((a, b), c) in open {
            if c == 1 {
                assert!(
                    on_border(m.pos[a as usize]) && on_border(m.pos[b as usize]),
                    "open edge inside the volume"
                );
            }
        }
    }
}
