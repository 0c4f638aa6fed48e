"""Which way a ring plate faces, measured from its rings in both images.

A plate's rings are circles: how each is foreshortened, and how perspective makes its near
side larger, says which way its face points. :func:`measure_plate_normal` refines the plate's
centre (3 unknowns) and the two tilt angles of its normal about the starting normal (2
unknowns) so that the projected rings fall on the rings' edges in both images, through the
camera models as they are (no rectification):

1. project each ring with the current plate pose (KVRes eq. 1) and take, at every point, the
   normal of the projected curve, pointing outwards;
2. locate the ring's edge along that normal: the largest directed step across it, signed by
   the ring's polarity (KVRes eq. 3's score of one point, ``edge_offset_px`` either side), on a
   0.05 px grid refined by a parabola;
3. minimise the point-to-tangent distances ``n_k . (p_k(x) - e_k)`` over both images by robust
   least squares (``scipy.optimize.least_squares``, soft-L1 loss), then locate the edges again
   where the rings now project, until the normal settles.

This is the paper's sub-pixel step carried from the plate's position to its facing direction.
Over the directed-edge score itself maximised in the tilt angles (``method="score"``, kept for
comparison), the least-squares form gives the standard error from the residuals, and its robust
loss lets a glint's or a cable's few points go; ``benchmarks/bench_orientation.py`` measures
both against OpenCV ellipse fits (:func:`kvres_core.detection.ellipse_normal.ellipse_normal`).

Standard error: a delete-one-arc jackknife of the linearised fit (arcs of each ring in each
image, so that errors shared along an arc count as they are), or ``C = s^2 f (J^T J)^-1``
with f = 1 + 2 sum_k rho_k for the correlation rho_k of residuals k points apart along a ring
(``jackknife=False``), plus a shared edge-model error that grows with the ring's curvature in
the image (:data:`DEFAULT_CURVATURE_PX2`, :data:`DEFAULT_SYSTEMATIC_PX`). The tilt's standard
error is its 2 x 2 block; azimuth and elevation errors follow by the chain rule.

Observability: near face-on the foreshortening changes with the square of the tilt, so the
linearised error says little; a measurement is flagged not observable when the plate is seen
within ``min_view_angle_deg`` of face-on (the mean of its two view angles), when its outer
ring is smaller than ``min_radius_px`` in either image, or when the tilt's standard error
exceeds ``max_stderr_deg``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy import ndimage, optimize

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray
from kvres_core.detection._ring_geometry import (
    Edges,
    Rings,
    locate_all,
    outward_normals,
    plate_points,
    pose,
    project,
    ring_layout,
    ring_layout_outer,
    tilt_basis,
    view_angle,
)
from kvres_core.detection.fiducials import Fiducial, plane_basis
from kvres_core.detection.template import CameraLike
from kvres_core.geometry.orientation import azimuth_elevation

__all__ = [
    "DEFAULT_CURVATURE_PX2",
    "DEFAULT_MAX_STDERR_DEG",
    "DEFAULT_MIN_RADIUS_PX",
    "DEFAULT_MIN_VIEW_ANGLE_DEG",
    "DEFAULT_SYSTEMATIC_PX",
    "PlateNormal",
    "measure_plate_normal",
]


DEFAULT_MIN_VIEW_ANGLE_DEG = 10.0
"""Below this view angle in both images the plate is too face-on for its tilt to be read."""

DEFAULT_MIN_RADIUS_PX = 4.0
"""An outer ring projecting smaller than this (either image) is too small to read a tilt from."""

DEFAULT_SYSTEMATIC_PX = 0.0
"""The constant part of an edge-location error of the ring model shared along the rings (what
blur, sampling and shading leave after the blur correction), pixels; with the part that
grows with the ring's curvature (:data:`DEFAULT_CURVATURE_PX2`) it adds ``e^2 / radius_px^2``
per tilt component to the covariance, ``e^2 = systematic_px^2 + (curvature_px2 /
radius_px)^2`` and ``radius_px`` the outer ring's mean projected radius. On the synthetic
world the curvature part alone accounts for it (see there)."""

DEFAULT_CURVATURE_PX2 = 0.55
"""The part of the shared edge-location error that grows with the ring's curvature in the
image, ``curvature_px2 / radius_px`` pixels: the step across an edge is taken
``edge_offset_px`` either side of it through a blur, so on a ring a few pixels across the
located edge depends on the ring's bend beyond what the blur correction ``sigma^2 / 2 rho``
takes out. The value is the one that makes the standard errors cover about 95 % of the errors
at both resolutions on a calibration run of ``benchmarks/bench_orientation.py`` (seed 16:
0.038 px at full resolution's 14 px outer rings, 0.076 px at half resolution's 7 px; a
constant 0.04 px had covered 94-100 % at full resolution but 57-86 % at half); the README
reports the coverage on another seed (15)."""

DEFAULT_MAX_STDERR_DEG = 2.5
"""Tilts less certain than this (half the IDD's 5-degree specification) are not observable."""

_N_PARAMS = 5


@dataclass(frozen=True, eq=False)
class PlateNormal:
    """A plate's measured face normal (rover frame) with its uncertainty.

    Attributes
    ----------
    fiducial_name : str
    ok : bool
        A normal was measured; else ``reason`` says why not.
    reason : str
    observable : bool
        ``ok`` and the tilt is observable (see the module notes); else ``observability`` says
        why not.
    observability : str
    normal_in_rover : (3,) ndarray
        Unit normal of the face (NaN when not ``ok``).
    centre_in_rover : (3,) ndarray
        The refined plate centre, metres.
    covariance_rad2 : (2, 2) ndarray
        Covariance of the normal's tilt about ``tangent_basis`` (rad^2).
    tangent_basis : (2, 3) ndarray
        Two unit vectors perpendicular to the normal; a tilt (a, b) moves the normal by
        ``a t0 + b t1`` to first order.
    stderr_rad : float
        ``sqrt(trace(C) / 2)``: the standard error of one tilt component.
    azimuth_stderr_rad, elevation_stderr_rad : float
        Standard errors of the normal's azimuth and elevation
        (:func:`kvres_core.geometry.orientation.azimuth_elevation`).
    view_angle_rad : (2,) ndarray
        Angle between the normal and the line of sight of each camera.
    radius_px : (2,) ndarray
        Mean projected radius of the outer ring in each image.
    rms_px : float
        RMS distance of the inlying edge points from the fitted rings.
    n_points, n_inliers : int
        Edge points located in both images, and those kept.
    rounds : int
        Edge locations made.
    """

    fiducial_name: str
    ok: bool
    reason: str
    observable: bool
    observability: str
    normal_in_rover: FloatArray
    centre_in_rover: FloatArray
    covariance_rad2: FloatArray
    tangent_basis: FloatArray
    stderr_rad: float
    azimuth_stderr_rad: float
    elevation_stderr_rad: float
    view_angle_rad: FloatArray
    radius_px: FloatArray
    rms_px: float
    n_points: int
    n_inliers: int
    rounds: int


def _failed(name: str, reason: str) -> PlateNormal:
    nan3, nan2 = np.full(3, np.nan), np.full(2, np.nan)
    return PlateNormal(
        fiducial_name=name,
        ok=False,
        reason=reason,
        observable=False,
        observability=reason,
        normal_in_rover=nan3,
        centre_in_rover=nan3.copy(),
        covariance_rad2=np.full((2, 2), np.nan),
        tangent_basis=np.full((2, 3), np.nan),
        stderr_rad=math.nan,
        azimuth_stderr_rad=math.nan,
        elevation_stderr_rad=math.nan,
        view_angle_rad=nan2,
        radius_px=nan2.copy(),
        rms_px=math.nan,
        n_points=0,
        n_inliers=0,
        rounds=0,
    )


def _residuals(
    x: FloatArray,
    cameras: Sequence[CameraLike],
    edges: Sequence[Edges],
    rings: Rings,
    centre0: FloatArray,
    tilt_basis: FloatArray,
    basis: FloatArray,
) -> FloatArray:
    centre, rotation = pose(x, centre0, tilt_basis)
    points = plate_points(rings, centre, rotation, basis)
    parts = []
    for camera, edge in zip(cameras, edges, strict=True):
        uv = project(camera, points[edge.valid])  # only the points whose edge was found
        parts.append(np.sum(edge.normal[edge.valid] * (uv - edge.edge_uv[edge.valid]), axis=1))
    return np.concatenate(parts)


def _numeric_jacobian(
    fun: Callable[[FloatArray], FloatArray], x: FloatArray, steps: FloatArray
) -> FloatArray:
    """Central differences, one column per parameter."""
    columns = []
    for i, h in enumerate(steps):
        dx = np.zeros_like(x)
        dx[i] = h
        columns.append((fun(x + dx) - fun(x - dx)) / (2.0 * h))
    return np.stack(columns, axis=1)


def _correlation_factor(
    residuals: FloatArray, ring_of_row: npt.NDArray[np.int64], max_lag: int
) -> float:
    """Variance inflation ``1 + 2 sum_k rho_k`` of residuals correlated along each ring.

    ``rho_k`` is the pooled correlation of residuals ``k`` apart on the same ring (same
    label), summed while positive up to ``max_lag``: neighbouring edge points share pixels
    and blur, so they do not count as independent.
    """
    total = 1.0
    scale = float(np.mean(residuals * residuals))
    if not scale > 0.0:
        return total
    for k in range(1, max_lag + 1):
        same = ring_of_row[k:] == ring_of_row[:-k]
        if np.count_nonzero(same) < 5:
            break
        rho = float(np.mean(residuals[k:][same] * residuals[:-k][same])) / scale
        if rho <= 0.0:
            break
        total += 2.0 * rho
    return total


def _jackknife_covariance(
    jac: FloatArray, residual: FloatArray, blocks: npt.NDArray[np.int64]
) -> FloatArray:
    """Delete-one-block jackknife covariance of the least-squares solution, linearised.

    Leaving block b out moves the solution by ``-(J_b^T J_b)^-1 J_b^T r_b`` (one Gauss-Newton
    step from the full solution, ``J_b``, ``r_b`` the rows kept); the spread of those moves
    over the blocks, times (B - 1) / B, is the covariance. Blocks are arcs of a ring in one
    image, so errors that are shared along an arc (lighting, dust, blur) count as they are.
    """
    labels = np.unique(blocks)
    moves = []
    for b in labels:
        keep = blocks != b
        j, r = jac[keep], residual[keep]
        moves.append(-np.linalg.lstsq(j, r, rcond=None)[0])
    m = np.array(moves)
    centred = m - m.mean(axis=0)
    return np.asarray((labels.size - 1) / labels.size * centred.T @ centred, dtype=np.float64)


@dataclass(frozen=True)
class _Limits:
    min_view_angle_deg: float
    min_radius_px: float
    max_stderr_deg: float


def _observability(
    view_angles: FloatArray, radius_px: FloatArray, stderr_rad: float, limits: _Limits
) -> str:
    if not np.all(np.isfinite(view_angles)) or float(np.mean(view_angles)) < math.radians(
        limits.min_view_angle_deg
    ):
        return (
            f"the plate is too face-on (view angles {np.degrees(view_angles).round(1).tolist()} "
            f"deg < {limits.min_view_angle_deg} deg)"
        )
    if np.nanmin(radius_px) < limits.min_radius_px:
        return (
            f"the plate is too small (outer ring {float(np.nanmin(radius_px)):.1f} px "
            f"< {limits.min_radius_px} px)"
        )
    if not stderr_rad <= math.radians(limits.max_stderr_deg):
        return (
            f"the tilt is too uncertain (standard error {math.degrees(stderr_rad):.2f} deg "
            f"> {limits.max_stderr_deg} deg)"
        )
    return ""


def _angles_jacobian(normal: FloatArray, tangent: FloatArray, h: float = 1e-6) -> FloatArray:
    """d(azimuth, elevation) / d(tilt a, b) at ``normal``, (2, 2)."""
    columns = []
    for t in tangent:
        plus = normal + h * t
        minus = normal - h * t
        az_p, el_p = azimuth_elevation(plus / np.linalg.norm(plus))
        az_m, el_m = azimuth_elevation(minus / np.linalg.norm(minus))
        d_az = (float(az_p) - float(az_m) + np.pi) % (2 * np.pi) - np.pi
        columns.append([d_az / (2 * h), (float(el_p) - float(el_m)) / (2 * h)])
    return np.array(columns).T


def _as_float_image(image: npt.ArrayLike) -> FloatArray:
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"images must have shape (H, W), got {img.shape}")
    return np.asarray(img, dtype=np.float64)


def measure_plate_normal(
    images: Sequence[npt.ArrayLike],
    cameras: Sequence[CameraLike],
    fiducial: Fiducial,
    *,
    centre_in_rover: npt.ArrayLike,
    normal_in_rover: npt.ArrayLike,
    method: Literal["edges", "score"] = "edges",
    edge_offset_px: float = 0.75,
    samples_per_px: float = 1.0,
    max_rounds: int = 4,
    tolerance_rad: float = 1e-4,
    correlation_lags: int = 8,
    jackknife: bool = True,
    systematic_px: float = DEFAULT_SYSTEMATIC_PX,
    curvature_px2: float = DEFAULT_CURVATURE_PX2,
    min_view_angle_deg: float = DEFAULT_MIN_VIEW_ANGLE_DEG,
    min_radius_px: float = DEFAULT_MIN_RADIUS_PX,
    max_stderr_deg: float = DEFAULT_MAX_STDERR_DEG,
) -> PlateNormal:
    """Measure a ring plate's face normal from its images in both cameras.

    Parameters
    ----------
    images : two (H, W) array_like
        Left and right images (any grey depth).
    cameras : two camera models
        For those images (half-resolution models for half-resolution images), used as is.
    fiducial : Fiducial
        Its rings (radii and polarities) define what is fitted.
    centre_in_rover : (3,) array_like
        Starting plate centre, metres (the triangulated detection).
    normal_in_rover : (3,) array_like
        Starting face normal (the arm model's); the fit looks for the normal near it.
    method : {"edges", "score"}
        ``edges``: robust least squares on located edge points (with standard errors);
        ``score``: the directed-edge score maximised over the same five unknowns (Nelder-Mead;
        no standard error), for comparison.
    edge_offset_px : float
        Half the step across an edge that locates it.
    samples_per_px : float
        Ring points per pixel of projected circumference (at least 16 per ring).
    max_rounds : int
        Edge locations at most (each followed by a fit).
    tolerance_rad : float
        The rounds stop once the normal moves less than this.
    correlation_lags : int
        Lags of the residuals' correlation along a ring counted in the standard error.
    jackknife : bool
        The standard error by the arcs' jackknife (default) or by the correlation factor.
    systematic_px, curvature_px2 : float
        The shared edge-model error added to the standard error, its constant part (pixels)
        and its part that grows with the ring's curvature (``curvature_px2 / radius_px``
        pixels; :data:`DEFAULT_SYSTEMATIC_PX`, :data:`DEFAULT_CURVATURE_PX2`).
    min_view_angle_deg, min_radius_px, max_stderr_deg : float
        The observability limits (module notes).

    Returns
    -------
    PlateNormal
        ``ok=False`` with a reason when the plate does not project into both images, too few
        edges are found, or the fit fails.
    """
    if len(images) != 2 or len(cameras) != 2:
        raise ValueError(
            f"images and cameras must be two each, got {len(images)} and {len(cameras)}"
        )
    if max_rounds < 1:
        raise ValueError(f"max_rounds must be at least 1, got {max_rounds!r}")
    if method not in ("edges", "score"):
        raise ValueError(f"method must be 'edges' or 'score', got {method!r}")
    if not (systematic_px >= 0.0 and curvature_px2 >= 0.0):
        raise ValueError(
            f"systematic_px and curvature_px2 must be >= 0, got {systematic_px!r} and "
            f"{curvature_px2!r}"
        )
    imgs = [_as_float_image(image) for image in images]
    centre0 = as_float_array(centre_in_rover, (3,), name="centre_in_rover")
    normal0 = as_float_array(normal_in_rover, (3,), name="normal_in_rover")
    if not np.linalg.norm(normal0) > 0.0:
        raise ValueError("normal_in_rover must be non-zero, got [0, 0, 0]")
    normal0 = normal0 / np.linalg.norm(normal0)
    limits = _Limits(min_view_angle_deg, min_radius_px, max_stderr_deg)
    basis = np.stack(plane_basis(normal0))
    rings = _sized_rings(fiducial, cameras, centre0, basis, samples_per_px)
    if rings is None:
        return _failed(fiducial.name, "the plate does not project into both images")
    if method == "score":
        return _measure_by_score(imgs, cameras, fiducial, rings, centre0, normal0, basis, limits)
    return _measure_by_edges(
        imgs, cameras, fiducial, rings, centre0, normal0, basis, limits,
        edge_offset_px=edge_offset_px, max_rounds=max_rounds, tolerance_rad=tolerance_rad,
        max_lag=correlation_lags, jackknife=jackknife,
        systematic_px=(systematic_px, curvature_px2),
    )  # fmt: skip


def _sized_rings(
    fiducial: Fiducial,
    cameras: Sequence[CameraLike],
    centre: FloatArray,
    basis: FloatArray,
    samples_per_px: float,
) -> Rings | None:
    """Ring points enough for the larger of the two images' projected circumferences."""
    coarse = ring_layout(fiducial, [16] * len(fiducial.rings))
    points = plate_points(coarse, centre, np.eye(3), basis)
    counts = np.full(len(fiducial.rings), 16)
    for camera in cameras:
        with np.errstate(invalid="ignore", divide="ignore"):
            uv, distance = camera.project(points)
        uv = np.asarray(uv, dtype=np.float64)
        if not (np.all(np.isfinite(uv)) and np.all(np.asarray(distance) > 0.0)):
            return None
        for j in range(len(fiducial.rings)):
            ring = uv[coarse.ring_index == j]
            length = float(np.sum(np.linalg.norm(ring - np.roll(ring, 1, axis=0), axis=1)))
            counts[j] = max(counts[j], math.ceil(samples_per_px * length))
    return ring_layout(fiducial, [int(n) for n in np.clip(counts, 16, 2048)])


def _systematic_rad2(
    cameras: Sequence[CameraLike],
    rings: Rings,
    centre: FloatArray,
    normal: FloatArray,
    systematic_px: tuple[float, float],
) -> FloatArray:
    """The covariance (2, 2) a shared edge error adds to the tilt: ``systematic_px`` is its
    constant part (px) and the one over the ring's radius (px²), :data:`DEFAULT_SYSTEMATIC_PX`.
    """
    constant, curvature = systematic_px
    if not (constant > 0.0 or curvature > 0.0):
        return np.zeros((2, 2))
    outer = plate_points(ring_layout_outer(rings), centre, np.eye(3), tilt_basis(normal))
    radii = [
        float(np.mean(np.linalg.norm(project(c, outer) - project(c, centre), axis=1)))
        for c in cameras
    ]
    radius = float(np.mean(radii))
    if not radius > 0.0:
        return np.full((2, 2), np.inf)
    edge_px2 = constant**2 + (curvature / radius) ** 2
    return edge_px2 / radius**2 * np.eye(2)


def _finish(
    fiducial: Fiducial,
    cameras: Sequence[CameraLike],
    rings: Rings,
    centre: FloatArray,
    normal: FloatArray,
    covariance: FloatArray,
    tangent: FloatArray,
    stats: tuple[float, int, int, int],
    limits: _Limits,
) -> PlateNormal:
    view = np.array([view_angle(camera, centre, normal) for camera in cameras])
    radius = np.zeros(2)
    outer = plate_points(ring_layout_outer(rings), centre, np.eye(3), tilt_basis(normal))
    for c, camera in enumerate(cameras):
        uv = project(camera, outer)
        radius[c] = float(np.mean(np.linalg.norm(uv - project(camera, centre), axis=1)))
    stderr = math.sqrt(max(float(np.trace(covariance)) / 2.0, 0.0))
    if np.all(np.isfinite(covariance)):
        j = _angles_jacobian(normal, tangent)
        angles = j @ covariance @ j.T
        az_se, el_se = (math.sqrt(max(float(v), 0.0)) for v in np.diag(angles))
    else:
        stderr, az_se, el_se = math.nan, math.nan, math.nan
    why = _observability(view, radius, stderr, limits)
    rms, n_points, n_inliers, rounds = stats
    return PlateNormal(
        fiducial_name=fiducial.name,
        ok=True,
        reason="",
        observable=not why,
        observability=why,
        normal_in_rover=normal,
        centre_in_rover=centre,
        covariance_rad2=covariance,
        tangent_basis=tangent,
        stderr_rad=stderr,
        azimuth_stderr_rad=az_se,
        elevation_stderr_rad=el_se,
        view_angle_rad=view,
        radius_px=radius,
        rms_px=rms,
        n_points=n_points,
        n_inliers=n_inliers,
        rounds=rounds,
    )


def _measure_by_edges(
    images: Sequence[FloatArray],
    cameras: Sequence[CameraLike],
    fiducial: Fiducial,
    rings: Rings,
    centre0: FloatArray,
    normal0: FloatArray,
    basis: FloatArray,
    limits: _Limits,
    *,
    edge_offset_px: float,
    max_rounds: int,
    tolerance_rad: float,
    max_lag: int,
    jackknife: bool,
    systematic_px: tuple[float, float],
) -> PlateNormal:
    tilt = tilt_basis(normal0)
    x = np.zeros(_N_PARAMS)
    edges: list[Edges] = []
    rounds = 0
    for rounds in range(1, max_rounds + 1):  # noqa: B007 - the count is reported
        centre, rotation = pose(x, centre0, tilt)
        edges = locate_all(images, cameras, rings, centre, rotation, basis, edge_offset_px)
        n_valid = sum(int(np.count_nonzero(e.valid)) for e in edges)
        if n_valid < 4 * _N_PARAMS or any(np.count_nonzero(e.valid) < 8 for e in edges):
            return _failed(fiducial.name, f"too few ring edges were found ({n_valid})")
        args = (cameras, edges, rings, centre0, tilt, basis)
        fit = optimize.least_squares(
            _residuals, x, args=args, loss="soft_l1", f_scale=0.3, x_scale=[1, 1, 1, 0.02, 0.02]
        )
        if not fit.success or not np.all(np.isfinite(fit.x)):
            return _failed(fiducial.name, f"the fit did not converge ({fit.message})")
        moved = math.hypot(fit.x[3] - x[3], fit.x[4] - x[4])
        x = np.asarray(fit.x, dtype=np.float64)
        if moved < tolerance_rad:
            break
    centre, rotation = pose(x, centre0, tilt)
    normal = rotation @ normal0
    tangent = np.stack([rotation @ tilt[0], rotation @ tilt[1]])
    args = (cameras, edges, rings, centre0, tilt, basis)
    residual = _residuals(x, *args)
    scale = 1.4826 * float(np.median(np.abs(residual - np.median(residual))))
    inlier = np.abs(residual) <= max(3.0 * scale, 1e-6)
    n_in = int(np.count_nonzero(inlier))
    if n_in <= 2 * _N_PARAMS:
        return _failed(fiducial.name, f"too few ring edges fit the rings ({n_in})")
    jac = _numeric_jacobian(
        lambda v: _residuals(v, *args), x, np.array([1e-3, 1e-3, 1e-3, 1e-5, 1e-5])
    )[inlier]
    variance = float(np.sum(residual[inlier] ** 2)) / (n_in - _N_PARAMS)
    labels = np.concatenate([rings.ring_index[e.valid] + 100 * c for c, e in enumerate(edges)])[
        inlier
    ]
    factor = _correlation_factor(residual[inlier], labels, max_lag=max_lag)
    normal_matrix = jac.T @ jac
    if np.linalg.cond(normal_matrix) > 1e14:
        covariance = np.full((2, 2), np.inf)
    else:
        full = variance * factor * np.linalg.inv(normal_matrix)
        arcs = np.concatenate([(rings.arc[e.valid] + 1000 * c) for c, e in enumerate(edges)])[
            inlier
        ]
        jack = _jackknife_covariance(jac, residual[inlier], arcs)
        covariance = jack[3:, 3:] if jackknife else full[3:, 3:]
        covariance = covariance + _systematic_rad2(cameras, rings, centre, normal, systematic_px)
    rms = math.sqrt(float(np.mean(residual[inlier] ** 2)))
    n_points = int(residual.size)
    return _finish(
        fiducial, cameras, rings, centre, normal, covariance, tangent,
        (rms, n_points, n_in, rounds), limits,
    )  # fmt: skip


def _measure_by_score(
    images: Sequence[FloatArray],
    cameras: Sequence[CameraLike],
    fiducial: Fiducial,
    rings: Rings,
    centre0: FloatArray,
    normal0: FloatArray,
    basis: FloatArray,
    limits: _Limits,
    *,
    edge_offset_px: float = 1.0,
) -> PlateNormal:
    tilt = tilt_basis(normal0)
    contrast = [max(float(np.percentile(img, 95) - np.percentile(img, 5)), 1e-9) for img in images]

    def negative_score(x: FloatArray) -> float:
        centre, rotation = pose(x, centre0, tilt)
        points = plate_points(rings, centre, rotation, basis)
        total = 0.0
        for image, camera, scale in zip(images, cameras, contrast, strict=True):
            uv = project(camera, points)
            normal = outward_normals(uv, rings, project(camera, centre))
            inside = uv - edge_offset_px * normal
            outside = uv + edge_offset_px * normal
            both = np.concatenate([inside, outside])
            values = ndimage.map_coordinates(
                image, np.stack([both[:, 1], both[:, 0]]), order=1, mode="nearest"
            )
            n = uv.shape[0]
            total += float(rings.polarity @ (values[:n] - values[n:])) / (n * scale)
        return -total

    start = np.zeros(_N_PARAMS)
    simplex = np.vstack([start, np.diag([0.3, 0.3, 0.3, 0.02, 0.02])])
    fit = optimize.minimize(
        negative_score,
        start,
        method="Nelder-Mead",
        options={"initial_simplex": simplex, "xatol": 1e-5, "fatol": 1e-7, "maxiter": 2000},
    )
    centre, rotation = pose(np.asarray(fit.x, dtype=np.float64), centre0, tilt)
    normal = rotation @ normal0
    tangent = np.stack([rotation @ tilt[0], rotation @ tilt[1]])
    nan = np.full((2, 2), np.nan)
    return _finish(
        fiducial, cameras, rings, centre, normal, nan, tangent,
        (math.nan, int(rings.offsets_m.shape[0]), 0, int(fit.nit)), limits,
    )  # fmt: skip
