//! DICOM series and multi-frame files, written by an independent writer
//! (pydicom, from PyPI): a CT phantom (a smooth sphere in Hounsfield units,
//! RescaleSlope 0.5 and RescaleIntercept -1024 on int16, shuffled file
//! names, some without an extension, slice positions decreasing with the
//! instance number, PixelSpacing 0.7 x 0.8, slice gap 1.25) reads as the
//! NRRD of the same volume (SimpleITK) bit for bit, with the expected
//! geometry and HU; its extracted surface lies on the sphere in patient
//! coordinates; a multi-frame file (row direction reversed, frames
//! shuffled), plain, RLE and deflated, reads as the series; uint8 MONOCHROME1, 12 of
//! 16 bits stored (masked, sign-extended) and int32 read as stored; hostile
//! series are refused with one line, files without the DICOM magic ignored.

use pss_tests::volumes::{read, run_python, same};
use std::path::PathBuf;

fn dir(name: &str) -> PathBuf {
    pss_tests::volumes::dir("dicom", name)
}

/// The writer: the phantom series, the NRRD of its volume, multi-frame
/// files and hostile folders.
const WRITER: &str = r#"
import sys, os, copy, numpy as np, pydicom
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.uid import (ExplicitVRLittleEndian, DeflatedExplicitVRLittleEndian, ImplicitVRLittleEndian, RLELossless,
                         JPEG2000Lossless, JPEGLosslessSV1, generate_uid, CTImageStorage)
from pydicom.sequence import Sequence

out = sys.argv[1]
NX, NY, NZ = 40, 36, 30
SX, SY, SZ = 0.8, 0.7, 1.25          # PixelSpacing = [SY, SX]
X0, Y0, ZTOP = -14.0, 20.5, 50.0
C = (X0 + 16.3, Y0 + 12.1, 31.0)
R, W = 8.0, 1.5
SLOPE, INTER = 0.5, -1024.0

def phantom(xs, ys, z):
    x, y = np.meshgrid(xs, ys)          # [row j, column i]
    r = np.sqrt((x - C[0]) ** 2 + (y - C[1]) ** 2 + (z - C[2]) ** 2)
    hu = -300.0 + 700.0 * np.tanh((R - r) / W)
    return np.round((hu - INTER) / SLOPE).astype(np.int16)

xs = X0 + SX * np.arange(NX)
ys = Y0 + SY * np.arange(NY)
zs = ZTOP - SZ * np.arange(NZ)          # decreasing with the instance number

def base(series, desc, ts):
    ds = Dataset()
    ds.file_meta = FileMetaDataset()
    ds.file_meta.MediaStorageSOPClassUID = CTImageStorage
    ds.file_meta.MediaStorageSOPInstanceUID = generate_uid()
    ds.file_meta.TransferSyntaxUID = ts
    ds.SOPClassUID = CTImageStorage
    ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPInstanceUID
    ds.Modality = "CT"
    ds.SeriesInstanceUID = series
    ds.StudyInstanceUID = "1.2.826.0.1.3680043.8.498.1"
    ds.SeriesDescription = desc
    ds.Rows, ds.Columns = NY, NX
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit = 16, 16, 15
    ds.PixelRepresentation = 1
    ds.PixelSpacing = [SY, SX]
    ds.RescaleSlope, ds.RescaleIntercept = SLOPE, INTER
    return ds

def slice_ds(series, k, z, ts, desc="phantom", iop=(1, 0, 0, 0, 1, 0), pos=None):
    ds = base(series, desc, ts)
    ds.InstanceNumber = k + 1
    ds.ImageOrientationPatient = list(iop)
    ds.ImagePositionPatient = list(pos) if pos else [X0, Y0, float(z)]
    ds.PixelData = phantom(xs, ys, z).tobytes()
    return ds

def save(ds, path):
    ds.save_as(path, enforce_file_format=True)

S1 = "1.2.826.0.1.3680043.8.498.10"
series = os.path.join(out, "series")
os.makedirs(series)
rng = np.random.default_rng(7)
perm = rng.permutation(NZ)
for k in range(NZ):
    ts = ExplicitVRLittleEndian if k % 2 else ImplicitVRLittleEndian
    name = f"IM{perm[k]:04d}" + (".dcm" if k % 3 == 0 else "")
    save(slice_ds(S1, k, zs[k], ts), os.path.join(series, name))
with open(os.path.join(series, "notes"), "w") as f:
    f.write("not a DICOM file: ignored\n")

# the same volume as float32 HU (x fastest), by SimpleITK
import SimpleITK as sitk
vol = np.stack([phantom(xs, ys, z) for z in zs[::-1]]).astype(np.float64) * SLOPE + INTER
img = sitk.GetImageFromArray(vol.astype(np.float32))
img.SetSpacing((SX, SY, SZ))
img.SetOrigin((X0, Y0, float(zs[-1])))
sitk.WriteImage(img, os.path.join(out, "phantom.nrrd"))

# pydicom 3.0 predates JPEG XL's transfer syntaxes: taught the one written
from pydicom._uid_dict import UID_dictionary
UID_dictionary["1.2.840.10008.1.2.4.110"] = ("JPEG XL Lossless", "Transfer Syntax", "", "", "JPEGXLLossless")
JPEGXL_LOSSLESS = pydicom.uid.UID("1.2.840.10008.1.2.4.110")
from pydicom.encaps import encapsulate

def encode(ts, frame):
    import imagecodecs
    if ts == JPEG2000Lossless:
        return imagecodecs.jpeg2k_encode(frame, level=0, codecformat="J2K", reversible=True)
    if ts == JPEGLosslessSV1:
        return imagecodecs.jpeg8_encode(frame.astype(np.uint16), lossless=True, predictor=1, bitspersample=16)
    return imagecodecs.jpegxl_encode(frame.astype(np.uint16), lossless=True)

# one multi-frame file: the row direction reversed (x decreasing along a
# row), frames in shuffled order, positions per frame
def multiframe(ts, name, positions=True, split=1):
    ds = base("1.2.826.0.1.3680043.8.498.11", "multi-frame", ts)
    ds.NumberOfFrames = NZ
    order = rng.permutation(NZ)
    xs_rev = xs[::-1]
    frames = np.stack([phantom(xs_rev, ys, zs[k]) for k in order])
    shared = Dataset()
    po = Dataset(); po.ImageOrientationPatient = [-1, 0, 0, 0, 1, 0]
    shared.PlaneOrientationSequence = Sequence([po])
    pm = Dataset(); pm.PixelSpacing = [SY, SX]; pm.SliceThickness = SZ
    shared.PixelMeasuresSequence = Sequence([pm])
    ds.SharedFunctionalGroupsSequence = Sequence([shared])
    del ds.PixelSpacing
    if positions:
        items = []
        for k in order:
            it = Dataset(); pp = Dataset()
            pp.ImagePositionPatient = [float(xs[-1]), Y0, float(zs[k])]
            it.PlanePositionSequence = Sequence([pp])
            items.append(it)
        ds.PerFrameFunctionalGroupsSequence = Sequence(items)
    else:
        ds.ImageOrientationPatient = [-1, 0, 0, 0, 1, 0]
    if ts == RLELossless:
        ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds.PixelData = frames.tobytes()
        ds.compress(RLELossless, frames)
    elif ts in (JPEG2000Lossless, JPEGXL_LOSSLESS, JPEGLosslessSV1):
        # imagecodecs' OpenJPEG (a bare J2K codestream), libjxl (its box
        # container) and libjpeg-turbo (lossless, predictor 1), lossless;
        # the phantom's stored values are all positive
        # split: each frame in that many fragments, without an offset table
        ds.PixelData = encapsulate([encode(ts, f) for f in frames], has_bot=split == 1,
                                   fragments_per_frame=split)
        ds["PixelData"].VR = "OB"
    else:
        ds.PixelData = frames.tobytes()
    save(ds, os.path.join(out, name))

multiframe(ExplicitVRLittleEndian, "multiframe.dcm")
multiframe(RLELossless, "multiframe_rle")
multiframe(DeflatedExplicitVRLittleEndian, "multiframe_deflated.dcm")
multiframe(ExplicitVRLittleEndian, "mf_nopos.dcm", positions=False)
multiframe(JPEG2000Lossless, "multiframe_j2k.dcm")
multiframe(JPEGXL_LOSSLESS, "multiframe_jxl.dcm")
multiframe(JPEGLosslessSV1, "multiframe_ljpeg.dcm")
multiframe(JPEG2000Lossless, "multiframe_j2k_split.dcm", split=3)

# hostile folders, a few slices each
def folder(name, slices):
    d = os.path.join(out, name)
    os.makedirs(d)
    for i, ds in enumerate(slices):
        save(ds, os.path.join(d, f"s{i}"))
    return d

E = ExplicitVRLittleEndian
few = [slice_ds(S1, k, zs[k], E) for k in range(5)]
folder("two_series", few + [slice_ds("1.2.826.0.1.3680043.8.498.12", 0, 0.0, E, desc="scout")])
# a colour screenshot in its own series beside the CT: the CT reads; the
# same screenshot in the CT's series refuses it
rgb = slice_ds("1.2.826.0.1.3680043.8.498.13", 0, 0.0, E, desc="screenshot")
rgb.SamplesPerPixel, rgb.PhotometricInterpretation, rgb.PlanarConfiguration = 3, "RGB", 0
rgb.BitsAllocated, rgb.BitsStored, rgb.HighBit, rgb.PixelRepresentation = 8, 8, 7, 0
rgb.PixelData = bytes(NX * NY * 3)
folder("with_screenshot", few + [rgb])
rgb.SeriesInstanceUID = S1
folder("screenshot_in_series", few + [rgb])
folder("uneven", [slice_ds(S1, k, z, E) for k, z in enumerate([0, 1.25, 2.5, 3.75, 5.5, 6.75])])
folder("duplicate", [slice_ds(S1, k, z, E) for k, z in enumerate([0, 1.25, 2.5, 2.5, 3.75])])
c, s = np.cos(0.5), np.sin(0.5)
folder("oblique", [slice_ds(S1, k, 0, E, iop=(c, s, 0, -s, c, 0), pos=(X0, Y0, 1.25 * k)) for k in range(4)])
huge = [slice_ds(S1, k, zs[k], E) for k in range(3)]
for ds in huge:
    ds.Rows, ds.Columns = 60000, 60000
folder("huge", huge)
short = [slice_ds(S1, k, zs[k], E) for k in range(3)]
short[1].PixelData = short[1].PixelData[: len(short[1].PixelData) // 2]
short[1].ImageComments = "x" * 4000  # the file is long enough: the element is short
folder("short_pixels", short)
d = folder("truncated", [slice_ds(S1, k, zs[k], E) for k in range(3)])
p = os.path.join(d, "s1")
data = open(p, "rb").read()
open(p, "wb").write(data[: len(data) - 1000])
d = folder("cut_header", [slice_ds(S1, k, zs[k], E) for k in range(3)])
p = os.path.join(d, "s1")
data = open(p, "rb").read()
open(p, "wb").write(data[:300])
# compressed frames whose own header disagrees with the file's: an empty
# JPEG 2000 SIZ; real codestreams of 64 x 48 pixels in files of 40 x 36
def coded(name, ts, payload):
    sl = [slice_ds(S1, k, zs[k], E) for k in range(3)]
    for ds in sl:
        ds.file_meta.TransferSyntaxUID = ts
        ds.PixelData = encapsulate([payload])
        ds["PixelData"].VR = "OB"
    folder(name, sl)
big = (np.arange(64 * 48).reshape(48, 64) % 1000).astype(np.int16)
coded("jpeg2000", JPEG2000Lossless, b"\xff\x4f\xff\x51" + b"\0" * 60)
coded("j2k_size", JPEG2000Lossless, encode(JPEG2000Lossless, big))
coded("jxl_size", JPEGXL_LOSSLESS, encode(JPEGXL_LOSSLESS, big))
coded("jpeg_size", JPEGLosslessSV1, encode(JPEGLosslessSV1, big))
# frames of 8-bit samples in files of 16 (the decoders would scale them by
# 257), a 3-channel JPEG XL, an RLE frame of two segments the first of
# which runs to the end (dicom-rs' decoder indexed past it: a panic)
import imagecodecs
small8 = (np.arange(40 * 36).reshape(36, 40) % 200).astype(np.uint8)
coded("jxl_8bit", JPEGXL_LOSSLESS, imagecodecs.jpegxl_encode(small8, lossless=True))
coded("ljpeg_8bit", JPEGLosslessSV1, imagecodecs.jpeg8_encode(small8, lossless=True, predictor=1))
coded("jxl_rgb", JPEGXL_LOSSLESS, imagecodecs.jpegxl_encode(np.stack([small8.astype(np.uint16)] * 3, -1), lossless=True))
# a 3000 x 3000 frame (18 MB), flat but for a patch of noise, in ~60 kB:
# beyond dicom-rs' 64:1 guard, within pss's own bound of 1024:1
img = np.full((3000, 3000), 100, np.int16)
img[:200, :200] = np.random.default_rng(5).integers(0, 1024, (200, 200))
flat = encode(JPEG2000Lossless, img)
assert 18_000_000 // 1024 < len(flat) < 18_000_000 // 64, len(flat)
sl = [slice_ds(S1, k, zs[k], E) for k in range(2)]
for ds in sl:
    ds.Rows, ds.Columns = 3000, 3000
    ds.file_meta.TransferSyntaxUID = JPEG2000Lossless
    ds.PixelData = encapsulate([flat])
    ds["PixelData"].VR = "OB"
folder("flat_3000", sl)
garbage = np.random.default_rng(3).bytes(300)
coded("rle_garbage", RLELossless, b"\x02\0\0\0\x40\0\0\0" + b"\0" * 56 + garbage)

# sample types: uint8 MONOCHROME1 (read as stored), uint16 with 12 bits
# stored and junk above them (masked), int16 with 12 bits stored (sign
# extended), int32; each 3 slices of 4x3 pixels, values v = 7*i + 3*j + k
def typed(name, bits, stored, signed, mono, fill):
    sl = []
    for k in range(3):
        ds = base("1.2.826.0.1.3680043.8.498.20", name, E)
        ds.Rows, ds.Columns = 3, 4
        ds.PhotometricInterpretation = mono
        ds.BitsAllocated, ds.BitsStored, ds.HighBit = bits, stored, stored - 1
        ds.PixelRepresentation = 1 if signed else 0
        del ds.RescaleSlope, ds.RescaleIntercept
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.ImagePositionPatient = [0, 0, 2.0 * k]
        j, i = np.mgrid[0:3, 0:4]
        ds.PixelData = fill(7 * i + 3 * j + k).tobytes()
        sl.append(ds)
    folder(name, sl)

typed("u8_mono1", 8, 8, False, "MONOCHROME1", lambda v: (200 - v).astype(np.uint8))
typed("u12_junk", 16, 12, False, "MONOCHROME2", lambda v: (v * 100 + 0xF000).astype(np.uint16))
typed("i12", 16, 12, True, "MONOCHROME2", lambda v: ((v * -50) & 0x0FFF).astype(np.uint16))
typed("i32", 32, 32, True, "MONOCHROME2", lambda v: (v * -100000).astype(np.int32))"#;

const C: [f64; 3] = [-14.0 + 16.3, 20.5 + 12.1, 31.0];
const R: f64 = 8.0;

fn write(name: &str) -> PathBuf {
    let d = dir(name);
    run_python(WRITER, &d, "pydicom and imagecodecs");
    d
}

#[test]
fn a_pydicom_ct_series_reads_in_hounsfield_units_with_its_geometry() {
    let d = write("series");
    let series = d.join("series");
    let v = read(&series).unwrap();
    assert_eq!(v.dims, [40, 36, 30]);
    // PixelSpacing [0.7, 0.8] is [between rows (y), between columns (x)]
    assert_eq!(v.spacing, [0.8, 0.7, 1.25]);
    // the lowest slice (the last instance) is the origin
    assert_eq!(v.origin, [-14.0, 20.5, 50.0 - 29.0 * 1.25]);
    // the samples are the phantom in HU: stored * 0.5 - 1024
    let (lo, hi) = v
        .data
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    assert!(
        lo > -1000.5 && lo < -990.0 && hi > 390.0 && hi < 400.5,
        "HU range {lo}..{hi}"
    );
    for (i, j, k) in [
        (0, 0, 0),
        (19, 17, 14),
        (39, 35, 29),
        (20, 17, 13),
        (5, 30, 22),
    ] {
        let p = [
            v.origin[0] + i as f64 * v.spacing[0],
            v.origin[1] + j as f64 * v.spacing[1],
            v.origin[2] + k as f64 * v.spacing[2],
        ];
        let r = ((p[0] - C[0]).powi(2) + (p[1] - C[1]).powi(2) + (p[2] - C[2]).powi(2)).sqrt();
        let hu = -300.0 + 700.0 * ((R - r) / 1.5).tanh();
        let stored = ((hu + 1024.0) / 0.5).round();
        let want = (stored * 0.5 - 1024.0) as f32;
        let got = v.data[i + 40 * (j + 36 * k)];
        assert_eq!(got, want, "voxel {i} {j} {k} at {p:?}");
    }
    // the NRRD of the same volume (SimpleITK, float32 HU), bit for bit
    let nrrd = read(&d.join("phantom.nrrd")).unwrap();
    same(&nrrd, &v, "series vs NRRD");
    // a multi-frame file, row direction reversed and frames shuffled, plain,
    // RLE and deflated: the same
    for f in [
        "multiframe.dcm",
        "multiframe_rle",
        "multiframe_deflated.dcm",
        "multiframe_j2k.dcm",
        "multiframe_jxl.dcm",
        "multiframe_ljpeg.dcm",
        "multiframe_j2k_split.dcm",
    ] {
        let m = read(&d.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        same(&nrrd, &m, f);
    }
    // the packed volume keeps the int16 samples and carries the rescaling
    let packed = pss_io::read_volume_packed(&series, &Default::default()).unwrap();
    assert_eq!(packed.stored, pss_core::DType::I16);
    assert_eq!(packed.scale, Some((0.5, -1024.0)));

    // the surface at the iso halfway between background and sphere lies on
    // the sphere in patient coordinates: within 0.1 voxel (rms as
    // extracted, every point once refined on the field values)
    let voxel = 0.7;
    let mut opts = pss::ExtractOptions::iso(-300.0);
    for refine in [false, true] {
        opts.refine = refine.then(Default::default);
        let e = pss::extract(&packed, &opts, &pss::Backend::Cpu, &|_, _, _| {}).unwrap();
        assert!(e.points.len() > 500, "{} points", e.points.len());
        let off: Vec<f64> = e
            .points
            .pos
            .iter()
            .map(|q| {
                let d = [0, 1, 2].map(|a| q[a] as f64 - C[a]);
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() - R
            })
            .collect();
        let rms = (off.iter().map(|o| o * o).sum::<f64>() / off.len() as f64).sqrt();
        let worst = off.iter().fold(0f64, |w, o| w.max(o.abs()));
        let mean = off.iter().sum::<f64>() / off.len() as f64;
        eprintln!(
            "refine {refine}: {} points, mean {mean:.4} rms {rms:.4} worst {worst:.4} mm",
            off.len()
        );
        assert!(
            mean.abs() < 0.1 * voxel && rms < 0.1 * voxel,
            "refine {refine}: the points lie {mean} mm (mean), {rms} mm (rms) off the sphere of radius {R} (0.1 voxel = {} mm)",
            0.1 * voxel
        );
        if refine {
            assert!(
                worst < 0.1 * voxel,
                "a refined point lies {worst} mm off the sphere (0.1 voxel = {} mm)",
                0.1 * voxel
            );
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// Reads the mutant `m` (`what` in messages): within `limit` seconds, no
/// panic, read or refused with one line; whether it was refused.
fn judge(m: &std::path::Path, what: &str, limit: f64) -> bool {
    let t0 = std::time::Instant::now();
    let r = std::panic::catch_unwind(|| pss_io::dicom::read_packed(m));
    assert!(
        t0.elapsed().as_secs_f64() < limit,
        "{what} took {:?}",
        t0.elapsed()
    );
    match r {
        Err(_) => panic!("{what} panicked"),
        Ok(Ok(_)) => false,
        Ok(Err(e)) => {
            assert_eq!(e.to_string().lines().count(), 1, "{what}: {e}");
            true
        }
    }
}

/// Mutants of a slice file (bytes changed, cut short) are read or refused
/// with one line, never a panic, and quickly (no buffer of a hostile length).
#[test]
fn mutated_files_never_panic() {
    let d = write("mutants");
    let src = std::fs::read(d.join("series/IM0000.dcm")).unwrap();
    let m = d.join("m.dcm");
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let (mut ok, mut refused) = (0, 0);
    for t in 0..600 {
        let mut b = src.clone();
        if t % 5 == 4 {
            b.truncate(132 + (next() as usize) % (b.len() - 132));
        } else {
            // the header is where the lengths are: most changes land there
            let span = if t % 2 == 0 {
                1200.min(b.len())
            } else {
                b.len()
            };
            for _ in 0..1 + next() % 6 {
                let at = 132 + (next() as usize) % (span - 132);
                b[at] = next() as u8;
            }
        }
        std::fs::write(&m, &b).unwrap();
        // a declared length past the end is refused before the crate
        // allocates it (it zeroes a buffer of that length first: seconds)
        if judge(&m, &format!("mutant {t}"), 1.0) {
            refused += 1;
        } else {
            ok += 1;
        }
    }
    eprintln!("{ok} mutants read, {refused} refused");
    assert!(refused > 100, "{refused} refused");
    // compressed frames changed in their codestreams (the file's second
    // half) or cut short: the decoders (openjp2, jxl-oxide, jpeg-decoder)
    // refuse or read, never panic, never allocate a hostile picture
    for f in [
        "multiframe_j2k.dcm",
        "multiframe_jxl.dcm",
        "multiframe_ljpeg.dcm",
    ] {
        let src = std::fs::read(d.join(f)).unwrap();
        let (mut ok, mut refused) = (0, 0);
        for t in 0..150 {
            let mut b = src.clone();
            let half = b.len() / 2;
            if t % 5 == 4 {
                b.truncate(half + (next() as usize) % half);
            } else {
                for _ in 0..1 + next() % 8 {
                    let at = half + (next() as usize) % half;
                    b[at] = next() as u8;
                }
            }
            std::fs::write(&m, &b).unwrap();
            if judge(&m, &format!("{f} mutant {t}"), 2.0) {
                refused += 1;
            } else {
                ok += 1;
            }
        }
        eprintln!("{f}: {ok} mutants read, {refused} refused");
        assert!(refused > 10, "{f}: {refused} refused");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn sample_types_read_as_stored() {
    let d = write("types");
    type Case = (&'static str, fn(f32) -> f32);
    let cases: [Case; 4] = [
        ("u8_mono1", |v| 200.0 - v),
        ("u12_junk", |v| v * 100.0),
        ("i12", |v| v * -50.0),
        ("i32", |v| v * -100000.0),
    ];
    for (name, f) in cases {
        let v = read(&d.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(v.dims, [4, 3, 3], "{name}");
        assert_eq!(v.spacing, [0.8, 0.7, 2.0], "{name}");
        for k in 0..3 {
            for j in 0..3 {
                for i in 0..4 {
                    let want = f((7 * i + 3 * j + k) as f32);
                    assert_eq!(v.data[i + 4 * (j + 3 * k)], want, "{name} at {i} {j} {k}");
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn hostile_series_are_refused_with_one_line() {
    let d = write("hostile");
    for (name, want) in [
        ("two_series", "holds 2 DICOM series"),
        (
            "screenshot_in_series",
            "PhotometricInterpretation \"RGB\" with 3 samples",
        ),
        ("uneven", "uneven slice gap: 1.75 mm"),
        ("duplicate", "duplicate slice position"),
        ("oblique", "not axis-aligned"),
        ("huge", "Rows 60000 x Columns 60000"),
        ("short_pixels", "truncated pixel data"),
        ("truncated", "truncated: Rows 36 x Columns 40"),
        (
            "cut_header",
            "truncated: element (0002,0012) declares 28 bytes",
        ),
        ("jpeg2000", "a JPEG 2000 SIZ marker with an empty image"),
        (
            "j2k_size",
            "a frame of 64 x 48 pixels, the header says Columns 40 x Rows 36",
        ),
        (
            "jxl_size",
            "a frame of 64 x 48 pixels, the header says Columns 40 x Rows 36",
        ),
        (
            "jpeg_size",
            "a frame of 64 x 48 pixels, the header says Columns 40 x Rows 36",
        ),
        (
            "jxl_8bit",
            "a JPEG XL frame of 8-bit samples, the header says BitsAllocated 16",
        ),
        (
            "ljpeg_8bit",
            "a JPEG frame of 8-bit precision, the header says BitsAllocated 16",
        ),
        (
            "jxl_rgb",
            "a JPEG XL frame of 3 channels, the header says 1 sample per pixel",
        ),
        (
            "rle_garbage",
            "the compressed data are corrupt or cut short",
        ),
        (
            "flat_3000",
            "compressed beyond 64:1, which dicom-rs does not decode",
        ),
        ("mf_nopos.dcm", "without a position for each frame"),
    ] {
        let e = read(&d.join(name))
            .err()
            .unwrap_or_else(|| panic!("{name}: read, not refused"));
        assert!(e.contains(want), "{name}: {e}");
        assert_eq!(e.lines().count(), 1, "{name}: {e}");
    }
    // the listing names each series: UID, description, slice count
    let e = read(&d.join("two_series")).unwrap_err();
    assert!(
        e.contains("1.2.826.0.1.3680043.8.498.10 \"phantom\" (5 slices)")
            && e.contains("1.2.826.0.1.3680043.8.498.12 \"scout\" (1 slices)"),
        "{e}"
    );
    // a series chosen by its UID reads
    let v = pss_io::dicom::read_series(&d.join("two_series"), Some("1.2.826.0.1.3680043.8.498.10"))
        .unwrap();
    assert_eq!(v.dims, [40, 36, 5]);
    let v = read(&d.join("with_screenshot")).unwrap();
    assert_eq!(v.dims, [40, 36, 5]);
    let e = pss_io::dicom::read_series(
        &d.join("with_screenshot"),
        Some("1.2.826.0.1.3680043.8.498.13"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("only greyscale"), "{e}");
    // a folder with only non-DICOM files is not read as DICOM
    let empty = d.join("no_dicom");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::write(empty.join("notes"), "text").unwrap();
    let e = read(&empty).unwrap_err();
    assert_eq!(e.lines().count(), 1, "{e}");
    let _ = std::fs::remove_dir_all(&d);
}

/// pydicom's own test files (shipped in its wheel: an MR slice written
/// explicit, implicit, RLE and JPEG 2000 lossless; a CT slice; a lossy
/// JPEG 2000 CT of 14 stored bits) read as pydicom decodes them (its
/// pixel_array through Pillow's OpenJPEG), sample for sample; its big
/// endian and JPEG-LS files refused naming the syntax.
#[test]
fn pydicom_test_files_read_as_pydicom_decodes_them() {
    let d = dir("pydicom_files");
    run_python(
        r#"
import sys, os, shutil, warnings
import pydicom
from pydicom.data import get_testdata_file
warnings.simplefilter("ignore")
out = sys.argv[1]
for f in ["MR_small.dcm", "MR_small_implicit.dcm", "MR_small_RLE.dcm",
          "MR_small_jp2klossless.dcm", "CT_small.dcm", "693_J2KI.dcm",
          "MR_small_bigendian.dcm", "MR_small_jpeg_ls_lossless.dcm"]:
    p = get_testdata_file(f)
    shutil.copy(p, os.path.join(out, f))
    if "bigendian" in f or "jpeg_ls" in f:
        continue
    a = pydicom.dcmread(p).pixel_array
    open(os.path.join(out, f + ".raw"), "wb").write(a.astype(a.dtype.newbyteorder("<")).tobytes())
"#,
        &d,
        "pydicom and Pillow",
    );
    let mr = std::fs::read(d.join("MR_small.dcm.raw")).unwrap();
    for f in [
        "MR_small.dcm",
        "MR_small_implicit.dcm",
        "MR_small_RLE.dcm",
        "MR_small_jp2klossless.dcm",
        "CT_small.dcm",
        "693_J2KI.dcm",
    ] {
        let v = pss_io::dicom::read_packed(&d.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        let want = std::fs::read(d.join(format!("{f}.raw"))).unwrap();
        assert_eq!(v.stored, pss_core::DType::I16, "{f}");
        assert_eq!(v.bytes.len(), want.len(), "{f}");
        if let Some(k) = (0..want.len()).find(|&k| v.bytes[k] != want[k]) {
            panic!("{f}: byte {k} differs from pydicom's pixel_array");
        }
        if f.starts_with("MR_small") {
            assert_eq!(v.bytes, mr, "{f}: the same MR slice");
            assert_eq!(v.dims, [64, 64, 1], "{f}");
        }
    }
    for (f, why) in [
        ("MR_small_bigendian.dcm", "Explicit VR Big Endian"),
        ("MR_small_jpeg_ls_lossless.dcm", "JPEG-LS"),
    ] {
        let e = read(&d.join(f)).unwrap_err();
        assert!(
            e.contains(why) && e.contains("is not decoded by pss"),
            "{f}: {e}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}
