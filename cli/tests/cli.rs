//! The `pss` binary end to end: outputs, statistics, exit codes, and that bad
//! input leaves one line on stderr, exit code 2 and no output file.

mod common;
use common::*;
use std::path::Path;

/// Runs, expects exit code 2, one stderr line naming `file`, and no `out`.
fn bad(args: &[&str], file: &str, phrase: &str, out: &Path) {
    let o = pss(args);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: exit code, stderr {e}");
    assert_eq!(
        e.trim_end().lines().count(),
        1,
        "{args:?}: one line, got {e}"
    );
    assert!(
        e.contains(file) && e.contains(phrase),
        "{args:?}: {e:?} should name {file:?} and say {phrase:?}"
    );
    assert!(!e.contains("panicked"), "{e}");
    assert!(!out.exists(), "{args:?}: left an output file");
}

#[test]
fn synth_then_extract_to_ply_and_glb_with_stats() {
    let d = dir("demo");
    let vol = d.join("sphere.nrrd");
    let o = pss(&[
        "synth",
        "sphere",
        "-o",
        s(&vol),
        "--size",
        "40",
        "--noise",
        "0.05",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for (out, backend) in [("s.ply", "cpu"), ("s.glb", "opencl"), ("s.gltf", "auto")] {
        let out = d.join(out);
        let stats = d.join("stats.json");
        let o = pss(&[
            "extract",
            s(&vol),
            "--iso",
            "127.5",
            "-o",
            s(&out),
            "--backend",
            backend,
            "--stats",
            s(&stats),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let st: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
        let n = st["output_points"].as_u64().unwrap();
        assert!(n > 1000, "{st}");
        assert_eq!(
            st["candidates"].as_u64().unwrap(),
            n + st["dropped"].as_u64().unwrap()
        );
        for k in ["read", "weights", "predictor", "corrector", "write"] {
            assert!(st["seconds"][k].as_f64().unwrap() >= 0.0, "{k}");
        }
        assert_eq!(
            st["backend"],
            if backend == "cpu" { "cpu" } else { "opencl" }
        );
        if out.extension().unwrap() == "ply" {
            let bytes = std::fs::read(&out).unwrap();
            let head = bytes
                .windows(11)
                .position(|w| w == b"end_header\n")
                .unwrap()
                + 11;
            assert_eq!(
                bytes.len() - head,
                n as usize * 35,
                "7 floats, 3 bytes, 1 float per vertex"
            );
            for rec in bytes[head..].chunks_exact(35) {
                let f = |o: usize| f32::from_le_bytes(rec[o..o + 4].try_into().unwrap());
                let floats = [0, 4, 8, 12, 16, 20, 24, 31].map(f);
                assert!(
                    floats.iter().all(|f| f.is_finite()),
                    "no NaN or Inf in the output"
                );
            }
        }
    }
}

#[test]
fn bad_input_exits_2_with_one_line_and_no_output() {
    let d = dir("bad");
    let out = d.join("out.ply");
    let o = |p: &Path| s(p).to_string();
    // missing file
    let missing = d.join("missing.nrrd");
    bad(
        &["extract", &o(&missing), "--iso", "1", "-o", &o(&out)],
        "missing.nrrd",
        "no such file",
        &out,
    );
    // truncated NRRD
    let vol = d.join("v.nrrd");
    assert!(pss(&["synth", "torus", "-o", &o(&vol), "--size", "24"])
        .status
        .success());
    let gz = std::fs::read(&vol).unwrap();
    let cut = d.join("cut.nrrd");
    std::fs::write(&cut, &gz[..gz.len() - 40]).unwrap();
    bad(
        &["extract", &o(&cut), "--iso", "100", "-o", &o(&out)],
        "cut.nrrd",
        "ends early",
        &out,
    );
    // iso-value outside the range
    bad(
        &["extract", &o(&vol), "--iso", "300", "-o", &o(&out)],
        "v.nrrd",
        "not strictly inside the data range [0, ",
        &out,
    );
    // no candidates
    bad(
        &[
            "extract",
            &o(&vol),
            "--iso",
            "127.5",
            "--tau",
            "1e-6",
            "-o",
            &o(&out),
        ],
        "v.nrrd",
        "no candidate",
        &out,
    );
    // unknown output format
    let txt = d.join("out.txt");
    bad(
        &["extract", &o(&vol), "--iso", "100", "-o", &o(&txt)],
        "out.txt",
        "must end in",
        &txt,
    );
    // header that disagrees with the data
    let lie = d.join("lie.nrrd");
    std::fs::write(
        &lie,
        b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 10 10 10\nencoding: raw\n\n0123456789",
    )
    .unwrap();
    bad(
        &["extract", &o(&lie), "--iso", "1", "-o", &o(&out)],
        "lie.nrrd",
        "truncated",
        &out,
    );
    // a raw file without dims
    let raw = d.join("mystery.raw");
    std::fs::write(&raw, [0u8; 64]).unwrap();
    bad(&["info", &o(&raw)], "mystery.raw", "unknown format", &out);
}

#[test]
fn nan_voxels_are_missing_and_counted() {
    let d = dir("nan");
    let n = 24usize;
    let mut body = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let r = ((i as f32 - 11.5).powi(2)
                    + (j as f32 - 11.5).powi(2)
                    + (k as f32 - 11.5).powi(2))
                .sqrt();
                let v = if i == 3 && j % 2 == 0 {
                    f32::NAN
                } else {
                    100.0 * (1.0 - ((r - 7.0) / 2.0).tanh())
                };
                body.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    let vol = d.join(format!("ball_{n}x{n}x{n}_f32.raw"));
    std::fs::write(&vol, &body).unwrap();
    let out = d.join("ball.ply");
    let stats = d.join("st.json");
    let o = pss(&[
        "extract",
        s(&vol),
        "--iso",
        "100",
        "-o",
        s(&out),
        "--stats",
        s(&stats),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!("{} NaN", n * n / 2)),
        "{}",
        stderr(&o)
    );
    let st: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!(st["missing_voxels"].as_u64().unwrap() as usize, n * n / 2);
}

/// `pss devices`: one line per device, `[i] platform | name | version | N
/// compute units | G MiB global, A MiB max allocation`, the first of which
/// `--device` picks by a piece of its name; without a platform, exit 0 and
/// one line saying so.
#[test]
fn devices_lists_each_device_or_says_none() {
    let o = pss(&["devices"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(!lines.is_empty());
    let mut first = None;
    if !lines[0].starts_with("no OpenCL platform found") {
        for (i, l) in lines.iter().enumerate() {
            let rest = l
                .strip_prefix(&format!("[{i}] "))
                .unwrap_or_else(|| panic!("line {i} is not numbered [{i}]: {l}"));
            let f: Vec<&str> = rest.split(" | ").collect();
            assert_eq!(f.len(), 5, "{l}");
            assert!(f[..3].iter().all(|s| !s.trim().is_empty()), "{l}");
            let units: u32 = f[3]
                .strip_suffix(" compute units")
                .unwrap()
                .parse()
                .unwrap();
            assert!(units >= 1, "{l}");
            let mem = f[4]
                .strip_suffix(" MiB max allocation")
                .and_then(|m| m.split_once(" MiB global, "))
                .unwrap_or_else(|| panic!("{l}"));
            let (global, alloc): (u64, u64) = (mem.0.parse().unwrap(), mem.1.parse().unwrap());
            assert!(alloc >= 1 && alloc <= global, "{l}");
            first.get_or_insert((f[0].to_string(), f[1].to_string()));
        }
    }
    if let Some((platform, name)) = first {
        // a piece of the name chooses that device, and the run says so
        let d = dir("devices");
        let vol = d.join("s.nrrd");
        assert!(pss(&["synth", "sphere", "-o", s(&vol), "--size", "16"])
            .status
            .success());
        let (out, st) = (d.join("s.ply"), d.join("s.json"));
        let piece = &name[..name.len().min(8)];
        let o = pss(&[
            "extract",
            s(&vol),
            "--iso",
            "127.5",
            "-o",
            s(&out),
            "--device",
            piece,
            "--stats",
            s(&st),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let st: serde_json::Value = serde_json::from_slice(&std::fs::read(&st).unwrap()).unwrap();
        assert_eq!(st["backend"], "opencl");
        assert_eq!(st["device"], format!("{platform} / {name}"), "{st}");
    }
    // no platform: exit 0, one line that says so (an empty ICD vendors folder)
    let empty = dir("devices-none");
    let o = pss_env(
        &["devices"],
        &[
            ("OCL_ICD_VENDORS", s(&empty)),
            ("OPENCL_VENDOR_PATH", s(&empty)),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        String::from_utf8_lossy(&o.stdout),
        "no OpenCL platform found (install pocl-opencl-icd, or a GPU driver's OpenCL ICD)\n"
    );
}

#[test]
fn project_a_cloud_and_refuse_bad_ones() {
    let d = dir("project");
    let xyz = d.join("sphere.xyz");
    let mut text = String::new();
    let n = 3000;
    for i in 0..n {
        let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let r = (1.0 - y * y).sqrt();
        let t = 2.399963 * i as f64;
        text.push_str(&format!("{} {} {}\n", r * t.cos(), y, r * t.sin()));
    }
    text.push_str("nan 0 0\n");
    std::fs::write(&xyz, text).unwrap();
    let out = d.join("p.glb");
    let stats = d.join("p.json");
    let o = pss(&["project", s(&xyz), "-o", s(&out), "--stats", s(&stats)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("1 points with NaN"), "{}", stderr(&o));
    let st: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!(
        st["output_points"].as_u64().unwrap() + st["dropped"].as_u64().unwrap(),
        n as u64
    );
    assert_eq!(st["dropped_nan"], 1);
    // too few points, a missing file, a bad file: exit 2, one line, no output
    let tiny = d.join("tiny.xyz");
    std::fs::write(&tiny, "0 0 0\n1 0 0\n0 1 0\n").unwrap();
    let out2 = d.join("q.ply");
    bad(
        &["project", s(&tiny), "-o", s(&out2)],
        "tiny.xyz",
        "at least 10",
        &out2,
    );
    bad(
        &["project", s(&d.join("none.ply")), "-o", s(&out2)],
        "none.ply",
        "no such file",
        &out2,
    );
    let same = d.join("same.xyz");
    std::fs::write(&same, "1 1 1\n".repeat(20)).unwrap();
    bad(
        &["project", s(&same), "-o", s(&out2)],
        "same.xyz",
        "coincide",
        &out2,
    );
    // a given h does not help (it said "all 20 points were dropped ... try
    // a larger h")
    bad(
        &[
            "render",
            s(&same),
            "-o",
            s(&d.join("same.png")),
            "--h",
            "0.1",
        ],
        "same.xyz",
        "coincide",
        &d.join("same.png"),
    );
}

#[test]
fn bricked_extraction_streams_the_same_points() {
    let d = dir("bricks");
    let vol = d.join("t.nrrd");
    assert!(pss(&["synth", "torus", "-o", s(&vol), "--size", "40"])
        .status
        .success());
    let count = |p: &Path| {
        let b = std::fs::read(p).unwrap();
        let head = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        (b.len() - head) / 35
    };
    let (one, many) = (d.join("one.ply"), d.join("many.ply"));
    let st = d.join("st.json");
    assert!(pss(&["extract", s(&vol), "--iso", "127.5", "-o", s(&one)])
        .status
        .success());
    let o = pss(&[
        "extract",
        s(&vol),
        "--iso",
        "127.5",
        "-o",
        s(&many),
        "-o",
        s(&d.join("many.glb")),
        // the volume's 64,000 samples, the runtime's 256 MiB, about 1 MB to work in
        "--max-memory",
        "269500000",
        "--stats",
        s(&st),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stats: serde_json::Value = serde_json::from_slice(&std::fs::read(&st).unwrap()).unwrap();
    assert!(stats["bricks"].as_u64().unwrap() > 3, "{stats}");
    assert_eq!(count(&one), count(&many));
    // bricks give the same points bit for bit, in the same order
    assert!(std::fs::read(&one).unwrap() == std::fs::read(&many).unwrap());
    // and so does the glTF written beside them: the same positions, Z-up
    // turned Y-up by the node (-90 degrees about x), nothing translated
    let g = gltf_points(&d.join("many.glb"));
    let p = surfel_positions(&one);
    assert!(p.len() > 1000, "{}", p.len());
    assert!(g.pos == p, "the glTF's positions are the PLY's");
    let [x, y, z, w] = g.rotation.expect("a rotation");
    let h = 0.5f64.sqrt();
    assert!(
        (x + h).abs() < 1e-6 && y == 0.0 && z == 0.0 && (w - h).abs() < 1e-6,
        "{:?}",
        g.rotation
    );
    assert_eq!(g.translation, None);
    let leftovers: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn convert_between_formats_keeps_count_and_estimates_missing_normals() {
    let d = dir("convert");
    let xyz = d.join("c.xyz");
    let mut text = String::new();
    for i in 0..400 {
        let (x, y) = ((i % 20) as f64 * 0.1, (i / 20) as f64 * 0.1);
        text.push_str(&format!("{x} {y} {}\n", 0.05 * (x * x + y * y)));
    }
    std::fs::write(&xyz, text).unwrap();
    let outs = ["a.ply", "b.glb", "c.gltf", "d.xyz", "e.obj", "f.off"].map(|n| d.join(n));
    let mut args = vec!["convert".to_string(), s(&xyz).to_string()];
    for o in &outs {
        args.push("-o".into());
        args.push(s(o).into());
    }
    let o = pss(&args.iter().map(|a| a.as_str()).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("normals estimated"));
    // the surfel PLY converts on, radius and colour kept, as 3DGS and discs
    for (flags, out) in [
        (vec!["--format", "3dgs"], "g.ply"),
        (vec!["--splats", "discs"], "h.glb"),
        (vec!["--ascii"], "i.ply"),
    ] {
        let mut a = vec!["convert", s(&outs[0]), "-o"];
        let out = d.join(out);
        a.push(s(&out));
        a.extend(flags);
        let o = pss(&a);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(
            !stderr(&o).contains("estimated"),
            "normals come from the surfel PLY"
        );
    }
    let count = |p: &Path| {
        String::from_utf8_lossy(&std::fs::read(p).unwrap())
            .lines()
            .filter(|l| l.starts_with("v "))
            .count()
    };
    assert_eq!(count(&outs[4]), 400);
    // every output holds the input's points, in order and bit for bit
    let input = pss_io::cloud::read(&xyz).unwrap();
    assert_eq!(input.pos.len(), 400);
    let ply = pss_io::cloud::read(&outs[0]).unwrap();
    for o in [&outs[0], &outs[3], &outs[4], &outs[5]] {
        let c = pss_io::cloud::read(o).unwrap();
        assert!(c.pos == input.pos, "{}: other positions", o.display());
        // the text formats carry the PLY's normals
        assert!(c.nrm == ply.nrm, "{}: other normals", o.display());
    }
    for o in [&outs[1], &outs[2]] {
        let g = gltf_points(o);
        assert!(g.pos == input.pos, "{}: other positions", o.display());
    }
    // the estimated normals are the paraboloid's (z = 0.05 (x^2 + y^2)),
    // up to sign, and one sign for the whole patch
    let nrm = ply.nrm.expect("normals in the PLY");
    let mut worst = 1.0f64;
    let mut up = 0;
    for (p, n) in input.pos.iter().zip(&nrm) {
        let n = n.map(|c| c as f64);
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        assert!((len - 1.0).abs() < 1e-4, "normal {n:?}");
        let (gx, gy) = (-0.1 * p[0] as f64, -0.1 * p[1] as f64);
        let g = (gx * gx + gy * gy + 1.0).sqrt();
        let dot = (n[0] * gx + n[1] * gy + n[2]) / g;
        worst = worst.min(dot.abs());
        up += (dot > 0.0) as usize;
    }
    assert!(
        worst > 0.99,
        "an estimated normal {worst} off the surface's"
    );
    assert!(up == 0 || up == 400, "{up} of 400 normals point up");
    let bad = d.join("x.stl");
    let o = pss(&["convert", s(&xyz), "-o", s(&bad)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!bad.exists());
}

#[test]
fn marching_cubes_mesh_command() {
    let d = dir("mesh");
    let vol = d.join("s.nrrd");
    assert!(pss(&["synth", "sphere", "-o", s(&vol), "--size", "32"])
        .status
        .success());
    let out = d.join("m.obj");
    let o = pss(&[
        "mesh",
        s(&vol),
        "--marching-cubes",
        "--iso",
        "127.5",
        "-o",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("watertight: 0 boundary, 0 non-manifold and 0 flipped edges")
            && stderr(&o).contains("1 components, Euler characteristic 2"),
        "{}",
        stderr(&o)
    );
    let bad = d.join("n.obj");
    bad_cmd(
        &[
            "mesh",
            s(&vol),
            "--marching-cubes",
            "--iso",
            "999",
            "-o",
            s(&bad),
        ],
        &bad,
    );
}

fn bad_cmd(args: &[&str], out: &Path) {
    let o = pss(args);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!out.exists());
}

#[test]
fn pss_mesh_of_a_volume_and_of_a_cloud() {
    let d = dir("pssmesh");
    let vol = d.join("t.nrrd");
    assert!(pss(&["synth", "torus", "-o", s(&vol), "--size", "40"])
        .status
        .success());
    let out = d.join("t.glb");
    let o = pss(&["mesh", s(&vol), "--iso", "127.5", "-o", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(" 0 boundary, 0 non-manifold"),
        "{}",
        stderr(&o)
    );
    let ply = d.join("t.ply");
    assert!(pss(&["extract", s(&vol), "--iso", "127.5", "-o", s(&ply)])
        .status
        .success());
    let out2 = d.join("c.obj");
    let o = pss(&["mesh", s(&ply), "-o", s(&out2)]);
    assert!(o.status.success(), "{}", stderr(&o));
    // the cloud's mesh: a closed torus (V - E + F = 0, every edge in two
    // faces) on the synthetic surface (R = 0.28, r = 0.12 of the extent 39)
    let text = std::fs::read_to_string(&out2).unwrap();
    let (mut v, mut faces) = (Vec::new(), Vec::new());
    for l in text.lines() {
        let t: Vec<&str> = l.split_whitespace().collect();
        match t.first() {
            Some(&"v") => v.push([1, 2, 3].map(|i| t[i].parse::<f64>().unwrap())),
            Some(&"f") => faces.push(
                t[1..]
                    .iter()
                    .map(|x| x.split('/').next().unwrap().parse::<usize>().unwrap() - 1)
                    .collect::<Vec<_>>(),
            ),
            _ => {}
        }
    }
    assert!(
        v.len() > 1000 && faces.iter().all(|f| f.len() == 3),
        "{}",
        v.len()
    );
    let mut edges = std::collections::HashMap::new();
    for f in &faces {
        for i in 0..3 {
            let (a, b) = (f[i], f[(i + 1) % 3]);
            assert!(a < v.len() && b < v.len());
            *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    assert!(edges.values().all(|&n| n == 2), "an edge not in two faces");
    assert_eq!(v.len() as i64 - edges.len() as i64 + faces.len() as i64, 0);
    let (c, big, small) = (19.5, 0.28 * 39.0, 0.12 * 39.0);
    let mut dist: Vec<f64> = v
        .iter()
        .map(|p| {
            let q = ((p[0] - c).powi(2) + (p[1] - c).powi(2)).sqrt() - big;
            ((q * q + (p[2] - c).powi(2)).sqrt() - small).abs()
        })
        .collect();
    dist.sort_by(f64::total_cmp);
    let (median, max) = (dist[dist.len() / 2], dist[dist.len() - 1]);
    assert!(
        median < 0.02 && max < 0.5,
        "vertices off the torus: median {median}, max {max}"
    );
    let bad = d.join("x.obj");
    bad_cmd(
        &[
            "mesh",
            s(&ply),
            "--marching-cubes",
            "--iso",
            "1",
            "-o",
            s(&bad),
        ],
        &bad,
    );
}

#[test]
fn bench_plot_draws_a_chart_and_refuses_bad_specs() {
    let d = dir("plot");
    let spec = d.join("chart.json");
    std::fs::write(
        &spec,
        r#"{"title": "t", "x_label": "points", "y_label": "s", "log_x": true,
            "series": [{"name": "a", "points": [[1e4, 0.2], [1e7, 0.3]]}]}"#,
    )
    .unwrap();
    let png = d.join("chart.png");
    let o = pss(&["bench", "plot", s(&spec), "-o", s(&png)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (960, 600));
    let out = d.join("never.png");
    let missing = d.join("missing.json");
    bad(
        &["bench", "plot", s(&missing), "-o", s(&out)],
        "missing.json",
        "No such file",
        &out,
    );
    let broken = d.join("broken.json");
    std::fs::write(&broken, r#"{"title": "t", "series": 3}"#).unwrap();
    bad(
        &["bench", "plot", s(&broken), "-o", s(&out)],
        "broken.json",
        "not a chart",
        &out,
    );
}
