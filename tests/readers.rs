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
        let e = err_of(&nrrd_with(&format!("geo{i}.nrrd"), line));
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
            assert!(err_of(&q).contains("origin"), "{}", err_of(&q));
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
        let e = read_volume(&p, &o).expect_err("bad geometry").to_string();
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
        .expect_err("bad data file")
        .to_string();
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
    assert!(err_within(10, &fifo_nrrd).contains("not a regular file"));
    let dir = tmp("folder.nii");
    std::fs::create_dir_all(&dir).unwrap();
    assert!(err_within(10, &dir).contains("folder"));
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
        let e = pss_io::read_volume(&p, &Default::default())
            .unwrap_err()
            .to_string();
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
