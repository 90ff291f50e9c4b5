//! PLY outputs, streamed through spool files:
//! - **surfel** (default): vertex `x y z nx ny nz radius` (float), `red green
//!   blue` (uchar), `quality` (float): the vcglib / MeshLab and CloudCompare
//!   conventions; binary little-endian, or ascii.
//! - **cloudcompare**: vertex `x y z nx ny nz` (float), `red green blue`
//!   (uchar), `scalar_radius scalar_quality` (float): CloudCompare's
//!   command line (`-SILENT`) loads as scalar fields only the properties
//!   whose names contain `SCAL` or `INTENSITY`, so the surfel layout's
//!   `radius` and `quality` are dropped there; these names keep them (as
//!   the scalar fields `radius` and `quality`), and CloudCompare writes
//!   them back under the same names.
//! - **3dgs**: the 3D Gaussian Splatting layout that splat viewers read:
//!   `x y z nx ny nz f_dc_0 f_dc_1 f_dc_2 f_rest_0 .. f_rest_44 opacity
//!   scale_0 scale_1 scale_2 rot_0 rot_1 rot_2 rot_3`, float32: the reference
//!   loader asserts `3 (d + 1)^2 - 3` rest coefficients for its degree `d` (3
//!   by default, 45 of them) and several viewers hard-code 45, so degree 3 is
//!   the default (`--sh-degree 0..3`); the rest coefficients are 0. Each splat is a disc of the point's
//!   radius (scale = radius in the tangent plane, 2% of it along the normal),
//!   stored as natural logs; opacity 0.99 stored as its logit; the rotation
//!   takes +z to the normal, as a unit quaternion with w first; colour as the
//!   degree-0 spherical harmonic `f_dc = (c - 0.5) / 0.28209479`.

use crate::atomic::write_atomic;
use crate::spool::{PointSink, Spool};
use crate::WriteError;
use pss_core::PointSet;
use std::io::Write;
use std::path::Path;

/// Which PLY layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyKind {
    Surfel,
    Gaussian,
    /// The surfel fields under names CloudCompare keeps: `scalar_radius`,
    /// `scalar_quality`.
    CloudCompare,
}

/// The spherical-harmonic degree 3DGS PLYs are written with by default.
pub const DEFAULT_SH_DEGREE: u8 = 3;

/// `f_rest_*` coefficients of a 3DGS PLY of SH degree `d`.
pub fn sh_rest(d: u8) -> usize {
    let d = d.min(3) as usize;
    3 * ((d + 1) * (d + 1) - 1)
}

/// SH degree-0 basis constant of 3DGS.
pub const SH_C0: f32 = 0.282_094_8;
/// Opacity of every splat (stored as its logit).
pub const SPLAT_OPACITY: f32 = 0.99;
/// Splat thickness along the normal, as a fraction of the radius.
pub const SPLAT_FLATNESS: f32 = 0.02;

/// The unit quaternion (w, x, y, z) rotating +z onto the unit vector `n`.
pub fn quat_z_to(n: [f32; 3]) -> [f32; 4] {
    let w = 1.0 + n[2];
    if w < 1e-6 {
        return [0.0, 1.0, 0.0, 0.0];
    }
    let q = [w, -n[1], n[0], 0.0];
    let l = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
    q.map(|x| x / l)
}

fn header(kind: PlyKind, ascii: bool, count: usize, sh_degree: u8, origin: [f64; 3]) -> String {
    let world = origin != [0.0; 3];
    let rest: Vec<String> = (0..sh_rest(sh_degree))
        .map(|k| format!("float f_rest_{k}"))
        .collect();
    let mut props: Vec<&str> = match kind {
        PlyKind::Surfel => [
            "float x",
            "float y",
            "float z",
            "float nx",
            "float ny",
            "float nz",
            "float radius",
            "uchar red",
            "uchar green",
            "uchar blue",
            "float quality",
        ]
        .to_vec(),
        PlyKind::CloudCompare => [
            "float x",
            "float y",
            "float z",
            "float nx",
            "float ny",
            "float nz",
            "uchar red",
            "uchar green",
            "uchar blue",
            "float scalar_radius",
            "float scalar_quality",
        ]
        .to_vec(),
        PlyKind::Gaussian => [
            "float x",
            "float y",
            "float z",
            "float nx",
            "float ny",
            "float nz",
            "float f_dc_0",
            "float f_dc_1",
            "float f_dc_2",
            "float opacity",
            "float scale_0",
            "float scale_1",
            "float scale_2",
            "float rot_0",
            "float rot_1",
            "float rot_2",
            "float rot_3",
        ]
        .to_vec(),
    };
    if world && kind != PlyKind::Gaussian {
        // a cloud far from 0 (LAS): world coordinates in double
        props[..3].copy_from_slice(&["double x", "double y", "double z"]);
    }
    if kind == PlyKind::Gaussian {
        // the rest coefficients follow f_dc, as the reference writer orders them
        let at = props.iter().position(|p| *p == "float opacity").unwrap();
        for (k, r) in rest.iter().enumerate() {
            props.insert(at + k, r);
        }
    }
    let mut h = format!(
        "ply\nformat {} 1.0\ncomment written by pss {}\nelement vertex {count}\n",
        if ascii {
            "ascii"
        } else {
            "binary_little_endian"
        },
        env!("CARGO_PKG_VERSION")
    );
    if world && kind == PlyKind::Gaussian {
        // splat viewers assume float x y z: positions stay relative
        h = h.replace(
            "element vertex",
            &format!(
                "comment pss origin {:?} {:?} {:?} (x y z are relative to it)\nelement vertex",
                origin[0], origin[1], origin[2]
            ),
        );
    }
    for p in &props {
        h.push_str(&format!("property {p}\n"));
    }
    h.push_str("end_header\n");
    h
}

/// The float fields of one 3DGS record, in header order.
pub fn gaussian_record(pts: &PointSet, i: usize) -> [f32; 17] {
    let (p, n, c, r) = (
        pts.pos[i],
        pts.nrm[i],
        pts.color[i],
        pts.radius[i].max(1e-30),
    );
    let q = quat_z_to(n);
    let dc = c.map(|x| (x as f32 / 255.0 - 0.5) / SH_C0);
    let logit = (SPLAT_OPACITY / (1.0 - SPLAT_OPACITY)).ln();
    [
        p[0],
        p[1],
        p[2],
        n[0],
        n[1],
        n[2],
        dc[0],
        dc[1],
        dc[2],
        logit,
        r.ln(),
        r.ln(),
        (SPLAT_FLATNESS * r).ln(),
        q[0],
        q[1],
        q[2],
        q[3],
    ]
}

/// Streams points into a spool; the header (which needs the count) goes in
/// front of them when finished, then the file is renamed into place.
/// Records a [`PlySink`] holds in memory before it spools them to disk.
pub const HOLD_BYTES: usize = 64 << 20;

pub struct PlySink {
    spool: Spool,
    /// The records not yet spooled: up to [`HOLD_BYTES`] stay in memory, so
    /// that a file of that size is written once (header, then records)
    /// instead of spooled, read back and written again.
    held: Vec<u8>,
    hold: usize,
    origin: [f64; 3],
    count: usize,
    kind: PlyKind,
    ascii: bool,
    sh_degree: u8,
}

impl PlySink {
    pub fn create(path: &Path, kind: PlyKind, ascii: bool) -> Result<PlySink, WriteError> {
        Self::create_with_sh(path, kind, ascii, DEFAULT_SH_DEGREE)
    }

    /// [`PlySink::create`] with the 3DGS spherical-harmonic degree (0..=3).
    pub fn create_with_sh(
        path: &Path,
        kind: PlyKind,
        ascii: bool,
        sh_degree: u8,
    ) -> Result<PlySink, WriteError> {
        Ok(PlySink {
            spool: Spool::new(path, &["vertices"])?,
            held: Vec::new(),
            hold: HOLD_BYTES,
            origin: [0.0; 3],
            count: 0,
            kind,
            ascii,
            sh_degree: sh_degree.min(3),
        })
    }
}

impl PlySink {
    /// Points given relative to `origin`: a surfel PLY holds `origin + p`
    /// as `double x y z` when the origin is not zero; a 3DGS PLY keeps the
    /// relative float positions and names the origin in a comment.
    pub fn at(mut self, origin: [f64; 3]) -> PlySink {
        self.origin = origin;
        self
    }
}

impl PointSink for PlySink {
    fn push(&mut self, pts: &PointSet) -> Result<(), WriteError> {
        let mut buf: Vec<u8> = Vec::with_capacity(pts.len() * 68);
        let o = self.origin;
        let world = o != [0.0; 3];
        for i in 0..pts.len() {
            match (self.kind, self.ascii) {
                (PlyKind::Surfel | PlyKind::CloudCompare, false) => {
                    if world {
                        for a in 0..3 {
                            buf.extend_from_slice(&(o[a] + pts.pos[i][a] as f64).to_le_bytes());
                        }
                    } else {
                        for v in &pts.pos[i] {
                            buf.extend_from_slice(&v.to_le_bytes());
                        }
                    }
                    for v in &pts.nrm[i] {
                        buf.extend_from_slice(&v.to_le_bytes());
                    }
                    if self.kind == PlyKind::Surfel {
                        buf.extend_from_slice(&pts.radius[i].to_le_bytes());
                        buf.extend_from_slice(&pts.color[i]);
                    } else {
                        buf.extend_from_slice(&pts.color[i]);
                        buf.extend_from_slice(&pts.radius[i].to_le_bytes());
                    }
                    buf.extend_from_slice(&pts.quality[i].to_le_bytes());
                }
                (PlyKind::Surfel | PlyKind::CloudCompare, true) => {
                    let (p, n, c) = (pts.pos[i], pts.nrm[i], pts.color[i]);
                    if world {
                        let q = [0, 1, 2].map(|a| o[a] + p[a] as f64);
                        let _ = write!(buf, "{:?} {:?} {:?}", q[0], q[1], q[2]);
                    } else {
                        let _ = write!(buf, "{:?} {:?} {:?}", p[0], p[1], p[2]);
                    }
                    let _ = write!(buf, " {:?} {:?} {:?}", n[0], n[1], n[2]);
                    let (r, q) = (pts.radius[i], pts.quality[i]);
                    let _ = if self.kind == PlyKind::Surfel {
                        writeln!(buf, " {r:?} {} {} {} {q:?}", c[0], c[1], c[2])
                    } else {
                        writeln!(buf, " {} {} {} {r:?} {q:?}", c[0], c[1], c[2])
                    };
                }
                (PlyKind::Gaussian, false) => {
                    let r = gaussian_record(pts, i);
                    for v in &r[..9] {
                        buf.extend_from_slice(&v.to_le_bytes());
                    }
                    // f_rest_* (zeros) sit between f_dc and opacity
                    buf.extend(std::iter::repeat_n(0u8, 4 * sh_rest(self.sh_degree)));
                    for v in &r[9..] {
                        buf.extend_from_slice(&v.to_le_bytes());
                    }
                }
                (PlyKind::Gaussian, true) => {
                    let r = gaussian_record(pts, i).map(|v| format!("{v:?}"));
                    let rest = vec!["0"; sh_rest(self.sh_degree)];
                    let mut f: Vec<&str> = r[..9].iter().map(|s| s.as_str()).collect();
                    f.extend(rest);
                    f.extend(r[9..].iter().map(|s| s.as_str()));
                    let _ = writeln!(buf, "{}", f.join(" "));
                }
            }
        }
        self.count += pts.len();
        if self.held.len() + buf.len() <= self.hold {
            if self.held.is_empty() {
                self.held = buf;
            } else {
                self.held.extend_from_slice(&buf);
            }
            return Ok(());
        }
        let held = std::mem::take(&mut self.held);
        self.spool.append(0, &held)?;
        self.spool.append(0, &buf)
    }

    fn finish(self: Box<Self>) -> Result<(), WriteError> {
        let head = header(
            self.kind,
            self.ascii,
            self.count,
            self.sh_degree,
            self.origin,
        );
        let held = self.held;
        self.spool.finish(|w, parts| {
            w.write_all(head.as_bytes())?;
            parts.copy(0, w)?;
            w.write_all(&held)
        })
    }
}

/// Writes a binary surfel PLY atomically.
pub fn write(path: &Path, pts: &PointSet) -> Result<(), WriteError> {
    let mut s = Box::new(PlySink::create(path, PlyKind::Surfel, false)?);
    s.push(pts)?;
    s.finish()
}

/// Writes ray hits: vertex `x y z nx ny nz` (float) and the pixel `px py`
/// (int), binary little-endian, atomically.
pub fn write_hits(path: &Path, hits: &[([f32; 3], [f32; 3], [i32; 2])]) -> Result<(), WriteError> {
    write_hits_at(path, hits, [0.0; 3])
}

/// [`write_hits`] of hits relative to `origin`: `double x y z` (`origin +
/// p`) when the origin is not zero.
pub fn write_hits_at(
    path: &Path,
    hits: &[([f32; 3], [f32; 3], [i32; 2])],
    origin: [f64; 3],
) -> Result<(), WriteError> {
    let world = origin != [0.0; 3];
    let ty = if world { "double" } else { "float" };
    write_atomic(path, |w| {
        write!(
            w,
            "ply\nformat binary_little_endian 1.0\ncomment ray hits written by pss {}\nelement vertex {}\n\
             property {ty} x\nproperty {ty} y\nproperty {ty} z\n\
             property float nx\nproperty float ny\nproperty float nz\n\
             property int px\nproperty int py\nend_header\n",
            env!("CARGO_PKG_VERSION"),
            hits.len()
        )?;
        for (p, n, px) in hits {
            if world {
                for a in 0..3 {
                    w.write_all(&(origin[a] + p[a] as f64).to_le_bytes())?;
                }
            } else {
                for v in p {
                    w.write_all(&v.to_le_bytes())?;
                }
            }
            for v in n {
                w.write_all(&v.to_le_bytes())?;
            }
            for v in px {
                w.write_all(&v.to_le_bytes())?;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points(n: usize, at: f32) -> PointSet {
        let mut p = PointSet::default();
        for i in 0..n {
            let x = at + i as f32;
            p.pos.push([x, 2.0 * x, -x]);
            p.nrm.push([0.0, 0.0, 1.0]);
            p.radius.push(0.5 + x);
            p.quality.push(x / 7.0);
            p.color.push([i as u8, 2, 3]);
        }
        p
    }

    /// Records held in memory and records spooled to disk (a hold of a
    /// record and a half) give the same file, in push order.
    #[test]
    fn held_and_spooled_records_give_the_same_file() {
        let dir = std::env::temp_dir().join(format!("pss-ply-hold-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut files = Vec::new();
        for (name, hold) in [("held.ply", HOLD_BYTES), ("spooled.ply", 54)] {
            let path = dir.join(name);
            let mut s = Box::new(PlySink::create(&path, PlyKind::Surfel, false).unwrap());
            s.hold = hold;
            for (n, at) in [(1, 0.0), (3, 10.0), (1, 20.0), (2, 30.0)] {
                s.push(&points(n, at)).unwrap();
            }
            s.finish().unwrap();
            files.push(std::fs::read(&path).unwrap());
        }
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(files[0], files[1]);
        let text = String::from_utf8_lossy(&files[0]);
        assert!(text.contains("element vertex 7\n"), "{text}");
        // the last record is the last point pushed
        let end = &files[0][files[0].len() - 35..]; // x y z nx ny nz radius rgb quality
        assert_eq!(f32::from_le_bytes(end[..4].try_into().unwrap()), 31.0);
    }
}
