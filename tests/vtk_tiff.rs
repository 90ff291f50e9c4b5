//! VTK image data (`.vti`, legacy `.vtk`) and TIFF stacks: files written by
//! independent writers (VTK's `vtkXMLImageDataWriter` in every data mode,
//! SimpleITK's legacy VTK and TIFF writers, tifffile's ImageJ stacks and
//! slices, all from PyPI) read as the NRRD of the same volume, bit for bit;
//! hostile files are refused with one line naming the file and the problem.

use pss_core::Volume;
use pss_tests::volumes::{read, run_python, same, same_points};
use std::path::PathBuf;

fn dir(name: &str) -> PathBuf {
    pss_tests::volumes::dir("vtktiff", name)
}

const WRITER: &str = r#"
import sys, os, numpy as np, SimpleITK as sitk, vtk, tifffile
from vtk.util import numpy_support as ns
out = sys.argv[1]
rng = np.random.default_rng(5)
z, y, x = np.mgrid[0:23, 0:29, 0:31].astype(np.float64)
r = np.sqrt(((x - 15) / 1.0) ** 2 + ((y - 14) / 1.2) ** 2 + ((z - 11) / 0.9) ** 2)
v = 1000 * np.exp(-(r / 8.0) ** 2) - 200 + rng.normal(0, 20, r.shape)
sp, org = (0.8, 1.1, 1.7), (-12.5, 3.25, 40.0)

def vti(a, name, mode, zlib, encode=True, flip=False, ext0=(0, 0, 0)):
    img = vtk.vtkImageData()
    nz, ny, nx = a.shape
    img.SetExtent(ext0[0], ext0[0] + nx - 1, ext0[1], ext0[1] + ny - 1, ext0[2], ext0[2] + nz - 1)
    img.SetSpacing(*sp)
    img.SetOrigin(*org)
    if flip:
        img.SetDirectionMatrix(1, 0, 0, 0, -1, 0, 0, 0, 1)
    # a vector array first: the scalars are found by name
    vec = ns.numpy_to_vtk(np.zeros((a.size, 3), np.float32), deep=True)
    vec.SetName("gradient")
    img.GetPointData().AddArray(vec)
    arr = ns.numpy_to_vtk(a.ravel(), deep=True)
    arr.SetName("density")
    img.GetPointData().SetScalars(arr)
    w = vtk.vtkXMLImageDataWriter()
    w.SetFileName(f"{out}/{name}.vti")
    w.SetInputData(img)
    getattr(w, "SetDataModeTo" + mode)()
    if zlib:
        w.SetCompressorTypeToZLib()
    else:
        w.SetCompressorTypeToNone()
    w.SetEncodeAppendedData(encode)
    assert w.Write() == 1
    if mode == "Binary" and not zlib and not flip:
        # and VTK's legacy writer, ascii and binary
        for legacy in ["ASCII", "Binary"]:
            w = vtk.vtkStructuredPointsWriter()
            w.SetFileName(f"{out}/{name}_legacy_{legacy}.vtk")
            w.SetInputData(img)
            getattr(w, "SetFileTypeTo" + legacy)()
            assert w.Write() == 1

for name, dtype in [("i16", np.int16), ("f32", np.float32), ("u8", np.uint8)]:
    a = (np.clip(v, -32768, 32767) if dtype != np.uint8 else np.clip(v / 4 + 60, 0, 255)).astype(dtype)
    img = sitk.GetImageFromArray(a)
    img.SetSpacing(sp)
    img.SetOrigin(org)
    sitk.WriteImage(img, f"{out}/{name}.nrrd")
    sitk.WriteImage(img, f"{out}/{name}.vtk")
    sitk.WriteImage(img, f"{out}/{name}_sitk.tif")
    vti(a, f"{name}_ascii", "Ascii", False)
    vti(a, f"{name}_bin", "Binary", False)
    vti(a, f"{name}_binz", "Binary", True)
    vti(a, f"{name}_app", "Appended", False, encode=False)
    vti(a, f"{name}_appz", "Appended", True, encode=False)
    vti(a, f"{name}_app64", "Appended", False, encode=True)
    vti(a, f"{name}_app64z", "Appended", True, encode=True)
    # the y axis runs backwards, the extent starts off 0: pss flips y and
    # puts the origin at the first voxel of the extent
    vti(a, f"{name}_flip", "Binary", True, flip=True, ext0=(2, -1, 3))
    f = sitk.GetImageFromArray(a)
    f.SetSpacing(sp)
    f.SetOrigin((org[0] + 2 * sp[0], org[1] - (-1) * sp[1], org[2] + 3 * sp[2]))
    f.SetDirection((1, 0, 0, 0, -1, 0, 0, 0, 1))
    sitk.WriteImage(f, f"{out}/{name}_flip.nrrd")
    # TIFF: at the origin; ImageJ's metadata give the spacing
    t = sitk.GetImageFromArray(a)
    t.SetSpacing(sp)
    sitk.WriteImage(t, f"{out}/{name}_0.nrrd")
    if dtype != np.int16:
        tifffile.imwrite(f"{out}/{name}_ij.tif", a, imagej=True, resolution=(1 / sp[0], 1 / sp[1]),
                         metadata={"spacing": sp[2], "unit": "um", "axes": "ZYX"})
    tifffile.imwrite(f"{out}/{name}_z.tif", a, compression="zlib")
    # a folder of slices, named so that only a natural sort orders them
    os.makedirs(f"{out}/{name}_slices")
    for k in range(a.shape[0]):
        tifffile.imwrite(f"{out}/{name}_slices/slice_{k + 1}.tif", a[k])
"#;

#[test]
fn independent_writers_read_as_the_nrrd_of_the_same_volume() {
    let d = dir("writers");
    run_python(WRITER, &d, "vtk, SimpleITK, tifffile");
    let flat = pss_core::Volume {
        spacing: [1.0; 3],
        origin: [0.0; 3],
        ..read(&d.join("i16_0.nrrd")).unwrap()
    };
    assert!(flat.dims == [31, 29, 23]);
    for name in ["i16", "f32", "u8"] {
        let nrrd = read(&d.join(format!("{name}.nrrd"))).unwrap();
        assert!((nrrd.spacing[1] - 1.1).abs() < 1e-12, "{:?}", nrrd.spacing);
        // VTK and legacy VTK: the whole geometry
        for f in [
            "vtk",
            "ascii.vti",
            "bin.vti",
            "binz.vti",
            "app.vti",
            "appz.vti",
            "app64.vti",
            "app64z.vti",
            "bin_legacy_ASCII.vtk",
            "bin_legacy_Binary.vtk",
        ] {
            let f = if f == "vtk" {
                format!("{name}.vtk")
            } else {
                format!("{name}_{f}")
            };
            let m = read(&d.join(&f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            if name == "f32" && f.ends_with("legacy_ASCII.vtk") {
                // VTK's legacy writer prints floats to 6 digits (%g): the
                // values of the text, not of the volume
                let close = nrrd
                    .data
                    .iter()
                    .zip(&m.data)
                    .all(|(a, b)| (a - b).abs() <= 5e-6 * a.abs().max(1.0));
                same(
                    &nrrd,
                    &Volume {
                        data: nrrd.data.clone(),
                        ..m.clone()
                    },
                    &f,
                );
                assert!(
                    close && m.data.len() == nrrd.data.len(),
                    "{f}: samples differ by more than 6 digits"
                );
                continue;
            }
            same(&nrrd, &m, &f);
        }
        let flip = read(&d.join(format!("{name}_flip.nrrd"))).unwrap();
        let m = read(&d.join(format!("{name}_flip.vti"))).unwrap();
        same(&flip, &m, &format!("{name}_flip.vti"));
        // TIFF: ImageJ's stacks with their spacing; the others at spacing 1
        let at0 = read(&d.join(format!("{name}_0.nrrd"))).unwrap();
        if name != "i16" {
            let f = format!("{name}_ij.tif");
            let m = read(&d.join(&f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            same(&at0, &m, &f);
        }
        let unit = Volume {
            spacing: [1.0; 3],
            ..at0.clone()
        };
        for f in [
            format!("{name}_sitk.tif"),
            format!("{name}_z.tif"),
            format!("{name}_slices"),
        ] {
            let m = read(&d.join(&f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            same(&unit, &m, &f);
        }
    }
    // and the points: an extraction of the zlib .vti is the NRRD's
    let nrrd = read(&d.join("i16.nrrd")).unwrap();
    let vti = read(&d.join("i16_binz.vti")).unwrap();
    same_points(&nrrd, &vti, 400.0, "i16_binz.vti");
}

/// Hostile TIFFs, from tifffile: RGB, pages of two sizes, a hyperstack.
const HOSTILE_TIFF: &str = r#"
import sys, numpy as np, tifffile
out = sys.argv[1]
a = np.arange(4 * 5 * 6, dtype=np.uint16).reshape(4, 5, 6)
tifffile.imwrite(f"{out}/rgb.tif", np.zeros((3, 5, 6, 3), np.uint8), photometric="rgb")
g = {"photometric": "minisblack"}
tifffile.imwrite(f"{out}/sizes.tif", a, **g)
tifffile.imwrite(f"{out}/sizes.tif", np.zeros((7, 6), np.uint16), append=True, **g)
tifffile.imwrite(f"{out}/types.tif", a, **g)
tifffile.imwrite(f"{out}/types.tif", np.zeros((5, 6), np.float32), append=True, **g)
tifffile.imwrite(f"{out}/chan.tif", np.zeros((3, 2, 5, 6), np.uint8), imagej=True, metadata={"axes": "ZCYX"})
tifffile.imwrite(f"{out}/i64.tif", np.zeros((2, 5, 6), np.int64), **g)
tifffile.imwrite(f"{out}/ok.tif", a, **g)
b = open(f"{out}/ok.tif", "rb").read()
open(f"{out}/trunc.tif", "wb").write(b[: len(b) // 2])
"#;

/// A .vti of `vals` (UInt8) with the given attributes and data.
fn vti(file_attrs: &str, image_attrs: &str, array_attrs: &str, data: &str, tail: &str) -> Vec<u8> {
    format!(
        "<?xml version=\"1.0\"?>\n<!-- a comment -->\n<VTKFile type=\"ImageData\" version=\"0.1\" {file_attrs}>\n<ImageData {image_attrs}>\n<Piece>\n<PointData Scalars=\"v\">\n<DataArray type=\"UInt8\" Name=\"v\" {array_attrs}>{data}</DataArray>\n</PointData>\n</Piece>\n</ImageData>\n{tail}</VTKFile>\n"
    )
    .into_bytes()
}

fn b64(b: &[u8]) -> String {
    const A: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in b.chunks(3) {
        let v = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for i in 0..4 {
            if i <= c.len() {
                s.push(A[(v >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

#[test]
fn hand_made_files_read_and_hostile_ones_are_refused() {
    let d = dir("hostile");
    run_python(HOSTILE_TIFF, &d, "tifffile");
    let write = |name: &str, bytes: &[u8]| {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let vals: Vec<u8> = (0..24).map(|i| (i * 7 % 256) as u8).collect();
    let ext = "WholeExtent=\"0 3 0 2 0 1\" Spacing=\"0.5 1 2\" Origin=\"1 2 3\"";
    let ascii: String = vals.iter().map(|v| format!("{v} ")).collect();
    let zlib = |b: &[u8]| {
        use std::io::Write;
        let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        e.write_all(b).unwrap();
        e.finish().unwrap()
    };
    let sized = |n: u32, b: &[u8]| b64(&[&n.to_le_bytes()[..], b].concat());
    // hand-made variants that must read: ascii, base64 with size header,
    // big-endian UInt64 header, zlib, raw appended with an offset
    let z = zlib(&vals);
    let zhead = |blocks: u32, size: u32, last: u32, c: u32| {
        b64(&[blocks, size, last, c]
            .iter()
            .flat_map(|w| w.to_le_bytes())
            .collect::<Vec<_>>())
    };
    let mut appended = b"<AppendedData encoding=\"raw\">\n _".to_vec();
    appended.extend_from_slice(&[9, 9, 9]);
    appended.extend_from_slice(&24u32.to_le_bytes());
    appended.extend_from_slice(&vals);
    appended.extend_from_slice(b"\n</AppendedData>\n");
    let good: Vec<(&str, Vec<u8>)> = vec![
        ("ascii.vti", vti("", ext, "format=\"ascii\"", &ascii, "")),
        ("bin.vti", vti("", ext, "format=\"binary\"", &sized(24, &vals), "")),
        (
            "be64.vti",
            vti(
                "byte_order=\"BigEndian\" header_type=\"UInt64\"",
                ext,
                "format=\"binary\"",
                &b64(&[&24u64.to_be_bytes()[..], &vals].concat()),
                "",
            ),
        ),
        (
            "z.vti",
            vti(
                "compressor=\"vtkZLibDataCompressor\"",
                ext,
                "format=\"binary\"",
                &(zhead(1, 24, 24, z.len() as u32) + &b64(&z)),
                "",
            ),
        ),
        (
            "app.vti",
            vti("", ext, "format=\"appended\" offset=\"3\"", "", ""),
        ),
        (
            "ascii.vtk",
            format!("# vtk DataFile Version 3.0\ntitle\nASCII\nDATASET STRUCTURED_POINTS\nDIMENSIONS 4 3 2\nSPACING 0.5 1 2\nORIGIN 1 2 3\nPOINT_DATA 24\nSCALARS v unsigned_char 1\nLOOKUP_TABLE default\n{ascii}\n").into_bytes(),
        ),
        (
            "bin.vtk",
            [
                &b"# vtk DataFile Version 3.0\ntitle\nBINARY\nDATASET STRUCTURED_POINTS\nDIMENSIONS 4 3 2\nASPECT_RATIO 0.5 1 2\nORIGIN 1 2 3\nPOINT_DATA 24\nSCALARS v unsigned_char\nLOOKUP_TABLE default\n"[..],
                &vals,
                b"\n",
            ]
            .concat(),
        ),
    ];
    let src = Volume {
        dims: [4, 3, 2],
        spacing: [0.5, 1.0, 2.0],
        origin: [1.0, 2.0, 3.0],
        data: vals.iter().map(|&v| v as f32).collect(),
        dtype: pss_core::DType::U8,
    };
    for (name, mut bytes) in good {
        if name == "app.vti" {
            // the appended data go after </ImageData>
            let at = bytes.len() - "</VTKFile>\n".len();
            bytes.splice(at..at, appended.iter().copied());
        }
        let p = write(name, &bytes);
        let m = read(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        same(&src, &m, name);
    }

    // hostile: one line naming the file and the problem, no panic
    let huge = "WholeExtent=\"0 99999 0 99999 0 99999\"";
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "trunc.vti",
            vti("", ext, "format=\"binary\"", &sized(24, &vals), "")[..300].to_vec(),
            "truncated",
        ),
        (
            "short64.vti",
            vti("", ext, "format=\"binary\"", &sized(24, &vals[..12]), ""),
            "truncated",
        ),
        (
            "extent.vti",
            vti(
                "",
                "WholeExtent=\"0 3 0 2 0 9\"",
                "format=\"binary\"",
                &sized(24, &vals),
                "",
            ),
            "size header says 24 bytes",
        ),
        (
            "extent_ascii.vti",
            vti("", "WholeExtent=\"0 3 0 2 0 9\"", "format=\"ascii\"", &ascii, ""),
            "end after 24 of 120",
        ),
        (
            // the extent agrees with the header (500^3 bytes), the data are 30 bytes
            "zbomb.vti",
            vti(
                "compressor=\"vtkZLibDataCompressor\"",
                "WholeExtent=\"0 499 0 499 0 499\"",
                "format=\"binary\"",
                &(zhead(1, 125_000_000, 125_000_000, z.len() as u32) + &b64(&z)),
                "",
            ),
            "can inflate to",
        ),
        (
            "zgiga.vti",
            vti(
                "compressor=\"vtkZLibDataCompressor\"",
                ext,
                "format=\"binary\"",
                &(zhead(1, 4_000_000_000, 4_000_000_000, z.len() as u32) + &b64(&z)),
                "",
            ),
            "zlib block header",
        ),
        (
            "zblocks.vti",
            vti(
                "compressor=\"vtkZLibDataCompressor\"",
                ext,
                "format=\"binary\"",
                &(zhead(4_000_000_000, 1, 1, 5) + &b64(&z)),
                "",
            ),
            "zlib block header",
        ),
        (
            "zcorrupt.vti",
            vti(
                "compressor=\"vtkZLibDataCompressor\"",
                ext,
                "format=\"binary\"",
                &(zhead(1, 24, 24, 6) + &b64(&[0x78, 0x9c, 1, 2, 3, 4])),
                "",
            ),
            "zlib",
        ),
        (
            // the extent beyond the file: told before the memory check
            // (which said it needs more memory than there is)
            "huge.vti",
            vti("", huge, "format=\"binary\"", &sized(24, &vals), ""),
            "size header says 24 bytes",
        ),
        (
            // zlib data and ascii values beyond what the file can hold:
            // the same (the memory check said 305 GB were missing)
            "hugez.vti",
            vti(
                "compressor=\"vtkZLibDataCompressor\"",
                huge,
                "format=\"binary\"",
                &(zhead(1, 24, 24, 6) + &b64(&[0x78, 0x9c, 1, 2, 3, 4])),
                "",
            ),
            "does not describe",
        ),
        (
            "hugea.vti",
            vti("", huge, "format=\"ascii\"", &ascii, ""),
            "ascii data end after",
        ),
        (
            "comps.vti",
            vti("", ext, "format=\"ascii\" NumberOfComponents=\"3\"", &ascii, ""),
            "NumberOfComponents 3",
        ),
        (
            "int64.vti",
            String::from_utf8(vti("", ext, "format=\"ascii\"", &ascii, ""))
                .unwrap()
                .replace("type=\"UInt8\"", "type=\"Int64\"")
                .into_bytes(),
            "64-bit",
        ),
        (
            "oblique.vti",
            vti(
                "",
                &format!("{ext} Direction=\"0.8 0.6 0 -0.6 0.8 0 0 0 1\""),
                "format=\"ascii\"",
                &ascii,
                "",
            ),
            "axis-aligned",
        ),
        (
            "poly.vti",
            b"<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"0.1\">\n<PolyData>\n</PolyData>\n</VTKFile>\n".to_vec(),
            "PolyData",
        ),
        (
            "noappended.vti",
            vti("", ext, "format=\"appended\" offset=\"0\"", "", ""),
            "AppendedData",
        ),
        (
            "offset.vti",
            {
                let mut b = vti("", ext, "format=\"appended\" offset=\"1000000\"", "", "");
                let at = b.len() - "</VTKFile>\n".len();
                b.splice(at..at, appended.iter().copied());
                b
            },
            "offset",
        ),
        (
            "notxml.vti",
            b"hello world\n".to_vec(),
            "not a VTK file",
        ),
        (
            "unclosed.vti",
            b"<VTKFile type=\"ImageData\"><ImageData WholeExtent=\"0 1".to_vec(),
            "truncated",
        ),
        (
            "poly.vtk",
            b"# vtk DataFile Version 3.0\ntitle\nASCII\nDATASET POLYDATA\nPOINTS 1 float\n0 0 0\n".to_vec(),
            "DATASET POLYDATA",
        ),
        (
            "trunc.vtk",
            [
                &b"# vtk DataFile Version 3.0\ntitle\nBINARY\nDATASET STRUCTURED_POINTS\nDIMENSIONS 4 3 2\nSPACING 1 1 1\nORIGIN 0 0 0\nPOINT_DATA 24\nSCALARS v unsigned_short 1\nLOOKUP_TABLE default\n"[..],
                &vals,
            ]
            .concat(),
            "truncated",
        ),
        (
            "few.vtk",
            b"# vtk DataFile Version 3.0\ntitle\nASCII\nDATASET STRUCTURED_POINTS\nDIMENSIONS 4 3 2\nSPACING 1 1 1\nORIGIN 0 0 0\nPOINT_DATA 24\nSCALARS v float\nLOOKUP_TABLE default\n1 2 3\n".to_vec(),
            "end after 3 of 24",
        ),
        (
            "comps.vtk",
            b"# vtk DataFile Version 3.0\ntitle\nASCII\nDATASET STRUCTURED_POINTS\nDIMENSIONS 4 3 2\nSPACING 1 1 1\nORIGIN 0 0 0\nPOINT_DATA 24\nSCALARS v float 3\nLOOKUP_TABLE default\n1 2 3\n".to_vec(),
            "3 components",
        ),
        (
            "points.vtk",
            b"# vtk DataFile Version 3.0\ntitle\nASCII\nDATASET STRUCTURED_POINTS\nDIMENSIONS 4 3 2\nSPACING 1 1 1\nORIGIN 0 0 0\nPOINT_DATA 25\nSCALARS v float\nLOOKUP_TABLE default\n1 2 3\n".to_vec(),
            "POINT_DATA 25",
        ),
        (
            "hugedims.vtk",
            b"# vtk DataFile Version 3.0\ntitle\nBINARY\nDATASET STRUCTURED_POINTS\nDIMENSIONS 100000 100000 100000\nSPACING 1 1 1\nORIGIN 0 0 0\nPOINT_DATA 1000000000000000\nSCALARS v double\nLOOKUP_TABLE default\n".to_vec(),
            // beyond the file before beyond the memory: the truer message
            "truncated",
        ),
    ];
    for (name, bytes, _) in &cases {
        write(name, bytes);
    }
    let tiffs = [
        ("rgb.tif", "RGB"),
        ("sizes.tif", "same size and type"),
        ("types.tif", "same size and type"),
        ("chan.tif", "channels=2"),
        ("i64.tif", "64-bit"),
        ("trunc.tif", "truncated"),
    ];
    let wants = cases
        .iter()
        .map(|(n, _, w)| (n.to_string(), w.to_string()))
        .chain(tiffs.iter().map(|(n, w)| (n.to_string(), w.to_string())));
    for (name, want) in wants {
        let p = d.join(&name);
        match read(&p) {
            Ok(_) => panic!("{name} was read"),
            Err(e) => {
                assert!(!e.contains('\n') && e.contains(&name), "{name}: {e}");
                assert!(
                    e.to_lowercase().contains(&want.to_lowercase()),
                    "{name}: {e:?} should say {want:?}"
                );
            }
        }
    }
    assert!(read(&d.join("ok.tif")).is_ok());
}
