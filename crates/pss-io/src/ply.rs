//! Splat PLY: binary little-endian, vertex `x y z nx ny nz radius quality`
//! (float), as MeshLab and CloudCompare read surfels.

use crate::atomic::write_atomic;
use crate::WriteError;
use pss_core::PointSet;
use std::io::Write;
use std::path::Path;

/// Writes the points atomically.
pub fn write(path: &Path, pts: &PointSet) -> Result<(), WriteError> {
    write_atomic(path, |w| {
        write!(
            w,
            "ply\nformat binary_little_endian 1.0\ncomment written by pss {}\nelement vertex {}\n\
             property float x\nproperty float y\nproperty float z\n\
             property float nx\nproperty float ny\nproperty float nz\n\
             property float radius\nproperty float quality\nend_header\n",
            env!("CARGO_PKG_VERSION"),
            pts.len()
        )?;
        let mut rec = [0f32; 8];
        for i in 0..pts.len() {
            rec[..3].copy_from_slice(&pts.pos[i]);
            rec[3..6].copy_from_slice(&pts.nrm[i]);
            rec[6] = pts.radius[i];
            rec[7] = pts.quality[i];
            for v in rec {
                w.write_all(&v.to_le_bytes())?;
            }
        }
        Ok(())
    })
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
