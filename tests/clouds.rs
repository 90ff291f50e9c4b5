//! Cloud readers: PLY ascii / binary little / big endian (with faces, colours,
//! normals), OFF, OBJ, XYZ, each also gzip-compressed; NaN points dropped and
//! counted; bad input names the file; the real horse, dragon and kitten.

use pss_io::cloud::read;
use std::io::Write;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    pss_tests::tmp_file("clouds", name)
}

fn write(name: &str, bytes: &[u8]) -> PathBuf {
    let p = tmp(name);
    std::fs::write(&p, bytes).unwrap();
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    gz.write_all(bytes).unwrap();
    std::fs::write(tmp(&format!("{name}.gz")), gz.finish().unwrap()).unwrap();
    p
}

const P: [[f32; 3]; 3] = [[1.0, 2.0, 3.0], [-4.5, 0.25, 1e-3], [7.0, 8.0, -9.0]];

fn ply_binary(big: bool) -> Vec<u8> {
    let mut b = format!(
        "ply\nformat binary_{}_endian 1.0\ncomment x\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty double confidence\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n",
        if big { "big" } else { "little" }
    )
    .into_bytes();
    for (i, p) in P.iter().enumerate() {
        for v in p {
            b.extend_from_slice(&if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            });
        }
        b.extend_from_slice(&if big {
            0.5f64.to_be_bytes()
        } else {
            0.5f64.to_le_bytes()
        });
        b.extend_from_slice(&[10 * i as u8, 20, 30]);
    }
    b.push(3);
    for k in 0..3i32 {
        b.extend_from_slice(&if big {
            k.to_be_bytes()
        } else {
            k.to_le_bytes()
        });
    }
    b
}

fn check(path: &Path, normals: bool, colors: bool) {
    for p in [
        path.to_path_buf(),
        PathBuf::from(format!("{}.gz", path.display())),
    ] {
        let c = read(&p).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.pos, P.to_vec(), "{}", p.display());
        assert_eq!(c.nrm.is_some(), normals, "{}", p.display());
        assert_eq!(c.color.is_some(), colors, "{}", p.display());
        if colors {
            assert_eq!(c.color.unwrap()[1], [10, 20, 30]);
        }
    }
}

#[test]
fn every_format_and_its_gzip() {
    check(&write("le.ply", &ply_binary(false)), false, true);
    check(&write("be.ply", &ply_binary(true)), false, true);
    let ascii = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n1 2 3 0 0 1\n-4.5 0.25 0.001 0 0 2\n7 8 -9 1 0 0\n3 0 1 2\n";
    check(&write("a.ply", ascii.as_bytes()), true, false);
    let c = read(&tmp("a.ply")).unwrap();
    assert_eq!(c.nrm.unwrap()[1], [0.0, 0.0, 1.0], "normals are normalised");
    check(
        &write(
            "m.off",
            b"OFF\n3 1 0\n1 2 3\n-4.5 0.25 0.001\n7 8 -9\n3 0 1 2\n",
        ),
        false,
        false,
    );
    check(
        &write(
            "m.obj",
            b"# c\nv 1 2 3\nv -4.5 0.25 0.001\nv 7 8 -9\nf 1 2 3\n",
        ),
        false,
        false,
    );
    check(
        &write(
            "p.xyz",
            b"1 2 3 0 0 1\n-4.5 0.25 0.001 0 1 0\n7 8 -9 1 0 0\n",
        ),
        true,
        false,
    );
    check(
        &write("q.xyz", b"1 2 3\n-4.5 0.25 0.001\n7,8,-9\n"),
        false,
        false,
    );
}

#[test]
fn nan_points_are_dropped_and_counted() {
    let p = write(
        "nan.xyz",
        b"1 2 3\nnan 0 0\n-4.5 0.25 0.001\n0 inf 0\n7 8 -9\n",
    );
    let c = read(&p).unwrap();
    assert_eq!(c.pos, P.to_vec());
    assert_eq!(c.dropped_nan, 2);
}

fn err(path: &Path, phrase: &str) {
    let e = read(path).expect_err("must fail").to_string();
    assert!(
        e.starts_with(&path.display().to_string()) && e.contains(phrase) && !e.contains('\n'),
        "{e:?} should say {phrase:?}"
    );
}

#[test]
fn bad_clouds_name_the_file_and_the_problem() {
    let full = ply_binary(false);
    let p = tmp("cut.ply");
    std::fs::write(&p, &full[..full.len() - 20]).unwrap();
    err(&p, "truncated");
    let p = tmp("huge.ply");
    std::fs::write(&p, b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n").unwrap();
    err(&p, "truncated");
    let p = tmp("noxyz.ply");
    std::fs::write(
        &p,
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
    )
    .unwrap();
    err(&p, "lack x, y or z");
    let p = tmp("fmt.ply");
    std::fs::write(&p, b"ply\nformat binary_middle_endian 1.0\nend_header\n").unwrap();
    err(&p, "unknown PLY format");
    let p = tmp("bad.xyz");
    std::fs::write(&p, b"1 2 x\n").unwrap();
    err(&p, "bad number");
    let p = tmp("short.off");
    std::fs::write(&p, b"OFF\n5 0 0\n1 2 3\n").unwrap();
    err(&p, "truncated");
    let p = tmp("allnan.xyz");
    std::fs::write(&p, b"nan nan nan\n").unwrap();
    err(&p, "no finite points");
    let p = tmp("what.stl");
    std::fs::write(&p, b"solid").unwrap();
    err(&p, "unknown cloud format");
    write("le2.ply", &full);
    let gz = std::fs::read(tmp("le2.ply.gz")).unwrap();
    let p = tmp("cut.ply.gz");
    std::fs::write(&p, &gz[..gz.len() / 2]).unwrap();
    err(&p, "gzip");
}

#[test]
fn real_clouds() {
    let cache = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache");
    for (name, n, normals, colors) in [
        ("horse_48485v.ply", 48485, false, true),
        ("dragon_vrip_res2_100250v.ply.gz", 100250, false, false),
        ("kitten_5210p_normals.xyz", 5210, true, false),
    ] {
        let p = cache.join(name);
        assert!(
            p.exists(),
            "{} missing: run data/fetch.sh (scripts/test does)",
            p.display()
        );
        let c = read(&p).unwrap();
        assert_eq!(
            (c.len(), c.nrm.is_some(), c.color.is_some()),
            (n, normals, colors),
            "{name}"
        );
    }
}

/// Runs `f` on a thread and fails the test when it takes more than `secs`.
fn within<T: Send + 'static>(secs: u64, what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(std::time::Duration::from_secs(secs))
        .unwrap_or_else(|_| panic!("{what}: no answer within {secs} s"))
}

fn gz(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

#[test]
fn a_gzip_bomb_is_not_inflated_whole() {
    // a binary PLY of 3 points, followed by 4 GiB of zeros in 64 more gzip members
    let mut ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
    for p in P {
        for v in p {
            ply.extend_from_slice(&v.to_le_bytes());
        }
    }
    let mut bomb = gz(&ply);
    let zeros = gz(&vec![0u8; 64 << 20]);
    for _ in 0..64 {
        bomb.extend_from_slice(&zeros);
    }
    let p = tmp("bomb.ply.gz");
    std::fs::write(&p, &bomb).unwrap();
    let t = std::time::Instant::now();
    let c = within(20, "bomb", move || read(&p));
    let c = c.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(c.pos, P.to_vec());
    assert!(t.elapsed().as_secs_f64() < 2.0, "{:?}", t.elapsed());
}

#[test]
fn ply_element_counts_are_bounded_by_the_file() {
    let xyz = "property float x\nproperty float y\nproperty float z\n";
    let mut one = Vec::new();
    for v in P[0] {
        one.extend_from_slice(&v.to_le_bytes());
    }
    for (fmt, body) in [
        ("binary_little_endian", one.clone()),
        ("ascii", b"1 2 3\n".to_vec()),
    ] {
        // an element with no properties takes no bytes: a small count is skipped
        let mut b =
            format!("ply\nformat {fmt} 1.0\nelement junk 5\nelement vertex 1\n{xyz}end_header\n")
                .into_bytes();
        b.extend_from_slice(&body);
        let p = tmp(&format!("junk5_{fmt}.ply"));
        std::fs::write(&p, &b).unwrap();
        let c = within(10, "junk 5", move || read(&p)).unwrap();
        assert_eq!(c.pos, vec![P[0]]);
        // ... a count of 10^18 is not a file's
        let mut b = format!("ply\nformat {fmt} 1.0\nelement junk 1000000000000000000\nelement vertex 1\n{xyz}end_header\n").into_bytes();
        b.extend_from_slice(&body);
        let p = tmp(&format!("junk18_{fmt}.ply"));
        std::fs::write(&p, &b).unwrap();
        let q = p.clone();
        let e = within(10, "junk 1e18", move || read(&q)).expect_err("1e18 elements");
        let e = e.to_string();
        assert!(
            e.contains("junk") && e.contains("1000000000000000000"),
            "{e}"
        );
        // a list element whose count can't fit
        let mut b = format!("ply\nformat {fmt} 1.0\nelement face 1000000000000\nproperty list uchar int vertex_indices\nelement vertex 1\n{xyz}end_header\n").into_bytes();
        b.extend_from_slice(&body);
        let p = tmp(&format!("face12_{fmt}.ply"));
        std::fs::write(&p, &b).unwrap();
        let q = p.clone();
        let e = within(10, "face 1e12", move || read(&q)).expect_err("1e12 faces");
        assert!(e.to_string().contains("face"), "{e}");
        // faces after the vertices that the file cuts short (a download cut
        // off): refused, though the vertices are whole; a count of 10^18
        // there is walked only as far as the bytes go
        let face = if fmt == "ascii" {
            b"3 0 0 0\n".to_vec()
        } else {
            let mut f = vec![3u8];
            for _ in 0..3 {
                f.extend_from_slice(&0i32.to_le_bytes());
            }
            f
        };
        for (count, name) in [("2", "cut2"), ("1000000000000000000", "cut18")] {
            let mut b = format!("ply\nformat {fmt} 1.0\nelement vertex 1\n{xyz}element face {count}\nproperty list uchar int vertex_indices\nend_header\n").into_bytes();
            b.extend_from_slice(&body);
            b.extend_from_slice(&face);
            let p = tmp(&format!("{name}_{fmt}.ply"));
            std::fs::write(&p, &b).unwrap();
            let q = p.clone();
            let e = within(10, name, move || read(&q)).expect_err("faces cut short");
            assert!(
                matches!(e.kind, pss_io::InputErrorKind::Truncated(_))
                    && e.to_string().contains("face"),
                "{e}"
            );
            // whole, it reads
            if count == "2" {
                b.extend_from_slice(&face);
                std::fs::write(&p, &b).unwrap();
                assert_eq!(read(&p).unwrap().pos, vec![P[0]]);
            }
        }
    }
}

#[test]
fn ply_list_counts_must_be_integers() {
    for (i, ty) in ["float", "double", "float32"].into_iter().enumerate() {
        let p = tmp(&format!("flist{i}.ply"));
        let mut b = format!("ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nproperty list {ty} int idx\nend_header\n").into_bytes();
        for v in P[0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&[0; 8]);
        std::fs::write(&p, &b).unwrap();
        err(&p, "list count");
        let p = tmp(&format!("flist{i}a.ply"));
        std::fs::write(&p, format!("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nproperty list {ty} int idx\nend_header\n1 2 3 0\n")).unwrap();
        err(&p, "list count");
    }
    // ascii: a list count that is not a count, or longer than the line
    for (i, l) in ["1 2 3 x 1", "1 2 3 1.5 1 1", "1 2 3 5 1 1"]
        .into_iter()
        .enumerate()
    {
        let p = tmp(&format!("alist{i}.ply"));
        std::fs::write(&p, format!("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nproperty list uchar int idx\nend_header\n{l}\n")).unwrap();
        err(&p, "list");
    }
    // binary: a negative count
    let p = tmp("neglist.ply");
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nproperty list char int idx\nend_header\n".to_vec();
    for v in P[0] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b.push(0xff);
    std::fs::write(&p, &b).unwrap();
    err(&p, "negative");
}

#[test]
fn xyz_columns_are_normals_or_colours() {
    let rows = |extra: [&str; 3]| {
        P.iter()
            .zip(extra)
            .map(|(p, e)| format!("{} {} {} {e}\n", p[0], p[1], p[2]))
            .collect::<String>()
    };
    // 8-bit colours
    let p = write("rgb.xyz", rows(["255 0 10", "0 128 0", "7 7 7"]).as_bytes());
    for q in [p.clone(), tmp("rgb.xyz.gz")] {
        let c = read(&q).unwrap();
        assert_eq!(c.pos, P.to_vec());
        assert!(c.nrm.is_none(), "colours are not normals");
        assert_eq!(c.color.unwrap(), vec![[255, 0, 10], [0, 128, 0], [7, 7, 7]]);
    }
    // colours as floats in [0, 1]
    let c = read(&write(
        "frgb.xyz",
        rows(["1 0 0.5", "0.2 0.2 0.2", "0 0 0"]).as_bytes(),
    ))
    .unwrap();
    assert_eq!(
        c.color.unwrap(),
        vec![[255, 0, 128], [51, 51, 51], [0, 0, 0]]
    );
    assert!(c.nrm.is_none());
    // unit normals (and a zero one: no hint)
    let p = write("nrm.xyz", rows(["0 0 1", "0.6 0.8 0", "0 0 0"]).as_bytes());
    check(&p, true, false);
    // neither: refused
    let p = tmp("what.xyz");
    std::fs::write(&p, rows(["2 3 4", "300 0 0", "1.5 0 0"])).unwrap();
    err(&p, "neither");
    // nine columns: normals and colours
    let p = write(
        "nine.xyz",
        rows(["0 0 1 10 20 30", "0 1 0 10 20 30", "1 0 0 10 20 30"]).as_bytes(),
    );
    check(&p, true, true);
    // other column counts are refused, as are rows unlike the first
    for (i, extra) in [
        ["1", "1", "1"],
        ["1 2", "1 2", "1 2"],
        ["1 2 3 4", "1 2 3 4", "1 2 3 4"],
    ]
    .into_iter()
    .enumerate()
    {
        let p = tmp(&format!("cols{i}.xyz"));
        std::fs::write(&p, rows(extra)).unwrap();
        err(&p, "columns");
    }
    let p = tmp("ragged.xyz");
    std::fs::write(&p, rows(["0 0 1", "", "1 0 0"])).unwrap();
    err(&p, "line 2");
    // a first line naming the columns: any count, in any order, other
    // columns (intensity) left aside
    let named = |head: &str, extra: [&str; 3]| {
        let body: String = P
            .iter()
            .zip(extra)
            .map(|(p, e)| format!("{e} {} {} {}\n", p[2], p[0], p[1]))
            .collect();
        format!("{head}\n{body}")
    };
    let p = write(
        "named4.xyz",
        named("Intensity Z X Y", ["5", "6", "7"]).as_bytes(),
    );
    let c = read(&p).unwrap();
    assert_eq!(c.pos, P.to_vec());
    assert!(c.nrm.is_none() && c.color.is_none());
    let p = write(
        "named-rgb.xyz",
        named(
            "red,green,blue,i,z,x,y",
            ["255,0,10,1", "0,128,0,2", "7,7,7,3"],
        )
        .as_bytes(),
    );
    let c = read(&p).unwrap();
    assert_eq!(c.pos, P.to_vec());
    assert_eq!(c.color.unwrap(), vec![[255, 0, 10], [0, 128, 0], [7, 7, 7]]);
    let p = write(
        "named-n.xyz",
        named("nz ny nx a z x y", ["1 0 0 9", "0 1 0 9", "0 0 1 9"]).as_bytes(),
    );
    let c = read(&p).unwrap();
    assert_eq!(c.pos, P.to_vec());
    assert_eq!(
        c.nrm.unwrap(),
        vec![[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]
    );
    // a header without x y z, with part of a normal, a column twice; rows
    // unlike the header
    for (i, (head, why)) in [
        ("a b c", "names no x, y and z"),
        ("x y z nx ny", "part of a normal"),
        ("x y z x", "twice"),
        ("x y z w v", "under a header of 5"),
    ]
    .into_iter()
    .enumerate()
    {
        let p = tmp(&format!("badhead{i}.xyz"));
        std::fs::write(&p, named(head, ["1", "2", "3"])).unwrap();
        err(&p, why);
    }
}

#[test]
fn infinite_points_are_counted_as_non_finite() {
    let p = tmp("inf.xyz");
    std::fs::write(&p, b"inf 0 0\n0 -inf 0\n").unwrap();
    err(&p, "2 dropped as non-finite (NaN or Inf)");
    let p = tmp("inf.ply");
    std::fs::write(&p, b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1e39 0 0\n").unwrap();
    err(&p, "non-finite (NaN or Inf)");
}
