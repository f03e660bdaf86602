"""gsis.line_integral, gsis.tomo, gsis.gas against analytic truth, the CLI and bad input."""

import json

import numpy as np
import pytest

import gsis
from conftest import pn_rms


def gaussian(h=120, w=160, amp=1e-3, sigma=12.0):
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rho = amp * np.exp(-((u - w / 2) ** 2 + (v - h / 2) ** 2) / (2 * sigma**2))
    # grad rho* = -c w_ray (docs/dataset.md section 2), analytically.
    gu, gv = -(u - w / 2) / sigma**2 * rho, -(v - h / 2) / sigma**2 * rho
    return rho, gu, gv


def test_line_integral_of_analytic_gaussian():
    c = 1e-3
    rho, gu, gv = gaussian()
    w_ray = np.stack([-gu / c, -gv / c], -1)
    got = gsis.line_integral(w_ray, c)
    assert got.dtype == np.float32 and got.shape == rho.shape
    # Second-order differences on sigma = 12 px: measured 1e-4 of the peak.
    assert pn_rms(got, rho) < 5e-4
    assert abs(got.max() / rho.max() - 1) < 2e-3


def test_line_integral_identical_to_cli_integrate(example, cli, tmp_path):
    twr = np.load(example / "truth/frame_0001/cam0/displacement_ray.npy")
    cli("integrate", example / "truth/frame_0001/cam0/displacement_ray.npy", "--ray", "--rig",
        example / "rig.toml", "--camera", "cam0", "--out", tmp_path / "rho.npy")
    c = gsis.camera_c_kg_m2(example / "rig.toml", "cam0")
    assert np.array_equal(gsis.line_integral(twr, c), np.load(tmp_path / "rho.npy"))


def test_cli_integrate_of_truth_w_matches_truth_rho(example, cli, tmp_path):
    """`gsis integrate` of the independent implementation's w gives its rho* (within 0.5 %)."""
    cli("integrate", example / "truth/frame_0001/cam0/displacement.npy", "--rig", example / "rig.toml",
        "--camera", "cam0", "--out", tmp_path / "rho.npy")
    truth = np.load(example / "truth/frame_0001/cam0/line_integral.npy")
    assert pn_rms(np.load(tmp_path / "rho.npy"), truth) < 0.005


def test_line_integral_bad_input():
    rho, gu, gv = gaussian(40, 50)
    w = np.stack([gu, gv], -1).astype(np.float32)
    with pytest.raises(gsis.GsisError, match=r"\(H, W, 2\)"):
        gsis.line_integral(w[..., :1], 1e-3)
    with pytest.raises(gsis.GsisError, match="positive Poisson constant"):
        gsis.line_integral(w, -1.0)
    bad = w.copy()
    bad[5, 7, 0] = np.nan
    with pytest.raises(gsis.GsisError, match="row 5, column 7"):
        gsis.line_integral(bad, 1e-3)
    assert np.isfinite(gsis.line_integral(bad, 1e-3, mask_nan=True)).all()
    with pytest.raises(gsis.GsisError, match="boundary"):
        gsis.line_integral(w, 1e-3, boundary="zero")
    with pytest.raises(TypeError, match="float32 or float64"):
        gsis.line_integral(w.astype(np.int64), 1e-3)


def disc_sinogram(angles, radius_mm=10.0, value=0.6, bins=101, pixel_mm=0.4):
    """Exact projections of a uniform disc: 2 a sqrt(R^2 - t^2), mm -> m."""
    t = (np.arange(bins) - (bins - 1) / 2) * pixel_mm
    p = np.where(np.abs(t) < radius_mm, 2 * value * np.sqrt(np.clip(radius_mm**2 - t**2, 0, None)) * 1e-3, 0)
    return np.tile(p, (len(angles), 1)).astype(np.float32)


def test_tomo_of_an_exactly_projected_disc():
    angles = np.arange(18) * 10.0
    sl = gsis.tomo(disc_sinogram(angles), angles, 0.4, diameter_mm=30.0, n=75)
    assert sl.shape == (75, 75) and sl.dtype == np.float32
    x = (np.arange(75) - 37) * 0.4
    r = np.hypot(*np.meshgrid(x, x))
    # Measured: inner mean 0.6002, nothing outside.
    assert abs(sl[r < 8].mean() / 0.6 - 1) < 0.01
    assert np.abs(sl[r > 12]).max() < 0.01


def test_tomo_identical_to_cli(cli, tmp_path):
    angles = [40.0, 60.0, 80.0, 100.0, 120.0, 140.0]
    sino = disc_sinogram(angles)
    np.save(tmp_path / "s.npy", sino)
    for method in ["tv", "sart", "fbp"]:
        cli("tomo", tmp_path / "s.npy", "--angles-deg", ",".join(map(str, angles)), "--pixel-mm", "0.4",
            "--diameter-mm", "30", "--method", method, "--out", tmp_path / "o.npy")
        got = gsis.tomo(sino, angles, 0.4, method, diameter_mm=30.0)
        assert np.array_equal(got, np.load(tmp_path / "o.npy")), method


def test_tomo_bad_input():
    angles = [0.0, 60.0, 120.0]
    s = disc_sinogram(angles)
    with pytest.raises(gsis.GsisError, match="3 rows but angles_deg gives 2 angles"):
        gsis.tomo(s, angles[:2], 0.4)
    with pytest.raises(gsis.GsisError, match="2-D"):
        gsis.tomo(s[0], angles, 0.4)
    with pytest.raises(gsis.GsisError, match="pixel_mm"):
        gsis.tomo(s, angles, -1)
    bad = s.copy()
    bad[1, 3] = np.inf
    with pytest.raises(gsis.GsisError, match="row 1, bin 3"):
        gsis.tomo(bad, angles, 0.4)
    with pytest.raises(gsis.GsisError, match="unknown tomography method"):
        gsis.tomo(s, angles, 0.4, "art")
    with pytest.raises(gsis.GsisError, match="not a number of degrees"):
        gsis.tomo(s, [0.0, float("nan"), 1.0], 0.4)


def test_gas_identical_to_cli_and_table_1(cli):
    for co2 in [0.0, 0.5, 0.7, 1.0]:
        out = json.loads(cli("gas", "--temperature-c", "22", "--pressure-pa", "96800", "--rh", "0.56",
                             "--co2", str(co2)))
        assert gsis.gas(22, 96800, 0.56, co2=co2) == out
    # The paper's Table 1 (docs/dataset.md section 2): 1.436, 1.556, 1.736 kg/m³.
    for co2, rho in [(0.5, 1.436), (0.7, 1.556), (1.0, 1.736)]:
        assert round(gsis.gas(22.0, 96800.0, 0.56, co2=co2)["mixture_density_kg_m3"], 3) == rho
    with pytest.raises(gsis.GsisError, match="rh 56 must be a fraction in 0..1"):
        gsis.gas(22, 96800, 56)
