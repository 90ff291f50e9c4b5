//! Triangle mesh outputs by extension: `.ply` (binary little-endian, vertex
//! `x y z nx ny nz`, face `vertex_indices`), `.obj` (`v`, `vn`, `f a//a ...`),
//! `.glb` / `.gltf` (one indexed TRIANGLES primitive). All atomic.

use crate::atomic::write_atomic;
use crate::WriteError;
use pss_core::mesh::Mesh;
use std::io::Write;
use std::path::Path;

pub fn write_mesh(path: &Path, mesh: &Mesh) -> Result<(), WriteError> {
    let name = path.to_string_lossy().to_lowercase();
    if name.ends_with(".glb") || name.ends_with(".gltf") {
        return crate::gltf::write_mesh(path, mesh);
    }
    if name.ends_with(".ply") {
        return write_atomic(path, |w| {
            write!(
                w,
                "ply\nformat binary_little_endian 1.0\ncomment written by pss {}\nelement vertex {}\n\
                 property float x\nproperty float y\nproperty float z\n\
                 property float nx\nproperty float ny\nproperty float nz\n\
                 element face {}\nproperty list uchar int vertex_indices\nend_header\n",
                env!("CARGO_PKG_VERSION"),
                mesh.pos.len(),
                mesh.tri.len()
            )?;
            for (p, n) in mesh.pos.iter().zip(&mesh.nrm) {
                for v in p.iter().chain(n) {
                    w.write_all(&v.to_le_bytes())?;
                }
            }
            for t in &mesh.tri {
                w.write_all(&[3u8])?;
                for &i in t {
                    w.write_all(&(i as i32).to_le_bytes())?;
                }
            }
            Ok(())
        });
    }
    if name.ends_with(".obj") {
        return write_atomic(path, |w| {
            writeln!(w, "# written by pss {}", env!("CARGO_PKG_VERSION"))?;
            for (p, n) in mesh.pos.iter().zip(&mesh.nrm) {
                writeln!(
                    w,
                    "v {:?} {:?} {:?}\nvn {:?} {:?} {:?}",
                    p[0], p[1], p[2], n[0], n[1], n[2]
                )?;
            }
            for t in &mesh.tri {
                let [a, b, c] = t.map(|i| i + 1);
                writeln!(w, "f {a}//{a} {b}//{b} {c}//{c}")?;
            }
            Ok(())
        });
    }
    Err(WriteError {
        path: path.to_path_buf(),
        msg: "mesh output must end in .glb, .gltf, .ply or .obj".into(),
    })
}
