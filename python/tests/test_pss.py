"""The Python module against analytic volumes, the command line and bad input."""

import subprocess
import threading
import time

import numpy as np
import pytest

import pss
from conftest import ROOT, read_ply, xyz


def sphere(shape=(56, 48, 40), center=(20.0, 24.0, 28.0), r=14.0, width=1.5, dtype=np.float32):
    """A smooth bright ball (tanh profile, 255 inside, 0 outside) indexed
    [z, y, x]; center in (x, y, z) voxels; the iso-surface 127.5 is the
    sphere of radius r exactly."""
    z, y, x = np.meshgrid(*[np.arange(n, dtype=np.float64) for n in shape], indexing="ij")
    d = np.sqrt((x - center[0]) ** 2 + (y - center[1]) ** 2 + (z - center[2]) ** 2)
    return (127.5 * (1.0 - np.tanh((d - r) / width))).astype(dtype)


def test_sphere_within_005_voxel_rms():
    c, r = np.array([20.0, 24.0, 28.0]), 14.0
    s = pss.extract(sphere(), iso=127.5)
    p, n = s["points"], s["normals"]
    assert p.dtype == np.float32 and p.shape[1] == 3 and len(p) > 1000
    assert n.shape == p.shape and s["radius"].shape == s["quality"].shape == (len(p),)
    err = np.linalg.norm(p - c, axis=1) - r
    rms = float(np.sqrt(np.mean(err ** 2)))
    print(f"\nsphere r=14 (tanh profile): {len(p)} points, RMS {rms:.4f} voxel")
    assert rms < 0.05, rms
    # normals point outward, from high to low values
    out = (p - c) / np.linalg.norm(p - c, axis=1)[:, None]
    assert np.mean(np.sum(out * n, axis=1)) > 0.99
    st = s["stats"]
    assert st["output_points"] == len(p) and list(st["dims"]) == [40, 48, 56]
    assert st["stage"] == "refine" and st["refine_h"] is not None


def test_spacing_origin_and_dtypes():
    """World coordinates are origin + index * spacing in (x, y, z); integer
    and float64 volumes give the float32 volume's points."""
    vol = sphere()
    ref = pss.extract(vol, iso=127.5, stage="corrector")["points"]
    w = pss.extract(vol, spacing=(0.5, 0.5, 0.5), origin=(10, -20, 30), iso=127.5,
                    stage="corrector")["points"]
    assert len(w) == len(ref)
    np.testing.assert_allclose(w, ref * 0.5 + np.array([10, -20, 30]), atol=1e-4)
    # a non-contiguous view and float64: converted once, the same points
    f64 = pss.extract(np.asfortranarray(vol.astype(np.float64)), iso=127.5, stage="corrector")
    np.testing.assert_array_equal(f64["points"], ref)
    u8 = sphere(dtype=np.float32).round().astype(np.uint8)
    a = pss.extract(u8, iso=127.5, stage="corrector")["points"]
    b = pss.extract(u8.astype(np.float32), iso=127.5, stage="corrector")["points"]
    np.testing.assert_array_equal(a, b)
    for t in (np.uint16, np.int16):
        c = pss.extract(u8.astype(t), iso=127.5, stage="corrector")["points"]
        np.testing.assert_array_equal(c, b)


def test_mni_same_points_as_cli(cli, mni, tmp_path):
    vol, spacing, origin = pss.read_volume(mni)
    assert vol.shape == (189, 233, 197) and vol.dtype == np.float32
    t = time.perf_counter()
    s = pss.extract(vol, spacing, origin, iso=90, stage="corrector")
    py_s = time.perf_counter() - t
    out, stats = tmp_path / "x.ply", tmp_path / "x.json"
    subprocess.run([str(cli), "-q", "extract", str(mni), "--iso", "90", "--stage", "corrector",
                    "-o", str(out), "--stats", str(stats)], check=True)
    v = read_ply(out)
    assert len(v) == len(s["points"])
    # the same floats, bit for bit, on the same backend and device
    assert np.array_equal(xyz(v).view(np.uint32), s["points"].view(np.uint32))
    assert np.array_equal(xyz(v, ("nx", "ny", "nz")), s["normals"])
    assert np.array_equal(v["radius"], s["radius"]) and np.array_equal(v["quality"], s["quality"])
    import json
    c = json.loads(stats.read_text())
    assert c["device"] == s["stats"]["device"]
    cs = c["seconds"]
    print(f"\nMNI iso 90 corrector: pss.extract {py_s:.3f} s (stages {sum(s['stats']['seconds'].values()):.3f} s); "
          f"CLI stages {cs['weights'] + cs['predictor'] + cs['corrector']:.3f} s + read {cs['read']:.3f} s + write {cs['write']:.3f} s")


def test_ply_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    p = rng.normal(size=(500, 3)).astype(np.float32)
    n = p / np.linalg.norm(p, axis=1)[:, None]
    r = rng.uniform(0.01, 0.1, 500).astype(np.float32)
    q = rng.uniform(0, 1, 500).astype(np.float32)
    col = rng.integers(0, 256, (500, 3), dtype=np.uint8)
    for ascii_ in (False, True):
        f = tmp_path / f"r{int(ascii_)}.ply"
        pss.write(f, p, n, r, quality=q, colors=col, ascii=ascii_)
        v = read_ply(f)
        np.testing.assert_array_equal(xyz(v), p)
        np.testing.assert_array_equal(xyz(v, ("nx", "ny", "nz")), n)
        np.testing.assert_array_equal(v["radius"], r)
        np.testing.assert_array_equal(v["quality"], q)
        np.testing.assert_array_equal(xyz(v, ("red", "green", "blue")), col)
    # no temporaries left beside the outputs; glTF and 3DGS through the same sinks
    pss.write(tmp_path / "g.glb", p, n, r)
    assert (tmp_path / "g.glb").read_bytes()[:4] == b"glTF"
    pss.write(tmp_path / "s.ply", p, n, r, format="3dgs", sh_degree=0)
    assert "f_dc_0" in read_ply(tmp_path / "s.ply").dtype.names
    assert sorted(x.name for x in tmp_path.iterdir()) == ["g.glb", "r0.ply", "r1.ply", "s.ply"]


def test_read_cloud(tmp_path):
    """pss.read_cloud gives back what pss.write wrote (surfel PLY, XYZ), the
    horse scan's vertices, a far (UTM-like) cloud relative to its origin,
    and names the file it cannot read."""
    rng = np.random.default_rng(2)
    p = rng.normal(size=(300, 3)).astype(np.float32)
    n = p / np.linalg.norm(p, axis=1)[:, None]
    r = rng.uniform(0.01, 0.1, 300).astype(np.float32)
    col = rng.integers(0, 256, (300, 3), dtype=np.uint8)
    pss.write(tmp_path / "s.ply", p, n, r, colors=col)
    c = pss.read_cloud(tmp_path / "s.ply")
    np.testing.assert_array_equal(c["points"], p)
    # (the writer stores unit normals, renormalised in float32)
    np.testing.assert_allclose(c["normals"], n, atol=2e-7)
    np.testing.assert_array_equal(c["radius"], r)
    np.testing.assert_array_equal(c["colors"], col)
    assert c["origin"] == (0.0, 0.0, 0.0) and c["dropped_nan"] == 0
    # text without normals; a NaN row dropped and counted
    (tmp_path / "t.xyz").write_text("0 0 0\n1 0 0\nnan 1 1\n0 1 0\n")
    t = pss.read_cloud(tmp_path / "t.xyz")
    assert t["points"].shape == (3, 3) and t["normals"] is None and t["dropped_nan"] == 1
    horse = pss.read_cloud(ROOT / "data" / "cache" / "horse_48485v.ply")
    assert horse["points"].shape == (48485, 3) and horse["points"].dtype == np.float32
    # far from 0 for its size: measured from its centre, the world exact in f64
    far = np.array([[500012.25, 4100008.5, 251.0], [500031.75, 4100012.0, 252.5],
                    [500020.0, 4100010.0, 251.5]])
    np.savetxt(tmp_path / "utm.xyz", far, fmt="%.3f")
    u = pss.read_cloud(tmp_path / "utm.xyz")
    world = np.asarray(u["origin"]) + u["points"].astype(np.float64)
    np.testing.assert_allclose(world, far, atol=1e-3)
    assert max(abs(x) for x in u["origin"]) > 1e5
    # 16-bit colours (PDAL's PLY, from LAS) scaled to 8 bits, not clipped white
    (tmp_path / "c16.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
        "property float z\nproperty ushort red\nproperty ushort green\nproperty ushort blue\n"
        "end_header\n0 0 0 30000 10000 65535\n1 0 0 0 257 514\n")
    np.testing.assert_array_equal(pss.read_cloud(tmp_path / "c16.ply")["colors"],
                                  [[117, 39, 255], [0, 1, 2]])
    for bad in ([], [300], [-1]):
        with pytest.raises(ValueError, match="classes"):
            pss.read_cloud(tmp_path / "s.ply", classes=bad)
    with pytest.raises(FileNotFoundError, match="nope.ply"):
        pss.read_cloud(tmp_path / "nope.ply")
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 9\n"
                                       b"property float x\nproperty float y\nproperty float z\n"
                                       b"end_header\n" + b"\0" * 12)
    with pytest.raises(OSError, match="bad.ply"):
        pss.read_cloud(tmp_path / "bad.ply")


def test_float64_world_coordinates_keep_their_precision(tmp_path):
    """float64 points far from 0 (a lidar tile in UTM): project, write and
    render measure them from their centre; float32 would round them to
    0.25 m at 4e6 m (project moved points 2.2 m, write stored 0.125 m steps)."""
    g = np.arange(60, dtype=np.float64) * 0.5
    x, y = np.meshgrid(g, g)
    z = 0.2 * np.sin(x / 3.0) * np.cos(y / 4.0)
    w = np.stack([x.ravel() + 512345.125, y.ravel() + 4123440.025, z.ravel() + 210.5], 1)
    p = pss.project(w, backend="cpu")
    assert p["points"].dtype == np.float64
    moved = np.linalg.norm(p["points"] - w[p["index"]], axis=1)
    assert np.percentile(moved, 99) < 0.05, np.percentile(moved, 99)
    f = tmp_path / "w.ply"
    pss.write(f, w, np.tile([0.0, 0.0, 1.0], (len(w), 1)))
    c = pss.read_cloud(f)
    back = np.asarray(c["origin"]) + c["points"].astype(np.float64)
    assert np.abs(back - w).max() < 1e-3
    t = tmp_path / "w.xyz"
    pss.write(t, w, np.tile([0.0, 0.0, 1.0], (len(w), 1)))
    assert np.abs(np.loadtxt(t)[:, :3] - w).max() < 1e-6
    img = pss.render(w, size=(48, 48), backend="cpu")
    assert (img != img[0, 0]).any(axis=2).sum() > 200


def test_bad_input_raises(tmp_path):
    vol = sphere()
    with pytest.raises(ValueError, match="3-D"):
        pss.extract(vol[0], iso=127.5)
    with pytest.raises(ValueError, match="spacing"):
        pss.extract(vol, spacing=(1, float("nan"), 1), iso=127.5)
    with pytest.raises(ValueError, match="not strictly inside the data range"):
        pss.extract(vol, iso=1000.0)
    with pytest.raises(ValueError, match="stage"):
        pss.extract(vol, iso=127.5, stage="final")
    with pytest.raises(ValueError, match="iso"):
        pss.extract(vol)
    with pytest.raises(ValueError, match="dtype"):
        pss.extract(vol.astype(np.complex64), iso=127.5)
    with pytest.raises(ValueError, match="backend"):
        pss.extract(vol, iso=127.5, backend="gpu")
    with pytest.raises(ValueError, match="iters"):
        pss.extract(vol, iso=127.5, iters=0)
    missing = tmp_path / "nope.nii.gz"
    with pytest.raises(FileNotFoundError, match="nope.nii.gz"):
        pss.read_volume(missing)
    with pytest.raises(OSError, match=str(tmp_path)):
        pss.read_volume(tmp_path)  # an empty folder: neither DICOM nor TIFF slices
    bad = tmp_path / "bad.nrrd"
    bad.write_bytes(b"not a volume")
    with pytest.raises(OSError, match="bad.nrrd"):
        pss.read_volume(bad)
    p = np.zeros((20, 3), np.float32)
    with pytest.raises(IsADirectoryError, match="is a directory"):
        pss.write(tmp_path, p, p)
    with pytest.raises(OSError, match=r"x\.unknown: output must end in \.ply"):
        pss.write(tmp_path / "x.unknown", p, p)
    with pytest.raises(OSError, match="no_dir"):
        pss.write(tmp_path / "no_dir" / "x.ply", p, p)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        pss.write(tmp_path / "x.ply", p[:, :2], p)
    with pytest.raises(ValueError, match="format"):
        pss.write(tmp_path / "x.ply", p, p, format="las")
    with pytest.raises(ValueError, match="device"):
        pss.extract(vol, iso=127.5, backend="cpu", device="pocl")


def test_progress_callback():
    seen = []
    pss.extract(sphere(), iso=127.5, progress=lambda *a: seen.append(a))
    stages = {s for s, _, _ in seen}
    assert {"predictor", "corrector"} <= stages, stages
    assert all(0 <= d <= t for _, d, t in seen)

    def bad(stage, done, total):
        raise KeyError("stop")

    with pytest.raises(KeyError, match="stop"):
        pss.extract(sphere(), iso=127.5, progress=bad)


def test_gil_released_during_extraction():
    vol = sphere((96, 96, 96), (48.0, 48.0, 48.0), 36.0)
    count, stop = [0], threading.Event()

    def counter():
        while not stop.is_set():
            count[0] += 1

    th = threading.Thread(target=counter)
    th.start()
    try:
        time.sleep(0.05)
        before = count[0]
        t = time.perf_counter()
        pss.extract(vol, iso=127.5, backend="cpu")
        seconds = time.perf_counter() - t
        during = count[0] - before
    finally:
        stop.set()
        th.join()
    assert seconds > 0.2, seconds
    # with the GIL held the counter would stand still for the whole call
    assert during > 10000, (during, seconds)


def test_project_and_render():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(4000, 3))
    p = d / np.linalg.norm(d, axis=1)[:, None]
    noisy = (p * (1 + 0.01 * rng.normal(size=(4000, 1)))).astype(np.float32)
    s = pss.project(noisy)
    r_in = np.abs(np.linalg.norm(noisy, axis=1) - 1)
    r_out = np.abs(np.linalg.norm(s["points"], axis=1) - 1)
    assert len(s["points"]) == len(s["index"]) > 3900
    assert np.sqrt(np.mean(r_out ** 2)) < 0.5 * np.sqrt(np.mean(r_in ** 2))
    assert s["stats"]["output_points"] == len(s["points"])
    # index: the input rows, also when some rows are not finite
    holed = noisy.copy()
    holed[::100] = np.nan
    t = pss.project(holed)
    assert t["index"].max() < len(holed) and not np.isin(t["index"], np.arange(0, 4000, 100)).any()
    assert np.max(np.linalg.norm(t["points"] - holed[t["index"]], axis=1)) < 0.1
    img = pss.render(s["points"], s["normals"], size=(64, 48))
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    # the sphere fills the middle of the frame; the corners are background
    assert not np.array_equal(img[24, 32], img[0, 0])
    side = pss.render(s["points"], eye=(0, -5, 0), target=(0, 0, 0), size=(32, 32))
    assert side.shape == (32, 32, 3)
    with pytest.raises(ValueError, match="differ|eye"):
        pss.render(s["points"], eye=(0, 0, 0), target=(0, 0, 0))


def test_render_volume():
    vol = sphere()
    img = pss.render_volume(vol, iso=127.5, size=(48, 40))
    assert img.shape == (40, 48, 3) and img.dtype == np.uint8
    assert not np.array_equal(img[20, 24], img[0, 0])
    with pytest.raises(ValueError, match="iso"):
        pss.render_volume(vol)
    # the paper's predictor and the refinement (default) see the same sphere
    pred = pss.render_volume(vol, iso=127.5, size=(48, 40), stage="predictor")
    hit = lambda im: np.any(im != im[0, 0], axis=2)  # noqa: E731
    assert (hit(pred) != hit(img)).sum() <= 8
    assert not np.array_equal(pred, img)
    narrow = pss.render_volume(vol, iso=127.5, size=(48, 40), refine_h=1.5)
    assert narrow.shape == img.shape
    with pytest.raises(ValueError, match="predictor"):
        pss.render_volume(vol, iso=127.5, stage="corrector")
    with pytest.raises(ValueError, match="refine_h"):
        pss.render_volume(vol, iso=127.5, stage="predictor", refine_h=1.5)


def test_devices():
    d = pss.devices()
    assert isinstance(d, list) and all(isinstance(x, str) and " / " in x for x in d)
