//! Blender (Debian's `blender`, headless) imports pss's glTF files: one
//! object with the right vertex count, upright (the node's Z-up to Y-up
//! rotation cancels Blender's Y-up to Z-up import, so the object keeps the
//! volume's Z axis as its height).

use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    pss_tests::tmp_file("blender", name)
}

/// Runs the import script; returns (type, vertex count, rotation, dimensions) per object.
fn import(path: &Path) -> Vec<(String, usize, String, [f64; 3])> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    // Debian's blender 3.4 importer needs a numpy with `np.bool` (1.24 dropped
    // it, 2.0 restored it): the test venv's numpy 2 serves (same CPython 3.11)
    // whatever python the venv has (lib/python3.X/site-packages)
    let site = std::fs::read_dir(root.join("target/test-venv/lib"))
        .expect("target/test-venv (scripts/ensure-deps makes it)")
        .flatten()
        .map(|e| e.path().join("site-packages"))
        .find(|p| p.is_dir())
        .expect("a site-packages in target/test-venv/lib");
    let out = std::process::Command::new("blender")
        .args(["-b", "--factory-startup", "--python"])
        .arg(root.join("tools/blender_import.py"))
        .arg("--")
        .arg(path)
        .env("PYTHONPATH", &site)
        .output()
        .expect("blender must be installed (scripts/ensure-deps installs Debian's blender)");
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let objs: Vec<_> = text
        .lines()
        .filter_map(|l| l.strip_prefix("OBJECT "))
        .map(|l| {
            let mut it = l.splitn(3, ' ');
            let ty = it.next().unwrap().to_string();
            let n = it.next().unwrap().parse().unwrap();
            let rest = it.next().unwrap();
            let (rot, dims) = rest.split_at(rest.find(") (").unwrap() + 1);
            let d: Vec<f64> = dims
                .trim()
                .trim_matches(|c| c == '(' || c == ')')
                .split(',')
                .map(|x| x.trim().parse().unwrap())
                .collect();
            (ty, n, rot.to_string(), [d[0], d[1], d[2]])
        })
        .collect();
    assert!(
        !objs.is_empty(),
        "blender imported nothing from {}:\n{text}\n{}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    objs
}

#[test]
fn blender_imports_points_discs_and_meshes_upright() {
    // a torus lying in the volume's xy plane: flat along z
    let vol = pss_core::synth::Spec {
        dims: [40, 40, 24],
        ..pss_core::synth::Spec::cube(pss_core::synth::Shape::Torus, 40)
    }
    .sample();
    let pts = pss::extract(
        &vol,
        &pss::ExtractOptions::iso(127.5),
        &pss::Backend::Cpu,
        &|_, _, _| {},
    )
    .unwrap()
    .points;
    let mesh = pss_core::mesh::marching_cubes(&vol, 127.5);
    let cases = [
        ("p.glb", pts.len(), Some(pss_io::gltf::GltfKind::Points)),
        (
            "d.glb",
            pts.len() * (pss_io::gltf::DISC_SIDES + 1),
            Some(pss_io::gltf::GltfKind::Discs),
        ),
        ("m.glb", mesh.pos.len(), None),
    ];
    for (name, want, kind) in cases {
        let p = tmp(name);
        match kind {
            Some(k) => pss_io::gltf::write(&p, &pts, k).unwrap(),
            None => pss_io::meshio::write_mesh(&p, &mesh).unwrap(),
        }
        let objs = import(&p);
        eprintln!("{name}: {objs:?}");
        assert_eq!(objs.len(), 1, "{name}: {objs:?}");
        let (ty, n, _, dims) = &objs[0];
        assert_eq!(ty, "MESH");
        assert_eq!(*n, want, "{name}: vertex count");
        // upright: Blender's height (its z) is the volume's z, the torus's thin axis
        assert!(
            dims[2] < 0.6 * dims[0] && dims[2] < 0.6 * dims[1],
            "{name}: not upright, dimensions {dims:?}"
        );
    }
}
