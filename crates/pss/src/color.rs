//! Colouring points (`--color`, `--colormap`): a constant, the volume's
//! value at the point (trilinear), the projection's quality (distance
//! moved), or the normal; scalars through a perceptual colormap (the
//! `colorous` crate: viridis, magma, or grey).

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
            Colormap::Grey => colorous::GREYS.eval_continuous(1.0 - t),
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
                *c = n.map(|x| (((x as f64 + 1.0) * 0.5).clamp(0.0, 1.0) * 255.0).round() as u8);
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
