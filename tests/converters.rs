//! Converters and exporters: surfel PLY (binary and ascii) and 3DGS PLY read
//! back with ply-rs, splat-disc geometry, and every glTF the writers produce
//! passing the Khronos glTF-Validator with zero errors.

use ply_rs::parser::Parser;
use ply_rs::ply::{DefaultElement, Property};
use pss_core::PointSet;
use pss_io::gltf::{GltfKind, DISC_SIDES};
use pss_io::ply::{PlyKind, SPLAT_FLATNESS, SPLAT_OPACITY};
use pss_io::sink::{self, OutputFormat};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    pss_tests::tmp_file("conv", name)
}

fn points(n: usize) -> PointSet {
    pss_tests::spiral_points(n)
}

fn write(path: &Path, pts: &PointSet, f: OutputFormat) {
    let mut s = sink::open(path, f).unwrap();
    // two batches, as a bricked extraction streams them
    let half = pts.len() / 2;
    let part = |r: std::ops::Range<usize>| PointSet {
        pos: pts.pos[r.clone()].to_vec(),
        nrm: pts.nrm[r.clone()].to_vec(),
        radius: pts.radius[r.clone()].to_vec(),
        quality: pts.quality[r.clone()].to_vec(),
        color: pts.color[r].to_vec(),
    };
    s.push(&part(0..half)).unwrap();
    s.push(&part(half..pts.len())).unwrap();
    s.finish().unwrap();
}

fn read_ply(path: &Path) -> Vec<DefaultElement> {
    let mut f = std::fs::File::open(path).unwrap();
    let ply = Parser::<DefaultElement>::new().read_ply(&mut f).unwrap();
    ply.payload["vertex"].clone()
}

fn fl(e: &DefaultElement, k: &str) -> f32 {
    match &e[k] {
        Property::Float(x) => *x,
        p => panic!("{k}: {p:?}"),
    }
}

fn uc(e: &DefaultElement, k: &str) -> u8 {
    match &e[k] {
        Property::UChar(x) => *x,
        p => panic!("{k}: {p:?}"),
    }
}

#[test]
fn surfel_ply_binary_and_ascii_round_trip_bit_exact() {
    let pts = points(501);
    for ascii in [false, true] {
        let path = tmp(&format!("surfel_{ascii}.ply"));
        write(
            &path,
            &pts,
            OutputFormat {
                ply: PlyKind::Surfel,
                ascii,
                ..Default::default()
            },
        );
        let v = read_ply(&path);
        assert_eq!(v.len(), pts.len());
        for (i, e) in v.iter().enumerate() {
            let got = [
                fl(e, "x"),
                fl(e, "y"),
                fl(e, "z"),
                fl(e, "nx"),
                fl(e, "ny"),
                fl(e, "nz"),
                fl(e, "radius"),
                fl(e, "quality"),
            ];
            let want = [
                pts.pos[i][0],
                pts.pos[i][1],
                pts.pos[i][2],
                pts.nrm[i][0],
                pts.nrm[i][1],
                pts.nrm[i][2],
                pts.radius[i],
                pts.quality[i],
            ];
            assert_eq!(
                got.map(f32::to_bits),
                want.map(f32::to_bits),
                "ascii {ascii}, vertex {i}"
            );
            assert_eq!([uc(e, "red"), uc(e, "green"), uc(e, "blue")], pts.color[i]);
        }
    }
}

/// Rotates v by the unit quaternion (w, x, y, z).
fn rotate(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    let t = [
        2.0 * (y * v[2] - z * v[1]),
        2.0 * (z * v[0] - x * v[2]),
        2.0 * (x * v[1] - y * v[0]),
    ];
    [
        v[0] + w * t[0] + (y * t[2] - z * t[1]),
        v[1] + w * t[1] + (z * t[0] - x * t[2]),
        v[2] + w * t[2] + (x * t[1] - y * t[0]),
    ]
}

#[test]
fn gaussian_splat_ply_encodes_discs_of_the_point_radius() {
    let pts = points(300);
    let path = tmp("g.ply");
    write(
        &path,
        &pts,
        OutputFormat {
            ply: PlyKind::Gaussian,
            ..Default::default()
        },
    );
    let v = read_ply(&path);
    assert_eq!(v.len(), pts.len());
    for (i, e) in v.iter().enumerate() {
        assert_eq!([fl(e, "x"), fl(e, "y"), fl(e, "z")], pts.pos[i]);
        let q = [
            fl(e, "rot_0"),
            fl(e, "rot_1"),
            fl(e, "rot_2"),
            fl(e, "rot_3"),
        ];
        let qn = (q.iter().map(|x| x * x).sum::<f32>()).sqrt();
        assert!((qn - 1.0).abs() < 1e-5, "unit quaternion");
        let z = rotate(q, [0.0, 0.0, 1.0]);
        let n = pts.nrm[i];
        let dot = z[0] * n[0] + z[1] * n[1] + z[2] * n[2];
        assert!(
            dot > 0.9999,
            "vertex {i}: the flat axis must be the normal ({z:?} vs {n:?})"
        );
        let s = [fl(e, "scale_0"), fl(e, "scale_1"), fl(e, "scale_2")].map(f32::exp);
        assert!(
            (s[0] / pts.radius[i] - 1.0).abs() < 1e-5 && (s[1] / pts.radius[i] - 1.0).abs() < 1e-5
        );
        assert!((s[2] / (SPLAT_FLATNESS * pts.radius[i]) - 1.0).abs() < 1e-4);
        let alpha = 1.0 / (1.0 + (-fl(e, "opacity")).exp());
        assert!((alpha - SPLAT_OPACITY).abs() < 1e-5);
        for (k, name) in ["f_dc_0", "f_dc_1", "f_dc_2"].iter().enumerate() {
            // the 3DGS viewers' decoding of the DC term: the zeroth real
            // spherical harmonic, 1 / (2 sqrt(pi)) = 0.28209479
            let c = (fl(e, name) * 0.282_094_8 + 0.5) * 255.0;
            assert!(
                (c - pts.color[i][k] as f32).abs() < 1e-2,
                "colour {k} of vertex {i}"
            );
        }
    }
}

#[test]
fn splat_discs_lie_in_the_tangent_plane_wound_along_the_normal() {
    let pts = points(64);
    let path = tmp("discs.glb");
    write(
        &path,
        &pts,
        OutputFormat {
            gltf: GltfKind::Discs,
            ..Default::default()
        },
    );
    let (doc, buffers, _) = gltf::import(&path).unwrap();
    let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
    assert_eq!(prim.mode(), gltf::mesh::Mode::Triangles);
    assert!(prim.material().double_sided());
    let r = prim.reader(|b| Some(&buffers[b.index()]));
    let pos: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
    let nrm: Vec<[f32; 3]> = r.read_normals().unwrap().collect();
    let idx: Vec<u32> = r.read_indices().unwrap().into_u32().collect();
    let k = DISC_SIDES + 1;
    assert_eq!(pos.len(), pts.len() * k);
    assert_eq!(idx.len(), pts.len() * 3 * DISC_SIDES);
    for t in idx.chunks(3) {
        let (a, b, c) = (pos[t[0] as usize], pos[t[1] as usize], pos[t[2] as usize]);
        let i = t[0] as usize / k;
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let cr = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        let n = pts.nrm[i];
        assert!(
            cr[0] * n[0] + cr[1] * n[1] + cr[2] * n[2] > 0.0,
            "triangle {t:?} winds against the normal"
        );
        assert_eq!(nrm[t[1] as usize], n);
        for &v in t {
            let p = pos[v as usize];
            let d = [
                p[0] - pts.pos[i][0],
                p[1] - pts.pos[i][1],
                p[2] - pts.pos[i][2],
            ];
            let along = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            assert!(along.abs() < 1e-5, "off the tangent plane");
            assert!(
                (v as usize).is_multiple_of(k) || (len / pts.radius[i] - 1.0).abs() < 1e-4,
                "rim at the radius"
            );
        }
    }
}

/// The Khronos glTF-Validator finds no error in the files.
fn validate(files: &[PathBuf]) {
    for r in pss_tests::gltf_validator(files) {
        assert_eq!(r["errors"], 0, "{r}");
    }
}

#[test]
fn every_gltf_passes_the_khronos_validator() {
    let pts = points(257);
    let mut files = Vec::new();
    for (kind, tag) in [
        (GltfKind::Points, "points"),
        (GltfKind::Discs, "discs"),
        (GltfKind::Instanced, "instanced"),
    ] {
        for ext in ["glb", "gltf"] {
            let p = tmp(&format!("v_{tag}.{ext}"));
            write(
                &p,
                &pts,
                OutputFormat {
                    gltf: kind,
                    ..Default::default()
                },
            );
            files.push(p);
        }
    }
    // and what the pipelines write: an extraction and a projection
    let vol = pss_core::synth::Spec::cube(pss_core::synth::Shape::Torus, 32).sample();
    let e = pss::extract(
        &vol,
        &pss::ExtractOptions::iso(127.5),
        &pss::Backend::Cpu,
        &|_, _, _| {},
    )
    .unwrap();
    let p = tmp("extract.glb");
    pss_io::gltf::write(&p, &e.points, GltfKind::Points).unwrap();
    files.push(p);
    // and the marching-cubes mesh
    let m = pss_core::mesh::marching_cubes(&vol, 127.5);
    for ext in ["glb", "gltf"] {
        let p = tmp(&format!("mc.{ext}"));
        pss_io::meshio::write_mesh(&p, &m).unwrap();
        files.push(p);
    }
    // points and a mesh relative to a UTM-sized origin (a LAS cloud's): the
    // node translated
    let origin = [500000.142, 4100000.44, 12.774];
    for (kind, tag) in [
        (GltfKind::Points, "points"),
        (GltfKind::Discs, "discs"),
        (GltfKind::Instanced, "instanced"),
    ] {
        let p = tmp(&format!("utm_{tag}.glb"));
        let f = OutputFormat {
            gltf: kind,
            ..Default::default()
        };
        let mut s = pss_io::sink::open_at(&p, f, origin).unwrap();
        s.push(&pts).unwrap();
        s.finish().unwrap();
        files.push(p);
    }
    let p = tmp("utm_mc.glb");
    pss_io::meshio::write_mesh_at(&p, &m, origin).unwrap();
    files.push(p);
    validate(&files);
}

#[test]
fn mesh_files_read_back_with_their_counts() {
    let vol = pss_core::synth::Spec::cube(pss_core::synth::Shape::Sphere, 28).sample();
    let m = pss_core::mesh::marching_cubes(&vol, 127.5);
    let ply = tmp("m.ply");
    pss_io::meshio::write_mesh(&ply, &m).unwrap();
    let mut f = std::fs::File::open(&ply).unwrap();
    let doc = Parser::<DefaultElement>::new().read_ply(&mut f).unwrap();
    assert_eq!(doc.payload["vertex"].len(), m.pos.len());
    assert_eq!(doc.payload["face"].len(), m.tri.len());
    let obj = tmp("m.obj");
    pss_io::meshio::write_mesh(&obj, &m).unwrap();
    let text = std::fs::read_to_string(&obj).unwrap();
    assert_eq!(
        text.lines().filter(|l| l.starts_with("f ")).count(),
        m.tri.len()
    );
    assert_eq!(
        text.lines().filter(|l| l.starts_with("v ")).count(),
        m.pos.len()
    );
    let glb = tmp("m.glb");
    pss_io::meshio::write_mesh(&glb, &m).unwrap();
    let (d, buffers, _) = gltf::import(&glb).unwrap();
    let prim = d.meshes().next().unwrap().primitives().next().unwrap();
    let r = prim.reader(|b| Some(&buffers[b.index()]));
    let idx: Vec<u32> = r.read_indices().unwrap().into_u32().collect();
    assert_eq!(idx, m.tri.iter().flatten().copied().collect::<Vec<_>>());
}

#[test]
fn instanced_discs_carry_one_transform_per_point() {
    let pts = points(100);
    let path = tmp("inst.gltf");
    write(
        &path,
        &pts,
        OutputFormat {
            gltf: GltfKind::Instanced,
            ..Default::default()
        },
    );
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(doc["extensionsUsed"][0], "EXT_mesh_gpu_instancing");
    // the splat material of the disc glb (glTF's default is a rough metal)
    let pbr = &doc["materials"][0]["pbrMetallicRoughness"];
    assert_eq!(
        (
            pbr["metallicFactor"].as_f64(),
            pbr["roughnessFactor"].as_f64()
        ),
        (Some(0.0), Some(0.8)),
        "{pbr}"
    );
    let inst = &doc["nodes"][0]["extensions"]["EXT_mesh_gpu_instancing"]["attributes"];
    let bin = std::fs::read(path.with_extension("bin")).unwrap();
    let read = |name: &str, comps: usize| -> Vec<f32> {
        let acc = &doc["accessors"][inst[name].as_u64().unwrap() as usize];
        assert_eq!(acc["count"].as_u64().unwrap() as usize, pts.len());
        let view = &doc["bufferViews"][acc["bufferView"].as_u64().unwrap() as usize];
        let off = view["byteOffset"].as_u64().unwrap() as usize;
        bin[off..off + 4 * comps * pts.len()]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    };
    let t = read("TRANSLATION", 3);
    let r = read("ROTATION", 4);
    let s = read("SCALE", 3);
    for i in 0..pts.len() {
        assert_eq!(&t[3 * i..3 * i + 3], &pts.pos[i]);
        assert_eq!(s[3 * i], pts.radius[i]);
        let q = [r[4 * i + 3], r[4 * i], r[4 * i + 1], r[4 * i + 2]];
        let z = rotate(q, [0.0, 0.0, 1.0]);
        let n = pts.nrm[i];
        assert!(
            z[0] * n[0] + z[1] * n[1] + z[2] * n[2] > 0.9999,
            "instance {i} faces {z:?}, not {n:?}"
        );
    }
}

/// 3DGS PLYs carry the 45 `f_rest_*` coefficients of SH degree 3 between
/// `f_dc` and `opacity` (the reference loader asserts `3 (d + 1)^2 - 3` of
/// them), fewer at lower degrees, and pss reads its own 3DGS back: the same
/// positions, the disc's normal and radius, the colour (issue 11; the radius
/// came back 0.7684 for 0.75 and the colour was lost).
#[test]
fn gaussian_splat_ply_has_sh_rest_and_reads_back() {
    let pts = points(200);
    for (degree, rest, ascii) in [(3u8, 45usize, false), (1, 9, true), (0, 0, false)] {
        let path = tmp(&format!("g{degree}.ply"));
        write(
            &path,
            &pts,
            OutputFormat {
                ply: PlyKind::Gaussian,
                sh_degree: degree,
                ascii,
                ..Default::default()
            },
        );
        let text = std::fs::read(&path).unwrap();
        let head = String::from_utf8_lossy(
            &text[..text.windows(10).position(|w| w == b"end_header").unwrap()],
        )
        .to_string();
        let props: Vec<&str> = head
            .lines()
            .filter_map(|l| l.strip_prefix("property float "))
            .collect();
        let want: Vec<String> = [
            "x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain((0..rest).map(|k| format!("f_rest_{k}")))
        .chain(
            [
                "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3",
            ]
            .iter()
            .map(|s| s.to_string()),
        )
        .collect();
        assert_eq!(props, want, "degree {degree}");
        let v = read_ply(&path);
        assert_eq!(v.len(), pts.len());
        for e in &v {
            for k in 0..rest {
                assert_eq!(fl(e, &format!("f_rest_{k}")), 0.0);
            }
        }
        let back = pss_io::cloud::read(&path).unwrap();
        assert_eq!(back.pos, pts.pos, "degree {degree}: positions");
        let (n, c, r) = (back.nrm.unwrap(), back.color.unwrap(), back.radius.unwrap());
        for i in 0..pts.len() {
            let d: f32 = (0..3).map(|a| n[i][a] * pts.nrm[i][a]).sum();
            assert!(
                d > 0.9999,
                "degree {degree} point {i}: normal {:?} vs {:?}",
                n[i],
                pts.nrm[i]
            );
            assert!(
                (r[i] / pts.radius[i] - 1.0).abs() < 1e-5,
                "radius {} vs {}",
                r[i],
                pts.radius[i]
            );
            assert_eq!(c[i], pts.color[i], "colour");
        }
    }
}
