//! Cloud readers: PLY ascii / binary little / big endian (with faces, colours,
//! normals), OFF, OBJ, XYZ, each also gzip-compressed; NaN points dropped and
//! counted; bad input names the file; the real horse, dragon and kitten.

use pss_io::cloud::read;
use std::io::Write;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pss-clouds-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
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
