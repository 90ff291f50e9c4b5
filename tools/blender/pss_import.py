"""pss points in Blender: a point cloud with its attributes, drawn as discs.

Blender's own importers drop what pss writes per point: its PLY importer
keeps bare vertices (no radius, quality or normal), its glTF importer loads
POINTS as loose vertices with the colour on an empty corner layer and the
instanced discs as one disc at the origin. This add-on reads pss's outputs
itself (surfel PLY as `pss extract` / `pss project` write it, 3DGS PLY from
`--format 3dgs`, any PLY of vertices with x, y, z, and glTF points or
instanced discs, `.glb` or `.gltf`, uncompressed: `--compress`'s meshopt
codec is refused) into a mesh of vertices with point attributes:

    pss_normal  FLOAT_VECTOR  the surface normal
    radius      FLOAT         the splat radius (3DGS: the largest scale)
    quality     FLOAT         pss's quality, where written
    Col         FLOAT_COLOR   the colour, linear (PLY stores sRGB bytes)

and a geometry-nodes modifier "pss discs" that draws each point as a disc
of its radius facing its normal, coloured by `Col` (its material reads the
attribute). Positions keep the file's units and its Z up (Blender's).

As an add-on: Edit > Preferences > Add-ons > Install..., pick this file,
enable "Import-Export: pss points"; then File > Import > pss points (.ply, .glb).

Headless, as a script (what the tests run, Debian's Blender 3.4):

    blender -b --factory-startup --python tools/blender/pss_import.py -- \\
        FILE.ply|FILE.glb|FILE.gltf [--no-discs] [--disc-vertices N] [--render OUT.png] [--size W H] [--blend OUT.blend]

prints one line per fact (POINTS, BOUNDS min max, ATTR name min max,
DISCS faces, RENDER path) and exits non-zero on a file it cannot read.
"""

bl_info = {
    "name": "pss points",
    "author": "pss",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "File > Import > pss points (.ply, .glb)",
    "description": "Import pss point clouds (surfel or 3DGS PLY) with normals, radius, "
    "quality and colour, drawn as discs by geometry nodes",
    "category": "Import-Export",
}

import math
import os
import sys

try:
    import numpy as np
except ImportError as e:  # Debian's Blender without python3-numpy
    _msg = ("pss points needs numpy in Blender's Python (Debian: apt install python3-numpy, "
            "or PYTHONPATH to a site-packages that has it)")
    if __name__ == "__main__" and "--" in sys.argv:
        print(f"ERROR {_msg}")
        sys.stdout.flush()
        sys.exit(2)
    raise ImportError(_msg) from e

try:
    import bpy
    from bpy_extras.io_utils import ImportHelper
except ImportError:  # read_ply can run outside Blender (tests, scripts)
    bpy = None
    ImportHelper = object

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}

# the 0th-order spherical harmonic (3DGS colour: 0.5 + SH_C0 f_dc)
SH_C0 = 0.28209479177387814


class PlyError(Exception):
    pass


def read_ply(path):
    """The vertex element of a PLY file as a dict name -> numpy array.

    Reads ascii and binary (either endianness) PLY; elements before the
    vertices must have no list properties (pss writes vertices first);
    faces and other elements after them are ignored.
    """
    with open(path, "rb") as f:
        data = f.read()
    # the header ends at the line that is end_header (a comment may name it)
    end, at = -1, 0
    while at < len(data):
        nl = data.find(b"\n", at)
        line = data[at:nl if nl >= 0 else len(data)].strip()
        if line == b"end_header":
            end = at
            break
        if nl < 0:
            break
        at = nl + 1
    if not data.startswith(b"ply") or end < 0:
        raise PlyError(f"{path}: not a PLY file (no 'ply' magic or no end_header line)")
    nl = data.find(b"\n", end)
    body = nl + 1 if nl >= 0 else len(data)
    lines = data[:end].decode("ascii", "replace").splitlines()
    fmt = None
    elements = []  # (name, count, [(prop, type or None for list)])
    origin = None  # a 3DGS PLY's positions are relative to it (its comment)
    for line in lines[1:]:
        w = line.split()
        if len(w) >= 6 and w[:3] == ["comment", "pss", "origin"]:
            try:
                origin = np.array([float(x) for x in w[3:6]], np.float64)
            except ValueError:
                raise PlyError(f"{path}: bad origin comment {line!r}") from None
        if not w or w[0] in ("comment", "obj_info"):
            continue
        if w[0] == "format":
            fmt = w[1]
        elif w[0] == "element":
            try:
                count = int(w[2])
            except (IndexError, ValueError):
                raise PlyError(f"{path}: bad element line {line!r}") from None
            if count < 0:
                raise PlyError(f"{path}: element {w[1]!r} has a negative count {count}")
            elements.append((w[1], count, []))
        elif w[0] == "property":
            if not elements:
                raise PlyError(f"{path}: a property before any element")
            if w[1] == "list":
                elements[-1][2].append((w[4], None))
            else:
                if w[1] not in _PLY_TYPES:
                    raise PlyError(f"{path}: unknown property type {w[1]!r}")
                elements[-1][2].append((w[2], _PLY_TYPES[w[1]]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise PlyError(f"{path}: unknown PLY format {fmt!r}")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise PlyError(f"{path}: no vertex element")
    if fmt == "ascii":
        text = [r for r in data[body:].decode("ascii", "replace").split("\n") if r.strip()]
        row = 0
        for name, count, props in elements:
            if name == "vertex":
                if any(t is None for _, t in props):
                    raise PlyError(f"{path}: list properties on vertices")
                rows = text[row:row + count]
                if len(rows) < count:
                    raise PlyError(f"{path}: {len(rows)} of {count} vertices")
                cells = [r.split()[:len(props)] for r in rows]
                short = next((k for k, c in enumerate(cells) if len(c) < len(props)), None)
                if short is not None:
                    raise PlyError(f"{path}: vertex {short} has {len(cells[short])} of "
                                   f"{len(props)} values")
                try:
                    vals = np.array(cells, dtype=np.float64).reshape(count, len(props))
                except ValueError as e:
                    raise PlyError(f"{path}: a vertex value is not a number ({e})") from None
                v = {p: vals[:, k].astype(t) for k, (p, t) in enumerate(props)}
                return _with_origin(v, origin)
            row += count
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = body
    for name, count, props in elements:
        if any(t is None for _, t in props):
            if name == "vertex":
                raise PlyError(f"{path}: list properties on vertices")
            if count == 0:
                continue
            raise PlyError(f"{path}: element {name!r} with lists before the vertices")
        dt = np.dtype([(p, order + t) for p, t in props])
        if name == "vertex":
            if len(data) - offset < dt.itemsize * count:
                raise PlyError(
                    f"{path}: the header promises {count} vertices of {dt.itemsize} bytes, "
                    f"the file holds {(len(data) - offset) // max(dt.itemsize, 1)}")
            a = np.frombuffer(data, dtype=dt, count=count, offset=offset)
            v = {p: a[p].astype(a[p].dtype.newbyteorder("=")) for p, _ in props}
            return _with_origin(v, origin)
        offset += dt.itemsize * count
    raise PlyError(f"{path}: no vertex element")


_GLTF_TYPES = {5120: "i1", 5121: "u1", 5122: "i2", 5123: "u2", 5125: "u4", 5126: "f4"}
_GLTF_COMPS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _node_matrix(node):
    """A glTF node's local matrix (column vectors), from `matrix` or TRS."""
    if "matrix" in node:
        return np.array(node["matrix"], np.float64).reshape(4, 4).T
    t = np.array(node.get("translation", [0, 0, 0]), np.float64)
    x, y, z, w = node.get("rotation", [0, 0, 0, 1])
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    m = np.eye(4)
    m[:3, :3] = r * np.array(node.get("scale", [1, 1, 1]), np.float64)[None, :]
    m[:3, 3] = t
    return m


def read_gltf(path):
    """pss's glTF points (`.glb`, or `.gltf` with its `.bin` or data URI):
    POINTS primitives (POSITION, NORMAL, COLOR_0, _RADIUS, _QUALITY) or the
    instanced discs (EXT_mesh_gpu_instancing: TRANSLATION, ROTATION, SCALE,
    _COLOR_0), through their nodes' transforms and back to Z up (glTF is Y
    up). Returns what `points_of` does. Compressed files (`--compress`:
    EXT_meshopt_compression) are refused: Blender reads neither codec.
    """
    import base64
    import json
    import struct
    import urllib.parse

    with open(path, "rb") as f:
        data = f.read()
    buffers = []
    if data[:4] == b"glTF":
        if len(data) < 20:
            raise PlyError(f"{path}: a .glb cut short in its header")
        n, kind = struct.unpack_from("<II", data, 12)
        if kind != 0x4E4F534A or 20 + n > len(data):
            raise PlyError(f"{path}: a .glb without its JSON chunk")
        doc = json.loads(data[20:20 + n])
        at = 20 + n
        if at + 8 <= len(data):
            m, kind = struct.unpack_from("<II", data, at)
            if kind == 0x004E4942:
                buffers.append(data[at + 8:at + 8 + m])
    else:
        try:
            doc = json.loads(data)
        except ValueError as e:
            raise PlyError(f"{path}: not a glTF file ({e})") from None
    required = doc.get("extensionsRequired", [])
    for ext in ("EXT_meshopt_compression", "KHR_draco_mesh_compression"):
        if ext in required:
            raise PlyError(f"{path}: compressed glTF ({ext}) is not read: import the file "
                           "written without --compress, or the PLY")
    for k, b in enumerate(doc.get("buffers", [])):
        uri = b.get("uri")
        if uri is None:
            if k >= len(buffers):
                raise PlyError(f"{path}: buffer {k} has no data")
            continue
        if uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            with open(os.path.join(os.path.dirname(path), urllib.parse.unquote(uri)), "rb") as f:
                buffers.append(f.read())

    def accessor(i):
        a = doc["accessors"][i]
        if "sparse" in a or "bufferView" not in a:
            raise PlyError(f"{path}: accessor {i} is sparse or has no buffer view")
        dt = np.dtype("<" + _GLTF_TYPES[a["componentType"]])
        comps, count = _GLTF_COMPS[a["type"]], a["count"]
        bv = doc["bufferViews"][a["bufferView"]]
        buf = buffers[bv.get("buffer", 0)]
        off = bv.get("byteOffset", 0) + a.get("byteOffset", 0)
        stride = bv.get("byteStride", dt.itemsize * comps)
        end = off + stride * max(count - 1, 0) + dt.itemsize * comps
        if count and end > min(len(buf), bv.get("byteOffset", 0) + bv["byteLength"]):
            raise PlyError(f"{path}: accessor {i} runs past its buffer")
        v = np.ndarray((count, comps), dt, buf, off, (stride, dt.itemsize)).astype(np.float64)
        if a.get("normalized"):
            v = np.maximum(v / float(np.iinfo(dt).max), -1.0)
        return v

    # each node's world matrix, then Y up back to Blender's Z up
    nodes = doc.get("nodes", [])
    parent = {c: k for k, nd in enumerate(nodes) for c in nd.get("children", [])}

    def world(k):
        m = _node_matrix(nodes[k])
        while k in parent:
            k = parent[k]
            m = _node_matrix(nodes[k]) @ m
        return m

    y_to_z = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], np.float64)
    for k, nd in enumerate(nodes):
        if "mesh" not in nd:
            continue
        m = y_to_z @ world(k)
        lin = m[:3, :3]
        unit = abs(np.linalg.det(lin)) ** (1.0 / 3.0)
        nrm_m = np.linalg.inv(lin).T
        inst = nd.get("extensions", {}).get("EXT_mesh_gpu_instancing")
        prim = doc["meshes"][nd["mesh"]]["primitives"][0]
        attrs = prim.get("attributes", {})
        if inst is not None:
            ia = inst["attributes"]
            t = accessor(ia["TRANSLATION"])
            q = accessor(ia["ROTATION"]) if "ROTATION" in ia else np.tile([0, 0, 0, 1.0], (len(t), 1))
            sc = accessor(ia["SCALE"]) if "SCALE" in ia else np.ones((len(t), 3))
            x, y, z, w = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
            # each disc's normal: its rotation of +z
            local_n = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], 1)
            pos = t @ lin.T + m[:3, 3]
            nrm = local_n @ nrm_m.T
            radius = (sc[:, :2].max(1) * unit).astype(np.float32)
            quality = None
            c = accessor(ia["_COLOR_0"]) if "_COLOR_0" in ia else None
        elif prim.get("mode", 4) == 0 and "POSITION" in attrs:
            pos = accessor(attrs["POSITION"]) @ lin.T + m[:3, 3]
            nrm = accessor(attrs["NORMAL"]) @ nrm_m.T if "NORMAL" in attrs else None
            radius = (accessor(attrs["_RADIUS"])[:, 0] * unit).astype(np.float32) if "_RADIUS" in attrs else None
            quality = accessor(attrs["_QUALITY"])[:, 0].astype(np.float32) if "_QUALITY" in attrs else None
            c = accessor(attrs["COLOR_0"]) if "COLOR_0" in attrs else None
        else:
            continue
        n = len(pos)
        finite = np.isfinite(pos).all(1)
        if n == 0 or not finite.any():
            raise PlyError(f"{path}: the file has no (finite) vertices")
        if nrm is not None:
            nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-30)
            nrm = nrm.astype(np.float32)
        rgba = None
        if c is not None:  # glTF colours are linear already
            rgba = np.concatenate([c[:, :3], c[:, 3:4] if c.shape[1] == 4 else np.ones((n, 1))], 1)
            rgba = rgba.astype(np.float32)
        keep = lambda a: None if a is None else a[finite]
        return (pos[finite], keep(nrm), keep(radius), keep(quality), keep(rgba),
                int((~finite).sum()))
    raise PlyError(f"{path}: no points in the glTF (pss writes POINTS or instanced discs; "
                   "a mesh of triangles imports with Blender's own glTF importer)")


def read_points(path):
    """`points_of` of a PLY, or `read_gltf` of a .glb / .gltf."""
    with open(path, "rb") as f:
        head = f.read(4)
    if head == b"glTF" or path.lower().endswith((".glb", ".gltf")):
        return read_gltf(path)
    v = read_ply(path)
    try:
        return points_of(v)
    except PlyError as e:
        raise PlyError(f"{path}: {e}") from None


def _with_origin(v, origin):
    """Positions written relative to `origin` (a 3DGS PLY's `comment pss
    origin X Y Z`: splat viewers take float x y z) put back in world
    coordinates, in double."""
    if origin is not None and all(k in v for k in ("x", "y", "z")):
        for k, o in zip(("x", "y", "z"), origin):
            v[k] = v[k].astype(np.float64) + o
    return v


def srgb_to_linear(c):
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def points_of(v):
    """Positions, normals, radius, quality, linear RGBA of a read vertex element."""
    for k in ("x", "y", "z"):
        if k not in v:
            raise PlyError(f"the vertices have no {k!r}")
    # vertices with a non-finite coordinate are left out (as pss reads them)
    finite = np.isfinite(v["x"]) & np.isfinite(v["y"]) & np.isfinite(v["z"])
    if not finite.all():
        v = {k: a[finite] for k, a in v.items()}
    n = len(v["x"])
    if n == 0:
        raise PlyError("the file has no (finite) vertices")
    pos = np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)
    nrm = radius = quality = None
    rgba = None
    if all(k in v for k in ("nx", "ny", "nz")):
        nrm = np.stack([v["nx"], v["ny"], v["nz"]], 1).astype(np.float32)
    if "radius" in v:
        radius = v["radius"].astype(np.float32)
    for k in ("quality", "scalar_quality"):
        if k in v:
            quality = v[k].astype(np.float32)
    if "scalar_radius" in v and radius is None:
        radius = v["scalar_radius"].astype(np.float32)
    if all(k in v for k in ("red", "green", "blue")):
        rgb = np.stack([v["red"], v["green"], v["blue"]], 1).astype(np.float64)
        if v["red"].dtype.kind in "ui":
            # 8-bit, or 16-bit (PDAL's PLY, from LAS)
            rgb /= 255.0 if v["red"].dtype.itemsize == 1 else 65535.0
        rgba = np.concatenate([srgb_to_linear(rgb), np.ones((n, 1))], 1).astype(np.float32)
    # 3DGS: colour from f_dc, radius from the scales (log), normal from the
    # rotation's axis of the smallest scale (the splat's flat axis)
    if all(f"f_dc_{k}" in v for k in range(3)):
        dc = np.stack([v[f"f_dc_{k}"] for k in range(3)], 1).astype(np.float64)
        rgba = np.concatenate([srgb_to_linear(0.5 + SH_C0 * dc), np.ones((n, 1))], 1)
        rgba = rgba.astype(np.float32)
    if all(f"scale_{k}" in v for k in range(3)):
        sc = np.exp(np.stack([v[f"scale_{k}"] for k in range(3)], 1).astype(np.float64))
        if radius is None:
            radius = sc.max(1).astype(np.float32)
        if nrm is None and all(f"rot_{k}" in v for k in range(4)):
            q = np.stack([v[f"rot_{k}"] for k in range(4)], 1).astype(np.float64)
            q /= np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-30)
            w, x, y, z = q.T
            # the rotation matrix's columns: the splat's local axes
            cols = [
                np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], 1),
                np.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], 1),
                np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], 1),
            ]
            flat = sc.argmin(1)
            nrm = np.choose(flat[:, None], cols).astype(np.float32)
    return pos, nrm, radius, quality, rgba, int((~finite).sum())


def _first_enabled(sockets):
    return [s for s in sockets if s.enabled][0]


def _named_attribute(tree, name, data_type):
    node = tree.nodes.new("GeometryNodeInputNamedAttribute")
    node.data_type = data_type
    node.inputs["Name"].default_value = name
    return node, _first_enabled(node.outputs)


def disc_material(name="pss points"):
    """A material whose base colour is the `Col` attribute."""
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    bsdf = nodes.get("Principled BSDF")
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_type = "GEOMETRY"
    attr.attribute_name = "Col"
    mat.node_tree.links.new(attr.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.6
    return mat


def add_discs(obj, vertices=8, default_radius=None):
    """The geometry-nodes modifier drawing each point as a disc."""
    tree = bpy.data.node_groups.new("pss discs", "GeometryNodeTree")
    tree.inputs.new("NodeSocketGeometry", "Geometry")
    tree.outputs.new("NodeSocketGeometry", "Geometry")
    gin = tree.nodes.new("NodeGroupInput")
    gout = tree.nodes.new("NodeGroupOutput")
    to_points = tree.nodes.new("GeometryNodeMeshToPoints")
    circle = tree.nodes.new("GeometryNodeMeshCircle")
    circle.fill_type = "NGON"
    circle.inputs["Vertices"].default_value = vertices
    circle.inputs["Radius"].default_value = 1.0
    _, nrm = _named_attribute(tree, "pss_normal", "FLOAT_VECTOR")
    _, rad = _named_attribute(tree, "radius", "FLOAT")
    align = tree.nodes.new("FunctionNodeAlignEulerToVector")
    align.axis = "Z"
    inst = tree.nodes.new("GeometryNodeInstanceOnPoints")
    realize = tree.nodes.new("GeometryNodeRealizeInstances")
    setmat = tree.nodes.new("GeometryNodeSetMaterial")
    setmat.inputs["Material"].default_value = disc_material()
    link = tree.links.new
    link(gin.outputs["Geometry"], to_points.inputs["Mesh"])
    link(to_points.outputs["Points"], inst.inputs["Points"])
    link(circle.outputs["Mesh"], inst.inputs["Instance"])
    link(nrm, align.inputs["Vector"])
    link(align.outputs["Rotation"], inst.inputs["Rotation"])
    link(rad, inst.inputs["Scale"])
    link(inst.outputs["Instances"], realize.inputs["Geometry"])
    link(realize.outputs["Geometry"], setmat.inputs["Geometry"])
    link(setmat.outputs["Geometry"], gout.inputs["Geometry"])
    mod = obj.modifiers.new("pss discs", "NODES")
    mod.node_group = tree
    return mod


def import_points(path, discs=True, disc_vertices=8, context=None):
    """Reads a pss PLY or glTF into a new object in the scene; returns it."""
    pos, nrm, radius, quality, rgba, dropped = read_points(path)
    n = len(pos)
    name = os.path.splitext(os.path.basename(path))[0]
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(n)
    # far from 0 for its size (a LAS tile in UTM, written in double): the
    # vertices relative to the box's centre, which the object is placed at,
    # so float32 keeps their detail
    lo, hi = pos.min(0), pos.max(0)
    diag = float(np.linalg.norm(hi - lo))
    centre = np.zeros(3)
    if np.abs(np.concatenate([lo, hi])).max() > 64.0 * max(diag, 1e-30):
        q = 10.0 ** math.floor(math.log10(max(diag, 1e-30)))
        centre = np.round((lo + hi) / 2.0 / q) * q
    mesh.vertices.foreach_set("co", (pos - centre).astype(np.float32).ravel())
    if nrm is None:
        nrm = np.tile(np.array([0, 0, 1], np.float32), (n, 1))
    if radius is None:
        # no radius written: a disc of the mean spacing (the bounding box's
        # surface over the points)
        ext = pos.max(0) - pos.min(0) if n else np.ones(3)
        area = 2 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])
        radius = np.full(n, math.sqrt(max(area, 1e-30) / max(n, 1)), np.float32)
    attrs = mesh.attributes
    a = attrs.new("pss_normal", "FLOAT_VECTOR", "POINT")
    a.data.foreach_set("vector", nrm.astype(np.float32).ravel())
    a = attrs.new("radius", "FLOAT", "POINT")
    a.data.foreach_set("value", radius.astype(np.float32))
    if quality is not None:
        a = attrs.new("quality", "FLOAT", "POINT")
        a.data.foreach_set("value", quality.astype(np.float32))
    if rgba is None:
        rgba = np.tile(np.array([0.8, 0.78, 0.72, 1.0], np.float32), (n, 1))
    col = mesh.color_attributes.new("Col", "FLOAT_COLOR", "POINT")
    col.data.foreach_set("color", rgba.astype(np.float32).ravel())
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    obj.location = tuple(float(c) for c in centre)
    obj["pss_dropped_non_finite"] = dropped
    (context or bpy.context).scene.collection.objects.link(obj)
    if discs:
        add_discs(obj, disc_vertices)
    return obj


if bpy is not None:

    class ImportPssPoints(bpy.types.Operator, ImportHelper):
        """Import a pss point cloud (surfel or 3DGS PLY, glTF points) drawn as discs"""

        bl_idname = "import_scene.pss_points"
        bl_label = "Import pss points"
        bl_options = {"REGISTER", "UNDO"}
        filename_ext = ".ply"
        filter_glob: bpy.props.StringProperty(default="*.ply;*.glb;*.gltf", options={"HIDDEN"})
        discs: bpy.props.BoolProperty(
            name="Discs", description="Draw each point as a disc of its radius", default=True)
        disc_vertices: bpy.props.IntProperty(
            name="Disc vertices", description="Vertices of each disc", default=8, min=3, max=64)

        def execute(self, context):
            try:
                obj = import_points(self.filepath, self.discs, self.disc_vertices, context)
            except (PlyError, OSError, ValueError) as e:
                self.report({"ERROR"}, str(e))
                return {"CANCELLED"}
            for o in context.selected_objects:
                o.select_set(False)
            obj.select_set(True)
            context.view_layer.objects.active = obj
            return {"FINISHED"}

    def _menu(self, context):
        self.layout.operator(ImportPssPoints.bl_idname, text="pss points (.ply, .glb)")

    def register():
        bpy.utils.register_class(ImportPssPoints)
        bpy.types.TOPBAR_MT_file_import.append(_menu)

    def unregister():
        bpy.types.TOPBAR_MT_file_import.remove(_menu)
        bpy.utils.unregister_class(ImportPssPoints)


def _render(obj, out, size):
    """A Cycles render of `obj` from its -Y side, 20 degrees above, sun light."""
    import mathutils

    scene = bpy.context.scene
    deps = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(deps)
    pts = [ev.matrix_world @ v.co for v in ev.data.vertices] or [mathutils.Vector((0, 0, 0))]
    lo = mathutils.Vector([min(p[a] for p in pts) for a in range(3)])
    hi = mathutils.Vector([max(p[a] for p in pts) for a in range(3)])
    c, r = (lo + hi) / 2, max((hi - lo).length / 2, 1e-6)
    cam_data = bpy.data.cameras.new("pss camera")
    cam_data.lens_unit = "FOV"
    cam_data.angle = math.radians(40)
    cam_data.clip_start = r * 1e-3
    cam_data.clip_end = r * 100
    cam = bpy.data.objects.new("pss camera", cam_data)
    scene.collection.objects.link(cam)
    d = 1.2 * r / math.tan(math.radians(20))
    e = math.radians(20)
    cam.location = c + mathutils.Vector((0, -d * math.cos(e), d * math.sin(e)))
    cam.rotation_euler = (c - cam.location).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    sun = bpy.data.objects.new("pss sun", bpy.data.lights.new("pss sun", "SUN"))
    sun.rotation_euler = (math.radians(40), math.radians(-30), 0)
    sun.data.energy = 3.0
    scene.collection.objects.link(sun)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 8
    scene.cycles.use_denoising = False  # Debian's build has no OpenImageDenoise
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = True
    scene.render.filepath = out
    bpy.ops.render.render(write_still=True)


def _main(argv):
    args = argv[argv.index("--") + 1:] if "--" in argv else []
    if not args:
        print(__doc__)
        return 2
    path, rest = args[0], args[1:]

    def opt(flag, n=1, default=None):
        if flag in rest:
            k = rest.index(flag)
            return rest[k + 1:k + 1 + n] if n > 1 else rest[k + 1]
        return default

    bpy.ops.wm.read_factory_settings(use_empty=True)
    try:
        obj = import_points(path, "--no-discs" not in rest, int(opt("--disc-vertices", 1, 8)))
    except (PlyError, OSError, ValueError) as e:
        print(f"ERROR {e}")
        return 2
    mesh = obj.data
    print("POINTS", len(mesh.vertices))
    co = np.empty(3 * len(mesh.vertices), np.float32)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3).astype(np.float64) + np.array(obj.location)
    print("BOUNDS", *[float(x) for x in co.min(0)], *[float(x) for x in co.max(0)])
    if obj["pss_dropped_non_finite"]:
        print("DROPPED", obj["pss_dropped_non_finite"], "vertices with a non-finite coordinate")
    for name in ("radius", "quality"):
        if name in mesh.attributes:
            vals = np.empty(len(mesh.vertices), np.float32)
            mesh.attributes[name].data.foreach_get("value", vals)
            print("ATTR", name, float(vals.min()), float(vals.max()))
    nv = np.empty(3 * len(mesh.vertices), np.float32)
    mesh.attributes["pss_normal"].data.foreach_get("vector", nv)
    ln = np.linalg.norm(nv.reshape(-1, 3), axis=1)
    print("ATTR pss_normal_length", float(ln.min()), float(ln.max()))
    cv = np.empty(4 * len(mesh.vertices), np.float32)
    mesh.color_attributes["Col"].data.foreach_get("color", cv)
    cv = cv.reshape(-1, 4)
    print("ATTR Col", float(cv[:, :3].min()), float(cv[:, :3].max()))
    deps = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(deps).data
    print("DISCS", len(ev.polygons), len(ev.vertices))
    out = opt("--render")
    if out:
        size = tuple(int(x) for x in opt("--size", 2, ["320", "240"]))
        _render(obj, os.path.abspath(out), size)
        print("RENDER", os.path.abspath(out))
    blend = opt("--blend")
    if blend:
        bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(blend))
        print("BLEND", os.path.abspath(blend))
    return 0


if __name__ == "__main__" and bpy is not None and "--" in sys.argv:
    try:
        code = _main(sys.argv)
    except Exception as e:  # Blender itself exits 0 after a script's traceback
        import traceback

        traceback.print_exc()
        print(f"ERROR {type(e).__name__}: {e}")
        code = 1
    sys.stdout.flush()
    if code:
        sys.exit(code)
