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
            let (u, v) = pss_core::cpu::common::tangents(n);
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
    fill_holes(&pos, &mut tri, f32::INFINITY, MAX_HOLE);
    Some(Mesh { pos, nrm, tri })
}

/// Holes left where neighbouring umbrellas disagree: on lattice-like points
/// many quads are co-circular and each local Delaunay picks its own
/// diagonal. Boundary loops of up to [`MAX_HOLE`] edges are closed by ear
/// clipping (shortest diagonal first), wound like their surroundings.
pub const MAX_HOLE: usize = 12;

/// Longest boundary loop the implicit mesher closes, in mean spacings (edges
/// at a cell of one spacing; more edges at finer cells): holes in the
/// sampling wider than the PSS's reach (the horse's hoof soles, 70-120
/// edges at one spacing); an open scan's border is longer and stays open.
pub const MAX_IMPLICIT_HOLE: usize = 128;

/// What [`fill_holes`] did with the boundary loops it found.
#[derive(Clone, Copy, Debug, Default)]
struct Fills {
    closed: usize,
    /// Loops longer than the limit (or of more than its corners), left open.
    long: usize,
    /// Loops whose every fill found crossed the surface, left open.
    crossing: usize,
}

/// Most corners of a loop [`fill_holes`] triangulates (its dynamic
/// program takes `O(m^3)` steps and bits).
const MAX_FILL_CORNERS: usize = 512;

/// Closes the boundary loops at most `max_len` long (world units) and of at
/// most `max_edges` edges, wound like their surroundings, by the least-area
/// triangulation whose faces cross no face near the hole nor each other
/// ([`pss_core::mesh::fill_loop`]), else by ear clipping (the shortest
/// diagonal first) where that crosses nothing either. A loop whose fills
/// all cross the surface stays open: a fill through a wall beside the hole
/// (an open scan's rim folded over the surface, a torus's band across its
/// inner wall) is no closed surface either.
fn fill_holes(pos: &[[f32; 3]], tri: &mut Vec<[u32; 3]>, max_len: f32, max_edges: usize) -> Fills {
    let mut fills = Fills::default();
    let max_edges = max_edges.min(MAX_FILL_CORNERS);
    // the faces as sorted corners, when a loop of three asks
    let mut lone: Option<std::collections::HashSet<[u32; 3]>> = None;
    // a diagonal that is already an edge would make it non-manifold
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    let mut edges: std::collections::HashSet<(u32, u32)> = std::collections::HashSet::new();
    for t in tri.iter() {
        for k in 0..3 {
            edges.insert(key(t[k], t[(k + 1) % 3]));
        }
    }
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
    // the face of each directed edge: a border through a vertex it passes
    // twice (two holes that touch at a corner) goes on around the faces
    // it came along, not across to the other hole's wedge
    // (per directed edge a -> b of a face, its third corner: the one
    // before a)
    let mut third: HashMap<(u32, u32), u32> = HashMap::new();
    for t in tri.iter() {
        for k in 0..3 {
            third.insert((t[k], t[(k + 1) % 3]), t[(k + 2) % 3]);
        }
    }
    let turn = |prev: u32, cur: u32| -> Option<u32> {
        // hole edge prev -> cur is face edge cur -> prev
        let mut p = prev;
        for _ in 0..64 {
            let x = *third.get(&(cur, p))?;
            if !directed.contains_key(&(cur, x)) {
                return Some(x); // x -> cur borders the hole: its edge cur -> x
            }
            p = x;
        }
        None
    };
    let mut used: std::collections::HashSet<(u32, u32)> = std::collections::HashSet::new();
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
        for &first in &next[&s] {
            if used.contains(&(s, first)) {
                continue;
            }
            // one border, edge by edge: at a vertex it passes twice, on
            // around the faces it came along (`turn`); the corners as
            // walked, that vertex twice
            let mut lp = vec![s];
            let (mut prev, mut cur) = (s, first);
            let mut long = false;
            used.insert((s, first));
            let ok = loop {
                if cur == s && lp.len() > 1 && turn_or_only(&next, cur, prev, &turn) == Some(first)
                {
                    break true;
                }
                if lp.len() > max_edges {
                    long = true;
                    break false;
                }
                lp.push(cur);
                let Some(nxt) = turn_or_only(&next, cur, prev, &turn) else {
                    break false;
                };
                if !used.insert((cur, nxt)) {
                    break false;
                }
                (prev, cur) = (cur, nxt);
            };
            // a vertex passed twice splits the border into simple loops,
            // each its own hole (two holes touching at a corner): filled
            // each, the vertex's faces make one fan
            let loops = if ok { simple_loops(lp) } else { vec![lp] };
            for l in loops {
                fill_border(
                    pos, tri, &mut edges, &mut lone, &mut fills, l, ok, long, max_len, &d2,
                );
            }
        }
    }
    fills
}

/// A closed walk `lp` (its corners in order, some vertices more than once)
/// cut into simple loops at each vertex it comes back to, each in the
/// walk's order.
fn simple_loops(lp: Vec<u32>) -> Vec<Vec<u32>> {
    let mut stack: Vec<u32> = Vec::new();
    let mut at: HashMap<u32, usize> = HashMap::new();
    let mut out = Vec::new();
    for v in lp {
        if let Some(&i) = at.get(&v) {
            let sub: Vec<u32> = stack.drain(i + 1..).collect();
            for x in &sub {
                at.remove(x);
            }
            let mut l = vec![v];
            l.extend(sub);
            out.push(l);
        } else {
            at.insert(v, stack.len());
            stack.push(v);
        }
    }
    out.push(stack);
    out
}

/// The hole edge after `prev -> cur`: the only one from `cur`, else the one
/// `turn` finds around the faces.
fn turn_or_only(
    next: &HashMap<u32, Vec<u32>>,
    cur: u32,
    prev: u32,
    turn: &dyn Fn(u32, u32) -> Option<u32>,
) -> Option<u32> {
    match next.get(&cur)?.as_slice() {
        [only] => Some(*only),
        _ => turn(prev, cur),
    }
}

/// Fills one border `lp` of [`fill_holes`] (walked whole when `ok`; `long`
/// when it ran past the corners' limit), adding its faces to `tri` and
/// their edges to `edges`, and counts what became of it in `fills`.
#[allow(clippy::too_many_arguments)]
fn fill_border(
    pos: &[[f32; 3]],
    tri: &mut Vec<[u32; 3]>,
    edges: &mut std::collections::HashSet<(u32, u32)>,
    lone: &mut Option<std::collections::HashSet<[u32; 3]>>,
    fills: &mut Fills,
    lp: Vec<u32>,
    ok: bool,
    long: bool,
    max_len: f32,
    d2: &dyn Fn(u32, u32) -> f32,
) {
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    {
        let mut lp = lp;
        // a lone face's border: its fill would be the face again, reversed
        if ok && lp.len() == 3 {
            let mut k = [lp[0], lp[1], lp[2]];
            k.sort_unstable();
            let faces = lone.get_or_insert_with(|| {
                tri.iter()
                    .map(|t| {
                        let mut t = *t;
                        t.sort_unstable();
                        t
                    })
                    .collect()
            });
            if faces.contains(&k) {
                return;
            }
        }
        let length: f32 = (0..lp.len())
            .map(|i| d2(lp[i], lp[(i + 1) % lp.len()]).sqrt())
            .sum();
        if long || (ok && length > max_len) {
            fills.long += 1;
            return;
        }
        if !ok || lp.len() < 3 {
            return;
        }
        // the faces near the hole (their boxes meet the loop's), which a
        // fill face may not cross: ear clipping by the shortest diagonal
        // alone crossed the walls of the horse's hooves (113 pairs)
        let (lo, hi) = lp.iter().fold(
            ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]),
            |(lo, hi), &v| {
                let p = pos[v as usize];
                (
                    std::array::from_fn(|a| lo[a].min(p[a])),
                    std::array::from_fn(|a| hi[a].max(p[a])),
                )
            },
        );
        let corners = |t: [u32; 3]| t.map(|v| pos[v as usize]);
        let mut near: Vec<[u32; 3]> = tri
            .iter()
            .filter(|&&t| {
                let c = corners(t);
                (0..3).all(|a| c.iter().any(|p| p[a] >= lo[a]) && c.iter().any(|p| p[a] <= hi[a]))
            })
            .copied()
            .collect();
        // the least-area triangulation that crosses nothing, else ear
        // clipping (which may cross)
        match pss_core::mesh::fill_loop(pos, &lp, &|a, b| edges.contains(&key(a, b)), &near) {
            Some((fill, 0)) => {
                for t in &fill {
                    for k in 0..3 {
                        edges.insert(key(t[k], t[(k + 1) % 3]));
                    }
                }
                tri.extend(fill);
                fills.closed += 1;
                return;
            }
            Some(_) => {
                fills.crossing += 1;
                return;
            }
            None => {}
        }
        let crosses_near = |f: [u32; 3], near: &[[u32; 3]]| {
            near.iter().any(|&t| pss_core::mesh::faces_cross(pos, f, t))
        };
        let mut fill = Vec::new();
        let mut new_edges = Vec::new();
        let mut crossed = false;
        let ok = loop {
            let m = lp.len();
            if m == 3 {
                if area2(pos, [lp[0], lp[1], lp[2]]) == 0.0 {
                    break false;
                }
                fill.push([lp[0], lp[1], lp[2]]);
                break true;
            }
            // an ear is a new edge with some area (three points in a row are not)
            let free = |x: usize| {
                let (a, b, c) = (lp[(x + m - 1) % m], lp[x], lp[(x + 1) % m]);
                let e = key(a, c);
                !edges.contains(&e) && !new_edges.contains(&e) && area2(pos, [a, b, c]) > 0.0
            };
            // the shortest diagonal whose ear crosses no face near the
            // hole, else the shortest
            let mut ears: Vec<usize> = (0..m).filter(|&x| free(x)).collect();
            ears.sort_by(|&x, &y| {
                let dx = d2(lp[(x + m - 1) % m], lp[(x + 1) % m]);
                let dy = d2(lp[(y + m - 1) % m], lp[(y + 1) % m]);
                dx.total_cmp(&dy).then(x.cmp(&y))
            });
            let ear = |x: usize| [lp[(x + m - 1) % m], lp[x], lp[(x + 1) % m]];
            let Some(&k) = ears.iter().find(|&&x| !crosses_near(ear(x), &near)) else {
                crossed = !ears.is_empty();
                break false;
            };
            near.push(ear(k));
            fill.push(ear(k));
            new_edges.push(key(lp[(k + m - 1) % m], lp[(k + 1) % m]));
            lp.remove(k);
        };
        if !ok {
            fills.crossing += crossed as usize;
            return;
        }
        edges.extend(new_edges);
        tri.extend(fill);
        fills.closed += 1;
    }
}

/// Options of [`implicit_mesh`].
#[derive(Clone, Debug)]
pub struct ImplicitOptions {
    /// Smoothing length (world units); default [`crate::project::H_PER_SPACING`] mean spacings.
    pub h: Option<f64>,
    /// Range query radius (world units); default 2h.
    pub radius: Option<f64>,
    /// Edge of the marching-cubes grid in mean spacings (default 1); grown
    /// when the grid would exceed [`MAX_GRID_VERTICES`].
    pub cell: f64,
    /// Boundary loops up to this long (mean spacings) are closed; 0 keeps
    /// every one open. Default [`MAX_IMPLICIT_HOLE`].
    pub max_hole: f64,
    /// Adaptive smoothing length: a sample in a part sampled at least
    /// [`ADAPT_FROM`] times more sparsely than the cloud's median gets an `h`
    /// that grows with its spacing (at most [`MAX_H_RATIO`] times). Off by
    /// default: it closes a cloud whose density steps 10x (17 boundary edges
    /// without), but changed the horse's genus and opened 246 edges on the
    /// dragon (docs/ALGORITHM.md 6b).
    pub adaptive: bool,
}

impl Default for ImplicitOptions {
    fn default() -> Self {
        ImplicitOptions {
            h: None,
            radius: None,
            cell: 1.0,
            max_hole: MAX_IMPLICIT_HOLE as f64,
            adaptive: false,
        }
    }
}

/// A sample whose 8th nearest neighbour is farther than this many mean
/// spacings and this many times farther than its neighbours' (the median of
/// theirs) is a stray point: the implicit mesher leaves it out.
pub const ISOLATED: f32 = 8.0;

pub use crate::project::{ADAPT_FROM, MAX_H_RATIO};

/// Most (sample, cell) registrations of the implicit mesher's supports;
/// beyond, every sample takes the global `h`.
pub const MAX_REGISTRATIONS: usize = 1 << 26;

/// Fewest samples of a part of the neighbour graph that counts as one of
/// the cloud's separate parts (a mesh component is expected of it).
pub const MIN_PART_SAMPLES: usize = 32;

/// Grid vertices evaluated around each sample (cells; at finer cells than
/// one mean spacing, as many spacings: a band of 4 cells of 0.25 spacing
/// cut the zero set, 64 boundary edges on the kitten and 310 on the horse,
/// now none).
pub const BAND_CELLS: f32 = 4.0;

/// Most grid vertices the implicit mesher allocates (1 + 4 bytes each).
pub const MAX_GRID_VERTICES: usize = 1 << 26;

/// What [`implicit_mesh`] measured.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ImplicitStats {
    pub points: usize,
    pub h: f64,
    /// Grid edge (world units) and the grid's vertices evaluated.
    pub cell: f64,
    pub evaluated: usize,
    /// The grid edge in mean spacings (the cell asked for, or larger when the
    /// grid would have exceeded [`MAX_GRID_VERTICES`]).
    pub cell_spacings: f64,
    /// Normals the spanning tree flipped to agree with their neighbours.
    pub flipped: usize,
    /// Grid vertices whose local fit failed (left out of the zero set).
    pub failed: usize,
    /// Mesh vertices left at their marching-cubes position (projection failed
    /// or moved them more than a cell).
    pub unprojected: usize,
    /// Boundary loops closed (at most [`MAX_IMPLICIT_HOLE`] edges; `fill_holes`).
    pub holes: usize,
    /// Pieces dropped: under [`SPECK`] of the largest piece's faces and
    /// inside its bounding box.
    pub specks: usize,
    /// Faces past an open sheet's data taken off its border
    /// ([`PEEL_SPACINGS`]).
    pub peeled: usize,
    /// Stray samples left out ([`ISOLATED`], and
    /// [`crate::project::drop_strays`]'s).
    pub strays: usize,
    /// Samples whose h shrank on a thin part or a tight bend
    /// ([`crate::project::bend_ratios`], adaptive h only).
    pub bent: usize,
    /// Vertices moved back toward their marching-cubes positions, where the
    /// faces they moved crossed others ([`pss_core::mesh::untangle`]).
    pub untangled: usize,
    /// Edges shorter than [`pss_core::mesh::SLIVER_EDGE`] cells collapsed.
    pub collapsed: usize,
    /// Vertices moved only half or a quarter of the way onto the PSS, or not
    /// at all, because the whole move would have turned one of their faces
    /// around (a fold).
    pub folds: usize,
    /// Pieces of the cloud meshed each on its own box (parts too far apart
    /// for their bands to touch), and those whose normals were turned to
    /// face away from the piece's centre.
    pub pieces: usize,
    /// The cloud's separate parts: the pieces, or the parts of the
    /// neighbour graph of [`MIN_PART_SAMPLES`] samples or more when more
    /// (nested walls are one piece, two parts); `extra_components` counts
    /// the mesh's components beyond them.
    pub parts: usize,
    pub turned_pieces: usize,
    /// Pieces whose marching-cubes mesh enclosed a negative volume (its
    /// normals' orientation had the wrong sign), turned.
    pub inside_out: usize,
    /// Boundary loops left open: longer than `max_hole` (or of more than
    /// 512 edges), and those whose every fill found crossed the surface.
    pub open_long: usize,
    pub open_crossing: usize,
    /// Groups of pieces sampled at densities [`DENSITY_STEP`] or more apart,
    /// each meshed on its own at its own mean spacing (1: the whole cloud at
    /// one), and the mean spacing (world units) of each when several.
    pub scales: usize,
    pub scale_spacings: Vec<f64>,
    /// Parts of the cloud farther apart than any range query reaches,
    /// meshed one by one on grids of their own (1: the whole cloud at once).
    pub far_parts: usize,
    /// Components of the mesh beyond one per piece: bubbles or fragments
    /// the specks' rule kept (a part sampled much more sparsely than the
    /// rest of its piece).
    pub extra_components: usize,
    /// The largest over the pieces (of [`MIN_SCALE_SAMPLES`] samples or
    /// more) of the ratio of the 90th to the 10th percentile of the samples'
    /// local spacing, by area (each sample weighted by its spacing squared):
    /// how much the spacing varies within one piece (the horse 1.2, its
    /// vertices thinned 10x above the median height 3).
    pub density_spread: f64,
}

/// Pieces whose mean spacings differ by this factor or more are meshed each
/// on its own, at its own spacing (cell, `h`, hole sizes); pieces closer in
/// density share the cloud's.
pub const DENSITY_STEP: f32 = 1.5;

/// Fewest samples in a piece that sets a spacing of its own; smaller pieces
/// are meshed with the group nearest to them in density.
pub const MIN_SCALE_SAMPLES: usize = 100;

/// A [`ImplicitStats::density_spread`] (of spacings: 4x in density) from
/// which the mesher warns that one piece's density varies too much for one
/// spacing.
pub const DENSITY_WARN: f64 = 2.0;

/// The watertight mesh of a cloud's PSS (issue 15), as MeshLab's
/// "Marching Cubes (APSS/RIMLS)" builds one: the samples' normals are fitted
/// (`local_fit`) and oriented consistently ([`pss_core::orient`]); on a grid
/// of about one mean spacing, every vertex within [`BAND_CELLS`] cells (at
/// least as many mean spacings) of a sample gets the implicit MLS distance of the oriented samples (Kolluri
/// 2005: `sum_i w_i n_i . (p_i - x) / sum_i w_i`, Gaussian weights of width
/// `h` within `2h`; positive inside), which, unlike a fresh local fit at a
/// point off the surface, keeps its sign away from it; marching cubes (NaN
/// cubes skipped) gives the closed zero set, and every mesh vertex is then
/// projected onto the PSS (two steps of the `project` kernel or its twin on
/// `backend`) when that moves it less than a cell.
///
/// Pieces of the cloud sampled at densities [`DENSITY_STEP`] or more apart
/// (several objects scanned at different resolutions) are meshed each on its
/// own, as if alone: the grid's cell and `h` follow each one's mean spacing
/// (unless `h` or the radius is given). With one spacing for all, the
/// sparse one's samples lay farther apart than the band and `h` reach
/// (bubbles around each sample) and the dense one was meshed coarser than
/// its sampling.
pub fn implicit_mesh(
    cloud: &pss_core::Cloud,
    opts: &ImplicitOptions,
    backend: &crate::Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<(Mesh, ImplicitStats), crate::project::ProjectError> {
    if let Some((rest, kept)) = crate::project::drop_strays(cloud) {
        let (m, mut st) = implicit_mesh_split(&rest, opts, backend, progress)?;
        // the mesher's own strays and those no range query could fit
        st.strays += cloud.len() - kept.len();
        st.points = cloud.len();
        return Ok((m, st));
    }
    implicit_mesh_split(cloud, opts, backend, progress)
}

/// [`implicit_mesh_at`] with the cloud's parts that lie farther apart than
/// any range query reaches ([`crate::project::split_far_apart`], as
/// `project` takes them) meshed one by one, each on grids of its own box:
/// one grid over two horses 200 of their lengths apart along the box's
/// diagonal had cells of 350 mean spacings and took 39 s (3 s apart).
/// Points in parts too small to fit count as strays.
fn implicit_mesh_split(
    cloud: &pss_core::Cloud,
    opts: &ImplicitOptions,
    backend: &crate::Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<(Mesh, ImplicitStats), crate::project::ProjectError> {
    if cloud.len() >= crate::project::MIN_POINTS {
        let far = crate::project::split_far_apart(
            cloud,
            opts.h,
            crate::project::H_PER_SPACING,
            opts.radius,
            opts.adaptive,
        );
        if let Some(far) = far {
            let parts: Vec<Vec<usize>> = far
                .parts
                .iter()
                .map(|m| m.iter().map(|&i| i as usize).collect())
                .collect();
            let kept: usize = parts.iter().map(Vec::len).sum();
            let (m, mut st) = mesh_groups(
                cloud,
                &parts,
                cloud.len() - kept,
                opts,
                backend,
                progress,
                true,
            )?;
            st.far_parts = parts.len();
            return Ok((m, st));
        }
    }
    implicit_mesh_at(cloud, opts, backend, progress, true)
}

/// [`implicit_mesh`]; `split`: pieces of different densities may be meshed
/// each on its own ([`scale_groups`]).
fn implicit_mesh_at(
    cloud: &pss_core::Cloud,
    opts: &ImplicitOptions,
    backend: &crate::Backend,
    progress: &dyn Fn(&str, usize, usize),
    split: bool,
) -> Result<(Mesh, ImplicitStats), crate::project::ProjectError> {
    use crate::project::{orientation_hints, CloudSetup, ProjectError};
    let setup = CloudSetup::new(cloud, opts.h, crate::project::H_PER_SPACING, opts.radius, 1)?;
    let norm = setup.norm;
    let hk = norm.length_to_kernel(setup.h) as f32;
    // the samples in grid order, kernel coordinates
    let order: Vec<usize> = setup.grid.pts.iter().map(Grid::input_index).collect();
    let spos: Vec<[f32; 3]> = setup.grid.pts.iter().map(|p| [p[0], p[1], p[2]]).collect();
    let hint = orientation_hints(cloud, order.iter().copied());
    let queries = |pos: &[[f32; 4]], hint: &[[f32; 4]], iterations: u32, label: &str| {
        run_queries(&setup, iterations, backend, pos, hint, label, progress)
    };
    // a point given several times counts once (merged scans repeat points:
    // the copies would fill the nearest neighbours and cut the graph apart)
    let keep: Vec<usize> = {
        let mut seen: HashMap<[u32; 3], ()> = HashMap::new();
        (0..spos.len())
            .filter(|&i| seen.insert(spos[i].map(f32::to_bits), ()).is_none())
            .collect()
    };
    let spos: Vec<[f32; 3]> = keep.iter().map(|&i| spos[i]).collect();
    let hint: Vec<[f32; 4]> = keep.iter().map(|&i| hint[i]).collect();
    progress("orient", 0, 1);
    // the 8 nearest neighbours and the local spacing (the 8th's distance)
    let (nb, d8) = crate::project::local_spacing(&spos);
    // stray points (the 8th neighbour ISOLATED times farther than their
    // neighbours' is) stay out of the grid's box and of the band; a sparse
    // part of the cloud, whose points all have far neighbours, does not
    let isolated: Vec<bool> = (0..spos.len())
        .map(|i| {
            let mut around: Vec<f32> = nb[i].iter().map(|&j| d8[j as usize]).collect();
            if around.is_empty() || !d8[i].is_finite() {
                return true;
            }
            around.sort_by(|a, b| a.total_cmp(b));
            d8[i] > ISOLATED * around[around.len() / 2] && d8[i] > ISOLATED
        })
        .collect();
    // adaptive smoothing length (issue 15): each sample's h grows with its
    // local spacing (the 8th-neighbour distance averaged over it and its
    // neighbours) over the cloud's median, never below the global h and at
    // most MAX_H_RATIO times it, so a part sampled 10x more sparsely than
    // the rest still closes
    let mut ratio = if opts.adaptive {
        adaptive_ratios(&d8, &nb)
    } else {
        vec![1.0; spos.len()]
    };
    // and shrinks where a sample's ball wraps around a thin part or bends
    // (as `render` and `project`): its normal and its support
    let bent = if opts.adaptive {
        crate::project::bend_ratios(&spos, &nb, &mut ratio, setup.params.h, setup.params.rho)
    } else {
        0
    };
    let strays = isolated.iter().filter(|&&x| x).count();
    // 0. pieces sampled at different densities, each meshed on its own at
    // its own spacing (a given h or radius holds for all: one spacing)
    let local = local_spacings(&d8, &nb);
    if split && opts.h.is_none() && opts.radius.is_none() {
        let groups = scale_groups(&spos, &isolated, &local, opts.cell.max(1e-3) as f32);
        if groups.len() > 1 {
            let groups: Vec<Vec<usize>> = groups
                .iter()
                .map(|g| {
                    let mut v: Vec<usize> = g.iter().map(|&i| order[keep[i]]).collect();
                    v.sort_unstable();
                    v
                })
                .collect();
            return mesh_groups(cloud, &groups, strays, opts, backend, progress, false);
        }
    }
    // 1. the samples' normals, oriented consistently
    // (a bent sample's fit with its shrunk h and rho; the others' with
    // the global ones: the averaged ratio grows only the supports)
    let own = |r: f32, x: f32| if r < 1.0 { x * r } else { 0.0 };
    let at: Vec<[f32; 4]> = spos
        .iter()
        .zip(&ratio)
        .map(|(p, &r)| [p[0], p[1], p[2], own(r, setup.params.h)])
        .collect();
    let qhint: Vec<[f32; 4]> = hint
        .iter()
        .zip(&ratio)
        .map(|(q, &r)| [q[0], q[1], q[2], own(r, setup.params.rho)])
        .collect();
    let (_, fit) = queries(&at, &qhint, 1, "normals")?;
    let mut nrm: Vec<[f32; 3]> = fit
        .iter()
        .zip(&hint)
        .map(|(m, h)| {
            if m[3] == 1.0 {
                [m[0], m[1], m[2]]
            } else {
                [h[0], h[1], h[2]]
            }
        })
        .collect();
    let flipped = pss_core::orient::orient_normals(&spos, &mut nrm, &nb);
    // parts nested in others an odd number of times face into their
    // cavity (the even-odd rule): the walls of a hollow part
    let nesting = pss_core::orient::nest_parts(&spos, &mut nrm, &nb, &local);
    let cavity = |i: usize| nesting.depth[i] % 2 == 1;
    // the cloud's separate parts, for the count of components: pieces
    // whose bands cannot touch, or parts of the neighbour graph (nested
    // walls are apart there, one band piece)
    let graph_parts = nesting
        .sizes
        .iter()
        .filter(|&&m| m >= MIN_PART_SAMPLES)
        .count();
    progress("orient", 1, 1);
    // 2. the grid: one mean spacing (the kernels' unit), grown to fit
    // the robust box (a few stray points far out would make the grid coarse
    // or huge); samples outside it are left out of the band
    let placed: Vec<[f32; 3]> = spos
        .iter()
        .zip(&isolated)
        .filter(|(_, &i)| !i)
        .map(|(p, _)| *p)
        .collect();
    if placed.is_empty() {
        return Err(ProjectError::AllDropped(cloud.len()));
    }
    let (lo, hi) = crate::render::bounds(&placed);
    let mut cell = opts.cell.max(1e-3) as f32;
    // the band's reach (BAND_CELLS cells, at least BAND_CELLS mean
    // spacings) and the margin of the grid's box, in cells, beyond it
    let band_at = |cell: f32| BAND_CELLS * cell.max(1.0);
    let margin = |cell: f32| (band_at(cell) / cell).ceil() as i64 + 1;
    let dims_for = |cell: f32| {
        [0, 1, 2].map(|a| {
            (((hi[a] - lo[a]) / cell).ceil() as i64 + 2 * margin(cell) + 1).max(2) as usize
        })
    };
    // the samples in pieces whose bands cannot touch, each meshed on its
    // own box of the one lattice: parts of a cloud far apart (scans of
    // several objects, a scene) keep the cell asked for, where one box
    // over all of them would be coarsened to fit MAX_GRID_VERTICES
    let max_ratio = ratio.iter().cloned().fold(1.0f32, f32::max);
    // each piece with its box (first vertex, vertices per axis): one piece
    // takes the whole box, as ever, several each their own
    let (pieces, boxes) = loop {
        let pieces = band_pieces(
            &spos,
            &isolated,
            2.0 * (band_at(cell) * max_ratio + 2.0 * cell),
        );
        let origin = [0, 1, 2].map(|a| lo[a] - margin(cell) as f32 * cell);
        let boxes: Vec<([usize; 3], [usize; 3])> = if pieces.len() == 1 {
            vec![([0; 3], dims_for(cell))]
        } else {
            pieces
                .iter()
                .map(|m| piece_box(&spos, m, &ratio, origin, cell, band_at(cell)))
                .collect()
        };
        let largest = boxes.iter().map(|bx| bx.1.iter().product::<usize>()).max();
        if largest.unwrap_or(0) <= MAX_GRID_VERTICES {
            break (pieces, boxes);
        }
        cell *= 1.25;
    };
    // each of several pieces faces away from its own centre: the hints
    // point away from the whole cloud's, which says nothing of which side
    // of an object far from it is out
    let mut turned = 0;
    if pieces.len() > 1 {
        for m in &pieces {
            let mut c = [0f64; 3];
            for &i in m {
                for a in 0..3 {
                    c[a] += spos[i][a] as f64 / m.len() as f64;
                }
            }
            // a cavity's wall faces its centre (nest_parts)
            let out: f64 = m
                .iter()
                .map(|&i| {
                    let o = (0..3)
                        .map(|a| nrm[i][a] as f64 * (spos[i][a] as f64 - c[a]))
                        .sum::<f64>();
                    if cavity(i) {
                        -o
                    } else {
                        o
                    }
                })
                .sum();
            if out < 0.0 {
                for &i in m {
                    nrm[i] = nrm[i].map(|x| -x);
                }
                turned += 1;
            }
        }
    }
    let origin = [0, 1, 2].map(|a| lo[a] - margin(cell) as f32 * cell);
    let band = band_at(cell);
    let support: Vec<f32> = ratio.iter().map(|&r| 2.0 * hk * r).collect();
    let samples = SampleCells::new(&spos, &support, 2.0 * hk);
    let mut mesh = Mesh::default();
    let (mut evaluated, mut failed, mut piece_specks) = (0, 0, 0);
    let mut inside_out = 0;
    let npieces = pieces.len();
    for (q, (members, &(off, dims))) in pieces.iter().zip(&boxes).enumerate() {
        let piece = PieceGrid {
            origin,
            off,
            dims,
            cell,
            band,
        };
        let (mut m, e, f) = piece.mesh(&spos, members, &ratio, &nrm, &samples, &support);
        // a piece that encloses a negative volume faces in: its normals'
        // orientation took the wrong sign (the decimated dragon, open
        // cylinders and bowls came out inside out), so it is turned
        // (a piece of cavity walls, nest_parts, encloses a negative one)
        let walls = members.iter().filter(|&&i| cavity(i)).count();
        let sign = if 2 * walls > members.len() { -1.0 } else { 1.0 };
        if sign * pss_core::mesh::signed_volume(&m) < 0.0 {
            for t in &mut m.tri {
                t.swap(1, 2);
            }
            for n in &mut m.nrm {
                *n = n.map(|x| -x);
            }
            inside_out += 1;
        }
        if npieces > 1 {
            // a speck is small against its own piece, not against the
            // largest object of the cloud
            piece_specks += drop_specks(&mut m, band, None);
        }
        evaluated += e;
        failed += f;
        let base = mesh.pos.len() as u32;
        mesh.pos.extend(m.pos);
        mesh.nrm.extend(m.nrm);
        mesh.tri.extend(m.tri.iter().map(|t| t.map(|v| v + base)));
        progress("marching cubes", q + 1, npieces);
    }
    // 5. every vertex onto the PSS, where that stays within a cell
    let mpos: Vec<[f32; 4]> = mesh.pos.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
    let mhint: Vec<[f32; 4]> = mesh.nrm.iter().map(|n| [n[0], n[1], n[2], 0.0]).collect();
    let (pp, pn) = queries(&mpos, &mhint, 2, "project")?;
    let mut unprojected = 0;
    // a move may not turn any face around the vertex by more than 90
    // degrees (a fold: the faces of neighbouring vertices projected from
    // either side crossed, 259 self-intersecting faces on the horse)
    let mut faces_of: Vec<Vec<u32>> = vec![Vec::new(); mesh.pos.len()];
    for (f, t) in mesh.tri.iter().enumerate() {
        for &v in t {
            faces_of[v as usize].push(f as u32);
        }
    }
    let mut folds = 0;
    let base = mesh.pos.clone();
    for k in 0..mesh.pos.len() {
        let v = mesh.pos[k];
        let moved = (0..3)
            .map(|a| (pp[k][a] - v[a]).powi(2))
            .sum::<f32>()
            .sqrt();
        let to = [pp[k][0], pp[k][1], pp[k][2]];
        if !(pn[k][3] == 1.0 && moved < cell) {
            unprojected += 1;
            continue;
        }
        // the whole move, else half or a quarter of it, where that folds nothing
        let Some(t) = [1.0f32, 0.5, 0.25].into_iter().find(|&t| {
            let at = [0, 1, 2].map(|a| v[a] + t * (to[a] - v[a]));
            !folds_a_face(&mesh, &faces_of[k], k, at)
        }) else {
            folds += 1;
            unprojected += 1;
            continue;
        };
        folds += (t < 1.0) as usize;
        mesh.pos[k] = [0, 1, 2].map(|a| v[a] + t * (to[a] - v[a]));
        let n = [pn[k][0], pn[k][1], pn[k][2]];
        // the fit's normal, turned like marching cubes' (outward)
        let s = if dot(n, mesh.nrm[k]) < 0.0 { -1.0 } else { 1.0 };
        mesh.nrm[k] = n.map(|x| x * s);
    }
    // faces the projection made cross others that share no vertex with
    // them (129 pairs on the horse: Open3D judged it not watertight) go
    // back toward marching cubes' places
    let (mut untangled, left) = pss_core::mesh::untangle(&mut mesh.pos, &base, &mesh.tri, None);
    // an open sheet's faces past its data's edge
    let mut base = base;
    let peeled = {
        let (samples, spacing): (Vec<[f32; 3]>, Vec<f32>) = (0..spos.len())
            .filter(|&i| !isolated[i])
            .map(|i| (spos[i], local[i]))
            .unzip();
        peel_beyond_data(
            &mut mesh,
            &samples,
            &spacing,
            opts.max_hole as f32,
            Some(&mut base),
        )
    };

    for v in &mut mesh.pos {
        *v = norm.to_world(*v);
    }
    let mut base: Vec<[f32; 3]> = base.iter().map(|&v| norm.to_world(v)).collect();
    if mesh.tri.is_empty() {
        return Err(ProjectError::AllDropped(cloud.len()));
    }
    // pieces inside the box of a much larger one (the insides of the
    // horse's hooves, pairs of back-to-back faces), then the holes in the
    // sampling wider than the PSS reaches
    let specks = if npieces == 1 {
        drop_specks(&mut mesh, norm.length_to_world(band), Some(&mut base))
    } else {
        piece_specks
    };
    let unfilled = mesh.tri.len();
    // the border's length against --max-hole (mean spacings); its edges,
    // a cell long or less, at most MAX_FILL_CORNERS
    let fills = if opts.max_hole > 0.0 {
        fill_holes(
            &mesh.pos,
            &mut mesh.tri,
            norm.length_to_world(opts.max_hole as f32),
            MAX_FILL_CORNERS,
        )
    } else {
        Fills::default()
    };
    let holes = fills.closed;
    // and where a fill face crosses the surface (the walls inside the
    // horse's hooves) the surface's vertices go back toward marching
    // cubes' places too (a hole's border keeps its own: its fill spans it);
    // where none crossed before the fills, only the fills can cross
    if holes > 0 {
        debug_assert_eq!(base.len(), mesh.pos.len(), "drop_specks carries base");
        let fills = (left == 0).then(|| (unfilled as u32..mesh.tri.len() as u32).collect());
        untangled += pss_core::mesh::untangle(&mut mesh.pos, &base, &mesh.tri, fills).0;
    }
    // slivers where the projection drew vertices together, collapsed
    let sliver = pss_core::mesh::SLIVER_EDGE * norm.length_to_world(cell);
    let (collapsed, back) = pss_core::mesh::collapse_slivers(&mut mesh, &mut base, sliver);
    untangled += back;
    // more components than pieces: bubbles or fragments kept
    let components = {
        let roots: std::collections::HashSet<u32> = mesh.face_pieces().into_iter().collect();
        roots.len()
    };
    let density_spread = pieces
        .iter()
        .filter(|m| m.len() >= MIN_SCALE_SAMPLES)
        .map(|m| {
            let mut v: Vec<f32> = m
                .iter()
                .map(|&i| local[i])
                .filter(|x| x.is_finite())
                .collect();
            v.sort_by(|a, b| a.total_cmp(b));
            // percentiles of the area (each sample's spacing squared), not
            // of the samples: a sparse half has few of them
            let total: f64 = v.iter().map(|&x| (x as f64).powi(2)).sum();
            let (mut acc, mut lo, mut hi) = (0f64, None, None);
            for &x in &v {
                acc += (x as f64).powi(2);
                if lo.is_none() && acc >= 0.1 * total {
                    lo = Some(x as f64);
                }
                if hi.is_none() && acc >= 0.9 * total {
                    hi = Some(x as f64);
                }
            }
            match (lo, hi) {
                (Some(lo), Some(hi)) if lo > 0.0 => hi / lo,
                _ => 1.0,
            }
        })
        .fold(1.0, f64::max);
    let stats = ImplicitStats {
        points: cloud.len(),
        h: setup.h,
        cell: norm.length_to_world(cell) as f64,
        cell_spacings: cell as f64,
        evaluated,
        flipped,
        failed,
        unprojected,
        holes,
        specks,
        peeled,
        strays,
        bent,
        untangled,
        collapsed,
        folds,
        pieces: npieces,
        parts: npieces.max(graph_parts),
        turned_pieces: turned,
        inside_out,
        open_long: fills.long,
        open_crossing: fills.crossing,
        scales: 1,
        scale_spacings: Vec::new(),
        far_parts: 1,
        extra_components: components.saturating_sub(npieces.max(graph_parts)),
        density_spread,
    };
    Ok((mesh, stats))
}

/// Meshes each group of samples (input indices, one density each) as a
/// cloud of its own and joins the meshes; `strays`: the samples left out
/// of every group. `far`: the groups are parts far apart ([`implicit_mesh_split`]), each
/// meshed as a cloud of its own, its density groups included; else density
/// groups of one part.
fn mesh_groups(
    cloud: &pss_core::Cloud,
    groups: &[Vec<usize>],
    strays: usize,
    opts: &ImplicitOptions,
    backend: &crate::Backend,
    progress: &dyn Fn(&str, usize, usize),
    far: bool,
) -> Result<(Mesh, ImplicitStats), crate::project::ProjectError> {
    let mut mesh = Mesh::default();
    let mut st = ImplicitStats {
        points: cloud.len(),
        strays,
        scales: if far { 0 } else { groups.len() },
        ..Default::default()
    };
    let mut most = 0;
    for g in groups {
        let sub = pss_core::Cloud {
            pos: g.iter().map(|&i| cloud.pos[i]).collect(),
            nrm: cloud
                .nrm
                .as_ref()
                .map(|n| g.iter().map(|&i| n[i]).collect()),
            // positions stay relative to the cloud's origin
            origin: cloud.origin,
            ..Default::default()
        };
        let (m, s) = implicit_mesh_at(&sub, opts, backend, progress, far)?;
        let base = mesh.pos.len() as u32;
        mesh.pos.extend(m.pos);
        mesh.nrm.extend(m.nrm);
        mesh.tri.extend(m.tri.iter().map(|t| t.map(|v| v + base)));
        // the largest group's h and cell stand for the mesh's
        if g.len() > most {
            most = g.len();
            st.h = s.h;
            st.cell = s.cell;
        }
        st.cell_spacings = st.cell_spacings.max(s.cell_spacings);
        if far {
            st.scales = st.scales.max(s.scales);
            st.scale_spacings.extend(s.scale_spacings);
        } else {
            st.scale_spacings.push(s.cell / s.cell_spacings);
        }
        st.evaluated += s.evaluated;
        st.flipped += s.flipped;
        st.failed += s.failed;
        st.unprojected += s.unprojected;
        st.holes += s.holes;
        st.specks += s.specks;
        st.peeled += s.peeled;
        st.strays += s.strays;
        st.bent += s.bent;
        st.untangled += s.untangled;
        st.collapsed += s.collapsed;
        st.folds += s.folds;
        st.pieces += s.pieces;
        st.parts += s.parts;
        st.turned_pieces += s.turned_pieces;
        st.inside_out += s.inside_out;
        st.open_long += s.open_long;
        st.open_crossing += s.open_crossing;
        st.extra_components += s.extra_components;
        st.density_spread = st.density_spread.max(s.density_spread);
    }
    Ok((mesh, st))
}

/// Each sample's local spacing: the distance to its 8th neighbour averaged
/// over it and its neighbours (as [`crate::project::spacing_ratios`]).
fn local_spacings(d8: &[f32], nb: &[Vec<u32>]) -> Vec<f32> {
    (0..d8.len())
        .map(|i| {
            let (mut sum, mut c) = (d8[i], 1.0f32);
            for &j in &nb[i] {
                if d8[j as usize].is_finite() {
                    sum += d8[j as usize];
                    c += 1.0;
                }
            }
            sum / c
        })
        .collect()
}

/// The non-isolated samples in groups of one density each, for
/// [`implicit_mesh`] to mesh each on its own; empty when the cloud is one
/// group. Each sample takes the level `L = round(log2(local / median))` of
/// its local spacing and the band reach `(BAND_CELLS max(cell, 1) + 2
/// cell) 2^L` of a mesh at that spacing; samples whose reaches may touch are in one piece
/// (union-find over cells of twice the reach per level: 26-neighbours
/// within a level, as [`band_pieces`]; across levels, a cell's samples'
/// box within the two reaches of a coarser cell's sample). A piece's
/// spacing is its samples' median; pieces of [`MIN_SCALE_SAMPLES`] or more
/// are grouped, densest first, while within [`DENSITY_STEP`] of their
/// group's densest, and smaller pieces join the group nearest in density.
fn scale_groups(pos: &[[f32; 3]], isolated: &[bool], local: &[f32], cell: f32) -> Vec<Vec<usize>> {
    let placed = |i: usize| !isolated[i] && local[i].is_finite() && local[i] > 0.0;
    let median = {
        let mut v: Vec<f32> = (0..pos.len())
            .filter(|&i| placed(i))
            .map(|i| local[i])
            .collect();
        if v.len() < 2 * MIN_SCALE_SAMPLES {
            return Vec::new();
        }
        let mid = v.len() / 2;
        *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
    };
    let level = |i: usize| ((local[i] / median).log2().round() as i32).clamp(-24, 24);
    let reach = |l: i32| (BAND_CELLS * cell.max(1.0) + 2.0 * cell) * 2f32.powi(l);
    let key = |p: [f32; 3], size: f32| p.map(|x| (x / size).floor() as i64);
    // the occupied cells of each level, their samples and their samples' box
    let mut ids: HashMap<(i32, [i64; 3]), usize> = HashMap::new();
    let mut members: Vec<Vec<u32>> = Vec::new();
    let mut boxes: Vec<([f32; 3], [f32; 3])> = Vec::new();
    let mut cell_of = vec![usize::MAX; pos.len()];
    for (i, &p) in pos.iter().enumerate() {
        if !placed(i) {
            continue;
        }
        let l = level(i);
        let id = *ids.entry((l, key(p, 2.0 * reach(l)))).or_insert_with(|| {
            members.push(Vec::new());
            boxes.push((p, p));
            members.len() - 1
        });
        members[id].push(i as u32);
        let b = &mut boxes[id];
        for a in 0..3 {
            b.0[a] = b.0[a].min(p[a]);
            b.1[a] = b.1[a].max(p[a]);
        }
        cell_of[i] = id;
    }
    let mut sets = pss_core::union_find::UnionFind::new(members.len());
    let mut levels: Vec<i32> = ids.keys().map(|k| k.0).collect();
    levels.sort_unstable();
    levels.dedup();
    for (&(l, c), &id) in &ids {
        for d in 0..27 {
            let o = [d % 3, d / 3 % 3, d / 9].map(|x| x as i64 - 1);
            if let Some(&other) = ids.get(&(l, [c[0] + o[0], c[1] + o[1], c[2] + o[2]])) {
                sets.union(id, other);
            }
        }
        // the coarser levels' cells within both reaches of this cell's samples
        for &lb in levels.iter().filter(|&&lb| lb > l) {
            let r = reach(l) + reach(lb);
            let size = 2.0 * reach(lb);
            let (lo, hi) = boxes[id];
            let (klo, khi) = (key(lo.map(|x| x - r), size), key(hi.map(|x| x + r), size));
            for z in klo[2]..=khi[2] {
                for y in klo[1]..=khi[1] {
                    for x in klo[0]..=khi[0] {
                        let Some(&other) = ids.get(&(lb, [x, y, z])) else {
                            continue;
                        };
                        if sets.find(id) == sets.find(other) {
                            continue;
                        }
                        let near = members[other].iter().any(|&j| {
                            let q = pos[j as usize];
                            let d2: f32 = (0..3)
                                .map(|a| (q[a] - q[a].clamp(lo[a], hi[a])).powi(2))
                                .sum();
                            d2 < r * r
                        });
                        if near {
                            sets.union(id, other);
                        }
                    }
                }
            }
        }
    }
    // the pieces, in order of their first sample, and their spacings
    let mut piece_of: HashMap<usize, usize> = HashMap::new();
    let mut pieces: Vec<Vec<usize>> = Vec::new();
    for i in 0..pos.len() {
        if cell_of[i] == usize::MAX {
            continue;
        }
        let r = sets.find(cell_of[i]);
        let n = pieces.len();
        let k = *piece_of.entry(r).or_insert(n);
        if k == n {
            pieces.push(Vec::new());
        }
        pieces[k].push(i);
    }
    let spacing: Vec<f32> = pieces
        .iter()
        .map(|m| {
            let mut v: Vec<f32> = m.iter().map(|&i| local[i]).collect();
            let mid = v.len() / 2;
            *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
        })
        .collect();
    let mut big: Vec<usize> = (0..pieces.len())
        .filter(|&p| pieces[p].len() >= MIN_SCALE_SAMPLES)
        .collect();
    big.sort_by(|&a, &b| spacing[a].total_cmp(&spacing[b]).then(a.cmp(&b)));
    // (the densest piece's spacing, the pieces)
    let mut groups: Vec<(f32, Vec<usize>)> = Vec::new();
    for p in big {
        match groups.last_mut() {
            Some((s0, g)) if spacing[p] < DENSITY_STEP * *s0 => g.push(p),
            _ => groups.push((spacing[p], vec![p])),
        }
    }
    if groups.len() < 2 {
        return Vec::new();
    }
    for p in (0..pieces.len()).filter(|&p| pieces[p].len() < MIN_SCALE_SAMPLES) {
        let off = |g: &(f32, Vec<usize>)| (spacing[p] / g.0).ln().abs();
        let g = (0..groups.len())
            .min_by(|&a, &b| off(&groups[a]).total_cmp(&off(&groups[b])))
            .unwrap();
        groups[g].1.push(p);
    }
    groups
        .into_iter()
        .map(|(_, g)| g.iter().flat_map(|&p| pieces[p].iter().copied()).collect())
        .collect()
}

/// `--adaptive-h`: each sample's smoothing length over the global `h`
/// ([`crate::project::averaged_spacing_ratios`]), the least over the sample and its
/// neighbours: the implicit function's zero set changes topology where a
/// few sparse samples amid dense ones (around a mesh's large faces) grow
/// their supports across a gap (the horse's tail and thigh: Euler
/// characteristic -2 instead of 2), so only wholly sparse parts adapt; all
/// 1 when the supports would take more than [`MAX_REGISTRATIONS`] cells.
fn adaptive_ratios(d8: &[f32], nb: &[Vec<u32>]) -> Vec<f32> {
    let own = crate::project::averaged_spacing_ratios(d8, nb);
    let mut ratio: Vec<f32> = (0..own.len())
        .map(|i| {
            nb[i]
                .iter()
                .map(|&j| own[j as usize])
                .fold(own[i], f32::min)
        })
        .collect();
    // the samples' supports registered per cell stay bounded; else one h
    let registrations: f64 = ratio.iter().map(|&r| (2.0 * r as f64 + 1.0).powi(3)).sum();
    if registrations > MAX_REGISTRATIONS as f64 {
        ratio.iter_mut().for_each(|r| *r = 1.0);
    }
    ratio
}

/// Projects `pos` (kernel coordinates) with `iterations` steps on the
/// backend, in chunks.
#[allow(clippy::type_complexity)]
fn run_queries(
    setup: &crate::project::CloudSetup,
    iterations: u32,
    backend: &crate::Backend,
    pos: &[[f32; 4]],
    hint: &[[f32; 4]],
    label: &str,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<(Vec<[f32; 4]>, Vec<[f32; 4]>), crate::project::ProjectError> {
    let mut params = setup.params;
    params.iterations = iterations as i32;
    crate::project::project_chunks(
        &setup.lanes,
        &setup.grid.start,
        &params,
        backend,
        pos,
        hint,
        label,
        progress,
    )
}

/// Samples registered in every cube of edge `cell` their support ball (of
/// radius `support[i]`) overlaps, so a query reads one cube whatever the
/// samples' sizes.
/// The non-isolated samples in pieces whose coarse cells (edge `size`) do
/// not touch (26-neighbours): samples of different pieces lie more than
/// `size` apart. Pieces in order of their first sample.
fn band_pieces(pos: &[[f32; 3]], isolated: &[bool], size: f32) -> Vec<Vec<usize>> {
    let key = |p: &[f32; 3]| p.map(|x| (x / size).floor() as i64);
    let mut cells: HashMap<[i64; 3], usize> = HashMap::new();
    for (i, p) in pos.iter().enumerate() {
        if !isolated[i] {
            let n = cells.len();
            cells.entry(key(p)).or_insert(n);
        }
    }
    // union-find over the occupied cells
    let mut sets = pss_core::union_find::UnionFind::new(cells.len());
    for (c, &id) in &cells {
        for d in 0..27 {
            let o = [d % 3, d / 3 % 3, d / 9].map(|x| x as i64 - 1);
            if let Some(&other) = cells.get(&[c[0] + o[0], c[1] + o[1], c[2] + o[2]]) {
                sets.union(id, other);
            }
        }
    }
    let mut piece_of: HashMap<usize, usize> = HashMap::new();
    let mut pieces: Vec<Vec<usize>> = Vec::new();
    for (i, p) in pos.iter().enumerate() {
        if isolated[i] {
            continue;
        }
        let r = sets.find(cells[&key(p)]);
        let n = pieces.len();
        let k = *piece_of.entry(r).or_insert(n);
        if k == n {
            pieces.push(Vec::new());
        }
        pieces[k].push(i);
    }
    pieces
}

/// The lattice box (first vertex, vertices per axis) that holds the bands
/// of a piece's samples, one cell beyond, on the lattice of `origin`.
fn piece_box(
    pos: &[[f32; 3]],
    members: &[usize],
    ratio: &[f32],
    origin: [f32; 3],
    cell: f32,
    band: f32,
) -> ([usize; 3], [usize; 3]) {
    let (mut lo, mut hi) = ([i64::MAX; 3], [i64::MIN; 3]);
    for &s in members {
        let reach = band * ratio[s];
        for a in 0..3 {
            lo[a] = lo[a].min(((pos[s][a] - reach - origin[a]) / cell).floor() as i64 - 1);
            hi[a] = hi[a].max(((pos[s][a] + reach - origin[a]) / cell).ceil() as i64 + 1);
        }
    }
    let lo = lo.map(|x| x.max(0));
    (
        lo.map(|x| x as usize),
        [0, 1, 2].map(|a| (hi[a] - lo[a] + 1).max(2) as usize),
    )
}

/// A box of the mesher's lattice: vertex `(i, j, k)` of the box lies at
/// `origin + (off + (i, j, k)) cell`.
struct PieceGrid {
    origin: [f32; 3],
    off: [usize; 3],
    dims: [usize; 3],
    cell: f32,
    /// The band's reach around a sample of ratio 1.
    band: f32,
}

impl PieceGrid {
    /// Marching cubes of the implicit distance over the vertices of the box
    /// within the band of the piece's samples `members`: the mesh (kernel
    /// units), the vertices evaluated and those whose distance failed.
    #[allow(clippy::too_many_arguments)]
    fn mesh(
        &self,
        spos: &[[f32; 3]],
        members: &[usize],
        ratio: &[f32],
        nrm: &[[f32; 3]],
        samples: &SampleCells,
        support: &[f32],
    ) -> (Mesh, usize, usize) {
        let PieceGrid {
            origin,
            off,
            dims,
            cell,
            band,
        } = *self;
        let index = |i: usize, j: usize, k: usize| (k * dims[1] + j) * dims[0] + i;
        // the vertices within the band of some sample
        let mut in_band = vec![false; dims[0] * dims[1] * dims[2]];
        for &s in members {
            let p = spos[s];
            let c = [0, 1, 2].map(|a| ((p[a] - origin[a]) / cell).round() as i64 - off[a] as i64);
            let reach = band * ratio[s];
            let r = (reach / cell).ceil() as i64;
            for k in (c[2] - r).max(0)..=(c[2] + r).min(dims[2] as i64 - 1) {
                for j in (c[1] - r).max(0)..=(c[1] + r).min(dims[1] as i64 - 1) {
                    for i in (c[0] - r).max(0)..=(c[0] + r).min(dims[0] as i64 - 1) {
                        let x = [i, j, k].map(|v| v as f32);
                        let g = [0, 1, 2].map(|a| x[a] + off[a] as f32);
                        let d2 = (0..3)
                            .map(|a| (origin[a] + g[a] * cell - p[a]).powi(2))
                            .sum::<f32>();
                        if d2 <= reach * reach {
                            in_band[index(i as usize, j as usize, k as usize)] = true;
                        }
                    }
                }
            }
        }
        let active: Vec<usize> = (0..in_band.len()).filter(|&v| in_band[v]).collect();
        drop(in_band);
        let vpos: Vec<[f32; 3]> = active
            .iter()
            .map(|&v| {
                let ijk = [
                    v % dims[0],
                    (v / dims[0]) % dims[1],
                    v / (dims[0] * dims[1]),
                ];
                [0, 1, 2].map(|a| origin[a] + (ijk[a] + off[a]) as f32 * cell)
            })
            .collect();
        // the implicit MLS distance of the oriented samples, positive inside
        // (marching cubes' normals then point out)
        let field_at: Vec<f32> = vpos
            .par_iter()
            .map(|x| {
                let (mut num, mut den) = (0f64, 0f64);
                samples.for_within(spos, support, *x, |i, d2| {
                    let hi = 0.5 * support[i];
                    let w = (-(d2 / (hi * hi))).exp() as f64;
                    let n = nrm[i];
                    let e = [0, 1, 2].map(|a| spos[i][a] - x[a]);
                    num += w * dot(n, e) as f64;
                    den += w;
                });
                if den > 0.0 {
                    (num / den) as f32
                } else {
                    f32::NAN
                }
            })
            .collect();
        let mut field = vec![f32::NAN; dims[0] * dims[1] * dims[2]];
        let mut failed = 0;
        for (q, &v) in active.iter().enumerate() {
            if field_at[q].is_finite() {
                field[v] = field_at[q];
            } else {
                failed += 1;
            }
        }
        let vol = pss_core::Volume {
            dims,
            spacing: [cell as f64; 3],
            origin: [0, 1, 2].map(|a| origin[a] as f64 + off[a] as f64 * cell as f64),
            data: field,
            dtype: pss_core::DType::F32,
        };
        (
            pss_core::mesh::marching_cubes(&vol, 0.0),
            active.len(),
            failed,
        )
    }
}

struct SampleCells {
    cell: f32,
    map: HashMap<[i32; 3], Vec<u32>>,
}

impl SampleCells {
    fn new(pos: &[[f32; 3]], support: &[f32], cell: f32) -> SampleCells {
        let mut map: HashMap<[i32; 3], Vec<u32>> = HashMap::new();
        for (i, p) in pos.iter().enumerate() {
            let lo = p.map(|x| ((x - support[i]) / cell).floor() as i32);
            let hi = p.map(|x| ((x + support[i]) / cell).floor() as i32);
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        map.entry([x, y, z]).or_default().push(i as u32);
                    }
                }
            }
        }
        SampleCells { cell, map }
    }

    /// `f(i, |p_i - x|^2)` for every sample whose support holds `x`.
    fn for_within(
        &self,
        pos: &[[f32; 3]],
        support: &[f32],
        x: [f32; 3],
        mut f: impl FnMut(usize, f32),
    ) {
        let c = x.map(|v| (v / self.cell).floor() as i32);
        if let Some(v) = self.map.get(&c) {
            for &i in v {
                let p = pos[i as usize];
                let d2 = (0..3).map(|a| (p[a] - x[a]).powi(2)).sum::<f32>();
                let r = support[i as usize];
                if d2 < r * r {
                    f(i as usize, d2);
                }
            }
        }
    }
}

/// Whether moving vertex `k` of `mesh` to `to` turns one of its faces
/// `faces` by more than 90 degrees (or makes it degenerate).
fn folds_a_face(mesh: &Mesh, faces: &[u32], k: usize, to: [f32; 3]) -> bool {
    let normal = |t: [u32; 3], moved: bool| {
        let p = t.map(|v| {
            if moved && v as usize == k {
                to
            } else {
                mesh.pos[v as usize]
            }
        });
        let e1 = [0, 1, 2].map(|a| (p[1][a] - p[0][a]) as f64);
        let e2 = [0, 1, 2].map(|a| (p[2][a] - p[0][a]) as f64);
        [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ]
    };
    faces.iter().any(|&f| {
        let t = mesh.tri[f as usize];
        let (a, b) = (normal(t, false), normal(t, true));
        !((0..3).map(|i| a[i] * b[i]).sum::<f64>() > 0.0)
    })
}

/// A piece with fewer faces than this share of the largest, inside its
/// bounding box (grown by the band), is dropped by the implicit mesher.
pub const SPECK: f64 = 0.01;

/// Drops the pieces (edge-connected components) of `mesh` with fewer than
/// [`SPECK`] of the largest piece's faces whose box lies inside the largest
/// piece's box grown by `margin` (the band: a bubble of the zero set just
/// off the surface), and the vertices no face uses (`carry`, a value per
/// vertex, renumbered alike); returns how many pieces.
fn drop_specks(mesh: &mut Mesh, margin: f32, carry: Option<&mut Vec<[f32; 3]>>) -> usize {
    let root: Vec<u32> = mesh.face_pieces();
    let mut faces: HashMap<u32, usize> = HashMap::new();
    let mut bbox: HashMap<u32, ([f32; 3], [f32; 3])> = HashMap::new();
    for (t, &r) in mesh.tri.iter().zip(&root) {
        *faces.entry(r).or_default() += 1;
        let b = bbox
            .entry(r)
            .or_insert(([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]));
        for &v in t {
            for a in 0..3 {
                b.0[a] = b.0[a].min(mesh.pos[v as usize][a]);
                b.1[a] = b.1[a].max(mesh.pos[v as usize][a]);
            }
        }
    }
    let Some((&big, &most)) = faces
        .iter()
        .max_by_key(|(&r, &c)| (c, std::cmp::Reverse(r)))
    else {
        return 0;
    };
    let (lo, hi) = bbox[&big];
    let speck = |r: u32| {
        let (a, b) = bbox[&r];
        r != big
            && (faces[&r] as f64) < SPECK * most as f64
            && (0..3).all(|k| a[k] >= lo[k] - margin && b[k] <= hi[k] + margin)
    };
    let dropped: std::collections::HashSet<u32> =
        faces.keys().copied().filter(|&r| speck(r)).collect();
    if dropped.is_empty() {
        return 0;
    }
    let keep: Vec<[u32; 3]> = mesh
        .tri
        .iter()
        .zip(&root)
        .filter(|(_, r)| !dropped.contains(r))
        .map(|(t, _)| *t)
        .collect();
    keep_faces(mesh, keep, carry);
    dropped.len()
}

/// `mesh` reduced to the faces `keep`, the vertices they use renumbered in
/// the order they first appear (and `carry`, a value per vertex, alike).
fn keep_faces(mesh: &mut Mesh, keep: Vec<[u32; 3]>, carry: Option<&mut Vec<[f32; 3]>>) {
    let n = mesh.pos.len();
    let mut map = vec![u32::MAX; n];
    let (mut pos, mut nrm, mut kept) = (Vec::new(), Vec::new(), Vec::new());
    for t in &keep {
        for &v in t {
            if map[v as usize] == u32::MAX {
                map[v as usize] = pos.len() as u32;
                pos.push(mesh.pos[v as usize]);
                nrm.push(mesh.nrm[v as usize]);
                if let Some(c) = carry.as_deref() {
                    kept.push(c[v as usize]);
                }
            }
        }
    }
    if let Some(c) = carry {
        *c = kept;
    }
    mesh.tri = keep.iter().map(|t| t.map(|v| map[v as usize])).collect();
    mesh.pos = pos;
    mesh.nrm = nrm;
}

/// How far past the data an open border's faces may reach, in local
/// spacings (the 8th neighbour's distance, about 1.4 sample spacings on a
/// sheet): `peel_beyond_data`. Chosen on a jittered plane (3 spacings
/// past its edge before, 1-2 after), a lidar tile (the las crate's
/// `32-1-472-150-76.laz`: 2-4 -> 1-2.9, its 2 components kept) and the
/// closed scans (horse, decimated dragon, autzen: not a face taken); 0.75
/// cut the lidar tile into 10 components.
pub const PEEL_SPACINGS: f32 = 1.0;

/// Faces at an open border beyond the data: the band carries the implicit
/// surface up to [`BAND_CELLS`] cells past the last samples of an open
/// sheet (a plane, a lidar tile: 3 spacings on every side). From each
/// border loop the hole fill will not close (longer than `max_hole`,
/// kernel units), inward, every face with a vertex farther than
/// [`PEEL_SPACINGS`] local spacings (of the nearest sample) from every
/// sample is taken off, until the border runs along the data; a closed
/// part has no border, a gap the surface bridged none either, and a hole
/// the fill will close keeps its faces, so none of them loses one.
/// `samples` and `local` in the mesh's units; returns the faces taken.
fn peel_beyond_data(
    mesh: &mut Mesh,
    samples: &[[f32; 3]],
    local: &[f32],
    max_hole: f32,
    carry: Option<&mut Vec<[f32; 3]>>,
) -> usize {
    if samples.is_empty() || mesh.tri.is_empty() {
        return 0;
    }
    let tree = pss_core::kdtree::KdTree::new(samples);
    let far: Vec<bool> = mesh
        .pos
        .iter()
        .map(|p| {
            let Some(&j) = tree.nearest(p, 1, u32::MAX).first() else {
                return true;
            };
            let q = samples[j as usize];
            let d2: f32 = (0..3).map(|a| (p[a] - q[a]).powi(2)).sum();
            let reach = PEEL_SPACINGS * local[j as usize];
            !(d2 <= reach * reach)
        })
        .collect();
    // the faces of every undirected edge
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    let mut faces_of: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    for (f, t) in mesh.tri.iter().enumerate() {
        for k in 0..3 {
            faces_of
                .entry(key(t[k], t[(k + 1) % 3]))
                .or_default()
                .push(f as u32);
        }
    }
    let reaches_out = |t: &[u32; 3]| t.iter().any(|&v| far[v as usize]);
    let mut gone = vec![false; mesh.tri.len()];
    // the borders (edges of one face), joined into loops by their vertices:
    // a loop the hole fill will close (at most `max_hole` long) keeps its
    // faces, which the fill spans; the others are open sheets' edges
    let border: Vec<(u32, u32)> = faces_of
        .iter()
        .filter(|(_, f)| f.len() == 1)
        .map(|(&e, _)| e)
        .collect();
    let mut loops = pss_core::union_find::UnionFind::new(mesh.pos.len());
    for &(a, b) in &border {
        loops.union(a as usize, b as usize);
    }
    let mut length: HashMap<usize, f32> = HashMap::new();
    for &(a, b) in &border {
        let (p, q) = (mesh.pos[a as usize], mesh.pos[b as usize]);
        let l = (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>().sqrt();
        *length.entry(loops.find(a as usize)).or_default() += l;
    }
    let open_edge = |e: (u32, u32), loops: &mut pss_core::union_find::UnionFind| {
        length[&loops.find(e.0 as usize)] > max_hole
    };
    // faces on an open border to begin with
    let mut queue: Vec<u32> = Vec::new();
    for &e in &border {
        if open_edge(e, &mut loops) {
            let f = faces_of[&e][0];
            if reaches_out(&mesh.tri[f as usize]) {
                queue.push(f);
            }
        }
    }
    let mut taken = 0;
    // the faces around each vertex, and into how many fans (faces joined
    // through an edge at the vertex) those still there fall, `skip` aside
    let mut around: Vec<Vec<u32>> = vec![Vec::new(); mesh.pos.len()];
    for (f, t) in mesh.tri.iter().enumerate() {
        for &v in t {
            around[v as usize].push(f as u32);
        }
    }
    let fans = |v: u32, skip: u32, gone: &[bool]| -> usize {
        let fs: Vec<[u32; 3]> = around[v as usize]
            .iter()
            .filter(|&&g| g != skip && !gone[g as usize])
            .map(|&g| mesh.tri[g as usize])
            .collect();
        let mut sets = pss_core::union_find::UnionFind::new(fs.len());
        for i in 0..fs.len() {
            for j in i + 1..fs.len() {
                // two faces at v share an edge there when they share
                // another corner
                if fs[i].iter().any(|&x| x != v && fs[j].contains(&x)) {
                    sets.union(i, j);
                }
            }
        }
        sets.count()
    };
    while let Some(f) = queue.pop() {
        if gone[f as usize] {
            continue;
        }
        // not where it would leave a corner joined by a vertex alone (two
        // fans: a non-manifold vertex)
        let t = mesh.tri[f as usize];
        if t.iter()
            .any(|&v| fans(v, f, &gone) > 1 && fans(v, u32::MAX, &gone) <= 1)
        {
            continue;
        }
        gone[f as usize] = true;
        taken += 1;
        // its neighbours are on the border now
        let t = mesh.tri[f as usize];
        for k in 0..3 {
            for &g in &faces_of[&key(t[k], t[(k + 1) % 3])] {
                if !gone[g as usize] && reaches_out(&mesh.tri[g as usize]) {
                    queue.push(g);
                }
            }
        }
    }
    if taken > 0 {
        let keep: Vec<[u32; 3]> = mesh
            .tri
            .iter()
            .zip(&gone)
            .filter(|(_, &g)| !g)
            .map(|(t, _)| *t)
            .collect();
        keep_faces(mesh, keep, carry);
    }
    taken
}

/// Twice the area of triangle `t`, squared, in f64.
fn area2(pos: &[[f32; 3]], t: [u32; 3]) -> f64 {
    let n = pss_core::mesh::triangle_cross(pos, t);
    n[0] * n[0] + n[1] * n[1] + n[2] * n[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two holes in a flat grid that touch at a corner make one border
    /// through that vertex twice: it is walked around the faces it came
    /// along, cut there into its two loops and each closed, and the
    /// vertex's faces make one fan
    /// again (the walk stopped there and left the border open, silently).
    #[test]
    fn a_border_through_a_vertex_twice_is_filled() {
        let n = 6u32;
        let pos: Vec<[f32; 3]> = (0..n * n)
            .map(|v| [(v % n) as f32, (v / n) as f32, 0.0])
            .collect();
        let at = |i: u32, j: u32| j * n + i;
        let mut tri = Vec::new();
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                // the cells (1, 1) and (2, 2) left out: they share vertex (2, 2)
                if (i, j) == (1, 1) || (i, j) == (2, 2) {
                    continue;
                }
                tri.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                tri.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        let before = tri.len();
        // the outer border (20 long) stays open, the inner one (8) closes
        let fills = fill_holes(&pos, &mut tri, 10.0, 64);
        assert_eq!(
            (fills.closed, fills.long, fills.crossing),
            (2, 1, 0),
            "{fills:?}"
        );
        assert_eq!(tri.len(), before + 4, "two cells' worth of faces");
        let mesh = Mesh {
            pos: pos.clone(),
            nrm: vec![[0.0, 0.0, 1.0]; pos.len()],
            tri: tri.clone(),
        };
        let q = mesh.quality();
        assert_eq!(
            (q.edges.boundary, q.edges.non_manifold, q.edges.inconsistent),
            (20, 0, 0),
            "{q:?}"
        );
        // the faces about (2, 2) chain into one cycle through its edges
        let v = at(2, 2);
        let around: Vec<[u32; 3]> = tri.iter().filter(|t| t.contains(&v)).copied().collect();
        let mut next: HashMap<u32, u32> = HashMap::new();
        for t in &around {
            let k = t.iter().position(|&x| x == v).unwrap();
            next.insert(t[(k + 1) % 3], t[(k + 2) % 3]);
        }
        let start = *next.keys().min().unwrap();
        let (mut x, mut steps) = (start, 0);
        loop {
            x = next[&x];
            steps += 1;
            if x == start || steps > around.len() {
                break;
            }
        }
        assert_eq!(steps, around.len(), "one fan about the vertex: {around:?}");
    }
}
