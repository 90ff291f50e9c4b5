"""`pss project` side by side with the peers a user would pick instead, on the
same clouds and machine: Open3D's PointCloud.smooth_mls (tangent-plane MLS)
and CGAL's jet_smooth_point_set (degree-2 jet fitting). Prints points per
second and, on noisy analytic clouds, the RMS distance to the true surface.

usage: project_vs_peers.py PSS_BINARY [REAL_CLOUD ...]
Each peer runs with a small parameter sweep and its most accurate setting is
reported (with the setting), so the comparison does not hinge on one guess.
"""
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

PSS = sys.argv[1]
REAL = sys.argv[2:]
TMP = tempfile.mkdtemp()
# pss's surfel PLY record: x y z nx ny nz radius (float), rgb (uchar), quality
SURFEL = np.dtype([("p", "<f4", 7), ("c", "u1", 3), ("q", "<f4")])


def sphere(n, noise, seed=1):
    rng = np.random.default_rng(seed)
    i = np.arange(n) + 0.5
    y = 1 - 2 * i / n
    r = np.sqrt(1 - y * y)
    t = math.pi * (3 - math.sqrt(5)) * np.arange(n)
    p = np.stack([r * np.cos(t), y, r * np.sin(t)], 1)
    spacing = math.sqrt(4 * math.pi / n)
    return p + rng.normal(0, noise * spacing, p.shape), lambda q: np.linalg.norm(q, axis=1) - 1.0, spacing


def torus(n, noise, seed=2):
    rng = np.random.default_rng(seed)
    big, small = 1.0, 0.4
    pts = []
    while len(pts) < n:
        u, v, keep = rng.random(3)
        u, v = 2 * math.pi * u, 2 * math.pi * v
        if keep > (big + small * math.cos(v)) / (big + small):
            continue
        pts.append([(big + small * math.cos(v)) * math.cos(u), (big + small * math.cos(v)) * math.sin(u), small * math.sin(v)])
    p = np.array(pts)
    spacing = math.sqrt(4 * math.pi**2 * big * small / n)

    def sdf(q):
        a = np.sqrt(q[:, 0] ** 2 + q[:, 1] ** 2) - big
        return np.sqrt(a * a + q[:, 2] ** 2) - small

    return p + rng.normal(0, noise * spacing, p.shape), sdf, spacing


def rms(sdf, q):
    return float(np.sqrt(np.mean(sdf(q) ** 2)))


def run_pss(points, h=None):
    src = os.path.join(TMP, "in.xyz")
    np.savetxt(src, points, fmt="%.7f")
    out, stats = os.path.join(TMP, "out.ply"), os.path.join(TMP, "st.json")
    t = time.perf_counter()
    extra = ["--h", str(h)] if h else []
    subprocess.run([PSS, "project", src, "-o", out, "--stats", stats] + extra, check=True, capture_output=True)
    wall = time.perf_counter() - t
    st = json.load(open(stats))
    data = open(out, "rb").read()
    head = data.index(b"end_header\n") + 11
    q = np.frombuffer(data[head:], dtype=SURFEL)["p"][:, :3].astype(np.float64)
    compute = st["seconds"]["grid"] + st["seconds"]["project"]
    return q, compute, wall, f"h={st['h']:.4g} ({st['device'].split('/')[-1].strip()})"


def run_open3d(points, spacing):
    try:
        import open3d as o3d
    except Exception as e:  # reported, not dropped
        return None, f"missing ({e.__class__.__name__})"
    best = None
    for k in (1.5, 2.5, 4.0):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        param = o3d.geometry.KDTreeSearchParamHybrid(radius=k * spacing, max_nn=100)
        t = time.perf_counter()
        out = pc.smooth_mls(param)
        dt = time.perf_counter() - t
        best_key = yield_result(best, np.asarray(out.points), dt, f"radius={k}x spacing")
        best = best_key
    return best, None


def run_cgal(points, spacing):
    try:
        from CGAL.CGAL_Kernel import Point_3
        from CGAL.CGAL_Point_set_3 import Point_set_3
        from CGAL import CGAL_Point_set_processing_3 as psp
    except Exception as e:
        return None, f"missing ({e.__class__.__name__})"
    best = None
    for k in (12, 24, 48):
        ps = Point_set_3()
        for p in points:
            ps.insert(Point_3(float(p[0]), float(p[1]), float(p[2])))
        t = time.perf_counter()
        psp.jet_smooth_point_set(ps, k)
        dt = time.perf_counter() - t
        pts = ps.points()
        q = np.array([[p.x(), p.y(), p.z()] for p in pts])
        best = yield_result(best, q, dt, f"k={k}")
    return best, None


CURRENT_SDF = None

MESHLAB = """
import sys, time, numpy as np, pymeshlab
pts = np.load(sys.argv[1])
ms = pymeshlab.MeshSet()
ms.add_mesh(pymeshlab.Mesh(vertex_matrix=pts))
ms.compute_normal_for_point_clouds()
t = time.perf_counter()
getattr(ms, sys.argv[2])()
dt = time.perf_counter() - t
np.save(sys.argv[3], ms.current_mesh().vertex_matrix())
print(dt)
"""


def run_meshlab(points, filt):
    """MeshLab's MLS projections, in a child process: they have crashed."""
    try:
        import pymeshlab
    except Exception as e:
        return None, f"missing ({e.__class__.__name__})"
    src, dst = os.path.join(TMP, "ml_in.npy"), os.path.join(TMP, "ml_out.npy")
    np.save(src, points)
    r = subprocess.run([sys.executable, "-c", MESHLAB, src, filt, dst], capture_output=True, text=True)
    if r.returncode != 0:
        sig = -r.returncode if r.returncode < 0 else r.returncode
        from importlib.metadata import version

        return None, f"crashed (exit {r.returncode}{', SIGSEGV' if sig in (11, 139) else ''}) in pymeshlab {version('pymeshlab')}"
    q = np.load(dst)
    dt = float(r.stdout.strip().splitlines()[-1])
    return yield_result(None, q, dt, "default parameters"), None


def yield_result(best, q, dt, setting):
    err = rms(CURRENT_SDF, q) if CURRENT_SDF else float("nan")
    cand = (err, dt, setting, q)
    if best is None or (CURRENT_SDF and err < best[0]) or (not CURRENT_SDF and dt < best[1]):
        return cand
    return best


def main():
    global CURRENT_SDF
    cpu = subprocess.run(["sh", "-c", "grep -m1 'model name' /proc/cpuinfo | cut -d: -f2"], capture_output=True, text=True).stdout.strip()
    print(f"machine: {os.cpu_count()} cores, {cpu}")
    print("| cloud | points | noise (spacings) | tool | setting | RMS before | RMS after | RMS ratio | points/s | pss default points/s over this |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    cases = [("sphere", *sphere(100_000, 0.4)), ("torus", *torus(100_000, 0.4))]
    for name, pts, sdf, spacing in cases:
        CURRENT_SDF = sdf
        before = rms(sdf, pts)
        q, compute, wall, setting = run_pss(pts)
        pss_rate = len(pts) / compute
        print(f"| {name} | {len(pts)} | 0.4 | pss project (default) | {setting} | {before:.3e} | {rms(sdf, q):.3e} | {before / rms(sdf, q):.2f}x | {pss_rate:.0f} (whole command: {len(pts) / wall:.0f}) | 1.00 |")
        # the same sweep the peers get: h in mean spacings
        best = None
        for k in (2.5, 4.0, 6.0):
            q2, c2, _, s2 = run_pss(pts, k * spacing)
            e2 = rms(sdf, q2)
            if best is None or e2 < best[0]:
                best = (e2, c2, s2, k)
        e2, c2, s2, k = best
        print(f"| {name} | {len(pts)} | 0.4 | pss project (best of h = 2.5, 4, 6 spacings) | h={k}x spacing | {before:.3e} | {e2:.3e} | {before / e2:.2f}x | {len(pts) / c2:.0f} | {pss_rate / (len(pts) / c2):.2f} |")
        for filt in ("compute_mls_projection_apss", "compute_mls_projection_rimls"):
            best, missing = run_meshlab(pts, filt)
            tool = f"MeshLab {filt}"
            if missing:
                print(f"| {name} | {len(pts)} | 0.4 | {tool} | {missing} | | | | | |")
            else:
                err, dt, st, _ = best
                print(f"| {name} | {len(pts)} | 0.4 | {tool} | {st} | {before:.3e} | {err:.3e} | {before / err:.2f}x | {len(pts) / dt:.0f} | {pss_rate / (len(pts) / dt):.2f} |")
        for tool, fn in (("Open3D smooth_mls", run_open3d), ("CGAL jet_smooth_point_set", run_cgal)):
            best, missing = fn(pts, spacing)
            if missing:
                print(f"| {name} | {len(pts)} | 0.4 | {tool} | {missing} | | | | | |")
                continue
            err, dt, st, _ = best
            print(f"| {name} | {len(pts)} | 0.4 | {tool} | {st} | {before:.3e} | {err:.3e} | {before / err:.2f}x | {len(pts) / dt:.0f} | {pss_rate / (len(pts) / dt):.2f} |")
    CURRENT_SDF = None
    for path in REAL:
        from pathlib import Path

        st_path = os.path.join(TMP, "real.json")
        t = time.perf_counter()
        subprocess.run([PSS, "project", path, "-o", os.path.join(TMP, "real.ply"), "--stats", st_path], check=True, capture_output=True)
        st = json.load(open(st_path))
        n = st["input_points"]
        rate = n / (st["seconds"]["grid"] + st["seconds"]["project"])
        print(f"| {Path(path).name} | {n} | real | pss project | h={st['h']:.4g} | | | | {rate:.0f} | 1.00 |")
        # peers need the points: read them back from pss's own output order-free
        data = open(os.path.join(TMP, "real.ply"), "rb").read()
        head = data.index(b"end_header\n") + 11
        pts = np.frombuffer(data[head:], dtype=SURFEL)["p"][:, :3].astype(np.float64)
        spacing = st["mean_spacing"]
        for tool, fn in (("Open3D smooth_mls", run_open3d), ("CGAL jet_smooth_point_set", run_cgal)):
            best, missing = fn(pts, spacing)
            if missing:
                print(f"| {Path(path).name} | {n} | real | {tool} | {missing} | | | | | |")
                continue
            _, dt, stg, _ = best
            print(f"| {Path(path).name} | {n} | real | {tool} | {stg} | | | | {n / dt:.0f} | {rate / (n / dt):.2f} |")


if __name__ == "__main__":
    main()
