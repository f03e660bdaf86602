#!/usr/bin/env python3
"""Opens gsis's .vti, .vtp and .stl with VTK (the peer reader, from PyPI) and checks them.

Usage: python3 bench/volume/check_vti.py   (from the repository root)
Creates a venv (VENV, default /tmp/gsis-bench-volume-venv) with vtk and numpy, has gsis write
the independent truth volume of data/lab-pipe-independent and its half-peak iso-surface, then
reads them back with VTK's own XML/STL readers and compares with the .npy and gsis's figures.
"""
import json, os, subprocess, sys, tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
VENV = os.environ.get("VENV", "/tmp/gsis-bench-volume-venv")

if sys.prefix != VENV:
    if not os.path.exists(os.path.join(VENV, "bin", "python")):
        subprocess.check_call([sys.executable, "-m", "venv", VENV])
        subprocess.check_call([os.path.join(VENV, "bin", "pip"), "install", "-q", "vtk", "numpy"])
    os.execv(os.path.join(VENV, "bin", "python"), [os.path.join(VENV, "bin", "python")] + sys.argv)

import numpy as np
import vtk
from vtk.util.numpy_support import vtk_to_numpy

out = tempfile.mkdtemp(prefix="gsis-check-vti-")
subprocess.check_call(
    ["cargo", "test", "-q", "-p", "gsis", "--lib", "volume::tests::write_samples_for_peer_check",
     "--", "--ignored"], cwd=ROOT, env=dict(os.environ, GSIS_VOLUME_OUT=out))

rows, ok = [], True
def row(what, gsis, peer, good):
    global ok
    ok &= bool(good)
    rows.append((what, str(gsis), str(peer), "ok" if good else "MISMATCH"))

truth = np.load(os.path.join(ROOT, "data/lab-pipe-independent/truth/frame_0001/delta_density.npy"))
rho0 = 1.1359226030811518
r = vtk.vtkXMLImageDataReader(); r.SetFileName(os.path.join(out, "density.vti")); r.Update()
img = r.GetOutput()
row("vtk version", "-", vtk.vtkVersion.GetVTKVersion(), True)
row("dimensions (x,y,z)", (120, 120, 21), img.GetDimensions(), img.GetDimensions() == (120, 120, 21))
row("extent", (0, 119, 0, 119, 0, 20), img.GetExtent(), img.GetExtent() == (0, 119, 0, 119, 0, 20))
row("origin mm", (-29.75, -29.75, -10.0), img.GetOrigin(), np.allclose(img.GetOrigin(), (-29.75, -29.75, -10.0)))
row("spacing mm", (0.5, 0.5, 1.0), img.GetSpacing(), np.allclose(img.GetSpacing(), (0.5, 0.5, 1.0)))
pd = img.GetPointData()
names = sorted(pd.GetArrayName(i) for i in range(pd.GetNumberOfArrays()))
want = ["delta_density", "delta_density_kg_m3", "density", "density_kg_m3"]
row("point arrays", want, names, names == want)
d = vtk_to_numpy(pd.GetArray("delta_density_kg_m3")).reshape(21, 120, 120)
rho = vtk_to_numpy(pd.GetArray("density_kg_m3")).reshape(21, 120, 120)
# The contract's names are the same arrays (one copy of the bytes in the file).
row("contract names = unit names", True, True,
    np.array_equal(vtk_to_numpy(pd.GetArray("delta_density")).reshape(21, 120, 120), d)
    and np.array_equal(vtk_to_numpy(pd.GetArray("density")).reshape(21, 120, 120), rho))
row("max |delta - npy|", 0, float(np.abs(d - truth).max()), np.array_equal(d, truth))
row("max |rho - rho0 - npy|", "<1e-6", float(np.abs(rho - rho0 - truth).max()), np.abs(rho - rho0 - truth).max() < 1e-6)
# World position of a voxel via VTK's own geometry: the pipe's centre voxel column.
pid = img.FindPoint(0.25, -0.25, 0.0)
ijk = np.unravel_index(pid, (21, 120, 120))
row("FindPoint(0.25,-0.25,0) -> [iz,iy,ix]", (10, 59, 60), tuple(int(x) for x in ijk), tuple(ijk) == (10, 59, 60))

mesh = json.load(open(os.path.join(out, "mesh.json")))
p = vtk.vtkXMLPolyDataReader(); p.SetFileName(os.path.join(out, "iso.vtp")); p.Update()
poly = p.GetOutput()
row("vtp points", mesh["vertices"], poly.GetNumberOfPoints(), poly.GetNumberOfPoints() == mesh["vertices"])
row("vtp triangles", mesh["triangles"], poly.GetNumberOfCells(), poly.GetNumberOfCells() == mesh["triangles"])
mp = vtk.vtkMassProperties(); mp.SetInputData(poly); mp.Update()
row("vtp volume mm3 (vtkMassProperties)", round(mesh["volume_mm3"], 2), round(mp.GetVolume(), 2),
    abs(mp.GetVolume() - mesh["volume_mm3"]) < 1e-3 * mesh["volume_mm3"])
row("vtp area mm2 (vtkMassProperties)", round(mesh["area_mm2"], 2), round(mp.GetSurfaceArea(), 2),
    abs(mp.GetSurfaceArea() - mesh["area_mm2"]) < 1e-3 * mesh["area_mm2"])
fe = vtk.vtkFeatureEdges(); fe.SetInputData(poly); fe.BoundaryEdgesOn(); fe.NonManifoldEdgesOn()
fe.FeatureEdgesOff(); fe.ManifoldEdgesOff(); fe.Update()
row("open + non-manifold edges", 0, fe.GetOutput().GetNumberOfCells(), fe.GetOutput().GetNumberOfCells() == 0)
# Outward normals: the normals array against VTK's own consistent outward orientation.
nrm = vtk_to_numpy(poly.GetPointData().GetArray("Normals"))
pts = vtk_to_numpy(poly.GetPoints().GetData())
radial = pts[:, :2] / np.maximum(np.linalg.norm(pts[:, :2], axis=1, keepdims=True), 1e-9)
side = np.abs(pts[:, 2]) < 9.0
frac_out = float(np.mean(np.sum(nrm[side, :2] * radial[side], axis=1) > 0))
row("side normals pointing outward", 1.0, frac_out, frac_out == 1.0)
s = vtk.vtkSTLReader(); s.SetFileName(os.path.join(out, "iso.stl")); s.Update()
row("stl triangles", mesh["triangles"], s.GetOutput().GetNumberOfCells(), s.GetOutput().GetNumberOfCells() == mesh["triangles"])
mp2 = vtk.vtkMassProperties(); mp2.SetInputData(s.GetOutput()); mp2.Update()
row("stl volume mm3", round(mesh["volume_mm3"], 2), round(mp2.GetVolume(), 2),
    abs(mp2.GetVolume() - mesh["volume_mm3"]) < 1e-3 * mesh["volume_mm3"])

w = [max(len(r[i]) for r in rows + [("check", "gsis", "VTK", "")]) for i in range(4)]
print(f"{'check':<{w[0]}}  {'gsis':<{w[1]}}  {'VTK':<{w[2]}}  result")
for r_ in rows:
    print(f"{r_[0]:<{w[0]}}  {r_[1]:<{w[1]}}  {r_[2]:<{w[2]}}  {r_[3]}")
print("ALL OK" if ok else "SOME CHECKS FAILED")
sys.exit(0 if ok else 1)
