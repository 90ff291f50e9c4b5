//! Ground truth for ray tracing a scan's PSS (issue 15): the scan's own
//! triangle mesh ray cast through a BVH ([`pss_core::bvh`]) with the same
//! camera rays, compared pixel by pixel with the PSS of its vertices.
//!
//! Per view: the *interior* pixels are those whose 5x5 neighbourhood the
//! mesh covers entirely (2 px in from the silhouette); *covered* interior
//! pixels have a PSS hit. A hit is *off* the surface when it lies farther
//! than [`OFF_SPACINGS`] from every triangle, *outside* when the mesh has no
//! hit within 2 px of its pixel; a hit on the surface whose depth along the
//! ray exceeds the mesh's by more than [`FAR_SPACINGS`] mean spacings is
//! *behind* (the ray passed the front surface: see-through), one that falls
//! short of it by as much is *ahead* (a grazing ray on a ridge, reported but
//! not false). False hits are off + outside + behind. Depth errors are over
//! the interior pixels hit by both, in mean spacings. Interior pixels whose
//! mesh triangle has an edge longer than [`SAMPLED_SPACINGS`] (a large flat
//! face, such as the horse's hoof soles: its inside has no vertex for a
//! surface to be built from) are counted as *unsampled* and left out of the
//! rest. *Near-black* pixels are PSS hits
//! whose shade is below [`NEAR_BLACK`] of full intensity (what an unlit
//! surface gives).

use crate::render::{Frame, View};
use pss_core::bvh::TriBvh;
use serde::Serialize;

/// Depth difference (mean spacings) beyond which a hit is on another surface.
pub const FAR_SPACINGS: f64 = 3.0;
/// Longest triangle edge (mean spacings) of a sampled part of the mesh.
pub const SAMPLED_SPACINGS: f64 = 4.0;
/// Distance to the mesh (mean spacings) beyond which a hit is off the surface.
pub const OFF_SPACINGS: f64 = 1.0;
/// Luminance (0..1) below which a lit pixel counts as near-black: ambient
/// light alone gives 0.13 on the default colour.
pub const NEAR_BLACK: f64 = 0.2;

/// Six cameras around the box of `pos`, along -Y, +Y, -X, +X (up +Z) and
/// +Z, -Z (up +Y), each framing the whole box, with the default light
/// (above and to the left of the eye).
pub fn views_around(pos: &[[f32; 3]], width: u32, height: u32, fov: f32) -> Vec<(String, View)> {
    let dirs: [(&str, [f32; 3], [f32; 3]); 6] = [
        ("front (-Y)", [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]),
        ("back (+Y)", [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]),
        ("left (-X)", [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
        ("right (+X)", [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
        ("top (+Z)", [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
        ("bottom (-Z)", [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]),
    ];
    dirs.iter()
        .map(|(name, d, up)| {
            (
                name.to_string(),
                crate::render::frame_box_from(pos, width, height, fov, *d, *up),
            )
        })
        .collect()
}

/// Eight views from the corners of the cloud's box, 35 degrees above or
/// below its equator: oblique, low and high cameras, as users place them
/// (the axis views meet every surface square-on or edge-on).
pub fn views_corners(pos: &[[f32; 3]], width: u32, height: u32, fov: f32) -> Vec<(String, View)> {
    let mut out = Vec::new();
    for (zn, z) in [("high", 1.0f32), ("low", -1.0)] {
        for (xn, x) in [("-X", -1.0f32), ("+X", 1.0)] {
            for (yn, y) in [("-Y", -1.0f32), ("+Y", 1.0)] {
                let d = [x, y, z];
                out.push((
                    format!("{zn} {xn}{yn}"),
                    crate::render::frame_box_from(pos, width, height, fov, d, [0.0, 0.0, 1.0]),
                ));
            }
        }
    }
    out
}

/// A cloud whose density varies `k`-fold across the surface, from a mesh's
/// vertices `pos`: every vertex below the median along `axis`, one in `k`
/// (by a hash of its index) above it; `axis` 3: one in `k` everywhere (the
/// uniform reference). The mesh stays the truth of both halves.
pub fn thin_half(pos: &[[f32; 3]], k: usize, axis: usize) -> Vec<[f32; 3]> {
    if pos.is_empty() || k <= 1 {
        return pos.to_vec();
    }
    let median = if axis < 3 {
        let mut xs: Vec<f32> = pos.iter().map(|p| p[axis]).collect();
        let mid = xs.len() / 2;
        *xs.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
    } else {
        f32::NEG_INFINITY
    };
    let axis = axis.min(2);
    pos.iter()
        .enumerate()
        .filter(|(i, p)| {
            let hash = (*i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32;
            p[axis] < median || hash.is_multiple_of(k as u64)
        })
        .map(|(_, p)| *p)
        .collect()
}

/// What one view measured.
#[derive(Clone, Debug, Default, Serialize)]
pub struct TruthStats {
    pub view: String,
    /// Pixels the mesh covers, and those 2 px in from its silhouette.
    pub mesh_pixels: usize,
    pub interior: usize,
    /// Interior pixels left out: their triangle has an edge longer than [`SAMPLED_SPACINGS`].
    pub unsampled: usize,
    /// Fractions of the interior pixels.
    pub coverage: f64,
    pub missed: f64,
    pub behind: f64,
    pub ahead: f64,
    /// PSS hits with no mesh within 2 px, over the interior pixels.
    pub outside: f64,
    /// Interior PSS hits farther than [`OFF_SPACINGS`] from the mesh.
    pub off: f64,
    /// behind + off + outside.
    pub false_hits: f64,
    /// The same three measured in the cloud's *local* spacing at each pixel
    /// ([`LocalSpacing`], never below the mean): behind by more than
    /// [`FAR_SPACINGS`] of them, off by more than [`OFF_SPACINGS`] of them,
    /// outside (no mesh within 2 px) and farther than [`OFF_SPACINGS`] of
    /// them from the mesh. On a cloud whose density varies, an error of a
    /// dense spacing where the samples lie 3x farther apart is below what the
    /// samples resolve; on a uniform cloud local and mean spacing agree.
    /// NaN without a [`LocalSpacing`].
    pub behind_local: f64,
    pub off_local: f64,
    pub outside_local: f64,
    pub false_hits_local: f64,
    /// |depth error| over the interior pixels both hit, in mean spacings.
    pub depth_median: f64,
    pub depth_p95: f64,
    /// Fraction of the PSS's hit pixels below [`NEAR_BLACK`].
    pub near_black: f64,
    /// The same for the mesh shaded alike ([`shade_mesh`]): what the
    /// geometry and the light give without the PSS.
    pub mesh_near_black: f64,
}

/// A mesh ray cast for one view, per pixel.
pub struct MeshCast {
    /// Distance from the eye along the unit ray; infinity on a miss.
    pub depth: Vec<f32>,
    /// Unit normal facing the eye.
    pub normal: Vec<[f32; 3]>,
    /// Whether the triangle hit has no edge longer than `max_edge`.
    pub sampled: Vec<bool>,
}

/// Ray casts the mesh (`pos`, `tri`, its `bvh`) for every pixel of `view`.
pub fn cast_mesh(
    bvh: &TriBvh,
    pos: &[[f32; 3]],
    tri: &[[u32; 3]],
    view: &View,
    max_edge: f32,
) -> MeshCast {
    use rayon::prelude::*;
    let r = view.params(&Default::default(), 0);
    let (w, h) = (view.width as usize, view.height as usize);
    let long = |t: [u32; 3]| {
        (0..3).any(|a| {
            let (p, q) = (pos[t[a] as usize], pos[t[(a + 1) % 3] as usize]);
            (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>() > max_edge * max_edge
        })
    };
    let hits: Vec<(f32, [f32; 3], bool)> = (0..w * h)
        .into_par_iter()
        .map(|pix| {
            let d = camera_dir(&r, pix as u32);
            match bvh.intersect([r.eye[0], r.eye[1], r.eye[2]], d, 0.0, f32::INFINITY) {
                Some(hit) => (hit.t, hit.normal, !long(tri[hit.tri as usize])),
                None => (f32::INFINITY, [0.0; 3], false),
            }
        })
        .collect();
    MeshCast {
        depth: hits.iter().map(|h| h.0).collect(),
        normal: hits.iter().map(|h| h.1).collect(),
        sampled: hits.iter().map(|h| h.2).collect(),
    }
}

/// The unit direction of pixel `pix`'s camera ray, as `camera_ray` in
/// render.cl computes it (world units when `r` is a world view's).
pub fn camera_dir(r: &pss_core::RenderParams, pix: u32) -> [f32; 3] {
    let (w, h) = (r.size[0], r.size[1]);
    let (pi, pj) = ((pix % w as u32) as i32, (pix / w as u32) as i32);
    let x = (2.0 * (pi as f32 + 0.5) / w as f32 - 1.0) * r.eye[3] * r.u[3];
    let y = (1.0 - 2.0 * (pj as f32 + 0.5) / h as f32) * r.eye[3];
    let d = [0, 1, 2].map(|a| r.w[a] + x * r.u[a] + y * r.v[a]);
    let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    d.map(|c| c / l)
}

/// Whether every pixel within `r` px of `(i, j)` satisfies `f`.
fn all_within(w: usize, h: usize, i: usize, j: usize, r: usize, f: impl Fn(usize) -> bool) -> bool {
    if i < r || j < r || i + r >= w || j + r >= h {
        return false;
    }
    (j - r..=j + r).all(|y| (i - r..=i + r).all(|x| f(y * w + x)))
}

fn any_within(w: usize, h: usize, i: usize, j: usize, r: usize, f: impl Fn(usize) -> bool) -> bool {
    let (x0, y0) = (i.saturating_sub(r), j.saturating_sub(r));
    let (x1, y1) = ((i + r).min(w - 1), (j + r).min(h - 1));
    (y0..=y1).any(|y| (x0..=x1).any(|x| f(y * w + x)))
}

/// Each sample's own spacing, for clouds whose density varies: the
/// estimator of [`pss_core::grid::mean_spacing`] at the sample (`r_8
/// sqrt(pi / 8)`, `r_8` the distance to its 8th nearest neighbour), averaged
/// with its 8 neighbours', never below the cloud's mean spacing; looked up
/// at any point as the spacing of the nearest sample.
pub struct LocalSpacing {
    cell: f32,
    map: std::collections::HashMap<[i32; 3], Vec<u32>>,
    pos: Vec<[f32; 3]>,
    spacing: Vec<f32>,
    /// The least of `spacing`: the answer where no sample is near.
    floor: f32,
}

impl LocalSpacing {
    /// The samples `pos` (world units) of mean spacing `mean`.
    pub fn new(pos: &[[f32; 3]], mean: f64) -> LocalSpacing {
        const K: usize = 8;
        let cell = (2.0 * mean) as f32;
        let nb = pss_core::orient::knn(pos, K);
        let dist = |i: usize, j: u32| {
            let (p, q) = (pos[i], pos[j as usize]);
            (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f32>().sqrt()
        };
        let own: Vec<f32> = (0..pos.len())
            .map(|i| match nb[i].last() {
                Some(&j) if nb[i].len() == K => {
                    dist(i, j) * (std::f32::consts::PI / K as f32).sqrt()
                }
                _ => mean as f32,
            })
            .collect();
        let spacing: Vec<f32> = (0..pos.len())
            .map(|i| {
                let sum: f32 = own[i] + nb[i].iter().map(|&j| own[j as usize]).sum::<f32>();
                (sum / (1 + nb[i].len()) as f32).max(mean as f32)
            })
            .collect();
        let floor = spacing.iter().copied().fold(f32::INFINITY, f32::min);
        let mut map: std::collections::HashMap<[i32; 3], Vec<u32>> = Default::default();
        for (i, p) in pos.iter().enumerate() {
            map.entry(p.map(|x| (x / cell).floor() as i32))
                .or_default()
                .push(i as u32);
        }
        LocalSpacing {
            cell,
            map,
            pos: pos.to_vec(),
            spacing,
            floor,
        }
    }

    /// The spacing of the sample nearest `p` (searched ring by ring out to
    /// 64 cells; the mean spacing's floor beyond).
    pub fn at(&self, p: [f32; 3]) -> f64 {
        let c = p.map(|x| (x / self.cell).floor() as i32);
        let mut best = (f32::INFINITY, None);
        for ring in 0..64i32 {
            for dz in -ring..=ring {
                for dy in -ring..=ring {
                    for dx in -ring..=ring {
                        if dx.abs().max(dy.abs()).max(dz.abs()) != ring {
                            continue;
                        }
                        for &j in self
                            .map
                            .get(&[c[0] + dx, c[1] + dy, c[2] + dz])
                            .into_iter()
                            .flatten()
                        {
                            let q = self.pos[j as usize];
                            let d2 = (0..3).map(|a| (q[a] - p[a]).powi(2)).sum::<f32>();
                            if d2 < best.0 {
                                best = (d2, Some(j));
                            }
                        }
                    }
                }
            }
            // every sample within `ring` cells has been seen
            let reach = ring as f32 * self.cell;
            if best.1.is_some() && best.0 <= reach * reach {
                break;
            }
        }
        best.1.map_or(self.floor, |j| self.spacing[j as usize]) as f64
    }
}

/// Compares a PSS frame with the mesh's depth `truth` (from [`cast_mesh`])
/// for the same view; `spacing` is the cloud's mean spacing (world units);
/// with `local`, the false hits are also measured in the local spacing
/// (`*_local` of [`TruthStats`]).
pub fn compare(
    name: &str,
    frame: &Frame,
    view: &View,
    cast: &MeshCast,
    bvh: &TriBvh,
    spacing: f64,
    local: Option<&LocalSpacing>,
) -> TruthStats {
    let truth = &cast.depth[..];
    let (w, h) = (view.width as usize, view.height as usize);
    let eye = view.eye.map(|c| c as f64);
    let pss_depth = |pix: usize| -> Option<f64> {
        let p = frame.hit_p[pix];
        (p[3] == 1.0).then(|| {
            let d = [0, 1, 2].map(|a| p[a] as f64 - eye[a]);
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
        })
    };
    let mesh = |pix: usize| truth[pix].is_finite();
    let mut s = TruthStats {
        view: name.to_string(),
        ..Default::default()
    };
    let (mut missed, mut behind, mut ahead, mut outside, mut black, mut hits) = (0, 0, 0, 0, 0, 0);
    let mut off = 0;
    let off_max = (OFF_SPACINGS * spacing) as f32;
    let (mut behind_l, mut off_l, mut outside_l) = (0, 0, 0);
    let r = view.params(&Default::default(), 0);
    let mut err = Vec::new();
    for j in 0..h {
        for i in 0..w {
            let pix = j * w + i;
            let pd = pss_depth(pix);
            if mesh(pix) {
                s.mesh_pixels += 1;
            }
            if pd.is_some() {
                hits += 1;
                if luminance(frame.rgba[pix]) < NEAR_BLACK {
                    black += 1;
                }
                if !any_within(w, h, i, j, 2, mesh) {
                    outside += 1;
                    if let Some(l) = local {
                        let p = frame.hit_p[pix];
                        let p = [p[0], p[1], p[2]];
                        let far = (OFF_SPACINGS * l.at(p)) as f32;
                        if bvh.distance(p, far).is_none() {
                            outside_l += 1;
                        }
                    }
                }
            }
            if !all_within(w, h, i, j, 2, mesh) {
                continue;
            }
            if !cast.sampled[pix] {
                s.unsampled += 1;
                continue;
            }
            s.interior += 1;
            match pd {
                None => missed += 1,
                Some(d) => {
                    let e = (d - truth[pix] as f64) / spacing;
                    let p = frame.hit_p[pix];
                    if bvh.distance([p[0], p[1], p[2]], off_max).is_none() {
                        off += 1;
                    } else if e > FAR_SPACINGS {
                        behind += 1;
                    } else if e < -FAR_SPACINGS {
                        ahead += 1;
                    }
                    if let Some(l) = local {
                        let dir = camera_dir(&r, pix as u32);
                        let t = [0, 1, 2].map(|a| r.eye[a] + truth[pix] * dir[a]);
                        let sl = l.at(t);
                        if bvh
                            .distance([p[0], p[1], p[2]], (OFF_SPACINGS * sl) as f32)
                            .is_none()
                        {
                            off_l += 1;
                        } else if e * spacing > FAR_SPACINGS * sl {
                            behind_l += 1;
                        }
                    }
                    err.push(e.abs());
                }
            }
        }
    }
    // no interior pixel (an open or flat mesh seen edge-on): nothing to measure
    let n = if s.interior == 0 {
        f64::NAN
    } else {
        s.interior as f64
    };
    s.missed = missed as f64 / n;
    s.coverage = 1.0 - s.missed;
    s.behind = behind as f64 / n;
    s.ahead = ahead as f64 / n;
    s.outside = outside as f64 / n;
    s.off = off as f64 / n;
    s.false_hits = s.behind + s.off + s.outside;
    let ln = if local.is_some() { n } else { f64::NAN };
    s.behind_local = behind_l as f64 / ln;
    s.off_local = off_l as f64 / ln;
    s.outside_local = outside_l as f64 / ln;
    s.false_hits_local = s.behind_local + s.off_local + s.outside_local;
    err.sort_by(|a, b| a.total_cmp(b));
    let q = |f: f64| {
        err.get(((err.len() as f64 - 1.0) * f).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    s.depth_median = q(0.5);
    s.depth_p95 = q(0.95);
    s.near_black = black as f64 / hits.max(1) as f64;
    let mesh_rgba = shade_mesh(
        view,
        &cast.depth,
        &cast.normal,
        crate::render::DEFAULT_COLOR,
    );
    let dark = mesh_rgba
        .iter()
        .filter(|&&c| c != 0 && luminance(c) < NEAR_BLACK)
        .count();
    s.mesh_near_black = dark as f64 / s.mesh_pixels.max(1) as f64;
    s
}

/// The mesh shaded as the PSS is (Phong with the view's light and the
/// headlight, no shadows), RGBA like [`Frame::rgba`]; background 0.
pub fn shade_mesh(view: &View, depth: &[f32], normal: &[[f32; 3]], color: [u8; 3]) -> Vec<u32> {
    let r = view.params(&Default::default(), 0);
    let base = color.map(|c| c as f32 / 255.0);
    (0..depth.len())
        .map(|pix| {
            if !depth[pix].is_finite() {
                return 0;
            }
            let d = camera_dir(&r, pix as u32);
            let p = [0, 1, 2].map(|a| r.eye[a] + depth[pix] * d[a]);
            let n = normal[pix];
            let l = {
                let v = [0, 1, 2].map(|a| view.light[a] - p[a]);
                let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                v.map(|c| c / len)
            };
            let dot = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
            let diff = dot(n, l).max(0.0);
            let hv = {
                let v = [0, 1, 2].map(|a| l[a] - d[a]);
                let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                v.map(|c| c / len)
            };
            let spec = if diff > 0.0 {
                dot(n, hv).max(0.0).powi(32)
            } else {
                0.0
            };
            use pss_core::cpu::render::{AMBIENT, HEADLIGHT};
            let head = (-dot(n, d)).max(0.0);
            let c = base.map(|b| {
                (b * (AMBIENT + HEADLIGHT * head + (1.0 - AMBIENT - HEADLIGHT) * diff)
                    + 0.25 * spec)
                    .clamp(0.0, 1.0)
            });
            let q = c.map(|x| (x * 255.0 + 0.5) as u32);
            q[0] | q[1] << 8 | q[2] << 16 | 255 << 24
        })
        .collect()
}

/// Per pixel, what [`compare`] counts: red an interior pixel missed, blue a
/// hit behind the mesh, magenta a hit off the mesh, yellow a hit outside
/// it, light grey a hit ahead, grey a hit within [`FAR_SPACINGS`], dark grey
/// the mesh's other pixels.
pub fn error_image(
    frame: &Frame,
    view: &View,
    truth: &[f32],
    bvh: &TriBvh,
    spacing: f64,
) -> Vec<u32> {
    let (w, h) = (view.width as usize, view.height as usize);
    let eye = view.eye.map(|c| c as f64);
    let rgb = |r: u32, g: u32, b: u32| r | g << 8 | b << 16 | 255 << 24;
    let mesh = |pix: usize| truth[pix].is_finite();
    (0..w * h)
        .map(|pix| {
            let (i, j) = (pix % w, pix / w);
            let p = frame.hit_p[pix];
            let interior = all_within(w, h, i, j, 2, mesh);
            if p[3] != 1.0 {
                return if interior {
                    rgb(230, 30, 30)
                } else if mesh(pix) {
                    rgb(60, 60, 60)
                } else {
                    0
                };
            }
            if !any_within(w, h, i, j, 2, mesh) {
                return rgb(240, 220, 40);
            }
            if !mesh(pix) {
                return rgb(160, 160, 160);
            }
            let d = [0, 1, 2].map(|a| p[a] as f64 - eye[a]);
            let e =
                ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() - truth[pix] as f64) / spacing;
            if bvh
                .distance([p[0], p[1], p[2]], (OFF_SPACINGS * spacing) as f32)
                .is_none()
            {
                rgb(230, 40, 230)
            } else if e > FAR_SPACINGS {
                rgb(40, 80, 240)
            } else if e < -FAR_SPACINGS {
                rgb(210, 210, 210)
            } else {
                rgb(160, 160, 160)
            }
        })
        .collect()
}

/// Relative luminance (Rec. 709 weights on the 8-bit values, 0..1) of a packed pixel.
fn luminance(c: u32) -> f64 {
    (0.2126 * (c & 255) as f64
        + 0.7152 * ((c >> 8) & 255) as f64
        + 0.0722 * ((c >> 16) & 255) as f64)
        / 255.0
}

/// Shadow rays against the mesh's: what one view measured.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ShadowStats {
    pub view: String,
    /// Pixels compared: interior, hit by both on the same surface (within
    /// a spacing), facing the light (mesh normal . light >= 0.2).
    pub compared: usize,
    /// Of those, the mesh's shadow ray (through the BVH) is blocked.
    pub mesh_shadowed: usize,
    /// The PSS is in shadow where the mesh is lit (self-shadowing), over the
    /// mesh's lit pixels.
    pub false_shadow: f64,
    /// The PSS is lit where the mesh is in shadow, over its shadowed pixels.
    pub missed_shadow: f64,
}

/// Compares the PSS's shadows with the mesh's: `lit` and `shadowed` are the
/// same view rendered without and with shadow rays (a pixel is in the
/// PSS's shadow when its luminance drops by more than 0.02: the light's
/// diffuse share there is at least 0.55 x 0.2 of the albedo); the mesh's
/// shadow ray starts half a spacing off its hit along its normal, as the
/// PSS's does, towards the view's light.
pub fn compare_shadows(
    name: &str,
    lit: &Frame,
    shadowed: &Frame,
    view: &View,
    cast: &MeshCast,
    bvh: &TriBvh,
    spacing: f64,
) -> ShadowStats {
    let (w, h) = (view.width as usize, view.height as usize);
    let r = view.params(&Default::default(), 0);
    let mesh = |pix: usize| cast.depth[pix].is_finite();
    let mut s = ShadowStats {
        view: name.to_string(),
        ..Default::default()
    };
    let (mut lit_n, mut false_shadow, mut missed) = (0usize, 0usize, 0usize);
    for j in 0..h {
        for i in 0..w {
            let pix = j * w + i;
            if !all_within(w, h, i, j, 2, mesh) || !cast.sampled[pix] {
                continue;
            }
            let (p, q) = (lit.hit_p[pix], shadowed.hit_p[pix]);
            if p[3] != 1.0 || q[3] != 1.0 {
                continue;
            }
            let d = camera_dir(&r, pix as u32);
            let t = cast.depth[pix];
            let pm = [0, 1, 2].map(|a| view.eye[a] + t * d[a]);
            let pd = ((0..3).map(|a| (p[a] - view.eye[a]).powi(2)).sum::<f32>()).sqrt();
            if ((pd - t) as f64).abs() > spacing {
                continue;
            }
            let to_l = [0, 1, 2].map(|a| view.light[a] - pm[a]);
            let dist = (to_l.iter().map(|x| x * x).sum::<f32>()).sqrt();
            let l = to_l.map(|x| x / dist);
            let n = cast.normal[pix];
            if n[0] * l[0] + n[1] * l[1] + n[2] * l[2] < 0.2 {
                continue;
            }
            s.compared += 1;
            let off = 0.5 * spacing as f32;
            let start = [0, 1, 2].map(|a| pm[a] + off * n[a]);
            let blocked = bvh.intersect(start, l, 0.0, dist).is_some();
            let dark = luminance(shadowed.rgba[pix]) < luminance(lit.rgba[pix]) - 0.02;
            if blocked {
                s.mesh_shadowed += 1;
                if !dark {
                    missed += 1;
                }
            } else {
                lit_n += 1;
                if dark {
                    false_shadow += 1;
                }
            }
        }
    }
    s.false_shadow = false_shadow as f64 / lit_n.max(1) as f64;
    s.missed_shadow = missed as f64 / s.mesh_shadowed.max(1) as f64;
    s
}
