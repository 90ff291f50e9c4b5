"""Point set surfaces from volumes and point clouds (Tejada et al., EuroVis 2006).

The kernels run on OpenCL (PoCL on the CPU, or a GPU's driver) or on the CPU
reference twins; every function that computes takes ``backend="auto" |
"opencl" | "cpu"`` and ``device=`` (a substring of ``"platform / name"``, see
:func:`devices`), as the ``pss`` command line's ``--backend`` and ``--device``.

Volumes are numpy arrays indexed ``[z, y, x]`` (C order, x fastest: how numpy
users hold volumes, and pss's own layout). ``spacing`` and ``origin`` are
given in ``(x, y, z)`` order, and so are the returned points, in world units:
voxel ``volume[k, j, i]`` lies at ``origin + (i * sx, j * sy, k * sz)``.

Errors: bad arguments or arrays raise :class:`ValueError`, files that cannot
be read or written :class:`OSError`, a failure while running
:class:`RuntimeError`. The GIL is released while the kernels run.
"""

import numpy as _np

from . import _pss

__version__ = _pss.__version__
__all__ = ["extract", "read_volume", "read_cloud", "write", "project", "render", "render_volume", "devices"]


def _opt(a):
    return None if a is None else _np.asarray(a)


def extract(volume, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0), iso=None,
            gradient=False, threshold=None, stage=None, h=None, radius=None,
            band="distance", k=None, tau=None, a1=0.5, iters=None, corr_iters=None,
            refine_h=None, refine_iters=None, world=False, max_memory=None,
            progress=None, backend="auto", device=None, first_slice=0, edge_fit=True,
            edge_h=None, gradient_max=None):
    """The point set surface of a volume, as ``pss extract`` computes it.

    Parameters
    ----------
    volume : array_like, 3-D, indexed ``[z, y, x]``
        float32, float64, uint8, int8, uint16, int16, uint32 or int32. Copied
        once into pss's float32 volume (converted when not float32); NaN
        voxels count as missing.
    spacing, origin : 3 floats, ``(x, y, z)`` order, world units
    iso : float
        Extract the iso-surface ``f = iso`` (it must lie in the data range) ...
    gradient : bool
        ... or the surfaces of high gradient magnitude (``threshold`` on
        ``(|grad f| / max)^2``, default 0.5).
    stage : ``"predictor"``, ``"corrector"`` or ``"refine"``
        Where to stop; default ``"refine"`` for ``iso``, ``"corrector"`` for
        ``gradient`` (the command line's defaults).
    h, radius, band, k, tau, a1, iters, corr_iters, refine_h, refine_iters, world, max_memory
        The command line's ``--h`` ... ``--max-memory`` (README, Parameters):
        lengths in voxels unless ``world=True``; ``None`` takes its default.
        ``max_memory`` is bytes, an int or a string with a suffix K, M, G
        or T (powers of 1024, decimals allowed: ``'512M'``, ``'1.5G'``).
    edge_fit, edge_h
        ``--edge-fit`` and ``--edge-h``: after the quadratic, fit a blurred
        step where the edge is 1.6 voxels or sharper (docs/ALGORITHM.md
        4c), over a window of tangential width ``edge_h`` (``None``: from
        the noise).
    progress : callable, optional
        Called as ``progress(stage, done, total)`` between the kernels'
        chunks (``"weights"``, ``"predictor"``, ...), from the thread that
        runs the extraction; an exception it raises is raised when the
        extraction ends.
    backend, device : see the module's doc.
    first_slice : int
        ``volume`` is the slices from ``first_slice`` on of a larger volume
        whose origin is ``origin`` (a z slab of it, as :mod:`pss.dask` hands
        each task): pss extracts in the whole's frame, the slices below
        absent (neither stored nor read), so the slab's points are the
        whole's, bit for bit, for the candidates its halo covers.
    gradient_max : float, optional
        ``gradient=True``: the whole volume's largest ``|grad f|`` (its
        normaliser) when ``volume`` is a slab of it, as :mod:`pss.dask`
        measures it; ``None`` measures this volume's.

    Returns
    -------
    dict
        ``points`` and ``normals`` (``(N, 3)`` float32, world units, unit
        normals from high to low values), ``radius`` and ``quality``
        (``(N,)`` float32: splat radius, distance the last stage moved the
        point) and ``stats`` (a dict: what ``pss extract --stats`` writes).
    """
    return _pss.extract(_np.asarray(volume), tuple(spacing), tuple(origin), iso, gradient,
                        threshold, stage, h, radius, band, k, tau, a1, iters, corr_iters,
                        refine_h, refine_iters, world, max_memory, progress, backend, device,
                        _first_slice(first_slice), bool(edge_fit), edge_h,
                        None if gradient_max is None else float(gradient_max))


def _first_slice(z):
    """``first_slice`` as a slice index: an integer (not a float), 0 or more."""
    import operator
    if isinstance(z, bool):
        raise ValueError(f"first_slice must be an integer slice index, got {z!r}")
    try:
        z = operator.index(z)
    except TypeError:
        raise ValueError(f"first_slice must be an integer slice index, got {z!r}") from None
    if z < 0:
        raise ValueError(f"first_slice must be 0 or more, got {z!r}")
    return z


def read_volume(path, dims=None, dtype=None, spacing=None, origin=None, endian="little",
                series=None):
    """Reads a volume file with the command line's readers.

    NRRD, NIfTI-1, MetaImage, VTK, TIFF stacks, DICOM series (a folder;
    ``series`` a SeriesInstanceUID where it holds several) and raw files
    (``dims``, ``dtype``, ``endian`` as ``--dims``, ``--dtype``,
    ``--endian``, or a name such as ``engine_256x256x128_uint8.raw``).
    ``spacing`` and ``origin``, when given, replace any file's geometry.

    Returns
    -------
    (volume, spacing, origin)
        ``volume`` a float32 array indexed ``[z, y, x]``; ``spacing`` and
        ``origin`` ``(x, y, z)`` tuples in world units: what
        :func:`extract` takes.
    """
    return _pss.read_volume(path, None if dims is None else tuple(dims), dtype,
                            None if spacing is None else tuple(spacing),
                            None if origin is None else tuple(origin), endian, series)


def read_cloud(path, classes=None):
    """Reads a point cloud as the command line does (PLY, OFF, OBJ, XYZ,
    optionally gzipped; LAS/LAZ).

    Parameters
    ----------
    path : str or path-like
    classes : list of int, optional
        LAS/LAZ only: keep the points of these ASPRS classes (``--class``).

    Returns
    -------
    dict
        ``points`` (N, 3) float32 relative to ``origin`` (a tuple of 3
        floats, world units: the world position of point i is ``origin +
        points[i]``, added in float64; zero but for clouds far from 0, such
        as lidar in UTM, whose centre it is), ``normals`` (N, 3) float32 or
        None, ``colors`` (N, 3) uint8 or None, ``radius`` (N,) float32 or None
        (a surfel PLY's splat radii), ``dropped_nan`` (points with a NaN or
        infinite coordinate left out). ``points`` and ``normals`` go straight
        into :func:`project`, :func:`render` and :func:`write`; add
        ``origin`` back for world coordinates.

    Raises
    ------
    FileNotFoundError, OSError
        A missing file, or one that is not a readable cloud (the message
        names the file and the problem).
    """
    if classes is not None:
        classes = [int(c) for c in classes]
        if not classes or not all(0 <= c <= 255 for c in classes):
            raise ValueError(f"classes must be ASPRS classes 0..255, at least one; got {classes}")
    return _pss.read_cloud(str(path), classes)


def write(path, points, normals=None, radius=None, quality=None, colors=None,
          format="surfel", ascii=False, splats="points", sh_degree=None,
          backend="auto", device=None, compress=False, up="z"):
    """Writes points as ``pss`` does, by the file's extension.

    ``.ply`` (``format="surfel"``: ``x y z nx ny nz radius red green blue
    quality``; ``"3dgs"``: 3D Gaussian Splatting, ``sh_degree`` 0..3;
    ``"cloudcompare"``: ``x y z nx ny nz red green blue scalar_radius
    scalar_quality``, the names CloudCompare's command line keeps;
    ``ascii=True`` for text), ``.glb`` / ``.gltf`` (``splats="points"``,
    ``"discs"`` or ``"instanced"``; ``compress=True`` as ``--compress``:
    quantized, KHR_mesh_quantization, and meshopt-encoded,
    EXT_meshopt_compression, which the file then requires; ``ValueError``
    for other outputs), and what else the command line's sinks write. The
    file is assembled beside the target and renamed, so it appears whole or
    not at all.

    ``points`` and ``normals`` are ``(N, 3)``, ``radius`` and ``quality``
    ``(N,)`` (float32 or float64), ``colors`` ``(N, 3)`` uint8 sRGB. Missing
    normals are estimated (on ``backend``), missing radii are the mean
    sample spacing, missing colours pss's default, as ``pss convert`` does.
    float64 ``points`` far from 0 for their size (lidar in UTM) keep their
    precision: written relative to their centre and added back in float64
    (PLY ``double x y z``, text in full), as the command line writes LAS.
    ``up="y"`` writes the text outputs (``.xyz``, ``.obj``, ``.off``) Y up,
    as Blender's OBJ importer takes them (``--up y``).
    """
    _pss.write(str(path), _np.asarray(points), _opt(normals),
               _opt(radius), _opt(quality),
               _opt(colors), format, ascii, splats, sh_degree, backend, device,
               compress, up)


def project(points, normals=None, h=None, radius=None, iterations=None, adaptive_h=None,
            progress=None, backend="auto", device=None):
    """Moves every point of a cloud onto the cloud's point set surface (``pss project``).

    ``h`` (default 2.5 mean sample spacings) and ``radius`` (default 2h) in
    world units; ``iterations`` 1..64 (default 2); ``adaptive_h`` grows h
    where the cloud is sampled 1.5x or more sparsely than its median (in
    full from 2x) and shrinks it on parts thinner than a fit's ball (default:
    on unless ``h`` is given, as ``pss project``; a cloud sampled alike
    everywhere, with no part thinner than the balls, projects as with one h);
    ``progress`` as :func:`extract`. Points that are not finite are dropped
    (counted in ``stats``).

    Returns
    -------
    dict
        ``points``, ``normals``, ``radius``, ``quality`` as :func:`extract`,
        ``index`` (each output point's row in the input; dropped points are
        missing) and ``stats``. float64 ``points`` far from 0 for their size
        (lidar in UTM) are projected relative to their centre and come back
        as float64 world coordinates (float32 would round them: 0.25 m at
        4e6 m).
    """
    return _pss.project(_np.asarray(points), _opt(normals), h, radius,
                        iterations, adaptive_h, progress, backend, device)


def render(points, normals=None, eye=None, target=None, up=None, size=(512, 512), fov=40.0,
           iterations=None, reflect=False, shadows=False, light=None, h=None, radius=None,
           adaptive_h=None, progress=None, backend="auto", device=None):
    """Ray traces a cloud's point set surface (``pss render``).

    ``size`` is ``(width, height)``; ``eye``, ``target``, ``up``, ``light``
    default to the command line's camera (the object framed along the
    thinnest axis of its box, 20 degrees above; the light above and left of
    the eye); ``fov`` in degrees; ``reflect`` and ``shadows`` add a
    reflection bounce and shadow rays; ``h`` (default 1.75 mean sample
    spacings: rays show what a larger one rounds off), ``radius``,
    ``adaptive_h`` as :func:`project`; ``progress`` as :func:`extract`.

    Returns
    -------
    numpy.ndarray
        The image, ``(height, width, 3)`` uint8 sRGB, top row first.
    """
    f3 = lambda v: None if v is None else tuple(float(x) for x in v)  # noqa: E731
    return _pss.render(_np.asarray(points), _opt(normals), f3(eye), f3(target),
                       f3(up), tuple(size), fov, iterations, reflect, shadows, f3(light), h,
                       radius, adaptive_h, progress, backend, device)


def render_volume(volume, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0), iso=None, eye=None,
                  target=None, up=None, size=(512, 512), fov=40.0, light=None, h=None,
                  radius=None, k=None, tau=None, stage=None, refine_h=None, shadows=False,
                  progress=None, backend="auto", device=None):
    """Ray casts the PSS of a volume's iso-surface (``pss render vol --iso V``).

    ``volume``, ``spacing``, ``origin`` and ``iso`` as :func:`extract`; the
    camera as :func:`render` (by default framing the volume's box); ``h``
    and ``radius`` in voxels, ``k`` and ``tau`` in value units (the paper's
    value band, which the ray caster's sample test uses); ``progress`` as
    :func:`extract`. ``stage`` is ``"refine"`` (default: the ray meets the
    refinement's quadratic fit to the values, the surface :func:`extract`
    returns by default, ``refine_h`` its width in voxels) or
    ``"predictor"`` (the paper's predictor frames). ``shadows`` traces a
    shadow ray toward the light from every hit.

    Returns
    -------
    numpy.ndarray
        The image, ``(height, width, 3)`` uint8 sRGB, top row first.
    """
    f3 = lambda v: None if v is None else tuple(float(x) for x in v)  # noqa: E731
    return _pss.render_volume(_np.asarray(volume), tuple(spacing), tuple(origin), iso, f3(eye),
                              f3(target), f3(up), tuple(size), fov, f3(light), h, radius, k, tau,
                              stage, refine_h, bool(shadows), progress, backend, device)


def devices():
    """The OpenCL devices as ``"platform / name"`` strings (empty without a platform)."""
    return _pss.devices()
