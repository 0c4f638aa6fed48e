"""Stereo triangulation: image points in two cameras -> 3D points, ray gap, reprojection error.

Each image point is back-projected to a ray. The 3D point is the midpoint of the rays' closest
approach, and the *ray gap* is their distance there: zero for consistent measurements, larger
when the two image points do not see the same 3D point (a false detection, a camera model that
moved). Optionally the point is then refined to minimise the reprojection error in both
images, a Gauss-Newton fit that uses the models' analytic Jacobians.

>>> import numpy as np
>>> from kvres_core.camera import CAHV
>>> left = CAHV(c=[0, 0, 0], a=[0, 0, 1], h=[500, 0, 320], v=[0, 500, 240])
>>> right = left.replace(c=np.array([0.1, 0.0, 0.0]), h=np.array([500.0, 0.0, 320.0]))
>>> point = np.array([[0.05, 0.02, 1.5]])
>>> result = triangulate(left, right, left.project(point)[0], right.project(point)[0])
>>> np.allclose(result.points, point), bool(result.ok[0])
(True, True)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import BoolArray, FloatArray
from kvres_core.camera import CameraModel

__all__ = [
    "ClosestApproach",
    "Triangulation",
    "closest_approach",
    "refine_points",
    "triangulate",
]


class ClosestApproach(NamedTuple):
    """Where two rays come closest (see :func:`closest_approach`); shapes (..., 3) and (...)."""

    midpoint: FloatArray
    gap_m: FloatArray
    s_left: FloatArray
    s_right: FloatArray
    sin_angle: FloatArray


@dataclass(frozen=True, eq=False)
class Triangulation:
    """Result of :func:`triangulate`, with the leading shape ``...`` of the image points.

    Attributes
    ----------
    points : (..., 3) ndarray
        Triangulated points in the cameras' frame (the rover frame for MER models), metres;
        NaN where the rays give no point (``ok`` false for a missing point or parallel rays).
    ray_gap_m : (...) ndarray
        Distance between the two rays at their closest approach, metres.
    reprojection_error_left_px, reprojection_error_right_px : (...) ndarray
        Distance in each image between the given point and the projection of ``points``.
    ok : (...) bool ndarray
        True where the point is usable.
    reason : (...) str ndarray
        Why a point is not ok ("" where it is): ``missing image point``, ``rays are parallel``,
        ``behind the left camera``, ``behind the right camera``, ``behind both cameras``,
        ``refinement did not converge``.
    refined : bool
        Whether the points were refined by reprojection (else they are the midpoints).
    iterations : int
        Gauss-Newton iterations made (0 without refinement).
    """

    points: FloatArray
    ray_gap_m: FloatArray
    reprojection_error_left_px: FloatArray
    reprojection_error_right_px: FloatArray
    ok: BoolArray
    reason: npt.NDArray[np.str_]
    refined: bool
    iterations: int


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(np.sum(a * b, axis=-1), dtype=np.float64)


def closest_approach(
    origin_left: npt.ArrayLike,
    direction_left: npt.ArrayLike,
    origin_right: npt.ArrayLike,
    direction_right: npt.ArrayLike,
) -> ClosestApproach:
    """Closest approach of two rays o + s d (s unbounded: lines, not half-lines).

    Parameters
    ----------
    origin_left, direction_left, origin_right, direction_right : (..., 3) array_like
        Ray origins and directions (directions need not be unit, only non-zero).

    Returns
    -------
    ClosestApproach
        ``midpoint`` (..., 3) of the two closest points, ``gap_m`` (...) their distance,
        ``s_left`` and ``s_right`` (...) the line parameters of the closest points (negative
        when behind the origin), ``sin_angle`` (...) the sine of the angle between the rays.
        Parallel rays give NaN midpoints and parameters.

    Notes
    -----
    With w = o_r - o_l and n = d_l x d_r, the closest points have
    s_l = ((w x d_r) . n) / |n|^2 and s_r = ((w x d_l) . n) / |n|^2.
    """
    o_l = as_float_array(origin_left, ("*", 3), name="origin_left", finite=False)
    d_l = as_float_array(direction_left, ("*", 3), name="direction_left", finite=False)
    o_r = as_float_array(origin_right, ("*", 3), name="origin_right", finite=False)
    d_r = as_float_array(direction_right, ("*", 3), name="direction_right", finite=False)
    w = o_r - o_l
    n = np.cross(d_l, d_r)
    nn = _dot(n, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        sin_angle = np.sqrt(nn / (_dot(d_l, d_l) * _dot(d_r, d_r)))
        s_l = _dot(np.cross(w, d_r), n) / nn
        s_r = _dot(np.cross(w, d_l), n) / nn
    p_l = o_l + s_l[..., None] * d_l
    p_r = o_r + s_r[..., None] * d_r
    midpoint = 0.5 * (p_l + p_r)
    gap = np.linalg.norm(p_l - p_r, axis=-1)
    return ClosestApproach(midpoint, np.asarray(gap, dtype=np.float64), s_l, s_r, sin_angle)


def _residuals(
    left: CameraModel,
    right: CameraModel,
    uv_left: FloatArray,
    uv_right: FloatArray,
    points: FloatArray,
    jacobian: bool,
) -> tuple[FloatArray, FloatArray | None]:
    """Stacked reprojection residuals (n, 4) and, when asked, their Jacobian (n, 4, 3)."""
    if jacobian:
        uv_l, _, j_l = left.project(points, jacobian=True)
        uv_r, _, j_r = right.project(points, jacobian=True)
        jac = np.concatenate([j_l, j_r], axis=-2)
    else:
        uv_l, _ = left.project(points)
        uv_r, _ = right.project(points)
        jac = None
    return np.concatenate([uv_l - uv_left, uv_r - uv_right], axis=-1), jac


def _halve_until_better(
    left: CameraModel,
    right: CameraModel,
    q_l: FloatArray,
    q_r: FloatArray,
    x: FloatArray,
    step: FloatArray,
    cost: FloatArray,
    max_halvings: int,
) -> tuple[FloatArray, BoolArray]:
    """The trial points ``x + step``, each step (in place) halved while the cost rises, up to
    ``max_halvings`` times; and which points are still worse."""
    trial = x + step
    for _ in range(max_halvings + 1):
        r_trial, _ = _residuals(left, right, q_l, q_r, trial, jacobian=False)
        cost_trial = np.sum(r_trial * r_trial, axis=-1)
        worse = ~(cost_trial <= cost)
        if not np.any(worse):
            break
        step[worse] *= 0.5
        trial[worse] = x[worse] + step[worse]
    return trial, worse


def refine_points(
    left: CameraModel,
    right: CameraModel,
    uv_left: npt.ArrayLike,
    uv_right: npt.ArrayLike,
    points: npt.ArrayLike,
    *,
    max_iterations: int = 20,
    tolerance_m: float = 1e-10,
    max_halvings: int = 10,
) -> tuple[FloatArray, BoolArray, int]:
    """Refine 3D points to minimise the squared reprojection error in both images.

    Parameters
    ----------
    left, right : CameraModel
    uv_left, uv_right : (N, 2) array_like
        Image points, pixels.
    points : (N, 3) array_like
        Starting points (the midpoints of :func:`closest_approach`), metres.
    max_iterations : int
        Gauss-Newton iterations at most.
    tolerance_m : float
        A point has converged when its step is shorter than this.
    max_halvings : int
        A step that increases the error is halved up to this many times; a point whose
        error still does not decrease keeps its position and stops.

    Returns
    -------
    points : (N, 3) ndarray
    converged : (N,) bool ndarray
        False for points that were still moving after ``max_iterations``, or whose
        projection or Jacobian was not finite.
    iterations : int
        Iterations made (the largest over the points).

    Notes
    -----
    Minimises |uv_l(X) - uv_left|^2 + |uv_r(X) - uv_right|^2 over X, one 3-vector per point,
    all points at once. Each step solves (J^T J + mu I) dX = -J^T r with a tiny damping
    mu = 1e-12 trace(J^T J) / 3, which keeps the step defined and leaves the fixed point
    unchanged.
    """
    if max_iterations < 0:
        raise ValueError(f"max_iterations must be >= 0, got {max_iterations!r}")
    if not tolerance_m > 0.0:
        raise ValueError(f"tolerance_m must be positive, got {tolerance_m!r}")
    x = as_float_array(points, ("N", 3), name="points", finite=False).copy()
    q_l = as_float_array(uv_left, (x.shape[0], 2), name="uv_left", finite=False)
    q_r = as_float_array(uv_right, (x.shape[0], 2), name="uv_right", finite=False)
    active = np.all(np.isfinite(x), axis=-1) & np.all(np.isfinite(q_l) & np.isfinite(q_r), axis=-1)
    converged = np.zeros(x.shape[0], dtype=bool)
    iterations = 0
    while iterations < max_iterations and np.any(active):
        iterations += 1
        idx = np.flatnonzero(active)
        r, jac = _residuals(left, right, q_l[idx], q_r[idx], x[idx], jacobian=True)
        if jac is None:  # pragma: no cover - asked for above
            raise RuntimeError("Jacobian was not computed")
        finite = np.all(np.isfinite(r), axis=-1) & np.all(np.isfinite(jac), axis=(-2, -1))
        active[idx[~finite]] = False
        idx, r, jac = idx[finite], r[finite], jac[finite]
        if idx.size == 0:
            break
        jt = np.swapaxes(jac, -1, -2)
        normal = jt @ jac
        mu = 1e-12 * np.trace(normal, axis1=-2, axis2=-1) / 3.0 + np.finfo(float).tiny
        normal = normal + mu[:, None, None] * np.eye(3)
        step = -np.linalg.solve(normal, (jt @ r[..., None]))[..., 0]
        cost = np.sum(r * r, axis=-1)
        trial, worse = _halve_until_better(
            left, right, q_l[idx], q_r[idx], x[idx], step, cost, max_halvings
        )
        x[idx[~worse]] = trial[~worse]
        done = worse | (np.linalg.norm(step, axis=-1) < tolerance_m)
        converged[idx[done]] = True
        active[idx[done]] = False
    return x, converged, iterations


def _refine_in_place(
    left: CameraModel,
    right: CameraModel,
    q_l: FloatArray,
    q_r: FloatArray,
    points: FloatArray,
    reason: npt.NDArray[np.object_],
    rays: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    max_iterations: int,
    tolerance_m: float,
) -> int:
    """Refine the points with no ``reason`` yet (:func:`refine_points`), in place, and give a
    reason to those that did not converge or moved behind a camera; the iterations made."""
    o_l, d_l, o_r, d_r = rays
    usable = reason == ""
    refined, converged, iterations = refine_points(
        left,
        right,
        q_l[usable],
        q_r[usable],
        points[usable],
        max_iterations=max_iterations,
        tolerance_m=tolerance_m,
    )
    points[usable] = refined
    idx = np.flatnonzero(usable)
    reason[idx[~converged]] = "refinement did not converge"
    # The refined point must still lie in front of both cameras.
    s_l = _dot(refined - o_l[usable], d_l[usable])
    s_r = _dot(refined - o_r[usable], d_r[usable])
    for where, text in (
        (~(s_l > 0) & ~(s_r > 0), "behind both cameras"),
        (~(s_l > 0) & (s_r > 0), "behind the left camera"),
        ((s_l > 0) & ~(s_r > 0), "behind the right camera"),
    ):
        reason[idx[where & converged]] = text
    return iterations


def triangulate(
    left: CameraModel,
    right: CameraModel,
    uv_left: npt.ArrayLike,
    uv_right: npt.ArrayLike,
    *,
    refine: bool = False,
    max_iterations: int = 20,
    tolerance_m: float = 1e-10,
    min_ray_angle_rad: float = 1e-6,
) -> Triangulation:
    """Triangulate image points seen by a stereo pair.

    Parameters
    ----------
    left, right : CameraModel
        The two cameras, in a common frame (the rover frame for MER models).
    uv_left, uv_right : (..., 2) array_like
        (sample, line) image points, pixels; same shape. NaN marks a missing point.
    refine : bool
        Refine the midpoints by minimising the reprojection error in both images.
    max_iterations, tolerance_m : int, float
        Limits of the refinement (see :func:`refine_points`).
    min_ray_angle_rad : float
        Rays closer to parallel than this angle give no point (``rays are parallel``).

    Returns
    -------
    Triangulation

    Notes
    -----
    A point is "behind" a camera when its closest-approach parameter on that camera's ray is
    not positive. The ray gap is that of the rays, also after refinement.
    """
    q_l = as_float_array(uv_left, ("*", 2), name="uv_left", finite=False)
    q_r = as_float_array(uv_right, ("*", 2), name="uv_right", finite=False)
    if q_l.shape != q_r.shape:
        raise ValueError(
            f"uv_left and uv_right must have the same shape (..., 2), got {q_l.shape} "
            f"and {q_r.shape}"
        )
    if not (np.isfinite(min_ray_angle_rad) and min_ray_angle_rad >= 0.0):
        raise ValueError(f"min_ray_angle_rad must be >= 0, got {min_ray_angle_rad!r}")
    lead = q_l.shape[:-1]
    q_l, q_r = q_l.reshape(-1, 2), q_r.reshape(-1, 2)
    n = q_l.shape[0]
    reason = np.full(n, "", dtype=object)

    o_l, d_l = left.unproject(q_l)
    o_r, d_r = right.unproject(q_r)
    rays_finite = np.all(np.isfinite(np.concatenate([o_l, d_l, o_r, d_r], axis=-1)), axis=-1)
    missing = ~(np.all(np.isfinite(q_l) & np.isfinite(q_r), axis=-1) & rays_finite)
    reason[missing] = "missing image point"
    approach = closest_approach(o_l, d_l, o_r, d_r)
    with np.errstate(invalid="ignore"):
        parallel = ~missing & ~(approach.sin_angle >= np.sin(min_ray_angle_rad))
        behind_l = ~missing & ~parallel & ~(approach.s_left > 0.0)
        behind_r = ~missing & ~parallel & ~(approach.s_right > 0.0)
    reason[parallel] = "rays are parallel"
    reason[behind_l & behind_r] = "behind both cameras"
    reason[behind_l & ~behind_r] = "behind the left camera"
    reason[behind_r & ~behind_l] = "behind the right camera"
    points = approach.midpoint.copy()
    points[missing | parallel] = np.nan
    gap = np.where(missing | parallel, np.nan, approach.gap_m)

    iterations = 0
    if refine:
        iterations = _refine_in_place(
            left, right, q_l, q_r, points, reason, (o_l, d_l, o_r, d_r), max_iterations, tolerance_m
        )

    with np.errstate(invalid="ignore"):
        uv_l, _ = left.project(points)
        uv_r, _ = right.project(points)
    err_l = np.linalg.norm(uv_l - q_l, axis=-1)
    err_r = np.linalg.norm(uv_r - q_r, axis=-1)
    ok = reason == ""
    return Triangulation(
        points=points.reshape(*lead, 3),
        ray_gap_m=np.asarray(gap, dtype=np.float64).reshape(lead),
        reprojection_error_left_px=err_l.reshape(lead),
        reprojection_error_right_px=err_r.reshape(lead),
        ok=np.asarray(ok, dtype=bool).reshape(lead),
        reason=reason.astype(str).reshape(lead),
        refined=refine,
        iterations=iterations,
    )
