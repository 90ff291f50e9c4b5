"""Distributed extraction on Dask: :func:`pss.extract` mapped over z slabs.

``pss.dask.extract(array_or_zarr, iso=..., spacing=, origin=, chunks=, **params)``
splits the volume into z slabs (the array's z chunks, or ``chunks`` slices
each), extracts every slab in its own Dask task (``dask.delayed``, on
whatever scheduler is active: threads, or a ``dask.distributed`` client on
a ``LocalCluster`` or a real cluster) and joins the slabs' points. The
result is the points of one :func:`pss.extract` of the whole volume, bit for
bit and in the same order, on the same backend and device.

How a slab gives exactly the whole's points
-------------------------------------------
The kernels compute in voxel coordinates relative to the volume's slice 0,
so a slab extracted with its own origin gives points a few ulps off. A task
therefore hands pss its slab at its place in the whole volume
(``pss.extract(..., first_slice=lo)``, ``pss_core::Placed``): the slices below
the slab are absent (missing: no candidates, nothing read or stored), the
slices above the slab's top are left out. Around its core ``[z0, z1)`` a slab holds
a halo of ``2 R`` slices each side, ``R`` the weights' halo plus the
kernels' reach plus the farthest a point moves from its candidate
(ARCHITECTURE.md: ``2 rho + b``, the refinement's ``rho + b + 2 h_r``), so
its candidates within ``R`` of the core read what the whole volume's read.

pss emits points in candidate (voxel) order. The whole's points are split at
``i(c)``, the first point whose z is at least slice ``c``; a slab keeps its
points from ``i(z0)`` to ``i(z1)``. Points before ``i(c)`` lie below ``c``,
so they come from candidates less than ``R`` above it, which the slabs on
both sides of ``c`` compute as the whole does, and the slabs' spurious
points (from candidates near their NaN or cut edges) lie more than ``R``
from the core: both slabs find the same ``i(c)``, and the kept runs tile
the whole's points.

Globals: the refinement's widths (``refine_h``, and ``edge_h`` of its step
fit) are estimated from the noise at all of the whole's candidates (a
median): without them, a first pass of tasks gives each slab core's noise
samples (the weights only, no kernels) and their median is the whole's
(``pss._pss.noise_samples``, ``refine_widths``). ``band="value"`` needs
``k`` (its default is 15% of the whole's signal range). ``gradient=True``
normalises by the whole's largest ``|grad f|``: a first pass of tasks gives
each slab core's (``pss._pss.gradient_max``), and every slab weighs by the
largest (``pss.extract(..., gradient_max=)``).

Memory: a task holds its slab (with its halo) as the array's type, and pss
its float32 copy and the slab's candidates: no task holds the whole.
"""

import math
import operator as _operator

import numpy as _np

import pss as _pss

__all__ = ["extract", "open_volume", "halo_slices"]

_KEYS = ("points", "normals", "radius", "quality")


def open_volume(src, spacing=None, origin=None):
    """A dask array ``[z, y, x]`` and its ``(spacing, origin)`` (``(x, y, z)``).

    ``src``: a dask or numpy array, a zarr array, or a path / store that
    ``zarr.open`` opens: an array, or an OME-Zarr image group (its scale 0,
    with its ``coordinateTransformations`` scale and translation as spacing
    and origin; the last three axes taken as z, y, x). ``spacing`` and
    ``origin``, when given, replace any file's geometry.
    """
    import dask.array as da

    sp, org = None, None
    if isinstance(src, da.Array):
        arr = src
    elif isinstance(src, _np.ndarray):
        arr = da.from_array(src, chunks=src.shape)
    else:
        import zarr

        z = zarr.open(src, mode="r") if not hasattr(src, "shape") else src
        if not hasattr(z, "shape"):  # a group: OME-Zarr multiscales
            attrs = dict(z.attrs)
            ms = attrs.get("multiscales") or attrs.get("ome", {}).get("multiscales")
            if not ms:
                raise ValueError(f"{src!r}: a zarr group without OME-Zarr multiscales")
            ds = ms[0]["datasets"][0]
            sp, org = _ome_geometry(ms[0].get("coordinateTransformations", []),
                                    ds.get("coordinateTransformations", []))
            z = z[ds["path"]]
        arr = da.from_zarr(z)
    while arr.ndim > 3:
        if arr.shape[0] != 1:
            raise ValueError(f"a volume has 3 axes (z, y, x); got shape {arr.shape}")
        arr = arr[0]
    if arr.ndim != 3:
        raise ValueError(f"a volume has 3 axes (z, y, x); got shape {arr.shape}")
    sp = tuple(spacing) if spacing is not None else (sp or (1.0, 1.0, 1.0))
    org = tuple(origin) if origin is not None else (org or (0.0, 0.0, 0.0))
    return arr, tuple(float(s) for s in sp), tuple(float(o) for o in org)


def _ome_geometry(outer, inner):
    """OME-Zarr's dataset transforms then the multiscale's: (spacing, origin), x y z."""
    scale, trans = [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]
    for t in list(inner) + list(outer):
        if t.get("type") == "scale":
            s = [float(v) for v in t["scale"][-3:]][::-1]
            scale = [a * b for a, b in zip(scale, s)]
            trans = [a * b for a, b in zip(trans, s)]
        elif t.get("type") == "translation":
            trans = [a + float(b) for a, b in zip(trans, t["translation"][-3:][::-1])]
    return tuple(scale), tuple(trans)


def halo_slices(spacing, h=None, radius=None, refine_h=None, world=False, refine=True,
                edge_h=None):
    """``R`` (slices): weights' halo + the kernels' reach + a point's travel.

    Generous bounds on the library's (``pss_core::weights::slab_halo``,
    ``stage_reach``, the refinement's reach): lengths in voxels (the
    geometric mean of the spacing) unless ``world``.
    """
    unit = math.prod(spacing) ** (1.0 / 3.0)
    to_vox = (lambda v: v / unit) if world else (lambda v: v)
    hv = to_vox(h) if h is not None else 2.0
    rho = to_vox(radius) if radius is not None else 2.0 * hv
    smax = max(spacing) / unit
    b = max(1.25, smax, 0.75 * hv)
    hr = to_vox(refine_h) if refine_h is not None else 2.0 * max(hv, smax)
    # the step fit's window (its tangential width at most 3.5 voxels)
    eh = to_vox(edge_h) if edge_h is not None else 3.5
    er = max(3.0, 2.0 * eh)
    reach = 2.0 * rho + b
    travel = rho + b
    if refine:
        reach = max(reach, rho + b + 4.0 * hr, rho + b + 2.0 * hr + er)
        travel = rho + b + max(4.0 * hr, 2.0 * hr + 1.0)
    sz = spacing[2] / unit
    wh = math.ceil(1.0 / sz) + 2
    return wh + math.ceil(reach / sz) + math.ceil(travel / sz) + 2


def _gradient_max(arr, lo, z0, z1, spacing, origin):
    """One task of the gradient modes' first pass: the core's largest |grad f|."""
    data = _np.ascontiguousarray(_np.asarray(arr))
    return _pss._pss.gradient_max(data, tuple(spacing), tuple(origin), lo, z0, z1)


def _samples(arr, lo, z0, z1, spacing, origin, params):
    """One task of the first pass: the noise samples at the slab core's candidates."""
    data = _np.ascontiguousarray(_np.asarray(arr))
    keep = ("h", "radius", "band", "k", "tau", "world")
    kw = {k: params[k] for k in keep if k in params and params[k] is not None}
    try:
        return _pss._pss.noise_samples(data, tuple(spacing), tuple(origin), float(params["iso"]),
                                       lo, z0, z1, **kw)
    except ValueError as e:
        m = str(e)
        if "no candidate" in m or "not strictly inside the data range" in m or "no finite" in m:
            return _np.zeros((0, 2), _np.float32)
        raise


def _block(arr, lo, hi, z0, z1, spacing, origin, params):
    """One task: the points of the slab's core run, as float32 arrays."""
    # the slab alone, placed at slice lo of the whole (first_slice): the
    # slices below are absent, not stored
    import warnings

    data = _np.ascontiguousarray(_np.asarray(arr))
    try:
        # the slab's own warnings (counts over its halo too) are gathered and
        # said once for the whole (_join)
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always")
            r = _pss.extract(data, spacing=spacing, origin=origin, first_slice=lo, **params)
    except ValueError as e:
        m = str(e)
        if "no candidate" in m or "not strictly inside the data range" in m or "no finite" in m \
                or "candidates were dropped" in m:
            return {k: _np.zeros((0, 3) if k in ("points", "normals") else (0,), _np.float32)
                    for k in _KEYS} | {"stats": None, "error": m}
        raise
    zs = r["points"][:, 2]
    # the first point at or above a slice, in candidate order (see the module's doc)
    cut = lambda c: int(_np.argmax(zs >= _np.float32(origin[2] + c * spacing[2]))) \
        if (zs >= _np.float32(origin[2] + c * spacing[2])).any() else len(zs)  # noqa: E731
    a = 0 if z0 == 0 else cut(z0)
    b = len(zs) if z1 is None else cut(z1)
    b = max(a, b)
    out = {k: r[k][a:b] for k in _KEYS}
    out["stats"] = r["stats"]
    out["warnings"] = [str(w.message) for w in said]
    return out


def extract(src, iso=None, spacing=None, origin=None, chunks=None, gradient=False,
            output=None, compute=True, halo=None, **params):
    """The points of :func:`pss.extract` of the whole volume, extracted slab by slab on Dask.

    Parameters
    ----------
    src : dask / numpy / zarr array, or a zarr path (see :func:`open_volume`)
    iso, spacing, origin : as :func:`pss.extract` (spacing and origin default
        to the zarr file's, else 1 and 0)
    chunks : int, optional
        Core slices per task; default the array's z chunks.
    output : path, optional
        Also write the points with :func:`pss.write` (by its extension).
    halo : int, optional
        ``R`` in slices (each slab reads ``2 R`` either side of its core);
        default :func:`halo_slices`, a generous bound. Smaller values are
        faster and still exact while points move less than ``R - reach``.
    compute : bool
        False returns the ``dask.delayed`` result instead.
    **params : :func:`pss.extract`'s (``h``, ``refine_h``, ``stage``,
        ``backend``, ``device``, ...); ``progress`` is not passed on.

    Returns
    -------
    dict
        ``points``, ``normals``, ``radius``, ``quality`` as :func:`pss.extract`
        (the whole's, in its order), ``stats`` (a list: each slab's
        ``pss.extract`` stats, ``None`` for slabs without candidates) and
        ``slabs`` (the ``(z0, z1)`` cores) and ``halo`` (``R``).
    """
    import dask

    if gradient and iso is not None:
        raise ValueError("give iso or gradient=True, not both")
    if iso is None and not gradient:
        raise ValueError("give iso=V or gradient=True")
    if params.get("band", "distance") == "value" and params.get("k") is None:
        raise ValueError("band='value' needs k (its default is 15% of the whole's signal range)")
    params.pop("progress", None)
    arr, spacing, origin = open_volume(src, spacing, origin)
    nz = arr.shape[0]
    stage = params.get("stage") or ("corrector" if gradient else "refine")
    edge = stage == "refine" and params.get("edge_fit", True)
    widths = stage == "refine" and (params.get("refine_h") is None
                                    or (edge and params.get("edge_h") is None))
    if halo is not None:
        R = _operator.index(halo)
        if R < 0:
            raise ValueError(f"halo must be 0 or more slices, got {R}")
    if chunks is None:
        bounds = _np.cumsum((0,) + tuple(arr.chunks[0])).tolist()
    else:
        c = _operator.index(chunks)
        if c <= 0:
            raise ValueError(f"chunks must be a positive number of slices, got {c}")
        bounds = list(range(0, nz, c)) + [nz]
    slabs = list(zip(bounds[:-1], bounds[1:]))
    kw = dict(params, iso=iso) if not gradient else dict(params, gradient=True)
    if gradient:
        # the weights normalise by the whole's largest |grad f|: a first
        # pass of tasks gives each slab core's, the largest is the whole's
        gmax = dask.delayed(_gradient_max, pure=True)
        found = dask.compute(*[gmax(arr[max(0, z0 - 1):min(nz, z1 + 1)], max(0, z0 - 1), z0, z1,
                                    spacing, origin) for z0, z1 in slabs])
        kw["gradient_max"] = max(found)
    if widths:
        # the refinement's widths from the noise at every candidate of the
        # whole, as pss.extract of the whole measures them: a first pass of
        # tasks gives each slab core's samples (the weights only: their halo
        # the weights' and the noise filter's, within the paper's stages'),
        # and their median is the whole's (a median of a set: any order)
        R1 = halo_slices(spacing, params.get("h"), params.get("radius"), None,
                         params.get("world", False), refine=False)
        sample = dask.delayed(_samples, pure=True)
        found = dask.compute(*[sample(arr[max(0, z0 - 2 * R1):min(nz, z1 + 2 * R1)],
                                      max(0, z0 - 2 * R1), z0, z1, spacing, origin, kw)
                               for z0, z1 in slabs])
        found = [f for f in found if len(f)]
        if found:
            h_r, edge_h, _, unit = _pss._pss.refine_widths(_np.concatenate(found), tuple(spacing))
            scale = unit if params.get("world", False) else 1.0
            if params.get("refine_h") is None:
                kw["refine_h"] = h_r * scale
            if edge and params.get("edge_h") is None:
                kw["edge_h"] = edge_h * scale
    need = halo_slices(spacing, kw.get("h"), kw.get("radius"), kw.get("refine_h"),
                       kw.get("world", False), refine=stage == "refine", edge_h=kw.get("edge_h"))
    if halo is None:
        R = need
    elif R < need:
        import warnings
        warnings.warn(f"pss.dask.extract: halo {R} is below halo_slices ({need}): points "
                      "near the slabs' cuts may differ from the whole's", stacklevel=2)
    task = dask.delayed(_block, pure=True)
    parts = []
    for z0, z1 in slabs:
        lo, hi = max(0, z0 - 2 * R), min(nz, z1 + 2 * R)
        parts.append(task(arr[lo:hi], lo, hi, z0, None if z1 == nz else z1,
                          spacing, origin, kw))
    joined = dask.delayed(_join, pure=True)(parts, slabs, R)
    if not compute:
        return joined
    out = joined.compute()
    if output is not None:
        _pss.write(output, out["points"], out["normals"], out["radius"], out["quality"],
                   backend=params.get("backend", "auto"), device=params.get("device"))
    return out


def _join(parts, slabs, R):
    if all(p["stats"] is None for p in parts):
        # no slab found a candidate: say why, as pss.extract of the whole would
        raise ValueError(next((p["error"] for p in parts if p.get("error")),
                              "no candidate voxels in any slab"))
    out = {k: _np.concatenate([p[k] for p in parts]) for k in _KEYS}
    out["stats"] = [p["stats"] for p in parts]
    said = [m for p in parts for m in p.get("warnings", [])]
    if said:
        import warnings

        warnings.warn(f"pss.dask.extract: {len(said)} of {len(parts)} slabs warned (their counts "
                      f"include the slab's halo); the first: {said[0]}", stacklevel=3)
    out["slabs"] = slabs
    out["halo"] = R
    return out
