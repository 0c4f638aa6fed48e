"""Weights W_i of the HIPS objective (eq. 1): a work volume around a target, an approach.

:func:`target_weights` emphasises the detections near a target point (static HIPS for one
work volume); :func:`approach_weights` makes the later images of an approach count more
(on-line HIPS: the fit trusts the images taken closest to the target most).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray

__all__ = ["approach_weights", "target_weights"]


def target_weights(
    points_in_rover: npt.ArrayLike,
    target_in_rover: npt.ArrayLike,
    *,
    radius_m: float = 0.1,
    floor: float = 0.0,
) -> FloatArray:
    """Weights emphasising a work volume: ``floor + exp(-|P - target|^2 / (2 radius^2))``.

    Parameters
    ----------
    points_in_rover : (N, 3) array_like
    target_in_rover : (3,) array_like
    radius_m : float
        Width of the emphasised volume, metres.
    floor : float
        Weight far from the target (0 drops those points).

    Returns
    -------
    (N,) ndarray
    """
    points = as_float_array(points_in_rover, ("N", 3), name="points_in_rover")
    target = as_float_array(target_in_rover, (3,), name="target_in_rover")
    if not (np.isfinite(radius_m) and radius_m > 0.0):
        raise ValueError(f"radius_m must be a positive number of metres, got {radius_m!r}")
    if not (np.isfinite(floor) and floor >= 0.0):
        raise ValueError(f"floor must be >= 0, got {floor!r}")
    d2 = np.sum((points - target) ** 2, axis=-1)
    return np.asarray(floor + np.exp(-0.5 * d2 / radius_m**2), dtype=np.float64)


def approach_weights(step: npt.ArrayLike, *, growth: float = 1.5) -> FloatArray:
    """On-line HIPS weights: ``growth ** (step - last step)`` along an approach.

    ``step`` (N,) numbers each image of an approach to a target (0 for the first); the last
    image has weight 1 and each earlier one ``1 / growth`` of the next, so the fit trusts the
    images taken closest to the target most.
    """
    k = as_float_array(step, ("N",), name="step")
    if not (np.isfinite(growth) and growth >= 1.0):
        raise ValueError(f"growth must be >= 1, got {growth!r}")
    if k.size == 0:
        return np.zeros(0)
    return np.asarray(growth ** (k - np.max(k)), dtype=np.float64)
