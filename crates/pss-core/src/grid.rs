//! The uniform grid over a point cloud that the cloud kernels share for range
//! queries (and, later, for walking rays). Points are sorted by cell (counting
//! sort): cell `c` holds `pts[start[c]..start[c + 1]]`.
//!
//! Extents are robust: the box spans the 0.1 to 99.9 percentiles of each axis
//! plus a margin of one query radius, and points outside it are stored in the
//! border cells they clamp to. A query clamps its cell range the same way, so
//! it still finds every point within its radius, and one far outlier cannot
//! blow up the cell count. The cell count is also capped (at `2 n`, at least
//! 32^3), growing the cell size when needed.
//! Memory: 16 bytes per point (sorted float4) + 4 bytes per cell; the
//! kernels read the sorted points as [`Grid::lanes`] (12 bytes per point).

use rayon::prelude::*;

#[derive(Clone, Debug)]
pub struct Grid {
    pub origin: [f32; 3],
    pub cell: f32,
    pub dims: [i32; 3],
    /// `cells + 1` offsets into `pts`.
    pub start: Vec<u32>,
    /// Points sorted by cell, `.w` = index of the point in the input.
    pub pts: Vec<[f32; 4]>,
}

/// Points a range query reads per step (`LANES` in project.cl).
pub const LANES: usize = 8;

/// Length of each coordinate array of [`Grid::lanes`] for `n` points: `n`
/// rounded up to [`LANES`], plus one more step of padding.
pub fn lane_stride(n: usize) -> usize {
    n.div_ceil(LANES) * LANES + LANES
}

fn percentile(mut v: Vec<f32>, q: f64) -> f32 {
    let k = (((v.len() - 1) as f64) * q).round() as usize;
    *v.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1
}

impl Grid {
    /// Builds a grid with cells of about `cell` (grown to respect the cap),
    /// extents padded by `margin`. Positions must be finite.
    pub fn build(pos: &[[f32; 3]], cell: f32, margin: f32) -> Grid {
        let mut g = Grid::frame(pos, cell, margin);
        g.fill(pos);
        g
    }

    /// The grid's extents, cell size and dims for `pos`, without the points.
    pub fn frame(pos: &[[f32; 3]], cell: f32, margin: f32) -> Grid {
        let n = pos.len().max(1);
        let mut lo = [0f32; 3];
        let mut hi = [0f32; 3];
        for a in 0..3 {
            let axis: Vec<f32> = pos.iter().map(|p| p[a]).collect();
            if axis.is_empty() {
                continue;
            }
            let (l, h) = if axis.len() > 1000 {
                (percentile(axis.clone(), 0.001), percentile(axis, 0.999))
            } else {
                axis.iter()
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &x| {
                        (l.min(x), h.max(x))
                    })
            };
            lo[a] = l - margin;
            hi[a] = h + margin;
        }
        let max_cells = (2 * n).max(32 * 32 * 32) as f64;
        let mut cell = cell.max(1e-30) as f64;
        let count = |c: f64| -> f64 {
            (0..3)
                .map(|a| (((hi[a] - lo[a]) as f64 / c).ceil()).max(1.0))
                .product()
        };
        while count(cell) > max_cells {
            cell *= 1.25;
        }
        let dims = [0, 1, 2].map(|a| (((hi[a] - lo[a]) as f64 / cell).ceil().max(1.0)) as i32);
        Grid {
            origin: lo,
            cell: cell as f32,
            dims,
            start: Vec::new(),
            pts: Vec::new(),
        }
    }

    /// Sorts `pos` into the cells (counting sort on the host).
    pub fn fill(&mut self, pos: &[[f32; 3]]) {
        let g = &*self;
        let dims = g.dims;
        let cells: Vec<u32> = pos
            .par_iter()
            .map(|p| g.cell_index(g.cell_of(*p)))
            .collect();
        let ncell = (dims[0] as usize) * (dims[1] as usize) * (dims[2] as usize);
        let mut start = vec![0u32; ncell + 1];
        for &c in &cells {
            start[c as usize + 1] += 1;
        }
        for c in 0..ncell {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut pts = vec![[0f32; 4]; pos.len()];
        for (i, &c) in cells.iter().enumerate() {
            let k = &mut fill[c as usize];
            let p = pos[i];
            pts[*k as usize] = [p[0], p[1], p[2], f32::from_bits(i as u32)];
            *k += 1;
        }
        self.start = start;
        self.pts = pts;
    }

    /// The cell of a position, clamped to the grid.
    pub fn cell_of(&self, p: [f32; 3]) -> [i32; 3] {
        [0, 1, 2].map(|a| {
            (((p[a] - self.origin[a]) / self.cell)
                .floor()
                .clamp(0.0, (self.dims[a] - 1) as f32)) as i32
        })
    }

    pub fn cell_index(&self, c: [i32; 3]) -> u32 {
        ((c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]) as u32
    }

    /// Index in the input of a sorted point (stored in `.w` as bits).
    pub fn input_index(p: &[f32; 4]) -> usize {
        p[3].to_bits() as usize
    }

    /// The sorted points as the range queries read them: all x, then all y,
    /// then all z, each [`lane_stride`]`(n)` floats long (zero padded), so a
    /// query can read [`LANES`] consecutive points from any offset.
    pub fn lanes(&self) -> Vec<f32> {
        let s = lane_stride(self.pts.len());
        let mut out = vec![0f32; 3 * s];
        for (i, p) in self.pts.iter().enumerate() {
            for a in 0..3 {
                out[a * s + i] = p[a];
            }
        }
        out
    }

    pub fn cells(&self) -> usize {
        self.start.len() - 1
    }

    /// Bytes the grid takes (device and host alike).
    pub fn bytes(&self) -> usize {
        self.pts.len() * 16 + self.start.len() * 4
    }
}

/// The same cells as a [`Grid`], each listing every sample whose ball of
/// radius `b` overlaps it (indices into the grid's sorted points), so a ray
/// walking the cells meets every ball it can hit. Memory: 4 bytes per
/// registration (about 8 per point when `b < cell`) + 4 per cell.
#[derive(Clone, Debug)]
pub struct BallGrid {
    pub start: Vec<u32>,
    pub balls: Vec<u32>,
}

impl BallGrid {
    pub fn build(grid: &Grid, b: f32) -> BallGrid {
        BallGrid::build_radii(grid, |_| b)
    }

    /// [`BallGrid::build`] with a radius per sample (`radius(i)`, `i` in
    /// the grid's order): adaptive h, where sparse samples have larger balls.
    pub fn build_radii(grid: &Grid, radius: impl Fn(usize) -> f32) -> BallGrid {
        let range = |i: usize, p: &[f32; 4]| {
            let b = radius(i);
            let lo = grid.cell_of([p[0] - b, p[1] - b, p[2] - b]);
            let hi = grid.cell_of([p[0] + b, p[1] + b, p[2] + b]);
            (lo, hi)
        };
        let mut start = vec![0u32; grid.cells() + 1];
        for (i, p) in grid.pts.iter().enumerate() {
            let (lo, hi) = range(i, p);
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        start[grid.cell_index([x, y, z]) as usize + 1] += 1;
                    }
                }
            }
        }
        for c in 0..grid.cells() {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut balls = vec![0u32; *start.last().unwrap() as usize];
        for (i, p) in grid.pts.iter().enumerate() {
            let (lo, hi) = range(i, p);
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        let k = &mut fill[grid.cell_index([x, y, z]) as usize];
                        balls[*k as usize] = i as u32;
                        *k += 1;
                    }
                }
            }
        }
        BallGrid { start, balls }
    }

    pub fn bytes(&self) -> usize {
        4 * (self.start.len() + self.balls.len())
    }
}

/// Neighbours behind the spacing estimate of [`mean_spacing`].
const SPACING_K: usize = 8;

/// Points per occupied cell of [`mean_spacing`]'s dense grid beyond which
/// it searches a hash of finer cells instead (a surface in the capped grid
/// holds tens to a few hundred; parts far apart, whole objects).
const DENSE_MOST: usize = 1024;

/// The mean sample spacing `s` of a surface cloud, from the local density:
/// with `r_k` the distance to the k-th nearest distinct neighbour (k = 8),
/// a surface sampled at density `1/s^2` has `pi r_k^2 = k s^2`, so
/// `s = r_k sqrt(pi / k)`. The median over up to 2,000 evenly spread points.
/// Unlike the nearest-neighbour distance it is not shrunk by noise.
/// `None` when all points coincide.
pub fn mean_spacing(pos: &[[f32; 3]]) -> Option<f64> {
    let n = pos.len();
    if n < 2 {
        return None;
    }
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in pos {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let ext: Vec<f64> = (0..3).map(|a| (hi[a] - lo[a]) as f64).collect();
    let diag = (ext[0] * ext[0] + ext[1] * ext[1] + ext[2] * ext[2]).sqrt();
    if !(diag > 0.0) {
        return None;
    }
    let guess = (diag / (n as f64).sqrt()).max(diag * 1e-6);
    // the box's surface-like guess in a dense grid (a counting sort, its
    // cells grown to its cap), unless its occupied cells hold more than
    // DENSE_MOST points each (parts far apart: two horses 200 of their
    // lengths apart put each horse in a cell or two); then a hash of the
    // occupied cells, of about 16 points each
    let grid = Grid::build(pos, guess as f32, 0.0);
    let occupied = grid.start.windows(2).filter(|w| w[1] > w[0]).count();
    if n <= DENSE_MOST * occupied {
        let dims = grid.dims.map(|d| d as i64);
        let span = dims.iter().copied().max().unwrap_or(1);
        let g = &grid;
        return nearest_spacing(
            pos,
            g.cell as f64,
            g.cells(),
            span,
            |p| g.cell_of(*p).map(|x| x as i64),
            &|c, visit| {
                if (0..3).all(|a| (0..dims[a]).contains(&c[a])) {
                    let k = g.cell_index(c.map(|x| x as i32)) as usize;
                    for q in &g.pts[g.start[k] as usize..g.start[k + 1] as usize] {
                        visit(&[q[0], q[1], q[2]]);
                    }
                }
            },
            &|visit| {
                for q in &g.pts {
                    visit(&[q[0], q[1], q[2]]);
                }
            },
        );
    }
    let mut cell = guess;
    let key = |p: &[f32; 3], c: f64| p.map(|x| (x as f64 / c).floor() as i64);
    for _ in 0..8 {
        let occupied: std::collections::HashSet<[i64; 3]> =
            pos.iter().map(|p| key(p, cell)).collect();
        let per_cell = n as f64 / occupied.len() as f64;
        if (8.0..=32.0).contains(&per_cell) || occupied.len() == n || n < 64 {
            break;
        }
        // on a surface the points per cell grow with the cell's area
        cell *= (16.0 / per_cell).sqrt().clamp(1.0 / 64.0, 64.0);
        cell = cell.max(diag * 1e-6);
    }
    let mut cells: std::collections::HashMap<[i64; 3], Vec<[f32; 3]>> = Default::default();
    for p in pos {
        cells.entry(key(p, cell)).or_default().push(*p);
    }
    // every occupied cell lies within this many rings of any other
    let span = (0..3)
        .map(|a| (ext[a] / cell).ceil() as i64 + 1)
        .max()
        .unwrap_or(1);
    nearest_spacing(
        pos,
        cell,
        cells.len(),
        span,
        |p| key(p, cell),
        &|c, visit| {
            for q in cells.get(&c).into_iter().flatten() {
                visit(q);
            }
        },
        &|visit| {
            for q in cells.values().flatten() {
                visit(q);
            }
        },
    )
}

/// A cell's points handed to a visitor.
type VisitCell<'a> = &'a dyn Fn([i64; 3], &mut dyn FnMut(&[f32; 3]));
/// Every point handed to a visitor.
type VisitAll<'a> = &'a dyn Fn(&mut dyn FnMut(&[f32; 3]));

/// [`mean_spacing`]'s search over cells of side `cell` (`cells` of them,
/// any two within `span` rings): the median over up to 2,000 evenly spread
/// points of the [`SPACING_K`]-th distinct neighbour's distance, in
/// spacings; rings of cells around each point's cell doubled until that
/// neighbour lies within them, or all the points once the rings outnumber
/// the cells.
fn nearest_spacing(
    pos: &[[f32; 3]],
    cell: f64,
    cells: usize,
    span: i64,
    key: impl Fn(&[f32; 3]) -> [i64; 3],
    in_cell: VisitCell,
    every: VisitAll,
) -> Option<f64> {
    let n = pos.len();
    let step = (n / 2000).max(1);
    let mut d: Vec<f64> = Vec::new();
    for i in (0..n).step_by(step) {
        let p = pos[i];
        let c = key(&p);
        let mut best: Vec<(f64, [u32; 3])> = Vec::with_capacity(64);
        let mut ring = 1i64;
        loop {
            let mut visit = |q: &[f32; 3]| {
                let dd: f64 = (0..3).map(|a| (q[a] as f64 - p[a] as f64).powi(2)).sum();
                if dd > 0.0 {
                    best.push((dd, q.map(f32::to_bits)));
                }
            };
            let all = (2 * ring + 1).pow(3) as usize > cells;
            if all {
                every(&mut visit);
            } else {
                for cz in c[2] - ring..=c[2] + ring {
                    for cy in c[1] - ring..=c[1] + ring {
                        for cx in c[0] - ring..=c[0] + ring {
                            in_cell([cx, cy, cz], &mut visit);
                        }
                    }
                }
            }
            // every point within ring * cell has been seen; a point given
            // several times counts once (merged scans repeat points: the
            // copies would shrink the spacing and h)
            let kth = kth_distinct(&mut best).map(f64::sqrt);
            let exhausted = ring > span || all;
            if let Some(r) = kth.filter(|&r| r <= ring as f64 * cell || exhausted) {
                d.push(r * (std::f64::consts::PI / SPACING_K as f64).sqrt());
                break;
            }
            if exhausted {
                break;
            }
            best.clear();
            ring *= 2;
        }
    }
    if d.is_empty() {
        return None;
    }
    d.sort_by(|a, b| a.total_cmp(b));
    Some(d[d.len() / 2])
}

/// The squared distance of the [`SPACING_K`]-th nearest distinct point of
/// `best` (squared distance, the point's bits), `None` with fewer. The ring
/// may hold many more points than that (parts of a cloud far apart make
/// the first cells coarse: two horses 1000 of their lengths apart put each
/// horse in one cell), so the nearest `4 K` are selected first and only
/// they sorted, more when duplicates leave fewer than `K`: the same result
/// as sorting all, in linear time.
fn kth_distinct(best: &mut [(f64, [u32; 3])]) -> Option<f64> {
    let cmp = |a: &(f64, [u32; 3]), b: &(f64, [u32; 3])| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    let mut want = 4 * SPACING_K;
    loop {
        let all = want >= best.len();
        let head = if all {
            &mut best[..]
        } else {
            best.select_nth_unstable_by(want, cmp);
            &mut best[..want]
        };
        head.sort_unstable_by(cmp);
        // the K-th distinct element of the sorted head
        let mut distinct = 0;
        for (i, x) in head.iter().enumerate() {
            if i == 0 || cmp(&head[i - 1], x).is_ne() {
                distinct += 1;
                if distinct == SPACING_K {
                    return Some(x.0);
                }
            }
        }
        if all {
            return None;
        }
        want *= 4;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kth_distinct_distance_is_the_full_sorts() {
        // many points, duplicates among the nearest
        let mut v: Vec<(f64, [u32; 3])> = (0..5000u32)
            .map(|i| (((i * 7919) % 5000) as f64 * 0.5, [i % 37, 0, 0]))
            .collect();
        v.extend((0..40).map(|_| (0.0, [0, 0, 0])));
        let mut want = v.clone();
        want.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        want.dedup();
        assert_eq!(kth_distinct(&mut v), Some(want[SPACING_K - 1].0));
        assert_eq!(kth_distinct(&mut v[..3]), None);
    }

    #[test]
    fn every_point_is_in_its_cell_and_an_outlier_does_not_explode() {
        let mut pos: Vec<[f32; 3]> = (0..5000)
            .map(|i| {
                let a = i as f32 * 0.01;
                [a.cos(), a.sin(), (i % 50) as f32 * 0.02]
            })
            .collect();
        pos.push([1e9, -1e9, 1e9]);
        let g = Grid::build(&pos, 0.05, 0.1);
        assert!(
            g.cells() <= 2 * pos.len().max(32 * 32 * 32),
            "{} cells",
            g.cells()
        );
        assert!(g.cell < 0.2, "cell {} grew because of the outlier", g.cell);
        assert_eq!(g.pts.len(), pos.len());
        for c in 0..g.cells() {
            for p in &g.pts[g.start[c] as usize..g.start[c + 1] as usize] {
                assert_eq!(g.cell_index(g.cell_of([p[0], p[1], p[2]])) as usize, c);
                assert_eq!(pos[Grid::input_index(p)], [p[0], p[1], p[2]]);
            }
        }
    }
}
