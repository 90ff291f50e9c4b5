"""pss.write's compress=True (the command line's glTF --compress) and its
format="cloudcompare" (the CloudCompare PLY layout)."""

import json
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

import pss
from conftest import ROOT, read_ply

REQUIRED = {"EXT_meshopt_compression", "KHR_mesh_quantization"}


def glb_json(path):
    """The JSON chunk of a .glb."""
    b = Path(path).read_bytes()
    assert b[:4] == b"glTF", path
    n, kind = struct.unpack_from("<II", b, 12)
    assert kind == 0x4E4F534A, "the first chunk is JSON"
    return json.loads(b[20:20 + n])


def cube(n_side=24):
    """Points on the faces of a cube of side 2, with their exact unit
    normals (which the PLY reader keeps bit for bit), radii and colours."""
    t = (np.arange(n_side, dtype=np.float32) + 0.5) / n_side * 2 - 1
    u, v = [a.ravel() for a in np.meshgrid(t, t)]
    pts, nrm = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            p = np.zeros((u.size, 3), np.float32)
            p[:, axis] = sign
            p[:, (axis + 1) % 3] = u
            p[:, (axis + 2) % 3] = v
            m = np.zeros_like(p)
            m[:, axis] = sign
            pts.append(p)
            nrm.append(m)
    p, m = np.concatenate(pts), np.concatenate(nrm)
    rng = np.random.default_rng(3)
    r = rng.uniform(0.02, 0.05, len(p)).astype(np.float32)
    q = rng.uniform(0, 0.1, len(p)).astype(np.float32)
    c = rng.integers(0, 256, (len(p), 3), dtype=np.uint8)
    return p, m, r, q, c


def test_write_compress_is_the_command_lines(tmp_path, cli):
    p, n, r, q, c = cube()
    plain, packed = tmp_path / "p.glb", tmp_path / "c.glb"
    pss.write(plain, p, n, r, quality=q, colors=c)
    pss.write(packed, p, n, r, quality=q, colors=c, compress=True)
    j = glb_json(packed)
    assert REQUIRED <= set(j.get("extensionsRequired", [])), j.get("extensionsRequired")
    assert not REQUIRED & set(glb_json(plain).get("extensionsRequired", []))
    assert packed.stat().st_size < 0.6 * plain.stat().st_size, (packed.stat().st_size, plain.stat().st_size)
    # byte for byte what `pss convert --compress` writes from the same points
    # (discs too, through the same sinks; convert's points carry no quality)
    ply = tmp_path / "in.ply"
    pss.write(ply, p, n, r, quality=q, colors=c)
    for splats in ("points", "discs"):
        ours = tmp_path / f"py_{splats}.glb"
        theirs = tmp_path / f"cli_{splats}.glb"
        pss.write(ours, p, n, r, colors=c, splats=splats, compress=True)
        subprocess.run([str(cli), "-q", "convert", str(ply), "-o", str(theirs),
                        "--splats", splats, "--compress"], check=True)
        assert ours.read_bytes() == theirs.read_bytes(), splats
    # three.js's GLTFLoader with its MeshoptDecoder decodes it: every point,
    # within the 16-bit quantization of the box's side 2 (Y-up: z up, -y out)
    tools = ROOT / "tools" / "gltf-validator"
    assert shutil.which("node") and (tools / "node_modules" / "three").is_dir(), \
        "node and three.js are needed (scripts/ensure-deps installs them)"
    picks = [0, 1, 777, len(p) - 1]
    out = subprocess.run(["node", str(tools / "three_load.mjs"), str(packed), *map(str, picks)],
                         check=True, capture_output=True, text=True).stdout
    objs = json.loads(out)["objects"]
    assert len(objs) == 1 and objs[0]["type"] == "Points", objs
    assert objs[0]["vertices"] == len(p)
    for i, x, y, z in objs[0]["at"]:
        i = int(i)
        want = (p[i, 0], p[i, 2], -p[i, 1])
        assert np.max(np.abs(np.array((x, y, z)) - want)) <= 2 / 65535 + 1e-6, (i, (x, y, z), want)


def test_write_compress_refuses_outputs_that_are_not_gltf(tmp_path):
    p, n, r, _, _ = cube(4)
    for name in ("x.ply", "x.xyz"):
        with pytest.raises(ValueError, match=r"compress=True compresses glTF"):
            pss.write(tmp_path / name, p, n, r, compress=True)
    assert list(tmp_path.iterdir()) == []


def test_write_cloudcompare_layout(tmp_path):
    p, n, r, q, c = cube(8)
    for ascii_ in (False, True):
        f = tmp_path / f"cc{int(ascii_)}.ply"
        pss.write(f, p, n, r, quality=q, colors=c, format="cloudcompare", ascii=ascii_)
        v = read_ply(f)
        assert v.dtype.names == ("x", "y", "z", "nx", "ny", "nz", "red", "green", "blue",
                                 "scalar_radius", "scalar_quality")
        np.testing.assert_array_equal(v["scalar_radius"], r)
        np.testing.assert_array_equal(v["scalar_quality"], q)
        np.testing.assert_array_equal(np.stack([v["red"], v["green"], v["blue"]], 1), c)
