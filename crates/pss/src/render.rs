//! `pss render`: ray tracing a cloud's PSS (ALGORITHM.md section 6) with the
//! uniform grid, on the chosen backend.

use crate::backend::{run_pixels, ItemsMut};
use crate::project::{
    bend_ratios, local_spacing, orientation_hints, spacing_ratios, CloudSetup, ProjectError,
};
use crate::{Backend, Normalise};
use pss_cl::stages::RenderStages;
use pss_core::cpu::render::{self as cpu_render, Scene};
use pss_core::grid::{BallGrid, Grid};
use pss_core::{cpu, Cloud, CloudParams, Params, RenderParams, REFLECT, SHADOWS};
use serde::Serialize;
use std::time::Instant;

pub use pss_core::DEFAULT_COLOR;

#[derive(Clone, Debug)]
pub struct View {
    pub width: u32,
    pub height: u32,
    pub eye: [f32; 3],
    pub target: [f32; 3],
    pub up: [f32; 3],
    /// Vertical field of view, degrees.
    pub fov: f32,
    pub light: [f32; 3],
    pub reflect: bool,
    pub shadows: bool,
}

impl View {
    /// Refuses a degenerate camera: a non-finite `eye`, `target`, `up` or
    /// `light`, `eye == target` (or a view direction that is not finite in
    /// f32), `up` zero or parallel to the view direction, `fov` outside
    /// (0, 180) degrees, or an empty image. The message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |name: &str, a: [f32; 3]| {
            if a.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(format!("{name} {a:?} must be finite"))
            }
        };
        finite("eye", self.eye)?;
        finite("target", self.target)?;
        finite("up", self.up)?;
        finite("light", self.light)?;
        if !(self.fov > 0.0 && self.fov < 180.0) {
            return Err(format!("fov {} must lie in (0, 180) degrees", self.fov));
        }
        if self.width == 0 || self.height == 0 {
            return Err(format!(
                "width and height ({}x{}) must be positive",
                self.width, self.height
            ));
        }
        // in f64, as View::params then computes it in f32
        let d: [f64; 3] = [0, 1, 2].map(|a| self.target[a] as f64 - self.eye[a] as f64);
        let dl = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let d32 = [0, 1, 2].map(|a| self.target[a] - self.eye[a]);
        let l32 = (d32[0] * d32[0] + d32[1] * d32[1] + d32[2] * d32[2]).sqrt();
        if dl == 0.0 || l32 == 0.0 || !l32.is_finite() {
            return Err(format!(
                "eye {:?} and target {:?} must be distinct (and their distance finite)",
                self.eye, self.target
            ));
        }
        let u = self.up.map(|x| x as f64);
        let ul = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
        if ul == 0.0 {
            return Err(format!("up {:?} must not be zero", self.up));
        }
        let c = [
            d[1] * u[2] - d[2] * u[1],
            d[2] * u[0] - d[0] * u[2],
            d[0] * u[1] - d[1] * u[0],
        ];
        let sin = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt() / (dl * ul);
        if sin.is_nan() || sin <= 1e-4 {
            return Err(format!(
                "up {:?} must not be parallel to the view direction (target - eye)",
                self.up
            ));
        }
        Ok(())
    }

    /// The view in the kernels' coordinates: eye, target and light mapped by
    /// `n` (in f64); up, fov and the image unchanged.
    pub fn to_kernel(&self, n: &Normalise) -> View {
        View {
            eye: n.to_kernel(self.eye),
            target: n.to_kernel(self.target),
            light: n.to_kernel(self.light),
            ..self.clone()
        }
    }

    /// The camera: w = normalize(target - eye), u = normalize(w x up),
    /// v = u x w; pixel (i, j) looks along normalize(w + x u + y v).
    pub fn params(&self, cloud: &CloudParams, max_restarts: i32) -> RenderParams {
        let sub = |a: [f32; 3], b: [f32; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let cross = |a: [f32; 3], b: [f32; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let norm = |a: [f32; 3]| {
            let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            [a[0] / l, a[1] / l, a[2] / l]
        };
        let w = norm(sub(self.target, self.eye));
        let u = norm(cross(w, self.up));
        let v = cross(u, w);
        let mut flags = 0;
        if self.reflect {
            flags |= REFLECT;
        }
        if self.shadows {
            flags |= SHADOWS;
        }
        RenderParams {
            eye: [
                self.eye[0],
                self.eye[1],
                self.eye[2],
                (self.fov.to_radians() / 2.0).tan(),
            ],
            u: [u[0], u[1], u[2], self.width as f32 / self.height as f32],
            v: [v[0], v[1], v[2], 0.0],
            w: [w[0], w[1], w[2], 0.0],
            light: [self.light[0], self.light[1], self.light[2], 0.0],
            size: [self.width as i32, self.height as i32, flags, max_restarts],
            b: ball_radius(cloud.h),
            eps_hit: 1e-3 * cloud.h,
            reflectivity: 0.35,
            pad: 0,
        }
    }
}

/// The default light of a camera: above and to the left of the eye (half
/// the viewing distance up, a third of it to the left), so that the side the
/// camera sees is lit from wherever it looks.
pub fn light_for(eye: [f32; 3], target: [f32; 3], up: [f32; 3]) -> [f32; 3] {
    let f = |p: [f32; 3]| glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    let (e, t, up) = (f(eye), f(target), f(up));
    let w = t - e;
    let u = w.cross(up).normalize_or_zero();
    let v = u.cross(w).normalize_or_zero();
    let l = e + w.length() * (0.5 * v - 0.35 * u);
    if l.is_finite() {
        [l.x as f32, l.y as f32, l.z as f32]
    } else {
        eye
    }
}

/// The default view of `pos`: along the axis in which its bounding box is
/// thinnest (so the silhouette is the largest), from the negative side and
/// 20 degrees above, with +Z up (+Y up when the box is thinnest in Z, seen
/// from above); the light from [`light_for`].
pub fn frame_box(pos: &[[f32; 3]], width: u32, height: u32, fov: f32) -> View {
    let (lo, hi) = bounds(pos);
    frame_bounds(lo, hi, width, height, fov)
}

/// [`frame_box`] of the box `lo..hi`.
pub fn frame_bounds(lo: [f32; 3], hi: [f32; 3], width: u32, height: u32, fov: f32) -> View {
    let ext = [0, 1, 2].map(|a| hi[a] - lo[a]);
    let (s, c) = (20f32.to_radians().sin(), 20f32.to_radians().cos());
    let (dir, up) = if ext[2] < ext[0] && ext[2] < ext[1] {
        ([0.0, -s, c], [0.0, 1.0, 0.0])
    } else if ext[0] < ext[1] {
        ([-c, 0.0, s], [0.0, 0.0, 1.0])
    } else {
        ([0.0, -c, s], [0.0, 0.0, 1.0])
    };
    frame_bounds_from(lo, hi, width, height, fov, dir, up)
}

/// The robust box of `pos`: the 0.1 and 99.9 percentiles per axis (the
/// grids' box), so a few stray points do not shrink the view or the mesh to
/// nothing; exact for fewer than 1,000 points.
pub fn bounds(pos: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let n = pos.len();
    if n == 0 {
        return ([0.0; 3], [0.0; 3]);
    }
    let (lq, hq) = (n / 1000, n - 1 - n / 1000);
    let (mut lo, mut hi) = ([0f32; 3], [0f32; 3]);
    for a in 0..3 {
        let mut v: Vec<f32> = pos.iter().map(|p| p[a]).collect();
        lo[a] = *v.select_nth_unstable_by(lq, |x, y| x.total_cmp(y)).1;
        hi[a] = *v.select_nth_unstable_by(hq, |x, y| x.total_cmp(y)).1;
    }
    (lo, hi)
}

/// A view of the (robust, [`bounds`]) box of `pos` from the direction `dir` (from the
/// box's centre towards the eye) with `up`: the nearest eye that sees all 8
/// corners (5% margin); the light from [`light_for`].
pub fn frame_box_from(
    pos: &[[f32; 3]],
    width: u32,
    height: u32,
    fov: f32,
    dir: [f32; 3],
    up: [f32; 3],
) -> View {
    let (lo, hi) = bounds(pos);
    frame_bounds_from(lo, hi, width, height, fov, dir, up)
}

/// [`frame_box_from`] of the box `lo..hi`.
pub fn frame_bounds_from(
    lo: [f32; 3],
    hi: [f32; 3],
    width: u32,
    height: u32,
    fov: f32,
    dir: [f32; 3],
    up: [f32; 3],
) -> View {
    let c = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
    let r = 0.5 * ((0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f32>()).sqrt();
    let d = glam::Vec3::from_array(dir).normalize();
    let w = -d;
    let u = w.cross(glam::Vec3::from_array(up)).normalize();
    let v = u.cross(w);
    let tan_v = (fov.to_radians() / 2.0).tan();
    let tan_h = tan_v * width as f32 / height as f32;
    let mut dist = 0.0f32;
    for k in 0..8 {
        let q = [0, 1, 2].map(|a| if k >> a & 1 == 1 { hi[a] } else { lo[a] });
        let e = glam::Vec3::new(q[0] - c[0], q[1] - c[1], q[2] - c[2]);
        let (x, y, z) = (e.dot(u), e.dot(v), e.dot(w));
        dist = dist.max(x.abs() / tan_h - z).max(y.abs() / tan_v - z);
    }
    let dist = 1.05 * dist.max(1e-6 * r.max(1e-30));
    let eye = [0, 1, 2].map(|a| c[a] + d[a] * dist);
    View {
        width,
        height,
        eye,
        target: c,
        up,
        fov,
        light: light_for(eye, c, up),
        reflect: false,
        shadows: false,
    }
}

/// Default `h` of ray tracing, in mean sample spacings: less than
/// projection's [`crate::project::H_PER_SPACING`] (2.5, chosen for noise),
/// because a ray shows every feature the smoothing rounds off. Against ray
/// casts of the horse's and the dragon's own meshes from 14 cameras (`pss
/// bench truth --views all`, 256 px), 2.5 spacings put 0.75% and 1.24% of
/// the worst view's interior pixels on no surface of the mesh (the dragon's
/// horns and spines rounded off); 1.75, with the balls kept at
/// [`BALL_SPACINGS`], 0.40% and 0.53%, at 99.8-99.9% coverage (docs/ALGORITHM.md
/// section 6).
pub const H_PER_SPACING: f64 = 1.75;

/// Least radius of a sample's ball, in mean spacings: the polynomials must
/// overlap across the sampling's gaps whatever `h` (with `h` = 1.75 spacings,
/// balls of 0.75 h let 0.6-0.7% of the pixels see through to a surface
/// behind, 0.14-0.27% at this radius).
pub const BALL_SPACINGS: f32 = 1.875;

/// A sample's ball radius in kernel units (mean spacings) for the kernel
/// `h`: 0.75 h, at least [`BALL_SPACINGS`] (3/4 of the old default `h` of 2.5
/// spacings, so `--h` at 2.5 spacings or more renders as before).
pub fn ball_radius(h: f32) -> f32 {
    (0.75 * h).max(BALL_SPACINGS)
}

#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// Smoothing length in world units; default [`H_PER_SPACING`] mean spacings.
    pub h: Option<f64>,
    pub radius: Option<f64>,
    /// Iterations of section 6 per ray; default 2.
    pub iterations: u32,
    /// Adaptive smoothing length (`--adaptive-h`): a sample in a part sampled
    /// [`crate::project::ADAPT_FROM`] times more sparsely than the cloud's
    /// median gets an `h` (and ball) that grows with its spacing, at most
    /// [`crate::project::MAX_H_RATIO`] times ([`crate::project::spacing_ratios`]);
    /// a ray that hits it refines with that `h`. Off by default.
    pub adaptive: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            h: None,
            radius: None,
            iterations: 2,
            adaptive: false,
        }
    }
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct RenderStats {
    pub input: String,
    pub points: usize,
    pub dropped_frames: usize,
    /// Points left out as strays ([`crate::project::drop_strays`]).
    pub strays: usize,
    pub h: f64,
    pub rho: f64,
    /// Volumes: the refinement's width (world units) when the hits are its
    /// fit's (`ExtractOptions::refine`); none for the predictor's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refine_h: Option<f64>,
    pub iterations: u32,
    pub width: u32,
    pub height: u32,
    pub reflect: bool,
    pub shadows: bool,
    pub grid_cells: usize,
    pub grid_cell_size: f64,
    /// `adaptive`: samples whose h grew, the largest h over the global, and
    /// the grids (one per power-of-two level of h).
    pub adaptive_points: usize,
    pub h_ratio_max: f32,
    pub grid_levels: usize,
    /// `adaptive`: samples whose h shrank on a thin part or a tight bend
    /// ([`crate::project::bend_ratios`]).
    pub bent_points: usize,
    /// Parts of the cloud prepared each on grids of its own box (parts
    /// farther apart than any fit reaches), their hits composited by depth.
    pub parts: usize,
    /// Points of parts left out because float32 cannot hold their positions
    /// to h/16 (so far from the origin), and why.
    pub left_out_points: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub left_out_why: Option<String>,
    pub memory_bytes: usize,
    pub hits: usize,
    pub mean_iterations: f64,
    pub prepare_seconds: f64,
    pub frame_seconds: f64,
    pub primary_rays_per_second: f64,
    pub fps: f64,
    pub backend: String,
    pub device: String,
}

/// A cloud ready for rendering: grids, frames, colours, uploaded once.
pub struct Prepared<'b> {
    /// The cloud's grid (level 0: the samples' order and the ball grid's cells).
    pub grid: Grid,
    /// Every level's points as the kernels read them ([`Grid::lanes`]),
    /// concatenated at the offsets of `levels[l].levels`.
    pub lanes: Vec<f32>,
    /// Every level's cell starts, concatenated likewise.
    pub starts: Vec<u32>,
    /// The grids' parameters, the cloud's first (`params`); one more per
    /// power-of-two level of h under `--adaptive-h`.
    pub levels: Vec<CloudParams>,
    /// The samples' orientation hints, `.w` their h over the cloud's (0: 1).
    pub hint: Vec<[f32; 4]>,
    pub balls: BallGrid,
    pub frame_n: Vec<[f32; 4]>,
    pub frame_c: Vec<[f32; 4]>,
    /// Each sample's ball over `b`: its h ratio, or on a thin part or a
    /// bend the ratio its spacing gives, where the fit's h shrank.
    pub ball_ratio: Vec<f32>,
    pub colors: Vec<u32>,
    pub params: CloudParams,
    /// World <-> kernel coordinates: `grid`, `lanes`, `balls`, the frames
    /// and `params` are in kernel coordinates ([`Prepared::view_params`]).
    pub norm: Normalise,
    backend: &'b Backend,
    stages: Option<RenderStages<'b>>,
    pub stats: RenderStats,
    /// The cloud's other parts when it has several farther apart than any
    /// fit reaches ([`crate::project::split_far_apart`]), each prepared on
    /// grids of its own box (this one the first part); frames are their
    /// hits composited by depth. Shadow and reflection rays see their own
    /// part only.
    pub others: Vec<Prepared<'b>>,
}

/// One rendered frame: RGBA pixels (row-major, top row first) and per
/// pixel the hit (`.w` = 1) and its normal (`.w` = iterations used).
pub struct Frame {
    pub rgba: Vec<u32>,
    pub hit_p: Vec<[f32; 4]>,
    pub hit_n: Vec<[f32; 4]>,
    pub seconds: f64,
}

/// Builds the grids and the per-sample frames (`point_frame`), the strays
/// left out first ([`crate::project::drop_strays`]).
pub fn prepare<'b>(
    cloud: &Cloud,
    opts: &RenderOptions,
    backend: &'b Backend,
) -> Result<Prepared<'b>, ProjectError> {
    let t = Instant::now();
    let Some((rest, kept)) = crate::project::drop_strays(cloud) else {
        return prepare_kept(cloud, opts, backend);
    };
    let mut prep = prepare_kept(&rest, opts, backend)?;
    prep.stats.strays = cloud.len() - kept.len();
    prep.stats.prepare_seconds = t.elapsed().as_secs_f64();
    Ok(prep)
}

/// [`prepare`] of a cloud [`crate::project::drop_strays`] has been run on
/// (a caller that frames its view from the points without the strays: the
/// pass is not run twice).
pub fn prepare_kept<'b>(
    cloud: &Cloud,
    opts: &RenderOptions,
    backend: &'b Backend,
) -> Result<Prepared<'b>, ProjectError> {
    prepare_kept_with(cloud, opts, backend, &|_, _, _| {})
}

/// [`prepare_kept`], telling `progress` (stage, done, total) each step of
/// each part: the grid, the spacing, the level grids, the balls, the frames
/// (10^7 points take seconds there).
pub fn prepare_kept_with<'b>(
    cloud: &Cloud,
    opts: &RenderOptions,
    backend: &'b Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<Prepared<'b>, ProjectError> {
    let t = Instant::now();
    if cloud.len() >= crate::project::MIN_POINTS {
        let far = crate::project::split_far_apart(
            cloud,
            opts.h,
            H_PER_SPACING,
            opts.radius,
            opts.adaptive,
        );
        // only where one grid over the whole box would be coarser than the
        // parts' own (the cell count's cap over the empty space between
        // them): near parts render faster in one launch
        let coarse = |f: &crate::project::FarApart| {
            let cell = |pos: &[[f32; 3]]| Grid::frame(pos, f.h as f32, f.rho as f32).cell;
            let own = f
                .parts
                .iter()
                .map(|m| cell(&m.iter().map(|&i| cloud.pos[i as usize]).collect::<Vec<_>>()))
                .fold(0f32, f32::max);
            cell(&cloud.pos) > 1.5 * own
        };
        // and only parts farther apart than their own size: a shadow or a
        // reflection of one part on another is traced only within a part
        // (a ball above a ground plane keeps its shadow)
        let far = far.map(|mut f| {
            f.parts = merge_within_size(&cloud.pos, std::mem::take(&mut f.parts));
            f
        });
        if let Some(far) = far.filter(|f| f.parts.len() > 1).filter(coarse) {
            // one h for every part
            let part_opts = RenderOptions {
                h: Some(far.h),
                radius: Some(far.rho),
                ..opts.clone()
            };
            let mut parts = Vec::new();
            let mut left_out: Option<(usize, String)> = None;
            let mut refusal = None;
            for m in &far.parts {
                let sub = crate::project::subset(cloud, m.iter().map(|&i| i as usize));
                match prepare_part(&sub, &part_opts, backend, progress) {
                    Ok(p) => parts.push(p),
                    // a part whose samples have no frame renders nothing
                    Err(ProjectError::AllDropped(_)) => {}
                    // a part so far out that float32 cannot hold its
                    // positions to h/16 is left out (and said so); the
                    // others render
                    Err(ProjectError::Scale(msg)) => {
                        let (n, _) = left_out.get_or_insert((0, msg.clone()));
                        *n += m.len();
                        refusal = Some(ProjectError::Scale(msg));
                    }
                    Err(e) => return Err(e),
                }
            }
            if parts.is_empty() {
                return Err(refusal.unwrap_or(ProjectError::AllDropped(cloud.len())));
            }
            let mut first = parts.remove(0);
            first.others = parts;
            let st = &mut first.stats;
            st.parts = 1 + first.others.len();
            if let Some((n, why)) = left_out {
                st.left_out_points = n;
                st.left_out_why = Some(why);
            }
            for o in &first.others {
                let s = &o.stats;
                st.points += s.points;
                st.dropped_frames += s.dropped_frames;
                st.grid_cells += s.grid_cells;
                st.grid_cell_size = st.grid_cell_size.max(s.grid_cell_size);
                st.adaptive_points += s.adaptive_points;
                st.bent_points += s.bent_points;
                st.h_ratio_max = st.h_ratio_max.max(s.h_ratio_max);
                st.grid_levels = st.grid_levels.max(s.grid_levels);
                st.memory_bytes += s.memory_bytes;
            }
            st.prepare_seconds = t.elapsed().as_secs_f64();
            return Ok(first);
        }
    }
    prepare_part(cloud, opts, backend, progress)
}

/// `parts` (input indices) with any two merged whose boxes lie closer than
/// the larger box's longest side, until none do.
fn merge_within_size(pos: &[[f32; 3]], parts: Vec<Vec<u32>>) -> Vec<Vec<u32>> {
    let size = |b: &crate::project::PartBox| (0..3).map(|a| b.1[a] - b.0[a]).fold(0f64, f64::max);
    crate::project::merge_where(pos, parts, |b, c| {
        let r = size(b).max(size(c));
        (0..3).all(|a| b.0[a] - r <= c.1[a] && c.0[a] - r <= b.1[a])
    })
}

/// [`prepare_kept`] on one grid over the whole box of `cloud`.
fn prepare_part<'b>(
    cloud: &Cloud,
    opts: &RenderOptions,
    backend: &'b Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<Prepared<'b>, ProjectError> {
    let t = Instant::now();
    let n = cloud.len();
    const STEPS: usize = 5;
    progress("grid", 0, STEPS);
    let CloudSetup {
        h,
        rho,
        norm,
        grid,
        lanes,
        params,
        ..
    } = CloudSetup::new(cloud, opts.h, H_PER_SPACING, opts.radius, opts.iterations)?;
    // the samples in the grid's order (kernel units): their spacing, and
    // the level grids, which only adaptive h builds
    let kpos: Vec<[f32; 3]> = if opts.adaptive {
        grid.pts.iter().map(|p| [p[0], p[1], p[2]]).collect()
    } else {
        Vec::new()
    };
    // the fits' h ratios, and the balls': where a thin part or a bend
    // shrinks a fit's h, the ball keeps the size the spacing gives (with
    // the fit's, rays passed between the shrunk balls to the far side)
    progress("spacing", 1, STEPS);
    let (ratio, ball_ratio, bent) = if opts.adaptive {
        let (nb, d8) = local_spacing(&kpos);
        let mut ratio = spacing_ratios(&kpos, &d8, &nb);
        let ball = ratio.clone();
        let bent = bend_ratios(&kpos, &nb, &mut ratio, params.h, params.rho);
        (ratio, ball, bent)
    } else {
        (vec![1.0; n], vec![1.0; n], 0)
    };
    progress("levels", 2, STEPS);
    let (levels, lanes, starts) = level_grids(&grid, &kpos, lanes, &params, &ratio);
    progress("balls", 3, STEPS);
    // a sample's ball is `ball_radius` times its ratio, as render.cl takes it
    let b = ball_radius(params.h);
    let balls = BallGrid::build_radii(&grid, |i| b * ball_ratio[i]);
    let mut hint = orientation_hints(cloud, grid.pts.iter().map(Grid::input_index));
    for (hn, &r) in hint.iter_mut().zip(&ratio) {
        hn[3] = if r != 1.0 { r } else { 0.0 };
    }
    let colors: Vec<u32> = grid
        .pts
        .iter()
        .map(|p| {
            let c = cloud
                .color
                .as_ref()
                .map(|v| v[Grid::input_index(p)])
                .unwrap_or(DEFAULT_COLOR);
            c[0] as u32 | (c[1] as u32) << 8 | (c[2] as u32) << 16 | 255 << 24
        })
        .collect();
    progress("frames", 4, STEPS);
    let (stages, frame_n, frame_c) = match backend {
        Backend::OpenCl(rt) => {
            let st = RenderStages::new(
                rt,
                &levels,
                &lanes,
                &starts,
                &balls.balls,
                &balls.start,
                &ball_ratio,
                &colors,
            )?;
            let (fnv, fc) = st.point_frame(&hint)?;
            (Some(st), fnv, fc)
        }
        Backend::Cpu => {
            let mut fnv = vec![[0f32; 4]; n];
            let mut fc = vec![[0f32; 4]; n];
            cpu::render::point_frame(&lanes, &starts, &levels, &hint, &mut fnv, &mut fc);
            (None, fnv, fc)
        }
    };
    progress("frames", STEPS, STEPS);
    let stats = RenderStats {
        points: n,
        dropped_frames: frame_n.iter().filter(|f| !(f[3] > 0.0)).count(),
        h,
        rho,
        iterations: opts.iterations,
        grid_cells: grid.cells(),
        grid_cell_size: grid.cell as f64 * norm.scale,
        adaptive_points: ratio.iter().filter(|&&r| r > 1.0).count(),
        bent_points: bent,
        h_ratio_max: ratio.iter().copied().fold(1.0, f32::max),
        grid_levels: levels.len(),
        memory_bytes: grid.bytes() + 4 * (lanes.len() + starts.len()) + balls.bytes() + 56 * n,
        prepare_seconds: t.elapsed().as_secs_f64(),
        backend: backend.kind().into(),
        device: backend.device(),
        parts: 1,
        ..Default::default()
    };
    if stats.dropped_frames == n {
        // no sample has a local frame: every ray would miss
        return Err(ProjectError::AllDropped(n));
    }
    Ok(Prepared {
        norm,
        grid,
        lanes,
        starts,
        levels,
        hint,
        balls,
        frame_n,
        frame_c,
        ball_ratio,
        colors,
        params,
        backend,
        stages,
        stats,
        others: Vec::new(),
    })
}

/// The grids of the ray tracer: the cloud's `grid` (its `lanes`), then
/// under adaptive h one per level `L` up to that of the largest `ratio`
/// (the least `L` with `ratio <= 2^L`, `level_of` in render.cl), holding the
/// same points in cells `2^L` times larger, so a fit with a sample's `h`
/// reads as many cells as one with the cloud's (`kpos`: the grid's points,
/// which only a ratio above 1 needs). Returns their parameters and the
/// concatenated coordinate arrays and cell starts.
fn level_grids(
    grid: &Grid,
    kpos: &[[f32; 3]],
    lanes: Vec<f32>,
    params: &CloudParams,
    ratio: &[f32],
) -> (Vec<CloudParams>, Vec<f32>, Vec<u32>) {
    let level = |r: f32| {
        let mut l = 0u32;
        while l < 30 && r > (1u32 << l) as f32 {
            l += 1;
        }
        l
    };
    let top = ratio.iter().map(|&r| level(r)).max().unwrap_or(0);
    let nlev = top + 1;
    let mut g0 = *params;
    g0.levels = [0, 0, nlev, 0];
    let mut levels = vec![g0];
    let mut starts = grid.start.clone();
    let mut all = lanes;
    if top > 0 {
        assert_eq!(kpos.len(), grid.pts.len());
        for l in 1..=top {
            let s = (1u32 << l) as f32;
            let g = Grid::build(kpos, params.h * s, params.rho * s);
            let mut lp = g0;
            lp.origin = [g.origin[0], g.origin[1], g.origin[2], g.cell];
            lp.dims = [g.dims[0], g.dims[1], g.dims[2], params.dims[3]];
            lp.h = params.h * s;
            lp.rho = params.rho * s;
            lp.levels = [all.len() as u32, starts.len() as u32, nlev, 0];
            let gl = g.lanes();
            debug_assert_eq!(gl.len(), 3 * params.dims[3] as usize);
            all.extend_from_slice(&gl);
            starts.extend_from_slice(&g.start);
            levels.push(lp);
        }
    }
    (levels, all, starts)
}

/// Most times step 1 restarts past a point per ray.
pub const MAX_RESTARTS: i32 = 8;

impl<'b> Prepared<'b> {
    /// The prepared cloud as the CPU twin reads it, with the view `r`.
    pub fn scene<'s>(&'s self, r: &'s RenderParams) -> Scene<'s> {
        Scene {
            soa: &self.lanes,
            start: &self.starts,
            balls: &self.balls.balls,
            ball_start: &self.balls.start,
            frame_n: &self.frame_n,
            frame_c: &self.frame_c,
            ball_ratio: &self.ball_ratio,
            colors: &self.colors,
            g: &self.levels,
            r,
        }
    }

    /// The kernels' parameters of a world `view` (eye, target and light in
    /// kernel coordinates), as [`Prepared::render`] uses them.
    pub fn view_params(&self, view: &View) -> RenderParams {
        view.to_kernel(&self.norm)
            .params(&self.params, MAX_RESTARTS)
    }

    /// Renders one frame: `view` is in world coordinates, and so are the
    /// hits. With [`Prepared::others`], each part's frame, the nearest hit
    /// of each pixel kept.
    pub fn render(
        &mut self,
        view: &View,
        progress: &dyn Fn(&str, usize, usize),
    ) -> Result<Frame, ProjectError> {
        let mut frame = self.render_part(view, progress)?;
        if self.others.is_empty() {
            return Ok(frame);
        }
        let eye = view.eye;
        let dist2 = |p: &[f32; 4]| (0..3).map(|a| (p[a] - eye[a]).powi(2)).sum::<f32>();
        for o in &mut self.others {
            let f = o.render_part(view, progress)?;
            for k in 0..frame.rgba.len() {
                let nearer = f.hit_p[k][3] == 1.0
                    && (frame.hit_p[k][3] != 1.0 || dist2(&f.hit_p[k]) < dist2(&frame.hit_p[k]));
                if nearer {
                    frame.rgba[k] = f.rgba[k];
                    frame.hit_p[k] = f.hit_p[k];
                    frame.hit_n[k] = f.hit_n[k];
                }
            }
            frame.seconds += f.seconds;
        }
        let st = &mut self.stats;
        let hits: Vec<f32> = (0..frame.rgba.len())
            .filter(|&k| frame.hit_p[k][3] == 1.0)
            .map(|k| frame.hit_n[k][3])
            .collect();
        st.hits = hits.len();
        st.mean_iterations = hits.iter().map(|&x| x as f64).sum::<f64>() / hits.len().max(1) as f64;
        st.frame_seconds = frame.seconds;
        st.primary_rays_per_second = frame.rgba.len() as f64 / frame.seconds;
        st.fps = 1.0 / frame.seconds;
        Ok(frame)
    }

    /// The default view of the cloud `pos` (world units, as prepared):
    /// [`frame_box`] of its box grown by the samples' ball radius, as far as
    /// the surface reaches (a cloud of a few dozen points has balls of a
    /// good part of its box: its PSS filled the frame of the points' box).
    pub fn frame(&self, pos: &[[f32; 3]], width: u32, height: u32, fov: f32) -> View {
        let (lo, hi) = if self.others.is_empty() && self.stats.points == pos.len() {
            bounds(pos)
        } else {
            // parts far apart: the box of those that hold 1% of the samples
            // or more (a few far outliers would shrink the object to a
            // pixel); the parts left out or too small for a frame not in it
            let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
            for p in self.framed_parts() {
                let world: Vec<[f32; 3]> = p
                    .grid
                    .pts
                    .iter()
                    .map(|q| p.norm.to_world([q[0], q[1], q[2]]))
                    .collect();
                let (l, h) = bounds(&world);
                for a in 0..3 {
                    lo[a] = lo[a].min(l[a]);
                    hi[a] = hi[a].max(h[a]);
                }
            }
            (lo, hi)
        };
        let b = (ball_radius(self.params.h) as f64 * self.norm.scale) as f32;
        let b = if b.is_finite() { b } else { 0.0 };
        frame_bounds(lo.map(|x| x - b), hi.map(|x| x + b), width, height, fov)
    }

    /// The parts [`Prepared::frame`] frames: those holding 1% of the
    /// rendered samples or more (the largest always).
    pub fn framed_parts(&self) -> Vec<&Prepared<'b>> {
        let all: Vec<&Prepared<'b>> = std::iter::once(self).chain(&self.others).collect();
        let total: usize = all.iter().map(|p| p.grid.pts.len()).sum();
        let most = all.iter().map(|p| p.grid.pts.len()).max().unwrap_or(0);
        all.into_iter()
            .filter(|p| p.grid.pts.len() * 100 >= total || p.grid.pts.len() == most)
            .collect()
    }

    /// The float32 precision of `view`'s rays where they meet the cloud:
    /// (the eye's distance, the step of a float32 at the eye), in units of
    /// h, in the kernel coordinates of the part that resolves them best.
    pub fn eye_precision(&self, view: &View) -> (f64, f64) {
        std::iter::once(self)
            .chain(&self.others)
            .map(|p| {
                let k = view.to_kernel(&p.norm);
                let far = k.eye.iter().fold(0f32, |m, x| m.max(x.abs()));
                let hk = p.stats.h / p.norm.scale;
                let ulp = (f32::from_bits(far.to_bits() + 1) - far) as f64;
                (far as f64 / hk, ulp / hk)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("one part")
    }

    /// [`Prepared::render`] of this part alone.
    fn render_part(
        &mut self,
        view: &View,
        progress: &dyn Fn(&str, usize, usize),
    ) -> Result<Frame, ProjectError> {
        view.validate().map_err(ProjectError::BadView)?;
        let kv = view.to_kernel(&self.norm);
        kv.validate().map_err(|e| {
            ProjectError::Scale(format!("the view in kernel coordinates is degenerate: {e}"))
        })?;
        let r = kv.params(&self.params, MAX_RESTARTS);
        let total = (view.width * view.height) as usize;
        let t = Instant::now();
        let (rgba, mut hit_p, hit_n) = match &self.stages {
            Some(st) => {
                st.set_view(&r)?;
                let k = |f: u32, im: &mut [u32], p: ItemsMut, n: ItemsMut| st.render(f, im, p, n);
                run_pixels(&k, "render", total, progress)?
            }
            None => {
                let scene = self.scene(&r);
                let k = |f: u32, im: &mut [u32], p: ItemsMut, n: ItemsMut| {
                    cpu_render::render(&scene, f, im, p, n);
                    Ok(())
                };
                run_pixels(&k, "render", total, progress)?
            }
        };
        let seconds = t.elapsed().as_secs_f64();
        for p in hit_p.iter_mut().filter(|p| p[3] == 1.0) {
            let w = self.norm.to_world([p[0], p[1], p[2]]);
            p[..3].copy_from_slice(&w);
        }
        let hits: Vec<&[f32; 4]> = hit_n
            .iter()
            .zip(&hit_p)
            .filter(|(_, p)| p[3] == 1.0)
            .map(|(n, _)| n)
            .collect();
        self.stats.hits = hits.len();
        self.stats.mean_iterations =
            hits.iter().map(|n| n[3] as f64).sum::<f64>() / hits.len().max(1) as f64;
        self.stats.width = view.width;
        self.stats.height = view.height;
        self.stats.reflect = view.reflect;
        self.stats.shadows = view.shadows;
        self.stats.frame_seconds = seconds;
        self.stats.primary_rays_per_second = total as f64 / seconds;
        self.stats.fps = 1.0 / seconds;
        let _ = self.backend;
        Ok(Frame {
            rgba,
            hit_p,
            hit_n,
            seconds,
        })
    }
}

/// The voxel index box of the iso-surface: voxels at or above `iso` with a
/// 6-neighbour below it, their 0.1 and 99.9 percentiles per axis (a few
/// specks of noise that cross the iso-value far out do not set it: a noisy
/// MRI's view framed the whole volume), grown by one voxel; `None` when
/// there are none. The default camera of `pss render VOLUME` frames it.
pub fn surface_box(vol: &pss_core::Volume, iso: f32) -> Option<([usize; 3], [usize; 3])> {
    use rayon::prelude::*;
    let [nx, ny, nz] = vol.dims;
    let at = |i: usize, j: usize, k: usize| vol.data[vol.index(i, j, k)];
    // per slice: the surface voxels' counts per x and per y index
    let per_slice: Vec<(Vec<u64>, Vec<u64>)> = (0..nz)
        .into_par_iter()
        .map(|k| {
            let (mut cx, mut cy) = (vec![0u64; nx], vec![0u64; ny]);
            for j in 0..ny {
                for i in 0..nx {
                    if !(at(i, j, k) >= iso) {
                        continue;
                    }
                    let below = |ii: usize, jj: usize, kk: usize| at(ii, jj, kk) < iso;
                    let edge = (i > 0 && below(i - 1, j, k))
                        || (i + 1 < nx && below(i + 1, j, k))
                        || (j > 0 && below(i, j - 1, k))
                        || (j + 1 < ny && below(i, j + 1, k))
                        || (k > 0 && below(i, j, k - 1))
                        || (k + 1 < nz && below(i, j, k + 1));
                    if edge {
                        cx[i] += 1;
                        cy[j] += 1;
                    }
                }
            }
            (cx, cy)
        })
        .collect();
    let mut hist = [vec![0u64; nx], vec![0u64; ny], vec![0u64; nz]];
    for (k, (cx, cy)) in per_slice.iter().enumerate() {
        for (h, c) in hist[0].iter_mut().zip(cx) {
            *h += c;
        }
        for (h, c) in hist[1].iter_mut().zip(cy) {
            *h += c;
        }
        hist[2][k] = cx.iter().sum();
    }
    let total: u64 = hist[2].iter().sum();
    if total == 0 {
        return None;
    }
    // the index holding the q-th of the total, from below
    let quantile = |h: &[u64], q: u64| {
        let mut acc = 0;
        h.iter()
            .position(|&c| {
                acc += c;
                acc > q
            })
            .unwrap_or(h.len() - 1)
    };
    let cut = total / 1000;
    let lo = [0, 1, 2].map(|a| quantile(&hist[a], cut));
    let hi = [0, 1, 2].map(|a| quantile(&hist[a], total - 1 - cut));
    Some((
        [0, 1, 2].map(|a| lo[a].saturating_sub(1)),
        [0, 1, 2].map(|a| (hi[a] + 1).min(vol.dims[a] - 1)),
    ))
}

/// The default camera of a volume's ray cast: [`frame_box`] of the
/// iso-surface's box ([`surface_box`]; the volume's without one), so the
/// surface, not the volume's empty margin, fills the frame (the MNI brain at
/// iso 90: 17% -> 32% of the pixels).
pub fn frame_volume(vol: &pss_core::Volume, iso: f32, width: u32, height: u32, fov: f32) -> View {
    let (lo, hi) = surface_box(vol, iso).unwrap_or(([0; 3], [0, 1, 2].map(|a| vol.dims[a] - 1)));
    let corners: Vec<[f32; 3]> = (0..8)
        .map(|c| {
            [0, 1, 2].map(|a| {
                let i = if c >> a & 1 == 1 { hi[a] } else { lo[a] };
                (vol.origin[a] + i as f64 * vol.spacing[a]) as f32
            })
        })
        .collect();
    frame_box(&corners, width, height, fov)
}

/// Ray casts the PSS of a volume (section 5) with the extraction's weights
/// and predictor, or, with `opts.refine`, the refinement's quadratic fit
/// (section 4b: the surface `pss extract` writes by default). `view` is in world coordinates; hits come back in world
/// coordinates too.
pub fn raycast_volume(
    vol: &pss_core::Volume,
    opts: &crate::ExtractOptions,
    view: &View,
    backend: &Backend,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<(Frame, RenderStats), crate::ExtractError> {
    view.validate().map_err(crate::ExtractError::BadView)?;
    // the predictor's candidates are the extraction's (the distance band by
    // default: with the paper's value band a step such as a skull-stripped
    // MRI's mask edge, 0 to white matter, has no voxel within tau of the
    // iso-value, and 25% of the brain's pixels saw through it); the march's
    // sample test stays in value units, the value band's tau (a trigger: a
    // sign change between two samples triggers too)
    let (params, surface, [h, rho, _k, band_tau]) = crate::extract::resolve(vol, opts)?;
    let tau = match opts.band {
        crate::Band::Value => band_tau,
        // the value band's default (a --k or --tau given is in voxels here)
        crate::Band::Distance => {
            crate::extract::value_band_k(vol, || vol.value_range().unwrap_or((0.0, 0.0)))
        }
    };
    let iso = match surface {
        pss_core::weights::Surface::Iso { value, .. }
        | pss_core::weights::Surface::IsoDistance { value, .. } => value,
        _ => {
            return Err(crate::ExtractError::NeedsIso {
                by: crate::extract::IsoUse::Raycast,
            })
        }
    };
    let t = Instant::now();
    let wts = pss_core::weights::compute(vol, surface);
    if wts.pos.is_empty() {
        return Err(crate::ExtractError::NoCandidates);
    }
    let cands = pss_core::candidates::Candidates::build(&wts.w, &params);
    // the refinement's fit (`opts.refine`: the command line's default), its
    // width from the noise at the candidates as extraction chooses it; the
    // predictor's frames without (`pred_iters` 0)
    let refine = crate::extract::refine_params(vol, opts, &params, surface, || {
        crate::extract::refine_width(vol, &wts.pos, &params, iso)
    })?;
    let (qparams, inv_scale) = match &refine {
        Some(r) => (r.params, r.inv_scale),
        None => (
            Params {
                pred_iters: 0,
                ..params
            },
            1.0,
        ),
    };
    // the kernels work in voxel units relative to the origin
    let norm = Normalise {
        centre: vol.origin,
        scale: vol.voxel_unit(),
    };
    let lv = view.to_kernel(&norm);
    lv.validate().map_err(|e| {
        crate::ExtractError::Scale(format!("the view in voxel units is degenerate: {e}"))
    })?;
    let cloud_like = CloudParams {
        h: params.h,
        ..Default::default()
    };
    let rp = lv.params(&cloud_like, MAX_RESTARTS);
    let prepare_seconds = t.elapsed().as_secs_f64();
    let total = (view.width * view.height) as usize;
    let cast = match backend {
        Backend::OpenCl(rt) => {
            let c = pss_cl::stages::VolumeCast::new(
                rt, &params, &qparams, &vol.data, &cands, iso, tau as f32, inv_scale,
            )?;
            c.set_view(&rp)?;
            Some(c)
        }
        Backend::Cpu => None,
    };
    // the frame's time, without the uploads
    let t = Instant::now();
    let (rgba, mut hit_p, hit_n) = match &cast {
        Some(c) => {
            let k = |f: u32, im: &mut [u32], p: ItemsMut, n: ItemsMut| c.raycast(f, im, p, n);
            run_pixels(&k, "raycast", total, progress)?
        }
        None => {
            let k = |f: u32, im: &mut [u32], p: ItemsMut, n: ItemsMut| {
                pss_core::cpu::raycast::raycast(
                    &vol.data, &cands, &params, &qparams, &rp, iso, tau as f32, inv_scale, f, im,
                    p, n,
                );
                Ok(())
            };
            run_pixels(&k, "raycast", total, progress)?
        }
    };
    let seconds = t.elapsed().as_secs_f64();
    for p in hit_p.iter_mut().filter(|p| p[3] == 1.0) {
        let w = norm.to_world([p[0], p[1], p[2]]);
        p[..3].copy_from_slice(&w);
    }
    let hits: Vec<&[f32; 4]> = hit_n
        .iter()
        .zip(&hit_p)
        .filter(|(_, p)| p[3] == 1.0)
        .map(|(n, _)| n)
        .collect();
    let stats = RenderStats {
        points: wts.pos.len(),
        h,
        rho,
        refine_h: refine.map(|r| r.params.h as f64 * vol.voxel_unit()),
        width: view.width,
        height: view.height,
        hits: hits.len(),
        mean_iterations: hits.iter().map(|n| n[3] as f64).sum::<f64>() / hits.len().max(1) as f64,
        prepare_seconds,
        frame_seconds: seconds,
        primary_rays_per_second: total as f64 / seconds,
        fps: 1.0 / seconds,
        backend: backend.kind().into(),
        device: backend.device(),
        ..Default::default()
    };
    Ok((
        Frame {
            rgba,
            hit_p,
            hit_n,
            seconds,
        },
        stats,
    ))
}
