//! Blender (Debian's `blender`, headless) imports pss's glTF files: one
//! object with the right vertex count, upright (the node's Z-up to Y-up
//! rotation cancels Blender's Y-up to Z-up import, so the object keeps the
//! volume's Z axis as its height).

use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    pss_tests::tmp_file("blender", name)
}

/// The test venv's site-packages: Debian's blender 3.4 importer needs a
/// numpy with `np.bool` (1.24 dropped it, 2.0 restored it), and the add-on
/// numpy at all; the test venv's numpy 2 serves (the same CPython 3.11),
/// whatever python the venv has (lib/python3.X/site-packages).
fn venv_site(root: &Path) -> PathBuf {
    std::fs::read_dir(root.join("target/test-venv/lib"))
        .expect("target/test-venv (scripts/ensure-deps makes it)")
        .flatten()
        .map(|e| e.path().join("site-packages"))
        .find(|p| p.is_dir())
        .expect("a site-packages in target/test-venv/lib")
}

/// Runs the import script; returns (type, vertex count, rotation, dimensions) per object.
fn import(path: &Path) -> Vec<(String, usize, String, [f64; 3])> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let site = venv_site(&root);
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
    // OBJ: Blender's importer takes it Y up; `--up y` writes it so, and the
    // torus stands as in the glTF (pss's Z-up OBJ comes in lying down)
    for (name, y_up) in [("y.obj", true), ("z.obj", false)] {
        let p = tmp(name);
        pss_io::meshio::write_mesh_up(&p, &mesh, [0.0; 3], false, y_up).unwrap();
        let objs = import(&p);
        assert_eq!(objs.len(), 1, "{name}: {objs:?}");
        let dims = objs[0].3;
        let upright = dims[2] < 0.6 * dims[0] && dims[2] < 0.6 * dims[1];
        assert_eq!(upright, y_up, "{name}: dimensions {dims:?}");
    }
}

/// Runs `tools/blender/pss_import.py` (the add-on, as a script) on a PLY;
/// its report lines (`POINTS n`, `ATTR name min max`, `DISCS faces
/// vertices`, `RENDER path`) by their first word.
fn add_on(path: &Path, render: &Path) -> std::collections::HashMap<String, Vec<f64>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let site = venv_site(&root);
    let out = std::process::Command::new("blender")
        .args(["-b", "--factory-startup", "--python"])
        .arg(root.join("tools/blender/pss_import.py"))
        .arg("--")
        .arg(path)
        .arg("--render")
        .arg(render)
        .args(["--size", "96", "72"])
        .env("PYTHONPATH", &site)
        .output()
        .expect("blender must be installed (scripts/ensure-deps installs Debian's blender)");
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let mut facts = std::collections::HashMap::new();
    for l in text.lines() {
        let w: Vec<&str> = l.split_whitespace().collect();
        match w.first() {
            Some(&"POINTS") | Some(&"DISCS") | Some(&"BOUNDS") => {
                facts.insert(
                    w[0].to_string(),
                    w[1..].iter().map(|x| x.parse().unwrap()).collect(),
                );
            }
            Some(&"ATTR") => {
                facts.insert(
                    w[1].to_string(),
                    w[2..].iter().map(|x| x.parse().unwrap()).collect(),
                );
            }
            Some(&"RENDER") => {
                facts.insert("RENDER".into(), vec![]);
            }
            _ => {}
        }
    }
    assert!(
        facts.contains_key("RENDER"),
        "the add-on did not render {}:\n{text}\n{}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    facts
}

/// The Blender add-on (`tools/blender/pss_import.py`, headless on Debian's
/// Blender): a surfel PLY and a 3DGS PLY of the same points come in as a
/// point cloud of every point with its radius, quality, normal and colour
/// as attributes (Blender's own PLY importer keeps bare vertices), drawn
/// as one 8-sided disc per point by its geometry nodes, and render
/// (Cycles) with the object in the frame.
#[test]
fn the_blender_add_on_imports_pss_points_as_discs_with_their_attributes() {
    let vol = pss_core::synth::Spec::cube(pss_core::synth::Shape::Torus, 32).sample();
    let mut opts = pss::ExtractOptions::iso(127.5);
    opts.refine = Some(Default::default());
    let mut pts = pss::extract(&vol, &opts, &pss::Backend::Cpu, &|_, _, _| {})
        .unwrap()
        .points;
    // colours by height, so that the colour attribute has a range
    let zs: Vec<f32> = pts.pos.iter().map(|p| p[2]).collect();
    let (z0, z1) = zs
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &z| (a.min(z), b.max(z)));
    for (c, z) in pts.color.iter_mut().zip(&zs) {
        let t = ((z - z0) / (z1 - z0) * 255.0) as u8;
        *c = [t, 255 - t, 128];
    }
    let n = pts.len();
    let range = |v: &[f32]| {
        v.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| {
            (a.min(x as f64), b.max(x as f64))
        })
    };
    let (r0, r1) = range(&pts.radius);
    let (q0, q1) = range(&pts.quality);
    let lin = |c: f64| {
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    use pss_io::gltf::GltfKind;
    use pss_io::ply::PlyKind;
    let (lo, hi) = pts.bounds().unwrap();
    // (a 3DGS PLY of a cloud in UTM coordinates keeps float positions
    // relative to the origin its comment names: put back)
    let utm = [500_000.25, 4_100_000.5, 12.0];
    for (name, ply, gltf, origin) in [
        ("s.ply", PlyKind::Surfel, GltfKind::Points, [0.0; 3]),
        ("g.ply", PlyKind::Gaussian, GltfKind::Points, [0.0; 3]),
        ("u.ply", PlyKind::Gaussian, GltfKind::Points, utm),
        ("p.glb", PlyKind::Surfel, GltfKind::Points, [0.0; 3]),
        ("p.gltf", PlyKind::Surfel, GltfKind::Points, [0.0; 3]),
        ("i.glb", PlyKind::Surfel, GltfKind::Instanced, [0.0; 3]),
    ] {
        let p = tmp(name);
        let format = pss_io::sink::OutputFormat {
            ply,
            gltf,
            ..Default::default()
        };
        let mut sink = pss_io::sink::open_at(&p, format, origin).unwrap();
        sink.push(&pts).unwrap();
        sink.finish().unwrap();
        let kind = ply;
        let png = tmp(&format!("{name}.png"));
        let _ = std::fs::remove_file(&png);
        let f = add_on(&p, &png);
        let at = format!("{name}: {f:?}");
        assert_eq!(f["POINTS"], vec![n as f64], "{at}");
        // one 8-gon per point
        assert_eq!(f["DISCS"], vec![n as f64, 8.0 * n as f64], "{at}");
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-4 * b.abs().max(1e-3);
        assert!(
            close(f["radius"][0], r0) && close(f["radius"][1], r1),
            "{at}: radius {r0}..{r1}"
        );
        let nl = &f["pss_normal_length"];
        assert!(nl[0] > 0.999 && nl[1] < 1.001, "{at}: normals");
        // where pss put them, Z up (glTF's Y up and its nodes undone)
        let b = &f["BOUNDS"];
        for a in 0..3 {
            let (l, h) = (lo[a] as f64 + origin[a], hi[a] as f64 + origin[a]);
            assert!(
                (b[a] - l).abs() < 1e-4 && (b[3 + a] - h).abs() < 1e-4,
                "{at}: bounds {b:?}, pss's {lo:?} {hi:?} + {origin:?}"
            );
        }
        let col = &f["Col"];
        if name.ends_with(".glb") || name.ends_with(".gltf") {
            // glTF's linear colour, as written (16-bit)
            assert!(
                col[0] < 1e-3 && (col[1] - lin(1.0)).abs() < 1e-3,
                "{at}: colour"
            );
            if name.starts_with('p') {
                assert!(
                    close(f["quality"][0], q0) && close(f["quality"][1], q1),
                    "{at}: quality"
                );
            }
        } else if kind == pss_io::ply::PlyKind::Surfel {
            assert!(
                close(f["quality"][0], q0) && close(f["quality"][1], q1),
                "{at}: quality"
            );
            // the sRGB bytes 0..255 linearised
            assert!(close(col[0], lin(0.0)) || col[0] < 1e-3, "{at}: colour");
            assert!((col[1] - lin(1.0)).abs() < 1e-3, "{at}: colour");
        } else {
            // 3DGS keeps the colour through f_dc (within its float rounding)
            assert!(col[0] < 0.01 && col[1] > 0.99, "{at}: colour");
        }
        let img = image::open(&png).unwrap().to_rgba8();
        let drawn = img.pixels().filter(|p| p[3] > 0).count();
        let all = (img.width() * img.height()) as usize;
        assert!(
            drawn * 20 >= all && drawn * 10 <= all * 9,
            "{at}: {drawn} of {all} pixels drawn"
        );
    }
    // a file it cannot read: one ERROR line naming it and a non-zero exit
    // (Blender itself exits 0 after a script's traceback); a compressed
    // glTF is refused naming its codec
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let empty = tmp("empty.ply");
    std::fs::write(
        &empty,
        "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
    )
    .unwrap();
    let packed = tmp("c.glb");
    let mut sink = pss_io::sink::open(
        &packed,
        pss_io::sink::OutputFormat {
            gltf_compress: true,
            ..Default::default()
        },
    )
    .unwrap();
    sink.push(&pts).unwrap();
    sink.finish().unwrap();
    let site = venv_site(&root);
    for (file, why) in [
        (&empty, "no (finite) vertices"),
        (
            &packed,
            "compressed glTF (EXT_meshopt_compression) is not read",
        ),
    ] {
        let o = std::process::Command::new("blender")
            .args(["-b", "--factory-startup", "--python"])
            .arg(root.join("tools/blender/pss_import.py"))
            .arg("--")
            .arg(file)
            .env("PYTHONPATH", &site)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        assert!(!o.status.success(), "{text}");
        let name = file.file_name().unwrap().to_str().unwrap();
        assert!(
            text.lines()
                .any(|l| l.starts_with("ERROR") && l.contains(name) && l.contains(why)),
            "{text}"
        );
    }
}
