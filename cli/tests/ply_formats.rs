//! PLY layouts end to end: a `--format` per `.ply` output (one run writes
//! surfel, 3DGS and CloudCompare PLYs at once; a count that fits neither one
//! nor every PLY output is refused, exit 2, one line, nothing written), and
//! the CloudCompare layout: read back by pss, and loaded by Debian's
//! CloudCompare headless (`-SILENT`, Qt's offscreen platform), which keeps
//! its radius and quality as scalar fields where it drops the surfel
//! layout's.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

fn synth(d: &Path) -> PathBuf {
    let p = d.join("s.nrrd");
    let o = pss(&["synth", "sphere", "-o", s(&p), "--size", "24"]);
    assert!(o.status.success(), "{}", stderr(&o));
    p
}

/// The vertex properties of a PLY header, as `type name`.
fn props(bytes: &[u8]) -> Vec<String> {
    let end = bytes
        .windows(10)
        .position(|w| w == b"end_header")
        .expect("a PLY header");
    String::from_utf8_lossy(&bytes[..end])
        .lines()
        .filter_map(|l| l.strip_prefix("property "))
        .map(str::to_string)
        .collect()
}

fn props_of(p: &Path) -> Vec<String> {
    props(&std::fs::read(p).unwrap())
}

const SURFEL: [&str; 11] = [
    "float x",
    "float y",
    "float z",
    "float nx",
    "float ny",
    "float nz",
    "float radius",
    "uchar red",
    "uchar green",
    "uchar blue",
    "float quality",
];
const CLOUDCOMPARE: [&str; 11] = [
    "float x",
    "float y",
    "float z",
    "float nx",
    "float ny",
    "float nz",
    "uchar red",
    "uchar green",
    "uchar blue",
    "float scalar_radius",
    "float scalar_quality",
];

fn is_3dgs(props: &[String]) -> bool {
    props.iter().any(|p| p == "float f_dc_0") && props.iter().any(|p| p == "float rot_3")
}

#[test]
fn one_run_writes_a_format_per_ply_output() {
    let d = dir("ply-formats");
    let nrrd = synth(&d);
    let [a, b, c, g] = ["a.ply", "b.ply", "c.ply", "g.glb"].map(|n| d.join(n));
    // repeated, in the order of the .ply outputs (a glTF between them
    // takes none)
    let o = pss(&[
        "extract",
        s(&nrrd),
        "--iso",
        "127.5",
        "-o",
        s(&a),
        "-o",
        s(&g),
        "-o",
        s(&b),
        "-o",
        s(&c),
        "--format",
        "3dgs",
        "--format",
        "surfel",
        "--format",
        "cloudcompare",
        "--sh-degree",
        "0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let pa = props_of(&a);
    assert!(is_3dgs(&pa), "a.ply: {pa:?}");
    assert!(!pa.iter().any(|p| p.contains("f_rest")), "--sh-degree 0");
    assert_eq!(props_of(&b), SURFEL);
    assert_eq!(props_of(&c), CLOUDCOMPARE);
    assert!(g.exists());
    // the same points in every layout, radius kept in both surfel layouts
    let read = |p: &Path| pss_io::cloud::read(p).unwrap();
    let (ca, cb, cc) = (read(&a), read(&b), read(&c));
    assert!(ca.pos.len() > 100);
    assert!(ca.pos == cb.pos && cb.pos == cc.pos);
    assert!(cb.nrm == cc.nrm && cb.color == cc.color);
    assert!(cc.radius.is_some() && cb.radius == cc.radius);

    // comma-separated, and a stream (`-o -`) counts as a .ply output
    let out = Command::new(env!("CARGO_BIN_EXE_pss"))
        .args(["convert", s(&b), "-o", "-", "-o"])
        .arg(&a)
        .args(["--format", "cloudcompare,surfel", "-q"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(props(&out.stdout), CLOUDCOMPARE);
    assert_eq!(props_of(&a), SURFEL);

    // one --format is every .ply output's, as before
    let o = pss(&[
        "convert",
        s(&b),
        "-o",
        s(&a),
        "-o",
        s(&c),
        "--format",
        "3dgs",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(is_3dgs(&props_of(&a)) && is_3dgs(&props_of(&c)));
    // and none, surfels
    let o = pss(&["convert", s(&b), "-o", s(&a), "-o", s(&c)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(props_of(&a), SURFEL);
    assert_eq!(props_of(&c), SURFEL);
}

#[test]
fn a_format_count_that_fits_no_ply_outputs_is_refused() {
    let d = dir("ply-formats-refused");
    let nrrd = synth(&d);
    let cloud = d.join("in.ply");
    let o = pss(&["extract", s(&nrrd), "--iso", "127.5", "-o", s(&cloud)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let [a, b, c, g] = ["a.ply", "b.ply", "c.ply", "g.glb"].map(|n| d.join(n));
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![
                "extract",
                s(&nrrd),
                "--iso",
                "127.5",
                "-o",
                s(&a),
                "-o",
                s(&b),
                "-o",
                s(&c),
                "--format",
                "3dgs",
                "--format",
                "surfel",
            ],
            "--format is given 2 times for 3 PLY outputs",
        ),
        (
            vec![
                "project",
                s(&cloud),
                "-o",
                s(&a),
                "-o",
                s(&g),
                "--format",
                "3dgs,surfel",
            ],
            "--format is given 2 times for 1 PLY output",
        ),
        (
            vec![
                "convert",
                s(&cloud),
                "-o",
                s(&a),
                "-o",
                s(&b),
                "--format",
                "3dgs",
                "--format",
                "surfel",
                "--format",
                "cloudcompare",
            ],
            "--format is given 3 times for 2 PLY outputs",
        ),
        (
            vec![
                "convert",
                s(&cloud),
                "-o",
                s(&g),
                "--format",
                "3dgs",
                "--format",
                "surfel",
            ],
            "no output is a .ply",
        ),
        (
            vec![
                "convert",
                s(&cloud),
                "-o",
                s(&a),
                "-o",
                s(&b),
                "--format",
                "surfel,cloudcompare",
                "--sh-degree",
                "1",
            ],
            "--sh-degree applies to --format 3dgs",
        ),
    ];
    for (args, want) in cases {
        let o = pss(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert_eq!(e.trim_end().lines().count(), 1, "{args:?}: one line: {e}");
        assert!(e.contains(want), "{args:?}: {e}");
        for p in [&a, &b, &c, &g] {
            assert!(!p.exists(), "{args:?} wrote {}", p.display());
        }
    }
}

#[test]
fn cloudcompare_layout_reads_back_in_ascii_and_binary() {
    let d = dir("ply-cloudcompare");
    let nrrd = synth(&d);
    for ascii in [false, true] {
        // the same points as surfels and in CloudCompare's layout
        let [surfel, cc] = if ascii {
            ["sa.ply", "ca.ply"]
        } else {
            ["sb.ply", "cb.ply"]
        }
        .map(|n| d.join(n));
        let mut args = vec![
            "extract",
            s(&nrrd),
            "--iso",
            "127.5",
            "-o",
            s(&surfel),
            "-o",
            s(&cc),
            "--format",
            "surfel,cloudcompare",
        ];
        if ascii {
            args.push("--ascii");
        }
        let o = pss(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_eq!(props_of(&cc), CLOUDCOMPARE);
        let want = pss_io::cloud::read(&surfel).unwrap();
        let got = pss_io::cloud::read(&cc).unwrap();
        assert!(want.pos.len() > 100);
        assert!(got.pos == want.pos, "ascii {ascii}: positions");
        assert!(got.nrm == want.nrm, "ascii {ascii}: normals");
        assert!(got.color == want.color, "ascii {ascii}: colours");
        assert!(
            got.radius.is_some() && got.radius == want.radius,
            "ascii {ascii}: radius"
        );
    }
}

/// Runs Debian's CloudCompare on `input` headless, saving its cloud to
/// `out` (`.asc` with a header line, or `.ply`).
fn cloudcompare(input: &Path, out: &Path, fmt: &str) {
    let mut c = Command::new("CloudCompare");
    c.env("QT_QPA_PLATFORM", "offscreen")
        .args(["-SILENT", "-NO_TIMESTAMP", "-O"])
        .arg(input)
        .args(["-C_EXPORT_FMT", fmt]);
    if fmt == "ASC" {
        c.args(["-PREC", "9", "-ADD_HEADER"]);
    }
    c.args(["-SAVE_CLOUDS", "FILE"]).arg(out);
    let o = c.output().unwrap_or_else(|e| {
        panic!("CloudCompare: {e} (scripts/ensure-deps installs Debian's cloudcompare)")
    });
    assert!(
        o.status.success() && out.exists(),
        "CloudCompare on {}: {}{}",
        input.display(),
        String::from_utf8_lossy(&o.stdout),
        stderr(&o)
    );
}

/// An ASC file's column names (its `//X Y Z ...` header) and rows.
fn asc(p: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let head = lines.next().unwrap().trim_start_matches("//");
    let names = head.split_whitespace().map(str::to_string).collect();
    let rows = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split_whitespace().map(|x| x.parse().unwrap()).collect())
        .collect();
    (names, rows)
}

#[test]
fn cloudcompare_keeps_radius_and_quality_of_its_layout() {
    let d = dir("ply-cloudcompare-app");
    let nrrd = synth(&d);
    let [surfel, cc] = ["s.ply", "c.ply"].map(|n| d.join(n));
    let o = pss(&[
        "extract",
        s(&nrrd),
        "--iso",
        "127.5",
        "-o",
        s(&surfel),
        "-o",
        s(&cc),
        "--format",
        "surfel,cloudcompare",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let pts = pss_io::cloud::read(&cc).unwrap();
    let radius = pts.radius.clone().unwrap();
    // the quality (distance moved) as written: the record's last float
    let bytes = std::fs::read(&cc).unwrap();
    let head = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let quality: Vec<f32> = bytes[head..]
        .chunks_exact(35)
        .map(|r| f32::from_le_bytes(r[31..35].try_into().unwrap()))
        .collect();
    assert_eq!(quality.len(), pts.pos.len());
    assert!(quality.iter().any(|&q| q > 1e-3), "the points moved");

    // the surfel layout: CloudCompare keeps no scalar field
    let s_asc = d.join("s.asc");
    cloudcompare(&surfel, &s_asc, "ASC");
    let (names, _) = asc(&s_asc);
    assert!(
        !names.iter().any(|n| n == "radius" || n == "quality"),
        "{names:?}: CloudCompare now keeps the surfel layout's fields"
    );

    // the CloudCompare layout: radius and quality as scalar fields, per point
    let c_asc = d.join("c.asc");
    cloudcompare(&cc, &c_asc, "ASC");
    let (names, rows) = asc(&c_asc);
    let col = |n: &str| {
        names
            .iter()
            .position(|m| m == n)
            .unwrap_or_else(|| panic!("CloudCompare dropped {n}: {names:?}"))
    };
    let (x, r, q) = (col("X"), col("radius"), col("quality"));
    assert_eq!(rows.len(), pts.pos.len());
    for (i, row) in rows.iter().enumerate() {
        assert!((row[x] - pts.pos[i][0] as f64).abs() < 1e-6, "row {i}: x");
        assert!((row[r] - radius[i] as f64).abs() < 1e-6, "row {i}: radius");
        assert!(
            (row[q] - quality[i] as f64).abs() < 1e-6,
            "row {i}: quality"
        );
    }

    // and it writes them back under the same names, which pss reads
    let back = d.join("back.ply");
    cloudcompare(&cc, &back, "PLY");
    let p = props_of(&back);
    assert!(
        p.iter().any(|n| n == "float scalar_radius")
            && p.iter().any(|n| n == "float scalar_quality"),
        "{p:?}"
    );
    let again = pss_io::cloud::read(&back).unwrap();
    assert_eq!(again.pos.len(), pts.pos.len());
    assert!(again.radius == Some(radius), "radius through CloudCompare");
}
