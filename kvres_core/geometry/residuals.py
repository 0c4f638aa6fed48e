"""The kinematic-vision residual: where vision sees the fiducial minus where the arm says it is.

For one detection, the *vision* point is the stereo triangulation of the fiducial centre's
image positions and the *kinematic* point is the fiducial centre placed by the arm model's
forward kinematics, both in the rover frame. The residual is

    residual = vision_in_rover - kinematic_in_rover                              # (1)

its length, in millimetres, is what is reported and flagged against the positioning
specification (10 mm by default, ``spec_mm`` of dataset.json). The image-plane residual of
each camera is the detected image position minus the projection of the kinematic point
through that camera, in pixels: what a camera-model refit (HIPS) works on.

>>> import numpy as np
>>> summarize(np.array([2.0, 4.0, 12.0]), spec_mm=10.0)["frac_over_spec"]
0.3333333333333333
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray
from kvres_core.camera import CameraModel

__all__ = ["DEFAULT_SPEC_MM", "KinematicVisionResidual", "kinematic_vision_residual", "summarize"]

DEFAULT_SPEC_MM = 10.0


@dataclass(frozen=True, eq=False)
class KinematicVisionResidual:
    """Residuals of a batch of detections, with the leading shape ``...`` of the inputs.

    Attributes
    ----------
    residual_m : (..., 3) ndarray
        Vision minus kinematic point, rover frame, metres (eq. 1).
    residual_mm : (...) ndarray
        Length of ``residual_m``, millimetres.
    image_residual_left_px, image_residual_right_px : (..., 2) ndarray
        Detected image position minus the projection of the kinematic point, pixels.
    ray_gap_m : (...) ndarray
        The triangulation's ray gap, metres (NaN when not given).
    over_spec : (...) bool ndarray
        ``residual_mm > spec_mm`` (False where the residual is NaN).
    spec_mm : float
    """

    residual_m: FloatArray
    residual_mm: FloatArray
    image_residual_left_px: FloatArray
    image_residual_right_px: FloatArray
    ray_gap_m: FloatArray
    over_spec: npt.NDArray[np.bool_]
    spec_mm: float


def _check_spec(spec_mm: float) -> float:
    if isinstance(spec_mm, bool) or not (np.isfinite(spec_mm) and spec_mm > 0.0):
        raise ValueError(f"spec_mm must be a positive number of millimetres, got {spec_mm!r}")
    return float(spec_mm)


def kinematic_vision_residual(
    *,
    vision_in_rover: npt.ArrayLike,
    kinematic_in_rover: npt.ArrayLike,
    uv_left: npt.ArrayLike,
    uv_right: npt.ArrayLike,
    left: CameraModel,
    right: CameraModel,
    ray_gap_m: npt.ArrayLike | None = None,
    spec_mm: float = DEFAULT_SPEC_MM,
) -> KinematicVisionResidual:
    """Kinematic-vision residuals of detections, in 3D and in each image.

    Parameters
    ----------
    vision_in_rover : (..., 3) array_like
        Triangulated fiducial centres, rover frame, metres (NaN for failed triangulations).
    kinematic_in_rover : (..., 3) array_like
        Fiducial centres from the arm model, rover frame, metres.
    uv_left, uv_right : (..., 2) array_like
        Detected image positions of the fiducial centre, pixels (NaN when missing).
    left, right : CameraModel
        The camera models the detections were made with, at the images' resolution.
    ray_gap_m : (...) array_like, optional
        The triangulation's ray gap, carried along.
    spec_mm : float
        Residuals longer than this are flagged.

    Returns
    -------
    KinematicVisionResidual

    Notes
    -----
    NaN inputs give NaN residuals and ``over_spec`` False; no warning is raised.
    """
    spec = _check_spec(spec_mm)
    vision = as_float_array(vision_in_rover, ("*", 3), name="vision_in_rover", finite=False)
    lead = vision.shape[:-1]
    kinematic = as_float_array(
        kinematic_in_rover, (*lead, 3), name="kinematic_in_rover", finite=False
    )
    q_l = as_float_array(uv_left, (*lead, 2), name="uv_left", finite=False)
    q_r = as_float_array(uv_right, (*lead, 2), name="uv_right", finite=False)
    if ray_gap_m is None:
        gap = np.full(lead, np.nan)
    else:
        gap = as_float_array(ray_gap_m, lead, name="ray_gap_m", finite=False)

    residual_m = vision - kinematic
    residual_mm = 1000.0 * np.linalg.norm(residual_m, axis=-1)
    with np.errstate(invalid="ignore"):
        predicted_l, _ = left.project(kinematic)
        predicted_r, _ = right.project(kinematic)
        over = residual_mm > spec
    return KinematicVisionResidual(
        residual_m=residual_m,
        residual_mm=np.asarray(residual_mm, dtype=np.float64),
        image_residual_left_px=q_l - predicted_l,
        image_residual_right_px=q_r - predicted_r,
        ray_gap_m=np.array(gap, dtype=np.float64),
        over_spec=np.asarray(over, dtype=bool),
        spec_mm=spec,
    )


def summarize(residual_mm: npt.ArrayLike, spec_mm: float = DEFAULT_SPEC_MM) -> dict[str, Any]:
    """Summary statistics of residual lengths, for reports and trends.

    Parameters
    ----------
    residual_mm : array_like
        Residual lengths, millimetres, any shape; NaN entries (failed detections) are left
        out.
    spec_mm : float
        The positioning specification.

    Returns
    -------
    dict
        ``count`` (int), ``mean_mm``, ``median_mm``, ``std_mm`` (population, ddof 0),
        ``p95_mm`` (linear interpolation), ``frac_over_spec`` (share strictly above
        ``spec_mm``), as Python floats. With no finite value: count 0 and NaN for the rest,
        without a warning.
    """
    spec = _check_spec(spec_mm)
    values = np.asarray(residual_mm, dtype=np.float64).ravel()
    if np.any(np.isinf(values)) or np.any(values < 0):
        raise ValueError("residual_mm must be lengths >= 0 (or NaN for missing), got a bad value")
    values = values[np.isfinite(values)]
    if values.size == 0:
        nan = float("nan")
        return {
            "count": 0,
            "mean_mm": nan,
            "median_mm": nan,
            "std_mm": nan,
            "p95_mm": nan,
            "frac_over_spec": nan,
        }
    return {
        "count": int(values.size),
        "mean_mm": float(np.mean(values)),
        "median_mm": float(np.median(values)),
        "std_mm": float(np.std(values)),
        "p95_mm": float(np.percentile(values, 95.0)),
        "frac_over_spec": float(np.mean(values > spec)),
    }
