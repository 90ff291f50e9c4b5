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
    /// components (faces joined through edges: [`Self::face_pieces`]) and the Euler characteristic
    /// `V - E + F` (2 per closed genus-0 component).
    /// The piece of every vertex (vertices joined by a face, so two
    /// pieces touching at one vertex are one), named by its smallest vertex
    /// (union-find over the triangles); an unreferenced vertex is a piece
    /// of its own. [`Self::face_pieces`] counts as MeshLab and Open3D do.
    pub fn vertex_pieces(&self) -> Vec<u32> {
        let mut sets = crate::union_find::UnionFind::new(self.pos.len());
        for t in &self.tri {
            for &k in &t[1..] {
                sets.union(t[0] as usize, k as usize);
            }
        }
        sets.names()
    }

    /// The component of every face: faces joined through a shared edge
    /// (as MeshLab's and Open3D's connected components; pieces touching at
    /// a vertex alone are apart), named by the smallest face of each.
    pub fn face_pieces(&self) -> Vec<u32> {
        let mut sets = crate::union_find::UnionFind::new(self.tri.len());
        let mut first: std::collections::HashMap<(u32, u32), usize> =
            std::collections::HashMap::with_capacity(self.tri.len() * 2);
        for (f, t) in self.tri.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                match first.entry((a.min(b), a.max(b))) {
                    std::collections::hash_map::Entry::Occupied(e) => {
                        sets.union(*e.get(), f);
                    }
                    std::collections::hash_map::Entry::Vacant(e) => {
                        e.insert(f);
                    }
                }
            }
        }
        sets.names()
    }

    /// Edges shorter than `min_len` (each counted once where two faces
    /// share it): the slivers [`collapse_short_edges`] takes.
    pub fn short_edges(&self, min_len: f32) -> usize {
        let mut short: Vec<(u32, u32)> = self
            .tri
            .iter()
            .flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3])))
            .filter(|&(a, b)| {
                let (p, q) = (self.pos[a as usize], self.pos[b as usize]);
                (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>() < min_len * min_len
            })
            .map(|(a, b)| (a.min(b), a.max(b)))
            .collect();
        short.sort_unstable();
        short.dedup();
        short.len()
    }

    /// Vertices whose faces make more than one fan (faces joined through
    /// the edges at the vertex): two sheets, or a face hanging by a corner,
    /// meet there. Open3D's `is_vertex_manifold` asks for none.
    pub fn non_manifold_vertices(&self) -> usize {
        let mut around: Vec<Vec<[u32; 2]>> = vec![Vec::new(); self.pos.len()];
        for t in &self.tri {
            for k in 0..3 {
                around[t[k] as usize].push([t[(k + 1) % 3], t[(k + 2) % 3]]);
            }
        }
        around
            .iter()
            .filter(|link| {
                if link.len() < 2 {
                    return false;
                }
                // the link's corners, joined by its faces' opposite edges
                let mut ids: Vec<u32> = link.iter().flatten().copied().collect();
                ids.sort_unstable();
                ids.dedup();
                let mut sets = crate::union_find::UnionFind::new(ids.len());
                for e in link.iter() {
                    let a = ids.binary_search(&e[0]).unwrap();
                    let b = ids.binary_search(&e[1]).unwrap();
                    sets.union(a, b);
                }
                sets.count() > 1
            })
            .count()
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
        let piece = self.face_pieces();
        let components = piece
            .iter()
            .enumerate()
            .filter(|&(f, &p)| p == f as u32)
            .count();
        let referenced = self.pos.len() - unreferenced;
        MeshQuality {
            non_manifold_vertices: self.non_manifold_vertices(),
            edges: e,
            zero_area,
            duplicate_faces,
            coincident_vertices,
            unreferenced,
            components,
            euler: referenced as i64 - e.edges as i64 + self.tri.len() as i64,
            self_intersecting: self_intersections(&self.pos, &self.tri).len(),
        }
    }
}

/// `det[b - a, c - a, d - a]`: positive when `d` lies on the side of the
/// plane `a b c` that the triangle's normal points to.
fn orient(a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3]) -> f64 {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let w = [d[0] - a[0], d[1] - a[1], d[2] - a[2]];
    u[0] * (v[1] * w[2] - v[2] * w[1]) - u[1] * (v[0] * w[2] - v[2] * w[0])
        + u[2] * (v[0] * w[1] - v[1] * w[0])
}

/// Whether the segment `p q` passes through the inside of triangle `t`
/// (strictly: touching is not crossing).
fn crosses(p: [f64; 3], q: [f64; 3], t: [[f64; 3]; 3]) -> bool {
    let (s1, s2) = (orient(t[0], t[1], t[2], p), orient(t[0], t[1], t[2], q));
    if !(s1 * s2 < 0.0) {
        return false;
    }
    let e = [
        orient(p, q, t[0], t[1]),
        orient(p, q, t[1], t[2]),
        orient(p, q, t[2], t[0]),
    ];
    e.iter().all(|&x| x > 0.0) || e.iter().all(|&x| x < 0.0)
}

/// Whether two triangles cross: an edge of one passes through the inside
/// of the other (two triangles that are not coplanar and intersect have
/// their intersection's ends on such edges).
pub fn triangles_cross(a: [[f32; 3]; 3], b: [[f32; 3]; 3]) -> bool {
    let (a, b) = (
        a.map(|p| p.map(|x| x as f64)),
        b.map(|p| p.map(|x| x as f64)),
    );
    (0..3).any(|k| crosses(a[k], a[(k + 1) % 3], b) || crosses(b[k], b[(k + 1) % 3], a))
}

/// Whether faces `a` and `b` of a mesh over `pos` cross and share no vertex
/// (the pairs [`self_intersections`] counts).
pub fn faces_cross(pos: &[[f32; 3]], a: [u32; 3], b: [u32; 3]) -> bool {
    let corners = |t: [u32; 3]| t.map(|v| pos[v as usize]);
    !a.iter().any(|v| b.contains(v)) && triangles_cross(corners(a), corners(b))
}

/// The pairs of faces (`[i, j]`, `i < j`, sorted) that cross each other and
/// share no vertex: the self-intersections Open3D's `is_watertight` and
/// MeshLab's "select self intersecting faces" find (faces that only touch
/// or lie in one plane are not counted). Broad phase: a hash grid of cells
/// the faces' mean longest edge, each face in every cell its box overlaps,
/// each pair tested in the cell holding the least corner of the
/// intersection of their boxes (once).
pub fn self_intersections(pos: &[[f32; 3]], tri: &[[u32; 3]]) -> Vec<[u32; 2]> {
    crossings(pos, tri, None)
}

/// [`self_intersections`], or with `near` only the pairs in the cells that
/// the faces of `near` overlap (every pair that involves one of them, and
/// others beside them).
fn crossings(pos: &[[f32; 3]], tri: &[[u32; 3]], near: Option<&[u32]>) -> Vec<[u32; 2]> {
    use rayon::prelude::*;
    if tri.len() < 2 {
        return Vec::new();
    }
    let corners = |t: [u32; 3]| t.map(|v| pos[v as usize]);
    let boxes: Vec<([f32; 3], [f32; 3])> = tri
        .iter()
        .map(|&t| {
            let c = corners(t);
            let lo = std::array::from_fn(|a| c[0][a].min(c[1][a]).min(c[2][a]));
            let hi = std::array::from_fn(|a| c[0][a].max(c[1][a]).max(c[2][a]));
            (lo, hi)
        })
        .collect();
    let finite = |b: &([f32; 3], [f32; 3])| b.0.iter().chain(&b.1).all(|x| x.is_finite());
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    let mut sum = 0.0;
    for b in boxes.iter().filter(|b| finite(b)) {
        for a in 0..3 {
            lo[a] = lo[a].min(b.0[a] as f64);
            hi[a] = hi[a].max(b.1[a] as f64);
        }
        sum += (0..3).map(|a| (b.1[a] - b.0[a]) as f64).fold(0.0, f64::max);
    }
    if !(lo[0] <= hi[0]) {
        return Vec::new();
    }
    // cells of the mean longest edge, at most 2^20 a side (keys of 3 x 21 bits)
    let span = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
    let cell = (sum / tri.len() as f64)
        .max(span / (1u64 << 20) as f64)
        .max(1e-30);
    let key = |p: [f32; 3]| -> [u64; 3] {
        std::array::from_fn(|a| {
            (((p[a] as f64 - lo[a]) / cell).floor().max(0.0) as u64).min((1 << 21) - 1)
        })
    };
    let pack = |k: [u64; 3]| k[0] | k[1] << 21 | k[2] << 42;
    let cells_of = |b: &([f32; 3], [f32; 3]), out: &mut dyn FnMut(u64)| {
        let (lo, hi) = (key(b.0), key(b.1));
        for x in lo[0]..=hi[0] {
            for y in lo[1]..=hi[1] {
                for z in lo[2]..=hi[2] {
                    out(pack([x, y, z]));
                }
            }
        }
    };
    // the cells the faces of `near` overlap, sorted
    let wanted: Option<Vec<u64>> = near.map(|faces| {
        let mut set = Vec::new();
        for &f in faces {
            if finite(&boxes[f as usize]) {
                cells_of(&boxes[f as usize], &mut |c| set.push(c));
            }
        }
        set.sort_unstable();
        set.dedup();
        set
    });
    // (cell, face) for every cell a face's box overlaps
    let mut entries: Vec<(u64, u32)> = Vec::with_capacity(2 * tri.len());
    for (f, b) in boxes.iter().enumerate() {
        if !finite(b) {
            continue;
        }
        cells_of(b, &mut |c| {
            if wanted.as_ref().is_none_or(|w| w.binary_search(&c).is_ok()) {
                entries.push((c, f as u32));
            }
        });
    }
    entries.par_sort_unstable();
    let runs: Vec<(usize, usize)> = {
        let mut runs = Vec::new();
        let mut s = 0;
        for i in 1..=entries.len() {
            if i == entries.len() || entries[i].0 != entries[s].0 {
                runs.push((s, i));
                s = i;
            }
        }
        runs
    };
    let mut pairs: Vec<[u32; 2]> = runs
        .par_iter()
        .flat_map_iter(|&(s, e)| {
            let here = entries[s].0;
            let run = &entries[s..e];
            let mut found = Vec::new();
            for (k, &(_, i)) in run.iter().enumerate() {
                for &(_, j) in &run[k + 1..] {
                    let (bi, bj) = (boxes[i as usize], boxes[j as usize]);
                    if (0..3).any(|a| bi.1[a] < bj.0[a] || bj.1[a] < bi.0[a]) {
                        continue;
                    }
                    // the pair's own cell: that of its boxes' overlap's least corner
                    let least = std::array::from_fn(|a| bi.0[a].max(bj.0[a]));
                    if pack(key(least)) != here {
                        continue;
                    }
                    if faces_cross(pos, tri[i as usize], tri[j as usize]) {
                        found.push([i.min(j), i.max(j)]);
                    }
                }
            }
            found
        })
        .collect();
    pairs.par_sort_unstable();
    pairs
}

/// Moves the vertices of crossing faces back toward `base` (their
/// positions before a refinement or projection moved them: marching
/// cubes', which do not cross) until no faces cross: half way for the
/// first rounds, then the whole way (a vertex taken back can make a face
/// cross another still moved: rounds go on, at most [`UNTANGLE_ROUNDS`],
/// and stop where every vertex of the crossing faces is at its base).
/// `near`: the faces the crossings can involve, when the caller knows (the
/// faces added since the mesh last had none), else every face. Returns how
/// many vertex moves were taken back and how many pairs still cross.
pub fn untangle(
    pos: &mut [[f32; 3]],
    base: &[[f32; 3]],
    tri: &[[u32; 3]],
    near: Option<Vec<u32>>,
) -> (usize, usize) {
    const HALVINGS: usize = 3;
    let mut moved = 0;
    // after the first round, only where faces were moved
    let mut faces_of: Vec<Vec<u32>> = Vec::new();
    let mut near = near;
    for round in 0..UNTANGLE_ROUNDS {
        let pairs = crossings(pos, tri, near.as_deref());
        if pairs.is_empty() {
            return (moved, 0);
        }
        if faces_of.is_empty() {
            faces_of = vec![Vec::new(); pos.len()];
            for (f, t) in tri.iter().enumerate() {
                for &v in t {
                    faces_of[v as usize].push(f as u32);
                }
            }
        }
        let mut verts: Vec<u32> = pairs
            .iter()
            .flat_map(|&[i, j]| tri[i as usize].into_iter().chain(tri[j as usize]))
            .collect();
        verts.sort_unstable();
        verts.dedup();
        let t = if round < HALVINGS { 0.5 } else { 0.0 };
        let before = moved;
        let mut touched: Vec<u32> = Vec::new();
        for v in verts {
            let (p, b) = (&mut pos[v as usize], base[v as usize]);
            if *p != b {
                *p = std::array::from_fn(|a| b[a] + t * (p[a] - b[a]));
                moved += 1;
            }
            touched.extend(&faces_of[v as usize]);
        }
        touched.sort_unstable();
        touched.dedup();
        if moved == before {
            // every vertex of the crossing faces is at its base: faces
            // added without one (a hole's fill) cross there
            return (moved, pairs.len());
        }
        near = Some(touched);
    }
    (moved, crossings(pos, tri, near.as_deref()).len())
}

/// Most rounds of [`untangle`].
pub const UNTANGLE_ROUNDS: usize = 16;

/// Collapses the edges of `mesh` shorter than `min_len` (shortest first)
/// into their midpoints: the slivers around a sample at the iso-value
/// (marching cubes keeps its vertices `T_MARGIN` of an edge off the
/// samples) and where a projection or refinement drew vertices together.
/// Edges 1e-3 of a voxel long are no error, but tools that test faces
/// with an absolute tolerance take such faces for coplanar neighbours that
/// overlap (Open3D's `is_self_intersecting` flagged 25 pairs on the MNI
/// brain's mesh at iso 90 that do not meet in exact arithmetic), and they
/// shade badly. An edge is collapsed only when it lies between two faces,
/// its ends share no neighbour but those two faces' third corners (the link
/// condition: a closed manifold mesh stays one, its genus kept), and no
/// other face around it turns over or loses its area. The removed vertices
/// and faces are compacted away; returns the old index of each vertex kept
/// (`kept[new] = old`) and how many edges were collapsed.
pub fn collapse_short_edges(mesh: &mut Mesh, min_len: f32) -> (Vec<u32>, usize) {
    let n = mesh.pos.len();
    let len2 = |p: [f32; 3], q: [f32; 3]| (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f32>();
    let mut faces_of: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (f, t) in mesh.tri.iter().enumerate() {
        for &v in t {
            faces_of[v as usize].push(f as u32);
        }
    }
    // the vertices of a border (an edge of one face): no collapse touches
    // them, nor a face's corner beside an edge to collapse (a border's ear
    // would lose its only face)
    let mut uses: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &mesh.tri {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *uses.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let mut border = vec![false; n];
    for (&(a, b), &u) in &uses {
        if u != 2 {
            border[a as usize] = true;
            border[b as usize] = true;
        }
    }
    drop(uses);
    let mut alive = vec![true; mesh.tri.len()];
    let mut gone = vec![false; n];
    let mut collapsed = 0;
    let normal = |pos: &[[f32; 3]], t: [u32; 3], moved: u32, to: [f32; 3]| {
        let c = t
            .map(|v| if v == moved { to } else { pos[v as usize] })
            .map(|p| p.map(|x| x as f64));
        let (u, w) = (
            [c[1][0] - c[0][0], c[1][1] - c[0][1], c[1][2] - c[0][2]],
            [c[2][0] - c[0][0], c[2][1] - c[0][1], c[2][2] - c[0][2]],
        );
        [
            u[1] * w[2] - u[2] * w[1],
            u[2] * w[0] - u[0] * w[2],
            u[0] * w[1] - u[1] * w[0],
        ]
    };
    // passes, as collapses leave edges short that were not (a midpoint
    // beside another sliver)
    for _ in 0..COLLAPSE_PASSES {
        let mut short: Vec<(f32, u32, u32)> = Vec::new();
        for (t, _) in mesh.tri.iter().zip(&alive).filter(|(_, &a)| a) {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let l = len2(mesh.pos[a as usize], mesh.pos[b as usize]);
                if a < b && l < min_len * min_len {
                    short.push((l, a, b));
                }
            }
        }
        short.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
        let at_start = collapsed;
        for &(_, a, b) in &short {
            let (ia, ib) = (a as usize, b as usize);
            if gone[ia]
                || gone[ib]
                || border[ia]
                || border[ib]
                || len2(mesh.pos[ia], mesh.pos[ib]) >= min_len * min_len
            {
                continue;
            }
            let live = |v: usize| faces_of[v].iter().copied().filter(|&f| alive[f as usize]);
            let both: Vec<u32> = live(ia)
                .filter(|&f| mesh.tri[f as usize].contains(&b))
                .collect();
            if both.len() != 2 {
                continue; // a border edge, a non-manifold one, or gone
            }
            let thirds: Vec<u32> = both
                .iter()
                .map(|&f| {
                    *mesh.tri[f as usize]
                        .iter()
                        .find(|&&v| v != a && v != b)
                        .unwrap()
                })
                .collect();
            let ring = |v: usize| {
                let mut r: Vec<u32> = live(v)
                    .flat_map(|f| mesh.tri[f as usize])
                    .filter(|&x| x != v as u32)
                    .collect();
                r.sort_unstable();
                r.dedup();
                r
            };
            let (ra, rb) = (ring(ia), ring(ib));
            let common: Vec<u32> = ra
                .iter()
                .copied()
                .filter(|x| rb.binary_search(x).is_ok() && *x != a && *x != b)
                .collect();
            let mut want = thirds.clone();
            want.sort_unstable();
            want.dedup();
            if thirds[0] == thirds[1]
                || common != want
                || thirds.iter().any(|&c| border[c as usize])
            {
                continue;
            }
            let p: [f32; 3] = std::array::from_fn(|k| 0.5 * (mesh.pos[ia][k] + mesh.pos[ib][k]));
            // the other faces of either end: none turns over or loses its area
            let turns = [a, b].iter().any(|&v| {
                live(v as usize).filter(|f| !both.contains(f)).any(|f| {
                    let t = mesh.tri[f as usize];
                    let before = normal(&mesh.pos, t, u32::MAX, p);
                    let after = normal(&mesh.pos, t, v, p);
                    let dot: f64 = (0..3).map(|k| before[k] * after[k]).sum();
                    let area2: f64 = after.iter().map(|x| x * x).sum();
                    !(dot > 0.0 && area2 > 0.0)
                })
            });
            let moved: Vec<u32> = live(ib).filter(|f| !both.contains(f)).collect();
            // nor does a face of b become one a has (a tetrahedron's edge: its
            // ends' links share an edge, which the vertex test above misses)
            let key = |t: [u32; 3]| {
                let mut k = t.map(|v| if v == b { a } else { v });
                k.sort_unstable();
                k
            };
            let twins = moved.iter().any(|&f| {
                let k = key(mesh.tri[f as usize]);
                live(ia).any(|g| !both.contains(&g) && key(mesh.tri[g as usize]) == k)
            });
            if turns || twins {
                continue;
            }
            for &f in &both {
                alive[f as usize] = false;
            }
            for f in moved {
                for v in &mut mesh.tri[f as usize] {
                    if *v == b {
                        *v = a;
                    }
                }
                faces_of[ia].push(f);
            }
            let m: [f32; 3] = std::array::from_fn(|k| mesh.nrm[ia][k] + mesh.nrm[ib][k]);
            let l = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
            if l > 0.0 {
                mesh.nrm[ia] = m.map(|x| x / l);
            }
            mesh.pos[ia] = p;
            gone[ib] = true;
            collapsed += 1;
        }
        if collapsed == at_start {
            break;
        }
    }
    if collapsed == 0 {
        return ((0..n as u32).collect(), 0);
    }
    let kept: Vec<u32> = (0..n as u32).filter(|&v| !gone[v as usize]).collect();
    let mut new = vec![u32::MAX; n];
    for (i, &v) in kept.iter().enumerate() {
        new[v as usize] = i as u32;
    }
    mesh.pos = kept.iter().map(|&v| mesh.pos[v as usize]).collect();
    mesh.nrm = kept.iter().map(|&v| mesh.nrm[v as usize]).collect();
    let tri = std::mem::take(&mut mesh.tri);
    mesh.tri = tri
        .into_iter()
        .zip(&alive)
        .filter(|(_, &a)| a)
        .map(|(t, _)| t.map(|v| new[v as usize]))
        .collect();
    (kept, collapsed)
}

/// [`collapse_short_edges`] on a mesh whose vertices moved from `base`
/// (their positions before a projection or refinement; compacted alike),
/// then [`untangle`] about the vertices a collapse moved. Returns the
/// edges collapsed and the vertex moves taken back.
pub fn collapse_slivers(mesh: &mut Mesh, base: &mut Vec<[f32; 3]>, min_len: f32) -> (usize, usize) {
    let before = mesh.pos.clone();
    let (kept, collapsed) = collapse_short_edges(mesh, min_len);
    if collapsed == 0 {
        return (0, 0);
    }
    *base = kept.iter().map(|&v| base[v as usize]).collect();
    let moved: Vec<bool> = kept
        .iter()
        .zip(&mesh.pos)
        .map(|(&v, p)| before[v as usize] != *p)
        .collect();
    let near: Vec<u32> = (0..mesh.tri.len() as u32)
        .filter(|&f| mesh.tri[f as usize].iter().any(|&v| moved[v as usize]))
        .collect();
    let (untangled, _) = untangle(&mut mesh.pos, base, &mesh.tri, Some(near));
    (collapsed, untangled)
}

/// Most passes of [`collapse_short_edges`].
const COLLAPSE_PASSES: usize = 4;

/// Edges shorter than this fraction of the grid edge (a voxel, or the
/// cloud mesher's cell) are collapsed ([`collapse_short_edges`]).
pub const SLIVER_EDGE: f32 = 0.01;

/// The volume the faces of `mesh` enclose about its vertices' centroid
/// (the divergence theorem: positive where they face out; of an open
/// mesh, positive where its faces face away from its centroid on the
/// whole, the orientation hints' sense).
pub fn signed_volume(mesh: &Mesh) -> f64 {
    let n = mesh.pos.len().max(1) as f64;
    let c: [f64; 3] =
        std::array::from_fn(|a| mesh.pos.iter().map(|p| p[a] as f64).sum::<f64>() / n);
    mesh.tri
        .iter()
        .map(|t| {
            let [p, q, r] = t.map(|v| {
                let x = mesh.pos[v as usize];
                [0, 1, 2].map(|a| x[a] as f64 - c[a])
            });
            p[0] * (q[1] * r[2] - q[2] * r[1]) - p[1] * (q[0] * r[2] - q[2] * r[0])
                + p[2] * (q[0] * r[1] - q[1] * r[0])
        })
        .sum::<f64>()
        / 6.0
}

/// The least twice-area of a fill face over its longest edge squared (a
/// smallest angle of about 6e-4 degrees).
pub const FILL_MIN_SHAPE: f64 = 1e-5;

/// Most triangulations [`fill_loop`] tries before it gives up on a loop.
pub const FILL_ROUNDS: usize = 64;

/// Most steps [`fill_loop`] takes on a loop (its rounds and its walls'
/// sweeps, `m^3 / 6` each; some 25 ns a step here, about a second). A
/// saddle's border of 342 corners took 43 s without it.
pub const FILL_WORK: usize = 50_000_000;

/// Triangulates the closed loop `lp` (vertex indices into `pos`, in the
/// order the fill's faces wind, as an ear `[lp[i-1], lp[i], lp[i+1]]`
/// does) with the least total area (Barequet and Sharir's dynamic program,
/// as in Liepa's hole filling: `O(m^3)` for `m` corners), leaving out
/// slivers (under [`FILL_MIN_SHAPE`]) and chords that `is_edge` says exist already (they
/// would make the mesh non-manifold). Faces may not cross a face of `near`
/// or each other: chords that pierce a face of `near` are left out from the
/// start, and a triangle found crossing is forbidden and the program runs
/// again, at most [`FILL_ROUNDS`] times. Returns the faces and how many of
/// them still cross (0 but where no triangulation avoided them in time: the
/// last one found), None where the loop has no triangulation at all. Ear
/// clipping by the shortest diagonal folded fills of loops that are not
/// flat (the horse's and the dragon's sampling holes: 36 and 229 crossing
/// pairs).
pub fn fill_loop(
    pos: &[[f32; 3]],
    lp: &[u32],
    is_edge: &dyn Fn(u32, u32) -> bool,
    near: &[[u32; 3]],
) -> Option<(Vec<[u32; 3]>, usize)> {
    let m = lp.len();
    if m < 3 {
        return None;
    }
    let p64 = |v: u32| pos[v as usize].map(|x| x as f64);
    type Aabb = ([f32; 3], [f32; 3]);
    let boxed = |c: &[[f32; 3]]| -> Aabb {
        let lo = std::array::from_fn(|a| c.iter().map(|p| p[a]).fold(f32::INFINITY, f32::min));
        let hi = std::array::from_fn(|a| c.iter().map(|p| p[a]).fold(f32::NEG_INFINITY, f32::max));
        (lo, hi)
    };
    let corners = |t: [u32; 3]| t.map(|v| pos[v as usize]);
    let near_boxes: Vec<Aabb> = near.iter().map(|&t| boxed(&corners(t))).collect();
    let meets = |a: &Aabb, b: &Aabb| (0..3).all(|k| a.0[k] <= b.1[k] && b.0[k] <= a.1[k]);
    // chords: neither a loop edge nor an edge already, nor through a face
    // (that test only where it costs at most FILL_WORK box tests: the
    // rounds find such chords' triangles anyway)
    let chord = |i: usize, j: usize| j != i + 1 && !(i == 0 && j == m - 1);
    let pierce = m * m / 2 * near.len() <= FILL_WORK;
    let mut taken = vec![false; m * m];
    for i in 0..m {
        for j in i + 2..m {
            if !chord(i, j) {
                continue;
            }
            let (a, b) = (lp[i], lp[j]);
            let sb = boxed(&[pos[a as usize], pos[b as usize]]);
            taken[i * m + j] = is_edge(a, b)
                || pierce
                    && near.iter().zip(&near_boxes).any(|(f, fb)| {
                        meets(&sb, fb)
                            && !f.contains(&a)
                            && !f.contains(&b)
                            && crosses(p64(a), p64(b), f.map(p64))
                    });
        }
    }
    let tri = |i: usize, k: usize, j: usize| [lp[i], lp[k], lp[j]];
    // twice the area, 0 for a sliver (under FILL_MIN_SHAPE of its longest
    // edge squared: three border corners nearly in a row, along a straight
    // rim, gave faces of 1e-6 of that, which tools that test faces with a
    // tolerance take for overlapping their neighbours)
    let area = |i: usize, k: usize, j: usize| {
        let t = tri(i, k, j);
        let n = triangle_cross(pos, t);
        let w = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let c = t.map(|v| pos[v as usize].map(|x| x as f64));
        let longest = (0..3)
            .map(|e| {
                (0..3)
                    .map(|a| (c[e][a] - c[(e + 1) % 3][a]).powi(2))
                    .sum::<f64>()
            })
            .fold(0.0, f64::max);
        if w > FILL_MIN_SHAPE * longest {
            w
        } else {
            0.0
        }
    };
    let at = |i: usize, k: usize, j: usize| (i * m + k) * m + j;
    let mut banned = Bits::new(m * m * m);
    // the faces of near that a triangle found has crossed
    let mut walls: std::collections::HashSet<usize> = Default::default();
    let mut last = None;
    // the steps of the program and of the walls' sweeps, each m^3 / 6
    let step = (m * m * m / 6).max(1);
    let mut work = 0usize;
    for _ in 0..FILL_ROUNDS {
        if work > FILL_WORK {
            break;
        }
        work += step;
        // best[i][j]: least area of the polygon lp[i..=j] closed by chord (i, j)
        let mut best = vec![f64::INFINITY; m * m];
        let mut split = vec![0usize; m * m];
        for i in 0..m - 1 {
            best[i * m + i + 1] = 0.0;
        }
        for len in 2..m {
            for i in 0..m - len {
                let j = i + len;
                if chord(i, j) && taken[i * m + j] {
                    continue;
                }
                for k in i + 1..j {
                    let (a, b) = (best[i * m + k], best[k * m + j]);
                    if !(a + b < best[i * m + j]) || banned.get(at(i, k, j)) {
                        continue;
                    }
                    let w = area(i, k, j);
                    if w > 0.0 && a + b + w < best[i * m + j] {
                        best[i * m + j] = a + b + w;
                        split[i * m + j] = k;
                    }
                }
            }
        }
        if !best[m - 1].is_finite() {
            break;
        }
        let mut faces: Vec<(usize, usize, usize)> = Vec::with_capacity(m - 2);
        let mut stack = vec![(0usize, m - 1)];
        while let Some((i, j)) = stack.pop() {
            if j < i + 2 {
                continue;
            }
            let k = split[i * m + j];
            faces.push((i, k, j));
            stack.push((i, k));
            stack.push((k, j));
        }
        let boxes: Vec<Aabb> = faces
            .iter()
            .map(|&(i, k, j)| boxed(&corners(tri(i, k, j))))
            .collect();
        let mut bad = vec![false; faces.len()];
        let mut new_walls = Vec::new();
        for (x, &(i, k, j)) in faces.iter().enumerate() {
            let t = tri(i, k, j);
            for (w, (&f, fb)) in near.iter().zip(&near_boxes).enumerate() {
                if meets(&boxes[x], fb) && faces_cross(pos, t, f) {
                    bad[x] = true;
                    if walls.insert(w) {
                        new_walls.push(w);
                    }
                }
            }
            for (y, &(a, b, c)) in faces.iter().enumerate().skip(x + 1) {
                if meets(&boxes[x], &boxes[y]) && faces_cross(pos, t, tri(a, b, c)) {
                    bad[x] = true;
                    bad[y] = true;
                }
            }
        }
        let crossing = bad.iter().filter(|&&b| b).count();
        let found: Vec<[u32; 3]> = faces.iter().map(|&(i, k, j)| tri(i, k, j)).collect();
        if crossing == 0 {
            return Some((found, 0));
        }
        if last
            .as_ref()
            .is_none_or(|l: &(Vec<[u32; 3]>, usize)| crossing < l.1)
        {
            last = Some((found, crossing));
        }
        for (&(i, k, j), _) in faces.iter().zip(&bad).filter(|(_, &b)| b) {
            banned.set(at(i, k, j));
        }
        // a face of near that one triangle crossed is likely to cross
        // others (a wall through the hole's span): every triangle of the
        // loop that crosses it is forbidden at once, not round by round
        for &w in &new_walls {
            if work > FILL_WORK {
                break;
            }
            ban_crossing(pos, lp, near[w], &mut banned);
            work += step;
        }
    }
    last
}

/// A fixed set of bits (a loop's forbidden triangles: `m^3` of them, a
/// bit each, 16 MB at 512 corners).
struct Bits(Vec<u64>);

impl Bits {
    fn new(n: usize) -> Bits {
        Bits(vec![0; n.div_ceil(64)])
    }

    fn get(&self, i: usize) -> bool {
        self.0[i / 64] >> (i % 64) & 1 == 1
    }

    fn set(&mut self, i: usize) {
        self.0[i / 64] |= 1 << (i % 64);
    }
}

/// Sets bit `(i m + k) m + j` of `banned` for every triangle `[lp[i], lp[k],
/// lp[j]]` (`i < k < j`) of the loop that crosses face `f`, exactly as
/// [`faces_cross`] tells, from tables of `O(m^2)` orientations: an edge of
/// the triangle through `f` (per pair of corners) or an edge `p q` of `f`
/// through the triangle (the signs of `det[q - p, a - p, b - p]` per pair
/// of corners, then the triangle's plane).
fn ban_crossing(pos: &[[f32; 3]], lp: &[u32], f: [u32; 3], banned: &mut Bits) {
    let m = lp.len();
    let p64 = |v: u32| pos[v as usize].map(|x| x as f64);
    let fc = f.map(p64);
    let lc: Vec<[f64; 3]> = lp.iter().map(|&v| p64(v)).collect();
    let shares: Vec<bool> = lp.iter().map(|v| f.contains(v)).collect();
    // through[x m + y]: segment (x, y) crosses f
    let mut through = vec![false; m * m];
    for x in 0..m {
        for y in x + 1..m {
            through[x * m + y] = crosses(lc[x], lc[y], fc);
        }
    }
    // per edge of f, the sign of det[q - p, a - p, b - p] for corners a, b
    let signs: Vec<Vec<i8>> = (0..3)
        .map(|e| {
            let (p, q) = (fc[e], fc[(e + 1) % 3]);
            let mut t = vec![0i8; m * m];
            for x in 0..m {
                for y in 0..m {
                    let o = orient(p, q, lc[x], lc[y]);
                    t[x * m + y] = (o > 0.0) as i8 - (o < 0.0) as i8;
                }
            }
            t
        })
        .collect();
    for i in 0..m {
        for j in i + 2..m {
            for k in i + 1..j {
                let at = (i * m + k) * m + j;
                if banned.get(at) || shares[i] || shares[k] || shares[j] {
                    continue;
                }
                let edge_through = through[i * m + k] || through[k * m + j] || through[i * m + j];
                let face_through = || {
                    (0..3).any(|e| {
                        let t = &signs[e];
                        let (a, b, c) = (t[i * m + k], t[k * m + j], t[j * m + i]);
                        a != 0 && a == b && b == c && {
                            let (p, q) = (fc[e], fc[(e + 1) % 3]);
                            let (s1, s2) = (
                                orient(lc[i], lc[k], lc[j], p),
                                orient(lc[i], lc[k], lc[j], q),
                            );
                            s1 * s2 < 0.0
                        }
                    })
                };
                if edge_through || face_through() {
                    banned.set(at);
                }
            }
        }
    }
}

/// What [`Mesh::quality`] finds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MeshQuality {
    pub edges: EdgeReport,
    /// Vertices whose faces make more than one fan ([`Mesh::non_manifold_vertices`]).
    pub non_manifold_vertices: usize,
    pub zero_area: usize,
    /// Faces with the same three vertices as another (either winding).
    pub duplicate_faces: usize,
    /// Referenced vertices at the same position as another.
    pub coincident_vertices: usize,
    pub unreferenced: usize,
    pub components: usize,
    pub euler: i64,
    /// Pairs of faces that cross and share no vertex ([`self_intersections`]).
    pub self_intersecting: usize,
}

impl MeshQuality {
    /// Closed, manifold, consistently oriented, nothing degenerate: the
    /// topology of a solid's surface.
    pub fn is_closed(&self) -> bool {
        let e = self.edges;
        e.boundary == 0
            && e.non_manifold == 0
            && self.non_manifold_vertices == 0
            && e.inconsistent == 0
            && self.zero_area == 0
            && self.duplicate_faces == 0
            && self.coincident_vertices == 0
            && self.unreferenced == 0
    }

    /// [`Self::is_closed`] and no faces crossing: what Open3D's
    /// `is_watertight` asks too.
    pub fn is_watertight(&self) -> bool {
        self.is_closed() && self.self_intersecting == 0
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

    /// Two triangles that share one vertex are two components (MeshLab's
    /// count); sharing an edge, one.
    #[test]
    fn components_are_joined_through_edges() {
        let pos = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, -1.0, 0.0],
        ];
        let bowtie = Mesh {
            pos: pos.clone(),
            nrm: vec![[0.0, 0.0, 1.0]; 5],
            tri: vec![[0, 1, 2], [0, 3, 4]],
        };
        assert_eq!(bowtie.face_pieces(), vec![0, 1]);
        assert_eq!(bowtie.quality().components, 2);
        let strip = Mesh {
            pos,
            nrm: vec![[0.0, 0.0, 1.0]; 5],
            tri: vec![[0, 1, 2], [0, 2, 3]],
        };
        assert_eq!(strip.face_pieces(), vec![0, 0]);
        assert_eq!(strip.quality().components, 1);
    }
    use crate::synth::{Shape, Spec};

    #[test]
    fn crossing_faces_are_found_as_a_brute_force_finds_them() {
        // a triangle through another, one touching it with a corner, one
        // sharing a vertex with it (and crossing it: not counted), one far
        let pos = vec![
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.5, 0.5, -1.0],
            [0.6, 0.5, 1.0],
            [0.5, 0.6, 1.0],
            [1.5, 0.2, 0.0],
            [1.6, 0.2, 1.0],
            [1.5, 0.3, 1.0],
            [0.3, 0.1, 1.0],
            [0.1, 0.3, -1.0],
            [9.0, 9.0, 9.0],
            [9.5, 9.0, 9.0],
            [9.0, 9.5, 9.0],
        ];
        let tri = vec![[0, 1, 2], [3, 4, 5], [6, 7, 8], [0, 9, 10], [11, 12, 13]];
        assert!(triangles_cross(
            tri[0].map(|v| pos[v as usize]),
            tri[1].map(|v| pos[v as usize])
        ));
        assert_eq!(
            self_intersections(&pos, &tri),
            vec![[0, 1]],
            "touching or sharing a vertex is no crossing"
        );
        // a soup of random small triangles: the grid's pairs are the brute force's
        let mut x = 12345u64;
        let mut r = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut pos = Vec::new();
        let mut tri = Vec::new();
        for f in 0..400u32 {
            let c = [r() * 6.0, r() * 6.0, r() * 6.0];
            for _ in 0..3 {
                pos.push([c[0] + r() - 0.5, c[1] + r() - 0.5, c[2] + r() - 0.5]);
            }
            tri.push([3 * f, 3 * f + 1, 3 * f + 2]);
        }
        let mut want = Vec::new();
        for i in 0..tri.len() {
            for j in i + 1..tri.len() {
                let (a, b) = (
                    tri[i].map(|v| pos[v as usize]),
                    tri[j].map(|v| pos[v as usize]),
                );
                if triangles_cross(a, b) {
                    want.push([i as u32, j as u32]);
                }
            }
        }
        assert!(want.len() > 20, "the soup has crossings: {}", want.len());
        assert_eq!(self_intersections(&pos, &tri), want);
    }

    /// Each loop edge in one face, each chord in two, m - 2 faces, none
    /// crossing another.
    fn assert_fills(pos: &[[f32; 3]], lp: &[u32], fill: &[[u32; 3]]) {
        let m = lp.len();
        assert_eq!(fill.len(), m - 2);
        let mut uses: HashMap<(u32, u32), usize> = HashMap::new();
        for t in fill {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *uses.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &uses {
            let ia = lp.iter().position(|&v| v == a).unwrap();
            let ib = lp.iter().position(|&v| v == b).unwrap();
            let border = (ia + 1) % m == ib || (ib + 1) % m == ia;
            assert_eq!(n, if border { 1 } else { 2 }, "edge {a}-{b}");
        }
        for (x, &a) in fill.iter().enumerate() {
            for &b in &fill[x + 1..] {
                assert!(!faces_cross(pos, a, b), "{a:?} crosses {b:?}");
            }
        }
    }

    #[test]
    fn hole_fills_take_the_least_area_and_go_around_walls() {
        // a crown: 16 corners on a circle, up and down by turns
        let m = 16;
        let mut pos: Vec<[f32; 3]> = (0..m)
            .map(|i| {
                let a = i as f32 / m as f32 * std::f32::consts::TAU;
                [
                    5.0 * a.cos(),
                    5.0 * a.sin(),
                    if i % 2 == 0 { 1.5 } else { -1.5 },
                ]
            })
            .collect();
        let lp: Vec<u32> = (0..m as u32).collect();
        let none = |_: u32, _: u32| false;
        let (free, left) = fill_loop(&pos, &lp, &none, &[]).unwrap();
        assert_eq!(left, 0);
        assert_fills(&pos, &lp, &free);
        // the least area: no other triangulation of the loop (a fan from
        // each corner, say) has less
        let area = |f: &[[u32; 3]], pos: &[[f32; 3]]| {
            f.iter()
                .map(|&t| {
                    let n = triangle_cross(pos, t);
                    (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
                })
                .sum::<f64>()
        };
        for c in 0..m {
            let fan: Vec<[u32; 3]> = (1..m - 1)
                .map(|k| [lp[c], lp[(c + k) % m], lp[(c + k + 1) % m]])
                .collect();
            assert!(area(&free, &pos) <= area(&fan, &pos) + 1e-9);
        }
        // a small wall through the middle of the first face the free fill
        // has: the fill goes around it and still closes the loop
        let t = free[0].map(|v| pos[v as usize]);
        let c: [f32; 3] = std::array::from_fn(|a| (t[0][a] + t[1][a] + t[2][a]) / 3.0);
        let n = triangle_cross(&pos, free[0]);
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let n = n.map(|x| (x / l) as f32);
        let w0 = pos.len() as u32;
        pos.push([c[0] + n[0], c[1] + n[1], c[2] + n[2]]);
        pos.push([c[0] - n[0] + 0.3, c[1] - n[1], c[2] - n[2]]);
        pos.push([c[0] - n[0] - 0.3, c[1] - n[1] + 0.3, c[2] - n[2]]);
        let wall = [w0, w0 + 1, w0 + 2];
        assert!(
            free.iter().any(|&f| faces_cross(&pos, f, wall)),
            "the wall is in the way"
        );
        let (around, left) = fill_loop(&pos, &lp, &none, &[wall]).unwrap();
        assert_eq!(left, 0);
        assert_fills(&pos, &lp, &around);
        assert!(around.iter().all(|&f| !faces_cross(&pos, f, wall)));
        assert!(area(&around, &pos) > area(&free, &pos));
        // chords that are edges already are not taken: the fill uses none
        let taken = |a: u32, b: u32| (a.min(b), a.max(b)) == (0, 8);
        let (f, _) = fill_loop(&pos, &lp, &taken, &[]).unwrap();
        assert_fills(&pos, &lp, &f);
        assert!(!f.iter().any(|t| t.contains(&0) && t.contains(&8)));
        // a loop on one line has no triangulation with area
        let line: Vec<[f32; 3]> = (0..5).map(|i| [i as f32, 0.0, 0.0]).collect();
        assert!(fill_loop(&line, &[0, 1, 2, 3, 4], &none, &[]).is_none());
    }

    #[test]
    fn walls_ban_the_triangles_faces_cross_finds() {
        // a random loop and random faces: the tables' verdicts are
        // faces_cross's, triangle by triangle
        let mut x = 99u64;
        let mut r = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 40) as f32 / (1u64 << 24) as f32 * 4.0 - 2.0
        };
        let m = 12;
        let mut pos: Vec<[f32; 3]> = (0..m).map(|_| [r(), r(), r()]).collect();
        let lp: Vec<u32> = (0..m as u32).collect();
        let mut found = 0;
        for w in 0..40u32 {
            // some walls share a corner with the loop
            let a = if w % 5 == 0 {
                w % m as u32
            } else {
                pos.len() as u32
            };
            if a as usize == pos.len() {
                pos.push([r(), r(), r()]);
            }
            pos.push([r(), r(), r()]);
            pos.push([r(), r(), r()]);
            let f = [a, pos.len() as u32 - 2, pos.len() as u32 - 1];
            let mut banned = Bits::new(m * m * m);
            ban_crossing(&pos, &lp, f, &mut banned);
            for i in 0..m {
                for j in i + 2..m {
                    for k in i + 1..j {
                        let want = faces_cross(&pos, [lp[i], lp[k], lp[j]], f);
                        assert_eq!(
                            banned.get((i * m + k) * m + j),
                            want,
                            "wall {w}: {i} {k} {j}"
                        );
                        found += want as usize;
                    }
                }
            }
        }
        assert!(found > 100, "the walls cross triangles: {found}");
    }

    #[test]
    fn untangle_takes_crossing_moves_back() {
        // two parallel squares 1 apart; the upper one's corner pulled down
        // through the lower one
        let pos0 = vec![
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.2, 0.2, 1.0],
            [1.0, 0.2, 1.0],
            [0.2, 1.0, 1.0],
        ];
        let tri = vec![[0, 1, 2], [3, 4, 5]];
        let mut pos = pos0.clone();
        pos[3] = [0.2, 0.2, -0.5];
        assert_eq!(self_intersections(&pos, &tri).len(), 1);
        let (moved, left) = untangle(&mut pos, &pos0, &tri, None);
        assert_eq!(left, 0);
        assert!(moved >= 1 && pos[3][2] > 0.0 && pos[3][2] < 1.0, "{pos:?}");
    }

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
    fn collapses_keep_the_link_condition() {
        // an octahedron with one short edge: collapsed, still closed
        let mut oct = Mesh {
            pos: vec![
                [0.0, 0.0, 1.0],
                [0.0, 0.0, -1.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [-1.0, 0.0, 0.0],
                [0.0, -1.0, 0.0],
            ],
            nrm: vec![[0.0, 0.0, 1.0]; 6],
            tri: Vec::new(),
        };
        for k in 0..4u32 {
            let (p, q) = (2 + k, 2 + (k + 1) % 4);
            oct.tri.push([0, p, q]);
            oct.tri.push([1, q, p]);
        }
        oct.pos[3] = [0.999, 0.01, 0.0]; // close to vertex 2
        let q0 = oct.quality();
        assert!(q0.is_watertight(), "{q0:?}");
        let (kept, n) = collapse_short_edges(&mut oct, 0.05);
        let q = oct.quality();
        assert_eq!((n, kept.len(), oct.tri.len()), (1, 5, 6), "{q:?}");
        assert!(q.is_watertight() && q.euler == 2, "{q:?}");
        // an open mesh: its border is kept as it is, no vertex is left
        // without a face
        let vol = Spec::cube(Shape::Torus, 40).sample();
        let mut open = marching_cubes(&vol, 127.0);
        open.tri
            .retain(|t| t.iter().all(|&v| open.pos[v as usize][2] < 20.0));
        let q0 = open.quality();
        assert!(q0.edges.boundary > 0, "{q0:?}");
        let mut used = vec![false; open.pos.len()];
        open.tri
            .iter()
            .flatten()
            .for_each(|&v| used[v as usize] = true);
        let unused0 = used.iter().filter(|&&u| !u).count();
        let (_, n) = collapse_short_edges(&mut open, 0.01);
        let q = open.quality();
        assert!(n > 0, "{q:?}");
        assert_eq!(q.edges.boundary, q0.edges.boundary, "{q:?}");
        assert_eq!(q.unreferenced, unused0, "{q:?}");
        assert_eq!((q.edges.non_manifold, q.duplicate_faces), (0, 0), "{q:?}");
        // two faces that share one corner only: a vertex with two fans
        let bow = Mesh {
            pos: vec![
                [0.0; 3],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [-1.0, 0.0, 0.0],
                [0.0, -1.0, 0.0],
            ],
            nrm: vec![[0.0, 0.0, 1.0]; 5],
            tri: vec![[0, 1, 2], [0, 3, 4]],
        };
        assert_eq!(bow.non_manifold_vertices(), 1);
        assert_eq!(oct.non_manifold_vertices(), 0);
        assert_eq!(open.non_manifold_vertices(), 0);
        // a tetrahedron: collapsing any edge leaves two faces back to back
        let mut tet = Mesh {
            pos: vec![
                [0.0, 0.0, 0.0],
                [0.01, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            nrm: vec![[0.0, 0.0, 1.0]; 4],
            tri: vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
        };
        assert!(tet.quality().is_watertight(), "{:?}", tet.quality());
        assert_eq!(collapse_short_edges(&mut tet, 0.05).1, 0);
        assert_eq!(tet.tri.len(), 4);
    }

    #[test]
    fn collapsing_short_edges_keeps_a_closed_mesh_closed() {
        // u8 samples at the iso-value: marching cubes' slivers about them
        for (shape, iso, euler) in [(Shape::Torus, 127.0, 0), (Shape::Sphere, 128.0, 2)] {
            let vol = Spec::cube(shape, 40).sample();
            let mut m = marching_cubes(&vol, iso);
            let before = m.clone();
            let min = 0.01 * vol.voxel_unit() as f32;
            let short = |m: &Mesh| m.short_edges(min);
            let was = short(&m);
            assert!(was > 20, "slivers to collapse: {was}");
            let (kept, n) = collapse_short_edges(&mut m, min);
            let q = m.quality();
            let at = format!("iso {iso}: {q:?}, {n} collapsed of {was}");
            assert!(q.is_watertight(), "{at}");
            assert_eq!((q.components, q.euler), (1, euler), "{at}");
            assert_eq!(kept.len(), m.pos.len());
            assert_eq!(m.pos.len() + n, before.pos.len(), "{at}");
            assert_eq!(m.tri.len() + 2 * n, before.tri.len(), "{at}");
            // nearly every one goes (the link condition or a turned face
            // keeps a few), and nothing moved more than half an edge
            assert!(short(&m) * 20 <= was, "{at}: {} left", short(&m));
            for (i, &o) in kept.iter().enumerate() {
                let (p, b) = (m.pos[i], before.pos[o as usize]);
                let d = (0..3).map(|k| (p[k] - b[k]).powi(2)).sum::<f32>().sqrt();
                assert!(d <= 0.5 * min, "{at}: vertex {o} moved {d}");
            }
        }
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
