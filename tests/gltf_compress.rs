//! glTF `--compress` (KHR_mesh_quantization + EXT_meshopt_compression):
//! every compressed file, decoded here with the meshopt crate's decoders and
//! its node transforms applied, has the plain file's vertex, index and
//! instance counts, attributes and triangles (each kept in order and
//! winding; the triangle codec may start one at another corner), colours
//! and radii exactly, normals within `NORMAL_DEGREES`, and
//! its positions within half a quantization step (the plain file's longest
//! bounding-box side / 65535 / 2, per world coordinate); every one passes the
//! Khronos glTF-Validator, and three.js's GLTFLoader with its MeshoptDecoder
//! (the WebAssembly decoder a browser runs) loads the .glb files under Node
//! with the same counts and positions.

use pss_core::PointSet;
use pss_io::gltf::GltfKind;
use pss_io::sink::OutputFormat;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    pss_tests::tmp_file("compress", name)
}

/// A spiral of points on a sphere with varying radii and colours.
fn points(n: usize) -> PointSet {
    pss_tests::spiral_points(n)
}

/// Writes `pts` in two batches (as a bricked extraction streams them).
fn write(path: &Path, pts: &PointSet, kind: GltfKind, compress: bool, origin: [f64; 3]) {
    let f = OutputFormat {
        gltf: kind,
        gltf_compress: compress,
        ..Default::default()
    };
    let mut s = pss_io::sink::open_at(path, f, origin).unwrap();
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

/// A glTF file's JSON and its buffer 0 (the GLB's BIN chunk or the .bin).
struct Gltf {
    json: Value,
    bin: Vec<u8>,
}

fn read(path: &Path) -> Gltf {
    let d = std::fs::read(path).unwrap();
    if &d[0..4] == b"glTF" {
        let u32_at = |o: usize| u32::from_le_bytes(d[o..o + 4].try_into().unwrap()) as usize;
        let jl = u32_at(12);
        assert_eq!(&d[16..20], b"JSON");
        let json = serde_json::from_slice(&d[20..20 + jl]).unwrap();
        let bo = 20 + jl;
        let bl = u32_at(bo);
        assert_eq!(&d[bo + 4..bo + 8], b"BIN\0");
        Gltf {
            json,
            bin: d[bo + 8..bo + 8 + bl].to_vec(),
        }
    } else {
        let json: Value = serde_json::from_slice(&d).unwrap();
        let bin = std::fs::read(path.with_extension("bin")).unwrap();
        Gltf { json, bin }
    }
}

fn us(v: &Value) -> usize {
    v.as_u64().unwrap_or(0) as usize
}

/// Decodes `N`-byte elements with the meshopt crate's attribute decoder.
fn attrs<const S: usize>(src: &[u8], count: usize) -> Vec<u8>
where
    [u8; S]: bytemuck::Pod + Default,
{
    let v: Vec<[u8; S]> = meshopt::decode_vertex_buffer(src, count).unwrap();
    bytemuck::cast_slice(&v).to_vec()
}

impl Gltf {
    /// A buffer view's bytes as a loader sees them: decoded (and filtered)
    /// when it carries EXT_meshopt_compression, else read from buffer 0.
    fn view(&self, i: usize) -> (Vec<u8>, usize) {
        let v = &self.json["bufferViews"][i];
        let Some(e) = v["extensions"].get("EXT_meshopt_compression") else {
            assert_eq!(us(&v["buffer"]), 0);
            let o = us(&v["byteOffset"]);
            return (
                self.bin[o..o + us(&v["byteLength"])].to_vec(),
                us(&v["byteStride"]),
            );
        };
        assert_eq!(us(&e["buffer"]), 0, "compressed data in buffer 0");
        let fb = &self.json["buffers"][us(&v["buffer"])];
        assert_eq!(
            fb["extensions"]["EXT_meshopt_compression"]["fallback"],
            true
        );
        assert!(fb.get("uri").is_none());
        let o = us(&e["byteOffset"]);
        let src = &self.bin[o..o + us(&e["byteLength"])];
        let (count, stride) = (us(&e["count"]), us(&e["byteStride"]));
        assert_eq!(us(&v["byteLength"]), count * stride);
        let mut out = match e["mode"].as_str().unwrap() {
            "ATTRIBUTES" => {
                assert!(stride.is_multiple_of(4));
                assert_eq!(
                    src[0], 0xa0,
                    "EXT_meshopt_compression's bitstream version 0"
                );
                match stride {
                    4 => attrs::<4>(src, count),
                    8 => attrs::<8>(src, count),
                    12 => attrs::<12>(src, count),
                    16 => attrs::<16>(src, count),
                    s => panic!("stride {s}"),
                }
            }
            "TRIANGLES" => {
                assert_eq!(src[0], 0xe1);
                if stride == 2 {
                    let v: Vec<u16> = meshopt::decode_index_buffer(src, count).unwrap();
                    bytemuck::cast_slice(&v).to_vec()
                } else {
                    let v: Vec<u32> = meshopt::decode_index_buffer(src, count).unwrap();
                    bytemuck::cast_slice(&v).to_vec()
                }
            }
            m => panic!("mode {m}"),
        };
        match e["filter"].as_str().unwrap_or("NONE") {
            "NONE" => {}
            "OCTAHEDRAL" if stride == 4 => {
                meshopt::decode_filter_oct::<i8>(bytemuck::cast_slice_mut(&mut out))
            }
            "OCTAHEDRAL" if stride == 8 => {
                meshopt::decode_filter_oct::<i16>(bytemuck::cast_slice_mut(&mut out))
            }
            "QUATERNION" => meshopt::decode_filter_quat(bytemuck::cast_slice_mut(&mut out)),
            f => panic!("filter {f} at stride {stride}"),
        }
        (out, stride)
    }

    /// An accessor's elements as f64, normalized integers mapped as glTF
    /// maps them.
    fn accessor(&self, i: usize) -> Vec<Vec<f64>> {
        let a = &self.json["accessors"][i];
        let (bytes, stride) = self.view(us(&a["bufferView"]));
        let comps = match a["type"].as_str().unwrap() {
            "SCALAR" => 1,
            "VEC3" => 3,
            "VEC4" => 4,
            t => panic!("{t}"),
        };
        let ct = us(&a["componentType"]);
        let size = match ct {
            5120 | 5121 => 1,
            5122 | 5123 => 2,
            _ => 4,
        };
        let stride = if stride == 0 { size * comps } else { stride };
        let norm = a["normalized"].as_bool().unwrap_or(false);
        let at = |o: usize| -> f64 {
            let b = &bytes[o..o + size];
            match (ct, norm) {
                (5120, true) => (b[0] as i8 as f64 / 127.0).max(-1.0),
                (5121, true) => b[0] as f64 / 255.0,
                (5122, n) => {
                    let v = i16::from_le_bytes([b[0], b[1]]) as f64;
                    if n {
                        (v / 32767.0).max(-1.0)
                    } else {
                        v
                    }
                }
                (5123, n) => {
                    let v = u16::from_le_bytes([b[0], b[1]]) as f64;
                    if n {
                        v / 65535.0
                    } else {
                        v
                    }
                }
                (5125, false) => u32::from_le_bytes(b.try_into().unwrap()) as f64,
                (5126, false) => f32::from_le_bytes(b.try_into().unwrap()) as f64,
                c => panic!("component type {c:?}"),
            }
        };
        let o = us(&a["byteOffset"]);
        (0..us(&a["count"]))
            .map(|e| (0..comps).map(|c| at(o + e * stride + c * size)).collect())
            .collect()
    }

    /// The node that holds the mesh, and its world matrix (TRS of it and
    /// its parents, in f64).
    fn mesh_node(&self) -> (Value, glam::DMat4) {
        let nodes = self.json["nodes"].as_array().unwrap();
        let parent = |i: usize| {
            nodes.iter().position(|n| {
                n["children"]
                    .as_array()
                    .is_some_and(|c| c.iter().any(|c| us(c) == i))
            })
        };
        let trs = |n: &Value| {
            let f = |k: &str, d: &[f64]| -> Vec<f64> {
                n[k].as_array()
                    .map(|a| a.iter().map(|v| v.as_f64().unwrap()).collect())
                    .unwrap_or(d.to_vec())
            };
            let (t, r, s) = (
                f("translation", &[0.0; 3]),
                f("rotation", &[0.0, 0.0, 0.0, 1.0]),
                f("scale", &[1.0; 3]),
            );
            glam::DMat4::from_scale_rotation_translation(
                glam::DVec3::new(s[0], s[1], s[2]),
                glam::DQuat::from_xyzw(r[0], r[1], r[2], r[3]),
                glam::DVec3::new(t[0], t[1], t[2]),
            )
        };
        let mut i = nodes.iter().position(|n| n.get("mesh").is_some()).unwrap();
        let node = nodes[i].clone();
        let mut m = trs(&nodes[i]);
        while let Some(p) = parent(i) {
            m = trs(&nodes[p]) * m;
            i = p;
        }
        (node, m)
    }

    fn primitive(&self) -> &Value {
        &self.json["meshes"][0]["primitives"][0]
    }
}

fn world(m: &glam::DMat4, p: &[f64]) -> glam::DVec3 {
    m.transform_point3(glam::DVec3::new(p[0], p[1], p[2]))
}

fn world_normal(m: &glam::DMat4, n: &[f64]) -> glam::DVec3 {
    let nm = glam::DMat3::from_mat4(*m).inverse().transpose();
    (nm * glam::DVec3::new(n[0], n[1], n[2])).normalize()
}

/// What the comparison found: the largest position error (world units),
/// the bound it must stay within, the largest normal and rotation errors
/// (degrees), and the file sizes.
#[derive(Debug, Default)]
struct Found {
    pos: f64,
    bound: f64,
    normal_deg: f64,
    rotation_deg: f64,
    /// A mesh's packed vertex k is the plain file's vertex `perm[k]`.
    perm: Option<Vec<usize>>,
}

/// Compares a compressed file with the plain one, attribute by attribute.
fn compare(plain: &Path, packed: &Path) -> Found {
    let (a, b) = (read(plain), read(packed));
    // EXT_meshopt_compression always, KHR_mesh_quantization where
    // positions are quantized (not for the instanced disc, kept in float)
    let required = |e: &str| {
        b.json["extensionsRequired"]
            .as_array()
            .unwrap()
            .iter()
            .any(|x| x == e)
    };
    assert!(required("EXT_meshopt_compression"));
    let instanced = b.json["extensionsUsed"]
        .as_array()
        .unwrap()
        .iter()
        .any(|x| x == "EXT_mesh_gpu_instancing");
    assert_eq!(required("KHR_mesh_quantization"), !instanced);
    let (pa, pb) = (a.primitive(), b.primitive());
    assert_eq!(pa["mode"], pb["mode"]);
    let names = |p: &Value| -> Vec<String> {
        let mut v: Vec<String> = p["attributes"]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect();
        v.sort();
        v
    };
    assert_eq!(names(pa), names(pb), "the same attributes");
    let (na, ma) = a.mesh_node();
    let (nb, mb) = b.mesh_node();
    // a compressed mesh is written in another vertex order (the vertex
    // cache's): packed vertex k is plain vertex perm[k], the one at its
    // position (within the quantization's half step), a bijection
    let perm: Option<Vec<usize>> = pa.get("indices").map(|_| {
        let acc = &a.json["accessors"][us(&pa["attributes"]["POSITION"])];
        let side = (0..3)
            .map(|c| acc["max"][c].as_f64().unwrap() - acc["min"][c].as_f64().unwrap())
            .fold(0.0, f64::max);
        let bound = side / 65535.0 / 2.0 * (1.0 + 1e-5);
        let wa: Vec<glam::DVec3> = a
            .accessor(us(&pa["attributes"]["POSITION"]))
            .iter()
            .map(|p| world(&ma, p))
            .collect();
        let wb: Vec<glam::DVec3> = b
            .accessor(us(&pb["attributes"]["POSITION"]))
            .iter()
            .map(|p| world(&mb, p))
            .collect();
        assert_eq!(wa.len(), wb.len(), "the same vertex count");
        let mut by_x: Vec<usize> = (0..wa.len()).collect();
        by_x.sort_by(|&i, &j| wa[i].x.total_cmp(&wa[j].x));
        let mut taken = vec![false; wa.len()];
        let perm: Vec<usize> = wb
            .iter()
            .enumerate()
            .map(|(k, q)| {
                let from = by_x.partition_point(|&i| wa[i].x < q.x - bound);
                let near: Vec<usize> = by_x[from..]
                    .iter()
                    .take_while(|&&i| wa[i].x <= q.x + bound)
                    .copied()
                    .filter(|&i| (wa[i] - *q).abs().max_element() <= bound)
                    .collect();
                assert_eq!(
                    near.len(),
                    1,
                    "packed vertex {k}: {} plain ones at it",
                    near.len()
                );
                assert!(!taken[near[0]], "plain vertex {} twice", near[0]);
                taken[near[0]] = true;
                near[0]
            })
            .collect();
        perm
    });
    let mut found = Found {
        perm: perm.clone(),
        ..Default::default()
    };
    for name in names(pa) {
        let va = a.accessor(us(&pa["attributes"][&name]));
        let mut vb = b.accessor(us(&pb["attributes"][&name]));
        assert_eq!(va.len(), vb.len(), "{name}: the same count");
        if let Some(perm) = &perm {
            let mut plain_order = vb.clone();
            for (k, v) in vb.into_iter().enumerate() {
                plain_order[perm[k]] = v;
            }
            vb = plain_order;
        }
        match name.as_str() {
            "POSITION" if na.get("extensions").is_none() => {
                // the bound from the plain file's box: half a step of its
                // longest side over 65535, per world coordinate
                let acc = &a.json["accessors"][us(&pa["attributes"]["POSITION"])];
                let side = (0..3)
                    .map(|c| acc["max"][c].as_f64().unwrap() - acc["min"][c].as_f64().unwrap())
                    .fold(0.0, f64::max);
                let bound = side / 65535.0 / 2.0 * (1.0 + 1e-5);
                found.bound = bound;
                for (i, (p, q)) in va.iter().zip(&vb).enumerate() {
                    let d = world(&ma, p) - world(&mb, q);
                    let e = d.abs().max_element();
                    assert!(e <= bound, "vertex {i}: {e} > {bound} ({p:?} / {q:?})");
                    found.pos = found.pos.max(e);
                }
            }
            "NORMAL" if na.get("extensions").is_none() => {
                for (i, (p, q)) in va.iter().zip(&vb).enumerate() {
                    let c = world_normal(&ma, p).dot(world_normal(&mb, q)).min(1.0);
                    let deg = c.acos().to_degrees();
                    assert!(
                        deg < pss_io::gltf::NORMAL_DEGREES,
                        "normal {i}: {deg} degrees"
                    );
                    found.normal_deg = found.normal_deg.max(deg);
                }
            }
            _ => assert_eq!(va, vb, "{name}: exact"),
        }
    }
    if let Some(perm) = &perm {
        // the same triangles, each with its winding (the codec may start
        // one at another corner, the vertex cache reorders them): the sets
        // compared in the plain file's vertex numbers
        let tris = |g: &Gltf, p: &Value, map: &dyn Fn(u64) -> u64| -> Vec<[u64; 3]> {
            let i: Vec<u64> = g
                .accessor(us(&p["indices"]))
                .iter()
                .map(|v| map(v[0] as u64))
                .collect();
            let mut t: Vec<[u64; 3]> = i
                .chunks_exact(3)
                .map(|t| {
                    let k = (0..3).min_by_key(|&k| t[k]).unwrap();
                    [t[k], t[(k + 1) % 3], t[(k + 2) % 3]]
                })
                .collect();
            t.sort_unstable();
            t
        };
        let ta = tris(&a, pa, &|v| v);
        let tb = tris(&b, pb, &|v| perm[v as usize] as u64);
        assert_eq!(ta.len(), tb.len(), "triangles");
        if let Some(k) = (0..ta.len()).find(|&k| ta[k] != tb[k]) {
            panic!("triangle {k}: {:?} / {:?}", ta[k], tb[k]);
        }
    }
    // instances: translation, scale, colour exact, rotations close
    if let Some(ia) = na["extensions"].get("EXT_mesh_gpu_instancing") {
        assert_eq!(ma, mb, "the same node");
        let ib = &nb["extensions"]["EXT_mesh_gpu_instancing"];
        for (k, v) in ia["attributes"].as_object().unwrap() {
            let va = a.accessor(us(v));
            let vb = b.accessor(us(&ib["attributes"][k]));
            assert_eq!(va.len(), vb.len(), "{k}");
            if k == "ROTATION" {
                for (i, (p, q)) in va.iter().zip(&vb).enumerate() {
                    let (p, q) = (
                        glam::DQuat::from_xyzw(p[0], p[1], p[2], p[3]),
                        glam::DQuat::from_xyzw(q[0], q[1], q[2], q[3]).normalize(),
                    );
                    let deg = 2.0 * p.dot(q).abs().min(1.0).acos().to_degrees();
                    assert!(deg < 0.1, "rotation {i}: {deg} degrees");
                    found.rotation_deg = found.rotation_deg.max(deg);
                }
            } else {
                assert_eq!(va, vb, "{k}: exact");
            }
        }
    }
    found
}

/// The plain and compressed files this test writes, named by what they are.
fn cases() -> Vec<(String, PathBuf, PathBuf)> {
    let pts = points(1001);
    let mut out = Vec::new();
    let utm = [500000.142, 4100000.44, 12.774];
    for (kind, tag) in [
        (GltfKind::Points, "points"),
        (GltfKind::Discs, "discs"),
        (GltfKind::Instanced, "instanced"),
    ] {
        for (origin, o) in [([0.0; 3], ""), (utm, "_utm")] {
            let plain = tmp(&format!("{tag}{o}.glb"));
            write(&plain, &pts, kind, false, origin);
            for ext in ["glb", "gltf"] {
                let packed = tmp(&format!("{tag}{o}_c.{ext}"));
                write(&packed, &pts, kind, true, origin);
                out.push((format!("{tag}{o}.{ext}"), plain.clone(), packed));
            }
        }
    }
    // an extraction (a torus on the CPU reference) and a marching-cubes mesh
    let vol = pss_core::synth::Spec::cube(pss_core::synth::Shape::Torus, 32).sample();
    let e = pss::extract(
        &vol,
        &pss::ExtractOptions::iso(127.5),
        &pss::Backend::Cpu,
        &|_, _, _| {},
    )
    .unwrap();
    let plain = tmp("extract.glb");
    write(&plain, &e.points, GltfKind::Points, false, [0.0; 3]);
    let packed = tmp("extract_c.glb");
    write(&packed, &e.points, GltfKind::Points, true, [0.0; 3]);
    out.push(("extract.glb".into(), plain, packed));
    let m = pss_core::mesh::marching_cubes(&vol, 127.5);
    for (origin, o) in [([0.0; 3], ""), (utm, "_utm")] {
        let plain = tmp(&format!("mc{o}.glb"));
        pss_io::meshio::write_mesh_at(&plain, &m, origin).unwrap();
        for ext in ["glb", "gltf"] {
            let packed = tmp(&format!("mc{o}_c.{ext}"));
            pss_io::meshio::write_mesh_with(&packed, &m, origin, true).unwrap();
            out.push((format!("mc{o}.{ext}"), plain.clone(), packed));
        }
    }
    out
}

#[test]
fn compressed_files_decode_to_the_plain_ones_within_the_bound() {
    for (name, plain, packed) in cases() {
        let f = compare(&plain, &packed);
        let size = |p: &Path| {
            let bin = p.extension().is_some_and(|e| e == "gltf");
            std::fs::metadata(p).unwrap().len()
                + if bin {
                    std::fs::metadata(p.with_extension("bin")).unwrap().len()
                } else {
                    0
                }
        };
        eprintln!("{name}: {} -> {} bytes; {f:?}", size(&plain), size(&packed));
        assert!(size(&packed) < size(&plain), "{name}: smaller");
    }
}

/// The regression this bound guards: positions dequantized by the child
/// node must not lose the metres of a UTM origin to f32 (the origin stays
/// in the parent's integer translation, the box corner in the child's).
#[test]
fn compressed_positions_keep_their_precision_far_from_the_origin() {
    let pts = points(300);
    let utm = [500000.142, 4100000.44, 12.774];
    let (plain, packed) = (tmp("far.glb"), tmp("far_c.glb"));
    write(&plain, &pts, GltfKind::Points, false, utm);
    write(&packed, &pts, GltfKind::Points, true, utm);
    let f = compare(&plain, &packed);
    // the spiral spans 6 units: half a step is 4.6e-5
    assert!(f.bound < 5e-5 && f.pos <= f.bound, "{f:?}");
    let b = read(&packed);
    let (node, _) = b.mesh_node();
    let t = node["translation"].as_array().unwrap();
    assert!(t.iter().all(|v| v.as_f64().unwrap().abs() < 10.0), "{t:?}");
}

/// The Khronos glTF-Validator finds no error and no warning in the files.
fn validate(files: &[PathBuf]) {
    for r in pss_tests::gltf_validator(files) {
        assert_eq!(r["errors"], 0, "{r}");
        assert_eq!(r["warnings"], 0, "{r}");
    }
}

/// The validator checks KHR_mesh_quantization's accessor types and the
/// document; it does not know EXT_meshopt_compression (2.0.0-dev.3.10 says
/// so as an info), so the decoding is checked above and by three.js below.
#[test]
fn compressed_files_pass_the_khronos_validator() {
    let files: Vec<PathBuf> = cases().into_iter().map(|c| c.2).collect();
    validate(&files);
}

#[test]
fn three_js_loads_compressed_glb_with_its_meshopt_decoder() {
    let tool = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/gltf-validator");
    assert!(
        tool.join("node_modules/three").exists(),
        "three.js is not installed: run scripts/ensure-deps (scripts/test does)"
    );
    for (name, plain, packed) in cases() {
        if !name.ends_with(".glb") {
            continue;
        }
        // (a mesh's vertices in the packed file's order)
        let perm = compare(&plain, &packed).perm;
        let a = read(&plain);
        let pa = a.primitive();
        let verts = us(&a.json["accessors"][us(&pa["attributes"]["POSITION"])]["count"]);
        let indices = pa
            .get("indices")
            .map_or(0, |i| us(&a.json["accessors"][us(i)]["count"]));
        let (node, m) = a.mesh_node();
        let inst = node["extensions"].get("EXT_mesh_gpu_instancing");
        let (n, expect): (usize, Box<dyn Fn(usize) -> glam::DVec3>) = match inst {
            Some(ia) => {
                let t = a.accessor(us(&ia["attributes"]["TRANSLATION"]));
                (t.len(), Box::new(move |i| world(&m, &t[i])))
            }
            None => {
                let p = a.accessor(us(&pa["attributes"]["POSITION"]));
                (
                    p.len(),
                    Box::new(move |i| world(&m, &p[perm.as_ref().map_or(i, |q| q[i])])),
                )
            }
        };
        let picks = [0, n / 3, n - 1];
        let out = std::process::Command::new("node")
            .arg(tool.join("three_load.mjs"))
            .arg(&packed)
            .args(picks.map(|i| i.to_string()))
            .output()
            .expect("node must be installed (scripts/ensure-deps installs it)");
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let r: Value = serde_json::from_slice(&out.stdout).unwrap();
        let objs = r["objects"].as_array().unwrap();
        assert_eq!(objs.len(), 1, "{name}: {r}");
        let o = &objs[0];
        let (ty, bound) = match (inst, pa["mode"].as_u64()) {
            (Some(_), _) => ("InstancedMesh", 1e-9),
            (None, Some(0)) => ("Points", f64::NAN),
            (None, _) => ("Mesh", f64::NAN),
        };
        assert_eq!(o["type"], ty, "{name}");
        let bound = if bound.is_nan() {
            let acc = &a.json["accessors"][us(&pa["attributes"]["POSITION"])];
            let side = (0..3)
                .map(|c| acc["max"][c].as_f64().unwrap() - acc["min"][c].as_f64().unwrap())
                .fold(0.0, f64::max);
            side / 65535.0 / 2.0 * (1.0 + 1e-5)
        } else {
            bound * (1.0 + m.w_axis.truncate().abs().max_element())
        };
        if inst.is_some() {
            assert_eq!(us(&o["instances"]), n, "{name}");
            assert_eq!(us(&o["vertices"]), pss_io::gltf::DISC_SIDES + 1, "{name}");
        } else {
            assert_eq!(us(&o["vertices"]), verts, "{name}");
            assert_eq!(us(&o["indices"]), indices, "{name}");
        }
        for at in o["at"].as_array().unwrap() {
            let i = us(&at[0]);
            let got = glam::DVec3::new(
                at[1].as_f64().unwrap(),
                at[2].as_f64().unwrap(),
                at[3].as_f64().unwrap(),
            );
            let e = (got - expect(i)).abs().max_element();
            assert!(e <= bound, "{name}: vertex {i}: {e} > {bound}");
        }
    }
}

/// Two copies of the spiral 10^5 units apart: 16 bits over that box are
/// steps of 1.5 units, which would put many of the spiral's points (0.02
/// apart) on one; the positions stay float instead (within float32 of the
/// plain file's, not half a step).
#[test]
fn compressed_positions_never_merge_points_of_parts_far_apart() {
    let mut pts = points(1001);
    let far = pts.clone();
    for p in &far.pos {
        pts.pos.push([p[0] + 1.0e5, p[1], p[2]]);
    }
    pts.nrm.extend(&far.nrm);
    pts.radius.extend(&far.radius);
    pts.quality.extend(&far.quality);
    pts.color.extend(&far.color);
    let (plain, packed) = (tmp("apart.glb"), tmp("apart_c.glb"));
    write(&plain, &pts, GltfKind::Points, false, [0.0; 3]);
    write(&packed, &pts, GltfKind::Points, true, [0.0; 3]);
    let f = compare(&plain, &packed);
    assert!(f.bound > 0.5, "the step is coarse: {f:?}");
    assert!(
        f.pos < 0.02,
        "positions within float32 of the plain ones: {f:?}"
    );
    validate(&[packed]);
}
