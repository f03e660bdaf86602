"""gsis.flow / gsis.ray_displacement against `gsis flow`, the independent truth, bad input."""

import threading

import numpy as np
import pytest

import gsis
from conftest import pn_rms


def test_flow_and_ray_identical_to_cli(pair, example, cli, tmp_path):
    ref, img = pair
    cli("flow", example / "cam0/reference.png", example / "cam0/frame_0001.png",
        "--out", tmp_path / "w.npy", "--ray-out", tmp_path / "wr.npy")
    w = gsis.flow(ref, img)
    assert w.dtype == np.float32 and w.shape == ref.shape + (2,)
    assert np.array_equal(w, np.load(tmp_path / "w.npy"))
    assert np.array_equal(gsis.ray_displacement(ref, img), np.load(tmp_path / "wr.npy"))


def test_flow_options_identical_to_cli(pair, example, cli, tmp_path):
    ref, img = pair
    cli("flow", example / "cam0/reference.png", example / "cam0/frame_0001.png", "--out", tmp_path / "w.npy",
        "--winsize", "21", "--levels", "2", "--ray-out", tmp_path / "wr.npy", "--no-refine")
    assert np.array_equal(gsis.flow(ref, img, winsize=21, levels=2), np.load(tmp_path / "w.npy"))
    assert np.array_equal(gsis.ray_displacement(ref, img, refine=False, winsize=21, levels=2),
                          np.load(tmp_path / "wr.npy"))
    cli("flow", example / "cam0/reference.png", example / "cam0/frame_0001.png", "--out", tmp_path / "d.npy",
        "--method", "dic")
    assert np.array_equal(gsis.flow(ref, img, method="dic"), np.load(tmp_path / "d.npy"))


def test_float64_and_strided_input_give_the_same_field(pair):
    ref, img = pair
    w = gsis.flow(ref, img)
    assert np.array_equal(gsis.flow(ref.astype(np.float64), img.astype(np.float64)), w)
    # Fortran order and a strided view are read as views (no copy) and give the same field.
    assert np.array_equal(gsis.flow(np.asfortranarray(ref), np.asfortranarray(img)), w)
    big = np.zeros((ref.shape[0], 2 * ref.shape[1]), np.float32)
    big[:, ::2] = ref
    assert np.array_equal(gsis.flow(big[:, ::2], img), w)


def test_flow_against_independent_truth(pair, example):
    ref, img = pair
    tw = np.load(example / "truth/frame_0001/cam0/displacement.npy")
    twr = np.load(example / "truth/frame_0001/cam0/displacement_ray.npy")
    # max |w| 0.65 px: w within 6 %, the refined w_ray within 2 % of it (RMS over the peak).
    assert pn_rms(gsis.flow(ref, img), tw) < 0.06
    assert pn_rms(gsis.ray_displacement(ref, img), twr) < 0.02


def test_flow_bad_input(pair):
    ref, img = pair
    with pytest.raises(TypeError, match="float32 or float64"):
        gsis.flow(ref.astype(np.uint16), img)
    with pytest.raises(TypeError, match="numpy.ndarray"):
        gsis.flow(ref.tolist(), img)
    with pytest.raises(gsis.GsisError, match="2-D"):
        gsis.flow(np.stack([ref, ref], -1), img)
    with pytest.raises(gsis.GsisError, match="one size"):
        gsis.flow(ref, img[:-1])
    bad = img.copy()
    bad[10, 10] = np.nan
    with pytest.raises(gsis.GsisError, match="non-finite"):
        gsis.flow(ref, bad)
    with pytest.raises(gsis.GsisError, match="flat"):
        gsis.flow(np.ones_like(ref), img)
    with pytest.raises(gsis.GsisError, match="not one of farneback, dic"):
        gsis.flow(ref, img, method="lucas")
    with pytest.raises(gsis.GsisError, match="Farneback options apply"):
        gsis.flow(ref, img, method="dic", winsize=9)
    with pytest.raises(TypeError):
        gsis.flow(ref, img, window=9)


def test_flow_releases_the_gil(pair):
    """A thread in gsis.flow leaves the interpreter to the main thread meanwhile."""
    ref, img = pair
    done = threading.Event()

    def work():
        gsis.flow(ref, img)
        done.set()

    t = threading.Thread(target=work)
    t.start()
    ticks = 0
    while not done.is_set():
        ticks += 1
    t.join()
    # With the GIL held for the whole estimate (~0.3-3 s) the loop would run a handful of times.
    assert ticks > 10_000, ticks
