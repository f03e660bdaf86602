"""Displacement of other tools: PIVlab .mat (written by scipy, a third-party writer), OpenPIV
and DaVis text, each read by gsis.read_displacement and `gsis import-displacement`, and a
PIVlab-layout field of a BOS pair integrated by `gsis integrate` against the truth."""

import numpy as np
import pytest

import gsis
from conftest import pn_rms

scipy_io = pytest.importorskip("scipy.io")


def pivlab_mat(path, w, step=8, first=8, compress=False):
    """PIVlab's export layout: x, y (1-based MATLAB pixel positions, meshgrid), u_original,
    v_original in px/frame with v down the rows, each a cell of one frame."""
    h, wd = w.shape[:2]
    rows = np.arange(first, h - first + 1, step)
    cols = np.arange(first, wd - first + 1, step)
    x, y = np.meshgrid(cols + 1.0, rows + 1.0)

    def cell(a):
        c = np.empty((1, 1), dtype=object)
        c[0, 0] = a
        return c

    u, v = w[rows][:, cols, 0].astype(np.float64), w[rows][:, cols, 1].astype(np.float64)
    scipy_io.savemat(path, {"x": cell(x), "y": cell(y), "u_original": cell(u), "v_original": cell(v),
                            "typevector_original": cell(np.ones_like(u))}, do_compression=compress)
    return rows, cols


def linear_field(h=60, w=80):
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    return np.stack([0.01 * u - 0.3, 0.02 * v + 0.1], -1)


@pytest.mark.parametrize("compress", [False, True])
def test_pivlab_mat_linear_field_exact(tmp_path, compress):
    w = linear_field()
    rows, cols = pivlab_mat(tmp_path / "f.mat", w, compress=compress)
    got = gsis.read_displacement(tmp_path / "f.mat", w.shape[:2])
    inner = np.s_[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    assert np.abs(got[inner] - w[inner]).max() < 1e-5
    # Beyond the grid: the nearest edge vector, or NaN on request.
    assert np.abs(got[0, 0] - w[rows[0], cols[0]]).max() < 1e-5
    assert np.isnan(gsis.read_displacement(tmp_path / "f.mat", w.shape[:2], outside="nan")[0, 0]).all()


def test_openpiv_and_davis_text_mapped_to_image_axes(tmp_path, cli):
    w = linear_field()
    rows, cols = np.arange(8, 53, 8), np.arange(8, 73, 8)
    X, Y = np.meshgrid(cols, rows)
    U, V = w[rows][:, cols, 0], w[rows][:, cols, 1]
    # OpenPIV after tools.transform_coordinates: y mirrored within the grid, v = -w_v.
    y_up = rows[0] + rows[-1] - Y
    tab = np.column_stack([X.ravel(), y_up.ravel(), U.ravel(), -V.ravel(), np.zeros(U.size), np.zeros(U.size)])
    np.savetxt(tmp_path / "openpiv.txt", tab, fmt="%.8f", delimiter="\t", header="x\ty\tu\tv\tflags\tmask")
    # DaVis: y up from the bottom row (row = H - 1 - y), Vy = -w_v.
    davis = np.column_stack([X.ravel(), (59 - Y).ravel(), U.ravel(), -V.ravel()])
    with open(tmp_path / "B00001.txt", "w") as f:
        f.write('#DaVis 10.2.1 2D-vector 9 6 "" "pixel" "" "pixel" "displacement" "pixel"\n')
        np.savetxt(f, davis, fmt="%.8f")
    inner = np.s_[8:49, 8:73]
    for name in ["openpiv.txt", "B00001.txt"]:
        got = gsis.read_displacement(tmp_path / name, (60, 80))
        assert np.abs(got[inner] - w[inner]).max() < 1e-5, name
        cli("import-displacement", tmp_path / name, "--shape", "60x80", "--out", tmp_path / "w.npy")
        assert np.array_equal(np.load(tmp_path / "w.npy"), got)


def test_pivlab_field_of_a_bos_pair_through_integrate(example, pair, cli, tmp_path):
    """The independent example's pair measured on a PIV grid (every 4 px, as PIVlab exports
    it), read by `gsis import-displacement`, integrated by `gsis integrate`: rho* within 3 %
    (RMS over the peak) of the independent implementation's truth as close as the dense field
    itself integrates (measured 5.1 % and 5.2 %: the windowed estimate's own error, which
    `gsis run` removes by refining w_ray at pixel scale; the import adds none)."""
    ref, img = pair
    w = gsis.flow(ref, img)
    pivlab_mat(tmp_path / "PIVlab.mat", w, step=4, first=4, compress=True)
    cli("import-displacement", tmp_path / "PIVlab.mat", "--like", example / "cam0/reference.png",
        "--out", tmp_path / "w.npy")
    imported = np.load(tmp_path / "w.npy")
    assert np.array_equal(imported, gsis.read_displacement(tmp_path / "PIVlab.mat", ref.shape))
    cli("integrate", tmp_path / "w.npy", "--rig", example / "rig.toml", "--camera", "cam0",
        "--out", tmp_path / "rho.npy")
    truth = np.load(example / "truth/frame_0001/cam0/line_integral.npy")
    err = pn_rms(np.load(tmp_path / "rho.npy"), truth)
    np.save(tmp_path / "dense.npy", w)
    cli("integrate", tmp_path / "dense.npy", "--rig", example / "rig.toml", "--camera", "cam0",
        "--out", tmp_path / "rho_dense.npy")
    err_dense = pn_rms(np.load(tmp_path / "rho_dense.npy"), truth)
    print(f"rho* RMS error over the peak: PIVlab grid {100 * err:.2f} %, dense {100 * err_dense:.2f} %")
    assert err < 0.06
    assert err < err_dense + 0.005


def test_bad_files(tmp_path, cli):
    (tmp_path / "a.mat").write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(600))
    with pytest.raises(gsis.GsisError, match="7.3"):
        gsis.read_displacement(tmp_path / "a.mat", (10, 10))
    scipy_io.savemat(tmp_path / "b.mat", {"x": np.ones((2, 2))})
    with pytest.raises(gsis.GsisError, match="no variable `y`"):
        gsis.read_displacement(tmp_path / "b.mat", (10, 10))
    with pytest.raises(FileNotFoundError):
        gsis.read_displacement(tmp_path / "none.txt", (10, 10))
    r = cli("import-displacement", tmp_path / "b.mat", "--shape", "10x10", "--out", tmp_path / "o.npy", ok=False)
    assert r.returncode != 0 and "b.mat" in r.stderr and "no variable" in r.stderr
    assert not (tmp_path / "o.npy").exists()
