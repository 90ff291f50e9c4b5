"""Extraction cost against surface area: whole-process wall seconds of
`pss extract` (each stage, writing a PLY) and of a lean Python + VTK
vtkFlyingEdges3D script on the same file, on volumes of several
smoothnesses; candidates and output points against Flying Edges' vertices.
Medians of 3, in one run, so the ratios compare like with like.

usage: surface_cost.py PSS PYTHON [--large]   (prints a markdown table)
"""
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def wall(cmd, runs=3):
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True)
        times.append(time.perf_counter() - t)
        if r.returncode != 0:
            sys.exit(f"{' '.join(cmd)} failed: {r.stderr.strip()}")
    times.sort()
    return times[len(times) // 2], r


def measure(pss, py, large=False, log=lambda m: None):
    """One row per volume: FE vertices and seconds, pss candidates, points and
    seconds per stage (medians of 3, in one run)."""
    tmp = tempfile.mkdtemp(prefix="pss-cost-")
    mni = os.path.join(HERE, "..", "data", "cache", "mni152_t1_197x233x189_u8.nii.gz")
    cases = [("MNI brain", mni, 90.0), ("MNI brain", mni, 130.0)]
    synth = [
        ("Marschner-Lobb 256^3", ["marschner-lobb", "--size", "256"], 127.5),
        ("torus 192^3, blur 4 (smooth)", ["torus", "--size", "192", "--blur", "4"], 127.5),
        ("torus 192^3, blur 1 (sharp)", ["torus", "--size", "192", "--blur", "1"], 127.5),
    ]
    if large:
        synth.append(("Marschner-Lobb 512^3", ["marschner-lobb", "--size", "512"], 127.5))
    for name, args, iso in synth:
        path = os.path.join(tmp, name.split()[0].lower() + args[2] + args[-1] + ".nii.gz")
        subprocess.run([pss, "synth", args[0], "-o", path] + args[1:], check=True, capture_output=True)
        cases.append((name, path, iso))
    peer = os.path.join(HERE, "peer_surface.py")
    out = os.path.join(tmp, "x.ply")
    stats = os.path.join(tmp, "s.json")
    rows = []
    for name, path, iso in cases:
        log(f"  cost: {name} at {iso:g}")
        fe_s, r = wall([py, peer, "fe", path, str(iso)])
        row = {"volume": name, "iso": iso, "fe_vertices": int(r.stderr.strip().split()[-2]), "fe_seconds": fe_s}
        for stage in ["predictor", "corrector", "refine"]:
            s, _ = wall([pss, "extract", path, "--iso", str(iso), "--stage", stage, "-o", out, "--stats", stats])
            st = json.load(open(stats))
            row[stage] = s
            row["candidates"] = st["candidates"]
            row["points"] = st["output_points"]
        rows.append(row)
    return rows


def table(rows):
    md = ["| volume | iso | FE vertices | candidates | points | VTK FE s | predictor s | corrector s | refine s | predictor / FE | corrector / FE | refine / FE |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        fe = r["fe_seconds"]
        md.append(
            f"| {r['volume']} | {r['iso']:g} | {r['fe_vertices']} | {r['candidates']} | {r['points']} | {fe:.2f} | {r['predictor']:.2f} | "
            f"{r['corrector']:.2f} | {r['refine']:.2f} | {r['predictor'] / fe:.2f}x | {r['corrector'] / fe:.2f}x | {r['refine'] / fe:.2f}x |"
        )
    return md


def main():
    pss, py = sys.argv[1], sys.argv[2]
    print("\n".join(table(measure(pss, py, "--large" in sys.argv))))


if __name__ == "__main__":
    main()
