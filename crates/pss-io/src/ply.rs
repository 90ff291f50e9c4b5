//! Splat PLY: binary little-endian, vertex `x y z nx ny nz radius quality`
//! (float), as MeshLab and CloudCompare read surfels.

use crate::atomic::write_atomic;
use crate::sink::{PointSink, Spool};
use crate::WriteError;
use pss_core::PointSet;
use std::io::Write;
use std::path::Path;

/// Streams points into a spool file; the header (which needs the count) is
/// written in front of them when finished, then the file is renamed.
pub struct PlySink {
    spool: Spool,
    count: usize,
}

impl PlySink {
    pub fn create(path: &Path) -> Result<PlySink, WriteError> {
        Ok(PlySink { spool: Spool::new(path, &["vertices"])?, count: 0 })
    }
}

impl PointSink for PlySink {
    fn push(&mut self, pts: &PointSet) -> Result<(), WriteError> {
        let mut buf = Vec::with_capacity(pts.len() * 32);
        for i in 0..pts.len() {
            for v in pts.pos[i].iter().chain(&pts.nrm[i]).chain([&pts.radius[i], &pts.quality[i]]) {
                buf.extend_from_slice(&v.to_le_bytes());
            }
        }
        self.count += pts.len();
        self.spool.append(0, &buf)
    }

    fn finish(self: Box<Self>) -> Result<(), WriteError> {
        let count = self.count;
        self.spool.finish(|w, parts| {
            write!(
                w,
                "ply\nformat binary_little_endian 1.0\ncomment written by pss {}\nelement vertex {count}\n\
                 property float x\nproperty float y\nproperty float z\n\
                 property float nx\nproperty float ny\nproperty float nz\n\
                 property float radius\nproperty float quality\nend_header\n",
                env!("CARGO_PKG_VERSION")
            )?;
            parts.copy(0, w)
        })
    }
}

/// Writes the points atomically.
pub fn write(path: &Path, pts: &PointSet) -> Result<(), WriteError> {
    let mut s = Box::new(PlySink::create(path)?);
    s.push(pts)?;
    s.finish()
}

/// Writes ray hits: vertex `x y z nx ny nz` (float) and the pixel `px py`
/// (int), binary little-endian, atomically.
pub fn write_hits(path: &Path, hits: &[([f32; 3], [f32; 3], [i32; 2])]) -> Result<(), WriteError> {
    write_atomic(path, |w| {
        write!(
            w,
            "ply\nformat binary_little_endian 1.0\ncomment ray hits written by pss {}\nelement vertex {}\n\
             property float x\nproperty float y\nproperty float z\n\
             property float nx\nproperty float ny\nproperty float nz\n\
             property int px\nproperty int py\nend_header\n",
            env!("CARGO_PKG_VERSION"),
            hits.len()
        )?;
        for (p, n, px) in hits {
            for v in p.iter().chain(n) {
                w.write_all(&v.to_le_bytes())?;
            }
            for v in px {
                w.write_all(&v.to_le_bytes())?;
            }
        }
        Ok(())
    })
}
