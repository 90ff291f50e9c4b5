"""pss.dask.extract: slab by slab on Dask, the whole volume's points bit for bit."""

import time

import numpy as np
import pytest

import pss

da = pytest.importorskip("dask.array")
zarr = pytest.importorskip("zarr")
import pss.dask as pdask  # noqa: E402

from conftest import MNI  # noqa: E402


def rows(d):
    """Points, normals, radius, quality as float32 rows (the comparison's unit)."""
    return np.concatenate([d["points"], d["normals"], d["radius"][:, None],
                           d["quality"][:, None]], axis=1).astype(np.float32)


def same(a, b):
    """Same rows in the same order (and so the same set of sorted rows)."""
    return a.shape == b.shape and np.array_equal(a, b)


def sphere(shape=(96, 80, 72), width=2.0, dtype=np.uint8):
    z, y, x = np.mgrid[0:shape[0], 0:shape[1], 0:shape[2]].astype(np.float32)
    r = np.sqrt((x - 36.3) ** 2 + (y - 40.2) ** 2 + (z - 47.7) ** 2)
    return ((np.tanh((28 - r) / width) + 1) * 127.5).astype(dtype)


def test_slabs_give_the_whole_points():
    # a sharp edge (0.6 voxel): the step fit places the points, its window
    # inside the halo
    sharp = sphere(width=0.6, dtype=np.float32)
    # (without refine_h / edge_h a first pass of tasks measures the whole's
    # widths from every slab's noise samples)
    # (taller volumes: the halo of the measured widths is wider than the
    # bounds of given ones)
    tall = (160, 80, 72)
    noisy = (sphere(tall, dtype=np.float32)
             + np.random.default_rng(4).normal(0, 12, tall)).astype(np.float32)
    cases = ((sphere(), dict(stage="corrector")), (sphere(), dict(refine_h=1.3)),
             (sharp, dict(refine_h=1.3, edge_h=2.5)), (sphere(tall), {}),
             (sphere(tall, width=0.6, dtype=np.float32), {}), (noisy, {}))
    for v, kw in cases:
        w = pss.extract(v, iso=127.5, backend="cpu", **kw)
        if "edge_h" in kw:
            assert w["stats"]["edge_fitted"] * 2 > len(w["points"])
        whole = rows(w)
        for chunks, halo in (((24, 80, 72), None), ((32, 80, 72), 4), ((20, 80, 72), 8)):
            d = pdask.extract(da.from_array(v, chunks=chunks), iso=127.5, backend="cpu",
                              halo=halo, **kw)
            assert len(d["slabs"]) >= 3
            # the slabs' windows are smaller than the volume: the cuts are exercised
            assert 2 * d["halo"] + chunks[0] < v.shape[0]
            assert same(rows(d), whole), (kw, chunks, halo)
    # a halo too small for the kernels' reach is not exact (the test can fail)
    d = pdask.extract(da.from_array(v, chunks=(24, 80, 72)), iso=127.5, backend="cpu",
                      halo=1, refine_h=1.3)
    assert not same(rows(d), rows(pss.extract(v, iso=127.5, backend="cpu", refine_h=1.3)))


def test_ome_zarr_geometry_and_output(tmp_path):
    v = sphere()
    sp, org = (0.5, 0.75, 1.25), (10.0, -20.0, 30.0)
    g = zarr.open_group(str(tmp_path / "v.ome.zarr"), mode="w")
    a = g.create_array("0", shape=v.shape, dtype=v.dtype, chunks=(24, 80, 72))
    a[:] = v
    g.attrs["multiscales"] = [{"version": "0.4", "axes": [{"name": n} for n in "zyx"],
                               "datasets": [{"path": "0", "coordinateTransformations": [
                                   {"type": "scale", "scale": list(sp[::-1])},
                                   {"type": "translation", "translation": list(org[::-1])}]}]}]
    whole = pss.extract(v, spacing=sp, origin=org, iso=127.5, backend="cpu", stage="corrector")
    out = tmp_path / "p.ply"
    d = pdask.extract(str(tmp_path / "v.ome.zarr"), iso=127.5, backend="cpu",
                      stage="corrector", output=out)
    assert same(rows(d), rows(whole))
    assert out.stat().st_size > 0


def test_gradient_surfaces_in_slabs_are_the_wholes():
    # the weights normalise by the whole's largest |grad f|, which a first
    # pass of tasks measures slab by slab (each slab's own differs: the
    # test fails with it)
    # a sphere and, 100 slices above it, one of half the contrast: the
    # slabs around the weak one do not reach the strong one's gradients
    z, y, x = np.mgrid[0:200, 0:80, 0:72].astype(np.float32)
    r1 = np.sqrt((x - 36.3) ** 2 + (y - 40.2) ** 2 + (z - 40.7) ** 2)
    r2 = np.sqrt((x - 35.1) ** 2 + (y - 39.6) ** 2 + (z - 150.2) ** 2)
    v = ((np.tanh((20 - r1) / 2.0) + 1) * 127.5 + (np.tanh((20 - r2) / 2.0) + 1) * 64.0)
    v = v.astype(np.float32)
    for kw in (dict(), dict(band="value", k=0.2, threshold=0.3)):
        whole = rows(pss.extract(v, gradient=True, backend="cpu", **kw))
        assert len(whole) > 1000
        d = pdask.extract(da.from_array(v, chunks=(24, 80, 72)), gradient=True, backend="cpu",
                          **kw)
        assert len(d["slabs"]) >= 3
        assert same(rows(d), whole), kw
    with pytest.raises(ValueError, match="not both"):
        pdask.extract(v, iso=127.5, gradient=True)


@pytest.mark.skipif(not MNI.exists(), reason="MNI brain not cached")
def test_mni_zarr_on_a_local_cluster(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    vol, sp, org = pss.read_volume(str(MNI))
    # the refinement's widths from the whole's noise, measured slab by slab
    kw = dict(iso=90.0, backend="cpu")
    t = time.perf_counter()
    w = pss.extract(vol, sp, org, **kw)
    whole = rows(w)
    whole_s = time.perf_counter() - t
    z = zarr.open_array(str(tmp_path / "mni.zarr"), mode="w", shape=vol.shape,
                        dtype=vol.dtype, chunks=(48,) + vol.shape[1:])
    z[:] = vol
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, memory_limit="2GiB",
                                  processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster):
        t = time.perf_counter()
        d = pdask.extract(str(tmp_path / "mni.zarr"), spacing=sp, origin=org, **kw)
        dask_s = time.perf_counter() - t
    print(f"\nMNI iso 90: pss.extract {whole_s:.2f} s, pss.dask.extract ({len(d['slabs'])} "
          f"slabs, halo {d['halo']}, 2 workers) {dask_s:.2f} s, {len(whole)} points")
    assert len(d["slabs"]) == 4
    assert all(st["refine_h"] == w["stats"]["refine_h"] for st in d["stats"])
    assert same(rows(d), whole)


def test_a_slab_far_up_holds_only_itself():
    """``first_slice``: a 96-slice slab at slice 4000 of a volume (1 GB as
    float32 with the slices below) extracts in the whole's frame in the
    memory of the slab (its process's peak RSS, VmHWM: 50 MB), its points
    those of the slab extracted at slice 0, moved up by 4000 slices."""
    import subprocess
    import sys
    code = (
        "import numpy as np, pss, json\n"
        "z, y, x = np.mgrid[0:96, 0:80, 0:72].astype(np.float32)\n"
        "r = np.sqrt((x - 36.3) ** 2 + (y - 40.2) ** 2 + (z - 47.7) ** 2)\n"
        "v = ((np.tanh((28 - r) / 2) + 1) * 127.5).astype(np.uint8)\n"
        "d = pss.extract(v, spacing=(1, 1, 0.5), iso=127.5, backend='cpu', first_slice=4000)\n"
        "o = pss.extract(v, spacing=(1, 1, 0.5), iso=127.5, backend='cpu')\n"
        "dz = d['points'][:, 2].astype(np.float64) - o['points'][:, 2] - 2000.0\n"
        "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0]\n"
        "print(json.dumps({'n': len(d['points']), 'm': len(o['points']),\n"
        "                  'dz': float(np.abs(dz).max()), 'rss_mb': int(hwm.split()[1]) / 1024}))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    import json
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["n"] == got["m"] > 1000, got
    # the same points, up by 4000 slices of 0.5, within float32's rounding
    # there (the kernels compute at z ~4050 voxels: an ulp is 5e-4 voxel)
    assert got["dz"] < 0.01, got
    # the slices below, stored, would take 4000 x 80 x 72 x 4 bytes = 92 MB as
    # float32 NaN, and the weights' sweep of them 12 bytes a voxel more
    assert got["rss_mb"] < 200, got


def test_bad_arguments_are_refused_or_warned():
    z, y, x = np.mgrid[0:32, 0:28, 0:24].astype(np.float32)
    r = np.sqrt((x - 11.7) ** 2 + (y - 13.6) ** 2 + (z - 15.8) ** 2)
    v = ((np.tanh((8 - r) / 2) + 1) * 127.5).astype(np.uint8)
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="first_slice"):
            pss.extract(v, iso=127.5, backend="cpu", first_slice=bad)
    for bad in (0, -3):
        with pytest.raises(ValueError, match="chunks"):
            pdask.extract(v, iso=127.5, backend="cpu", stage="corrector", chunks=bad)
    # an iso-value no slab holds: the whole's error, not an empty result
    with pytest.raises(ValueError, match="not strictly inside the data range"):
        pdask.extract(v, iso=500.0, backend="cpu", stage="corrector", chunks=8)
    with pytest.warns(UserWarning, match="halo"):
        pdask.extract(v, iso=127.5, backend="cpu", stage="corrector", chunks=8, halo=1)
