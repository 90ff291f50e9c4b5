//! A quick look at oriented points: an orthographic front view (from +Y,
//! looking along -Y of the Z-up world, Z up, +X to the left: the anterior
//! view of a RAS volume such as NIfTI's, the patient's right on the
//! viewer's left as radiologists read it) of every point as a depth-tested
//! disc of its radius, shaded by its normal. Not the ray tracer: a picture
//! to check an extraction at a glance.

use crate::atomic::write_atomic;
use crate::WriteError;
use pss_core::PointSet;
use std::path::Path;

/// A preview being drawn batch by batch: the frame is fixed up front from
/// known bounds (a volume's box, a cloud's extent), so points can stream in.
pub struct Canvas {
    size: u32,
    scale: f32,
    cx: f32,
    cz: f32,
    depth: Vec<f32>,
    img: image::RgbaImage,
}

impl Canvas {
    /// A canvas framing the x-z extent of `lo..hi`.
    pub fn new(size: u32, lo: [f32; 3], hi: [f32; 3]) -> Canvas {
        let extent = (hi[0] - lo[0]).max(hi[2] - lo[2]).max(1e-30);
        Canvas {
            size,
            scale: 0.92 * size as f32 / extent,
            cx: 0.5 * (lo[0] + hi[0]),
            cz: 0.5 * (lo[2] + hi[2]),
            depth: vec![f32::INFINITY; (size * size) as usize],
            img: image::RgbaImage::new(size, size),
        }
    }

    /// Draws every point as a depth-tested disc of its radius.
    pub fn draw(&mut self, pts: &PointSet) {
        let size = self.size;
        let light = {
            let l = [0.4f32, 0.8, 0.45];
            let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
            l.map(|x| x / n)
        };
        for i in 0..pts.len() {
            let p = pts.pos[i];
            let n = pts.nrm[i];
            let u = 0.5 * size as f32 - (p[0] - self.cx) * self.scale;
            let v = 0.5 * size as f32 - (p[2] - self.cz) * self.scale;
            let r = (pts.radius[i] * self.scale).max(0.7);
            // two-sided Lambert plus ambient
            let lambert = (n[0] * light[0] + n[1] * light[1] + n[2] * light[2]).abs();
            let shade = (0.18 + 0.82 * lambert).min(1.0);
            let c = [
                (235.0 * shade) as u8,
                (222.0 * shade) as u8,
                (200.0 * shade) as u8,
                255,
            ];
            let (x0, x1) = (
                (u - r).floor().max(0.0) as i64,
                (u + r).ceil().min(size as f32 - 1.0) as i64,
            );
            let (y0, y1) = (
                (v - r).floor().max(0.0) as i64,
                (v + r).ceil().min(size as f32 - 1.0) as i64,
            );
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let (dx, dy) = (x as f32 + 0.5 - u, y as f32 + 0.5 - v);
                    if dx * dx + dy * dy > r * r {
                        continue;
                    }
                    let k = (y as u32 * size + x as u32) as usize;
                    if -p[1] < self.depth[k] {
                        self.depth[k] = -p[1];
                        self.img.put_pixel(x as u32, y as u32, image::Rgba(c));
                    }
                }
            }
        }
    }

    /// Writes the PNG atomically.
    pub fn save(&self, path: &Path) -> Result<(), WriteError> {
        write_atomic(path, |w| {
            self.img
                .write_with_encoder(image::codecs::png::PngEncoder::new(w))
                .map_err(|e| std::io::Error::other(e.to_string()))
        })
    }
}

/// Renders `pts` into a `size` x `size` RGBA image (transparent background).
pub fn render(pts: &PointSet, size: u32) -> image::RgbaImage {
    let Some((lo, hi)) = pts.bounds() else {
        return image::RgbaImage::new(size, size);
    };
    let mut c = Canvas::new(size, lo, hi);
    c.draw(pts);
    c.img
}

/// Writes the preview PNG atomically.
pub fn write_png(path: &Path, pts: &PointSet, size: u32) -> Result<(), WriteError> {
    let img = render(pts, size);
    write_atomic(path, |w| {
        img.write_with_encoder(image::codecs::png::PngEncoder::new(w))
            .map_err(|e| std::io::Error::other(e.to_string()))
    })
}

/// Writes packed RGBA pixels (`r | g << 8 | b << 16 | a << 24`, top row
/// first) as a PNG, atomically.
pub fn write_rgba_png(
    path: &Path,
    width: u32,
    height: u32,
    rgba: &[u32],
) -> Result<(), WriteError> {
    let bytes: Vec<u8> = rgba.iter().flat_map(|p| p.to_le_bytes()).collect();
    let img = image::RgbaImage::from_raw(width, height, bytes).ok_or_else(|| {
        WriteError::new(
            path,
            crate::WriteErrorKind::Unfit("the pixels do not fill the image".into()),
        )
    })?;
    write_atomic(path, |w| {
        img.write_with_encoder(image::codecs::png::PngEncoder::new(w))
            .map_err(|e| std::io::Error::other(e.to_string()))
    })
}
