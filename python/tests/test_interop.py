"""pss's outputs in the tools its users load them in: the reference 3D
Gaussian Splatting loader (its `load_ply`, with plyfile, as the
graphdeco-inria code reads a scene) at every SH degree, and Open3D's point
cloud and mesh readers, which also judge the meshes watertight."""

import subprocess

import numpy as np
import pytest

import pss
from conftest import ROOT
from test_write_formats import cube

C0 = 0.28209479177387814


def reference_load_ply(path, max_sh_degree):
    """`GaussianModel.load_ply` of the reference implementation
    (gaussian-splatting, scene/gaussian_model.py), line for line but for
    the torch tensors: positions, opacity, DC and rest features, scales
    and rotations, with its assertion on the rest coefficients' count."""
    from plyfile import PlyData

    plydata = PlyData.read(path)
    xyz = np.stack((np.asarray(plydata.elements[0]["x"]),
                    np.asarray(plydata.elements[0]["y"]),
                    np.asarray(plydata.elements[0]["z"])), axis=1)
    opacities = np.asarray(plydata.elements[0]["opacity"])[..., np.newaxis]

    features_dc = np.zeros((xyz.shape[0], 3, 1))
    features_dc[:, 0, 0] = np.asarray(plydata.elements[0]["f_dc_0"])
    features_dc[:, 1, 0] = np.asarray(plydata.elements[0]["f_dc_1"])
    features_dc[:, 2, 0] = np.asarray(plydata.elements[0]["f_dc_2"])

    extra_f_names = [p.name for p in plydata.elements[0].properties if p.name.startswith("f_rest_")]
    extra_f_names = sorted(extra_f_names, key=lambda x: int(x.split('_')[-1]))
    assert len(extra_f_names) == 3 * (max_sh_degree + 1) ** 2 - 3
    features_extra = np.zeros((xyz.shape[0], len(extra_f_names)))
    for idx, attr_name in enumerate(extra_f_names):
        features_extra[:, idx] = np.asarray(plydata.elements[0][attr_name])
    features_extra = features_extra.reshape((features_extra.shape[0], 3, (max_sh_degree + 1) ** 2 - 1))

    scale_names = [p.name for p in plydata.elements[0].properties if p.name.startswith("scale_")]
    scale_names = sorted(scale_names, key=lambda x: int(x.split('_')[-1]))
    scales = np.zeros((xyz.shape[0], len(scale_names)))
    for idx, attr_name in enumerate(scale_names):
        scales[:, idx] = np.asarray(plydata.elements[0][attr_name])

    rot_names = [p.name for p in plydata.elements[0].properties if p.name.startswith("rot")]
    rot_names = sorted(rot_names, key=lambda x: int(x.split('_')[-1]))
    rots = np.zeros((xyz.shape[0], len(rot_names)))
    for idx, attr_name in enumerate(rot_names):
        rots[:, idx] = np.asarray(plydata.elements[0][attr_name])
    return xyz, features_dc, features_extra, opacities, scales, rots


def build_rotation(r):
    """The reference's `build_rotation`: normalised quaternions (w, x, y, z)
    to rotation matrices."""
    q = r / np.linalg.norm(r, axis=1, keepdims=True)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], 1)


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
def test_the_reference_3dgs_loader_reads_every_sh_degree(tmp_path, degree):
    p, n, r, q, c = cube()
    path = tmp_path / f"g{degree}.ply"
    pss.write(path, p, n, r, quality=q, colors=c, format="3dgs", sh_degree=degree)
    xyz, dc, rest, opacity, scales, rots = reference_load_ply(path, degree)
    assert xyz.shape == p.shape and np.array_equal(xyz.astype(np.float32), p)
    assert rest.shape == (len(p), 3, (degree + 1) ** 2 - 1) and not rest.any()
    # the activations the renderer applies
    alpha = 1 / (1 + np.exp(-opacity[:, 0]))
    assert np.allclose(alpha, 0.99, atol=1e-5)
    s = np.exp(scales)
    rgb = dc[:, :, 0] * C0 + 0.5
    assert np.abs(rgb - c / 255.0).max() < 1e-5
    # a disc of the point's radius facing its normal: two scales the
    # radius, the third (flat) along the normal
    flat = np.argmin(s, axis=1)
    assert np.allclose(np.sort(s, axis=1)[:, 1:], r[:, None], rtol=1e-5)
    assert np.all(s[np.arange(len(s)), flat] <= 0.05 * r)
    R = build_rotation(rots)
    axis = R[np.arange(len(R)), :, flat]
    assert np.abs(np.abs((axis * n).sum(1)) - 1).max() < 1e-5


def run(cli, *args):
    subprocess.run([str(cli), "-q", *map(str, args)], check=True)


def test_open3d_reads_points_and_judges_meshes_watertight(tmp_path, cli):
    import open3d as o3d

    horse = ROOT / "data" / "cache" / "horse_48485v.ply"
    assert horse.exists(), "run data/fetch.sh"
    # points: a surfel PLY (positions, normals, colours) and .xyzn
    ply, xyzn = tmp_path / "h.ply", tmp_path / "h.xyzn"
    run(cli, "project", horse, "-o", ply, "-o", xyzn)
    read_count = theirs = None
    for path in (ply, xyzn):
        pc = o3d.io.read_point_cloud(str(path))
        pts = np.asarray(pc.points)
        assert len(pts) > 48000, (path, len(pts))
        assert pc.has_normals(), path
        nrm = np.asarray(pc.normals)
        assert np.abs(np.linalg.norm(nrm, axis=1) - 1).max() < 1e-4, path
        if read_count is None:
            read_count, theirs = len(pts), pts
            assert pc.has_colors()
        else:
            assert len(pts) == read_count
            assert np.abs(pts - theirs).max() < 1e-5
    # meshes: a cloud's (the kitten scan) and a volume's (an analytic
    # torus), as PLY, OBJ and glTF; watertight by Open3D's test, which also
    # asks that no faces cross (its self-intersection test takes a minute
    # on the horse's 158,274 faces: `tests/meshing.rs` asks the horse's
    # mesh for none with pss's own test)
    kitten = ROOT / "data" / "cache" / "kitten_5210p_normals.xyz"
    vol = tmp_path / "torus.nrrd"
    run(cli, "synth", "torus", "--size", "48", "-o", vol)
    for name, args in (("kitten", [kitten]), ("torus", [vol, "--iso", "127.5"])):
        outs = [tmp_path / f"{name}.{e}" for e in ("ply", "obj", "glb")]
        run(cli, "mesh", *args, *sum((["-o", o] for o in outs), []))
        counts = None
        for o in outs:
            m = o3d.io.read_triangle_mesh(str(o))
            got = (len(m.vertices), len(m.triangles))
            assert got[1] > 1000, (o, got)
            counts = counts or got
            assert got == counts, (o, got, counts)
            at = f"{o}: {got}"
            assert m.is_edge_manifold(allow_boundary_edges=False), at
            assert m.is_vertex_manifold(), at
            assert m.is_orientable(), at
            assert m.is_watertight(), at
            assert m.euler_poincare_characteristic() == 0, at
