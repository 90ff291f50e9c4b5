//! What the binary's test files share: running `pss`, scratch folders,
//! paths as arguments, stderr as text.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the binary with `args`.
pub fn pss(args: &[&str]) -> Output {
    pss_env(args, &[])
}

/// Runs the binary with `args` and extra environment variables.
pub fn pss_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pss"));
    c.args(args);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().unwrap()
}

/// Runs the binary with `args`, `input` on its standard input.
pub fn pss_stdin(args: &[&str], input: &[u8]) -> Output {
    use std::io::Write;
    let mut c = Command::new(env!("CARGO_BIN_EXE_pss"))
        .args(args)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut w = c.stdin.take().unwrap();
    let bytes = input.to_vec();
    // written from a thread: pss reads it all before writing its output
    let t = std::thread::spawn(move || {
        let _ = w.write_all(&bytes);
    });
    let o = c.wait_with_output().unwrap();
    t.join().unwrap();
    o
}

/// An empty scratch folder for one test.
pub fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pss-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// A refusal as every bad input gets one: exit 2, one line on stderr, and
/// no file at `out`; the line.
pub fn refusal(o: &Output, out: &Path) -> String {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(!out.exists(), "{} written: {e}", out.display());
    e
}

/// The positions of a `.glb` or a `.gltf` (+ its `.bin`) point or mesh
/// file, as the first primitive's POSITION accessor holds them (the file's
/// Z-up coordinates: the node rotates them), and the first node's rotation
/// and translation.
pub struct GltfPoints {
    pub pos: Vec<[f32; 3]>,
    pub rotation: Option<[f64; 4]>,
    pub translation: Option<[f64; 3]>,
}

/// Reads a glTF written by pss (uncompressed, one buffer): no glTF crate,
/// only the container, the JSON and the accessor's bytes.
pub fn gltf_points(path: &Path) -> GltfPoints {
    let bytes = std::fs::read(path).unwrap();
    let u32_at = |b: &[u8], o: usize| u32::from_le_bytes(b[o..o + 4].try_into().unwrap()) as usize;
    let (json, bin): (serde_json::Value, Vec<u8>) = if bytes.starts_with(b"glTF") {
        assert_eq!(u32_at(&bytes, 8), bytes.len(), "GLB length");
        let jl = u32_at(&bytes, 12);
        assert_eq!(&bytes[16..20], b"JSON");
        let json = serde_json::from_slice(&bytes[20..20 + jl]).unwrap();
        let at = 20 + jl;
        let bl = u32_at(&bytes, at);
        assert_eq!(&bytes[at + 4..at + 8], b"BIN\0");
        (json, bytes[at + 8..at + 8 + bl].to_vec())
    } else {
        let json: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        let uri = json["buffers"][0]["uri"].as_str().unwrap().to_string();
        let bin = std::fs::read(path.parent().unwrap().join(uri)).unwrap();
        (json, bin)
    };
    let n = |v: &serde_json::Value| v.as_u64().unwrap_or(0) as usize;
    let acc = &json["accessors"][n(&json["meshes"][0]["primitives"][0]["attributes"]["POSITION"])];
    assert_eq!(acc["componentType"], 5126, "float positions");
    assert_eq!(acc["type"], "VEC3");
    let view = &json["bufferViews"][n(&acc["bufferView"])];
    let stride = match n(&view["byteStride"]) {
        0 => 12,
        s => s,
    };
    let start = n(&view["byteOffset"]) + n(&acc["byteOffset"]);
    let f = |o: usize| f32::from_le_bytes(bin[o..o + 4].try_into().unwrap());
    let pos = (0..n(&acc["count"]))
        .map(|i| {
            let o = start + i * stride;
            [f(o), f(o + 4), f(o + 8)]
        })
        .collect();
    let node = &json["nodes"][0];
    let floats = |v: &serde_json::Value| -> Option<Vec<f64>> {
        v.as_array()
            .map(|a| a.iter().map(|x| x.as_f64().unwrap()).collect())
    };
    GltfPoints {
        pos,
        rotation: floats(&node["rotation"]).map(|r| [r[0], r[1], r[2], r[3]]),
        translation: floats(&node["translation"]).map(|t| [t[0], t[1], t[2]]),
    }
}

/// The positions of a binary surfel PLY as pss writes it (x y z first in
/// each 35-byte record).
pub fn surfel_positions(path: &Path) -> Vec<[f32; 3]> {
    let b = std::fs::read(path).unwrap();
    let head = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    b[head..]
        .chunks_exact(35)
        .map(|r| {
            let f = |o: usize| f32::from_le_bytes(r[o..o + 4].try_into().unwrap());
            [f(0), f(4), f(8)]
        })
        .collect()
}
