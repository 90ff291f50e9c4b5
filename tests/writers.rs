//! Point writers: PLY and glTF read back with ply-rs and the gltf crate,
//! counts and attribute values bit-exact; a failed write leaves no file.

use ply_rs::parser::Parser;
use ply_rs::ply::{DefaultElement, Property};
use pss_core::PointSet;
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "pss-writers-{}-{}",
        std::process::id(),
        name.replace(['.', '/'], "_")
    ));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn points(n: usize) -> PointSet {
    let mut p = PointSet::default();
    for i in 0..n {
        let a = i as f32 * 0.37;
        p.pos.push([
            a.cos() * 10.0 - 98.0,
            a.sin() * 10.0,
            i as f32 * 0.01 + 1e-7,
        ]);
        let nn = [a.cos(), a.sin(), 0.0];
        p.nrm.push(nn);
        p.radius.push(0.75 + i as f32 * 1e-3);
        p.quality.push(i as f32 / 7.0);
        p.color.push([(i % 256) as u8, (i * 7 % 256) as u8, 200]);
    }
    p
}

fn float(p: &Property) -> f32 {
    match p {
        Property::Float(x) => *x,
        other => panic!("expected float, got {other:?}"),
    }
}

#[test]
fn ply_round_trip_bit_exact() {
    let pts = points(1000);
    let path = tmp("p.ply");
    pss_io::ply::write(&path, &pts).unwrap();
    let mut f = std::fs::File::open(&path).unwrap();
    let ply = Parser::<DefaultElement>::new().read_ply(&mut f).unwrap();
    let v = &ply.payload["vertex"];
    assert_eq!(v.len(), pts.len());
    for (i, e) in v.iter().enumerate() {
        let got = [float(&e["x"]), float(&e["y"]), float(&e["z"])];
        assert_eq!(
            got.map(f32::to_bits),
            pts.pos[i].map(f32::to_bits),
            "vertex {i}"
        );
        let n = [float(&e["nx"]), float(&e["ny"]), float(&e["nz"])];
        assert_eq!(
            n.map(f32::to_bits),
            pts.nrm[i].map(f32::to_bits),
            "normal {i}"
        );
        assert_eq!(float(&e["radius"]).to_bits(), pts.radius[i].to_bits());
        assert_eq!(float(&e["quality"]).to_bits(), pts.quality[i].to_bits());
    }
}

fn check_gltf(path: &std::path::Path, pts: &PointSet) {
    let (doc, buffers, _) = gltf::import(path).unwrap();
    let meshes: Vec<_> = doc.meshes().collect();
    assert_eq!(meshes.len(), 1);
    let prim = meshes[0].primitives().next().unwrap();
    assert_eq!(prim.mode(), gltf::mesh::Mode::Points);
    let pos = prim.get(&gltf::Semantic::Positions).unwrap();
    assert_eq!(pos.count(), pts.len());
    let (lo, hi) = pts.bounds().unwrap();
    let as_f32 = |v: serde_json::Value| -> Vec<u32> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| (x.as_f64().unwrap() as f32).to_bits())
            .collect()
    };
    assert_eq!(
        as_f32(pos.min().unwrap()),
        lo.map(f32::to_bits).to_vec(),
        "POSITION min"
    );
    assert_eq!(
        as_f32(pos.max().unwrap()),
        hi.map(f32::to_bits).to_vec(),
        "POSITION max"
    );
    let reader = prim.reader(|b| Some(&buffers[b.index()]));
    let got: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
    assert!(got
        .iter()
        .zip(&pts.pos)
        .all(|(a, b)| a.map(f32::to_bits) == b.map(f32::to_bits)));
    let nrm: Vec<[f32; 3]> = reader.read_normals().unwrap().collect();
    assert!(nrm
        .iter()
        .zip(&pts.nrm)
        .all(|(a, b)| a.map(f32::to_bits) == b.map(f32::to_bits)));
    // COLOR_0 is linear: the sRGB colours decoded (what MeshLab shows from
    // the PLY is what a glTF viewer shows)
    let colors: Vec<[f32; 4]> = reader.read_colors(0).unwrap().into_rgba_f32().collect();
    let srgb_to_linear = |v: u8| {
        let x = v as f64 / 255.0;
        if x <= 0.04045 {
            x / 12.92
        } else {
            ((x + 0.055) / 1.055).powf(2.4)
        }
    };
    for (got, c) in colors.iter().zip(&pts.color) {
        for k in 0..3 {
            assert!(
                (got[k] as f64 - srgb_to_linear(c[k])).abs() < 2e-5,
                "{got:?} for sRGB {c:?}"
            );
        }
        assert_eq!(got[3], 1.0);
    }
    // a mid grey (sRGB 128) is 0.216 linear, not 0.5
    let grey = pss_io::gltf::linear_rgba16([128, 128, 128]);
    assert!(
        (grey[0] as f64 / 65535.0 - 0.2158605).abs() < 1e-4,
        "{grey:?}"
    );
    // _RADIUS: a custom attribute, read from its accessor directly
    let acc = prim
        .attributes()
        .find(|(s, _)| *s == gltf::Semantic::Extras("RADIUS".into()))
        .unwrap()
        .1;
    assert_eq!(acc.count(), pts.len());
    let view = acc.view().unwrap();
    let bytes = &buffers[view.buffer().index()][view.offset()..view.offset() + view.length()];
    let radius: &[f32] = bytemuck_cast(bytes);
    assert!(radius
        .iter()
        .zip(&pts.radius)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
    // _QUALITY: the distance the last stage moved each point, as PLY's quality
    let acc = prim
        .attributes()
        .find(|(s, _)| *s == gltf::Semantic::Extras("QUALITY".into()))
        .expect("a _QUALITY attribute")
        .1;
    assert_eq!(acc.count(), pts.len());
    let view = acc.view().unwrap();
    let bytes = &buffers[view.buffer().index()][view.offset()..view.offset() + view.length()];
    let quality: &[f32] = bytemuck_cast(bytes);
    assert!(
        pts.quality.iter().any(|&q| q != 0.0),
        "the test's points carry qualities"
    );
    assert!(quality
        .iter()
        .zip(&pts.quality)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
    // the node turns Z-up into Y-up: -90 degrees about x, the quaternion
    // (x, y, z, w) = (-sin 45, 0, 0, cos 45), taking +z to +y and +y to -z
    let node = doc.nodes().next().unwrap();
    let (_, r, _) = node.transform().decomposed();
    let half = std::f32::consts::FRAC_1_SQRT_2;
    assert_eq!(r, [-half, 0.0, 0.0, half]);
    let turn = |v: [f32; 3]| {
        let q = glam::Quat::from_array(r);
        (q * glam::Vec3::from_array(v)).to_array()
    };
    for (v, want) in [
        ([0.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
        ([0.0, 1.0, 0.0], [0.0, 0.0, -1.0]),
    ] {
        let got = turn(v);
        assert!(
            (0..3).all(|a| (got[a] - want[a]).abs() < 1e-6),
            "{v:?} turns to {got:?}, not {want:?}"
        );
    }
}

fn bytemuck_cast(b: &[u8]) -> &[f32] {
    assert_eq!(b.len() % 4, 0);
    // the buffer view is 4-byte aligned inside a Vec<u8>; copy-free when aligned
    let (pre, mid, post) = unsafe { b.align_to::<f32>() };
    assert!(pre.is_empty() && post.is_empty(), "unaligned buffer view");
    mid
}

#[test]
fn glb_and_gltf_round_trip_bit_exact() {
    let pts = points(777);
    for name in ["p.glb", "p.gltf"] {
        let path = tmp(name);
        pss_io::gltf::write(&path, &pts, pss_io::gltf::GltfKind::Points).unwrap();
        check_gltf(&path, &pts);
    }
    assert!(
        tmp("p.gltf").with_extension("bin").exists(),
        ".gltf writes its .bin beside it"
    );
}

#[test]
fn failed_write_leaves_no_file() {
    let dir = tmp("no-such-dir");
    let path = dir.join("x").join("p.ply");
    assert!(pss_io::ply::write(&path, &points(3)).is_err());
    assert!(!path.exists());
    // an existing file is not clobbered by a failing write either
    let path = tmp("keep").with_file_name("keep.ply");
    std::fs::write(&path, b"old").unwrap();
    let r = pss_io::atomic::write_atomic(&path, |w| {
        std::io::Write::write_all(w, b"partial")?;
        Err(std::io::Error::other("disk full"))
    });
    assert!(r.is_err());
    assert_eq!(std::fs::read(&path).unwrap(), b"old");
    let leftovers: Vec<_> = std::fs::read_dir(path.parent().unwrap())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}
