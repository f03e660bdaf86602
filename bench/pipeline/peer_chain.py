"""The 3D-GSIS chain built from the peers, on a gsis dataset, stage by stage, for issue 7's
end-to-end comparison: OpenCV Farneback (the paper's flow, its parameters), scikit-image
marker alignment, SciPy DCT Poisson solve (zero-flux sides, as the paper), SciPy sinogram
sampling per slice, scikit-image SART (one iteration on the six real views, the cheapest
reasonable setting), the plume diameter at half maximum.

Geometry constants (c, s per camera) and the grid are read from a gsis summary.json of the
same dataset (constants, not computation). Prints a JSON line: per-stage seconds, total,
peak Δρ and mean diameter, so the chain is shown to produce a plume and not only a time.

Usage: peer_chain.py DATASET GSIS_SUMMARY_JSON [--threads N]
"""
import json
import math
import os
import sys
import time
import tomllib

import cv2
import numpy as np
import scipy.fft
import scipy.ndimage as ndi
from skimage.measure import label, regionprops
from skimage.transform import SimilarityTransform, iradon_sart, warp


def read_grey(path):
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SystemExit(f"{path}: unreadable")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def to8(img):
    if img.dtype == np.uint16:
        return (img.astype(np.float32) / 257.0).round().clip(0, 255).astype(np.uint8)
    return img


def marker_transform(calib_path, markers, spacing_mm, s_mm, w, h):
    """Similarity raw -> aligned from the green markers (scikit-image)."""
    bgr = cv2.imread(calib_path, cv2.IMREAD_UNCHANGED).astype(np.float64)
    b, g, r = bgr[..., 0], bgr[..., 1], bgr[..., 2]
    green = g - 0.5 * (r + b)
    mask = green > 0.5 * green.max()
    props = sorted(regionprops(label(mask), intensity_image=green), key=lambda p: p.centroid_weighted[1])
    props = sorted(props, key=lambda p: -p.area)[:markers]
    raw = np.array(sorted([(p.centroid_weighted[1], p.centroid_weighted[0]) for p in props]))
    uc, vc = (w - 1) / 2, (h - 1) / 2
    target = np.array([(uc + (i - (markers - 1) / 2) * spacing_mm / s_mm, vc) for i in range(markers)])
    if hasattr(SimilarityTransform, "from_estimate"):
        return SimilarityTransform.from_estimate(raw, target)
    t = SimilarityTransform()
    t.estimate(raw, target)
    return t


def poisson_dct(rhs):
    """Neumann 5-point Poisson by DCT-II (SciPy)."""
    hgt, wid = rhs.shape
    f = scipy.fft.dctn(rhs, type=2, norm="ortho")
    ly = 2 * np.cos(np.pi * np.arange(hgt) / hgt) - 2
    lx = 2 * np.cos(np.pi * np.arange(wid) / wid) - 2
    lam = ly[:, None] + lx[None, :]
    lam[0, 0] = 1.0
    f /= lam
    f[0, 0] = 0.0
    return scipy.fft.idctn(f, type=2, norm="ortho")


def main():
    ds, summary_path = sys.argv[1], sys.argv[2]
    threads = int(sys.argv[sys.argv.index("--threads") + 1]) if "--threads" in sys.argv else 2
    cv2.setNumThreads(threads)
    rig = tomllib.load(open(os.path.join(ds, "rig.toml"), "rb"))
    summ = json.load(open(summary_path))
    grid = summ["grid"]
    cams = summ["cameras"]
    al = rig.get("alignment")
    t = {"read": 0.0, "flow": 0.0, "align": 0.0, "poisson": 0.0, "sinogram": 0.0, "tomo": 0.0}
    t_all = time.perf_counter()
    rho_stars = []
    for k, cam in enumerate(rig["camera"]):
        name = cam["name"]
        t0 = time.perf_counter()
        ref = read_grey(os.path.join(ds, name, "reference.png"))
        frm = read_grey(os.path.join(ds, name, "frame_0001.png"))
        t["read"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        w = cv2.calcOpticalFlowFarneback(to8(ref), to8(frm), None, 0.5, 4, 31, 10, 7, 1.5,
                                         cv2.OPTFLOW_FARNEBACK_GAUSSIAN)
        t["flow"] += time.perf_counter() - t0
        hgt, wid = ref.shape
        t0 = time.perf_counter()
        calib = os.path.join(ds, "calibration", name + ".png")
        if al and os.path.exists(calib):
            tr = marker_transform(calib, al["markers"], al["marker_spacing_mm"], cams[k]["s_mm"], wid, hgt)
            inv = tr.inverse
            wu = warp(w[..., 0], inv, order=1, preserve_range=True)
            wv = warp(w[..., 1], inv, order=1, preserve_range=True)
            a, sc = tr.rotation, tr.scale
            ca, sa = math.cos(a), math.sin(a)
            w = np.stack([sc * (ca * wu - sa * wv), sc * (sa * wu + ca * wv)], axis=-1)
        t["align"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        # The paper's relation with w in place of w_ray: ∇²ρ* = −c·div w.
        c = cams[k]["c_kg_m2"]
        div = np.gradient(w[..., 0], axis=1) + np.gradient(w[..., 1], axis=0)
        rho = poisson_dct(-c * div)
        rho -= np.median(np.concatenate([rho[:2].ravel(), rho[-2:].ravel()]))
        t["poisson"] += time.perf_counter() - t0
        rho_stars.append(rho)
    n, h, nz = grid["n"], grid["voxel_mm"], grid["nz"]
    zs = grid["z0_mm"] + grid["dz_mm"] * np.arange(nz)
    tbins = (np.arange(n) - (n - 1) / 2) * h
    angles = [c["angle_deg"] for c in rig["camera"]]
    vol = np.zeros((nz, n, n), np.float32)
    for iz, z in enumerate(zs):
        t0 = time.perf_counter()
        sino = np.zeros((n, len(angles)))
        for k, rho in enumerate(rho_stars):
            hgt, wid = rho.shape
            s = cams[k]["s_mm"]
            u = (wid - 1) / 2 + z / s
            v = (hgt - 1) / 2 + tbins / s
            sino[:, k] = ndi.map_coordinates(rho, [v, np.full_like(v, u)], order=1)
        t["sinogram"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        # ρ* kg/m² over bins of h mm: Δρ = SART(ρ*)/h·1000 kg/m³.
        sl = iradon_sart(sino, theta=np.array(angles) - 90.0)
        vol[iz] = sl * 1000.0 / h
        t["tomo"] += time.perf_counter() - t0
    total = time.perf_counter() - t_all
    peak = float(vol.flat[np.abs(vol).argmax()])
    dias = []
    for sl in vol:
        p = sl.flat[np.abs(sl).argmax()]
        dias.append(2 * math.sqrt((np.sign(p) * sl >= 0.5 * abs(p)).sum() * h * h / math.pi))
    print(json.dumps({"timing_s": {k: round(v, 4) for k, v in t.items()}, "total_s": round(total, 4),
                      "peak_delta_density_kg_m3": peak, "mean_diameter_mm": float(np.mean(dias))}))


if __name__ == "__main__":
    main()
