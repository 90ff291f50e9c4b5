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
