//! Triangle mesh outputs by extension: `.ply` (binary little-endian, vertex
//! `x y z nx ny nz`, face `vertex_indices`), `.obj` (`v`, `vn`, `f a//a ...`),
//! `.glb` / `.gltf` (one indexed TRIANGLES primitive). All atomic.
//! [`write_mesh_at`] takes vertices relative to an origin (a LAS cloud's)
//! and writes world coordinates without losing precision: PLY `double x y
//! z`, OBJ the f64 sums, glTF the origin as the node's translation.

use crate::atomic::write_atomic;
use crate::WriteError;
use pss_core::mesh::Mesh;
use std::io::Write;
use std::path::Path;

pub fn write_mesh(path: &Path, mesh: &Mesh) -> Result<(), WriteError> {
    write_mesh_at(path, mesh, [0.0; 3])
}

/// [`write_mesh`] of vertices relative to `origin`, written at `origin + p`.
pub fn write_mesh_at(path: &Path, mesh: &Mesh, origin: [f64; 3]) -> Result<(), WriteError> {
    write_mesh_with(path, mesh, origin, false)
}

/// [`write_mesh_at`], a glTF output quantized and meshopt-compressed when
/// `gltf_compress` is set ([`crate::gltf::write_mesh_with`]); the other
/// formats ignore it.
pub fn write_mesh_with(
    path: &Path,
    mesh: &Mesh,
    origin: [f64; 3],
    gltf_compress: bool,
) -> Result<(), WriteError> {
    write_mesh_up(path, mesh, origin, gltf_compress, false)
}

/// [`write_mesh_with`], an `.obj` written Y up when `y_up` (`(x, z, -y)`,
/// normals alike; a rotation, so faces keep their winding), as Blender's
/// OBJ importer takes it; the other formats ignore it (PLY Z up, glTF Y up
/// by its node).
pub fn write_mesh_up(
    path: &Path,
    mesh: &Mesh,
    origin: [f64; 3],
    gltf_compress: bool,
    y_up: bool,
) -> Result<(), WriteError> {
    write_mesh_colored(path, mesh, None, origin, gltf_compress, y_up)
}

/// [`write_mesh_up`] with sRGB vertex colours (one per vertex): PLY `uchar
/// red green blue` after the normal, OBJ `v x y z r g b` (0..1, as MeshLab
/// and Blender read it), glTF COLOR_0 (linear). Without colours PLY and
/// OBJ carry none and glTF's COLOR_0 is the default ivory, as points'.
pub fn write_mesh_colored(
    path: &Path,
    mesh: &Mesh,
    colors: Option<&[[u8; 3]]>,
    origin: [f64; 3],
    gltf_compress: bool,
    y_up: bool,
) -> Result<(), WriteError> {
    if let Some(c) = colors {
        assert_eq!(c.len(), mesh.pos.len(), "one colour per vertex");
    }
    let name = path.to_string_lossy().to_lowercase();
    if y_up && name.ends_with(".obj") {
        use crate::text::z_to_y_up;
        let turned = Mesh {
            pos: mesh.pos.iter().map(|&p| z_to_y_up(p)).collect(),
            nrm: mesh.nrm.iter().map(|&n| z_to_y_up(n)).collect(),
            tri: mesh.tri.clone(),
        };
        return write_mesh_colored(
            path,
            &turned,
            colors,
            z_to_y_up(origin),
            gltf_compress,
            false,
        );
    }
    let world = origin != [0.0; 3];
    let at = |p: &[f32; 3]| [0, 1, 2].map(|a| origin[a] + p[a] as f64);
    if name.ends_with(".glb") || name.ends_with(".gltf") {
        return crate::gltf::write_mesh_colored(path, mesh, colors, origin, gltf_compress);
    }
    let rgb = |i: usize| colors.map(|c| c[i]);
    let obj_rgb = |i: usize| match rgb(i) {
        Some(c) => format!(
            " {} {} {}",
            crate::text::obj_unit(c[0]),
            crate::text::obj_unit(c[1]),
            crate::text::obj_unit(c[2])
        ),
        None => String::new(),
    };
    if name.ends_with(".ply") {
        let ty = if world { "double" } else { "float" };
        return write_atomic(path, |w| {
            write!(
                w,
                "ply\nformat binary_little_endian 1.0\ncomment written by pss {}\nelement vertex {}\n\
                 property {ty} x\nproperty {ty} y\nproperty {ty} z\n\
                 property float nx\nproperty float ny\nproperty float nz\n{}\
                 element face {}\nproperty list uchar int vertex_indices\nend_header\n",
                env!("CARGO_PKG_VERSION"),
                mesh.pos.len(),
                if colors.is_some() {
                    "property uchar red\nproperty uchar green\nproperty uchar blue\n"
                } else {
                    ""
                },
                mesh.tri.len()
            )?;
            for (i, (p, n)) in mesh.pos.iter().zip(&mesh.nrm).enumerate() {
                if world {
                    for v in at(p) {
                        w.write_all(&v.to_le_bytes())?;
                    }
                } else {
                    for v in p {
                        w.write_all(&v.to_le_bytes())?;
                    }
                }
                for v in n {
                    w.write_all(&v.to_le_bytes())?;
                }
                if let Some(c) = rgb(i) {
                    w.write_all(&c)?;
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
            for (i, (p, n)) in mesh.pos.iter().zip(&mesh.nrm).enumerate() {
                let c = obj_rgb(i);
                if world {
                    let q = at(p);
                    writeln!(
                        w,
                        "v {:?} {:?} {:?}{c}\nvn {:?} {:?} {:?}",
                        q[0], q[1], q[2], n[0], n[1], n[2]
                    )?;
                } else {
                    writeln!(
                        w,
                        "v {:?} {:?} {:?}{c}\nvn {:?} {:?} {:?}",
                        p[0], p[1], p[2], n[0], n[1], n[2]
                    )?;
                }
            }
            for t in &mesh.tri {
                let [a, b, c] = t.map(|i| i + 1);
                writeln!(w, "f {a}//{a} {b}//{b} {c}//{c}")?;
            }
            Ok(())
        });
    }
    Err(WriteError::new(
        path,
        crate::WriteErrorKind::Extension("mesh output must end in .glb, .gltf, .ply or .obj"),
    ))
}
