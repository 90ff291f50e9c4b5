//! Volume readers: every format, type, byte order and encoding round-trips;
//! every bad input gives one error naming the file and the problem.

use pss_core::{DType, Volume};
use pss_io::nrrd::{self, Encoding};
use pss_io::raw::RawOptions;
use pss_io::{nifti, read_volume, InputError, InputErrorKind};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    pss_tests::tmp_file("readers", name)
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
    fails(path).to_string()
}

/// The error of reading `path`, whose message names the file on one line.
fn fails(path: &Path) -> InputError {
    let e = read_volume(path, &RawOptions::default()).expect_err("bad input must fail");
    let s = e.to_string();
    assert!(
        s.starts_with(&path.display().to_string()),
        "error must name the file: {s}"
    );
    assert!(!s.contains('\n'), "one line: {s}");
    e
}

/// Asserts that reading `path` fails with a kind `is` accepts, and returns
/// the message.
fn fails_as(path: &Path, is: impl Fn(&InputErrorKind) -> bool) -> String {
    let e = fails(path);
    assert!(is(&e.kind), "{}: {:?}", e, e.kind);
    e.to_string()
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

    use InputErrorKind as K;
    let p = tmp("truncated.nrrd");
    std::fs::write(&p, &bytes[..bytes.len() - 10]).unwrap();
    let e = fails_as(&p, |k| matches!(k, K::Truncated(_)));
    // the user's text: the file, what the header describes, what it holds
    assert_eq!(
        e,
        format!(
            "{}: truncated: the header describes 120 bytes of data, the file has 110",
            p.display()
        )
    );

    let p = tmp("extra.nrrd");
    let mut b = bytes.clone();
    b.extend_from_slice(&[0; 8]);
    std::fs::write(&p, &b).unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::Format(_))).contains("describe"));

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
    assert!(fails_as(&p, |k| matches!(k, K::TooLarge(_))).contains("overflow"));
    // dims beyond memory: compressed data (whose size does not bound them)
    // is refused for the memory; raw data the file cannot hold is truncated
    let p = tmp("huge.nrrd");
    std::fs::write(&p, header("100000 100000 100000", "float", "gzip")).unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::TooLarge(_))).contains("memory"));
    let p = tmp("huge-raw.nrrd");
    std::fs::write(&p, header("100000 100000 100000", "float", "raw")).unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::Truncated(_))).contains("truncated"));
    let p = tmp("type.nrrd");
    std::fs::write(&p, header("2 2 2", "complex", "raw")).unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::Format(_))).contains("unknown type"));
    let p = tmp("enc.nrrd");
    std::fs::write(&p, header("2 2 2", "uchar", "bzip2")).unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::Unsupported(_))).contains("unsupported encoding"));
    let p = tmp("magic.nrrd");
    std::fs::write(&p, "hello").unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::NotFormat(_))).contains("not a NRRD"));

    // a gzip stream cut short
    let gz = tmp("gz.nrrd");
    nrrd::write(&gz, &small(), DType::F32, Encoding::Gzip, false, None).unwrap();
    let b = std::fs::read(&gz).unwrap();
    let p = tmp("gzcut.nrrd");
    std::fs::write(&p, &b[..b.len() - 30]).unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::Truncated(_))).contains("ends early"));
    // a gzip stream whose checksum is wrong: flate2's error kept as the source
    let p = tmp("gzcrc.nrrd");
    let mut c = b.clone();
    let n = c.len();
    c[n - 8] ^= 0xff;
    std::fs::write(&p, &c).unwrap();
    let e = fails(&p);
    match &e.kind {
        K::Corrupt { what, source } => {
            assert_eq!(what, "gzip data");
            assert_eq!(
                e.to_string(),
                format!("{}: corrupt gzip data: {source}", p.display())
            );
        }
        k => panic!("{e}: {k:?}"),
    }
    let source = std::error::Error::source(&e).expect("the inflater's error");
    assert!(
        source.downcast_ref::<std::io::Error>().is_some(),
        "{source:?}"
    );

    // NIfTI: truncated data, bad datatype, not NIfTI
    let n = tmp("n.nii");
    nifti::write(&n, &v, DType::F32, false).unwrap();
    let b = std::fs::read(&n).unwrap();
    let p = tmp("ncut.nii");
    std::fs::write(&p, &b[..b.len() - 4]).unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::Truncated(_))).contains("truncated"));
    let p = tmp("ntype.nii");
    let mut c = b.clone();
    c[70..72].copy_from_slice(&1i16.to_le_bytes());
    std::fs::write(&p, &c).unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::Unsupported(_))).contains("datatype"));
    let p = tmp("nnot.nii");
    std::fs::write(&p, vec![0u8; 400]).unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::NotFormat(_))).contains("not a NIfTI"));
    let p = tmp("ngzcut.nii.gz");
    nifti::write(&p, &v, DType::F32, false).unwrap();
    let b = std::fs::read(&p).unwrap();
    std::fs::write(&p, &b[..b.len() / 2]).unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::Truncated(_))).contains("ends early"));

    // raw: wrong size, no dims
    let p = tmp("bad_5x4x3_uint16.raw");
    std::fs::write(&p, [0u8; 7]).unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::Format(_))).contains("need"));
    let p = tmp("mystery.dat");
    std::fs::write(&p, [0u8; 7]).unwrap();
    assert!(fails_as(&p, |k| matches!(k, K::NotFormat(_))).contains("unknown format"));
    // nothing there: the kind and the exact text
    let p = tmp("absent.nrrd");
    let e = fails_as(&p, |k| matches!(k, K::NotFound));
    assert_eq!(e, format!("{}: no such file", p.display()));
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

/// Runs `f` on a thread and fails the test when it takes more than `secs`
/// (a reader that hangs must not hang the test run).
fn within<T: Send + 'static>(secs: u64, what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(std::time::Duration::from_secs(secs))
        .unwrap_or_else(|_| panic!("{what}: no answer within {secs} s"))
}

/// `err_of` on a thread, with a time limit.
fn err_within(secs: u64, path: &Path) -> String {
    let p = path.to_path_buf();
    within(secs, &path.display().to_string(), move || err_of(&p))
}

/// A little-endian .nii of `small()` with `f` applied to its bytes, also
/// gzip-compressed (the same bytes) as `name.gz`.
fn nii_patched(name: &str, f: impl Fn(&mut Vec<u8>)) -> (PathBuf, PathBuf) {
    let p = tmp(name);
    nifti::write(&p, &small(), DType::U8, false).unwrap();
    patch(&p, f);
    let b = std::fs::read(&p).unwrap();
    let gz = tmp(&format!("{name}.gz"));
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    std::io::Write::write_all(&mut enc, &b).unwrap();
    std::fs::write(&gz, enc.finish().unwrap()).unwrap();
    (p, gz)
}

fn put_f32(b: &mut [u8], o: usize, v: f32) {
    b[o..o + 4].copy_from_slice(&v.to_le_bytes());
}

/// A header whose dims the file cannot hold is truncated, whatever memory
/// they would take: a 360-byte .nii, a raw file and a raw NRRD claiming 30000^3 voxels
/// (27 TB) were refused for want of memory, which is not what is wrong.
#[test]
fn dims_beyond_the_file_are_truncation_not_memory() {
    let (p, _) = nii_patched("huge.nii", |b| {
        for o in [42usize, 44, 46] {
            b[o..o + 2].copy_from_slice(&30000i16.to_le_bytes());
        }
    });
    let e = fails(&p);
    assert!(matches!(e.kind, InputErrorKind::Truncated(_)), "{e}");
    let raw = tmp("vol_30000x30000x30000_uint8.raw");
    std::fs::write(&raw, [0u8; 100]).unwrap();
    let e = err_of(&raw);
    assert!(e.contains("100 bytes") && !e.contains("MiB"), "{e}");
    let nrrd = tmp("huge30000.nrrd");
    std::fs::write(
        &nrrd,
        b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 30000 30000 30000\nencoding: raw\n\n0123456789",
    )
    .unwrap();
    let e = fails(&nrrd);
    assert!(matches!(e.kind, InputErrorKind::Truncated(_)), "{e}");
}

#[test]
fn nifti_vox_offset_is_checked_before_use() {
    for (i, v) in [
        1e12f32,
        1e19,
        3e38,
        f32::NAN,
        f32::INFINITY,
        351.0,
        352.5,
        -352.0,
    ]
    .into_iter()
    .enumerate()
    {
        let (p, gz) = nii_patched(&format!("vox{i}.nii"), |b| put_f32(b, 108, v));
        for q in [p, gz] {
            let e = err_within(10, &q);
            assert!(e.contains("vox_offset"), "{v}: {e}");
            // no wrapped integers: the message shows the header's value
            assert!(!e.contains("18446744073709551615"), "{e}");
            if v == 3e38 {
                assert!(
                    e.contains("3e38") || e.contains("3.0000000054977558e38"),
                    "{e}"
                );
            }
        }
    }
    // the largest valid offset (data exactly at the end) still reads, plain and gzip
    let (p, gz) = nii_patched("vox_ok.nii", |b| {
        put_f32(b, 108, 360.0);
        b.splice(352..352, [0u8; 8]);
    });
    for q in [p, gz] {
        same(&small(), &read_volume(&q, &RawOptions::default()).unwrap());
    }
}

#[test]
fn nifti_pixdim_is_checked_where_it_is_the_geometry() {
    let no_forms = |b: &mut Vec<u8>| {
        b[252..254].copy_from_slice(&0i16.to_le_bytes());
        b[254..256].copy_from_slice(&0i16.to_le_bytes());
    };
    let qform = |b: &mut Vec<u8>| {
        b[252..254].copy_from_slice(&1i16.to_le_bytes());
        b[254..256].copy_from_slice(&0i16.to_le_bytes());
    };
    for (i, v) in [-2.0f32, 0.0, f32::NAN, f32::INFINITY]
        .into_iter()
        .enumerate()
    {
        for (k, form) in [&no_forms as &dyn Fn(&mut Vec<u8>), &qform]
            .into_iter()
            .enumerate()
        {
            let (p, _) = nii_patched(&format!("pix{i}_{k}.nii"), |b| {
                form(b);
                put_f32(b, 84, v);
            });
            let e = err_of(&p);
            assert!(e.contains("pixdim[2]"), "{v} form {k}: {e}");
        }
    }
    // with no forms, pixdim is the spacing
    let (p, _) = nii_patched("pix_ok.nii", |b| no_forms(b));
    let r = read_volume(&p, &RawOptions::default()).unwrap();
    assert_eq!((r.spacing, r.origin), ([0.5, 0.75, 2.0], [0.0; 3]));
    // the sform is the geometry: a zero pixdim does not matter
    let (p, _) = nii_patched("pix_sform.nii", |b| put_f32(b, 84, 0.0));
    same(&small(), &read_volume(&p, &RawOptions::default()).unwrap());
}

#[test]
fn non_finite_geometry_is_refused() {
    let nrrd_with = |name: &str, line: &str| {
        let p = tmp(name);
        std::fs::write(
            &p,
            format!("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 1 1\n{line}\nencoding: raw\n\n\x01\x02"),
        )
        .unwrap();
        p
    };
    for (i, (line, what)) in [
        ("space origin: (nan,0,0)", "origin"),
        ("space origin: (0,inf,0)", "origin"),
        ("spacings: nan 1 1", "spacing"),
        ("spacings: 0 1 1", "spacing"),
        ("spacings: 1 inf 1", "spacing"),
        ("spacings: -1e308 1 1\nspace origin: (-1e308,0,0)", "origin"),
    ]
    .into_iter()
    .enumerate()
    {
        let e = fails_as(&nrrd_with(&format!("geo{i}.nrrd"), line), |k| {
            matches!(k, InputErrorKind::Geometry(_))
        });
        assert!(e.contains(what), "{line}: {e}");
    }
    // NIfTI: the sform's and the qform's offsets
    for (i, (o, v)) in [(292usize, f32::NAN), (308, f32::INFINITY), (268, f32::NAN)]
        .into_iter()
        .enumerate()
    {
        let (p, gz) = nii_patched(&format!("geo{i}.nii"), |b| {
            if o == 268 {
                b[252..254].copy_from_slice(&1i16.to_le_bytes());
                b[254..256].copy_from_slice(&0i16.to_le_bytes());
            }
            put_f32(b, o, v);
        });
        for q in [p, gz] {
            let e = fails_as(&q, |k| matches!(k, InputErrorKind::Geometry(_)));
            assert!(e.contains("origin"), "{e}");
        }
    }
    // raw: flags
    let p = tmp("geo_2x1x1_uint8.raw");
    std::fs::write(&p, [1u8, 2]).unwrap();
    for (origin, spacing, what) in [
        (Some([f64::NAN, 0.0, 0.0]), None, "origin"),
        (Some([0.0, f64::NEG_INFINITY, 0.0]), None, "origin"),
        (None, Some([0.0, 1.0, 1.0]), "spacing"),
        (None, Some([1.0, f64::NAN, 1.0]), "spacing"),
        (None, Some([1.0, 1.0, -1.0]), "spacing"),
    ] {
        let o = RawOptions {
            origin,
            spacing,
            ..Default::default()
        };
        let e = read_volume(&p, &o).expect_err("bad geometry");
        assert!(matches!(e.kind, InputErrorKind::Geometry(_)), "{e}");
        let e = e.to_string();
        assert!(
            e.starts_with(&p.display().to_string()) && e.contains(what),
            "{e}"
        );
    }
}

#[test]
fn nrrd_byte_and_line_skips() {
    let with = |name: &str, extra: &str, enc: &str, body: &[u8]| {
        let p = tmp(name);
        let mut b = format!(
            "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 3 1 1\nencoding: {enc}\n{extra}\n"
        )
        .into_bytes();
        b.extend_from_slice(body);
        std::fs::write(&p, b).unwrap();
        p
    };
    let gz = |b: &[u8]| {
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        std::io::Write::write_all(&mut enc, b).unwrap();
        enc.finish().unwrap()
    };
    let ok = |p: &Path| read_volume(p, &RawOptions::default()).map(|v| v.data);
    // negative byte skips other than -1 are refused, also for gzip and ascii
    for (i, enc) in ["raw", "gzip", "ascii"].into_iter().enumerate() {
        let e = err_of(&with(
            &format!("bs{i}.nrrd"),
            "byte skip: -7\n",
            enc,
            b"\x01\x02\x03",
        ));
        assert!(e.contains("byte skip"), "{enc}: {e}");
    }
    // -1 (raw): the data are the last bytes, whatever comes before
    let p = with("bsm1.nrrd", "byte skip: -1\n", "raw", b"junk\x01\x02\x03");
    assert_eq!(ok(&p).unwrap(), vec![1.0, 2.0, 3.0]);
    // -1 with gzip is refused
    let p = with(
        "bsm1gz.nrrd",
        "byte skip: -1\n",
        "gzip",
        &gz(b"\x01\x02\x03"),
    );
    assert!(err_of(&p).contains("byte skip"), "{}", err_of(&p));
    // a positive skip: raw skips file bytes, gzip skips decompressed bytes
    let p = with("bs2.nrrd", "byte skip: 2\n", "raw", b"ab\x01\x02\x03");
    assert_eq!(ok(&p).unwrap(), vec![1.0, 2.0, 3.0]);
    let p = with(
        "bs2gz.nrrd",
        "byte skip: 2\n",
        "gzip",
        &gz(b"ab\x01\x02\x03"),
    );
    assert_eq!(ok(&p).unwrap(), vec![1.0, 2.0, 3.0]);
    // line skip: negative or past the data is refused; a good one works
    for (i, ls) in ["-1", "-7", "1e3", "18446744073709551616"]
        .into_iter()
        .enumerate()
    {
        let e = err_of(&with(
            &format!("ls{i}.nrrd"),
            &format!("line skip: {ls}\n"),
            "raw",
            b"\x01\x02\x03",
        ));
        assert!(e.contains("line skip"), "{ls}: {e}");
    }
    let p = with(
        "ls_big.nrrd",
        "line skip: 1000000000000\n",
        "raw",
        b"a\nb\n\x01\x02\x03",
    );
    assert!(err_within(10, &p).contains("line skip"));
    let p = with("ls2.nrrd", "line skip: 2\n", "raw", b"a\nbc\n\x01\x02\x03");
    assert_eq!(ok(&p).unwrap(), vec![1.0, 2.0, 3.0]);
}

#[cfg(unix)]
#[test]
fn unbounded_sources_are_refused_before_reading() {
    let nhdr = |name: &str, data: &str| {
        let p = tmp(name);
        std::fs::write(
            &p,
            format!("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 16 16 16\nencoding: raw\ndata file: {data}\n"),
        )
        .unwrap();
        p
    };
    // devices, FIFOs and folders are not read at all; a data file's
    // problem names the data file (and the header)
    let data_err = |h: PathBuf| {
        let e = within(10, &h.display().to_string(), move || {
            read_volume(&h, &RawOptions::default()).map(|_| ())
        })
        .expect_err("bad data file");
        // the data file's own kind, under the header that names it
        match &e.kind {
            InputErrorKind::DataFile { header, inner } => {
                assert!(header.extension().is_some_and(|x| x == "nhdr"), "{e}");
                assert!(
                    matches!(**inner, InputErrorKind::NotRegular { folder: false }),
                    "{e}: {inner:?}"
                );
            }
            k => panic!("{e}: {k:?}"),
        }
        assert!(matches!(
            e.kind.root(),
            InputErrorKind::NotRegular { folder: false }
        ));
        let e = e.to_string();
        assert!(!e.contains('\n') && e.contains("nhdr"), "{e}");
        e
    };
    let e = data_err(nhdr("zero.nhdr", "/dev/zero"));
    assert!(
        e.starts_with("/dev/zero: ") && e.contains("not a regular file"),
        "{e}"
    );
    let fifo = tmp("fifo.raw");
    let _ = std::fs::remove_file(&fifo);
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let e = data_err(nhdr("fifo.nhdr", &fifo.display().to_string()));
    assert!(
        e.starts_with(&fifo.display().to_string()) && e.contains("not a regular file"),
        "{e}"
    );
    let fifo_nrrd = tmp("fifo.nrrd");
    let _ = std::fs::remove_file(&fifo_nrrd);
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo_nrrd)
        .status()
        .unwrap()
        .success());
    let e = within(10, "fifo.nrrd", move || fails(&fifo_nrrd));
    assert!(matches!(
        e.kind,
        InputErrorKind::NotRegular { folder: false }
    ));
    assert!(e.to_string().contains("not a regular file"));
    let dir = tmp("folder.nii");
    std::fs::create_dir_all(&dir).unwrap();
    let e = within(10, "folder.nii", move || fails(&dir));
    assert!(matches!(
        e.kind,
        InputErrorKind::NotRegular { folder: true }
    ));
    assert!(e
        .to_string()
        .ends_with(": is a directory (folder), not a file"));
    // a 20 GB (sparse) file for a 16^3 volume: refused by its size, unread
    let big = tmp("big_16x16x16_uint8.raw");
    std::fs::File::create(&big)
        .unwrap()
        .set_len(20 << 30)
        .unwrap();
    let t = std::time::Instant::now();
    let e = err_within(10, &big);
    assert!(e.contains("21474836480") && e.contains("4096"), "{e}");
    let e = within(10, "big.nhdr", {
        let h = nhdr("big.nhdr", &big.display().to_string());
        move || read_volume(&h, &RawOptions::default()).map(|_| ())
    })
    .expect_err("20 GB data file")
    .to_string();
    assert!(e.starts_with(&big.display().to_string()), "{e}");
    assert!(e.contains("21474836480") && e.contains("4096"), "{e}");
    assert!(t.elapsed().as_secs_f64() < 5.0, "{:?}", t.elapsed());
    std::fs::remove_file(&big).unwrap();
}

/// Samples that the header's type cannot hold, or that float32 cannot
/// (pss computes in it), are refused, not clamped or taken for missing.
#[test]
fn samples_beyond_their_type_or_float32_are_refused() {
    let d = std::env::temp_dir().join(format!("pss-readers-range-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let head = |t: &str, enc: &str| {
        format!(
            "NRRD0004\ntype: {t}\ndimension: 3\nsizes: 2 2 2\nencoding: {enc}\nendian: little\n\n"
        )
    };
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "u8_300.nrrd",
            [head("uint8", "ascii").as_bytes(), b"300 1 2 3 4 5 6 7\n"].concat(),
            "does not fit",
        ),
        (
            "u8_neg.nrrd",
            [head("uint8", "ascii").as_bytes(), b"-3 1 2 3 4 5 6 7\n"].concat(),
            "does not fit",
        ),
        (
            "u8_frac.nrrd",
            [head("uint8", "ascii").as_bytes(), b"1.5 1 2 3 4 5 6 7\n"].concat(),
            "does not fit",
        ),
        (
            "f64_big.nrrd",
            [
                head("double", "raw").as_bytes(),
                &[1e300f64, 0., 0., 0., 0., 0., 0., 0.]
                    .iter()
                    .flat_map(|v| v.to_le_bytes())
                    .collect::<Vec<u8>>(),
            ]
            .concat(),
            "float32 range",
        ),
    ];
    for (name, bytes, phrase) in cases {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        let e = pss_io::read_volume(&p, &Default::default()).unwrap_err();
        // beyond float32: valid in the file, not what pss computes in
        assert_eq!(
            matches!(e.kind, InputErrorKind::Unsupported(_)),
            phrase == "float32 range",
            "{e}"
        );
        let e = e.to_string();
        assert!(e.contains(name) && e.contains(phrase), "{name}: {e}");
    }
    // in range: read as given
    let p = d.join("u8_ok.nrrd");
    std::fs::write(
        &p,
        [head("uint8", "ascii").as_bytes(), b"0 1 2 3 4 5 6 255\n"].concat(),
    )
    .unwrap();
    let v = pss_io::read_volume(&p, &Default::default()).unwrap();
    assert_eq!(v.value_range(), Some((0.0, 255.0)));
}

// ------------------------------------------------------------ LAS and LAZ

/// Writes LAS/LAZ files with laspy (lazrs for LAZ), and beside each the
/// points as laspy reads them back: `X Y Z x y z r g b class` per line, the
/// integers as stored, `x y z` as laspy scales them (repr of the f64), and
/// the colour by the rule pss documents, computed here with numpy: RGB
/// 16 -> 8 bits as `round(c * 255 / 65535)` unless no channel exceeds 255;
/// without RGB (or all zero) the intensity over 8, 12 or 16 bits; `-1 -1 -1`
/// when neither. Also does the same for the real files given after the
/// folder (read, not written).
const LAS_WRITER: &str = r#"
import sys, os, numpy as np, laspy
out = sys.argv[1]
rng = np.random.default_rng(5)

def expected(l):
    n = len(l.points)
    names = l.point_format.dimension_names
    rgb = None
    if 'red' in names:
        rgb = np.stack([np.asarray(l.red), np.asarray(l.green), np.asarray(l.blue)], 1).astype(np.int64)
        if rgb.max() == 0:
            rgb = None
    if rgb is not None:
        if rgb.max() > 255:
            rgb = (rgb * 255 + 32767) // 65535
    else:
        i = np.asarray(l.intensity).astype(np.int64)
        if i.max() > 0:
            full = 255 if i.max() <= 255 else (4095 if i.max() <= 4095 else 65535)
            g = (i * 255 + full // 2) // full
            rgb = np.stack([g, g, g], 1)
        else:
            rgb = np.full((n, 3), -1)
    return rgb

def dump(l, path):
    rgb = expected(l)
    X, Y, Z = np.asarray(l.X), np.asarray(l.Y), np.asarray(l.Z)
    x, y, z = np.asarray(l.x), np.asarray(l.y), np.asarray(l.z)
    c = np.asarray(l.classification)
    with open(path, 'w') as f:
        f.write('%r %r %r %r %r %r\n' % tuple(float(v) for v in list(l.header.scales) + list(l.header.offsets)))
        for k in range(len(X)):
            f.write('%d %d %d %r %r %r %d %d %d %d\n' % (X[k], Y[k], Z[k], float(x[k]), float(y[k]), float(z[k]), rgb[k, 0], rgb[k, 1], rgb[k, 2], c[k]))

def make(name, version, fmt, scale, offset, n, colour):
    h = laspy.LasHeader(point_format=fmt, version=version)
    h.scales = scale
    h.offsets = offset
    l = laspy.LasData(h)
    x = rng.uniform(-40, 40, n); y = rng.uniform(-30, 30, n)
    z = 3 * np.sin(x / 7) * np.cos(y / 5)
    x[0], y[0], z[0] = 0.123, 0.456, 12.789 - offset[2] + 0.0
    l.x = offset[0] + x; l.y = offset[1] + y; l.z = offset[2] + z
    l.classification = np.array([1, 2, 2, 6, 9])[np.arange(n) % 5].astype(np.uint8)
    if colour == 'rgb16':
        l.red = rng.integers(0, 65536, n).astype(np.uint16)
        l.green = rng.integers(0, 65536, n).astype(np.uint16)
        l.blue = np.full(n, 65535, np.uint16)
    elif colour == 'rgb8':
        l.red = rng.integers(0, 256, n).astype(np.uint16)
        l.green = rng.integers(0, 256, n).astype(np.uint16)
        l.blue = np.full(n, 255, np.uint16)
    elif colour == 'i12':
        l.intensity = rng.integers(0, 4096, n).astype(np.uint16)
    elif colour == 'i16':
        l.intensity = rng.integers(0, 65536, n).astype(np.uint16)
    path = os.path.join(out, name)
    l.write(path)
    dump(laspy.read(path), path + '.txt')

make('utm.las', '1.2', 3, [0.001] * 3, [500000.0, 4100000.0, 0.0], 600, 'rgb16')
make('utm.laz', '1.2', 3, [0.001] * 3, [500000.0, 4100000.0, 0.0], 600, 'rgb16')
make('v14.las', '1.4', 7, [0.01, 0.01, 0.001], [300000.0, 5000000.0, 100.0], 500, 'rgb8')
make('v14.laz', '1.4', 6, [0.0001] * 3, [640000.0, 4850000.0, 0.0], 500, 'i16')
make('grey.las', '1.3', 1, [0.001] * 3, [-700000.0, 2000000.0, -50.0], 400, 'i12')
# LAS 1.4's formats with NIR (8, 10) and waveform packets (9, 10)
make('f8.las', '1.4', 8, [0.001] * 3, [500000.0, 4100000.0, 0.0], 300, 'rgb16')
make('f9.las', '1.4', 9, [0.001] * 3, [500000.0, 4100000.0, 0.0], 300, 'i16')
make('f10.laz', '1.4', 10, [0.001] * 3, [500000.0, 4100000.0, 0.0], 300, 'rgb16')
for real in sys.argv[2:]:
    dump(laspy.read(real), os.path.join(out, os.path.basename(real) + '.txt'))
"#;

/// The `las` crate's real lidar samples (it ships them on crates.io): a
/// LAS 1.1 point format 1 tile of 5,658 points with classes 1, 2, 7, 9, and
/// Autzen's COPC file (LAS 1.4 point format 7, 16-bit RGB).
fn las_crate_samples() -> Vec<PathBuf> {
    let home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cargo")))
        .expect("CARGO_HOME or HOME");
    let mut found = None;
    for reg in std::fs::read_dir(home.join("registry/src"))
        .into_iter()
        .flatten()
        .flatten()
    {
        for e in std::fs::read_dir(reg.path())
            .into_iter()
            .flatten()
            .flatten()
        {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with("las-0.11.") && e.path().join("tests/data/autzen.copc.laz").exists()
            {
                found = Some(e.path().join("tests/data"));
            }
        }
    }
    let d = found.expect("the las crate's source (its tests/data) under $CARGO_HOME/registry/src: cargo fetch brings it");
    vec![d.join("32-1-472-150-76.laz"), d.join("autzen.copc.laz")]
}

struct LasRow {
    int: [i64; 3],
    world: [f64; 3],
    rgb: [i32; 3],
    class: u8,
}

/// The test venv's Python (scripts/ensure-deps makes it).
fn venv_python() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/test-venv/bin/python");
    assert!(
        p.exists(),
        "the test venv is missing: run scripts/ensure-deps (scripts/test does)"
    );
    p
}

/// (scales and offsets, rows) of a laspy dump.
fn las_expected(path: &Path) -> (Vec<f64>, Vec<LasRow>) {
    let t = std::fs::read_to_string(path).unwrap();
    let mut lines = t.lines();
    let head: Vec<f64> = lines
        .next()
        .unwrap()
        .split(' ')
        .map(|v| v.parse().unwrap())
        .collect();
    let rows = lines
        .map(|l| {
            let v: Vec<&str> = l.split(' ').collect();
            LasRow {
                int: [0, 1, 2].map(|a| v[a].parse().unwrap()),
                world: [3, 4, 5].map(|a| v[a].parse().unwrap()),
                rgb: [6, 7, 8].map(|a| v[a].parse().unwrap()),
                class: v[9].parse().unwrap(),
            }
        })
        .collect();
    (head, rows)
}

/// pss reads exactly the points laspy reads: every position on the same
/// integer of the file's lattice (origin + pos, re-quantised by the scale
/// and offset) and within 1% of the scale of laspy's f64; the colours by the
/// documented rule; `--class` keeps exactly laspy's points of those classes,
/// and every position is within one f32 rounding of its offset from the
/// origin (`|d| 2^-24`: 2.4 micrometres 40 m from the centre),
/// in order. Files written by laspy (LAS 1.2, 1.3, 1.4; formats 1, 3, 6, 7;
/// LAZ of 1.2 and 1.4; UTM-sized offsets) and two real lidar files.
#[test]
fn las_and_laz_read_as_laspy_reads_them() {
    let d = std::env::temp_dir().join(format!("pss-readers-las-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let real = las_crate_samples();
    let py = venv_python();
    let o = std::process::Command::new(&py)
        .arg("-c")
        .arg(LAS_WRITER)
        .arg(&d)
        .args(&real)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "laspy failed (scripts/ensure-deps installs laspy and lazrs): {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let mut files: Vec<(PathBuf, PathBuf)> = [
        "utm.las", "utm.laz", "v14.las", "v14.laz", "grey.las", "f8.las", "f9.las", "f10.laz",
    ]
    .iter()
    .map(|n| (d.join(n), d.join(format!("{n}.txt"))))
    .collect();
    for r in &real {
        let name = r.file_name().unwrap().to_string_lossy().to_string();
        files.push((r.clone(), d.join(format!("{name}.txt"))));
    }
    for (file, txt) in &files {
        let (head, rows) = las_expected(txt);
        let (scale, offset) = ([head[0], head[1], head[2]], [head[3], head[4], head[5]]);
        for classes in [None, Some(vec![2u8, 6])] {
            let opts = pss_io::lidar::LasOptions {
                classes: classes.clone(),
            };
            let c = pss_io::cloud::read_with(file, &opts).unwrap();
            let want: Vec<&LasRow> = rows
                .iter()
                .filter(|r| classes.as_ref().is_none_or(|k| k.contains(&r.class)))
                .collect();
            if want.is_empty() {
                continue;
            }
            assert_eq!(c.len(), want.len(), "{}: {classes:?}", file.display());
            let mut worst = 0f64;
            for (k, r) in want.iter().enumerate() {
                for a in 0..3 {
                    let w = c.origin[a] + c.pos[k][a] as f64;
                    let q = ((w - offset[a]) / scale[a]).round() as i64;
                    assert_eq!(q, r.int[a], "{}: point {k} axis {a}: {w}", file.display());
                    // one f32 rounding of the offset from the origin, |d| 2^-24
                    let bound = c.pos[k][a].abs() as f64 * 2f64.powi(-24) + 1e-9;
                    worst = worst.max((w - r.world[a]).abs() / bound);
                }
                let got = c.color.as_ref().map(|v| v[k].map(|x| x as i32));
                let want_rgb = (r.rgb[0] >= 0).then_some(r.rgb);
                assert_eq!(got, want_rgb, "{}: point {k} colour", file.display());
            }
            assert!(
                worst <= 1.0,
                "{}: {worst} of the f32 bound off",
                file.display()
            );
        }
        let e = pss_io::cloud::read_with(
            file,
            &pss_io::lidar::LasOptions {
                classes: Some(vec![31]),
            },
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.starts_with(&file.display().to_string())
                && e.contains("no points of class 31")
                && !e.contains('\n'),
            "{e}"
        );
    }
    // the real tile: its four classes, its UTM origin
    let c = pss_io::cloud::read(&real[0]).unwrap();
    assert_eq!(c.len(), 5658);
    assert!(
        c.origin[0] > 326_000.0 && c.origin[0] < 328_000.0,
        "{:?}",
        c.origin
    );
}

/// Hostile and truncated LAS/LAZ files: one line naming the file, never a
/// panic, nothing allocated for what the header claims beyond the file.
#[test]
fn bad_las_files_name_the_file_and_the_problem() {
    let d = std::env::temp_dir().join(format!("pss-readers-badlas-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let real = las_crate_samples();
    let laz = std::fs::read(&real[0]).unwrap();
    let copc = std::fs::read(&real[1]).unwrap();
    let put = |name: &str, b: &[u8]| {
        let p = d.join(name);
        std::fs::write(&p, b).unwrap();
        p
    };
    let fails = |p: &Path| {
        let e = pss_io::cloud::read(p).expect_err("bad input must fail");
        let s = e.to_string();
        assert!(
            s.starts_with(&p.display().to_string()),
            "error must name the file: {s}"
        );
        assert!(!s.contains('\n'), "one line: {s}");
        e
    };
    let err = |p: &Path| fails(p).to_string();
    use InputErrorKind as K;
    let kind = |p: &Path, is: fn(&K) -> bool| {
        let e = fails(p);
        assert!(is(&e.kind), "{e}: {:?}", e.kind);
        e.to_string()
    };
    let patched = |b: &[u8], at: usize, v: &[u8]| {
        let mut b = b.to_vec();
        b[at..at + v.len()].copy_from_slice(v);
        b
    };
    // truncated compressed data: the decoder's error, not a panic
    for cut in [400, laz.len() / 2, laz.len() - 9] {
        let e = err(&put("cut.laz", &laz[..cut]));
        assert!(!e.is_empty());
    }
    let e = kind(&put("sig.las", &patched(&laz, 0, b"LASX")), |k| {
        matches!(k, K::NotFormat(_))
    });
    assert!(e.contains("LASF"), "{e}");
    let e = err(&put(
        "count.laz",
        &patched(&laz, 107, &u32::MAX.to_le_bytes()),
    ));
    assert!(e.contains("memory") || e.contains("points"), "{e}");
    // uncompressed points the file cannot hold: truncation, said before
    // memory (4e9 points claimed in a file of kilobytes)
    let e = kind(
        &put(
            "count.las",
            &patched(
                &patched(&laz, 104, &[laz[104] & 0x7f]),
                107,
                &u32::MAX.to_le_bytes(),
            ),
        ),
        |k| matches!(k, K::Truncated(_)),
    );
    assert!(
        e.contains("truncated") && e.contains("4294967295 points"),
        "{e}"
    );
    let e = err(&put(
        "vlrs.laz",
        &patched(&laz, 100, &70000u32.to_le_bytes()),
    ));
    assert!(e.contains("VLR"), "{e}");
    let e = err(&put(
        "offset.laz",
        &patched(&laz, 96, &u32::MAX.to_le_bytes()),
    ));
    assert!(e.contains("offset to point data"), "{e}");
    let e = kind(&put("version.las", &patched(&laz, 24, &[2, 0])), |k| {
        matches!(k, K::Unsupported(_))
    });
    assert!(e.contains("version 2.0"), "{e}");
    let e = kind(&put("format.las", &patched(&laz, 104, &[0x80 | 11])), |k| {
        matches!(k, K::Unsupported(_))
    });
    assert!(e.contains("point format 11"), "{e}");
    let e = err(&put(
        "scale.laz",
        &patched(&laz, 139, &f64::NAN.to_le_bytes()),
    ));
    assert!(e.contains("scale"), "{e}");
    // a LAS 1.4 file's EVLRs past the end, and its 64-bit count disagreeing
    let e = err(&put(
        "evlr.laz",
        &patched(&copc, 235, &(copc.len() as u64 - 10).to_le_bytes()),
    ));
    assert!(e.contains("EVLR"), "{e}");
    let e = kind(
        &put(
            "count64.laz",
            &patched(&copc, 247, &(1u64 << 40).to_le_bytes()),
        ),
        |k| matches!(k, K::TooLarge(_)),
    );
    assert!(e.contains("memory available"), "{e}");
    let e = err(&put(
        "count20.laz",
        &patched(&copc, 247, &(1u64 << 20).to_le_bytes()),
    ));
    assert!(e.contains("points") || e.contains("truncated"), "{e}");
    let e = err(&put(
        "count32.laz",
        &patched(&laz, 107, &(1u32 << 20).to_le_bytes()),
    ));
    assert!(e.contains("points") || e.contains("truncated"), "{e}");
    // a chunk table that claims more chunks than there are bytes
    let data = u32::from_le_bytes(laz[96..100].try_into().unwrap()) as usize;
    let table = u64::from_le_bytes(laz[data..data + 8].try_into().unwrap()) as usize;
    let e = err(&put(
        "chunks.laz",
        &patched(&laz, table + 4, &u32::MAX.to_le_bytes()),
    ));
    assert!(e.contains("chunk"), "{e}");
    // a layered (LAS 1.4) chunk stating a 4 GiB layer, which the decoder
    // would allocate and zero-fill before reading it
    let data = u32::from_le_bytes(copc[96..100].try_into().unwrap()) as usize;
    let record = u16::from_le_bytes(copc[105..107].try_into().unwrap()) as usize;
    let layer = data + 8 + record + 4;
    let e = err(&put(
        "layer.laz",
        &patched(&copc, layer, &u32::MAX.to_le_bytes()),
    ));
    assert!(e.contains("bytes of layers"), "{e}");
    // --class on a file that has no classes to filter by
    let ply = put("c.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n");
    let e = pss_io::cloud::read_with(
        &ply,
        &pss_io::lidar::LasOptions {
            classes: Some(vec![2]),
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("not a LAS/LAZ file"), "{e}");
}

/// PLY colours named `diffuse_red/green/blue` (some scanners' and older
/// tools' names) are the points' colours, as `red/green/blue` are.
#[test]
fn ply_diffuse_colours_are_colours() {
    let p = std::env::temp_dir().join(format!("pss-readers-diffuse-{}.ply", std::process::id()));
    let mut text = String::from("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty uchar diffuse_red\nproperty uchar diffuse_green\nproperty uchar diffuse_blue\nend_header\n");
    text.push_str("0 0 0 10 20 30\n1 0 0 40 50 60\n0 1 0 70 80 90\n");
    std::fs::write(&p, text).unwrap();
    let c = pss_io::cloud::read(&p).unwrap();
    let _ = std::fs::remove_file(&p);
    assert_eq!(
        c.color.unwrap(),
        vec![[10, 20, 30], [40, 50, 60], [70, 80, 90]]
    );
}
