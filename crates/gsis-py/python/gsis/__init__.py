"""gsis: tomographic background-oriented schlieren (BOS) from a ring of cameras to the 3D
density of a gas plume, the absorption path length of remote-emission-sensing laser beams.

NumPy in, NumPy out. Inputs are float32 or float64 arrays (float32 is used as a view without a
copy, whatever its strides; float64 is converted to float32 once, the library's type); outputs
are float32 arrays. Conventions are those of the data contract (docs/dataset.md): images are (H, W)
with row index v (down) and column index u (along +Z); displacements are (H, W, 2) in pixels,
``[..., 0] = w_u`` and ``[..., 1] = w_v``, and the content at q of the reference is found at
``q + w(q)`` in the flow image. Errors are :class:`GsisError` (a ``ValueError``) with the
command line's messages, :class:`TypeError` for a wrong dtype, ``FileNotFoundError`` for a
missing file. The GIL is released while the library computes, so threads run in parallel.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional, Sequence, Union

from . import _gsis
from ._gsis import GsisError, GsisWarning

if TYPE_CHECKING:
    # NumPy is imported where arrays are made (by the extension on its first array, by
    # Result's readers): `import gsis; gsis.run(...)` in a script then does not pay NumPy's
    # import, a tenth of a one-frame run (BENCHMARKS.md, Python package).
    import numpy as np

__version__ = _gsis.__version__

PathLike = Union[str, "os.PathLike[str]"]

__all__ = [
    "GsisError",
    "GsisWarning",
    "Result",
    "camera_c_kg_m2",
    "flow",
    "gas",
    "line_integral",
    "ray_displacement",
    "read_displacement",
    "read_image",
    "run",
    "simulate",
    "tomo",
]


def flow(reference: np.ndarray, image: np.ndarray, method: str = "farneback", **params: Any) -> np.ndarray:
    """Measured displacement w of one image pair, as ``gsis flow REFERENCE FLOW --out W.npy``.

    reference, image: (H, W) luminance of the background without and with the plume, any
        scale (the pair is normalised with the reference's mean and deviation), at least 16x16.
    method: ``"farneback"`` (default, tuned for BOS) or ``"dic"`` (multi-pass correlation).
    params (Farneback only, the CLI's options, defaults as there): ``pyr_scale`` (scale between
        pyramid levels), ``levels``, ``winsize`` (px, odd), ``iterations``, ``poly_n`` (px),
        ``poly_sigma`` (px), ``box_window`` (bool), ``opencv`` (bool: OpenCV's algorithm).

    Returns float32 (H, W, 2): w in pixels, content at q of ``reference`` found at q + w(q) in
    ``image``.
    """
    return _gsis.flow(reference, image, method, **params)


def ray_displacement(
    reference: np.ndarray, image: np.ndarray, method: str = "farneback", refine: bool = True, **params: Any
) -> np.ndarray:
    """Ray displacement w_ray, the field ``gsis run`` integrates (``gsis flow --ray-out``).

    ``image(p) = reference(p - w_ray(p))``: w inverted onto the flow image's grid, then refined
    at pixel scale on the image equation (``refine=False``: inverted only, ``--no-refine``).
    Arguments as :func:`flow`. Returns float32 (H, W, 2), pixels.
    """
    return _gsis.ray_displacement(reference, image, method, refine=refine, **params)


def line_integral(
    w_ray: np.ndarray,
    c_kg_m2: float,
    *,
    boundary: str = "auto",
    binning: int = 1,
    zero_level: str = "edge_rows",
    mask_nan: bool = False,
) -> np.ndarray:
    """Line-integrated density rho* (kg/m²) from the ray displacement: solves the Poisson
    equation ``grad rho* = -c * w_ray`` (docs/dataset.md section 2, paper eq. 3 / B11).

    w_ray: float (H, W, 2), pixels. c_kg_m2: the camera's Poisson constant
        ``c = pitch * s * n0 / (K * G)`` in kg/m² (:func:`camera_c_kg_m2` reads it off a rig).
    boundary: ``"auto"`` (default: rho* = 0 on plume-free first/last rows, else measured flux),
        ``"measured_flux"``, ``"dirichlet_rows"``, ``"paper"`` (rows 0, zero side flux).
    binning: bin w_ray by this factor before the solve (1..16). zero_level: where rho* = 0 when
        the data fix it only up to a constant: ``"edge_rows"``, ``"border"``, ``"mean"``.
    mask_nan: leave non-finite pixels out of the solve (filled harmonically) instead of raising.

    Returns float32 (H, W), kg/m².
    """
    return _gsis.line_integral(
        w_ray, float(c_kg_m2), boundary=boundary, binning=binning, zero_level=zero_level, mask_nan=mask_nan
    )


def tomo(
    sinogram: np.ndarray,
    angles_deg: Sequence[float],
    pixel_mm: float,
    method: str = "tv",
    diameter_mm: Optional[float] = None,
    n: Optional[int] = None,
) -> np.ndarray:
    """One cross-section from a sinogram, as ``gsis tomo``.

    sinogram: (cameras, bins) of rho* in kg/m²; row k is seen from ``angles_deg[k]`` (theta as
        in rig.toml: t = -X sin(theta) + Y cos(theta)), bin j at t = (j - (bins-1)/2) * pixel_mm.
    method: ``"tv"`` (default), ``"sart"``, ``"paper"``, ``"fbp"``, ``"abel"``.
    diameter_mm: disc of the reconstruction, mm (default bins * pixel_mm); n: voxels per side
        (default round(diameter_mm / pixel_mm)); voxel size diameter_mm / n.

    Returns float32 (n, n) of delta rho in kg/m³, index [iy, ix], 0 outside the disc.
    """
    return _gsis.tomo(
        sinogram, [float(a) for a in angles_deg], float(pixel_mm), method, diameter_mm=diameter_mm, n=n
    )


def gas(temperature_c: float, pressure_pa: float, rh: float, co2: float = 0.0, wavelength_nm: float = 550.0) -> dict:
    """Gas physics of ``gsis gas``: densities (kg/m³), ambient refractive index and
    Gladstone-Dale constants (m³/kg) of humid air at ``temperature_c`` (°C),
    ``pressure_pa`` (Pa) and relative humidity ``rh`` (fraction 0..1), with a CO2 volume
    fraction ``co2`` (0..1) mixed in, at vacuum wavelength ``wavelength_nm`` (nm)."""
    return _gsis.gas(float(temperature_c), float(pressure_pa), float(rh), float(co2), float(wavelength_nm))


def read_image(path: PathLike) -> np.ndarray:
    """An image file (PNG, TIFF, JPEG; grey or RGB) as the command line reads it: float32 (H, W)
    luminance in the file's counts."""
    return _gsis.read_image(os.fspath(path))


def camera_c_kg_m2(rig: PathLike, camera: str) -> float:
    """The Poisson constant c (kg/m²) of the camera named ``camera`` in rig.toml ``rig``, with
    the rig's ambient state, wavelength and plume Gladstone-Dale constant."""
    return _gsis.camera_c_kg_m2(os.fspath(rig), camera)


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
) -> np.ndarray:
    """A displacement field of another tool on the (H, W) image grid in the contract's
    convention, as ``gsis import-displacement``.

    source: ``"pivlab"`` (``.mat`` levels 5/7 with ``x``, ``y``, ``u_original``, ``v_original``;
        7.3/HDF5 is refused), ``"openpiv"`` (text ``x y u v [flags mask]``), ``"davis"`` (text
        ``x y Vx Vy``); default from the extension and the first lines.
    y_axis: ``"down"`` (PIVlab: image rows, v down), ``"up"`` (DaVis: y up from the bottom row,
        row = H - 1 - y, w_v = -v), ``"up-grid"`` (OpenPIV after transform_coordinates: y
        mirrored within the grid, w_v = -v); default the source's.
    index_base: index of the first pixel in the file's positions (PIVlab 1, others 0).
    position_scale / vector_scale: pixels per file unit of position / of displacement.
    frame: which frame of a multi-frame PIVlab file. outside: ``"nearest"`` (edge vector) or
        ``"nan"`` for pixels beyond the vector grid.

    Returns float32 (H, W, 2): w in pixels, bilinear between vectors (NaN where invalid).
    """
    h, w = (int(x) for x in shape)
    return _gsis.read_displacement(
        os.fspath(path),
        (h, w),
        source=source,
        frame=frame,
        y_axis=y_axis,
        index_base=index_base,
        position_scale=float(position_scale),
        vector_scale=float(vector_scale),
        pivlab_vectors=pivlab_vectors,
        outside=outside,
    )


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
) -> dict:
    """Write a synthetic dataset (images, rig.toml, truth/) as ``gsis simulate SCENE --out OUT``.

    scene: a built-in scene (lab-pipe, lab-co2-50, lab-co2-70, lab-co2-100, hot-air, lab-blobs,
        road-car) or a scene TOML file. seed, frames, noise (rms, fraction of full scale), bits
        (8 or 16): overrides of the scene. misalignment=False: ``--no-misalignment``.
        force=True: replace a non-empty ``out``.

    Returns truth/truth.json as a dict (peak delta rho in kg/m³, diameter in mm, beams' path
    lengths in mm and columns in kg/m²).
    """
    return _gsis.simulate(
        os.fspath(scene) if isinstance(scene, os.PathLike) else scene,
        os.fspath(out),
        seed=seed,
        frames=frames,
        noise=noise,
        bits=bits,
        misalignment=misalignment,
        force=force,
    )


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
) -> dict:
    """The whole pipeline, as ``gsis run DATASET [--out OUT]``; returns summary.json as a dict.

    out: output folder (default DATASET/gsis-out; an earlier gsis output there is replaced, any
        other non-empty folder refused). pictures=False: ``--no-pictures``. flow_method
        (farneback | dic), tomo_method (tv | sart | paper | fbp | abel), threshold (plume mask
        level, fraction of each slice's peak, default 0.5), binning (default 1), refine
        (full | band | none), intervals (95 % intervals, ``--intervals``): as the CLI's
        options, default rig.toml's [processing].
    displacement: ``--displacement DIR``: run from displacement fields (w in pixels) instead
        of the frame images; DATASET still gives rig.toml, the references and calibration.
        DIR/<camera>/<frame>.npy (float32 (H, W, 2), as ``flow`` returns it) or .mat/.txt (as
        :func:`read_displacement` reads them), in the stored images' pixels, turned and aligned
        like the images; or DIR/<frame>/<camera>/displacement.npy (an earlier run's out,
        already aligned). NaN vectors are left out of the solve. No field corrections and no
        pixel-scale refinement (they need the images); flow_method and refine do not apply.
    Warnings of the run are issued as :class:`GsisWarning`. Read the arrays with
    :class:`Result` (``Result(out)``).
    """
    return _gsis.run(
        os.fspath(dataset),
        None if out is None else os.fspath(out),
        pictures=pictures,
        flow_method=flow_method,
        tomo_method=tomo_method,
        threshold=threshold,
        binning=binning,
        refine=refine,
        intervals=intervals,
        displacement=None if displacement is None else os.fspath(displacement),
    )


class Result:
    """The outputs of a ``gsis run`` folder (docs/dataset.md section 6) as arrays.

    ``Result(out)`` reads OUT/summary.json. ``volume(frame)`` is the delta rho volume (kg/m³,
    (nz, ny, nx), index [iz, iy, ix]), ``density(frame)`` adds the ambient density;
    ``line_integral(frame, camera)`` rho* (kg/m²) and ``displacement(frame, camera)`` w (px);
    ``beams(frame)`` the beams' figures as a list of dicts, ``beams_frame()`` every frame's
    beams as a pandas DataFrame (pandas must be installed). Arrays are memory-mapped from the
    .npy files, not copied.
    """

    def __init__(self, out: PathLike):
        self.path = Path(out)
        with open(self.path / "summary.json", encoding="utf-8") as f:
            self.summary: dict = json.load(f)

    @property
    def frames(self) -> list:
        """Names of the frames, in the summary's order."""
        return [f["frame"] for f in self.summary.get("frames", [])]

    def _frame(self, frame: Optional[str]) -> str:
        names = self.frames
        if frame is None:
            if not names:
                raise GsisError(f"{self.path}: summary.json lists no frame")
            return names[0]
        if frame not in names:
            raise GsisError(f"{self.path}: no frame {frame!r}; the run has {', '.join(names)}")
        return frame

    def volume(self, frame: Optional[str] = None) -> np.ndarray:
        """delta rho (kg/m³), float32 (nz, ny, nx) of ``frame`` (default the first)."""
        import numpy as np

        return np.load(self.path / self._frame(frame) / "delta_density.npy", mmap_mode="r")

    def density(self, frame: Optional[str] = None) -> np.ndarray:
        """rho = rho0 + delta rho (kg/m³) of ``frame``."""
        import numpy as np

        return self.volume(frame) + np.float32(self.summary["ambient"]["density_kg_m3"])

    def line_integral(self, frame: Optional[str], camera: str) -> np.ndarray:
        """rho* (kg/m²), float32 (H, W) of ``camera`` in ``frame`` (aligned frame)."""
        import numpy as np

        return np.load(self.path / self._frame(frame) / camera / "line_integral.npy", mmap_mode="r")

    def displacement(self, frame: Optional[str], camera: str) -> np.ndarray:
        """Measured w (px), float32 (H, W, 2) of ``camera`` in ``frame`` (aligned frame)."""
        import numpy as np

        return np.load(self.path / self._frame(frame) / camera / "displacement.npy", mmap_mode="r")

    def grid(self) -> dict:
        """The voxel grid: voxel_mm, n, z0_mm, dz_mm, nz."""
        return dict(self.summary["grid"])

    def beams(self, frame: Optional[str] = None) -> list:
        """The beams of ``frame`` (default the first) as dicts: path_length_mm,
        column_density_kg_m2, entry_mm, exit_mm, ... (summary.json's keys)."""
        name = self._frame(frame)
        for f in self.summary["frames"]:
            if f["frame"] == name:
                return [dict(b) for b in f.get("beams", [])]
        return []

    def beams_frame(self):
        """Every frame's beams as a pandas DataFrame (one row per frame and beam)."""
        try:
            import pandas as pd
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError("Result.beams_frame needs pandas (pip install pandas)") from e
        rows = [dict(b, frame=f["frame"]) for f in self.summary.get("frames", []) for b in f.get("beams", [])]
        return pd.DataFrame(rows)

    def __repr__(self) -> str:
        return f"gsis.Result({str(self.path)!r}: {len(self.frames)} frame(s))"
