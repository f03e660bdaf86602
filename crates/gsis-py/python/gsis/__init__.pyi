"""Type stubs of gsis (see the docstrings of gsis/__init__.py for units and conventions)."""

import os
from pathlib import Path
from typing import Any, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

PathLike = Union[str, os.PathLike[str]]
FloatArray = npt.NDArray[Union[np.float32, np.float64]]

__version__: str

class GsisError(ValueError): ...
class GsisWarning(UserWarning): ...

def flow(
    reference: FloatArray,
    image: FloatArray,
    method: str = "farneback",
    *,
    pyr_scale: Optional[float] = None,
    levels: Optional[int] = None,
    winsize: Optional[int] = None,
    iterations: Optional[int] = None,
    poly_n: Optional[int] = None,
    poly_sigma: Optional[float] = None,
    box_window: bool = False,
    opencv: bool = False,
) -> npt.NDArray[np.float32]: ...
def ray_displacement(
    reference: FloatArray,
    image: FloatArray,
    method: str = "farneback",
    refine: bool = True,
    *,
    pyr_scale: Optional[float] = None,
    levels: Optional[int] = None,
    winsize: Optional[int] = None,
    iterations: Optional[int] = None,
    poly_n: Optional[int] = None,
    poly_sigma: Optional[float] = None,
    box_window: bool = False,
    opencv: bool = False,
) -> npt.NDArray[np.float32]: ...
def line_integral(
    w_ray: FloatArray,
    c_kg_m2: float,
    *,
    boundary: str = "auto",
    binning: int = 1,
    zero_level: str = "edge_rows",
    mask_nan: bool = False,
) -> npt.NDArray[np.float32]: ...
def tomo(
    sinogram: FloatArray,
    angles_deg: Sequence[float],
    pixel_mm: float,
    method: str = "tv",
    diameter_mm: Optional[float] = None,
    n: Optional[int] = None,
) -> npt.NDArray[np.float32]: ...
def gas(
    temperature_c: float, pressure_pa: float, rh: float, co2: float = 0.0, wavelength_nm: float = 550.0
) -> dict[str, float]: ...
def read_image(path: PathLike) -> npt.NDArray[np.float32]: ...
def camera_c_kg_m2(rig: PathLike, camera: str) -> float: ...
def read_displacement(
    path: PathLike,
    shape: Sequence[int],
    *,
    source: Optional[str] = None,
    frame: int = 0,
    y_axis: Optional[str] = None,
    index_base: Optional[float] = None,
    position_scale: float = 1.0,
    vector_scale: float = 1.0,
    pivlab_vectors: str = "original",
    outside: str = "nearest",
) -> npt.NDArray[np.float32]: ...
def simulate(
    scene: Union[str, PathLike],
    out: PathLike,
    *,
    seed: Optional[int] = None,
    frames: Optional[int] = None,
    noise: Optional[float] = None,
    bits: Optional[int] = None,
    misalignment: bool = True,
    force: bool = False,
) -> dict[str, Any]: ...
def run(
    dataset: PathLike,
    out: Optional[PathLike] = None,
    pictures: bool = True,
    *,
    flow_method: Optional[str] = None,
    tomo_method: Optional[str] = None,
    threshold: Optional[float] = None,
    binning: Optional[int] = None,
    refine: Optional[str] = None,
    intervals: bool = False,
    displacement: Optional[PathLike] = None,
) -> dict[str, Any]: ...

class Result:
    path: Path
    summary: dict[str, Any]
    def __init__(self, out: PathLike) -> None: ...
    @property
    def frames(self) -> list[str]: ...
    def volume(self, frame: Optional[str] = None) -> npt.NDArray[np.float32]: ...
    def density(self, frame: Optional[str] = None) -> npt.NDArray[np.float32]: ...
    def line_integral(self, frame: Optional[str], camera: str) -> npt.NDArray[np.float32]: ...
    def displacement(self, frame: Optional[str], camera: str) -> npt.NDArray[np.float32]: ...
    def grid(self) -> dict[str, Any]: ...
    def beams(self, frame: Optional[str] = None) -> list[dict[str, Any]]: ...
    def beams_frame(self) -> Any: ...
