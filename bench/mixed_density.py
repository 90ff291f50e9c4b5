#!/usr/bin/env python3
"""Issue 15: the implicit mesher on clouds whose density varies between
objects or regions. Builds the clouds from data/cache (horse vertices, kitten
scan), runs `pss mesh --stats`, and reports per object: components, closed
ones, boundary / non-manifold edges, Euler characteristic of each component,
bubbles (components beyond the largest one of an object).

usage: bench/mixed_density.py [--pss target/release/pss] [--case NAME ...] [-- extra pss flags]
"""
import argparse, json, os, struct, subprocess, sys, time
import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
CACHE = os.path.join(ROOT, "data/cache")


def read_ply_vertices(path):
    with open(path, "rb") as f:
        head = b""
        while not head.endswith(b"end_header\n"):
            head += f.readline()
        lines = head.decode().splitlines()
        fmt = [l for l in lines if l.startswith("format")][0].split()[1]
        props, n, in_vertex = [], 0, False
        for l in lines:
            w = l.split()
            if w[0] == "element":
                in_vertex = w[1] == "vertex"
                if in_vertex:
                    n = int(w[2])
            elif w[0] == "property" and in_vertex:
                props.append((w[-1], w[1]))
        code = {"float": "f4", "float32": "f4", "double": "f8", "uchar": "u1", "uint8": "u1",
                "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4", "short": "i2", "ushort": "u2"}
        end = ">" if fmt == "binary_big_endian" else "<"
        dt = np.dtype([(p, end + code[t]) for p, t in props])
        if fmt == "ascii":
            raise SystemExit("ascii ply not handled")
        v = np.frombuffer(f.read(n * dt.itemsize), dtype=dt, count=n)
        return np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)


def read_mesh(path):
    """pss's PLY mesh: vertices (x y z nx ny nz float) and faces."""
    with open(path, "rb") as f:
        head = b""
        while not head.endswith(b"end_header\n"):
            head += f.readline()
        lines = head.decode().splitlines()
        fmt = [l for l in lines if l.startswith("format")][0].split()[1]
        elems, cur = [], None
        for l in lines:
            w = l.split()
            if w[0] == "element":
                cur = [w[1], int(w[2]), []]
                elems.append(cur)
            elif w[0] == "property":
                cur[2].append(w[1:])
        end = ">" if fmt == "binary_big_endian" else "<"
        code = {"float": "f4", "float32": "f4", "double": "f8", "uchar": "u1", "uint8": "u1",
                "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4"}
        data = f.read()
    assert fmt != "ascii"
    off = 0
    (vname, nv, vprops), (fname, nf, fprops) = elems[0], elems[1]
    dt = np.dtype([(p[-1], end + code[p[0]]) for p in vprops])
    v = np.frombuffer(data, dtype=dt, count=nv, offset=off)
    off += nv * dt.itemsize
    pos = np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)
    lp = fprops[0]
    cnt_t, idx_t = end + code[lp[1]], end + code[lp[2]]
    fdt = np.dtype([("n", cnt_t), ("v", idx_t, (3,))])
    fa = np.frombuffer(data, dtype=fdt, count=nf, offset=off)
    assert (fa["n"] == 3).all()
    return pos, fa["v"].astype(np.int64)


def spacing(p, k=8, m=2000, seed=1):
    """The clouds' unit as pss measures it: median 8th-neighbour distance x sqrt(pi/8)."""
    rng = np.random.default_rng(seed)
    q = p[rng.choice(len(p), min(m, len(p)), replace=False)]
    d = []
    for c in np.array_split(q, max(1, len(q) // 200)):
        dd = ((c[:, None, :] - p[None, :, :]) ** 2).sum(-1)
        dd.sort(1)
        d.append(np.sqrt(dd[:, k]))
    return float(np.median(np.concatenate(d)) * np.sqrt(np.pi / k))


def components(tri, nv):
    parent = np.arange(nv)

    def find(x):
        r = x
        while parent[r] != r:
            r = parent[r]
        while parent[x] != r:
            parent[x], x = r, parent[x]
        return r

    for a, b in np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]]]):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    return np.array([find(i) for i in range(nv)])


def analyse(pos, tri, objects):
    """Per object (a function of the centroid -> name): its components."""
    e = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), 1)
    keys, counts = np.unique(e[:, 0] * len(pos) + e[:, 1], return_counts=True)
    boundary = keys[counts == 1]
    nonman = keys[counts > 2]
    root = components(tri, len(pos))
    froot = root[tri[:, 0]]
    out = {"boundary_edges": int(len(boundary)), "non_manifold_edges": int(len(nonman)),
           "components": 0, "objects": {}}
    bad_v = np.zeros(len(pos), bool)
    for k in (boundary, nonman):
        bad_v[k // len(pos)] = True
        bad_v[k % len(pos)] = True
    for r in np.unique(froot):
        f = tri[froot == r]
        vs = np.unique(f)
        ek = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), 1) @ np.array([len(pos), 1]))
        euler = len(vs) - len(ek) + len(f)
        c = pos[vs].mean(0)
        name = objects(c)
        o = out["objects"].setdefault(name, {"components": []})
        o["components"].append({"faces": int(len(f)), "euler": int(euler),
                                "open": bool(bad_v[vs].any())})
        out["components"] += 1
    for name, o in out["objects"].items():
        cs = sorted(o["components"], key=lambda c: -c["faces"])
        o["components"] = cs
        o["n"] = len(cs)
        o["main_euler"] = cs[0]["euler"]
        o["main_faces"] = cs[0]["faces"]
        o["bubbles"] = sum(1 for c in cs[1:] if not c["open"])
        o["open_pieces"] = sum(1 for c in cs if c["open"])
        o["euler_of_others"] = sorted({c["euler"] for c in cs[1:]})
        del o["components"]
    return out


def write_ply(path, p):
    with open(path, "wb") as f:
        f.write(b"ply\nformat binary_little_endian 1.0\nelement vertex %d\n" % len(p))
        f.write(b"property float x\nproperty float y\nproperty float z\nend_header\n")
        f.write(p.astype("<f4").tobytes())


def cases():
    horse = read_ply_vertices(os.path.join(CACHE, "horse_48485v.ply"))
    kitten = np.loadtxt(os.path.join(CACHE, "kitten_5210p_normals.xyz"))[:, :3]
    sh, sk = spacing(horse), spacing(kitten)
    out = {}
    out["horse"] = (horse, lambda c: "horse")
    out["kitten"] = (kitten, lambda c: "kitten")

    def side_by_side(k_scale):
        k = (kitten - kitten.mean(0)) * k_scale
        h = horse - horse.mean(0)
        gap = 0.25 * max(np.ptp(h[:, 0]), np.ptp(k[:, 0]))
        k[:, 0] += h[:, 0].max() - k[:, 0].min() + gap
        split = 0.5 * (h[:, 0].max() + k[:, 0].min())
        return np.concatenate([h, k]), (lambda c, s=split: "horse" if c[0] < s else "kitten")

    # the kitten sampled 10x more sparsely than the horse (scaled up), and 10x more densely
    out["kitten_sparse"] = side_by_side(10 * sh / sk)
    out["kitten_dense"] = side_by_side(0.1 * sh / sk)
    # milder steps: the kitten 2x and 3x more sparsely sampled than the horse
    out["kitten_sparse2"] = side_by_side(2 * sh / sk)
    out["kitten_sparse3"] = side_by_side(3 * sh / sk)
    # the horse's vertices, one in 10 above the median height (pss::truth::thin_half)
    z = horse[:, 2]
    med = np.sort(z)[len(z) // 2]
    i = np.arange(len(horse), dtype=np.uint64)
    hsh = (i * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(32)
    keep = (z < med) | (hsh % np.uint64(10) == 0)
    out["horse_thin_half"] = (horse[keep], lambda c: "horse")
    return out, {"horse_spacing": sh, "kitten_spacing": sk}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pss", default=os.path.join(ROOT, "target/release/pss"))
    ap.add_argument("--case", action="append")
    ap.add_argument("--out", default="/tmp/pss-mixed")
    ap.add_argument("--json")
    ap.add_argument("extra", nargs="*")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    cs, sp = cases()
    print(json.dumps(sp))
    rows = []
    for name in a.case or list(cs):
        p, objects = cs[name]
        cloud = os.path.join(a.out, name + ".ply")
        write_ply(cloud, p)
        mesh = os.path.join(a.out, name + "_mesh.ply")
        st = os.path.join(a.out, name + "_stats.json")
        t = time.time()
        r = subprocess.run([a.pss, "mesh", cloud, "-o", mesh, "--stats", st] + a.extra,
                           capture_output=True, text=True)
        wall = time.time() - t
        if r.returncode != 0:
            print(name, "failed", r.stderr)
            continue
        s = json.load(open(st))
        pos, tri = read_mesh(mesh)
        an = analyse(pos, tri, objects)
        row = {"case": name, "points": len(p), "wall_s": round(wall, 2),
               "vertices": s["vertices"], "components": s["components"],
               "boundary": s["boundary_edges"], "non_manifold": s["non_manifold_edges"],
               "flipped": s["flipped_edges"], "euler": s["euler_characteristic"],
               "objects": an["objects"],
               "implicit": {k: s["implicit"].get(k) for k in
                            ("cell_spacings", "evaluated", "holes", "specks", "pieces", "unprojected",
                             "scales", "scale_spacings", "extra_components", "density_spread")},
               "warnings": [l for l in r.stderr.splitlines() if l.startswith("pss:") or "warning" in l]}
        rows.append(row)
        print(json.dumps(row))
    if a.json:
        json.dump(rows, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    main()
