//! pss's PLY and OBJ outputs load in MeshLab (pymeshlab): vertex and face
//! counts, unit normals, and the splat radius MeshLab read.

use pss_io::sink::OutputFormat;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pss-meshlab-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn ply_and_obj_outputs_load_in_meshlab() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let python = root.join("target/test-venv/bin/python");
    assert!(
        python.exists(),
        "pymeshlab is not installed: run scripts/ensure-deps (scripts/test does)"
    );
    let vol = pss_core::synth::Spec::cube(pss_core::synth::Shape::Torus, 32).sample();
    let pts = pss::extract(
        &vol,
        &pss::ExtractOptions::iso(127.5),
        &pss::Backend::Cpu,
        &|_, _, _| {},
    )
    .unwrap()
    .points;
    let mut spec = Vec::new();
    for (name, ascii) in [("s.ply", false), ("a.ply", true)] {
        let p = tmp(name);
        let mut s = pss_io::sink::open(
            &p,
            OutputFormat {
                ascii,
                ..Default::default()
            },
        )
        .unwrap();
        s.push(&pts).unwrap();
        s.finish().unwrap();
        spec.push(serde_json::json!({"file": p, "vertices": pts.len(), "faces": 0, "normals": true, "radius": pts.radius[0]}));
    }
    let m = pss_core::mesh::marching_cubes(&vol, 127.5);
    for name in ["m.ply", "m.obj"] {
        let p = tmp(name);
        pss_io::meshio::write_mesh(&p, &m).unwrap();
        spec.push(serde_json::json!({"file": p, "vertices": m.pos.len(), "faces": m.tri.len(), "normals": true}));
    }
    let spec_path = tmp("spec.json");
    std::fs::write(&spec_path, serde_json::to_string(&spec).unwrap()).unwrap();
    let out = std::process::Command::new(python)
        .arg(root.join("tools/meshlab_check.py"))
        .arg(&spec_path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
