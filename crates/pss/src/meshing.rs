//! The triangle mesh of PSS points (`pss mesh`): local Delaunay
//! triangulations in each point's tangent plane (with `spade`), each
//! point's umbrella kept, and a triangle accepted where all three of its
//! vertices agree on it (it is in each of their umbrellas).
//!
//! Points closer than `0.4 s` (s = mean spacing) are merged first (a volume's
//! candidate band projects several voxels to nearly one place). The
//! neighbourhood of a point is its 16 nearest points within `3 s`.

use crate::project::mean_spacing;
use pss_core::grid::Grid;
use pss_core::mesh::Mesh;
use pss_core::PointSet;
use rayon::prelude::*;
use spade::{DelaunayTriangulation, Point2, Triangulation};
use std::collections::HashMap;

/// Neighbours in each local triangulation.
pub const MESH_NEIGHBOURS: usize = 16;

fn tangents(n: [f32; 3]) -> ([f32; 3], [f32; 3]) {
    let sgn = if n[2] >= 0.0 { 1.0 } else { -1.0 };
    let a = -1.0 / (sgn + n[2]);
    let b = n[0] * n[1] * a;
    (
        [1.0 + sgn * n[0] * n[0] * a, sgn * b, -sgn * n[0]],
        [b, sgn + n[1] * n[1] * a, -n[1]],
    )
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Points within `radius` of `p` (indices into the grid's sorted points).
fn near(grid: &Grid, p: [f32; 3], radius: f32, out: &mut Vec<(f32, u32)>) {
    out.clear();
    let lo = grid.cell_of([p[0] - radius, p[1] - radius, p[2] - radius]);
    let hi = grid.cell_of([p[0] + radius, p[1] + radius, p[2] + radius]);
    for z in lo[2]..=hi[2] {
        for y in lo[1]..=hi[1] {
            let row = grid.cell_index([lo[0], y, z]) as usize;
            let (b, e) = (
                grid.start[row],
                grid.start[row + (hi[0] - lo[0]) as usize + 1],
            );
            for k in b..e {
                let q = grid.pts[k as usize];
                let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2);
                if d2 < radius * radius {
                    out.push((d2, k));
                }
            }
        }
    }
}

/// Merges points closer than `d` (keeps the first in input order).
fn thin(pts: &PointSet, d: f32) -> Vec<usize> {
    let grid = Grid::build(&pts.pos, d, 0.0);
    let mut taken = vec![false; pts.len()];
    let mut keep = Vec::new();
    let mut buf = Vec::new();
    let mut sorted_of = vec![0u32; pts.len()];
    for (k, q) in grid.pts.iter().enumerate() {
        sorted_of[Grid::input_index(q)] = k as u32;
    }
    for i in 0..pts.len() {
        near(&grid, pts.pos[i], d, &mut buf);
        if buf.iter().any(|&(_, k)| taken[k as usize]) {
            continue;
        }
        taken[sorted_of[i] as usize] = true;
        keep.push(i);
    }
    keep
}

/// Triangulates PSS points; the report counts what could not be closed.
pub fn mesh_points(pts: &PointSet) -> Option<Mesh> {
    let s = mean_spacing(&pts.pos)? as f32;
    let keep = thin(pts, 0.4 * s);
    let pos: Vec<[f32; 3]> = keep.iter().map(|&i| pts.pos[i]).collect();
    let nrm: Vec<[f32; 3]> = keep.iter().map(|&i| pts.nrm[i]).collect();
    let s = mean_spacing(&pos)? as f32;
    let radius = 3.0 * s;
    let grid = Grid::build(&pos, radius, 0.0);
    // each point's umbrella: triangles (i, j, k), counter-clockwise around n_i
    let umbrellas: Vec<Vec<[u32; 3]>> = (0..pos.len())
        .into_par_iter()
        .map_init(Vec::new, |buf, i| {
            let (p, n) = (pos[i], nrm[i]);
            near(&grid, p, radius, buf);
            buf.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (u, v) = tangents(n);
            let mut t: DelaunayTriangulation<Point2<f64>> = DelaunayTriangulation::new();
            let mut ids: Vec<u32> = Vec::new();
            let mut me = None;
            for &(_, k) in buf.iter().take(MESH_NEIGHBOURS + 1) {
                let q = grid.pts[k as usize];
                let j = Grid::input_index(&q) as u32;
                let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                // neighbours facing away (the other side of a thin part) stay out
                if j as usize != i && dot(nrm[j as usize], n) < 0.3 {
                    continue;
                }
                let Ok(h) = t.insert(Point2::new(dot(d, u) as f64, dot(d, v) as f64)) else {
                    continue;
                };
                if h.index() == ids.len() {
                    ids.push(j);
                }
                if j as usize == i {
                    me = Some(h);
                }
            }
            let Some(me) = me else { return Vec::new() };
            t.inner_faces()
                .filter_map(|f| {
                    let vs = f.vertices().map(|h| h.fix());
                    let r = vs.iter().position(|&h| h == me)?;
                    // rotate so that i comes first, keeping the winding
                    Some([0, 1, 2].map(|k| ids[vs[(r + k) % 3].index()]))
                })
                .collect()
        })
        .collect();
    let mut votes: HashMap<[u32; 3], (u32, [u32; 3])> = HashMap::new();
    for tris in &umbrellas {
        for &t in tris {
            let mut key = t;
            key.sort_unstable();
            votes.entry(key).or_insert((0, t)).0 += 1;
        }
    }
    let mut tri: Vec<[u32; 3]> = Vec::new();
    let mut second: Vec<[u32; 3]> = Vec::new();
    let mut third: Vec<[u32; 3]> = Vec::new();
    for (c, t) in votes.into_values() {
        match c {
            3 => tri.push(t),
            2 => second.push(t),
            _ => third.push(t),
        }
    }
    tri.sort_unstable();
    // where two of three vertices agree (co-circular neighbourhoods choose
    // different diagonals), add the shortest such triangles that keep the
    // mesh manifold and consistently wound
    let perimeter = |t: &[u32; 3]| -> f32 {
        (0..3)
            .map(|k| {
                let (p, q) = (pos[t[k] as usize], pos[t[(k + 1) % 3] as usize]);
                ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
            })
            .sum()
    };
    second.sort_by(|a, b| {
        perimeter(a)
            .partial_cmp(&perimeter(b))
            .unwrap()
            .then(a.cmp(b))
    });
    third.sort_by(|a, b| {
        perimeter(a)
            .partial_cmp(&perimeter(b))
            .unwrap()
            .then(a.cmp(b))
    });
    second.extend(third);
    let mut directed: std::collections::HashSet<(u32, u32)> = std::collections::HashSet::new();
    let mut uses: HashMap<(u32, u32), u8> = HashMap::new();
    let add = |t: [u32; 3],
               directed: &mut std::collections::HashSet<(u32, u32)>,
               uses: &mut HashMap<(u32, u32), u8>| {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            directed.insert((a, b));
            *uses.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    };
    for &t in &tri {
        add(t, &mut directed, &mut uses);
    }
    // two votes first, then one (the shortest of each first)
    for t in second {
        let fits = (0..3).all(|k| {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            !directed.contains(&(a, b)) && uses.get(&(a.min(b), a.max(b))).copied().unwrap_or(0) < 2
        });
        if fits {
            add(t, &mut directed, &mut uses);
            tri.push(t);
        }
    }
    fill_small_holes(&pos, &mut tri);
    Some(Mesh { pos, nrm, tri })
}

/// Holes left where neighbouring umbrellas disagree: on lattice-like points
/// many quads are co-circular and each local Delaunay picks its own
/// diagonal. Boundary loops of up to [`MAX_HOLE`] edges are closed by ear
/// clipping (shortest diagonal first), wound like their surroundings.
pub const MAX_HOLE: usize = 12;

fn fill_small_holes(pos: &[[f32; 3]], tri: &mut Vec<[u32; 3]>) {
    let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
    for t in tri.iter() {
        for k in 0..3 {
            *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
        }
    }
    // the hole runs against its neighbours: boundary edge (a, b) gives hole edge b -> a
    let mut next: HashMap<u32, Vec<u32>> = HashMap::new();
    for (&(a, b), _) in directed
        .iter()
        .filter(|(&(a, b), _)| !directed.contains_key(&(b, a)))
    {
        next.entry(b).or_default().push(a);
    }
    let mut done: std::collections::HashSet<u32> = std::collections::HashSet::new();
    // in vertex order, not the maps' (random) order: the same mesh every run
    for n in next.values_mut() {
        n.sort_unstable();
    }
    let mut starts: Vec<u32> = next.keys().copied().collect();
    starts.sort_unstable();
    let d2 = |a: u32, b: u32| {
        let (p, q) = (pos[a as usize], pos[b as usize]);
        (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)
    };
    for s in starts {
        if done.contains(&s) {
            continue;
        }
        let mut lp = vec![s];
        let mut cur = s;
        let ok = loop {
            let Some(n) = next.get(&cur) else { break false };
            if n.len() != 1 || lp.len() > MAX_HOLE {
                break false;
            }
            cur = n[0];
            if cur == s {
                break true;
            }
            if lp.contains(&cur) {
                break false;
            }
            lp.push(cur);
        };
        for &v in &lp {
            done.insert(v);
        }
        if !ok || lp.len() < 3 {
            continue;
        }
        while lp.len() > 3 {
            let m = lp.len();
            let k = (0..m)
                .min_by(|&x, &y| {
                    let dx = d2(lp[(x + m - 1) % m], lp[(x + 1) % m]);
                    let dy = d2(lp[(y + m - 1) % m], lp[(y + 1) % m]);
                    dx.total_cmp(&dy)
                })
                .unwrap();
            tri.push([lp[(k + m - 1) % m], lp[k], lp[(k + 1) % m]]);
            lp.remove(k);
        }
        tri.push([lp[0], lp[1], lp[2]]);
    }
}
