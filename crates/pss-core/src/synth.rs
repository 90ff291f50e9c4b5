//! Analytic volumes with known surfaces, for tests, benchmarks and the demo.
//!
//! Shapes are defined in world units over the box `[0, (n-1) s]` per axis,
//! sized relative to its smallest extent, so the same shape sampled with
//! another spacing is the same surface. Sphere and torus store
//! `255 * (1 - tanh(d / w)) / 2` for signed distance `d` (inside bright), so
//! their iso-surface 127.5 is exactly `d = 0`.

use crate::{DType, Volume};
use rayon::prelude::*;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    Sphere,
    Torus,
    /// Sum of Gaussians at the 60 vertices of a truncated icosahedron.
    Bucky,
    /// Marschner & Lobb (1994) test signal, iso-value 0.5 (stored x255 as u8).
    MarschnerLobb,
    /// The gyroid `sin x cos y + sin y cos z + sin z cos x = 0`, its period a
    /// fifth of the smallest extent (12.6 voxels at 64^3): radii of
    /// curvature of a fifth of the period everywhere, folds like a brain's
    /// at 2 mm. Stored as sphere and torus are, with the distance to first
    /// order, `F / |grad F|`.
    Gyroid,
}

impl Shape {
    pub fn parse(s: &str) -> Option<Shape> {
        Some(match s {
            "sphere" => Shape::Sphere,
            "torus" => Shape::Torus,
            "bucky" => Shape::Bucky,
            "marschner-lobb" | "ml" => Shape::MarschnerLobb,
            "gyroid" => Shape::Gyroid,
            _ => return None,
        })
    }

    /// The iso-value of the analytic surface in stored units.
    pub fn iso(self) -> f32 {
        match self {
            Shape::Sphere | Shape::Torus | Shape::MarschnerLobb | Shape::Gyroid => 127.5,
            Shape::Bucky => 127.5,
        }
    }
}

/// What to sample.
#[derive(Clone, Copy, Debug)]
pub struct Spec {
    pub shape: Shape,
    pub dims: [usize; 3],
    pub spacing: [f64; 3],
    /// Gaussian noise, standard deviation as a fraction of the value range (255).
    pub noise: f64,
    pub seed: u64,
    pub dtype: DType,
    /// Sphere and torus: the edge width `w` of the tanh profile, in voxels
    /// (of the smallest spacing); 2 by default. Wider is a smoother field,
    /// like a blurred or upsampled scan.
    pub blur: f64,
    /// The edge's profile across the surface (tanh by default).
    pub profile: Profile,
}

/// The profile of a sphere's or torus's edge across its surface, tanh and
/// erf with slope `1 / w` at the surface (`w` the edge width).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Profile {
    /// `(1 - tanh(d / w)) / 2`.
    #[default]
    Tanh,
    /// `(1 - erf(d sqrt(pi) / (2 w))) / 2`: a sharp step blurred by a
    /// Gaussian (a scanner's point spread), whose tails fall faster than
    /// tanh's.
    Erf,
    /// A label mask: 255 inside, 0 outside (the width unused), as a
    /// segmentation writes it.
    Mask,
}

/// `erf(x)` to 1.2e-7 (the complementary function's Chebyshev fit of
/// Numerical Recipes, section 6.2).
pub fn erf(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let erfc = t * poly.exp();
    if x >= 0.0 {
        1.0 - erfc
    } else {
        erfc - 1.0
    }
}

impl Spec {
    pub fn cube(shape: Shape, n: usize) -> Spec {
        Spec {
            shape,
            dims: [n; 3],
            spacing: [1.0; 3],
            noise: 0.0,
            seed: 1,
            dtype: DType::U8,
            blur: 2.0,
            profile: Profile::Tanh,
        }
    }

    fn extent(&self) -> [f64; 3] {
        [0, 1, 2].map(|a| (self.dims[a] - 1) as f64 * self.spacing[a])
    }

    fn scale(&self) -> f64 {
        let e = self.extent();
        e[0].min(e[1]).min(e[2])
    }

    /// Edge width `w` of the tanh profile (world units): `blur` of the smallest spacings.
    fn width(&self) -> f64 {
        self.blur * self.spacing.iter().cloned().fold(f64::INFINITY, f64::min)
    }

    /// Signed distance (world units, negative inside) to the exact surface,
    /// for a point relative to the volume origin; `None` for shapes without
    /// one. The gyroid's is `F / |grad F|`: exact on the surface, within
    /// about 1% of the distance below a twentieth of the period.
    pub fn signed_distance(&self, p: [f64; 3]) -> Option<f64> {
        let e = self.extent();
        let c = [e[0] / 2.0, e[1] / 2.0, e[2] / 2.0];
        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        let s = self.scale();
        match self.shape {
            Shape::Sphere => Some((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() - 0.3 * s),
            Shape::Torus => {
                let (big, small) = (0.28 * s, 0.12 * s);
                let q = (d[0] * d[0] + d[1] * d[1]).sqrt() - big;
                Some((q * q + d[2] * d[2]).sqrt() - small)
            }
            Shape::Gyroid => {
                // phase-shifted off the grid's symmetry; inside where F < 0
                let k = 2.0 * std::f64::consts::PI / (0.2 * s);
                let [x, y, z] = [0, 1, 2].map(|a| k * (d[a] + 0.037 * s));
                let (sx, cx, sy, cy, sz, cz) =
                    (x.sin(), x.cos(), y.sin(), y.cos(), z.sin(), z.cos());
                let f = sx * cy + sy * cz + sz * cx;
                let g = [
                    k * (cx * cy - sz * sx),
                    k * (-sx * sy + cy * cz),
                    k * (-sy * sz + cz * cx),
                ];
                let gl = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
                Some(if gl > 0.0 { f / gl } else { f64::INFINITY })
            }
            _ => None,
        }
    }

    /// The outward unit normal of the exact surface nearest to `p`.
    pub fn true_normal(&self, p: [f64; 3]) -> Option<[f64; 3]> {
        let h = 1e-4 * self.scale();
        let f = |q: [f64; 3]| self.signed_distance(q);
        let mut g = [0.0; 3];
        for a in 0..3 {
            let (mut lo, mut hi) = (p, p);
            lo[a] -= h;
            hi[a] += h;
            g[a] = f(hi)? - f(lo)?;
        }
        let l = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        Some(g.map(|x| x / l))
    }

    fn value(&self, p: [f64; 3]) -> f64 {
        match self.shape {
            Shape::Sphere | Shape::Torus | Shape::Gyroid => {
                let d = self.signed_distance(p).unwrap() / self.width();
                match self.profile {
                    Profile::Tanh => 127.5 * (1.0 - d.tanh()),
                    Profile::Erf => 127.5 * (1.0 - erf(d * std::f64::consts::PI.sqrt() / 2.0)),
                    Profile::Mask if d < 0.0 => 255.0,
                    Profile::Mask => 0.0,
                }
            }
            Shape::Bucky => {
                let e = self.extent();
                let s = self.scale();
                let sigma = 0.07 * s;
                let mut sum = 0.0;
                for v in bucky_vertices() {
                    let c = [0, 1, 2].map(|a| e[a] / 2.0 + v[a] * 0.4 * s);
                    let d2: f64 = (0..3).map(|a| (p[a] - c[a]).powi(2)).sum();
                    sum += (-d2 / (sigma * sigma)).exp();
                }
                255.0 * sum.min(1.0)
            }
            Shape::MarschnerLobb => {
                let e = self.extent();
                let x = [0, 1, 2].map(|a| 2.0 * p[a] / e[a] - 1.0);
                let (alpha, fm) = (0.25, 6.0);
                let pi = std::f64::consts::PI;
                let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
                let rho_r = (2.0 * pi * fm * (pi * r / 2.0).cos()).cos();
                let v =
                    (1.0 - (pi * x[2] / 2.0).sin() + alpha * (1.0 + rho_r)) / (2.0 * (1.0 + alpha));
                255.0 * v
            }
        }
    }

    /// Samples the volume (origin at 0).
    pub fn sample(&self) -> Volume {
        let [nx, ny, nz] = self.dims;
        let sp = self.spacing;
        let range = 255.0;
        let data: Vec<f32> = (0..nx * ny * nz)
            .into_par_iter()
            .map(|idx| {
                let (i, j, k) = (idx % nx, (idx / nx) % ny, idx / (nx * ny));
                let p = [i as f64 * sp[0], j as f64 * sp[1], k as f64 * sp[2]];
                let mut v = self.value(p);
                if self.noise > 0.0 {
                    v += self.noise * range * gaussian(self.seed, idx as u64);
                }
                quantize(v, self.dtype)
            })
            .collect();
        Volume {
            dims: self.dims,
            spacing: sp,
            origin: [0.0; 3],
            data,
            dtype: self.dtype,
        }
    }
}

fn quantize(v: f64, dtype: DType) -> f32 {
    match dtype {
        DType::F32 | DType::F64 => v as f32,
        _ => {
            let mut b = Vec::with_capacity(8);
            dtype.encode(v as f32, false, &mut b);
            let mut out = Vec::with_capacity(1);
            dtype.decode(&b, false, &mut out);
            out[0]
        }
    }
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Standard normal sample, a pure function of (seed, index): Box-Muller.
pub fn gaussian(seed: u64, index: u64) -> f64 {
    let a = splitmix(seed ^ splitmix(index.wrapping_mul(2)));
    let b = splitmix(seed ^ splitmix(index.wrapping_mul(2) + 1));
    let u1 = ((a >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = (b >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// The 60 vertices of a truncated icosahedron, scaled to unit circumradius.
pub fn bucky_vertices() -> Vec<[f64; 3]> {
    let phi = (1.0 + 5f64.sqrt()) / 2.0;
    let base = [
        [0.0, 1.0, 3.0 * phi],
        [1.0, 2.0 + phi, 2.0 * phi],
        [phi, 2.0, phi * phi * phi],
    ];
    let mut out: Vec<[f64; 3]> = Vec::new();
    for b in base {
        // the three even (cyclic) permutations, all sign combinations
        for rot in 0..3 {
            let p = [b[rot % 3], b[(rot + 1) % 3], b[(rot + 2) % 3]];
            for s in 0..8 {
                let q = [0, 1, 2].map(|a| if s >> a & 1 == 1 { -p[a] } else { p[a] });
                if !out
                    .iter()
                    .any(|o| (0..3).all(|a| (o[a] - q[a]).abs() < 1e-9))
                {
                    out.push(q);
                }
            }
        }
    }
    let r = (1.0 + 9.0 * phi * phi).sqrt();
    out.into_iter().map(|p| p.map(|x| x / r)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bucky_has_60_vertices_on_a_sphere() {
        let v = bucky_vertices();
        assert_eq!(v.len(), 60);
        for p in v {
            let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            assert!((r - 1.0).abs() < 1e-9, "radius {r}");
        }
    }

    #[test]
    fn sphere_iso_surface_is_the_exact_surface() {
        let s = Spec {
            dtype: DType::F32,
            ..Spec::cube(Shape::Sphere, 32)
        };
        let e = s.extent();
        let p = [e[0] / 2.0 + 0.3 * s.scale(), e[1] / 2.0, e[2] / 2.0];
        assert!((s.value(p) - 127.5).abs() < 1e-9);
    }

    #[test]
    fn gaussian_noise_has_unit_variance() {
        let n = 20000;
        let (mut m, mut v) = (0.0, 0.0);
        for i in 0..n {
            let g = gaussian(7, i);
            m += g;
            v += g * g;
        }
        m /= n as f64;
        v = v / n as f64 - m * m;
        assert!(m.abs() < 0.03 && (v - 1.0).abs() < 0.05, "mean {m} var {v}");
    }
}
