//! Flags that do not apply to a command's input or mode are refused (exit
//! 2, one line naming the flag and the input), not ignored (issue 11); the
//! same flags where they apply still run.

mod common;

use common::{dir, pss, s, stderr};
use std::path::{Path, PathBuf};

/// A 16^3 sphere volume and a 400-point sphere cloud (XYZ with normals).
fn inputs(d: &Path) -> (PathBuf, PathBuf) {
    let vol = d.join("s.nrrd");
    let o = pss(&["synth", "sphere", "-o", s(&vol), "--size", "16"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let n = 400;
    let mut text = String::new();
    for i in 0..n {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let r = (1.0 - z * z).sqrt();
        let a = i as f64 * 2.399_963_229_728_653;
        let (x, y) = (r * a.cos(), r * a.sin());
        text += &format!("{x} {y} {z} {x} {y} {z}\n");
    }
    let cloud = d.join("c.xyz");
    std::fs::write(&cloud, text).unwrap();
    (vol, cloud)
}

/// Every command that takes volumes and clouds, or has modes, refuses the
/// flags of the other input or mode, each by name, with the input's name,
/// on one line, before writing anything. Given at its default value
/// (`--band distance`, `--iterations 2`) a flag is refused all the same: it
/// was asked for.
#[test]
fn flags_that_do_not_apply_are_refused() {
    let d = dir("flags-refused");
    let (vol, cloud) = inputs(&d);
    let (v, c) = (s(&vol), s(&cloud));
    let (png, obj, ply, glb) = (
        d.join("o.png"),
        d.join("o.obj"),
        d.join("o.ply"),
        d.join("o.glb"),
    );
    let (png, obj, ply, glb) = (s(&png), s(&obj), s(&ply), s(&glb));
    let b = d.join("b.nrrd");
    let cases: &[(&[&str], &str, &str)] = &[
        // render: a cloud takes no volume flags
        (
            &["render", c, "-o", png, "--k", "1"],
            "--k",
            "is for volumes",
        ),
        (
            &["render", c, "-o", png, "--tau", "1"],
            "--tau",
            "is for volumes",
        ),
        (
            &["render", c, "-o", png, "--band", "distance"],
            "--band",
            "is for volumes",
        ),
        (
            &["render", c, "-o", png, "--iso", "1"],
            "--iso",
            "is for volumes",
        ),
        (
            &["render", c, "-o", png, "--endian", "little"],
            "--endian",
            "is for volumes",
        ),
        (
            &["render", c, "-o", png, "--stage", "refine"],
            "--stage",
            "is for volumes",
        ),
        (
            &["render", c, "-o", png, "--refine-h", "1"],
            "--refine-h",
            "is for volumes",
        ),
        // render: the ray caster's stages
        (
            &[
                "render",
                v,
                "--iso",
                "100",
                "-o",
                png,
                "--stage",
                "corrector",
            ],
            "--stage corrector",
            "--stage predictor",
        ),
        (
            &[
                "render",
                v,
                "--iso",
                "100",
                "-o",
                png,
                "--stage",
                "predictor",
                "--refine-h",
                "1",
            ],
            "--refine-h",
            "--stage predictor has none",
        ),
        // render: a volume takes no cloud flags
        (
            &["render", v, "--iso", "100", "-o", png, "--iterations", "2"],
            "--iterations",
            "is for point clouds",
        ),
        (
            &["render", v, "--iso", "100", "-o", png, "--adaptive-h"],
            "--adaptive-h",
            "is for point clouds",
        ),
        (
            &["render", v, "--iso", "100", "-o", png, "--class", "2"],
            "--class",
            "LAS/LAZ",
        ),
        // mesh: a cloud takes no volume flags
        (
            &["mesh", c, "-o", obj, "--gradient"],
            "--gradient",
            "is for volumes",
        ),
        (
            &["mesh", c, "-o", obj, "--band", "value"],
            "--band",
            "is for volumes",
        ),
        (&["mesh", c, "-o", obj, "--k", "1"], "--k", "is for volumes"),
        (
            &["mesh", c, "-o", obj, "--tau", "1"],
            "--tau",
            "is for volumes",
        ),
        (
            &["mesh", c, "-o", obj, "--a1", "0.5"],
            "--a1",
            "is for volumes",
        ),
        (
            &["mesh", c, "-o", obj, "--world"],
            "--world",
            "is for volumes",
        ),
        (
            &["mesh", c, "-o", obj, "--refine-iters", "2"],
            "--refine-iters",
            "is for volumes",
        ),
        (
            &["mesh", c, "-o", obj, "--marching-cubes"],
            "--marching-cubes",
            "is for volumes",
        ),
        (
            &["mesh", c, "-o", obj, "--spacing", "1,1,1"],
            "--spacing",
            "is for volumes",
        ),
        // mesh: a volume takes no cloud flags
        (
            &["mesh", v, "--iso", "100", "-o", obj, "--mesher", "implicit"],
            "--mesher",
            "is for point clouds",
        ),
        (
            &["mesh", v, "--iso", "100", "-o", obj, "--cell", "1"],
            "--cell",
            "is for point clouds",
        ),
        (
            &["mesh", v, "--iso", "100", "-o", obj, "--max-hole", "4"],
            "--max-hole",
            "is for point clouds",
        ),
        (
            &["mesh", v, "--iso", "100", "-o", obj, "--adaptive-h"],
            "--adaptive-h",
            "is for point clouds",
        ),
        (
            &["mesh", v, "--iso", "100", "-o", obj, "--class", "2"],
            "--class",
            "LAS/LAZ",
        ),
        // mesh: the local mesher takes none of the implicit one's
        (
            &["mesh", c, "-o", obj, "--mesher", "local", "--max-hole", "4"],
            "--max-hole",
            "--mesher implicit",
        ),
        // mesh: a volume's mesh refines marching cubes' vertices; the
        // predictor's and corrector's flags never run
        (
            &["mesh", v, "--iso", "100", "-o", obj, "--h", "2"],
            "--h",
            "a volume's mesh",
        ),
        (
            &["mesh", v, "--iso", "100", "-o", obj, "--stage", "refine"],
            "--stage",
            "a volume's mesh",
        ),
        (
            &["mesh", v, "--iso", "100", "-o", obj, "--corr-iters", "1"],
            "--corr-iters",
            "a volume's mesh",
        ),
        (
            &["mesh", v, "--iso", "100", "-o", obj, "--max-memory", "1G"],
            "--max-memory",
            "a volume's mesh",
        ),
        (
            &[
                "mesh",
                v,
                "--iso",
                "100",
                "-o",
                obj,
                "--refine-h",
                "1.5",
                "--edge-h",
                "2.5",
                "--band",
                "value",
            ],
            "--band",
            "with --refine-h",
        ),
        (
            &[
                "mesh",
                v,
                "--iso",
                "100",
                "-o",
                obj,
                "--refine-h",
                "1.5",
                "--edge-fit",
                "off",
                "--k",
                "20",
            ],
            "--k",
            "with --refine-h",
        ),
        (
            &["mesh", v, "--iso", "100", "-o", obj, "--world"],
            "--world",
            "neither is given",
        ),
        (
            &[
                "extract",
                v,
                "--iso",
                "100",
                "-o",
                ply,
                "--stage",
                "corrector",
                "--edge-fit",
                "off",
            ],
            "--edge-fit",
            "--stage refine",
        ),
        // mesh --marching-cubes: --iso alone
        (
            &[
                "mesh",
                v,
                "--marching-cubes",
                "--iso",
                "100",
                "-o",
                obj,
                "--refine-h",
                "1",
            ],
            "--refine-h",
            "--marching-cubes",
        ),
        (
            &[
                "mesh",
                v,
                "--marching-cubes",
                "--iso",
                "100",
                "-o",
                obj,
                "--radius",
                "4",
            ],
            "--radius",
            "--marching-cubes",
        ),
        (
            &[
                "mesh",
                v,
                "--marching-cubes",
                "--iso",
                "100",
                "-o",
                obj,
                "--device",
                "x",
            ],
            "--device",
            "--marching-cubes",
        ),
        // extract: --threshold only with --gradient (clap's `requires` lets
        // it through: the flag has a default)
        (
            &[
                "extract",
                v,
                "--iso",
                "100",
                "-o",
                ply,
                "--threshold",
                "0.3",
            ],
            "--threshold",
            "is for --gradient",
        ),
        // extract: the stages up to --stage
        (
            &[
                "extract",
                v,
                "--iso",
                "100",
                "-o",
                ply,
                "--stage",
                "predictor",
                "--a1",
                "0.4",
            ],
            "--a1",
            "--stage predictor",
        ),
        (
            &[
                "extract",
                v,
                "--iso",
                "100",
                "-o",
                ply,
                "--stage",
                "predictor",
                "--corr-iters",
                "1",
            ],
            "--corr-iters",
            "--stage predictor",
        ),
        (
            &[
                "extract",
                v,
                "--iso",
                "100",
                "-o",
                ply,
                "--stage",
                "corrector",
                "--refine-h",
                "1",
            ],
            "--refine-h",
            "--stage refine",
        ),
        (
            &["extract", v, "--gradient", "-o", ply, "--refine-iters", "2"],
            "--refine-iters",
            "--stage refine",
        ),
        (
            &["extract", v, "--iso", "100", "-o", ply, "--world"],
            "--world",
            "none is given",
        ),
        // a raw volume's flags on a file whose header says them
        (
            &["extract", v, "--iso", "100", "-o", ply, "--dtype", "u16"],
            "--dtype",
            "header",
        ),
        (&["info", v, "--endian", "big"], "--endian", "header"),
        // output flags without an output they shape
        (
            &["extract", v, "--iso", "100", "-o", glb, "--format", "3dgs"],
            "--format",
            "no output is a .ply",
        ),
        (
            &["convert", c, "-o", ply, "--splats", "discs"],
            "--splats",
            "no output is a .glb",
        ),
        (
            &["convert", c, "-o", ply, "--up", "y"],
            "--up",
            "no output is a .xyz, .obj or .off",
        ),
        (
            &["mesh", c, "-o", ply, "--up", "y"],
            "--up",
            "no output is a .obj",
        ),
        // synth: a shape's own parameters
        (
            &["synth", "bucky", "-o", s(&b), "--blur", "1"],
            "--blur",
            "sphere, torus and gyroid",
        ),
        (
            &["synth", "sphere", "-o", s(&b), "--seed", "7"],
            "--seed",
            "--noise",
        ),
    ];
    for (args, flag, why) in cases {
        let o = pss(args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert_eq!(e.trim().lines().count(), 1, "{args:?}: {e}");
        assert!(e.contains(flag) && e.contains(why), "{args:?}: {e}");
        // the input named (synth: the shape; the output checks name no file)
        let input = args[1];
        assert!(
            e.contains(input) || why.starts_with("no output"),
            "{args:?}: {e}"
        );
    }
    let written: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with("o.") || n.starts_with("b."))
        .collect();
    assert!(written.is_empty(), "written: {written:?}");
}

/// The same flags where they apply run as before.
#[test]
fn flags_that_apply_still_run() {
    let d = dir("flags-run");
    let (vol, cloud) = inputs(&d);
    let (v, c) = (s(&vol), s(&cloud));
    let (png, obj, ply) = (d.join("o.png"), d.join("o.obj"), d.join("o.ply"));
    let (png, obj, ply) = (s(&png), s(&obj), s(&ply));
    let b = d.join("b.nrrd");
    let cpu = ["--backend", "cpu"];
    let runs: &[&[&str]] = &[
        &[
            "render",
            c,
            "-o",
            png,
            "--size",
            "24x24",
            "--iterations",
            "3",
            "--shadows",
        ],
        &[
            "render", v, "--iso", "100", "-o", png, "--size", "24x24", "--band", "value", "--k",
            "40", "--tau", "40",
        ],
        &[
            "render",
            v,
            "--iso",
            "100",
            "-o",
            png,
            "--size",
            "24x24",
            "--stage",
            "predictor",
            "--shadows",
        ],
        &[
            "render",
            v,
            "--iso",
            "100",
            "-o",
            png,
            "--size",
            "24x24",
            "--shadows",
        ],
        &[
            "render",
            v,
            "--iso",
            "100",
            "-o",
            png,
            "--size",
            "24x24",
            "--refine-h",
            "1.5",
        ],
        &["mesh", c, "-o", obj, "--mesher", "local", "--h", "0.5"],
        &["mesh", c, "-o", obj, "--up", "y"],
        &["convert", c, "-o", obj, "--up", "y"],
        &[
            "mesh",
            v,
            "--iso",
            "100",
            "-o",
            obj,
            "--refine-h",
            "0.75",
            "--world",
            "--refine-iters",
            "2",
        ],
        &[
            "mesh", v, "--iso", "100", "-o", obj, "--band", "value", "--k", "40",
        ],
        &["mesh", v, "--marching-cubes", "--iso", "100", "-o", obj],
        &[
            "extract",
            v,
            "--iso",
            "100",
            "-o",
            ply,
            "--stage",
            "corrector",
            "--a1",
            "0.4",
            "--corr-iters",
            "2",
        ],
        &[
            "extract",
            v,
            "--iso",
            "100",
            "-o",
            ply,
            "--refine-h",
            "1.5",
            "--refine-iters",
            "1",
            "--h",
            "2",
            "--world",
        ],
        &[
            "synth",
            "bucky",
            "-o",
            s(&b),
            "--size",
            "16",
            "--noise",
            "0.1",
            "--seed",
            "3",
        ],
    ];
    for args in runs {
        let mut args = args.to_vec();
        if args[0] != "synth" && !args.contains(&"--marching-cubes") {
            args.extend_from_slice(&cpu);
        }
        let o = pss(&args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    }
}

/// `--max-memory` takes K, M, G and T (powers of 1024) with decimals, as
/// `pss::parse_bytes` reads them: `1.5G` is 1610612736 bytes (the same
/// points), `2T` runs; a fraction of a byte or an unknown suffix is refused
/// on one line naming the flag.
#[test]
fn max_memory_takes_t_and_decimals() {
    let d = dir("flags-max-memory");
    let (vol, _) = inputs(&d);
    let run = |limit: &str, out: &Path| {
        pss(&[
            "extract",
            s(&vol),
            "--iso",
            "100",
            "-o",
            s(out),
            "--max-memory",
            limit,
            "--backend",
            "cpu",
        ])
    };
    let (a, b, c) = (d.join("a.ply"), d.join("b.ply"), d.join("c.ply"));
    for (limit, out) in [("1.5G", &a), ("1610612736", &b), ("2T", &c)] {
        let o = run(limit, out);
        assert!(o.status.success(), "{limit}: {}", stderr(&o));
    }
    let bytes = |p: &Path| std::fs::read(p).unwrap();
    assert!(bytes(&a) == bytes(&b) && bytes(&a) == bytes(&c));
    for bad in ["1.5", "12X", "0.3K", "1KK"] {
        let out = d.join("bad.ply");
        let o = run(bad, &out);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{bad}: {e}");
        assert_eq!(e.trim().lines().count(), 1, "{bad}: {e}");
        assert!(e.contains("--max-memory"), "{bad}: {e}");
        assert!(!out.exists());
    }
}

/// Every command's help says each default once (a doc comment's
/// "[default: ...]" next to clap's own printed it twice).
#[test]
fn help_says_each_default_once() {
    let commands: [&[&str]; 15] = [
        &["extract"],
        &["render"],
        &["project"],
        &["mesh"],
        &["convert"],
        &["info"],
        &["synth"],
        &["devices"],
        &["bench", "truth"],
        &["bench", "render"],
        &["bench", "export"],
        &["bench", "grid"],
        &["bench", "flops"],
        &["bench", "plot"],
        &["bench", "extract"],
    ];
    for cmd in commands {
        let mut args = cmd.to_vec();
        args.push("--help");
        let o = pss(&args);
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        for line in text.lines() {
            assert!(!line.contains("] [default:"), "{cmd:?}: {line}");
        }
    }
}
