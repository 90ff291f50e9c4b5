"""Imports a glTF file into Blender (headless) and prints what it made.

usage: blender -b --factory-startup --python tools/blender_import.py -- FILE.glb|FILE.obj
Prints one line per object: OBJECT <type> <vertex count> <world rotation wxyz> <world extent xyz>
"""
import sys

import bpy

path = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.read_factory_settings(use_empty=True)
if path.lower().endswith(".obj"):
    bpy.ops.wm.obj_import(filepath=path)  # Blender's defaults: Y up, -Z forward
else:
    bpy.ops.import_scene.gltf(filepath=path)
bpy.context.view_layer.update()
for o in bpy.data.objects:
    d = o.data
    n = len(d.vertices) if hasattr(d, "vertices") else (len(d.points) if hasattr(d, "points") else -1)
    # world-space extent: the object's own rotation (the node's) included
    if hasattr(d, "vertices") and len(d.vertices):
        w = [o.matrix_world @ v.co for v in d.vertices]
        dims = tuple(round(max(p[a] for p in w) - min(p[a] for p in w), 4) for a in range(3))
    else:
        dims = (0.0, 0.0, 0.0)
    rot = tuple(round(x, 4) for x in o.matrix_world.to_quaternion())
    print("OBJECT", o.type, n, rot, dims)
