"""Peer iso-surfaces for the benchmark report: VTK's vtkFlyingEdges3D ("fe")
or scikit-image's marching cubes ("mc") on a NIfTI volume, as a whole script
(timed from outside, like `pss extract`), printing on stderr its own seconds
for reading and extracting (after the imports). With OUT.npy, writes the
vertices (x, y, z in world units from the volume's origin-free voxel grid).

usage: peer_surface.py fe|mc VOLUME.nii[.gz] ISO [OUT.npy]
"""
import gzip
import struct
import sys
import time

import numpy as np

TYPES = {2: np.uint8, 4: np.int16, 8: np.int32, 16: np.float32, 64: np.float64, 256: np.int8, 512: np.uint16, 768: np.uint32}


def read_nifti(path):
    """A NIfTI-1 volume as (array indexed [x, y, z], spacing)."""
    raw = (gzip.open if path.endswith(".gz") else open)(path, "rb").read()
    end = "<" if struct.unpack("<i", raw[:4])[0] == 348 else ">"
    dim = struct.unpack(end + "8h", raw[40:56])
    code = struct.unpack(end + "h", raw[70:72])[0]
    pixdim = struct.unpack(end + "8f", raw[76:108])
    offset = int(struct.unpack(end + "f", raw[108:112])[0])
    slope, inter = struct.unpack(end + "2f", raw[112:120])
    nx, ny, nz = dim[1], dim[2], max(dim[3], 1)
    data = np.frombuffer(raw, dtype=np.dtype(TYPES[code]).newbyteorder(end), count=nx * ny * nz, offset=offset)
    vol = data.reshape(nz, ny, nx).transpose(2, 1, 0).astype(np.float32)
    if slope not in (0.0, 1.0) or inter != 0.0:
        vol = vol * (slope if slope != 0.0 else 1.0) + inter
    return vol, tuple(abs(s) if s else 1.0 for s in pixdim[1:4])


def flying_edges(path, iso):
    # the modules a user who cares for start-up time imports (not all of `vtk`)
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkFiltersCore import vtkFlyingEdges3D
    from vtkmodules.vtkIOImage import vtkNIFTIImageReader

    T0[0] = time.perf_counter()
    reader = vtkNIFTIImageReader()
    reader.SetFileName(path)
    fe = vtkFlyingEdges3D()
    fe.SetInputConnection(reader.GetOutputPort())
    fe.SetValue(0, iso)
    fe.ComputeNormalsOn()
    fe.Update()
    return vtk_to_numpy(fe.GetOutput().GetPoints().GetData()).astype(np.float64)


def marching_cubes(path, iso):
    from skimage import measure

    T0[0] = time.perf_counter()
    vol, spacing = read_nifti(path)
    verts, _, _, _ = measure.marching_cubes(vol, level=iso, spacing=spacing)
    return verts.astype(np.float64)


T0 = [0.0]


def main():
    method, path, iso = sys.argv[1], sys.argv[2], float(sys.argv[3])
    verts = {"fe": flying_edges, "mc": marching_cubes}[method](path, iso)
    print(f"seconds: {time.perf_counter() - T0[0]:.6f}", file=sys.stderr)
    if len(sys.argv) > 4:
        np.save(sys.argv[4], verts)
    print(f"{method}: {len(verts)} vertices", file=sys.stderr)


if __name__ == "__main__":
    main()
