"""gsis.run(..., displacement=DIR) against `gsis run --displacement DIR`, its bad input, and the
ParaView files read back by VTK (an independent reader): the `.vti` point arrays with units in
their names and the `.pvd` time series of a stream."""

import shutil

import numpy as np
import pytest

import gsis
from conftest import load_json


def without_timing(s):
    s = dict(s)
    s.pop("timing_s", None)
    s.pop("cpu_s", None)
    s.pop("started_at", None)
    return s


@pytest.fixture(scope="module")
def image_run(example, cli, tmp_path_factory):
    """The example run from its images without the pixel-scale refinement (which a run from
    displacement fields cannot do): its OUT holds the per-frame fields."""
    out = tmp_path_factory.mktemp("img") / "out"
    cli("run", example, "--out", out, "--refine", "none", "--no-pictures", "--quiet")
    return out


def test_run_from_displacement_identical_to_cli(example, image_run, cli, tmp_path):
    with pytest.warns(gsis.GsisWarning, match="displacement fields read from"):
        summary = gsis.run(example, tmp_path / "py", pictures=False, displacement=image_run)
    cli("run", example, "--displacement", image_run, "--out", tmp_path / "cli", "--no-pictures", "--quiet")
    assert without_timing(summary) == without_timing(load_json(tmp_path / "cli/summary.json"))
    res = gsis.Result(tmp_path / "py")
    assert np.array_equal(res.volume(), np.load(tmp_path / "cli/frame_0001/delta_density.npy"))
    # The fields were already aligned: written back as they were read.
    for cam in ["cam0", "cam5"]:
        assert np.array_equal(res.displacement("frame_0001", cam),
                              np.load(image_run / "frame_0001" / cam / "displacement.npy"))
    # The figures follow the image run's (tests/displacement.rs bounds the difference).
    img = load_json(image_run / "summary.json")
    for a, b in zip(summary["frames"][0]["beams"], img["frames"][0]["beams"]):
        assert abs(a["path_length_mm"] / b["path_length_mm"] - 1) < 1e-4


def test_run_from_displacement_bad_input(example, image_run, tmp_path):
    with pytest.raises(gsis.GsisError, match="not a folder"):
        gsis.run(example, tmp_path / "o", displacement=tmp_path / "none")
    with pytest.raises(gsis.GsisError, match="do not apply"):
        gsis.run(example, tmp_path / "o", displacement=image_run, refine="full")
    bad = tmp_path / "w"
    shutil.copytree(image_run / "frame_0001", bad / "frame_0001")
    np.save(bad / "frame_0001/cam2/displacement.npy", np.zeros((10, 10, 2), np.float32))
    with pytest.raises(gsis.GsisError, match=r"cam2/displacement\.npy.*shape \[10, 10, 2\]"):
        gsis.run(example, tmp_path / "o", displacement=bad)
    (bad / "frame_0001/cam4/displacement.npy").unlink()
    with pytest.raises(gsis.GsisError, match=r"cam4/displacement\.npy.*missing"):
        gsis.run(example, tmp_path / "o", displacement=bad)
    assert not (tmp_path / "o").exists()


def test_vti_and_pvd_read_back_by_vtk(example, cli, tmp_path):
    pv = pytest.importorskip("pyvista")
    # Two frames (the second a copy of the first) streamed: OUT/density.pvd lists both.
    ds = tmp_path / "ds"
    shutil.copytree(example, ds, ignore=shutil.ignore_patterns("truth", "gsis-out"))
    for cam in sorted(p for p in ds.iterdir() if p.is_dir() and p.name.startswith("cam")):
        shutil.copy(cam / "frame_0001.png", cam / "frame_0002.png")
    out = tmp_path / "out"
    cli("run", ds, "--out", out, "--stream", "--refine", "none", "--no-pictures", "--quiet")
    summary = load_json(out / "summary.json")
    rho0 = summary["ambient"]["density_kg_m3"]
    g = summary["grid"]
    reader = pv.get_reader(str(out / "density.pvd"))
    assert list(reader.time_values) == [0.0, 1.0]
    for step, frame in enumerate(["frame_0001", "frame_0002"]):
        reader.set_active_time_value(float(step))
        block = reader.read()
        vol = block[0] if isinstance(block, pv.MultiBlock) else block
        assert {"density_kg_m3", "delta_density_kg_m3", "density", "delta_density"} <= set(vol.array_names)
        want = np.load(out / frame / "delta_density.npy")
        assert vol.dimensions == (g["n"], g["n"], g["nz"])
        # VTK's point order (x fastest) is the C order of (nz, ny, nx).
        got = np.asarray(vol.point_data["delta_density_kg_m3"]).reshape(want.shape)
        assert np.array_equal(got, want)
        assert np.array_equal(np.asarray(vol.point_data["delta_density"]).reshape(want.shape), want)
        rho = np.asarray(vol.point_data["density_kg_m3"]).reshape(want.shape)
        assert np.abs(rho - rho0 - want).max() < 1e-5
        assert np.allclose(vol.spacing, (g["voxel_mm"], g["voxel_mm"], g["dz_mm"]))
        assert np.isclose(vol.origin[2], g["z0_mm"])


def test_no_copy_where_a_view_serves(pair, image_run):
    """Outputs are the library's buffers handed to NumPy (not owned by NumPy, no copy), and
    Result's arrays are memory-mapped from the .npy files."""
    ref, img = pair
    w = gsis.flow(ref, img)
    assert not w.flags.owndata and w.base is not None and not isinstance(w.base, np.ndarray)
    assert w.dtype == np.float32 and w.flags.c_contiguous
    res = gsis.Result(image_run)
    for a in [res.volume(), res.line_integral("frame_0001", "cam0"), res.displacement("frame_0001", "cam0")]:
        assert isinstance(a, np.memmap)


def test_run_from_pivlab_fields_of_the_bos_images(example, image_run, tmp_path):
    """Every camera's pair of the example measured on a PIV grid (every 4 px) and stored in
    PIVlab's .mat layout (test_interop.pivlab_mat), one file per camera as DIR/<camera>/
    <frame>.mat, run through `gsis.run(displacement=DIR)`: the beams of the dense-field run
    (`--refine none`) within 1 %, what resampling the 4-px grid back to every pixel may cost
    (measured: path length 0.03 %, column density 0.12 %)."""
    pytest.importorskip("scipy.io")
    from test_interop import pivlab_mat

    d = tmp_path / "piv"
    cams = sorted(p.name for p in example.iterdir() if p.is_dir() and p.name.startswith("cam"))
    for cam in cams:
        ref = gsis.read_image(example / cam / "reference.png")
        img = gsis.read_image(example / cam / "frame_0001.png")
        (d / cam).mkdir(parents=True)
        pivlab_mat(d / cam / "frame_0001.mat", gsis.flow(ref, img), step=4, first=4)
    # The dataset needs no frame image: rig.toml and the references only.
    ds = tmp_path / "ds"
    ds.mkdir()
    shutil.copy(example / "rig.toml", ds / "rig.toml")
    for cam in cams:
        (ds / cam).mkdir()
        shutil.copy(example / cam / "reference.png", ds / cam / "reference.png")
    with pytest.warns(gsis.GsisWarning, match="stored images' pixels"):
        summary = gsis.run(ds, tmp_path / "out", pictures=False, displacement=d)
    dense = load_json(image_run / "summary.json")
    for a, b in zip(summary["frames"][0]["beams"], dense["frames"][0]["beams"]):
        assert abs(a["path_length_mm"] / b["path_length_mm"] - 1) < 0.01
        assert abs(a["column_density_kg_m2"] / b["column_density_kg_m2"] - 1) < 0.01
