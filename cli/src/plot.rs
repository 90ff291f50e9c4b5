//! Line and scatter charts as PNG pictures, for the benchmark report: axes
//! (linear or log), grid, tick labels, a legend, one colour per series. Text
//! is drawn with the public-domain 8x8 bitmap font of `font8x8`, so a chart
//! needs no system font.

use font8x8::legacy::BASIC_LEGACY;
use image::{Rgba, RgbaImage};
use pss_io::atomic::write_atomic;
use pss_io::WriteError;
use serde::Deserialize;
use std::path::Path;

/// One chart: what `pss bench plot` reads as JSON.
#[derive(Clone, Debug, Deserialize)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    #[serde(default)]
    pub log_x: bool,
    #[serde(default)]
    pub log_y: bool,
    pub series: Vec<Series>,
    #[serde(default = "default_width")]
    pub width: u32,
    #[serde(default = "default_height")]
    pub height: u32,
}

/// Points of one series, drawn with markers and (unless `line` is false)
/// joined in the given order.
#[derive(Clone, Debug, Deserialize)]
pub struct Series {
    pub name: String,
    pub points: Vec<[f64; 2]>,
    #[serde(default = "yes")]
    pub line: bool,
}

fn default_width() -> u32 {
    960
}
fn default_height() -> u32 {
    600
}
fn yes() -> bool {
    true
}

/// The series colours, in order (then repeated).
pub const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [23, 190, 207],
];

const INK: Rgba<u8> = Rgba([20, 20, 20, 255]);
const GRID: Rgba<u8> = Rgba([225, 225, 225, 255]);

/// One axis: data range, scale and pixel span.
struct Axis {
    lo: f64,
    hi: f64,
    log: bool,
    p0: f64,
    p1: f64,
}

impl Axis {
    fn t(&self, v: f64) -> f64 {
        if self.log {
            v.log10()
        } else {
            v
        }
    }
    /// Pixel of the data value `v`.
    fn px(&self, v: f64) -> f64 {
        let (a, b) = (self.t(self.lo), self.t(self.hi));
        self.p0 + (self.t(v) - a) / (b - a) * (self.p1 - self.p0)
    }
    /// Tick values inside the range.
    fn ticks(&self) -> Vec<f64> {
        if self.log {
            let (a, b) = (
                self.lo.log10().floor() as i32,
                self.hi.log10().ceil() as i32,
            );
            let steps: &[f64] = if self.hi.log10() - self.lo.log10() <= 2.5 {
                &[1.0, 2.0, 5.0]
            } else {
                &[1.0]
            };
            let mut out = Vec::new();
            for e in a..=b {
                for s in steps {
                    let v = s * 10f64.powi(e);
                    if v >= self.lo * 0.9999 && v <= self.hi * 1.0001 {
                        out.push(v);
                    }
                }
            }
            out
        } else {
            let step = nice_step((self.hi - self.lo) / 8.0);
            let first = (self.lo / step).ceil() as i64;
            let last = (self.hi / step).floor() as i64;
            (first..=last).map(|k| k as f64 * step).collect()
        }
    }
}

/// 1, 2 or 5 times a power of ten, at least `raw`.
fn nice_step(raw: f64) -> f64 {
    let e = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * e)
        .find(|&s| s >= raw)
        .unwrap_or(10.0 * e)
}

/// A tick label: short, plain for ordinary magnitudes, else `1e-4` style.
pub fn tick_label(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e4).contains(&a) {
        let e = a.log10().floor() as i32;
        let m = v / 10f64.powi(e);
        if (m.round() - m).abs() < 1e-9 {
            return format!("{}e{e}", m.round());
        }
        return format!("{m:.1}e{e}");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

fn range(vals: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return if log { (1.0, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        if hi / lo < 1.5 {
            (lo / 1.5, hi * 1.5)
        } else {
            (lo / 1.25, hi * 1.25)
        }
    } else if hi - lo <= 0.0 {
        (lo - 1.0, hi + 1.0)
    } else {
        let pad = 0.06 * (hi - lo);
        // charts of non-negative quantities start at zero when that is near
        let lo2 = if lo >= 0.0 && lo < 0.35 * hi {
            0.0
        } else {
            lo - pad
        };
        (lo2, hi + pad)
    }
}

fn put(img: &mut RgbaImage, x: i64, y: i64, c: Rgba<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

/// Text at (x, y) (top left), `scale` pixels per font pixel; `vertical`
/// runs it upwards (rotated a quarter turn), with (x, y) its bottom left.
fn text(img: &mut RgbaImage, s: &str, x: i64, y: i64, scale: i64, c: Rgba<u8>, vertical: bool) {
    for (k, ch) in s.chars().enumerate() {
        let glyph = BASIC_LEGACY
            .get(ch as usize)
            .copied()
            .unwrap_or(BASIC_LEGACY['?' as usize]);
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let (gx, gy) = ((8 * k as i64 + col) * scale + dx, row as i64 * scale + dy);
                        if vertical {
                            put(img, x + gy, y - gx, c);
                        } else {
                            put(img, x + gx, y + gy, c);
                        }
                    }
                }
            }
        }
    }
}

fn text_width(s: &str, scale: i64) -> i64 {
    8 * s.chars().count() as i64 * scale
}

/// A line of width about 2 pixels (Bresenham, thickened).
fn line(img: &mut RgbaImage, a: (f64, f64), b: (f64, f64), c: Rgba<u8>) {
    let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as i64).max(1);
    for i in 0..=steps {
        let t = i as f64 / steps as f64;
        let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            put(img, x.round() as i64 + dx - 1, y.round() as i64 + dy - 1, c);
        }
    }
}

fn marker(img: &mut RgbaImage, x: f64, y: f64, c: Rgba<u8>) {
    let (cx, cy) = (x.round() as i64, y.round() as i64);
    for dy in -4..=4 {
        for dx in -4i64..=4 {
            if dx * dx + dy * dy <= 16 {
                put(img, cx + dx, cy + dy, c);
            }
        }
    }
}

/// Draws the chart.
pub fn render(chart: &Chart) -> RgbaImage {
    let (w, h) = (chart.width.max(320), chart.height.max(240));
    let mut img = RgbaImage::from_pixel(w, h, Rgba([255, 255, 255, 255]));
    // the legend takes a strip on the right, so it never hides a point
    let lw = chart
        .series
        .iter()
        .map(|s| text_width(&s.name, 1))
        .max()
        .unwrap_or(0)
        + 40;
    let (left, right, top, bottom) = (96.0, 36.0 + lw as f64, 48.0, 64.0);
    let pts = || chart.series.iter().flat_map(|s| s.points.iter());
    let (xl, xh) = range(pts().map(|p| p[0]), chart.log_x);
    let (yl, yh) = range(pts().map(|p| p[1]), chart.log_y);
    let xa = Axis {
        lo: xl,
        hi: xh,
        log: chart.log_x,
        p0: left,
        p1: w as f64 - right,
    };
    let ya = Axis {
        lo: yl,
        hi: yh,
        log: chart.log_y,
        p0: h as f64 - bottom,
        p1: top,
    };
    // grid and tick labels
    for v in xa.ticks() {
        let x = xa.px(v).round() as i64;
        for y in top as i64..=(h as f64 - bottom) as i64 {
            put(&mut img, x, y, GRID);
        }
        let s = tick_label(v);
        text(
            &mut img,
            &s,
            x - text_width(&s, 1) / 2,
            (h as f64 - bottom) as i64 + 8,
            1,
            INK,
            false,
        );
    }
    for v in ya.ticks() {
        let y = ya.px(v).round() as i64;
        for x in left as i64..=(w as f64 - right) as i64 {
            put(&mut img, x, y, GRID);
        }
        let s = tick_label(v);
        text(
            &mut img,
            &s,
            left as i64 - 8 - text_width(&s, 1),
            y - 4,
            1,
            INK,
            false,
        );
    }
    // axes
    for x in left as i64..=(w as f64 - right) as i64 {
        put(&mut img, x, (h as f64 - bottom) as i64, INK);
    }
    for y in top as i64..=(h as f64 - bottom) as i64 {
        put(&mut img, left as i64, y, INK);
    }
    // title and axis labels
    text(
        &mut img,
        &chart.title,
        (w as i64 - text_width(&chart.title, 2)) / 2,
        12,
        2,
        INK,
        false,
    );
    let xl = if chart.log_x {
        format!("{} (log)", chart.x_label)
    } else {
        chart.x_label.clone()
    };
    let yl = if chart.log_y {
        format!("{} (log)", chart.y_label)
    } else {
        chart.y_label.clone()
    };
    text(
        &mut img,
        &xl,
        (left as i64 + w as i64 - right as i64 - text_width(&xl, 1)) / 2,
        h as i64 - 24,
        1,
        INK,
        false,
    );
    text(
        &mut img,
        &yl,
        12,
        (top as i64 + h as i64 - bottom as i64 + text_width(&yl, 1)) / 2,
        1,
        INK,
        true,
    );
    // series
    let inside = |p: &[f64; 2]| {
        p[0].is_finite()
            && p[1].is_finite()
            && (!chart.log_x || p[0] > 0.0)
            && (!chart.log_y || p[1] > 0.0)
    };
    for (k, s) in chart.series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let c = Rgba([c[0], c[1], c[2], 255]);
        let px: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(|p| inside(p))
            .map(|p| (xa.px(p[0]), ya.px(p[1])))
            .collect();
        if s.line {
            for pair in px.windows(2) {
                line(&mut img, pair[0], pair[1], c);
            }
        }
        for &(x, y) in &px {
            marker(&mut img, x, y, c);
        }
    }
    // legend, right of the plot
    let (lx, ly) = (w as i64 - lw - 12, top as i64);
    let lh = 16 * chart.series.len() as i64 + 8;
    for y in ly..ly + lh {
        for x in lx..lx + lw {
            let edge = y == ly || y == ly + lh - 1 || x == lx || x == lx + lw - 1;
            put(
                &mut img,
                x,
                y,
                if edge {
                    GRID
                } else {
                    Rgba([255, 255, 255, 255])
                },
            );
        }
    }
    for (k, s) in chart.series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let c = Rgba([c[0], c[1], c[2], 255]);
        let y = ly + 12 + 16 * k as i64;
        if s.line {
            line(
                &mut img,
                (lx as f64 + 8.0, y as f64),
                (lx as f64 + 28.0, y as f64),
                c,
            );
        }
        marker(&mut img, lx as f64 + 18.0, y as f64, c);
        text(&mut img, &s.name, lx + 34, y - 4, 1, INK, false);
    }
    img
}

/// Renders `chart` and writes it as a PNG (through a temporary file).
pub fn write_png(path: &Path, chart: &Chart) -> Result<(), WriteError> {
    let img = render(chart);
    write_atomic(path, |w| {
        image::DynamicImage::ImageRgba8(img)
            .write_with_encoder(image::codecs::png::PngEncoder::new(w))
            .map_err(std::io::Error::other)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chart(log: bool) -> Chart {
        Chart {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            log_x: log,
            log_y: log,
            series: vec![
                Series {
                    name: "a".into(),
                    points: vec![[1.0, 1.0], [10.0, 100.0], [100.0, 10.0]],
                    line: true,
                },
                Series {
                    name: "b".into(),
                    points: vec![[5.0, 50.0], [f64::NAN, 3.0], [-1.0, 2.0]],
                    line: false,
                },
            ],
            width: 640,
            height: 400,
        }
    }

    fn colour(img: &RgbaImage, k: usize, x: f64, y: f64) -> bool {
        let c = PALETTE[k];
        let (cx, cy) = (x.round() as i64, y.round() as i64);
        (-2..=2).any(|dy| {
            (-2..=2).any(|dx| {
                let p = img.get_pixel((cx + dx) as u32, (cy + dy) as u32);
                p.0[..3] == c
            })
        })
    }

    #[test]
    fn markers_land_where_the_axes_put_them() {
        let c = chart(true);
        let img = render(&c);
        assert_eq!(img.dimensions(), (640, 400));
        // the same axes as render: log ranges padded by 1.25
        // the plot's right edge: the legend strip is the longest name ("a") + 40, plus 36
        let right = 640.0 - (36.0 + 8.0 + 40.0);
        let xa = Axis {
            lo: 1.0 / 1.25,
            hi: 125.0,
            log: true,
            p0: 96.0,
            p1: right,
        };
        let ya = Axis {
            lo: 1.0 / 1.25,
            hi: 125.0,
            log: true,
            p0: 400.0 - 64.0,
            p1: 48.0,
        };
        for p in &c.series[0].points {
            assert!(
                colour(&img, 0, xa.px(p[0]), ya.px(p[1])),
                "series a at {p:?}"
            );
        }
        assert!(colour(&img, 1, xa.px(5.0), ya.px(50.0)));
        // halfway along the first segment (a straight line in log-log)
        let mid = (
            (xa.px(1.0) + xa.px(10.0)) / 2.0,
            (ya.px(1.0) + ya.px(100.0)) / 2.0,
        );
        assert!(colour(&img, 0, mid.0, mid.1), "line of series a");
        // series b has no line: nothing of its colour between its markers and the far corner
        assert!(!colour(&img, 1, xa.px(50.0), ya.px(5.0)));
        assert_eq!(xa.ticks(), vec![1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0]);
    }

    #[test]
    fn ticks_and_labels() {
        let a = Axis {
            lo: 0.0,
            hi: 0.15,
            log: false,
            p0: 0.0,
            p1: 1.0,
        };
        let t = a.ticks();
        assert_eq!(t.len(), 8, "{t:?}");
        assert!((t[1] - 0.02).abs() < 1e-12);
        assert_eq!(tick_label(0.03), "0.03");
        assert_eq!(tick_label(1e-5), "1e-5");
        assert_eq!(tick_label(2.5e6), "2.5e6");
        assert_eq!(tick_label(1000.0), "1000");
        assert_eq!(tick_label(1e4), "1e4");
    }
}
