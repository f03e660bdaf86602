"""gsis.run / gsis.Result / gsis.simulate against `gsis run` / `gsis simulate` and the truth."""

import filecmp
import os

import numpy as np
import pytest

import gsis
from conftest import load_json


def without_timing(s):
    s = dict(s)
    s.pop("timing_s", None)
    s.pop("started_at", None)
    s.pop("cpu_s", None)
    return s


def test_run_identical_to_cli_and_within_truth(example, cli, tmp_path):
    summary = gsis.run(example, tmp_path / "py", pictures=False)
    cli("run", example, "--out", tmp_path / "cli", "--no-pictures", "--quiet")
    assert without_timing(summary) == without_timing(load_json(tmp_path / "cli/summary.json"))
    res = gsis.Result(tmp_path / "py")
    assert res.frames == ["frame_0001"]
    ref = np.load(tmp_path / "cli/frame_0001/delta_density.npy")
    vol = res.volume()
    assert np.array_equal(vol, ref)
    g = res.grid()
    assert vol.shape == (g["nz"], g["n"], g["n"])
    assert np.array_equal(res.line_integral("frame_0001", "cam2"),
                          np.load(tmp_path / "cli/frame_0001/cam2/line_integral.npy"))
    # The independent truth (tolerances of the CLI's accuracy test): path 2 %, column 3 %.
    truth = load_json(example / "truth/truth.json")
    beam, tb = res.beams()[0], truth["beams"][0]
    assert abs(beam["path_length_mm"] / tb["path_length_mm"] - 1) < 0.02
    assert abs(beam["column_density_kg_m2"] / tb["column_density_kg_m2"] - 1) < 0.03
    assert abs(float(res.density().max()) - summary["ambient"]["density_kg_m3"] - vol.max()) < 1e-5
    try:
        import pandas as pd
    except ImportError:
        return
    df = res.beams_frame()
    assert isinstance(df, pd.DataFrame) and list(df["frame"]) == ["frame_0001"]


def test_run_bad_input(example, tmp_path):
    with pytest.raises(gsis.GsisError, match="threshold"):
        gsis.run(example, tmp_path / "o", threshold=1.5)
    with pytest.raises(gsis.GsisError, match="rig.toml"):
        gsis.run(tmp_path, tmp_path / "o2")
    (tmp_path / "keep").mkdir()
    (tmp_path / "keep" / "mine.txt").write_text("not gsis's")
    with pytest.raises(gsis.GsisError):
        gsis.run(example, tmp_path / "keep", pictures=False)
    assert (tmp_path / "keep" / "mine.txt").read_text() == "not gsis's"
    with pytest.raises(TypeError):
        gsis.run(example, tmp_path / "o3", no_pictures=True)


def same_tree(a, b):
    # `.gsis-output.json` names the run that wrote a folder (command, PID, time): it differs
    # between any two runs by design, so it is left out of the comparison.
    def listing(root):
        return sorted(os.path.relpath(os.path.join(d, f), root) for d, _, fs in os.walk(root)
                      for f in fs if f != ".gsis-output.json")
    names = listing(a)
    assert names == listing(b)
    match, mismatch, errors = filecmp.cmpfiles(a, b, names, shallow=False)
    assert not mismatch and not errors, (mismatch, errors)


def test_simulate_identical_to_cli(cli, tmp_path):
    truth = gsis.simulate("lab-pipe", tmp_path / "py", seed=7)
    cli("simulate", "lab-pipe", "--out", tmp_path / "cli", "--seed", "7")
    same_tree(tmp_path / "py", tmp_path / "cli")
    assert truth == load_json(tmp_path / "cli/truth/truth.json")
    assert abs(truth["diameter_mm"] - 22.0) < 0.01
    with pytest.raises(gsis.GsisError, match="no-such-scene|unknown|not"):
        gsis.simulate("no-such-scene", tmp_path / "x")
    with pytest.raises(gsis.GsisError, match="bits 12"):
        gsis.simulate("lab-pipe", tmp_path / "y", bits=12)


def test_stream_writes_a_paraview_collection(example, cli, tmp_path):
    """`gsis run --stream` keeps OUT/density.pvd listing every finished frame's volume."""
    cli("run", example, "--stream", "--out", tmp_path / "s", "--no-pictures", "--quiet")
    text = (tmp_path / "s" / "density.pvd").read_text()
    assert 'type="Collection"' in text
    assert 'timestep="0" group="" part="0" file="frame_0001/density.vti"' in text
    assert (tmp_path / "s" / "frame_0001" / "density.vti").is_file()
