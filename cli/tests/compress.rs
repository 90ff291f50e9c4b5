//! `--compress` end to end: every command that writes glTF (extract,
//! project, convert, mesh) takes it and writes files that require
//! EXT_meshopt_compression and KHR_mesh_quantization; a command whose
//! outputs hold no .glb or .gltf refuses it (exit 2, one line, nothing
//! written). The files' contents are checked in tests/gltf_compress.rs.

mod common;
use common::*;
use std::path::{Path, PathBuf};

fn synth(d: &Path, name: &str, size: &str) -> PathBuf {
    let p = d.join(name);
    let o = pss(&["synth", "sphere", "-o", s(&p), "--size", size]);
    assert!(o.status.success(), "{}", stderr(&o));
    p
}

fn refused(args: &[&str]) {
    let o = pss(args);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
    assert_eq!(
        e.trim_end().lines().count(),
        1,
        "{args:?}: one line, got {e}"
    );
    assert!(
        e.contains("--compress") && e.contains("no output is a .glb"),
        "{e}"
    );
}

/// The JSON of a .glb or .gltf.
fn json(p: &Path) -> serde_json::Value {
    let d = std::fs::read(p).unwrap();
    if &d[0..4] == b"glTF" {
        let n = u32::from_le_bytes(d[12..16].try_into().unwrap()) as usize;
        serde_json::from_slice(&d[20..20 + n]).unwrap()
    } else {
        serde_json::from_slice(&d).unwrap()
    }
}

fn compressed(p: &Path) -> bool {
    let r = &json(p)["extensionsRequired"];
    ["EXT_meshopt_compression", "KHR_mesh_quantization"]
        .iter()
        .all(|e| r.as_array().is_some_and(|a| a.iter().any(|x| x == e)))
}

#[test]
fn compress_without_a_gltf_output_is_refused() {
    let d = dir("compress-refused");
    let nrrd = synth(&d, "s.nrrd", "16");
    let (ply, xyz, obj) = (d.join("a.ply"), d.join("a.xyz"), d.join("m.obj"));
    let cpu = ["--backend", "cpu"];
    refused(
        &[
            &[
                "extract",
                s(&nrrd),
                "--iso",
                "127.5",
                "-o",
                s(&ply),
                "--compress",
            ][..],
            &cpu,
        ]
        .concat(),
    );
    assert!(!ply.exists());
    // a cloud to project and convert
    let o = pss(&[
        &["extract", s(&nrrd), "--iso", "127.5", "-o", s(&ply)][..],
        &cpu,
    ]
    .concat());
    assert!(o.status.success(), "{}", stderr(&o));
    refused(&["convert", s(&ply), "-o", s(&xyz), "--compress"]);
    refused(&[&["project", s(&ply), "-o", s(&xyz), "--compress"][..], &cpu].concat());
    refused(
        &[
            &[
                "mesh",
                s(&nrrd),
                "--iso",
                "127.5",
                "-o",
                s(&obj),
                "--compress",
            ][..],
            &cpu,
        ]
        .concat(),
    );
    assert!(!xyz.exists() && !obj.exists());
}

#[test]
fn every_command_that_writes_gltf_compresses_it() {
    let d = dir("compress");
    let nrrd = synth(&d, "s.nrrd", "24");
    let cpu = ["--backend", "cpu"];
    let (glb, ply) = (d.join("e.glb"), d.join("e.ply"));
    // a glTF output beside a PLY one: the PLY as without the flag
    let o = pss(&[
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127.5",
            "-o",
            s(&glb),
            "-o",
            s(&ply),
            "--splats",
            "discs",
            "--compress",
        ][..],
        &cpu,
    ]
    .concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(compressed(&glb));
    let plain = d.join("plain.ply");
    let o = pss(&[
        &["extract", s(&nrrd), "--iso", "127.5", "-o", s(&plain)][..],
        &cpu,
    ]
    .concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(&ply).unwrap(), std::fs::read(&plain).unwrap());
    let p = d.join("p.glb");
    let o = pss(&[&["project", s(&ply), "-o", s(&p), "--compress"][..], &cpu].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(compressed(&p));
    let c = d.join("c.gltf");
    let o = pss(&["convert", s(&ply), "-o", s(&c), "--compress"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(compressed(&c) && d.join("c.bin").exists());
    let m = d.join("m.glb");
    let o = pss(&[
        &[
            "mesh",
            s(&nrrd),
            "--iso",
            "127.5",
            "-o",
            s(&m),
            "--compress",
        ][..],
        &cpu,
    ]
    .concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(compressed(&m));
    let plain_m = d.join("m_plain.glb");
    let o = pss(&[
        &["mesh", s(&nrrd), "--iso", "127.5", "-o", s(&plain_m)][..],
        &cpu,
    ]
    .concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!compressed(&plain_m));
    let size = |p: &Path| std::fs::metadata(p).unwrap().len();
    assert!(
        size(&m) * 2 < size(&plain_m),
        "{} / {}",
        size(&m),
        size(&plain_m)
    );
}
