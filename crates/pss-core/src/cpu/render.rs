//! Twin of `kernels-cl/render.cl`: per-sample frames and per-pixel ray
//! tracing of a cloud's PSS with the ball grid.

use super::common::{frame_tangents, xyz};
use super::flops::{self, add};
use super::project::{cloud_point, local_fit};
use crate::{CloudParams, RenderParams};
use glam::{IVec3, Vec3, Vec4};
use rayon::prelude::*;

/// The cloud as the ray kernels see it (all arrays in grid-sorted order).
#[derive(Clone, Copy)]
pub struct Scene<'a> {
    /// The cloud's coordinate arrays ([`crate::grid::Grid::lanes`]).
    pub soa: &'a [f32],
    pub start: &'a [u32],
    pub balls: &'a [u32],
    pub ball_start: &'a [u32],
    /// `frame_n.w`: the sample's h over the cloud's (0: no frame).
    pub frame_n: &'a [[f32; 4]],
    pub frame_c: &'a [[f32; 4]],
    /// Each sample's ball radius over `b`: its h ratio but where the fit's
    /// h shrank on a thin part or a bend (`render.cl`).
    pub ball_ratio: &'a [f32],
    pub colors: &'a [u32],
    /// The grids, the cloud's first (`CloudParams::levels`; `render.cl`).
    pub g: &'a [CloudParams],
    pub r: &'a RenderParams,
}

/// The grid a fit with `h = ratio * g[0].h` reads: level `L`, the least
/// with `ratio <= 2^L`.
pub fn level_of(g: &[CloudParams], ratio: f32) -> &CloudParams {
    let top = (g[0].levels[2] as i32).max(1) - 1;
    let mut l = 0;
    while l < top && ratio > (1 << l) as f32 {
        l += 1;
    }
    &g[l as usize]
}

/// `local_fit` with a sample's h and rho (`ratio` times the cloud's) on the
/// grid of its level.
pub fn sample_fit(
    soa: &[f32],
    start: &[u32],
    g: &[CloudParams],
    ratio: f32,
    r: Vec3,
    n_prev: Vec3,
) -> Option<(Vec3, [f32; 4])> {
    let gl = level_of(g, ratio);
    local_fit(
        &soa[gl.levels[0] as usize..],
        &start[gl.levels[1] as usize..],
        gl,
        (g[0].h * ratio, g[0].rho * ratio),
        r,
        n_prev,
    )
}

pub fn point_frame_one(
    soa: &[f32],
    start: &[u32],
    g: &[CloudParams],
    p: Vec3,
    hint: Vec4,
) -> Option<(Vec3, [f32; 4])> {
    let h3 = hint.truncate();
    let n0 = if h3.dot(h3) > 0.0 { h3 } else { Vec3::Z };
    let ratio = if hint.w > 0.0 { hint.w } else { 1.0 };
    sample_fit(soa, start, g, ratio, p, n0)
}

/// Same contract as the `point_frame` kernel: `hint.w` is the sample's h
/// over the cloud's (0: 1), and comes back in `frame_n.w`.
pub fn point_frame(
    soa: &[f32],
    start: &[u32],
    g: &[CloudParams],
    hint: &[[f32; 4]],
    frame_n: &mut [[f32; 4]],
    frame_c: &mut [[f32; 4]],
) {
    frame_n
        .par_iter_mut()
        .zip(frame_c.par_iter_mut())
        .enumerate()
        .for_each(|(gid, (fnv, fc))| {
            let hn = Vec4::from_array(hint[gid]);
            match point_frame_one(soa, start, g, cloud_point(soa, &g[0], gid), hn) {
                Some((n, c)) => {
                    *fnv = [n.x, n.y, n.z, if hn.w > 0.0 { hn.w } else { 1.0 }];
                    *fc = c;
                }
                None => {
                    *fnv = [0.0; 4];
                    *fc = [0.0; 4];
                }
            }
        });
}

/// Smallest `s > s_min` where the ray meets the frame's polynomial; infinity when none.
pub fn ray_poly(o: Vec3, d: Vec3, q: Vec3, n: Vec3, c: Vec4, inv_h: f32, s_min: f32) -> f32 {
    let (lo, hi) = ray_poly_roots(o, d, q, n, c, inv_h);
    if lo > s_min {
        lo
    } else if hi > s_min {
        hi
    } else {
        f32::INFINITY
    }
}

/// The nearest root beyond `s_min` inside the ball of squared radius `b2`
/// around `q`; infinity when none. (The kernel's arguments, one for one.)
#[allow(clippy::too_many_arguments)]
pub fn ray_poly_in_ball(
    o: Vec3,
    d: Vec3,
    q: Vec3,
    n: Vec3,
    c: Vec4,
    inv_h: f32,
    s_min: f32,
    b2: f32,
) -> f32 {
    let (lo, hi) = ray_poly_roots(o, d, q, n, c, inv_h);
    let inside = |s: f32| {
        let e = o + s * d - q;
        s > s_min && e.dot(e) < b2
    };
    if inside(lo) {
        lo
    } else if inside(hi) {
        hi
    } else {
        f32::INFINITY
    }
}

/// Both roots of the ray and the polynomial, in order (infinity for a
/// missing one).
pub fn ray_poly_roots(o: Vec3, d: Vec3, q: Vec3, n: Vec3, c: Vec4, inv_h: f32) -> (f32, f32) {
    let (u, v) = frame_tangents(n);
    let e = o - q;
    let (x0, y0, z0) = (e.dot(u) * inv_h, e.dot(v) * inv_h, e.dot(n));
    let (dx, dy, dz) = (d.dot(u) * inv_h, d.dot(v) * inv_h, d.dot(n));
    let a2 = c.x * dx * dx + c.y * dy * dy + c.z * dx * dy;
    let a1 = 2.0 * c.x * x0 * dx + 2.0 * c.y * y0 * dy + c.z * (x0 * dy + y0 * dx) - dz;
    let a0 = c.x * x0 * x0 + c.y * y0 * y0 + c.z * x0 * y0 + c.w - z0;
    let (s1, s2);
    if a2.abs() * 1e6 <= a1.abs() {
        if a1 == 0.0 {
            return (f32::INFINITY, f32::INFINITY);
        }
        s1 = -a0 / a1;
        s2 = f32::INFINITY;
    } else {
        let disc = a1 * a1 - 4.0 * a2 * a0;
        if disc < 0.0 {
            return (f32::INFINITY, f32::INFINITY);
        }
        let sq = disc.sqrt();
        let qq = -0.5 * (a1 + if a1 >= 0.0 { sq } else { -sq });
        s1 = qq / a2;
        s2 = if qq != 0.0 { a0 / qq } else { f32::INFINITY };
    }
    (s1.min(s2), s1.max(s2))
}

fn sel(c: bool, a: f32, b: f32) -> f32 {
    if c {
        a
    } else {
        b
    }
}

/// Step 1: the nearest ball-bounded polynomial hit in `(s_min, s_max)` by 3D DDA.
pub fn first_hit(sc: &Scene, o: Vec3, d: Vec3, s_min: f32, s_max: f32) -> Option<(usize, f32)> {
    let g = &sc.g[0];
    let org = Vec3::new(g.origin[0], g.origin[1], g.origin[2]);
    let cell = g.origin[3];
    let dims = IVec3::new(g.dims[0], g.dims[1], g.dims[2]);
    let top = org + dims.as_vec3() * cell;
    add(flops::FIRST_HIT_SETUP);
    let inv = Vec3::ONE / d;
    let (ta, tb) = ((org - o) * inv, (top - o) * inv);
    let (tmin3, tmax3) = (ta.min(tb), ta.max(tb));
    let t0 = tmin3.x.max(tmin3.y).max(tmin3.z).max(s_min);
    let t1 = tmax3.x.min(tmax3.y).min(tmax3.z).min(s_max);
    if !(t0 <= t1) {
        return None;
    }
    let p = o + t0 * d;
    let mut c = ((p - org) / cell)
        .floor()
        .as_ivec3()
        .clamp(IVec3::ZERO, dims - 1);
    let step = IVec3::new(
        if d.x > 0.0 { 1 } else { -1 },
        if d.y > 0.0 { 1 } else { -1 },
        if d.z > 0.0 { 1 } else { -1 },
    );
    let next = org
        + (c.as_vec3()
            + Vec3::new(
                sel(d.x > 0.0, 1.0, 0.0),
                sel(d.y > 0.0, 1.0, 0.0),
                sel(d.z > 0.0, 1.0, 0.0),
            ))
            * cell;
    let mut tmax = (next - o) * inv;
    let tdelta = (cell * inv).abs();
    let mut best = f32::INFINITY;
    let mut bi = None;
    for _ in 0..4 * (dims.x + dims.y + dims.z) {
        let cid = ((c.z * dims.y + c.y) * dims.x + c.x) as usize;
        for &i in &sc.balls[sc.ball_start[cid] as usize..sc.ball_start[cid + 1] as usize] {
            let i = i as usize;
            let fnv = sc.frame_n[i];
            if !(fnv[3] > 0.0) {
                continue;
            }
            let q = cloud_point(sc.soa, g, i);
            add(flops::BALL_TEST);
            // the sample's ball (radius b times its ball ratio)
            let rb = sc.r.b * sc.ball_ratio[i];
            let b2 = rb * rb;
            // a ray that passes the ball by cannot meet its polynomial inside it
            let eq = q - o;
            let off = eq - eq.dot(d) * d; // not |eq|^2 - along^2: that cancels
            if off.dot(off) > b2 * 1.0001 {
                continue;
            }
            // the nearest root inside the ball: the nearer root of the
            // quadratic often lies outside it while the other is the surface
            let s = ray_poly_in_ball(
                o,
                d,
                q,
                xyz(fnv),
                Vec4::from_array(sc.frame_c[i]),
                1.0 / (g.h * fnv[3]),
                s_min,
                b2,
            );
            add(flops::RAY_POLY + 2 * flops::BALL_HIT);
            if !(s < best) || s > s_max {
                continue;
            }
            best = s;
            bi = Some(i);
        }
        add(flops::DDA_STEP);
        let t_exit = tmax.x.min(tmax.y).min(tmax.z);
        if best <= t_exit || t_exit > t1 {
            break;
        }
        if tmax.x <= tmax.y && tmax.x <= tmax.z {
            c.x += step.x;
            tmax.x += tdelta.x;
        } else if tmax.y <= tmax.z {
            c.y += step.y;
            tmax.y += tdelta.y;
        } else {
            c.z += step.z;
            tmax.z += tdelta.z;
        }
        if c.cmplt(IVec3::ZERO).any() || c.cmpge(dims).any() {
            break;
        }
    }
    bi.map(|i| (i, best))
}

/// A ray's hit: sample index, ray parameter, normal (facing the ray's
/// origin) and iterations used.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub i: usize,
    pub s: f32,
    pub n: Vec3,
    pub iters: i32,
}

/// The full intersection of section 6: step 1, then refinement by local fits.
pub fn trace_ray(sc: &Scene, o: Vec3, d: Vec3, mut s_min: f32, s_max: f32) -> Option<Hit> {
    let g = &sc.g[0];
    for _ in 0..sc.r.size[3] {
        let (i, mut s) = first_hit(sc, o, d, s_min, s_max)?;
        let q = cloud_point(sc.soa, g, i);
        let fnv = sc.frame_n[i];
        let mut n = xyz(fnv);
        // the refinement keeps the hit sample's h and its ball
        let ratio = fnv[3];
        let inv_h = 1.0 / (g.h * ratio);
        let bi = sc.r.b * sc.ball_ratio[i];
        let b2 = bi * bi;
        let eps = sc.r.eps_hit * ratio;
        let mut left = false;
        let mut it = 0;
        while it < g.iterations {
            add(flops::REFINE_STEP);
            let r = o + s * d;
            let Some((m, coef)) = sample_fit(sc.soa, sc.start, sc.g, ratio, r, n) else {
                left = true;
                break;
            };
            n = m;
            if coef[3].abs() < eps {
                it += 1;
                break;
            }
            let s_new = ray_poly(o, d, r, n, Vec4::from_array(coef), inv_h, s_min);
            add(flops::RAY_POLY + flops::BALL_HIT);
            let e = o + s_new * d - q;
            if !(s_new <= s_max) || e.dot(e) >= b2 {
                left = true;
                break;
            }
            s = s_new;
            it += 1;
        }
        if left {
            s_min = s;
            continue;
        }
        if n.dot(d) > 0.0 {
            n = -n;
        }
        return Some(Hit { i, s, n, iters: it });
    }
    None
}

pub fn pack_rgba(c: Vec3, a: f32) -> u32 {
    let q = |x: f32| (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u32;
    q(c.x) | (q(c.y) << 8) | (q(c.z) << 16) | (q(a) << 24)
}

fn albedo(colors: &[u32], i: usize) -> Vec3 {
    let c = colors[i];
    Vec3::new(
        (c & 255) as f32,
        ((c >> 8) & 255) as f32,
        ((c >> 16) & 255) as f32,
    ) / 255.0
}

/// Ambient share of the shading (`AMBIENT` in render.cl).
pub const AMBIENT: f32 = 0.15;
/// Share of the headlight, a light at the eye (`HEADLIGHT` in render.cl).
pub const HEADLIGHT: f32 = 0.3;

/// Phong with a point light and a dim headlight; `n` faces the viewer; `lit`
/// 0 in shadow (the headlight casts none).
pub fn phong(base: Vec3, p: Vec3, n: Vec3, d: Vec3, light: Vec3, lit: f32) -> Vec3 {
    let l = (light - p).normalize();
    let diff = n.dot(l).max(0.0);
    let h = (l - d).normalize();
    let spec = if diff > 0.0 {
        n.dot(h).max(0.0).powi(32)
    } else {
        0.0
    };
    // a dim headlight (the eye's own light) keeps every surface the ray
    // sees above black, whatever the point light's position
    let head = n.dot(-d).max(0.0);
    base * (AMBIENT + HEADLIGHT * head + (1.0 - AMBIENT - HEADLIGHT) * diff * lit)
        + Vec3::splat(0.25 * spec * lit)
}

/// Phong with a point light, two-sided, with the shadow ray when asked.
pub fn shade(sc: &Scene, p: Vec3, n: Vec3, d: Vec3, i: usize) -> Vec3 {
    add(flops::SHADE);
    let to_l = xyz(sc.r.light) - p;
    let dist = to_l.length();
    let l = to_l / dist;
    let mut lit = 1.0;
    if sc.r.size[2] & 2 != 0 && n.dot(l) > 0.0 {
        let off = 0.5 * sc.r.b * sc.ball_ratio[i];
        if trace_ray(sc, p + off * n, l, 0.0, dist).is_some() {
            lit = 0.0;
        }
    }
    phong(albedo(sc.colors, i), p, n, d, xyz(sc.r.light), lit)
}

/// The camera ray of pixel `pix` (i from the left, j from the top).
pub fn camera_ray(r: &RenderParams, pix: u32) -> (Vec3, Vec3) {
    add(flops::CAMERA_RAY);
    let (w, h) = (r.size[0], r.size[1]);
    let (pi, pj) = ((pix % w as u32) as i32, (pix / w as u32) as i32);
    let x = (2.0 * (pi as f32 + 0.5) / w as f32 - 1.0) * r.eye[3] * r.u[3];
    let y = (1.0 - 2.0 * (pj as f32 + 0.5) / h as f32) * r.eye[3];
    let d = (xyz(r.w) + x * xyz(r.u) + y * xyz(r.v)).normalize();
    (xyz(r.eye), d)
}

/// One pixel, as the `render` kernel computes it: colour and hit.
pub fn render_one(sc: &Scene, pix: u32) -> (u32, [f32; 4], [f32; 4]) {
    let (o, d) = camera_ray(sc.r, pix);
    let Some(hit) = trace_ray(sc, o, d, 0.0, f32::INFINITY) else {
        return (0, [0.0; 4], [0.0; 4]);
    };
    let p = o + hit.s * d;
    let mut col = shade(sc, p, hit.n, d, hit.i);
    if sc.r.size[2] & 1 != 0 {
        let rd = d - 2.0 * d.dot(hit.n) * hit.n;
        let off = 0.5 * sc.r.b * sc.ball_ratio[hit.i];
        if let Some(h2) = trace_ray(sc, p + off * hit.n, rd, 0.0, f32::INFINITY) {
            let p2 = p + off * hit.n + h2.s * rd;
            let c2 = shade(sc, p2, h2.n, rd, h2.i);
            col = col.lerp(c2, sc.r.reflectivity);
        }
    }
    (
        pack_rgba(col, 1.0),
        [p.x, p.y, p.z, 1.0],
        [hit.n.x, hit.n.y, hit.n.z, hit.iters as f32],
    )
}

/// Same contract as the `render` kernel: pixels `first..first + image.len()`.
pub fn render(
    sc: &Scene,
    first: u32,
    image: &mut [u32],
    hit_p: &mut [[f32; 4]],
    hit_n: &mut [[f32; 4]],
) {
    image
        .par_iter_mut()
        .zip(hit_p.par_iter_mut())
        .zip(hit_n.par_iter_mut())
        .enumerate()
        .for_each(|(gid, ((im, hp), hn))| {
            (*im, *hp, *hn) = render_one(sc, first + gid as u32);
        });
}
