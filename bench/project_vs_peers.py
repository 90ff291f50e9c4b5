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


def write_xyz(points):
    src = os.path.join(TMP, "in.xyz")
    np.savetxt(src, points, fmt="%.7f")
    return src


def run_pss(src, h=None, iterations=None, repeat=1):
    """pss project on src: (points, median compute seconds, median wall seconds, setting)."""
    out, stats = os.path.join(TMP, "out.ply"), os.path.join(TMP, "st.json")
    extra = (["--h", str(h)] if h else []) + (["--iterations", str(iterations)] if iterations else [])
    computes, walls = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run([PSS, "project", src, "-o", out, "--stats", stats] + extra, check=True, capture_output=True)
        walls.append(time.perf_counter() - t)
        st = json.load(open(stats))
        computes.append(st["seconds"]["grid"] + st["seconds"]["project"])
    data = open(out, "rb").read()
    head = data.index(b"end_header\n") + 11
    q = np.frombuffer(data[head:], dtype=SURFEL)["p"][:, :3].astype(np.float64)
    its = st["iterations"]
    return q, float(np.median(computes)), float(np.median(walls)), f"h={st['h']:.4g}, {its} iteration{'s' if its > 1 else ''}"


def run_open3d(points, spacing):
    try:
        import open3d as o3d
    except Exception as e:  # reported, not dropped
        return None, f"missing ({e.__class__.__name__})"
    def once(k):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        # max_nn 1.5x the ~pi k^2 points in the radius: the radius decides, and
        # the search does not pay for a needlessly long neighbour list (max_nn =
        # 400 made it 6x slower at radius 4)
        max_nn = int(1.5 * math.pi * k * k) + 10
        param = o3d.geometry.KDTreeSearchParamHybrid(radius=k * spacing, max_nn=max_nn)
        t = time.perf_counter()
        out = pc.smooth_mls(param)
        return np.asarray(out.points), time.perf_counter() - t

    best = None
    for k in O3D_RADII if CURRENT_SDF else (2.5,):
        q, dt = once(k)
        best = yield_result(best, q, dt, f"radius={k}x spacing", k, "Open3D smooth_mls")
    k = best[4]
    times = [best[1]] + [once(k)[1] for _ in range(REPEAT - 1)]
    return (best[0], float(np.median(times)), best[2], best[3]), None


def run_cgal(points, spacing):
    try:
        from CGAL.CGAL_Kernel import Point_3
        from CGAL.CGAL_Point_set_3 import Point_set_3
        from CGAL import CGAL_Point_set_processing_3 as psp
    except Exception as e:
        return None, f"missing ({e.__class__.__name__})"
    def once(k):
        ps = Point_set_3()
        for p in points:
            ps.insert(Point_3(float(p[0]), float(p[1]), float(p[2])))
        t = time.perf_counter()
        psp.jet_smooth_point_set(ps, k)
        dt = time.perf_counter() - t
        return np.array([[p.x(), p.y(), p.z()] for p in ps.points()]), dt

    best = None
    for k in CGAL_K if CURRENT_SDF else (12,):
        q, dt = once(k)
        best = yield_result(best, q, dt, f"k={k}", k, "CGAL jet_smooth_point_set")
    k = best[4]
    times = [best[1]] + [once(k)[1] for _ in range(REPEAT - 1)]
    return (best[0], float(np.median(times)), best[2], best[3]), None


CURRENT_SDF = None
CURRENT_CLOUD = None
SWEEPS = {}  # cloud -> [(tool, setting, RMS, points/s)], written to $PSS_BENCH_JSON
SUMMARY = {}
REPEAT = 3  # timings are medians of this many runs
O3D_RADII = (1.5, 2.5, 4.0, 5.0, 6.0)  # in mean spacings
CGAL_K = (12, 24, 48, 96)
PSS_H = (2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0)  # in mean spacings
PSS_ITERATIONS = (1, 2)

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


def record(tool, setting, err, rate):
    if CURRENT_SDF:
        SWEEPS.setdefault(CURRENT_CLOUD, []).append((tool, setting, err, rate))


def yield_result(best, q, dt, setting, key=None, tool=None):
    """The better of best and this run: the more accurate one on analytic clouds, else the faster."""
    err = rms(CURRENT_SDF, q) if CURRENT_SDF else float("nan")
    if tool:
        record(tool, setting, err, len(q) / dt)
    cand = (err, dt, setting, q, key)
    if best is None or (CURRENT_SDF and err < best[0]) or (not CURRENT_SDF and dt < best[1]):
        return cand
    return best


def main():
    global CURRENT_SDF
    cpu = subprocess.run(["sh", "-c", "grep -m1 'model name' /proc/cpuinfo | cut -d: -f2"], capture_output=True, text=True).stdout.strip()
    print(f"machine: {os.cpu_count()} cores, {cpu}")
    print("| cloud | points | noise (spacings) | tool | setting | RMS before | RMS after | RMS ratio | points/s | points/s over Open3D's best |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    cases = [("sphere", *sphere(100_000, 0.4)), ("torus", *torus(100_000, 0.4))]
    summary = []
    global CURRENT_CLOUD
    for name, pts, sdf, spacing in cases:
        CURRENT_SDF = sdf
        CURRENT_CLOUD = name
        before = rms(sdf, pts)
        n = len(pts)
        rows = []

        def row(tool, setting, err=None, dt=None, extra=""):
            rows.append((tool, setting, err, dt, extra))

        peers = {}
        for filt in ("compute_mls_projection_apss", "compute_mls_projection_rimls"):
            best, missing = run_meshlab(pts, filt)
            if missing:
                row(f"MeshLab {filt}", missing)
            else:
                peers[f"MeshLab {filt}"] = best
                row(f"MeshLab {filt}", best[2], best[0], best[1])
        for tool, fn, sweep in (("Open3D smooth_mls", run_open3d, f"best of radius {', '.join(map(str, O3D_RADII))} spacings"),
                                ("CGAL jet_smooth_point_set", run_cgal, f"best of k = {', '.join(map(str, CGAL_K))}")):
            best, missing = fn(pts, spacing)
            if missing:
                row(tool, missing)
                continue
            peers[tool] = best
            row(f"{tool} ({sweep})", best[2], best[0], best[1])
        src = write_xyz(pts)
        q, compute, wall, setting = run_pss(src, repeat=REPEAT)
        row("pss project (default)", setting, rms(sdf, q), compute, f" (whole command: {n / wall:.0f})")
        # the sweep: every h (mean spacings) with 1 and 2 iterations
        sweep = []
        for k in PSS_H:
            for it in PSS_ITERATIONS:
                q2, c2, _, s2 = run_pss(src, k * spacing, it)
                sweep.append((rms(sdf, q2), c2, f"h={k}x spacing, {it} iteration{'s' if it > 1 else ''}", k, it))
                record(f"pss project, {it} iteration{'s' if it > 1 else ''}", sweep[-1][2], sweep[-1][0], n / c2)
        e, c, st, k, it = min(sweep)
        _, c, _, _ = run_pss(src, k * spacing, it, repeat=REPEAT)
        row(f"pss project (most accurate of h = {', '.join(map(str, PSS_H))} spacings x 1, 2 iterations)", st, e, c)
        bar = min((p[0] for p in peers.values()), default=float("inf"))
        # every qualifying setting timed again (median of REPEAT): one run is too noisy to pick by
        better = [(e, run_pss(src, k * spacing, it, repeat=REPEAT)[1], st, k, it) for e, _, st, k, it in sweep if e < bar]
        if better:
            e, c, st, k, it = min(better, key=lambda x: x[1])
            row("pss project (fastest setting more accurate than every peer)", st, e, c)
            o3d = peers.get("Open3D smooth_mls")
            summary.append((name, st, e, bar, (n / c) / (n / o3d[1]) if o3d else float("nan")))
        else:
            row("pss project (fastest setting more accurate than every peer)", "none in the sweep")
            summary.append((name, "none", float("nan"), bar, float("nan")))
        o3d_rate = n / peers["Open3D smooth_mls"][1] if "Open3D smooth_mls" in peers else None
        for tool, setting, err, dt, extra in rows:
            if err is None:
                print(f"| {name} | {n} | 0.4 | {tool} | {setting} | | | | | |")
                continue
            rate = n / dt
            ratio = f"{rate / o3d_rate:.2f}" if o3d_rate else ""
            print(f"| {name} | {n} | 0.4 | {tool} | {setting} | {before:.3e} | {err:.3e} | {before / err:.2f}x | {rate:.0f}{extra} | {ratio} |")
    print()
    for name, st, e, bar, ratio in summary:
        print(f"{name}: fastest pss setting more accurate than every peer: {st} (RMS {e:.3e} < {bar:.3e}), {ratio:.2f}x Open3D's points/s at its most accurate setting")
        SUMMARY[name] = {"setting": st, "rms": e, "best_peer_rms": bar, "speed_over_open3d": ratio}
    print()
    print("| cloud | points | noise | tool | setting | | | | points/s | pss points/s over this |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    CURRENT_SDF = None
    for path in REAL:
        from pathlib import Path

        st_path = os.path.join(TMP, "real.json")
        rates = []
        for _ in range(REPEAT):
            subprocess.run([PSS, "project", path, "-o", os.path.join(TMP, "real.ply"), "--stats", st_path], check=True, capture_output=True)
            st = json.load(open(st_path))
            n = st["input_points"]
            rates.append(n / (st["seconds"]["grid"] + st["seconds"]["project"]))
        rate = float(np.median(rates))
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
    if os.environ.get("PSS_BENCH_JSON"):
        with open(os.environ["PSS_BENCH_JSON"], "w") as f:
            json.dump({"sweeps": SWEEPS, "summary": SUMMARY}, f, indent=1)
