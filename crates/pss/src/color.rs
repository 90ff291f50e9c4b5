//! Colouring points (`--color`, `--colormap`): a constant, the volume's
//! value at the point (trilinear), the projection's quality (distance
//! moved), the normal, or the mean curvature; scalars through a colormap
//! (the perceptual viridis or magma of the `colorous` crate, or a linear
//! grey).

use pss_core::{PointSet, VolumeSource};

/// What the colour shows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ColorBy {
    /// Every point the same colour (the default ivory).
    Constant,
    /// The volume's value at the point, over the volume's value range.
    Value,
    /// The distance the projection moved the point, over 0..`h`.
    Quality,
    /// The unit normal as RGB (`(n + 1) / 2`).
    Normal,
    /// The mean curvature ([`mean_curvature`]): flat at the colormap's
    /// middle, convex (bending away from the normal) above, concave below,
    /// the 95th percentile of its magnitude at the ends.
    Curvature,
}

/// Neighbours of each point in [`mean_curvature`]'s fits (itself included).
pub const CURVATURE_NEIGHBOURS: usize = 16;

/// The mean curvature at each point (1 / world length; positive where the
/// surface bends away from the normal, as a sphere with outward normals):
/// a quadric `z = a x^2 + b x y + c y^2 + d x + e y` fitted by least squares
/// to its [`CURVATURE_NEIGHBOURS`] nearest points in the frame of its
/// normal, `H = -(a + c)`. NaN where the fit is singular (fewer than six
/// points, all in a line) or the normal is zero.
pub fn mean_curvature(pos: &[[f32; 3]], nrm: &[[f32; 3]]) -> Vec<f32> {
    use rayon::prelude::*;
    let tree = pss_core::kdtree::KdTree::new(pos);
    pos.par_iter()
        .zip(nrm)
        .map(|(p, n)| {
            if n.iter().all(|&x| x == 0.0) {
                return f32::NAN;
            }
            let (u, v) = pss_core::cpu::common::tangents(*n);
            let nb = tree.nearest(p, CURVATURE_NEIGHBOURS, u32::MAX);
            if nb.len() < 6 {
                return f32::NAN;
            }
            // normal equations of the five coefficients, in f64
            let mut m = [[0f64; 6]; 5];
            for &j in &nb {
                let q = pos[j as usize];
                let d = [0, 1, 2].map(|a| q[a] as f64 - p[a] as f64);
                let dot =
                    |w: [f32; 3]| d[0] * w[0] as f64 + d[1] * w[1] as f64 + d[2] * w[2] as f64;
                let (x, y, z) = (dot(u), dot(v), dot(*n));
                let row = [x * x, x * y, y * y, x, y];
                for r in 0..5 {
                    for c in 0..5 {
                        m[r][c] += row[r] * row[c];
                    }
                    m[r][5] += row[r] * z;
                }
            }
            match solve5(m) {
                Some(k) => (-(k[0] + k[2])) as f32,
                None => f32::NAN,
            }
        })
        .collect()
}

/// Gaussian elimination with partial pivoting of an augmented 5x6 system;
/// `None` when singular (a pivot under 1e-12 of the largest entry).
fn solve5(mut m: [[f64; 6]; 5]) -> Option<[f64; 5]> {
    let scale = m.iter().flatten().fold(0f64, |a, &b| a.max(b.abs()));
    if !(scale > 0.0) {
        return None;
    }
    for col in 0..5 {
        let piv = (col..5).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        if m[piv][col].abs() < 1e-12 * scale {
            return None;
        }
        m.swap(col, piv);
        for r in 0..5 {
            if r != col {
                let f = m[r][col] / m[col][col];
                for c in col..6 {
                    m[r][c] -= f * m[col][c];
                }
            }
        }
    }
    Some([0, 1, 2, 3, 4].map(|r| m[r][5] / m[r][r]))
}

/// The colormap's parameter of each curvature: 0.5 flat, the 95th
/// percentile of |H| at 0 and 1 (NaN: flat).
fn curvature_params(h: &[f32]) -> Vec<f64> {
    let mut mag: Vec<f32> = h
        .iter()
        .filter(|x| x.is_finite())
        .map(|x| x.abs())
        .collect();
    let top = if mag.is_empty() {
        0.0
    } else {
        let k = ((mag.len() - 1) as f64 * 0.95) as usize;
        *mag.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1 as f64
    };
    h.iter()
        .map(|&x| {
            if x.is_finite() && top > 0.0 {
                0.5 + 0.5 * (x as f64 / top).clamp(-1.0, 1.0)
            } else {
                0.5
            }
        })
        .collect()
}

/// The colormap of scalar colourings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Colormap {
    Viridis,
    Magma,
    Grey,
}

impl Colormap {
    /// The colour (sRGB, 8 bits) of `t` in 0..1 (clamped; NaN gives the low end).
    pub fn at(self, t: f64) -> [u8; 3] {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        let c = match self {
            Colormap::Viridis => colorous::VIRIDIS.eval_continuous(t),
            Colormap::Magma => colorous::MAGMA.eval_continuous(t),
            // linear in the stored sRGB byte, as a scan viewer's grey
            // window shows values (colorous' GREYS, a ColorBrewer scale,
            // put the middle at 150)
            Colormap::Grey => {
                let v = (t * 255.0).round() as u8;
                return [v; 3];
            }
        };
        [c.r, c.g, c.b]
    }
}

/// Colours `pts` (world coordinates) in place. `vol` is needed for
/// [`ColorBy::Value`]; `h` (world units) scales [`ColorBy::Quality`].
/// `vol`: the volume and its value range ([`VolumeSource::value_range`],
/// taken once by the caller) for [`ColorBy::Value`].
pub fn apply(
    pts: &mut PointSet,
    by: ColorBy,
    map: Colormap,
    vol: Option<(&dyn VolumeSource, (f32, f32))>,
    h: f64,
) {
    match by {
        ColorBy::Constant => {}
        ColorBy::Normal => {
            for (c, n) in pts.color.iter_mut().zip(&pts.nrm) {
                *c = normal_rgb(*n);
            }
        }
        ColorBy::Curvature => {
            let t = curvature_params(&mean_curvature(&pts.pos, &pts.nrm));
            for (c, t) in pts.color.iter_mut().zip(t) {
                *c = map.at(t);
            }
        }
        ColorBy::Quality => {
            for (c, q) in pts.color.iter_mut().zip(&pts.quality) {
                *c = map.at(*q as f64 / h);
            }
        }
        ColorBy::Value => {
            let Some((vol, (lo, hi))) = vol else { return };
            let span = (hi as f64 - lo as f64).max(f64::MIN_POSITIVE);
            for (c, p) in pts.color.iter_mut().zip(&pts.pos) {
                let v = sample(vol, *p);
                *c = map.at((v - lo as f64) / span);
            }
        }
    }
}

/// A unit normal as sRGB, `(n + 1) / 2` per axis ([`ColorBy::Normal`]).
pub fn normal_rgb(n: [f32; 3]) -> [u8; 3] {
    n.map(|x| (((x as f64 + 1.0) * 0.5).clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// The volume's value at world point `p`, trilinear over the finite
/// samples (clamped to the volume; NaN when all eight are missing).
pub fn sample(vol: &dyn VolumeSource, p: [f32; 3]) -> f64 {
    let (dims, origin, spacing) = (vol.dims(), vol.origin(), vol.spacing());
    let [nx, ny, nz] = dims;
    let idx = [0, 1, 2].map(|a| {
        let n = dims[a];
        ((p[a] as f64 - origin[a]) / spacing[a]).clamp(0.0, (n - 1) as f64)
    });
    let i0 = idx.map(|x| x.floor() as usize);
    let f = [0, 1, 2].map(|a| idx[a] - i0[a] as f64);
    let (mut sum, mut wsum) = (0.0, 0.0);
    for k in 0..8 {
        let c = [0, 1, 2].map(|a| (i0[a] + (k >> a & 1)).min([nx, ny, nz][a] - 1));
        let w: f64 = (0..3)
            .map(|a| if k >> a & 1 == 1 { f[a] } else { 1.0 - f[a] })
            .product();
        let v = vol.value(c[0], c[1], c[2]);
        if v.is_finite() && w > 0.0 {
            sum += w * v as f64;
            wsum += w;
        }
    }
    if wsum > 0.0 {
        sum / wsum
    } else {
        f64::NAN
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pss_core::Volume;

    #[test]
    fn colormaps_run_from_dark_to_light_and_values_sample_trilinearly() {
        for m in [Colormap::Viridis, Colormap::Magma, Colormap::Grey] {
            let lum =
                |c: [u8; 3]| 0.2126 * c[0] as f64 + 0.7152 * c[1] as f64 + 0.0722 * c[2] as f64;
            assert!(lum(m.at(0.0)) + 100.0 < lum(m.at(1.0)), "{m:?}");
            assert_eq!(m.at(-1.0), m.at(0.0));
            assert_eq!(m.at(f64::NAN), m.at(0.0));
        }
        // grey is linear in the byte: black, the middle at 128, white
        assert_eq!(
            [0.0, 0.5, 1.0].map(|t| Colormap::Grey.at(t)),
            [[0; 3], [128; 3], [255; 3]]
        );
        // a ramp along x: the value at x = 1.25 voxels is 1.25 * slope
        let vol = Volume {
            dims: [4, 3, 2],
            spacing: [2.0, 1.0, 1.0],
            origin: [10.0, 0.0, 0.0],
            data: (0..24).map(|i| (i % 4) as f32 * 3.0).collect(),
            dtype: pss_core::DType::F32,
        };
        let v = sample(&vol, [12.5, 0.7, 0.3]);
        assert!((v - 3.75).abs() < 1e-9, "{v}");
        let mut pts = PointSet {
            pos: vec![[10.0, 0.0, 0.0], [16.0, 2.0, 1.0]],
            nrm: vec![[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]],
            color: vec![[0; 3]; 2],
            quality: vec![0.0, 1.0],
            radius: vec![1.0; 2],
        };
        let range = vol.value_range().unwrap();
        apply(
            &mut pts,
            ColorBy::Value,
            Colormap::Grey,
            Some((&vol, range)),
            1.0,
        );
        assert_eq!(pts.color[0], Colormap::Grey.at(0.0));
        assert_eq!(pts.color[1], Colormap::Grey.at(1.0));
        apply(&mut pts, ColorBy::Normal, Colormap::Grey, None, 1.0);
        assert_eq!(pts.color, vec![[128, 128, 255], [0, 128, 128]]);
    }
}

/// Colours of [`ColorBy::Curvature`] for points `pos` with normals `nrm` (a
/// mesh's vertices too).
pub fn curvature_colors(pos: &[[f32; 3]], nrm: &[[f32; 3]], map: Colormap) -> Vec<[u8; 3]> {
    curvature_params(&mean_curvature(pos, nrm))
        .into_iter()
        .map(|t| map.at(t))
        .collect()
}

#[cfg(test)]
mod curvature_tests {
    use super::*;

    fn sphere(r: f32, n: usize) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
                let t = std::f32::consts::PI * (3.0 - 5f32.sqrt()) * i as f32;
                let q = (1.0 - z * z).sqrt();
                let d = [q * t.cos(), q * t.sin(), z];
                (d.map(|x| r * x), d)
            })
            .unzip()
    }

    /// A sphere of radius 2 with outward normals: H = 1/2 everywhere; its
    /// normals turned in: -1/2; a plane: 0.
    #[test]
    fn mean_curvature_of_a_sphere_and_a_plane() {
        let (pos, nrm) = sphere(2.0, 4000);
        let h = mean_curvature(&pos, &nrm);
        assert!(h.iter().all(|&x| (x - 0.5).abs() < 0.02), "{:?}", &h[..8]);
        let inward: Vec<[f32; 3]> = nrm.iter().map(|n| n.map(|x| -x)).collect();
        let h = mean_curvature(&pos, &inward);
        assert!(h.iter().all(|&x| (x + 0.5).abs() < 0.02));
        let plane: Vec<[f32; 3]> = (0..900)
            .map(|i| [(i % 30) as f32 * 0.1, (i / 30) as f32 * 0.1, 1.0])
            .collect();
        let up = vec![[0.0, 0.0, 1.0]; plane.len()];
        assert!(mean_curvature(&plane, &up).iter().all(|x| x.abs() < 1e-4));
        // a line: no fit
        let line: Vec<[f32; 3]> = (0..30).map(|i| [i as f32, 0.0, 0.0]).collect();
        assert!(mean_curvature(&line, &vec![[0.0, 0.0, 1.0]; 30])
            .iter()
            .all(|x| x.is_nan()));
        // the colours: a plane mid-map, the sphere's halves (one convex,
        // one concave) at the two ends
        let mut pos2 = pos.clone();
        pos2.extend(pos.iter().map(|p| [p[0] + 10.0, p[1], p[2]]));
        let mut nrm2 = nrm.clone();
        nrm2.extend(inward);
        let t = curvature_params(&mean_curvature(&pos2, &nrm2));
        assert!(t[..4000].iter().all(|&x| x > 0.99) && t[4000..].iter().all(|&x| x < 0.01));
    }
}
