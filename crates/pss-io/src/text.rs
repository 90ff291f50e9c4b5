//! Plain-text point outputs: XYZ (`x y z nx ny nz`), OBJ (`v` and `vn`
//! lines) and OFF (`NOFF`: positions and normals), for Open3D, CloudCompare
//! and scripts. Points with colours of their own ([`TextSink::colors`])
//! carry them where the format has a place: OBJ as `v x y z r g b` (0..1,
//! sRGB, as MeshLab and Blender read it), OFF as `CNOFF` (`x y z nx ny nz
//! r g b a`, 0..255); XYZ has none (its readers take six columns as
//! normals). Written atomically, whole ([`write()`]) or batch by batch
//! through a spool file ([`TextSink`]); floats print in their shortest
//! round-trip form.

use crate::atomic::write_atomic;
use crate::spool::{PointSink, Spool};
use crate::WriteError;
use pss_core::PointSet;
use std::io::Write;
use std::path::Path;

/// The text format a name asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Text {
    Xyz,
    Obj,
    Off,
}

fn kind_of(path: &Path) -> Option<Text> {
    let name = path.to_string_lossy().to_lowercase();
    // .xyzn: Open3D's name for the same rows (its .xyz reads positions only)
    [
        (".xyz", Text::Xyz),
        (".xyzn", Text::Xyz),
        (".obj", Text::Obj),
        (".off", Text::Off),
    ]
    .into_iter()
    .find(|(e, _)| name.ends_with(e))
    .map(|(_, k)| k)
}

/// Whether `path` names a text point format (`.xyz`, `.xyzn`, `.obj`, `.off`).
pub fn is_text(path: &Path) -> bool {
    kind_of(path).is_some()
}

fn header(w: &mut dyn Write, kind: Text, n: usize, colors: bool) -> std::io::Result<()> {
    match kind {
        Text::Obj => writeln!(w, "# written by pss {}", env!("CARGO_PKG_VERSION")),
        Text::Off => writeln!(w, "{}NOFF\n{n} 0 0", if colors { "C" } else { "" }),
        Text::Xyz => Ok(()),
    }
}

/// An 8-bit channel as OBJ's 0..1, rounded up at the sixth decimal, so
/// that readers which truncate `x 255` (MeshLab) and readers which round
/// it both get the channel back.
pub fn obj_unit(c: u8) -> impl std::fmt::Display {
    struct Unit(u8);
    impl std::fmt::Display for Unit {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "{:.6}", (self.0 as f64 / 255.0 * 1e6).ceil() / 1e6)
        }
    }
    Unit(c)
}

fn body(
    w: &mut dyn Write,
    kind: Text,
    pts: &PointSet,
    origin: [f64; 3],
    colors: bool,
) -> std::io::Result<()> {
    for i in 0..pts.len() {
        let (p, n) = (pts.pos[i], pts.nrm[i]);
        if kind == Text::Obj {
            w.write_all(b"v ")?;
        }
        // world coordinates in f64 (the f32 offsets from the origin added
        // back) when there is an origin, else the f32 positions as stored
        if origin != [0.0; 3] {
            let q = [0, 1, 2].map(|a| origin[a] + p[a] as f64);
            write!(w, "{:?} {:?} {:?}", q[0], q[1], q[2])?;
        } else {
            write!(w, "{:?} {:?} {:?}", p[0], p[1], p[2])?;
        }
        let c = pts.color.get(i).copied().unwrap_or(pss_core::DEFAULT_COLOR);
        match kind {
            Text::Xyz | Text::Off => {
                write!(w, " {:?} {:?} {:?}", n[0], n[1], n[2])?;
                if kind == Text::Off && colors {
                    write!(w, " {} {} {} 255", c[0], c[1], c[2])?;
                }
                writeln!(w)?;
            }
            Text::Obj => {
                if colors {
                    write!(
                        w,
                        " {} {} {}",
                        obj_unit(c[0]),
                        obj_unit(c[1]),
                        obj_unit(c[2])
                    )?;
                }
                writeln!(w, "\nvn {:?} {:?} {:?}", n[0], n[1], n[2])?;
            }
        }
    }
    Ok(())
}

/// A text output written batch by batch: the lines go to a spool file
/// beside the target, and `finish` writes the header (OFF needs the count)
/// and the lines, then renames.
pub struct TextSink {
    kind: Text,
    origin: [f64; 3],
    y_up: bool,
    colors: bool,
    spool: Spool,
    count: usize,
    buf: Vec<u8>,
}

impl TextSink {
    /// `None` when `path` names no text format.
    pub fn create(path: &Path) -> Option<Result<TextSink, WriteError>> {
        let kind = kind_of(path)?;
        Some(Spool::new(path, &["lines"]).map(|spool| TextSink {
            kind,
            origin: [0.0; 3],
            y_up: false,
            colors: false,
            spool,
            count: 0,
            buf: Vec::new(),
        }))
    }

    /// Points given relative to `origin` are written at `origin + p` (f64).
    pub fn at(mut self, origin: [f64; 3]) -> TextSink {
        self.origin = origin;
        self
    }

    /// Y up ([`crate::sink::OutputFormat::y_up`]).
    pub fn y_up(mut self, on: bool) -> TextSink {
        self.y_up = on;
        self
    }

    /// Writes each point's colour where the format has a place (OBJ, OFF;
    /// [`crate::sink::OutputFormat::colors`]).
    pub fn colors(mut self, on: bool) -> TextSink {
        self.colors = on;
        self
    }

    /// Whether the format `path` names has a place for colours (`.obj`,
    /// `.off`; not `.xyz`); `None` for names of no text format.
    pub fn holds_colors(path: &Path) -> Option<bool> {
        kind_of(path).map(|k| k != Text::Xyz)
    }
}

/// Z up to Y up: `(x, y, z)` -> `(x, z, -y)`, a rotation about x.
pub fn z_to_y_up<T: Copy + std::ops::Neg<Output = T>>(v: [T; 3]) -> [T; 3] {
    [v[0], v[2], -v[1]]
}

impl PointSink for TextSink {
    fn push(&mut self, pts: &PointSet) -> Result<(), WriteError> {
        self.buf.clear();
        if self.y_up {
            // (the text formats write positions, normals and colours only)
            let turned = PointSet {
                pos: pts.pos.iter().map(|&p| z_to_y_up(p)).collect(),
                nrm: pts.nrm.iter().map(|&n| z_to_y_up(n)).collect(),
                color: pts.color.clone(),
                ..Default::default()
            };
            body(
                &mut self.buf,
                self.kind,
                &turned,
                z_to_y_up(self.origin),
                self.colors,
            )
            .expect("writing to memory");
        } else {
            body(&mut self.buf, self.kind, pts, self.origin, self.colors)
                .expect("writing to memory");
        }
        self.count += pts.len();
        self.spool.append(0, &self.buf)
    }

    fn finish(self: Box<Self>) -> Result<(), WriteError> {
        let (kind, count, colors) = (self.kind, self.count, self.colors);
        self.spool.finish(|w, parts| {
            header(w, kind, count, colors)?;
            parts.copy(0, w)
        })
    }
}

/// Writes `.xyz`, `.obj` or `.off` by the name; `None` for other names.
pub fn write(path: &Path, pts: &PointSet) -> Option<Result<(), WriteError>> {
    let kind = kind_of(path)?;
    Some(write_atomic(path, |w| {
        header(w, kind, pts.len(), false)?;
        body(w, kind, pts, [0.0; 3], false)
    }))
}
