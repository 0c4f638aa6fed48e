"""Ring geometry for the plate-normal fit: ring points, their projection, and edge location.

Private to :mod:`kvres_core.detection.plate_normal` (see its notes for the method).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from kvres_core._types import BoolArray, FloatArray
from kvres_core.detection.fiducials import Fiducial, plane_basis
from kvres_core.detection.template import CameraLike
from kvres_core.transforms import matrix_from_rotvec

__all__ = [
    "SECTORS",
    "Edges",
    "Rings",
    "blur_shift",
    "locate_all",
    "locate_edges",
    "outward_normals",
    "plate_points",
    "pose",
    "project",
    "ring_layout",
    "ring_layout_outer",
    "tilt_basis",
    "view_angle",
]


SECTORS = 8
"""Arcs per ring (the jackknife's blocks)."""

MM = 1e-3
"""Metres per millimetre: the centre's unknowns are in mm, for conditioning."""


@dataclass(frozen=True)
class Rings:
    """The plate's ring points in its own plane: offsets (M, 2) in metres, with per point the
    ring index, polarity and arc (ring index * 100 + sector), plus the index of the outer
    ring."""

    offsets_m: FloatArray
    ring_index: npt.NDArray[np.int64]
    polarity: FloatArray
    arc: npt.NDArray[np.int64]
    outer: int


@dataclass(frozen=True)
class Edges:
    """Edge points located in one image: the projected points, their outward normals, the
    found edges, and which were found."""

    uv: FloatArray
    normal: FloatArray
    edge_uv: FloatArray
    valid: BoolArray


def ring_layout(
    fiducial: Fiducial, points_per_ring: Sequence[int], sectors: int = SECTORS
) -> Rings:
    parts, index, polarity, arc = [], [], [], []
    for j, (ring, n) in enumerate(zip(fiducial.rings, points_per_ring, strict=True)):
        k = np.arange(n)
        t = 2.0 * np.pi * k / n
        parts.append(ring.radius_m * np.stack([np.cos(t), np.sin(t)], axis=1))
        index.append(np.full(n, j, dtype=np.int64))
        polarity.append(np.full(n, float(ring.polarity)))
        arc.append(100 * j + (k * sectors) // n)
    outer = int(np.argmax([ring.radius_m for ring in fiducial.rings]))
    return Rings(
        np.concatenate(parts),
        np.concatenate(index),
        np.concatenate(polarity),
        np.concatenate(arc).astype(np.int64),
        outer,
    )


def plate_points(
    rings: Rings, centre: FloatArray, rotation: FloatArray, basis: FloatArray
) -> FloatArray:
    """Ring points in the rover frame: centre + R (x u + y v), (u, v) the starting plane."""
    in_plane = rings.offsets_m @ basis
    return np.asarray(centre + in_plane @ rotation.T, dtype=np.float64)


def pose(
    x: FloatArray, centre0: FloatArray, tilt_basis: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Centre and rotation of the parameter vector (dx, dy, dz in mm; tilt a, b in rad)."""
    rotation = matrix_from_rotvec(x[3] * tilt_basis[0] + x[4] * tilt_basis[1])
    return centre0 + MM * x[:3], np.asarray(rotation, dtype=np.float64)


def project(camera: CameraLike, points: FloatArray) -> FloatArray:
    with np.errstate(invalid="ignore", divide="ignore"):
        uv, _ = camera.project(points)
    return np.asarray(uv, dtype=np.float64)


def outward_normals(uv: FloatArray, rings: Rings, centre_uv: FloatArray) -> FloatArray:
    """Unit normals of the projected ring curves, pointing away from the centre."""
    normals = np.zeros_like(uv)
    for j in np.unique(rings.ring_index):
        rows = np.flatnonzero(rings.ring_index == j)
        ring = uv[rows]
        tangent = np.roll(ring, -1, axis=0) - np.roll(ring, 1, axis=0)
        normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        flip = np.sum(normal * (ring - centre_uv), axis=1) < 0.0
        normal[flip] *= -1.0
        normals[rows] = normal
    return normals


def locate_edges(
    image: FloatArray,
    uv: FloatArray,
    normal: FloatArray,
    polarity: FloatArray,
    *,
    half_width_px: float,
    edge_offset_px: float,
    step_px: float = 0.05,
    width_span_px: float = 0.5,
) -> tuple[FloatArray, BoolArray, FloatArray]:
    """Signed offset along ``normal`` of each point's edge, whether one was found, and the
    squared width of the step's peak (its variance, were it a Gaussian).

    The step ``-polarity (I(s + e) - I(s - e))`` (bright inside for polarity +1) is sampled
    for s in [-half_width_px, half_width_px] and its peak refined by a parabola; a peak on
    the grid's end or not positive is no edge. The width is read from the profile's curvature
    over ``width_span_px`` either side of the peak: the bilinearly interpolated profile has a
    kink at every pixel boundary, so its curvature over one grid step says little of the blur
    (it read the width 2.5 to 4 times too small, and the blur correction with it, which
    left half-resolution rings, 7 px across, too round by half a degree).
    """
    s = np.arange(-half_width_px, half_width_px + 0.5 * step_px, step_px)
    along = s[None, :, None] * normal[:, None, :]
    outside = uv[:, None, :] + along + edge_offset_px * normal[:, None, :]
    inside = uv[:, None, :] + along - edge_offset_px * normal[:, None, :]
    both = np.concatenate([outside, inside], axis=1)
    coords = np.stack([both[..., 1].ravel(), both[..., 0].ravel()])
    values = ndimage.map_coordinates(image, coords, order=1, mode="nearest").reshape(
        uv.shape[0], 2, s.size
    )
    step = -polarity[:, None] * (values[:, 0] - values[:, 1])
    best = np.argmax(step, axis=1)
    rows = np.arange(uv.shape[0])
    peak = step[rows, best]
    valid = (best > 0) & (best < s.size - 1) & (peak > 0.0)
    lo = step[rows, np.clip(best - 1, 0, s.size - 1)]
    hi = step[rows, np.clip(best + 1, 0, s.size - 1)]
    curvature = lo - 2.0 * peak + hi
    with np.errstate(invalid="ignore", divide="ignore"):
        shift = np.where(curvature < 0.0, 0.5 * (lo - hi) / curvature, 0.0)
    offset = s[best] + np.clip(shift, -1.0, 1.0) * step_px
    strong = peak >= 0.25 * np.median(peak[valid]) if np.any(valid) else valid
    k = max(1, round(width_span_px / step_px))
    lo_k = step[rows, np.clip(best - k, 0, s.size - 1)]
    hi_k = step[rows, np.clip(best + k, 0, s.size - 1)]
    curvature_k = lo_k - 2.0 * peak + hi_k
    with np.errstate(invalid="ignore", divide="ignore"):
        width2 = np.where(curvature_k < 0.0, -peak * (k * step_px) ** 2 / curvature_k, np.nan)
    return np.asarray(offset, dtype=np.float64), valid & strong, np.asarray(width2)


def blur_shift(uv: FloatArray, rings: Rings, blur2_px2: float) -> FloatArray:
    """Outward correction of edges found on a blurred curve: ``blur^2 / (2 rho)``.

    Blur pulls the steepest point of a curved edge towards its centre of curvature by about
    ``sigma^2 / (2 rho)`` (rho the local radius of curvature): more at the ends of a
    foreshortened ring's major axis than at its minor axis, which would make the ring look
    rounder, the plate more face-on, than it is. ``blur2_px2`` is the variance of the step
    profile's peak, which holds the image's blur and the step's own width.
    """
    shift = np.zeros(uv.shape[0])
    if not np.isfinite(blur2_px2):
        return shift
    for j in np.unique(rings.ring_index):
        rows = np.flatnonzero(rings.ring_index == j)
        ring = uv[rows]
        d1 = 0.5 * (np.roll(ring, -1, axis=0) - np.roll(ring, 1, axis=0))
        d2 = np.roll(ring, -1, axis=0) - 2.0 * ring + np.roll(ring, 1, axis=0)
        cross = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
        speed = np.linalg.norm(d1, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = np.where(cross > 0.0, speed**3 / cross, np.inf)
        shift[rows] = blur2_px2 / (2.0 * rho)
    return shift


def view_angle(camera: CameraLike, centre: FloatArray, normal: FloatArray) -> float:
    uv = project(camera, centre)
    if not np.all(np.isfinite(uv)):
        return math.nan
    origin, _ = camera.unproject(uv)
    to_camera = np.asarray(origin, dtype=np.float64) - centre
    cos_angle = float(np.dot(to_camera, normal) / np.linalg.norm(to_camera))
    return math.acos(min(1.0, max(-1.0, cos_angle)))


def locate_all(
    images: Sequence[FloatArray],
    cameras: Sequence[CameraLike],
    rings: Rings,
    centre: FloatArray,
    rotation: FloatArray,
    basis: FloatArray,
    edge_offset_px: float,
) -> list[Edges]:
    points = plate_points(rings, centre, rotation, basis)
    out = []
    for image, camera in zip(images, cameras, strict=True):
        uv = project(camera, points)
        centre_uv = project(camera, centre)
        normal = outward_normals(uv, rings, centre_uv)
        radii = [
            float(np.mean(np.linalg.norm(uv[rings.ring_index == j] - centre_uv, axis=1)))
            for j in range(int(rings.ring_index.max()) + 1)
        ]
        gaps = np.diff(sorted([0.0, *radii]))
        half_width = float(np.clip(0.45 * gaps.min() - 0.5 * edge_offset_px, 0.5, 2.0))
        offset, valid, width2 = locate_edges(
            image,
            uv,
            normal,
            rings.polarity,
            half_width_px=half_width,
            edge_offset_px=edge_offset_px,
        )
        valid &= np.all(np.isfinite(uv), axis=1)
        if np.any(valid):
            offset = offset + blur_shift(uv, rings, float(np.nanmedian(width2[valid])))
        out.append(Edges(uv, normal, uv + offset[:, None] * normal, valid))
    return out


def tilt_basis(normal: FloatArray) -> FloatArray:
    return np.stack(plane_basis(normal))


def ring_layout_outer(rings: Rings) -> Rings:
    keep = rings.ring_index == rings.outer
    return Rings(
        rings.offsets_m[keep],
        rings.ring_index[keep],
        rings.polarity[keep],
        rings.arc[keep],
        rings.outer,
    )
