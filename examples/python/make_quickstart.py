"""Writes quickstart.ipynb (kept as a script so the notebook's source is reviewable)."""

import json

cells = [
    ("markdown", """# gsis quickstart: simulate, reconstruct, look, compare

Simulates the built-in `lab-pipe` scene (a 22 mm pipe of CO₂ seen by six cameras), runs the
whole pipeline from Python, shows a cross-section of Δρ and the iso-surface, and compares the
laser beam's path length with the simulator's truth. Every array is a NumPy array."""),
    ("code", """import os, tempfile
from pathlib import Path
import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import gsis

work = Path(tempfile.mkdtemp(prefix="gsis-quickstart-"))
print("gsis", gsis.__version__, "in", work)"""),
    ("code", """truth = gsis.simulate("lab-pipe", work / "dataset")
print("truth: peak Δρ %.3f kg/m³, diameter %.2f mm" % (truth["peak_delta_density_kg_m3"], truth["diameter_mm"]))"""),
    ("code", """summary = gsis.run(work / "dataset", work / "out")
res = gsis.Result(work / "out")
g = res.grid()
print(res, "grid", g)"""),
    ("code", """vol = res.volume()            # Δρ in kg/m³, (nz, ny, nx), memory-mapped
iz = vol.shape[0] // 2
half = (g["n"] - 1) / 2 * g["voxel_mm"]
fig, ax = plt.subplots(figsize=(5, 4))
im = ax.imshow(vol[iz], origin="lower", extent=[-half, half, -half, half], cmap="viridis")
ax.set_xlabel("X (mm)"); ax.set_ylabel("Y (mm)")
ax.set_title("Δρ at Z = %.1f mm" % (g["z0_mm"] + iz * g["dz_mm"]))
fig.colorbar(im, label="Δρ (kg/m³)")
fig.savefig(work / "slice.png", dpi=80)"""),
    ("markdown", """The iso-surface (`iso.vtp`, at half the peak) read with PyVista. Rendering off-screen needs
an OpenGL context (OSMesa or EGL); where the machine has none, the mesh read by PyVista is
drawn with matplotlib instead."""),
    ("code", """import pyvista as pv
mesh = pv.read(work / "out" / res.frames[0] / "iso.vtp")
print(mesh.n_points, "points,", mesh.n_cells, "triangles, bounds (mm)", np.round(mesh.bounds, 1))
import subprocess, sys
probe = subprocess.run([sys.executable, "-c",
    "import pyvista as pv; p = pv.Plotter(off_screen=True); p.add_mesh(pv.Sphere()); p.screenshot(None)"],
    capture_output=True)
if probe.returncode == 0:
    pl = pv.Plotter(off_screen=True)
    pl.add_mesh(mesh, color="tan")
    pl.screenshot(str(work / "iso.png"))
    print("rendered with PyVista")
else:
    faces = mesh.faces.reshape(-1, 4)[:, 1:]
    fig = plt.figure(figsize=(5, 4)); ax = fig.add_subplot(projection="3d")
    ax.plot_trisurf(mesh.points[:, 0], mesh.points[:, 1], mesh.points[:, 2], triangles=faces, color="tan")
    ax.set_xlabel("X (mm)"); ax.set_ylabel("Y (mm)"); ax.set_zlabel("Z (mm)")
    fig.savefig(work / "iso.png", dpi=80)
    print("no off-screen OpenGL here: drawn with matplotlib")"""),
    ("code", """for got, want in zip(res.beams(), truth["beams"]):
    err = got["path_length_mm"] / want["path_length_mm"] - 1
    print("%s: path %.2f mm (truth %.2f mm, %+.1f %%), column %.4e kg/m² (truth %.4e)" % (
        got["name"], got["path_length_mm"], want["path_length_mm"], 100 * err,
        got["column_density_kg_m2"], want["column_density_kg_m2"]))
    assert abs(err) < 0.02, "path length off by more than 2 %"
"""),
]

nb = {
    "nbformat": 4,
    "nbformat_minor": 5,
    "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
                 "language_info": {"name": "python"}},
    "cells": [],
}
for i, (kind, src) in enumerate(cells):
    cell = {"cell_type": kind, "id": f"c{i}", "metadata": {}, "source": src.splitlines(keepends=True)}
    if kind == "code":
        cell.update(outputs=[], execution_count=None)
    nb["cells"].append(cell)
with open(__file__.replace("make_quickstart.py", "quickstart.ipynb"), "w", encoding="utf-8") as f:
    json.dump(nb, f, indent=1, ensure_ascii=False)
    f.write("\n")
