"""Shared fixtures: the built `gsis` binary (the CLI the package is compared with) and the
independent example dataset of the repository."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
EXAMPLE = REPO / "data" / "lab-pipe-independent"


@pytest.fixture(scope="session")
def gsis_bin() -> Path:
    """The command line, built by .ci/python.sh (or GSIS_BIN); missing is a failure, not a skip."""
    p = Path(os.environ.get("GSIS_BIN", REPO / "target" / "release" / "gsis"))
    assert p.is_file(), f"{p}: build the CLI first (cargo build --release -p gsis-cli) or set GSIS_BIN"
    return p


@pytest.fixture(scope="session")
def cli(gsis_bin):
    """Runs `gsis ARGS...`, asserting success; returns stdout."""

    def run(*args, ok=True):
        r = subprocess.run([str(gsis_bin), *map(str, args)], capture_output=True, text=True)
        if ok:
            assert r.returncode == 0, f"gsis {' '.join(map(str, args))} failed:\n{r.stderr}"
            return r.stdout
        return r

    return run


@pytest.fixture(scope="session")
def example() -> Path:
    assert (EXAMPLE / "rig.toml").is_file(), f"{EXAMPLE}: the example dataset is missing"
    return EXAMPLE


@pytest.fixture(scope="session")
def pair(example):
    import gsis

    ref = gsis.read_image(example / "cam0" / "reference.png")
    img = gsis.read_image(example / "cam0" / "frame_0001.png")
    return ref, img


def load_json(path):
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def pn_rms(a, b):
    """RMS of a − b over the peak |b|."""
    return float(np.sqrt(np.mean((np.asarray(a, np.float64) - b) ** 2)) / np.abs(b).max())
