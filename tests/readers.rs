//! Volume readers: every format, type, byte order and encoding round-trips;
//! every bad input gives one error naming the file and the problem.

use pss_core::{DType, Volume};
use pss_io::nrrd::{self, Encoding};
use pss_io::raw::RawOptions;
use pss_io::{nifti, read_volume};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pss-readers-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// A small volume whose values fit every type (0..=120, integers).
fn small() -> Volume {
    let dims = [5, 4, 3];
    let data = (0..60).map(|i| ((i * 7) % 121) as f32).collect();
    Volume {
        dims,
        spacing: [0.5, 0.75, 2.0],
        origin: [-10.0, 3.5, 7.25],
        data,
        dtype: DType::U8,
    }
}

fn same(a: &Volume, b: &Volume) {
    assert_eq!(a.dims, b.dims);
    assert_eq!(a.data, b.data);
    for i in 0..3 {
        assert!(
            (a.spacing[i] - b.spacing[i]).abs() < 1e-6,
            "spacing {:?} vs {:?}",
            a.spacing,
            b.spacing
        );
        assert!(
            (a.origin[i] - b.origin[i]).abs() < 1e-5,
            "origin {:?} vs {:?}",
            a.origin,
            b.origin
        );
    }
}

fn err_of(path: &Path) -> String {
    let e = read_volume(path, &RawOptions::default()).expect_err("bad input must fail");
    let s = e.to_string();
    assert!(
        s.starts_with(&path.display().to_string()),
        "error must name the file: {s}"
    );
    assert!(!s.contains('\n'), "one line: {s}");
    s
}

#[test]
fn nrrd_every_type_endian_encoding() {
    let v = small();
    for t in DType::ALL {
        for big in [false, true] {
            for enc in [Encoding::Raw, Encoding::Gzip] {
                let p = tmp(&format!("v_{}_{big}_{enc:?}.nrrd", t.short()));
                nrrd::write(&p, &v, t, enc, big, None).unwrap();
                let r = read_volume(&p, &RawOptions::default()).unwrap();
                assert_eq!(r.dtype, t);
                same(&v, &r);
            }
        }
    }
}

#[test]
fn nrrd_detached_header() {
    let v = small();
    let p = tmp("det.nhdr");
    nrrd::write(
        &p,
        &v,
        DType::I16,
        Encoding::Raw,
        true,
        Some(&tmp("det.raw")),
    )
    .unwrap();
    same(&v, &read_volume(&p, &RawOptions::default()).unwrap());
}

#[test]
fn nrrd_spacings_ascii_and_flipped_axes() {
    let p = tmp("ascii.nrrd");
    std::fs::write(&p, "NRRD0004\n# comment\ntype: float\ndimension: 3\nsizes: 2 1 2\nspacings: 2 3 4\nkey:=value\nencoding: ascii\n\n1 2\n3 4.5\n").unwrap();
    let v = read_volume(&p, &RawOptions::default()).unwrap();
    assert_eq!(v.data, vec![1.0, 2.0, 3.0, 4.5]);
    assert_eq!(v.spacing, [2.0, 3.0, 4.0]);
    // a negative x direction: data reversed along x, origin moved, same world positions
    let p = tmp("flip.nrrd");
    std::fs::write(&p, "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 3 1 1\nspace directions: (-2,0,0) (0,1,0) (0,0,1)\nspace origin: (10,0,0)\nencoding: raw\n\n\x01\x02\x03").unwrap();
    let v = read_volume(&p, &RawOptions::default()).unwrap();
    assert_eq!(v.spacing[0], 2.0);
    assert_eq!(v.origin[0], 6.0);
    assert_eq!(v.data, vec![3.0, 2.0, 1.0]);
}

#[test]
fn nifti_every_type_endian_and_gzip() {
    let v = small();
    for t in DType::ALL {
        for big in [false, true] {
            for name in ["v.nii", "v.nii.gz"] {
                let p = tmp(&format!("{}_{big}_{name}", t.short()));
                nifti::write(&p, &v, t, big).unwrap();
                let r = read_volume(&p, &RawOptions::default()).unwrap();
                assert_eq!(r.dtype, t);
                same(&v, &r);
            }
        }
    }
}

/// Patches little-endian header fields of a written .nii.
fn patch(p: &Path, f: impl FnOnce(&mut Vec<u8>)) {
    let mut b = std::fs::read(p).unwrap();
    f(&mut b);
    std::fs::write(p, b).unwrap();
}

#[test]
fn nifti_scaling_and_qform() {
    let v = small();
    let p = tmp("scl.nii");
    nifti::write(&p, &v, DType::U8, false).unwrap();
    patch(&p, |b| {
        b[112..116].copy_from_slice(&2.0f32.to_le_bytes());
        b[116..120].copy_from_slice(&(-1.0f32).to_le_bytes());
    });
    let r = read_volume(&p, &RawOptions::default()).unwrap();
    assert_eq!(r.data[3], v.data[3] * 2.0 - 1.0);
    // qform only: identity quaternion, offsets, pixdim spacing; qfac -1 flips z
    patch(&p, |b| {
        b[112..116].copy_from_slice(&0.0f32.to_le_bytes());
        b[252..254].copy_from_slice(&1i16.to_le_bytes());
        b[254..256].copy_from_slice(&0i16.to_le_bytes());
        b[268..272].copy_from_slice(&1.0f32.to_le_bytes());
        b[272..276].copy_from_slice(&2.0f32.to_le_bytes());
        b[276..280].copy_from_slice(&3.0f32.to_le_bytes());
        b[76..80].copy_from_slice(&(-1.0f32).to_le_bytes());
    });
    let r = read_volume(&p, &RawOptions::default()).unwrap();
    assert_eq!(r.spacing, [0.5, 0.75, 2.0]);
    assert_eq!(r.origin, [1.0, 2.0, 3.0 - 2.0 * 2.0]);
    assert_eq!(r.data[0], v.data[v.index(0, 0, 2)]);
}

#[test]
fn raw_with_flags_and_by_name() {
    let v = small();
    let mut bytes = Vec::new();
    for &x in &v.data {
        DType::U16.encode(x, true, &mut bytes);
    }
    let p = tmp("plain.bin");
    std::fs::write(&p, &bytes).unwrap();
    let o = RawOptions {
        dims: Some([5, 4, 3]),
        dtype: Some(DType::U16),
        spacing: Some([0.5, 0.75, 2.0]),
        origin: Some([-10.0, 3.5, 7.25]),
        big_endian: true,
    };
    same(&v, &read_volume(&p, &o).unwrap());
    let mut le = Vec::new();
    for &x in &v.data {
        DType::U8.encode(x, false, &mut le);
    }
    let p = tmp("engine_5x4x3_uint8.raw");
    std::fs::write(&p, &le).unwrap();
    let r = read_volume(&p, &RawOptions::default()).unwrap();
    assert_eq!((r.dims, r.dtype, &r.data), (v.dims, DType::U8, &v.data));
}

#[test]
fn bad_inputs_name_the_file_and_the_problem() {
    let v = small();
    let good = tmp("good.nrrd");
    nrrd::write(&good, &v, DType::U16, Encoding::Raw, false, None).unwrap();
    let bytes = std::fs::read(&good).unwrap();

    let p = tmp("truncated.nrrd");
    std::fs::write(&p, &bytes[..bytes.len() - 10]).unwrap();
    assert!(err_of(&p).contains("truncated"));

    let p = tmp("extra.nrrd");
    let mut b = bytes.clone();
    b.extend_from_slice(&[0; 8]);
    std::fs::write(&p, &b).unwrap();
    assert!(err_of(&p).contains("describe"));

    let text = String::from_utf8_lossy(&bytes[..bytes.iter().position(|&c| c == b'\n').unwrap()])
        .to_string();
    assert!(text.starts_with("NRRD"));
    let header = |sizes: &str, ty: &str, enc: &str| {
        format!("NRRD0004\ntype: {ty}\ndimension: 3\nsizes: {sizes}\nencoding: {enc}\n\n")
    };
    let p = tmp("overflow.nrrd");
    std::fs::write(
        &p,
        header("4294967296 4294967296 4294967296", "uchar", "raw"),
    )
    .unwrap();
    assert!(err_of(&p).contains("overflow"));
    let p = tmp("huge.nrrd");
    std::fs::write(&p, header("100000 100000 100000", "float", "raw")).unwrap();
    assert!(err_of(&p).contains("memory"));
    let p = tmp("type.nrrd");
    std::fs::write(&p, header("2 2 2", "complex", "raw")).unwrap();
    assert!(err_of(&p).contains("unknown type"));
    let p = tmp("enc.nrrd");
    std::fs::write(&p, header("2 2 2", "uchar", "bzip2")).unwrap();
    assert!(err_of(&p).contains("unsupported encoding"));
    let p = tmp("magic.nrrd");
    std::fs::write(&p, "hello").unwrap();
    assert!(err_of(&p).contains("not a NRRD"));

    // a gzip stream cut short
    let gz = tmp("gz.nrrd");
    nrrd::write(&gz, &small(), DType::F32, Encoding::Gzip, false, None).unwrap();
    let b = std::fs::read(&gz).unwrap();
    let p = tmp("gzcut.nrrd");
    std::fs::write(&p, &b[..b.len() - 30]).unwrap();
    assert!(err_of(&p).contains("ends early"), "{}", err_of(&p));

    // NIfTI: truncated data, bad datatype, not NIfTI
    let n = tmp("n.nii");
    nifti::write(&n, &v, DType::F32, false).unwrap();
    let b = std::fs::read(&n).unwrap();
    let p = tmp("ncut.nii");
    std::fs::write(&p, &b[..b.len() - 4]).unwrap();
    assert!(err_of(&p).contains("truncated"));
    let p = tmp("ntype.nii");
    let mut c = b.clone();
    c[70..72].copy_from_slice(&1i16.to_le_bytes());
    std::fs::write(&p, &c).unwrap();
    assert!(err_of(&p).contains("datatype"));
    let p = tmp("nnot.nii");
    std::fs::write(&p, vec![0u8; 400]).unwrap();
    assert!(err_of(&p).contains("not a NIfTI"));
    let p = tmp("ngzcut.nii.gz");
    nifti::write(&p, &v, DType::F32, false).unwrap();
    let b = std::fs::read(&p).unwrap();
    std::fs::write(&p, &b[..b.len() / 2]).unwrap();
    assert!(err_of(&p).contains("ends early"));

    // raw: wrong size, no dims
    let p = tmp("bad_5x4x3_uint16.raw");
    std::fs::write(&p, [0u8; 7]).unwrap();
    assert!(err_of(&p).contains("need"));
    let p = tmp("mystery.dat");
    std::fs::write(&p, [0u8; 7]).unwrap();
    assert!(err_of(&p).contains("unknown format"));
}

#[test]
fn real_mni_brain() {
    let p =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache/mni152_t1_197x233x189_u8.nii.gz");
    assert!(
        p.exists(),
        "{} missing: run data/fetch.sh mni (scripts/test does)",
        p.display()
    );
    let v = read_volume(&p, &RawOptions::default()).unwrap();
    assert_eq!(v.dims, [197, 233, 189]);
    assert_eq!(v.dtype, DType::U8);
    assert_eq!(v.spacing, [1.0, 1.0, 1.0]);
    assert_eq!(v.origin, [-98.0, -134.0, -72.0]);
    let (lo, hi) = v.value_range().unwrap();
    assert!(lo == 0.0 && hi == 255.0);
}
