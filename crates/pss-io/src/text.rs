//! Plain-text point outputs for `pss convert`: XYZ (`x y z nx ny nz`), OBJ
//! (`v` and `vn` lines) and OFF (`NOFF`: positions and normals). Written
//! atomically; floats print in their shortest round-trip form.

use crate::atomic::write_atomic;
use crate::WriteError;
use pss_core::PointSet;
use std::io::Write;
use std::path::Path;

/// Writes `.xyz`, `.obj` or `.off` by the name; `None` for other names.
pub fn write(path: &Path, pts: &PointSet) -> Option<Result<(), WriteError>> {
    let name = path.to_string_lossy().to_lowercase();
    let kind = if name.ends_with(".xyz") {
        0
    } else if name.ends_with(".obj") {
        1
    } else if name.ends_with(".off") {
        2
    } else {
        return None;
    };
    Some(write_atomic(path, |w| {
        match kind {
            1 => writeln!(w, "# written by pss {}", env!("CARGO_PKG_VERSION"))?,
            2 => writeln!(w, "NOFF\n{} 0 0", pts.len())?,
            _ => {}
        }
        for i in 0..pts.len() {
            let (p, n) = (pts.pos[i], pts.nrm[i]);
            match kind {
                0 | 2 => writeln!(
                    w,
                    "{:?} {:?} {:?} {:?} {:?} {:?}",
                    p[0], p[1], p[2], n[0], n[1], n[2]
                )?,
                _ => writeln!(
                    w,
                    "v {:?} {:?} {:?}\nvn {:?} {:?} {:?}",
                    p[0], p[1], p[2], n[0], n[1], n[2]
                )?,
            }
        }
        Ok(())
    }))
}
