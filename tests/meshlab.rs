//! pss's PLY and OBJ outputs load in MeshLab (pymeshlab): vertex and face
//! counts, unit normals, and the splat radius MeshLab read.

use pss_io::sink::OutputFormat;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    pss_tests::tmp_file("meshlab", name)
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
    // coloured points (normals as RGB): MeshLab reads each point's colour
    // from PLY, OBJ (v x y z r g b) and OFF (CNOFF)
    let mut colored = pts.clone();
    pss::color::apply(
        &mut colored,
        pss::color::ColorBy::Normal,
        pss::color::Colormap::Viridis,
        None,
        1.0,
    );
    let colors: Vec<[u8; 3]> = colored.color.clone();
    assert!(colors.iter().any(|c| *c != colors[0]), "one colour only");
    for name in ["c.ply", "c.obj", "c.off"] {
        let p = tmp(name);
        let mut s = pss_io::sink::open(
            &p,
            OutputFormat {
                colors: true,
                ..Default::default()
            },
        )
        .unwrap();
        s.push(&colored).unwrap();
        s.finish().unwrap();
        // (MeshLab drops the normals of an OBJ without faces)
        spec.push(serde_json::json!({"file": p, "vertices": pts.len(), "faces": 0, "normals": !name.ends_with(".obj"), "colors": colors}));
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

/// MeshLab's self-intersection test on the implicit mesh of the kitten scan:
/// projecting the marching-cubes vertices onto the PSS folded faces over
/// their neighbours (32 self-intersecting faces); a vertex whose move would
/// turn one of its faces around now moves half or a quarter of the way, or
/// stays put (11).
#[test]
fn implicit_mesh_has_few_self_intersections_in_meshlab() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let python = root.join("target/test-venv/bin/python");
    assert!(
        python.exists(),
        "pymeshlab is not installed: run scripts/ensure-deps"
    );
    let mut cloud = pss_io::cloud::read(&root.join("data/cache/kitten_5210p_normals.xyz")).unwrap();
    cloud.nrm = None;
    let opts = pss::meshing::ImplicitOptions::default();
    let (m, st) =
        pss::meshing::implicit_mesh(&cloud, &opts, &pss::Backend::Cpu, &|_, _, _| {}).unwrap();
    let p = tmp("kitten_mesh.ply");
    pss_io::meshio::write_mesh(&p, &m).unwrap();
    let script = format!(
        "import pymeshlab\nms = pymeshlab.MeshSet()\nms.load_new_mesh({:?})\nms.compute_selection_by_self_intersections_per_face()\nprint(ms.current_mesh().selected_face_number())\n",
        p.display().to_string()
    );
    let out = std::process::Command::new(python)
        .arg("-c")
        .arg(script)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let n: usize = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
    eprintln!(
        "{n} self-intersecting faces of {}; {} vertices kept off a fold",
        m.tri.len(),
        st.folds
    );
    assert!(n <= 16, "{n} self-intersecting faces of {}", m.tri.len());
}
