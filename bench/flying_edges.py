"""Peer baseline: read a NIfTI/NRRD volume with VTK and extract an iso-surface
with vtkFlyingEdges3D, as a whole script (timed from outside, like pss).

usage: flying_edges.py VOLUME ISO [OUT.vtp]
"""
import sys

import vtk


def main():
    path, iso = sys.argv[1], float(sys.argv[2])
    if path.endswith(".nii") or path.endswith(".nii.gz"):
        reader = vtk.vtkNIFTIImageReader()
    elif path.endswith(".nrrd") or path.endswith(".nhdr"):
        reader = vtk.vtkNrrdReader()
    else:
        sys.exit(f"{path}: unsupported by this script")
    reader.SetFileName(path)
    fe = vtk.vtkFlyingEdges3D()
    fe.SetInputConnection(reader.GetOutputPort())
    fe.SetValue(0, iso)
    fe.ComputeNormalsOn()
    fe.Update()
    out = fe.GetOutput()
    if len(sys.argv) > 3:
        w = vtk.vtkXMLPolyDataWriter()
        w.SetFileName(sys.argv[3])
        w.SetInputData(out)
        w.Write()
    print(f"flying edges: {out.GetNumberOfPoints()} points, {out.GetNumberOfCells()} triangles", file=sys.stderr)


if __name__ == "__main__":
    main()
