"""A numpy prototype of the refinement's fit with more terms (issue 14's
accuracy under noise; docs/ALGORITHM.md section 4b, "Measured next").

usage: refine_prototype.py SHAPE NOISE SPEC...   (run from anywhere; needs
numpy, SimpleITK and plyfile, e.g. target/test-venv/bin/python)

Writes nothing under the repository: it synthesises /tmp/acc/SHAPE_NOISE.nii
(64^3 f32, `pss synth --dtype f32`) beforehand if missing, runs `pss extract`
(the default stage) once, and re-fits 1500 of its points in numpy: two
rounds of a weighted least-squares fit of V - f around the point and a step
to its zero along the gradient, as pss's refine_fit does, with the basis
and widths each SPEC names: HN:HT:TERMS, the Gaussian widths along the
normal and across it (voxels; the ball is their ellipsoid of radius 2),
TERMS '-' the quadric (pss's 10 terms), 'x' with x_n^2 |x_t|^2 (the term
whose leak into the constant pulls the points inwards by about h^3 on
curved surfaces), 'c' the full cubic (20 terms), 'xc' both. Prints the
mean, spread and RMS of the points' signed distance to the exact surface
(voxels). `HN:HT:-` at pss's width reproduces pss (sphere 3%, h 2: 0.0268
against pss's 0.0269).
"""
import sys, os, subprocess, numpy as np
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from all import sdf, read_surfels
import SimpleITK as sitk
PSS = os.environ.get("PSS", os.path.join(HERE, "..", "target", "release", "pss"))

def load(vol):
    a = sitk.GetArrayFromImage(sitk.ReadImage(vol)).astype(np.float64)  # [z,y,x]
    return a

def refine(V, pts, nrm, hn, ht, iso=127.5, rounds=2, extra=False, cubic=False):
    out = pts.copy(); nout = nrm.copy()
    R = int(np.ceil(2 * max(hn, ht)))
    off = np.arange(-R, R + 1)
    Z, Y, X = np.meshgrid(off, off, off, indexing="ij")
    grid = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1).astype(np.float64)
    sh = np.array(V.shape[::-1])
    for i in range(len(pts)):
        r = pts[i].copy(); n = nrm[i] / np.linalg.norm(nrm[i])
        for _ in range(rounds):
            c = np.round(r).astype(int)
            idx = c + grid.astype(int)
            ok = np.all((idx >= 0) & (idx < sh), 1)
            idx = idx[ok]
            x = idx - r
            xn = x @ n
            xt2 = np.sum(x * x, 1) - xn * xn
            w = np.exp(-(xn * xn) / hn**2 - xt2 / ht**2)
            keep = (xn * xn / (2 * hn) ** 2 + xt2 / (2 * ht) ** 2) <= 1.0
            x, w, xn, xt2 = x[keep], w[keep], xn[keep], xt2[keep]
            v = V[idx[keep][:, 2], idx[keep][:, 1], idx[keep][:, 0]] - iso
            s = max(hn, ht)
            u = x / s
            cols = [np.ones(len(u)), u[:, 0], u[:, 1], u[:, 2], u[:, 0]**2, u[:, 1]**2, u[:, 2]**2, u[:, 0]*u[:, 1], u[:, 0]*u[:, 2], u[:, 1]*u[:, 2]]
            if extra:
                cols.append((xn / s) ** 2 * (xt2 / s**2))
            if cubic:
                for a in range(3):
                    for b in range(a, 3):
                        for c_ in range(b, 3):
                            cols.append(u[:, a] * u[:, b] * u[:, c_])
            A = np.stack(cols, 1)
            sw = np.sqrt(w)
            coef, *_ = np.linalg.lstsq(A * sw[:, None], v * sw, rcond=None)
            c0 = coef[0]; g = coef[1:4] / s
            gg = g @ g
            if gg <= 0: break
            r = r - c0 * g / gg
            n = -g / np.sqrt(gg) if True else n
        out[i] = r; nout[i] = n
    return out, nout

shape, noise = sys.argv[1], float(sys.argv[2])
os.makedirs("/tmp/acc", exist_ok=True)
vol = f"/tmp/acc/{shape}_{noise}.nii"
if not os.path.exists(vol):
    subprocess.run([PSS, "synth", shape, "--size", "64", "--noise", str(noise), "--dtype", "f32", "-o", vol, "-q"], check=True)
subprocess.run([PSS, "extract", vol, "--iso", "127.5", "-o", "/tmp/acc/p.ply", "-q"], check=True)
import plyfile
vx = plyfile.PlyData.read("/tmp/acc/p.ply")["vertex"]
P = np.stack([vx["x"], vx["y"], vx["z"]], 1).astype(np.float64)
N = np.stack([vx["nx"], vx["ny"], vx["nz"]], 1).astype(np.float64)
V = load(vol)
d = sdf(shape, 64, P); print(f"pss default: mean {d.mean():+.4f} std {d.std():.4f} rms {np.sqrt((d*d).mean()):.4f}")
sub = np.random.default_rng(0).permutation(len(P))[:1500]
for spec in sys.argv[3:]:
    hn, ht, ex = spec.split(":")
    Q, _ = refine(V, P[sub], N[sub], float(hn), float(ht), extra=("x" in ex), cubic=("c" in ex))
    d = sdf(shape, 64, Q)
    print(f"hn {hn} ht {ht} {ex}: mean {d.mean():+.4f} std {d.std():.4f} rms {np.sqrt((d*d).mean()):.4f}", flush=True)
