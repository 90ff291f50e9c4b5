"""Every comparison of the benchmark report in one run (run by bench/all.sh,
which installs the peers): extraction against VTK Flying Edges and
scikit-image marching cubes, accuracy against noise, projection against
Open3D / CGAL / MeshLab, ray tracing against the paper and against cloud
size, and the kernels against the device's FMA peak. Writes the tables into
BENCHMARKS.md between the `bench/all.sh` markers, the numbers into
bench/report/report.json and the plots into bench/plots/ (drawn by
`pss bench plot`). Every time is the median of REPEAT runs; every figure is
a ratio against a baseline measured in this run.

usage: all.py PSS_BINARY [--large]
"""
import datetime
import json
import math
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

PSS = os.path.abspath(sys.argv[1])
LARGE = "--large" in sys.argv[2:]
PY = sys.executable
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TMP = tempfile.mkdtemp(prefix="pss-bench-")
PLOTS = os.path.join(ROOT, "bench", "plots")
REPORT = os.path.join(ROOT, "bench", "report")
REPEAT = 3
MNI = os.path.join(ROOT, "data/cache/mni152_t1_197x233x189_u8.nii.gz")
HORSE = os.path.join(ROOT, "data/cache/horse_48485v.ply")
DRAGON = os.path.join(ROOT, "data/cache/dragon_vrip_res2_100250v.ply.gz")
# the paper's GeForce 6800 GT at 512x512 (docs/ALGORITHM.md section 8): fps at 2 / 3 iterations
PAPER = {"horse": (48485, 5.40, 4.00), "hand (dragon res2 here)": (109108, 2.38, 1.17)}
SURFEL = np.dtype([("p", "<f4", 7), ("c", "u1", 3), ("q", "<f4")])

results = {}
sections = []
started = time.time()


def log(msg):
    print(f"[{time.time() - started:6.0f} s] {msg}", file=sys.stderr, flush=True)


def run(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)


def timed(cmd, repeat=REPEAT, inner=None):
    """Median wall seconds of a whole command over `repeat` runs, and the median
    of `inner(result)` (the command's own seconds for its work) when given."""
    times, own = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        r = run(cmd)
        times.append(time.perf_counter() - t)
        if inner:
            own.append(inner(r))
    return statistics.median(times), (statistics.median(own) if own else None)


def peer_seconds(r):
    return float(re.search(r"seconds: ([0-9.]+)", r.stderr).group(1))


def pss_seconds(path):
    def get(_):
        s = json.load(open(path))["seconds"]
        return s["read"] + s["weights"] + s["predictor"] + s.get("corrector", 0.0)
    return get


def plot(name, chart):
    os.makedirs(PLOTS, exist_ok=True)
    spec = os.path.join(TMP, name + ".json")
    json.dump(chart, open(spec, "w"))
    run([PSS, "bench", "plot", spec, "-o", os.path.join(PLOTS, name + ".png")])
    return f"![{chart['title']}](bench/plots/{name}.png)"


def has(module):
    return subprocess.run([PY, "-c", f"import {module}"], capture_output=True).returncode == 0


def read_surfels(path):
    data = open(path, "rb").read()
    head = data.index(b"end_header\n") + 11
    return np.frombuffer(data[head:], dtype=SURFEL)["p"][:, :3].astype(np.float64)


def machine():
    cpu = "unknown CPU"
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    dev = run([PSS, "devices"]).stdout.strip().splitlines()
    mem = ""
    for line in open("/proc/meminfo"):
        if line.startswith("MemTotal"):
            mem = f", {int(line.split()[1]) / 2**20:.0f} GiB"
    commit = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory": mem,
        "opencl": dev[0] if dev else "none",
        "date": datetime.date.today().isoformat(),
        "commit": commit,
        "os": platform.platform(),
    }


# 1. extraction -----------------------------------------------------------------


def extraction():
    log("extraction")
    vols = []
    if os.path.exists(MNI):
        vols.append(("MNI brain 197x233x189", MNI, 90.0, 197 * 233 * 189))
    for n in (128, 256) + ((384,) if LARGE else ()):
        path = os.path.join(TMP, f"torus{n}.nii")
        run([PSS, "synth", "torus", "--size", str(n), "-o", path])
        vols.append((f"synthetic torus {n}^3", path, 127.5, n**3))
    peer = os.path.join(ROOT, "bench/peer_surface.py")
    tools = [
        ("VTK Flying Edges (python + vtkFlyingEdges3D)", lambda v, iso: [PY, peer, "fe", v, str(iso)], "vtkmodules", peer_seconds),
        ("scikit-image marching cubes", lambda v, iso: [PY, peer, "mc", v, str(iso)], "skimage", peer_seconds),
    ]
    out, st = os.path.join(TMP, "x.ply"), os.path.join(TMP, "x.json")
    for stage in ("predictor", "corrector"):
        label = "predictor" if stage == "predictor" else "predictor + corrector"
        for be in ("opencl", "cpu"):
            tools.append((f"pss extract, {label} ({'OpenCL' if be == 'opencl' else 'CPU reference'})",
                          lambda v, iso, s=stage, b=be: [PSS, "extract", v, "--iso", str(iso), "--stage", s, "--backend", b, "-o", out, "--stats", st],
                          None, pss_seconds(st)))
    rows, series = [], {}
    for name, path, iso, voxels in vols:
        base = None
        for tool, cmd, module, inner in tools:
            if module and not has(module):
                rows.append((name, tool, "missing (not installed)", None, None, None))
                continue
            run(cmd(path, iso))  # warm the file cache and PoCL's kernel cache
            s, own = timed(cmd(path, iso), inner=inner)
            if base is None:
                base = (s, own)
            rows.append((name, tool, s, s / base[0], own, own / base[1]))
            series.setdefault(tool, []).append([voxels, own])
    results["extraction"] = rows
    md = ["### 1. Volume extraction", "",
          "Whole commands (start-up, read, extract, write) and each tool's own seconds for reading and extracting "
          "(after its imports; for pss the read, weights and kernel stages of `--stats`), median of 3 runs; ratios to "
          "VTK Flying Edges on the same volume. Python's start-up and VTK's imports weigh on small volumes: the second "
          "ratio compares the work alone.", "",
          "| volume | tool | wall s | wall over VTK | read + extract s | read + extract over VTK |", "|---|---|---|---|---|---|"]
    for name, tool, s, r, own, ro in rows:
        md.append(f"| {name} | {tool} | {s} | | | |" if r is None else f"| {name} | {tool} | {s:.3f} | {r:.2f} | {own:.3f} | {ro:.2f} |")
    md += ["", plot("extraction", {"title": "Extraction: read + extract time", "x_label": "voxels", "y_label": "seconds", "log_x": True, "log_y": True,
                                    "series": [{"name": k, "points": v} for k, v in series.items()]}), ""]
    sections.append("\n".join(md))


# 2. accuracy against noise -----------------------------------------------------


def sdf(shape, n, p):
    """pss_core::synth::Spec::signed_distance for a cube of n voxels, spacing 1."""
    s = n - 1.0
    d = p - s / 2.0
    if shape == "sphere":
        return np.linalg.norm(d, axis=1) - 0.3 * s
    if shape == "gyroid":
        # F / |grad F|, as the Rust Spec (period 0.2 s, phase 0.037 s)
        k = 2 * np.pi / (0.2 * s)
        x, y, z = (k * (d[:, a] + 0.037 * s) for a in range(3))
        f = np.sin(x) * np.cos(y) + np.sin(y) * np.cos(z) + np.sin(z) * np.cos(x)
        g = np.stack([k * (np.cos(x) * np.cos(y) - np.sin(z) * np.sin(x)),
                      k * (-np.sin(x) * np.sin(y) + np.cos(y) * np.cos(z)),
                      k * (-np.sin(y) * np.sin(z) + np.cos(z) * np.cos(x))], 1)
        return f / np.linalg.norm(g, axis=1)
    q = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2) - 0.28 * s
    return np.sqrt(q * q + d[:, 2] ** 2) - 0.12 * s


def accuracy():
    log("accuracy against noise")
    n = 64
    noises = (0.0, 0.03, 0.06, 0.09, 0.12, 0.15)
    # the default k is 15% of the signal range estimated from the smoothed volume; the last PSS
    # rows set k to 15% of the exact noise-free range (255), to show what that estimate costs
    clean_k = str(0.15 * 255)
    methods = [("PSS predictor", "predictor"), ("PSS corrector", "corrector"), ("PSS refinement (the default stage)", "refine"),
               ("marching cubes (scikit-image)", "mc"),
               ("Flying Edges (VTK)", "fe"), ("PSS predictor, k = 15% of 255", "predictor-k"), ("PSS corrector, k = 15% of 255", "corrector-k")]
    rows, charts = [], []
    # the gyroid's folds (radii of curvature ~2.5 voxels) are where the fits' windows hurt
    for shape in ("sphere", "torus", "gyroid"):
        series = {m: [] for m, _ in methods}
        for noise in noises:
            vol = os.path.join(TMP, f"{shape}_{noise}.nii")
            run([PSS, "synth", shape, "--size", str(n), "--noise", str(noise), "--dtype", "f32", "-o", vol])
            for label, how in methods:
                if how.startswith(("predictor", "corrector", "refine")):
                    out = os.path.join(TMP, "a.ply")
                    k = ["--k", clean_k] if how.endswith("-k") else []
                    run([PSS, "extract", vol, "--iso", "127.5", "--stage", how.split("-")[0], "-o", out] + k)
                    pts = read_surfels(out)
                else:
                    if not has("vtk" if how == "fe" else "skimage"):
                        rows.append((shape, noise, label, None, None, 0, None))
                        continue
                    out = os.path.join(TMP, "a.npy")
                    run([PY, os.path.join(ROOT, "bench/peer_surface.py"), how, vol, "127.5", out])
                    pts = np.load(out)
                d = np.abs(sdf(shape, n, pts))
                r, p99 = float(np.sqrt(np.mean(d * d))), float(np.percentile(d, 99))
                rows.append((shape, noise, label, r, p99, len(pts), float(np.mean(d > 1.0))))
                series[label].append([100 * noise, r])
        charts.append(plot(f"accuracy_{shape}", {"title": f"Distance to the true {shape} against noise ({n}^3)", "x_label": "noise, % of the value range",
                                                 "y_label": "RMS distance, voxels", "log_y": True,
                                                 "series": [{"name": k, "points": v} for k, v in series.items() if v]}))
    results["accuracy"] = rows
    md = ["### 2. Accuracy against noise", "",
          f"Analytic {n}^3 volumes (`pss synth`, float32, Gaussian noise as a fraction of the value range), iso-value 127.5; "
          "distance of every output point (or mesh vertex) to the exact surface, in voxels. pss runs with its defaults "
          "(k, the iso weight width and candidate band, at 15% of the signal range that `Volume::signal_range` estimates "
          "from the smoothed volume) and again with k at 15% of the exact noise-free range 255.", "",
          "| shape | noise | method | points | RMS | p99 | beyond 1 voxel | RMS over marching cubes |", "|---|---|---|---|---|---|---|---|"]
    mc = {(s, z): r for s, z, lab, r, *_ in rows if lab.startswith("marching")}
    for shape, noise, label, r, p99, count, far in rows:
        if r is None:
            md.append(f"| {shape} | {noise:.2f} | {label} | missing | | | | |")
            continue
        ratio = r / mc[(shape, noise)] if mc.get((shape, noise)) else float("nan")
        md.append(f"| {shape} | {noise:.2f} | {label} | {count} | {r:.4f} | {p99:.4f} | {100 * far:.1f}% | {ratio:.2f} |")
    md += [""] + charts + [""]
    sections.append("\n".join(md))


# 3. projection ----------------------------------------------------------------


def projection():
    log("projection against the peers")
    js = os.path.join(TMP, "project.json")
    env = dict(os.environ, PSS_BENCH_JSON=js)
    reals = [p for p in (HORSE, DRAGON) if os.path.exists(p)]
    out = run([PY, os.path.join(ROOT, "bench/project_vs_peers.py"), PSS] + reals, env=env).stdout
    data = json.load(open(js))
    results["projection"] = data
    charts = []
    for cloud, pts in data["sweeps"].items():
        series = {}
        for tool, setting, err, rate in pts:
            series.setdefault(tool, []).append([rate, err])
        charts.append(plot(f"projection_{cloud}", {"title": f"Projection of a noisy {cloud}: accuracy against speed", "x_label": "points per second",
                                                   "y_label": "RMS distance to the true surface", "log_x": True, "log_y": True,
                                                   "series": [{"name": k, "points": sorted(v), "line": False} for k, v in series.items()]}))
    body = out[out.index("| cloud"):].strip()
    md = ["### 3. Projection", "",
          "`bench/project_vs_peers.py` (PoCL for pss; each tool's parameter sweep; medians of 3): see the projection section above for the method.", "",
          body, ""] + charts + [""]
    sections.append("\n".join(md))


# 4. ray tracing ---------------------------------------------------------------


def cloud_ply(n, path):
    """n points of a torus (big radius 1, small 0.4), as a binary PLY."""
    rng = np.random.default_rng(7)
    u, v = rng.random(2 * n) * 2 * math.pi, rng.random(2 * n) * 2 * math.pi
    keep = rng.random(2 * n) < (1 + 0.4 * np.cos(v)) / 1.4
    u, v = u[keep][:n], v[keep][:n]
    p = np.stack([(1 + 0.4 * np.cos(v)) * np.cos(u), (1 + 0.4 * np.cos(v)) * np.sin(u), 0.4 * np.sin(v)], 1).astype("<f4")
    with open(path, "wb") as f:
        f.write(f"ply\nformat binary_little_endian 1.0\nelement vertex {len(p)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n".encode())
        f.write(p.tobytes())


def ray_tracing():
    log("ray tracing")
    reals = [p for p in (HORSE, DRAGON) if os.path.exists(p)]
    js = os.path.join(TMP, "render.json")
    out = run([PSS, "bench", "render"] + reals + ["--json", js]).stdout
    rows = json.load(open(js))
    md = ["### 4. Ray tracing", "", "`pss bench render`, 512x512, median of 3 frames after a warm-up frame:", "", out.strip(), "",
          "Against the paper's GeForce 6800 GT (same size, docs/ALGORITHM.md section 8), primary rays only:", "",
          "| cloud | points | iterations | paper fps | pss PoCL fps | ratio |", "|---|---|---|---|---|---|"]
    for r in rows:
        if r["secondary"] or "CPU" in r["backend"]:
            continue
        key = "horse" if "horse" in r["cloud"] else "hand (dragon res2 here)"
        n, f2, f3 = PAPER[key]
        paper = f2 if r["iterations"] == 2 else f3
        md.append(f"| {r['cloud']} vs the paper's {key.split(' ')[0]} ({n}) | {r['points']} | {r['iterations']} | {paper:.2f} | {r['fps']:.2f} | {r['fps'] / paper:.2f} |")
    sizes = [10_000, 30_000, 100_000, 300_000, 1_000_000, 3_000_000, 10_000_000]
    scaling = []
    for n in sizes:
        path = os.path.join(TMP, f"torus_{n}.ply")
        cloud_ply(n, path)
        js = os.path.join(TMP, "r.json")
        log(f"  frame time at {n} points")
        run([PSS, "bench", "render", path, "--iterations", "2", "--primary-only", "--json", js, "--repeat", str(REPEAT)])
        for r in json.load(open(js)):
            scaling.append((n, r["backend"], r["prepare_seconds"], r["frame_seconds"]))
        os.remove(path)
    results["render"] = {"rows": rows, "scaling": scaling}
    md += ["", "Frame time against cloud size (a torus, 512x512, 2 iterations, primary rays, default camera; median of 3 frames), "
           "with the one-time preparation (grids and per-sample frames):", "",
           "| points | backend | prepare s | frame s | frame time over 10^4 points |", "|---|---|---|---|---|"]
    first = {}
    series = {}
    for n, be, prep, frame in scaling:
        label = "PoCL" if "Portable" in be or "OpenCL" in be or "/" in be else be
        first.setdefault(be, frame)
        md.append(f"| {n} | {be} | {prep:.2f} | {frame:.3f} | {frame / first[be]:.2f} |")
        series.setdefault(f"frame, {label}", []).append([n, frame])
        series.setdefault(f"prepare, {label}", []).append([n, prep])
    md += ["", plot("render_scaling", {"title": "Ray tracing cost against cloud size (512x512, 2 iterations)", "x_label": "points", "y_label": "seconds",
                                        "log_x": True, "log_y": True, "series": [{"name": k, "points": v} for k, v in series.items()]}), ""]
    sections.append("\n".join(md))


# 4b. extraction cost against surface area (issue 14) ---------------------------


def surface_cost():
    log("extraction cost against surface area")
    if not has("vtk"):
        sections.append("### 1b. Extraction cost against surface area\n\nVTK missing: not measured.\n")
        return
    sys.path.insert(0, os.path.join(ROOT, "bench"))
    import surface_cost as sc
    rows = sc.measure(PSS, PY, LARGE, log)
    results["surface_cost"] = rows
    pts = {k: [] for k in ("VTK Flying Edges", "pss predictor", "pss corrector", "pss refine")}
    cands = []
    for r in sorted(rows, key=lambda r: r["fe_vertices"]):
        n = r["fe_vertices"]
        pts["VTK Flying Edges"].append([n, r["fe_seconds"]])
        for st in ("predictor", "corrector", "refine"):
            pts[f"pss {st}"].append([n, r[st]])
        cands.append([n, r["candidates"]])
    md = ["### 1b. Extraction cost against surface area", "",
          "Whole processes reading the same file and writing a PLY (`bench/surface_cost.py`; VTK is the lean "
          "`vtkmodules` script of `bench/peer_surface.py`), on volumes of several smoothnesses; medians of 3 in one run.", ""]
    md += sc.table(rows)
    md += ["", plot("surface_cost_seconds", {"title": "Extraction seconds against the surface's size", "x_label": "Flying Edges vertices",
                                             "y_label": "seconds (whole process)", "log_x": True, "log_y": True,
                                             "series": [{"name": k, "points": v} for k, v in pts.items()]}),
           plot("surface_cost_candidates", {"title": "Candidates against the surface's size", "x_label": "Flying Edges vertices",
                                            "y_label": "pss candidates", "log_x": True, "log_y": True,
                                            "series": [{"name": "candidates", "points": cands},
                                                       {"name": "= Flying Edges vertices", "points": [[c[0], c[0]] for c in cands], "line": True}]}), ""]
    sections.append("\n".join(md))


# 4c. ray tracing against the truth (issue 15) ----------------------------------


def truth():
    log("ray tracing against ray casts of the meshes")
    reals = [p for p in (HORSE, DRAGON) if os.path.exists(p)]
    js = os.path.join(TMP, "truth.json")
    os.makedirs(PLOTS, exist_ok=True)
    out = run([PSS, "bench", "truth"] + reals + ["--size", "256", "--shadows", "--images", PLOTS, "--json", js]).stdout
    results["truth"] = json.load(open(js))
    md = ["### 4b. Ray tracing against the truth", "",
          "`pss bench truth`: the PSS of each scan's vertices (no normals given) against a ray cast of the scan's own "
          "triangle mesh (BVH), 256x256, six cameras; fractions of the interior pixels (2 px in from the silhouette, "
          "leaving out triangles with an edge over 4 spacings: no vertex inside them), depth errors in mean spacings "
          "along the ray, near-black pixels (luminance < 0.2) for the PSS and for the mesh shaded alike "
          "(`crates/pss/src/truth.rs` defines each column).", "", out.strip(), "",
          "Each image: the mesh | the PSS | the errors (red: missed, blue: behind, magenta: off the surface, "
          "yellow: outside the silhouette, light grey: ahead on a grazing ridge).", ""]
    for p in reals:
        stem = os.path.basename(p).split(".")[0]
        for k in (0, 2, 4):
            md.append(f"![{stem} view {k}](bench/plots/truth_{stem}_{k}.png)")
    md.append("")
    if os.path.exists(HORSE):
        # a density that varies 10x: the horse thinned above its median height
        md += ["The horse's vertices thinned 10x above their median height (`--thin-half 10`: body, neck and head "
               "sparse, legs dense), with one h (`--fixed-h`) and with the default adaptive h:", ""]
        for flag in (["--fixed-h"], []):
            js = os.path.join(TMP, "truth_thin.json")
            out = run([PSS, "bench", "truth", HORSE, "--thin-half", "10", "--size", "256",
                       "--images", PLOTS, "--json", js] + flag).stdout
            results["truth_thin10" + ("_fixed" if flag else "")] = json.load(open(js))
            md += [out.strip(), ""]
        for k in (1, 2):
            for tag in ("_thin10_fixed", "_thin10"):
                md.append(f"![horse{tag} view {k}](bench/plots/truth_horse_48485v{tag}_{k}.png)")
        md.append("")
    if os.path.exists(MNI):
        # the volume ray caster against the marching-cubes mesh of the same iso-value
        js = os.path.join(TMP, "truth_volume.json")
        out = run([PSS, "bench", "truth", "--volume", MNI, "--iso", "90", "--size", "256",
                   "--images", PLOTS, "--json", js]).stdout
        results["truth_volume"] = json.load(open(js))
        md += ["The volume ray caster (`pss render VOLUME --iso`) on the MNI brain at iso 90 against the "
               "marching-cubes mesh of the same iso-value (`pss bench truth --volume`; errors in voxels):", "",
               out.strip(), ""]
        for k in (1, 4):
            md.append(f"![MNI iso 90 view {k}](bench/plots/truth_mni152_t1_197x233x189_u8_{k}.png)")
        md.append("")
    sections.append("\n".join(md))


# 5. against the machine's limit -----------------------------------------------


def limits():
    log("FLOPs against the peak")
    js = os.path.join(TMP, "flops.json")
    out = run([PSS, "bench", "flops", "--json", js], cwd=ROOT).stdout
    results["flops"] = json.load(open(js))
    md = ["### 5. Against the machine's limit", "",
          "`pss bench flops`: FLOPs per item counted from the kernels (through their bit-identical CPU twins, on every 16th "
          "candidate and on the same camera at 128x128; each add, multiply, divide, min/max, sqrt and library exp counts one), "
          "the kernels' median time, and the device's float4 FMA peak measured by the `fma_peak` micro-kernel in the same run. "
          "The kernels walk rows of voxels and of cloud points 8 at a time: \"all lanes\" counts every lane the device runs "
          "(the fraction of peak uses it), \"on neighbours\" only the lanes that hold a neighbour (useful GFLOP/s).", "",
          out.strip(), ""]
    sections.append("\n".join(md))


def write_benchmarks(m):
    head = [f"## `bench/all.sh` report (generated {m['date']}, commit {m['commit']})", "",
            f"Machine: {m['cpu']}, {m['cores']} cores{m['memory']}; OpenCL: {m['opencl']}; {m['os']}.",
            f"Regenerate with `bench/all.sh` (about {int((time.time() - started) / 60) + 1} minutes here); "
            "every time is a median of 3 runs and every figure a ratio against a baseline measured in the same run.", ""]
    text = "\n".join(head + sections)
    path = os.path.join(ROOT, "BENCHMARKS.md")
    old = open(path).read()
    begin, end = "<!-- bench/all.sh: begin -->", "<!-- bench/all.sh: end -->"
    block = f"{begin}\n{text}\n{end}"
    if begin in old and end in old:
        new = old[: old.index(begin)] + block + old[old.index(end) + len(end):]
    else:
        new = old.rstrip() + "\n\n" + block + "\n"
    tmp = path + ".tmp"
    open(tmp, "w").write(new)
    os.replace(tmp, path)


def main():
    m = machine()
    results["machine"] = m
    log(f"machine: {m}")
    for step in (extraction, surface_cost, accuracy, projection, ray_tracing, truth, limits):
        step()
    results["seconds"] = time.time() - started
    os.makedirs(REPORT, exist_ok=True)
    json.dump(results, open(os.path.join(REPORT, "report.json"), "w"), indent=1)
    write_benchmarks(m)
    shutil.rmtree(TMP, ignore_errors=True)
    log(f"done: BENCHMARKS.md, bench/plots/, bench/report/report.json ({time.time() - started:.0f} s)")


if __name__ == "__main__":
    main()
