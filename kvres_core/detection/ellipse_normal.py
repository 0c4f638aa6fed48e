"""A plate's normal from OpenCV ellipse fits of its rings: the baseline for the plate normal.

Each ring's edge contour (``cv2.Canny``, ``cv2.findContours``) is fitted with
``cv2.fitEllipse``; a circle seen at tilt t projects (to first order, weak perspective) to an
ellipse of axis ratio cos t whose major axis is the tilt's axis. Through the camera model the
ellipse's centre gives the line of sight and its major axis a direction across it: the normal
is the line of sight turned by t about that direction, one of two ways (the one nearer the
starting normal is kept). The normals of every ring in both images are averaged.
:mod:`kvres_core.detection.plate_normal` is the measurement; ``benchmarks/bench_orientation.py``
compares the two.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray
from kvres_core.detection.template import CameraLike, Template

__all__ = ["ellipse_normal"]


def _ring_contours(
    image: npt.NDArray[np.generic], template: Template, margin_px: int
) -> tuple[list[npt.NDArray[np.int32]], FloatArray]:
    """Edge contours in the template's box grown by ``margin_px``, and the box's corner."""
    low = np.floor(template.uv.min(axis=0)).astype(np.int64) - margin_px
    high = np.ceil(template.uv.max(axis=0)).astype(np.int64) + margin_px
    height, width = image.shape
    x0, y0 = max(int(low[0]), 0), max(int(low[1]), 0)
    x1, y1 = min(int(high[0]) + 1, width), min(int(high[1]) + 1, height)
    region = np.asarray(image[y0:y1, x0:x1], dtype=np.float32)
    if region.size == 0 or float(region.max()) <= float(region.min()):
        return [], np.array([x0, y0], dtype=np.float64)
    span = float(region.max() - region.min())
    gray = np.round((region - region.min()) * (255.0 / span)).astype(np.uint8)
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3)
    high_threshold = float(np.quantile(np.hypot(gx, gy), 0.9))
    edges = cv2.Canny(gray, 0.4 * high_threshold, high_threshold, L2gradient=True)
    contours, _ = cv2.findContours(edges, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    return [c for c in contours if c.shape[0] >= 6], np.array([x0, y0], dtype=np.float64)


def _ellipse_normals(
    camera: CameraLike,
    image: npt.NDArray[np.generic],
    template: Template,
    start: FloatArray,
    axis_tolerance: float,
) -> list[FloatArray]:
    contours, corner = _ring_contours(image, template, margin_px=4)
    out = []
    for j in range(len(template.ring_radius_px)):
        ring = template.uv[template.ring_index == j].astype(np.float32)
        _, ring_axes, _ = cv2.fitEllipse(ring)
        expected = np.array(sorted(ring_axes))
        best: tuple[int, tuple[float, float, float, float, float]] | None = None
        for contour in contours:
            (ex, ey), (ew, eh), ea = cv2.fitEllipse(contour)
            axes = np.array(sorted((ew, eh)))
            if not np.all(np.abs(axes / expected - 1.0) <= axis_tolerance):
                continue
            if best is None or contour.shape[0] > best[0]:
                best = (int(contour.shape[0]), (ex, ey, ew, eh, ea))
        if best is None:
            continue
        cx, cy, w, h, angle = best[1]
        theta = math.radians(angle)
        major_dir = np.array([math.cos(theta), math.sin(theta)])
        major, minor = w, h
        if h > w:
            major_dir = np.array([-math.sin(theta), math.cos(theta)])
            major, minor = h, w
        centre = np.array([cx, cy]) + corner
        _, ray = camera.unproject(centre)
        _, ray_major = camera.unproject(centre + 0.5 * major * major_dir)
        d = np.asarray(ray, dtype=np.float64) / np.linalg.norm(ray)
        m = np.asarray(ray_major, dtype=np.float64)
        m = m - np.dot(m, d) * d
        m /= np.linalg.norm(m)
        k = np.cross(d, m)
        tilt = math.acos(min(1.0, minor / major))
        candidates = [math.cos(tilt) * -d + s * math.sin(tilt) * k for s in (1.0, -1.0)]
        out.append(max(candidates, key=lambda n: float(np.dot(n, start))))
    return out


def ellipse_normal(
    images: Sequence[npt.ArrayLike],
    cameras: Sequence[CameraLike],
    templates: Sequence[Template],
    *,
    normal_in_rover: npt.ArrayLike,
    axis_tolerance: float = 0.3,
) -> FloatArray:
    """The plate's unit normal (rover frame) from ellipse fits of its rings in both images.

    Parameters
    ----------
    images : (H, W) array_like, one per camera
    cameras : camera models of those images
    templates : Template, one per camera
        The rings projected with the predicted pose: they say where to look and which
        contour is which ring (axes within ``axis_tolerance``, relative).
    normal_in_rover : (3,) array_like
        The starting normal; of each ellipse's two normals the one nearer it is kept.

    Returns
    -------
    (3,) ndarray
        NaN when no ring's ellipse was found in any image.
    """
    start = as_float_array(normal_in_rover, (3,), name="normal_in_rover")
    start = start / np.linalg.norm(start)
    normals: list[FloatArray] = []
    for image, camera, template in zip(images, cameras, templates, strict=True):
        if template.ok:
            normals += _ellipse_normals(camera, np.asarray(image), template, start, axis_tolerance)
    if not normals:
        return np.full(3, np.nan)
    mean = np.mean(normals, axis=0)
    return np.asarray(mean / np.linalg.norm(mean), dtype=np.float64)
