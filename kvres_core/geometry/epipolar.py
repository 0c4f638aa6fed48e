"""Epipolar consistency over a dataset: how far each stereo detection departs from the others.

The ray gap of one triangulated fiducial (:mod:`kvres_core.geometry.stereo`) mixes two things: the
calibration of the stereo pair, and the detection. A camera that has turned by half a degree
moves every ray by about 10 mm at the arm's working range, so a limit on the raw gap either
rejects every detection after the turn or lets through wrong detections a few pixels off the
epipolar line. The calibration's part is shared by every pose: the signed gap, seen from the
images, is a smooth *field* over the image that changes only when a camera moves. A wrong
detection in one image departs from that field. This module fits the field to the neighbouring
poses of a dataset and measures each detection's departure from it, in pixels.

The field. With the rays of a pair meeting closest at p_l (left) and p_r (right), the signed
gap is g = (p_r - p_l) . n, n the unit normal d_l x d_r (its sign is fixed by the rays'
convergence, so it is the same for every point in front of the rig). The gap itself is always
n . (o_r - o_l), whatever the detections, so the field must be described by quantities a
wrong detection hardly changes: the normal n0 = unit((o_r - o_l) x d_l) of the epipolar plane
through the left ray, and the triangulated point P at range u from the right camera, seen along
d_0 = (P - o_r) / u. Move the right camera by a small translation t and rotation w about its
centre: its ray near P moves by t + u (w x d_0), and to first order the gap changes by

    dg = n0 . t + u (d_0 x n0) . w,

linear in the six numbers (t, w) with coefficients that every pair knows
(:attr:`StereoGaps.design`; the part of t along the baseline has a zero coefficient). Only the
relative motion of the two cameras matters, so this is also the field of a moved left camera
(to first order), or of both. The field is fitted robustly (scipy's ``least_squares``,
``soft_l1`` loss) in pixels: residuals are multiplied by the left image's scale at the point
(pixels per metre of displacement across the ray), so a departure reads as the distance a
detection sits off its epipolar line.

Poses in time. A camera can move during a mission (a step) or drift. Each pair's departure is
taken against two fields: one fitted to the ``window`` pairs before it in time, one to the
``window`` pairs after it, never itself; the smaller departure counts. A pose just after a step
fits the following field; a pose before it fits the preceding one; a wrong detection fits
neither. With fewer than ``min_pairs`` pairs on a side that side is not used; when neither side
has enough, all other pairs are; with fewer than ``min_pairs`` in all, the field is a constant
gap, the median of the others, and with fewer than 3, zero (the departure is the gap itself).

A detection wrong *along* its epipolar line leaves the gap as it is: this metric cannot see it
(the residual and the other metrics can).

>>> import numpy as np
>>> gaps = np.r_[np.full(30, 2e-3), 9e-3]          # 30 pairs 2 mm apart, one 9 mm
>>> design = np.c_[np.ones(31), np.zeros((31, 5))]  # a shared constant gap, nothing else
>>> out = field_departures(gaps, design=design, px_per_m=np.full(31, 300.0), order=np.arange(31))
>>> np.round(out[[0, -1]], 2).tolist()
[0.0, 2.1]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray
from kvres_core.camera import CameraModel
from kvres_core.geometry.stereo import closest_approach

__all__ = [
    "DEFAULT_MIN_PAIRS",
    "DEFAULT_NOISE_PX",
    "DEFAULT_WINDOW",
    "StereoGaps",
    "epipolar_departures",
    "field_departures",
    "stereo_gaps",
]


DEFAULT_WINDOW = 40
"""Pairs on each side (in time) that a pair's field is fitted to."""

DEFAULT_MIN_PAIRS = 12
"""Fewest pairs the full (six-parameter) field is fitted to."""

DEFAULT_NOISE_PX = 0.1
"""Scale of the robust loss: departures much larger than this count linearly, not squared.
About twice the detector's centre noise at full resolution (0.03-0.06 px)."""

_PROBE_M = 1e-3
"""Length of the displacement projected to find the image scale across a ray."""


@dataclass(frozen=True, eq=False)
class StereoGaps:
    """Signed ray gaps of stereo pairs (see the module docstring), shapes (M,).

    Attributes
    ----------
    signed_gap_m : (M,) ndarray
        (p_r - p_l) . n, metres; NaN where the rays give no point.
    range_m : (M,) ndarray
        Distance along the left ray to its closest point.
    px_per_m : (M,) ndarray
        Left image pixels per metre of displacement along n at that point.
    design : (M, 6) ndarray
        d(signed gap) / d(t, w): [n0, u (d_0 x n0)], the first-order change of each gap with a
        translation t (metres) and rotation w (radians) of the right camera about its centre.
    """

    signed_gap_m: FloatArray
    range_m: FloatArray
    px_per_m: FloatArray
    design: FloatArray


def stereo_gaps(
    left: CameraModel, right: CameraModel, uv_left: npt.ArrayLike, uv_right: npt.ArrayLike
) -> StereoGaps:
    """Signed gaps, ranges and image scales of stereo image points.

    Parameters
    ----------
    left, right : CameraModel
        The pair, in a common frame.
    uv_left, uv_right : (M, 2) array_like
        (sample, line) image points, pixels; NaN marks a missing point.
    """
    q_l = as_float_array(uv_left, ("N", 2), name="uv_left", finite=False)
    q_r = as_float_array(uv_right, ("N", 2), name="uv_right", finite=False)
    if q_l.shape != q_r.shape:
        raise ValueError(
            f"uv_left and uv_right must have the same shape (M, 2), got {q_l.shape} and {q_r.shape}"
        )
    o_l, d_l = left.unproject(q_l)
    o_r, d_r = right.unproject(q_r)
    with np.errstate(divide="ignore", invalid="ignore"):
        d_l = d_l / np.linalg.norm(d_l, axis=-1, keepdims=True)
        d_r = d_r / np.linalg.norm(d_r, axis=-1, keepdims=True)
        approach = closest_approach(o_l, d_l, o_r, d_r)
        s_l, s_r, middle = approach.s_left, approach.s_right, approach.midpoint
        n = np.cross(d_l, d_r)
        n = n / np.linalg.norm(n, axis=-1, keepdims=True)
        p_l = o_l + s_l[:, None] * d_l
        p_r = o_r + s_r[:, None] * d_r
        gap = np.sum((p_r - p_l) * n, axis=-1)
        uv_a, _ = left.project(middle - 0.5 * _PROBE_M * n)
        uv_b, _ = left.project(middle + 0.5 * _PROBE_M * n)
        px_per_m = np.linalg.norm(uv_b - uv_a, axis=-1) / _PROBE_M
        n0 = np.cross(o_r - o_l, d_l)
        n0 = n0 / np.linalg.norm(n0, axis=-1, keepdims=True)
        design = np.concatenate([n0, np.cross(middle - o_r, n0)], axis=-1)
    bad = ~(np.isfinite(gap) & (s_l > 0) & (s_r > 0) & np.isfinite(px_per_m))
    gap = np.where(bad, np.nan, gap)
    return StereoGaps(
        signed_gap_m=np.asarray(gap, dtype=np.float64),
        range_m=np.asarray(np.where(bad, np.nan, s_l), dtype=np.float64),
        px_per_m=np.asarray(np.where(bad, np.nan, px_per_m), dtype=np.float64),
        design=np.asarray(np.where(bad[:, None], np.nan, design), dtype=np.float64),
    )


def _fit(
    gap: FloatArray,
    design: FloatArray,
    px_per_m: FloatArray,
    noise_px: float,
    max_nfev: int,
) -> FloatArray:
    """Robust parameters of the field (in metres and radians) for the rows given."""
    a = design * px_per_m[:, None]
    b = gap * px_per_m
    start, *_ = np.linalg.lstsq(a, b, rcond=None)

    def residuals(p: FloatArray) -> FloatArray:
        return np.asarray(a @ p - b, dtype=np.float64)

    def jacobian(p: FloatArray) -> FloatArray:
        return a

    fit = least_squares(
        residuals,
        start,
        jac=jacobian,
        loss="soft_l1",
        f_scale=noise_px,
        max_nfev=max_nfev,
    )
    return np.asarray(fit.x, dtype=np.float64)


def field_departures(
    signed_gap_m: npt.ArrayLike,
    *,
    design: npt.ArrayLike,
    px_per_m: npt.ArrayLike,
    order: npt.ArrayLike,
    window: int = DEFAULT_WINDOW,
    min_pairs: int = DEFAULT_MIN_PAIRS,
    noise_px: float = DEFAULT_NOISE_PX,
    max_nfev: int = 50,
) -> FloatArray:
    """Each pair's departure (px) from the epipolar field of its neighbours in time.

    Parameters
    ----------
    signed_gap_m, px_per_m : (M,) array_like
    design : (M, 6) array_like
        As in :class:`StereoGaps`; NaN rows get a NaN departure and are used by no fit.
    order : (M,) array_like
        Time of each pair (sol, or anything that sorts them); ties keep the input order.
    window, min_pairs : int
        Pairs on each side fitted; fewest pairs for the six-parameter field (see the module
        docstring).
    noise_px : float
        Scale of the robust loss.
    max_nfev : int
        Bound on each robust fit's evaluations.

    Returns
    -------
    (M,) ndarray
        |departure| in pixels of the left image.
    """
    gap = as_float_array(signed_gap_m, ("N",), name="signed_gap_m", finite=False)
    m = gap.shape[0]
    motion = as_float_array(design, (m, 6), name="design", finite=False)
    scale = as_float_array(px_per_m, (m,), name="px_per_m", finite=False)
    when = as_float_array(order, (m,), name="order", finite=False)
    if window < 1 or min_pairs < 7:
        raise ValueError(f"window must be >= 1 and min_pairs >= 7, got {window!r}, {min_pairs!r}")
    if not noise_px > 0:
        raise ValueError(f"noise_px must be positive, got {noise_px!r}")
    usable = np.isfinite(gap) & np.isfinite(scale) & np.all(np.isfinite(motion), axis=1)
    idx = np.flatnonzero(usable)
    idx = idx[np.argsort(np.nan_to_num(when[idx], nan=np.inf), kind="stable")]
    out = np.full(m, np.nan)
    if idx.size == 0:
        return out

    def departure(row: int, rows: npt.NDArray[np.intp]) -> float:
        predicted = 0.0
        if rows.size >= min_pairs:
            params = _fit(gap[rows], motion[rows], scale[rows], noise_px, max_nfev)
            predicted = float(motion[row] @ params)
        elif rows.size >= 3:
            predicted = float(np.median(gap[rows]))
        return float(abs(gap[row] - predicted) * scale[row])

    for k, row in enumerate(idx):
        before, after = idx[max(0, k - window) : k], idx[k + 1 : k + 1 + window]
        sides = [s for s in (before, after) if s.size >= min_pairs]
        if not sides:
            sides = [np.delete(idx, k)]
        out[row] = min(departure(int(row), s) for s in sides)
    return out


def epipolar_departures(
    left: CameraModel,
    right: CameraModel,
    uv_left: npt.ArrayLike,
    uv_right: npt.ArrayLike,
    order: npt.ArrayLike,
    *,
    window: int = DEFAULT_WINDOW,
    min_pairs: int = DEFAULT_MIN_PAIRS,
    noise_px: float = DEFAULT_NOISE_PX,
) -> FloatArray:
    """:func:`stereo_gaps` then :func:`field_departures`: the departure (px) of each pair.

    Parameters
    ----------
    left, right : CameraModel
        One stereo pair (one model set, one resolution) for every row.
    uv_left, uv_right : (M, 2) array_like
        Detected image points (NaN where missing).
    order : (M,) array_like
        Time of each pair, e.g. the pose's sol.

    Returns
    -------
    (M,) ndarray
        NaN where the pair gives no point.
    """
    gaps = stereo_gaps(left, right, uv_left, uv_right)
    return field_departures(
        gaps.signed_gap_m,
        design=gaps.design,
        px_per_m=gaps.px_per_m,
        order=order,
        window=window,
        min_pairs=min_pairs,
        noise_px=noise_px,
    )
