//! The binary never loses a user's data: outputs that would overwrite an
//! input or each other are refused before any work, a failure or a signal
//! leaves no output and no temporary file, links are written through and
//! streams written directly. Also the refusals that keep a run from hanging
//! or writing nonsense: iteration caps, memory limits, degenerate cameras.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Hidden temporary or spool files left in `d`.
fn temporaries(d: &Path) -> Vec<String> {
    std::fs::read_dir(d)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.contains(".tmp-"))
        .collect()
}

/// Expects exit 2 with one stderr line holding every phrase.
fn refused(args: &[&str], phrases: &[&str]) {
    let o = pss(args);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
    assert_eq!(
        e.trim_end().lines().count(),
        1,
        "{args:?}: one line, got {e}"
    );
    for p in phrases {
        assert!(e.contains(p), "{args:?}: {e:?} should say {p:?}");
    }
    assert!(!e.contains("panicked"), "{e}");
}

fn synth(d: &Path, name: &str, size: &str) -> PathBuf {
    let p = d.join(name);
    let o = pss(&["synth", "sphere", "-o", s(&p), "--size", size]);
    assert!(o.status.success(), "{}", stderr(&o));
    p
}

#[test]
fn outputs_that_are_inputs_are_refused_and_the_input_kept() {
    let d = dir("inputs");
    let nrrd = synth(&d, "s.nrrd", "24");
    // the README's raw example: a .gltf's .bin sidecar would be the input
    let raw = d.join("vol.bin");
    let o = pss(&[
        "synth",
        "sphere",
        "-o",
        s(&d.join("v.nhdr")),
        "--size",
        "24",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::rename(d.join("v.raw"), &raw).unwrap();
    let before = std::fs::read(&raw).unwrap();
    let gltf = d.join("vol.gltf");
    refused(
        &[
            "extract",
            s(&raw),
            "--dims",
            "24,24,24",
            "--dtype",
            "u8",
            "--iso",
            "127",
            "-o",
            s(&gltf),
        ],
        &["vol.gltf", "vol.bin"],
    );
    assert_eq!(std::fs::read(&raw).unwrap(), before, "the input changed");
    assert!(!gltf.exists());
    // a .nhdr output whose .raw would replace an unrelated file
    let other = d.join("keep.raw");
    std::fs::write(&other, b"user data").unwrap();
    refused(
        &[
            "synth",
            "torus",
            "-o",
            s(&d.join("keep.nhdr")),
            "--size",
            "16",
        ],
        &["keep.raw", "does not name"],
    );
    assert_eq!(std::fs::read(&other).unwrap(), b"user data");
    // the same synth run again replaces its own pair
    let pair = d.join("pair.nhdr");
    for _ in 0..2 {
        let o = pss(&["synth", "torus", "-o", s(&pair), "--size", "16"]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    // a symbolic link and a hard link to the input, as outputs
    let sym = d.join("sym.ply");
    std::os::unix::fs::symlink(&nrrd, &sym).unwrap();
    let hard = d.join("hard.ply");
    std::fs::hard_link(&nrrd, &hard).unwrap();
    let vol = std::fs::read(&nrrd).unwrap();
    for link in [&sym, &hard] {
        refused(
            &["extract", s(&nrrd), "--iso", "127", "-o", s(link)],
            &[s(link), "would overwrite the input", s(&nrrd)],
        );
    }
    // the input's name given another way
    let dotted = format!("{}/./s.nrrd", s(&d));
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127",
            "-o",
            "x.ply",
            "--stats",
            &dotted,
        ],
        &["--stats must end in .json"],
    );
    assert_eq!(std::fs::read(&nrrd).unwrap(), vol, "the input changed");
    // a detached header's data file is an input too
    let nhdr = d.join("pair.nhdr");
    let data = d.join("pair.raw");
    let data_ply = d.join("data.ply");
    std::fs::hard_link(&data, &data_ply).unwrap();
    refused(
        &["extract", s(&nhdr), "--iso", "127", "-o", s(&data_ply)],
        &["would overwrite the input", "pair.raw"],
    );
}

#[test]
fn outputs_that_are_each_other_or_mistyped_are_refused() {
    let d = dir("each");
    let nrrd = synth(&d, "s.nrrd", "24");
    let a = d.join("a.ply");
    let a2 = format!("{}/./a.ply", s(&d));
    refused(
        &["extract", s(&nrrd), "--iso", "127", "-o", s(&a), "-o", &a2],
        &["is the same file as", "a.ply"],
    );
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127",
            "-o",
            s(&a),
            "--stats",
            s(&a),
        ],
        &["--stats must end in .json"],
    );
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127",
            "-o",
            "-",
            "--stats",
            "-",
        ],
        &["standard output", "-o", "--stats"],
    );
    let cloud = d.join("c.xyz");
    let pts: String = (0..400)
        .map(|i| {
            let (t, p) = (i as f64 * 0.7, i as f64 * 0.31);
            format!("{} {} {}\n", t.sin() * p.cos(), t.sin() * p.sin(), t.cos())
        })
        .collect();
    std::fs::write(&cloud, pts).unwrap();
    let png = d.join("out.png");
    refused(
        &[
            "render",
            s(&cloud),
            "-o",
            s(&png),
            "--hits",
            s(&png),
            "--size",
            "16x16",
        ],
        &["--hits must end in .ply"],
    );
    assert!(!a.exists() && !png.exists());
    assert!(temporaries(&d).is_empty(), "{:?}", temporaries(&d));
}

#[test]
fn a_failing_output_leaves_none_of_the_others() {
    let d = dir("fail");
    let nrrd = synth(&d, "s.nrrd", "24");
    let a = d.join("a.ply");
    let g = d.join("g.glb");
    // a missing directory is the user's: exit 2 before any work
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127",
            "-o",
            s(&a),
            "-o",
            "/missing/b.ply",
        ],
        &["/missing/b.ply", "does not exist"],
    );
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127",
            "-o",
            s(&a),
            "--stats",
            "/missing/s.json",
        ],
        &["/missing/s.json"],
    );
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127",
            "-o",
            s(&a),
            "--preview",
            "/missing/p.png",
        ],
        &["/missing/p.png"],
    );
    // a directory as an output
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127",
            "-o",
            s(&a),
            "--stats",
            s(&d),
        ],
        &["is a directory"],
    );
    // a full disk on a later output: exit 1, and the earlier outputs are gone
    let o = pss(&[
        "extract",
        s(&nrrd),
        "--iso",
        "127",
        "-o",
        s(&a),
        "-o",
        s(&g),
        "-o",
        "/dev/full",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("/dev/full"), "{}", stderr(&o));
    assert!(!a.exists() && !g.exists(), "an earlier output was left");
    assert!(temporaries(&d).is_empty(), "{:?}", temporaries(&d));
    // the same run without the full disk writes both
    let o = pss(&[
        "extract",
        s(&nrrd),
        "--iso",
        "127",
        "-o",
        s(&a),
        "-o",
        s(&g),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(a.exists() && g.exists());
}

/// A memory limit below the volume's own samples is refused before any
/// work: one line naming the file and the least that could hold them,
/// exit 2, no output.
#[test]
fn a_memory_limit_below_the_samples_is_refused() {
    let d = dir("max-memory-small");
    let vol = d.join("ml.nrrd");
    let o = pss(&["synth", "marschner-lobb", "-o", s(&vol), "--size", "64"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = d.join("out.ply");
    let o = pss(&[
        "extract",
        s(&vol),
        "--iso",
        "127.5",
        "-o",
        s(&out),
        "--max-memory",
        "1M",
    ]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    let held = 64 * 64 * 64 + (256 << 20);
    assert!(
        e.contains(s(&vol))
            && e.contains("does not hold the volume's 262144 bytes of samples")
            && e.contains(&format!("give more than {held}")),
        "{e}"
    );
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(!out.exists());
}

/// A memory limit that holds the samples but not a slab of slices: each
/// message names the total `--max-memory` its stage takes, to the byte (a
/// trial's first message named a minimum that was not enough), and
/// following them the run succeeds (the weights' slabs, then the candidates
/// and bricks, each known only once the stage before has run).
#[test]
fn a_memory_limit_too_small_for_a_slab_names_the_total() {
    let d = dir("max-memory-brick");
    let vol = d.join("ml.nrrd");
    let o = pss(&["synth", "marschner-lobb", "-o", s(&vol), "--size", "64"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = d.join("out.ply");
    let run = |limit: u64| {
        pss(&[
            "extract",
            s(&vol),
            "--iso",
            "127.5",
            "-o",
            s(&out),
            "--max-memory",
            &limit.to_string(),
        ])
    };
    let named = |e: &str| -> Option<(u64, bool)> {
        let exact = e.contains("that needs --max-memory ");
        let key = if exact {
            "that needs --max-memory "
        } else {
            "give more than "
        };
        let n = e.split(key).nth(1)?.split(' ').next()?.parse().ok()?;
        Some((n, exact))
    };
    let mut limit = 64 * 64 * 64 + (256u64 << 20) + 100_000;
    for round in 0.. {
        assert!(round < 4, "no success after {round} messages");
        let o = run(limit);
        if o.status.success() {
            break;
        }
        let e = refusal(&o, &out);
        let (n, exact) = named(&e).unwrap_or_else(|| panic!("no total named: {e}"));
        assert!(n > limit, "{n} named at a limit of {limit}: {e}");
        if exact {
            // one byte less fails the same stage
            let e1 = refusal(&run(n - 1), &out);
            assert_eq!(named(&e1).map(|x| x.0), Some(n), "{e1}");
            limit = n;
        } else {
            limit = n + 1;
        }
    }
    assert!(out.exists());
}

/// Samples near float32's largest overflow the gradients: one line naming
/// the file and the values' size, exit 2 (it said "no candidate voxels").
#[test]
fn values_near_the_float_limit_are_refused() {
    let d = dir("huge-values");
    let raw = d.join("vol.bin");
    let n = 16usize;
    let mut bytes = Vec::with_capacity(n * n * n * 4);
    for idx in 0..n * n * n {
        let (i, j, k) = (idx % n, (idx / n) % n, idx / (n * n));
        let r = [i, j, k].map(|c| c as f32 - 7.3);
        let inside = r.iter().map(|c| c * c).sum::<f32>() < 25.0;
        bytes.extend_from_slice(&(if inside { 3e38f32 } else { 0.0 }).to_le_bytes());
    }
    std::fs::write(&raw, bytes).unwrap();
    let out = d.join("out.ply");
    let o = pss(&[
        "extract",
        s(&raw),
        "--dims",
        "16,16,16",
        "--dtype",
        "f32",
        "--iso",
        "1e38",
        "-o",
        s(&out),
    ]);
    let e = refusal(&o, &out);
    assert!(
        e.contains(s(&raw)) && e.contains("values reach 3e38"),
        "{e}"
    );
    // a raw file's other byte order reads so: the message asks
    assert!(e.contains("--endian"), "{e}");
}

#[test]
fn signals_remove_every_temporary_file() {
    let d = dir("signals");
    let vol = d.join("ml.nrrd");
    let o = pss(&["synth", "marschner-lobb", "-o", s(&vol), "--size", "128"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // a dead run's leftovers (a pid that cannot exist) are removed too
    let stale = d.join(".out.ply.vertices.tmp-4194305-0");
    std::fs::write(&stale, b"x").unwrap();
    for (sig, code) in [("INT", 130), ("TERM", 143), ("HUP", 129)] {
        let out = d.join("out.ply");
        let glb = d.join("out.glb");
        let mut child = Command::new(env!("CARGO_BIN_EXE_pss"))
            .args([
                "extract",
                s(&vol),
                "--iso",
                "0.5",
                "-o",
                s(&out),
                "-o",
                s(&glb),
            ])
            // the samples, the runtime's 256 MiB and a few MB: about 13 bricks
            .args(["--max-memory", "270M", "--backend", "cpu"])
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // wait until the spools exist, then interrupt
        let t = Instant::now();
        // (the spools of the outputs, not the writability probe)
        while !temporaries(&d).iter().any(|n| {
            (n.contains(".position.") || n.contains(".vertices.")) && !n.contains("4194305")
        }) {
            assert!(t.elapsed() < Duration::from_secs(120), "no spool appeared");
            assert!(
                child.try_wait().unwrap().is_none(),
                "finished before the signal"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        let k = Command::new("kill")
            .args([&format!("-{sig}"), &child.id().to_string()])
            .status()
            .unwrap();
        assert!(k.success());
        let st = child.wait().unwrap();
        assert_eq!(st.code(), Some(code), "SIG{sig}");
        assert!(
            temporaries(&d).is_empty(),
            "SIG{sig}: {:?}",
            temporaries(&d)
        );
        assert!(
            !out.exists() && !glb.exists(),
            "SIG{sig}: an output appeared"
        );
    }
}

#[test]
fn links_are_written_through_and_streams_directly() {
    let d = dir("links");
    let nrrd = synth(&d, "s.nrrd", "24");
    let real = d.join("real.ply");
    std::fs::write(&real, b"old").unwrap();
    let link = d.join("link.ply");
    std::os::unix::fs::symlink("real.ply", &link).unwrap();
    let o = pss(&["extract", s(&nrrd), "--iso", "127", "-o", s(&link)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    let body = std::fs::read(&real).unwrap();
    assert!(
        body.starts_with(b"ply\n"),
        "the link's target was not written"
    );
    // a dangling link: its target is created
    let dangling = d.join("dangling.ply");
    std::os::unix::fs::symlink("made.ply", &dangling).unwrap();
    let o = pss(&["extract", s(&nrrd), "--iso", "127", "-o", s(&dangling)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(d.join("made.ply").exists());
    assert!(std::fs::symlink_metadata(&dangling)
        .unwrap()
        .file_type()
        .is_symlink());
    // `-`: the PLY on standard output, the same bytes as the file
    let o = pss(&["extract", s(&nrrd), "--iso", "127", "-o", "-"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(o.stdout, body);
    // --stats through /dev/stdout (a link to a pipe here): JSON on stdout
    let o = pss(&[
        "extract",
        s(&nrrd),
        "--iso",
        "127",
        "-o",
        s(&d.join("x.ply")),
        "--stats",
        "/dev/stdout",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["output_points"].as_u64().unwrap() > 0);
    // a FIFO: written directly, not replaced by a file
    let fifo = d.join("f.ply");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(fifo).unwrap())
    };
    let o = pss(&["extract", s(&nrrd), "--iso", "127", "-o", s(&fifo)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(reader.join().unwrap(), body);
    use std::os::unix::fs::FileTypeExt;
    assert!(std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_fifo());
    // a character device may take several outputs, and stays a device
    let o = pss(&[
        "extract",
        s(&nrrd),
        "--iso",
        "127",
        "-o",
        "/dev/null",
        "--stats",
        "/dev/null",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::metadata("/dev/null")
        .unwrap()
        .file_type()
        .is_char_device());
    // a .gltf cannot be a stream (its .bin goes beside it)
    let gfifo = d.join("f.gltf");
    assert!(Command::new("mkfifo")
        .arg(&gfifo)
        .status()
        .unwrap()
        .success());
    refused(
        &["extract", s(&nrrd), "--iso", "127", "-o", s(&gfifo)],
        &["cannot be a stream"],
    );
}

#[test]
fn iteration_counts_are_capped() {
    let d = dir("iters");
    let nrrd = synth(&d, "s.nrrd", "16");
    for flag in ["--iters", "--corr-iters"] {
        refused(
            &[
                "extract",
                s(&nrrd),
                "--iso",
                "127",
                "-o",
                s(&d.join("a.ply")),
                flag,
                "1000000000",
            ],
            &[flag, "1 to 64"],
        );
    }
    refused(
        &[
            "project",
            s(&nrrd),
            "-o",
            s(&d.join("a.ply")),
            "--iterations",
            "1000000000",
        ],
        &["--iterations", "1 to 64"],
    );
    refused(
        &[
            "render",
            s(&nrrd),
            "--iso",
            "127",
            "-o",
            s(&d.join("a.png")),
            "--iterations",
            "0",
        ],
        &["--iterations", "1 to 64"],
    );
}

#[test]
fn degenerate_cameras_are_refused() {
    let d = dir("camera");
    let nrrd = synth(&d, "s.nrrd", "24");
    let png = d.join("a.png");
    let base = [
        "render",
        s(&nrrd),
        "--iso",
        "127",
        "-o",
        s(&png),
        "--size",
        "16x16",
    ];
    let cases: [(&[&str], &str); 6] = [
        (&["--eye", "5,5,5", "--target", "5,5,5"], "must differ"),
        (
            &["--eye", "0,0,50", "--target", "0,0,0", "--up", "0,0,1"],
            "parallel",
        ),
        (&["--up", "0,0,0"], "--up must not be zero"),
        (&["--eye", "nan,0,0"], "--eye"),
        (&["--target", "0,inf,0"], "--target"),
        (&["--light", "0,0,nan"], "--light"),
    ];
    for (flags, phrase) in cases {
        let args: Vec<&str> = base.iter().chain(flags).copied().collect();
        refused(&args, &[phrase]);
        assert!(!png.exists());
    }
    // refused before the input is read: the error is the only line (a
    // cloud's notices came first), even for an input that does not exist
    let missing = d.join("missing.xyz");
    for (flags, phrase) in &cases[..3] {
        let args: Vec<&str> = ["render", s(&missing), "-o", s(&png)]
            .iter()
            .chain(*flags)
            .copied()
            .collect();
        let o = common::pss(&args);
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(phrase) && err.lines().count() == 1, "{err}");
    }
}

#[test]
fn sizes_beyond_memory_are_refused_before_allocating() {
    let d = dir("memory");
    let nrrd = synth(&d, "s.nrrd", "16");
    // under a 2 GiB address-space limit (ulimit -v), large requests are refused
    let limited = |args: &str| -> Output {
        Command::new("sh")
            .arg("-c")
            .arg(format!(
                "ulimit -v 2097152; exec {} {args}",
                env!("CARGO_BIN_EXE_pss")
            ))
            .output()
            .unwrap()
    };
    for args in [
        format!("synth sphere -o {} --size 2048", s(&d.join("big.nrrd"))),
        format!(
            "render {} --iso 127 -o {} --size 16384x16384",
            s(&nrrd),
            s(&d.join("big.png"))
        ),
    ] {
        let o = limited(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args}: {e}");
        assert!(e.contains("MiB of memory is available"), "{args}: {e}");
        assert!(!e.contains("memory allocation"), "{e}");
    }
    assert!(!d.join("big.nrrd").exists() && !d.join("big.png").exists());
    refused(
        &["bench", "extract", "--size", "100000"],
        &["--size 100000"],
    );
    for sp in ["0,0,0", "nan,1,1", "1,-1,1"] {
        refused(
            &[
                "synth",
                "sphere",
                "-o",
                s(&d.join("z.nrrd")),
                "--size",
                "8",
                "--spacing",
                sp,
            ],
            &["--spacing"],
        );
    }
    assert!(!d.join("z.nrrd").exists());
}

#[test]
fn gzipped_raw_volumes_are_volumes_for_every_command() {
    let d = dir("rawgz");
    let v = d.join("x.nhdr");
    let o = pss(&["synth", "sphere", "-o", s(&v), "--size", "16"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let raw = std::fs::read(d.join("x.raw")).unwrap();
    let gz = d.join("x_16x16x16_uint8.raw.gz");
    let mut enc = flate2_like_gzip(&raw);
    std::fs::write(&gz, &mut enc).unwrap();
    let o = pss(&[
        "render",
        s(&gz),
        "--iso",
        "127",
        "-o",
        s(&d.join("x.png")),
        "--size",
        "32x32",
    ]);
    assert!(o.status.success(), "render: {}", stderr(&o));
    let o = pss(&[
        "mesh",
        s(&gz),
        "--iso",
        "127",
        "--marching-cubes",
        "-o",
        s(&d.join("x.obj")),
    ]);
    assert!(o.status.success(), "mesh: {}", stderr(&o));
    let o = pss(&["extract", s(&gz), "--iso", "127", "-o", s(&d.join("x.ply"))]);
    assert!(o.status.success(), "extract: {}", stderr(&o));
}

/// Gzip through the system's `gzip` (the CLI's tests do not link flate2).
fn flate2_like_gzip(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut c = Command::new("gzip")
        .arg("-c")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    c.stdin.take().unwrap().write_all(bytes).unwrap();
    c.wait_with_output().unwrap().stdout
}

/// Runs a shell line (redirections the test needs), returns its output.
fn sh(line: &str) -> Output {
    Command::new("sh")
        .arg("-c")
        .arg(line.replace("PSS", env!("CARGO_BIN_EXE_pss")))
        .output()
        .unwrap()
}

#[test]
fn standard_output_is_checked_like_a_file() {
    let d = dir("stdout");
    let nrrd = synth(&d, "s.nrrd", "16");
    let before = std::fs::read(&nrrd).unwrap();
    // the shell points descriptor 1 at the input: refused, the input kept
    for redirect in ["1<>", ">>"] {
        let o = sh(&format!(
            "PSS extract {0} --iso 127.5 -o - {redirect}{0}",
            s(&nrrd)
        ));
        assert_eq!(o.status.code(), Some(2), "{redirect}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("would overwrite the input"),
            "{}",
            stderr(&o)
        );
        assert_eq!(
            std::fs::read(&nrrd).unwrap(),
            before,
            "{redirect}: the input changed"
        );
    }
    // `-` and /dev/stdout are one stream
    let o = sh(&format!(
        "PSS extract {} --iso 127.5 -o - -o /dev/stdout | cat",
        s(&nrrd)
    ));
    assert!(
        stderr(&o).contains("standard output (-) is named by both"),
        "{}",
        stderr(&o)
    );
    assert!(o.stdout.is_empty());
    // a closed pipe or a full disk on stdout or stderr: an error, not a panic
    for line in [
        "PSS devices | true".to_string(),
        format!("PSS info {} > /dev/full", s(&nrrd)),
        format!(
            "PSS extract {} --iso 127.5 -o {} 2>/dev/full; echo rc=$? >&3",
            s(&nrrd),
            s(&d.join("x.ply"))
        ),
    ] {
        let o = sh(&format!("exec 3>&1; {line}"));
        let e = stderr(&o);
        assert!(!e.contains("panicked"), "{line}: {e}");
        assert!(
            !String::from_utf8_lossy(&o.stdout).contains("rc=101"),
            "{line}"
        );
    }
}

#[test]
fn neighbourhoods_too_small_or_too_large_are_refused() {
    let d = dir("radius");
    let nrrd = synth(&d, "s.nrrd", "24");
    let out = d.join("x.ply");
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127.5",
            "-o",
            s(&out),
            "--h",
            "0.1",
        ],
        &["below one voxel"],
    );
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127.5",
            "-o",
            s(&out),
            "--h",
            "30",
        ],
        &["exceeds 32 voxels"],
    );
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127.5",
            "-o",
            s(&out),
            "--h",
            "-1",
        ],
        &["must be positive"],
    );
    // the step fit's window holds at most EDGE_MAX voxels: a wider one
    // would be cut one-sided in scan order
    for bad in ["4", "0", "nan"] {
        refused(
            &[
                "extract",
                s(&nrrd),
                "--iso",
                "127.5",
                "-o",
                s(&out),
                "--edge-h",
                bad,
            ],
            &["the step fit's width", "must lie in (0, 3.5] voxels"],
        );
    }
    // a cloud: a radius of thousands of sample spacings
    let xyz = d.join("c.xyz");
    let pts: String = (0..2000)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / 2000.0;
            let (r, t) = ((1.0 - z * z).sqrt(), 2.399963 * i as f64);
            format!("{} {} {}\n", r * t.cos(), r * t.sin(), z)
        })
        .collect();
    std::fs::write(&xyz, pts).unwrap();
    refused(
        &["project", s(&xyz), "-o", s(&out), "--h", "5"],
        &["mean sample spacings", "at most 64"],
    );
    assert!(!out.exists());
}

#[test]
fn read_only_outputs_and_directory_names_are_refused() {
    use std::os::unix::fs::PermissionsExt;
    let d = dir("readonly");
    let nrrd = synth(&d, "s.nrrd", "16");
    let ro = d.join("keep.ply");
    std::fs::write(&ro, b"keep").unwrap();
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o444)).unwrap();
    refused(
        &["extract", s(&nrrd), "--iso", "127.5", "-o", s(&ro)],
        &["keep.ply", "read-only"],
    );
    assert_eq!(std::fs::read(&ro).unwrap(), b"keep");
    let slash = format!("{}/x.glb/", s(&d));
    refused(
        &["extract", s(&nrrd), "--iso", "127.5", "-o", &slash],
        &["names a directory"],
    );
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127.5",
            "-o",
            s(&d.join("a.ply")),
            "--backend",
            "cpu",
            "--device",
            "x",
        ],
        &["--device"],
    );
}

#[test]
fn flags_that_do_not_apply_are_refused() {
    let d = dir("flags");
    let nrrd = synth(&d, "s.nrrd", "16");
    let glb = d.join("x.glb");
    let ply = d.join("x.ply");
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127.5",
            "-o",
            s(&glb),
            "--format",
            "3dgs",
        ],
        &["--format", "no output is a .ply"],
    );
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127.5",
            "-o",
            s(&ply),
            "--splats",
            "discs",
        ],
        &["--splats", "no output is a .glb"],
    );
    refused(
        &[
            "extract",
            s(&nrrd),
            "--iso",
            "127.5",
            "-o",
            s(&glb),
            "--ascii",
        ],
        &["--ascii"],
    );
    assert!(!glb.exists() && !ply.exists());
    // both kinds of output: each takes its own flag
    let o = pss(&[
        "extract",
        s(&nrrd),
        "--iso",
        "127.5",
        "-o",
        s(&glb),
        "-o",
        s(&ply),
        "--format",
        "3dgs",
        "--splats",
        "discs",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // a cloud for mesh takes no volume flags
    let o = pss(&[
        "extract",
        s(&nrrd),
        "--iso",
        "127.5",
        "-o",
        s(&d.join("c.ply")),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    refused(
        &[
            "mesh",
            s(&d.join("c.ply")),
            "--iso",
            "100",
            "-o",
            s(&d.join("m.obj")),
        ],
        &["--iso is for volumes"],
    );
}
