//! MetaImage (`.mha`, `.mhd` + data): files written by an independent writer
//! (SimpleITK, from PyPI) read as the NRRD of the same volume, bit for bit,
//! and give the same points; hand-made variants (byte order, HeaderSize,
//! compression, a flipped axis) read as their source; hostile headers are
//! refused with one line.

use pss_core::Volume;
use pss_tests::volumes::{read, run_python, same, same_points};
use std::path::PathBuf;

fn dir(name: &str) -> PathBuf {
    pss_tests::volumes::dir("mha", name)
}

const WRITER: &str = r#"
import sys, numpy as np, SimpleITK as sitk
out = sys.argv[1]
rng = np.random.default_rng(5)
z, y, x = np.mgrid[0:23, 0:29, 0:31].astype(np.float64)
r = np.sqrt(((x - 15) / 1.0) ** 2 + ((y - 14) / 1.2) ** 2 + ((z - 11) / 0.9) ** 2)
v = 1000 * np.exp(-(r / 8.0) ** 2) - 200 + rng.normal(0, 20, r.shape)
for name, dtype in [("i16", np.int16), ("f32", np.float32), ("u8", np.uint8)]:
    a = np.clip(v, -32768, 32767) if dtype != np.uint8 else np.clip(v / 4 + 60, 0, 255)
    img = sitk.GetImageFromArray(a.astype(dtype))
    img.SetSpacing((0.8, 1.1, 1.7))
    img.SetOrigin((-12.5, 3.25, 40.0))
    # the y axis runs backwards: pss flips it to a positive spacing
    img.SetDirection((1, 0, 0, 0, -1, 0, 0, 0, 1))
    sitk.WriteImage(img, f"{out}/{name}.nrrd")
    sitk.WriteImage(img, f"{out}/{name}.mha")
    sitk.WriteImage(img, f"{out}/{name}_z.mha", useCompression=True)
    sitk.WriteImage(img, f"{out}/{name}.mhd")
"#;

#[test]
fn simpleitk_files_read_as_the_nrrd_of_the_same_volume() {
    let d = dir("sitk");
    run_python(WRITER, &d, "SimpleITK");
    for name in ["i16", "f32", "u8"] {
        let nrrd = read(&d.join(format!("{name}.nrrd"))).unwrap();
        assert!((nrrd.spacing[1] - 1.1).abs() < 1e-12, "{:?}", nrrd.spacing);
        for f in [
            format!("{name}.mha"),
            format!("{name}_z.mha"),
            format!("{name}.mhd"),
        ] {
            let m = read(&d.join(&f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            same(&nrrd, &m, &f);
        }
    }
    // and the points: an extraction of the compressed .mha is the NRRD's
    let nrrd = read(&d.join("i16.nrrd")).unwrap();
    let mha = read(&d.join("i16_z.mha")).unwrap();
    same_points(&nrrd, &mha, 400.0, "i16_z.mha");
}

/// The header of a MetaImage of `v` (uint8 samples, x flipped when
/// `flip_x`), data as `data` says.
fn header(v: &Volume, flip_x: bool, extra: &str, data: &str) -> String {
    let [nx, ny, nz] = v.dims;
    let (sx, o) = if flip_x {
        // the file's first x sample is the volume's last
        (-1.0, v.origin[0] + (nx - 1) as f64 * v.spacing[0])
    } else {
        (1.0, v.origin[0])
    };
    format!(
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nTransformMatrix = {sx} 0 0 0 1 0 0 0 1\nOffset = {o} {} {}\nElementSpacing = {} {} {}\nDimSize = {nx} {ny} {nz}\nElementType = MET_UCHAR\n{extra}ElementDataFile = {data}\n",
        v.origin[1], v.origin[2], v.spacing[0], v.spacing[1], v.spacing[2]
    )
}

#[test]
fn hand_made_variants_read_as_their_source_and_hostile_ones_are_refused() {
    let d = dir("hand");
    let v = pss_core::synth::Spec {
        noise: 0.05,
        dims: [13, 11, 7],
        spacing: [0.5, 0.75, 1.25],
        ..pss_core::synth::Spec::cube(pss_core::synth::Shape::Torus, 13)
    }
    .sample();
    let [nx, ny, nz] = v.dims;
    let u8s: Vec<u8> = v
        .data
        .iter()
        .map(|&x| x.round().clamp(0.0, 255.0) as u8)
        .collect();
    let src = Volume {
        data: u8s.iter().map(|&b| b as f32).collect(),
        origin: [2.0, -3.0, 5.5],
        ..v.clone()
    };
    let mut flipped = Vec::new();
    for k in 0..nz {
        for j in 0..ny {
            for i in (0..nx).rev() {
                flipped.push(u8s[(k * ny + j) * nx + i]);
            }
        }
    }
    let write = |name: &str, bytes: &[u8]| {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let cat = |h: String, b: &[u8]| [h.as_bytes(), b].concat();
    let zlib = |b: &[u8]| {
        use std::io::Write;
        let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        e.write_all(b).unwrap();
        e.finish().unwrap()
    };
    // one file, detached with a header to skip, at the end (-1), zlib, flipped
    let local = write("a.mha", &cat(header(&src, false, "", "LOCAL"), &u8s));
    write("skip.raw", &[&[9u8; 17][..], &u8s].concat());
    let skip = write(
        "b.mhd",
        header(&src, false, "HeaderSize = 17\n", "skip.raw").as_bytes(),
    );
    let end = write(
        "c.mhd",
        header(&src, false, "HeaderSize = -1\n", "skip.raw").as_bytes(),
    );
    let z = write(
        "d.mha",
        &cat(
            header(&src, false, "CompressedData = True\n", "LOCAL"),
            &zlib(&u8s),
        ),
    );
    let flip = write("e.mha", &cat(header(&src, true, "", "LOCAL"), &flipped));
    for p in [&local, &skip, &end, &z, &flip] {
        let m = read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        same(&src, &m, &p.display().to_string());
    }

    // hostile: each one line naming the file and the problem, exit 2 in the CLI
    let h = |extra: &str, data: &str| header(&src, false, extra, data);
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("trunc.mha", cat(h("", "LOCAL"), &u8s[..100]), "truncated"),
        (
            "long.mha",
            cat(h("", "LOCAL"), &[&u8s[..], &[0]].concat()),
            "describe",
        ),
        (
            "dims.mha",
            cat(
                h("", "LOCAL").replace("DimSize = 13 11 7", "DimSize = 13 11"),
                &u8s,
            ),
            "DimSize",
        ),
        (
            "huge.mha",
            cat(
                h("", "LOCAL").replace("DimSize = 13 11 7", "DimSize = 100000 100000 100000"),
                &u8s,
            ),
            // the file cannot hold them: truncated, whatever memory they need
            "truncated",
        ),
        (
            "nd.mha",
            cat(h("", "LOCAL").replace("NDims = 3", "NDims = 4"), &u8s),
            "3-D",
        ),
        (
            "type.mha",
            cat(h("", "LOCAL").replace("MET_UCHAR", "MET_UCHAR_ARRAY"), &u8s),
            "ElementType",
        ),
        ("list.mhd", h("", "LIST").into_bytes(), "list"),
        (
            "pattern.mhd",
            h("", "slice%03d.raw 1 7 1").into_bytes(),
            "pattern",
        ),
        (
            "missing.mhd",
            h("", "nowhere.raw").into_bytes(),
            "no such file",
        ),
        (
            "zbad.mha",
            cat(
                h("CompressedData = True\n", "LOCAL"),
                &[0x78, 0x9c, 1, 2, 3, 4],
            ),
            "zlib",
        ),
        (
            "zshort.mha",
            cat(h("CompressedData = True\n", "LOCAL"), &zlib(&u8s[..50])),
            "ends early",
        ),
        (
            "rot.mha",
            cat(
                h("", "LOCAL").replace(
                    "TransformMatrix = 1 0 0 0 1 0 0 0 1",
                    "TransformMatrix = 0.8 0.6 0 -0.6 0.8 0 0 0 1",
                ),
                &u8s,
            ),
            "axis-aligned",
        ),
        (
            "nan.mha",
            cat(
                h("", "LOCAL").replace("ElementSpacing = 0.5", "ElementSpacing = nan"),
                &u8s,
            ),
            "ElementSpacing",
        ),
        (
            "noend.mha",
            b"ObjectType = Image\nNDims = 3\n".to_vec(),
            "ElementDataFile",
        ),
        ("text.mha", b"hello world\n".to_vec(), "MetaImage"),
        (
            "ascii.mha",
            cat(
                h("", "LOCAL").replace("BinaryData = True", "BinaryData = False"),
                &u8s,
            ),
            "ASCII",
        ),
    ];
    for (name, bytes, want) in cases {
        let p = write(name, &bytes);
        match read(&p) {
            Ok(_) => panic!("{name} was read"),
            Err(e) => {
                // a missing data file is named itself
                let named = e.contains(name) || e.contains("nowhere.raw");
                assert!(!e.contains('\n') && named, "{name}: {e}");
                assert!(
                    e.to_lowercase().contains(&want.to_lowercase()),
                    "{name}: {e:?} should say {want:?}"
                );
            }
        }
    }
}
