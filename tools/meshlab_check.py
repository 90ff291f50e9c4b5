"""Loads files in MeshLab (PyPI pymeshlab) and checks what pss wrote survived.

usage: meshlab_check.py SPEC.json
SPEC: [{"file": ..., "vertices": N, "faces": F, "normals": bool, "radius": R or null,
        "colors": [[r, g, b], ...] (0..255, one per vertex) or absent}]
Prints one line per file and exits 1 on the first mismatch.
"""
import json
import os
import sys
import tempfile

import numpy as np
import pymeshlab


def main():
    spec = json.load(open(sys.argv[1]))
    tmp = tempfile.mkdtemp()
    for s in spec:
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(s["file"])
        m = ms.current_mesh()
        got = {"vertices": m.vertex_number(), "faces": m.face_number()}
        n = m.vertex_normal_matrix()
        lengths = np.linalg.norm(n, axis=1)
        got["normals"] = bool(np.all(np.abs(lengths - 1.0) < 1e-3))
        if s.get("radius") is not None:
            # MeshLab keeps the per-vertex radius it read; saving it shows it
            out = os.path.join(tmp, "r.ply")
            ms.save_current_mesh(out, save_vertex_radius=True, binary=False, save_vertex_normal=False, save_vertex_color=False, save_vertex_quality=False)
            lines = open(out).read().split("end_header\n", 1)[1].split("\n")
            radii = np.array([float(l.split()[-1]) for l in lines if l.strip()][: m.vertex_number()])
            got["radius"] = float(np.median(radii))
        print(s["file"], got)
        for k in ("vertices", "faces", "normals"):
            if k in s and s[k] != got[k]:
                print(f"{s['file']}: {k} {got[k]} != {s[k]}", file=sys.stderr)
                sys.exit(1)
        if s.get("colors") is not None:
            got_c = np.round(m.vertex_color_matrix()[:, :3] * 255.0).astype(int)
            want_c = np.array(s["colors"], dtype=int)
            if got_c.shape != want_c.shape or np.abs(got_c - want_c).max() > 0:
                print(f"{s['file']}: colours differ from what pss wrote (first {got_c[:2].tolist()}, want {want_c[:2].tolist()})", file=sys.stderr)
                sys.exit(1)
        if s.get("radius") is not None and abs(got["radius"] - s["radius"]) > 1e-6 * max(1.0, abs(s["radius"])):
            print(f"{s['file']}: radius {got['radius']} != {s['radius']}", file=sys.stderr)
            sys.exit(1)


if __name__ == "__main__":
    main()
