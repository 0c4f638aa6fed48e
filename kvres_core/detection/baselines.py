"""The alternatives the detector is benchmarked against: image correlation and an ellipse fit.

Both take what :func:`kvres_core.detection.detector.detect_fiducial` takes (an image, the projected
template of :func:`kvres_core.detection.template.build_template` and an odd search window) and
search the same window around the same prediction, so that a benchmark compares methods and not
inputs.

- :func:`detect_ncc`: normalised cross-correlation (``cv2.matchTemplate`` with
  ``TM_CCOEFF_NORMED``) of the image with an image template rendered from the prediction
  (:func:`render_template`: the projected rings filled with their polarity, anti-aliased by
  supersampling), the peak refined by a paraboloid. The estimate is the predicted centre plus
  the best shift, as for the directed-edge detector.
- :func:`detect_ellipse`: ``cv2.Canny`` edges in the window, ``cv2.fitEllipse`` on the edge
  contours whose ellipses match a projected ring in size and shape, the estimate the mean
  centre of the matched ellipses. Under perspective the centre of a ring's ellipse is not the
  image of the plate's centre, so this estimate is biased on oblique views
  (``offset_correction=True`` removes the bias predicted by the template).

Each returns a :class:`BaselineDetection` whose :meth:`~BaselineDetection.metrics` are named
as in :data:`kvres_core.detection.acceptance.METRIC_SENSE`, so that each method gets its own
acceptance rule from :func:`kvres_core.detection.acceptance.fit_acceptance`.

>>> import numpy as np
>>> from kvres_core.camera import CAHV
>>> from kvres_core.detection.fiducials import mbcp
>>> from kvres_core.detection.template import build_template
>>> camera = CAHV([0, 0, 0], [0, 0, 1], [500, 0, 256], [0, 500, 256], xdim=512, ydim=512)
>>> T = np.eye(4); T[:3, 3] = [0.0, 0.0, 0.7]; T[:3, :3] = np.diag([1.0, -1.0, -1.0])
>>> template = build_template(mbcp(), T, camera)
>>> patch, origin = render_template(template)
>>> patch.shape, origin.tolist()
((31, 31), [241, 241])
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
import numpy.typing as npt

from kvres_core._types import FloatArray, IntArray
from kvres_core.detection.detector import default_separation, resolve_window
from kvres_core.detection.score_maps import check_image
from kvres_core.detection.template import Resolution, Template

__all__ = [
    "BaselineDetection",
    "Method",
    "detect_ellipse",
    "detect_ncc",
    "render_template",
]

Method = Literal["ncc", "ellipse"]

_FIXED_POINT_BITS = 8  # sub-pixel precision of cv2.fillPoly's vertices


@dataclass(frozen=True, eq=False)
class BaselineDetection:
    """The outcome of a baseline detector for one fiducial in one image.

    Attributes
    ----------
    method : {"ncc", "ellipse"}
    fiducial_name : str
    resolution : {"full", "half"}
    ok : bool
        False with a ``reason`` when nothing was found.
    reason : str
    predicted_uv : (2,) ndarray
        The template's centre.
    detected_uv : (2,) ndarray
        The estimate of the plate centre's image (NaN when not ok).
    shift_px : (2,) ndarray
        ``detected_uv - predicted_uv``.
    score : float
        NCC: the correlation at the peak, in [-1, 1]. Ellipse: the fraction of the template's
        ring points that lie within ``support_px`` of an edge once moved to the found place.
    peak_sharpness : float
        NCC: the curvature of the correlation at the peak over its value, 1/px^2 (NaN for the
        ellipse fit).
    second_peak_ratio : float
        NCC: the best local maximum more than ``separation_px`` from the peak over the peak
        (NaN for the ellipse fit).
    ring_balance : float
        Ellipse: the smallest over the largest per-ring support (NaN for NCC).
    n_rings_found : int
        Ellipse: the rings matched by a fitted ellipse (NCC: 0).
    aspect_ratio, view_angle_deg : float
        Of the template (the prediction), for the acceptance rule.
    """

    method: Method
    fiducial_name: str
    resolution: Resolution
    ok: bool
    reason: str
    predicted_uv: FloatArray
    detected_uv: FloatArray
    shift_px: FloatArray
    score: float
    peak_sharpness: float
    second_peak_ratio: float
    ring_balance: float
    n_rings_found: int
    aspect_ratio: float
    view_angle_deg: float

    def metrics(self) -> dict[str, float]:
        """The detection's metrics under the names of
        :data:`kvres_core.detection.acceptance.METRIC_SENSE` (plus ``ok`` as 1.0 / 0.0)."""
        return {
            "ok": 1.0 if self.ok else 0.0,
            "peak_score": self.score,
            "peak_sharpness": self.peak_sharpness,
            "second_peak_ratio": self.second_peak_ratio,
            "ring_balance": self.ring_balance,
            "shift_px": float(np.hypot(*self.shift_px)) if self.ok else math.nan,
            "aspect_ratio": self.aspect_ratio,
            "view_angle_deg": self.view_angle_deg,
        }


def _result(
    method: Method,
    template: Template,
    *,
    ok: bool,
    reason: str = "",
    shift: FloatArray | None = None,
    score: float = math.nan,
    sharpness: float = math.nan,
    ratio: float = math.nan,
    balance: float = math.nan,
    n_rings: int = 0,
) -> BaselineDetection:
    centre = np.asarray(template.centre_uv, dtype=np.float64)
    shift = np.full(2, np.nan) if shift is None or not ok else shift
    return BaselineDetection(
        method=method,
        fiducial_name=template.fiducial_name,
        resolution=template.resolution,
        ok=ok,
        reason=reason,
        predicted_uv=centre,
        detected_uv=centre + shift,
        shift_px=shift,
        score=score,
        peak_sharpness=sharpness,
        second_peak_ratio=ratio,
        ring_balance=balance,
        n_rings_found=n_rings,
        aspect_ratio=template.aspect_ratio,
        view_angle_deg=math.degrees(template.view_angle_rad),
    )


def _window(
    image: npt.NDArray[np.generic], x0: int, y0: int, width: int, height: int
) -> npt.NDArray[np.float32] | None:
    """image[y0:y0+height, x0:x0+width] as float32, or None when it leaves the image."""
    if x0 < 0 or y0 < 0 or x0 + width > image.shape[1] or y0 + height > image.shape[0]:
        return None
    return np.asarray(image[y0 : y0 + height, x0 : x0 + width], dtype=np.float32)


def render_template(
    template: Template, *, margin_px: float = 0.5, supersample: int = 8
) -> tuple[npt.NDArray[np.float32], IntArray]:
    """Render a template's projected rings into an image patch (for image correlation).

    Parameters
    ----------
    template : Template
        Must be ok.
    margin_px : float
        Surround kept beyond the outermost ring's extreme points, pixels.
    supersample : int
        Sub-pixels per pixel along each axis (anti-aliasing by area averaging).

    Returns
    -------
    patch : (h, w) ndarray of float32
        Levels relative to the surround (0): crossing ring j inwards adds its polarity.
    origin : (2,) ndarray of int
        Image (sample, line) of the patch's top-left pixel.

    Notes
    -----
    Each ring is filled as the polygon of its projected points (KVRes eq. 1), outermost
    first, on a canvas ``supersample`` times finer than the image; ``cv2.resize`` with
    ``INTER_AREA`` then averages each pixel's sub-pixels. Canvas pixel m covers image
    coordinates [m/s - 1/2, (m+1)/s - 1/2] relative to the origin, so an image coordinate x
    sits at canvas coordinate (x + 1/2) s - 1/2.
    """
    if not template.ok:
        raise ValueError(f"template must be ok, got one with reason {template.reason!r}")
    if supersample < 1:
        raise ValueError(f"supersample must be a positive integer, got {supersample!r}")
    low = np.floor(template.uv.min(axis=0) - margin_px).astype(np.int64)
    high = np.ceil(template.uv.max(axis=0) + margin_px).astype(np.int64)
    width, height = (int(n) for n in high - low + 1)
    s = supersample
    n_rings = int(template.ring_index.max()) + 1
    radius = template.ring_radius_px[:n_rings]
    # Levels inside each ring: the surround is 0, crossing ring j inwards adds its polarity.
    order = np.argsort(-radius)
    level = 0.0
    levels = np.zeros(n_rings)
    for j in order:
        level += float(template.polarity[np.flatnonzero(template.ring_index == j)[0]])
        levels[j] = level
    offset = 1.0 - float(min(levels.min(), 0.0))  # canvas values are positive integers
    scale = 100.0
    canvas = np.full((height * s, width * s), offset * scale, dtype=np.float32)
    for j in order:
        ring_uv = template.uv[template.ring_index == j] - low
        vertices = np.round(((ring_uv + 0.5) * s - 0.5) * (1 << _FIXED_POINT_BITS))
        cv2.fillPoly(
            canvas,
            [vertices.astype(np.int32).reshape(-1, 1, 2)],
            color=float((levels[j] + offset) * scale),
            lineType=cv2.LINE_8,
            shift=_FIXED_POINT_BITS,
        )
    patch = cv2.resize(canvas, (width, height), interpolation=cv2.INTER_AREA)
    return np.asarray(patch / scale - offset, dtype=np.float32), low


def _parabola_vertex(minus: float, centre: float, plus: float) -> tuple[float, float]:
    """Offset in (-1/2, 1/2] and curvature of the parabola through three equally spaced values."""
    curvature = minus - 2.0 * centre + plus
    if not curvature < 0.0:
        return 0.0, curvature
    return float(np.clip(0.5 * (minus - plus) / curvature, -0.5, 0.5)), curvature


def detect_ncc(
    image: npt.ArrayLike,
    template: Template,
    *,
    window_px: int | None = None,
    margin_px: float = 0.5,
    supersample: int = 8,
    separation_px: float | None = None,
) -> BaselineDetection:
    """Find a fiducial by normalised cross-correlation with a rendered image template.

    Parameters
    ----------
    image : (H, W) array_like
    template : Template
    window_px : int, optional
        Odd width of the integer search window, as for
        :func:`kvres_core.detection.detector.detect_fiducial` (same default).
    margin_px, supersample :
        For :func:`render_template`. The ring model says nothing about the plate beyond its
        outermost ring (a rim, the arm, the terrain), so the template keeps only half a pixel
        of surround: on the benchmark's simulated plates wider margins (1, 2, 3 px) detect
        fewer plates, the more so at half resolution.
    separation_px : float, optional
        Minimum distance of the second peak from the first; default half the smallest ring's
        projected radius, at least 2 px.

    Returns
    -------
    BaselineDetection
        ``ok=False`` when the template is not usable, the window leaves the image, the image is
        flat there, or the best shift lies on the window's edge.

    Notes
    -----
    ``cv2.matchTemplate(..., TM_CCOEFF_NORMED)`` scores every integer shift in the window; the
    peak is refined along each axis by the parabola through it and its two neighbours, and the
    estimate is the predicted centre plus the refined shift.
    """
    img = check_image(image)
    window_px = resolve_window(window_px, template.resolution)
    if not template.ok:
        return _result("ncc", template, ok=False, reason=template.reason)
    half = window_px // 2
    patch, origin = render_template(template, margin_px=margin_px, supersample=supersample)
    h, w = patch.shape
    region = _window(img, int(origin[0]) - half, int(origin[1]) - half, w + 2 * half, h + 2 * half)
    if region is None:
        return _result("ncc", template, ok=False, reason="the search window leaves the image")
    if float(region.max()) <= float(region.min()):
        return _result("ncc", template, ok=False, reason="the image is flat around the prediction")
    scores = cv2.matchTemplate(region, patch, cv2.TM_CCOEFF_NORMED).astype(np.float64)
    scores = np.where(np.isfinite(scores), scores, -1.0)  # flat sub-windows give NaN
    j, i = np.unravel_index(int(np.argmax(scores)), scores.shape)
    peak = float(scores[j, i])
    if i in (0, window_px - 1) or j in (0, window_px - 1):
        return _result(
            "ncc",
            template,
            ok=False,
            reason="the best match lies on the edge of the search window",
            score=peak,
        )
    dx, cx = _parabola_vertex(scores[j, i - 1], peak, scores[j, i + 1])
    dy, cy = _parabola_vertex(scores[j - 1, i], peak, scores[j + 1, i])
    shift = np.array([i - half + dx, j - half + dy], dtype=np.float64)
    sharpness = -max(cx, cy) / peak if peak > 0.0 else math.nan

    if separation_px is None:
        separation_px = default_separation(template)
    second = _second_peak(scores, int(j), int(i), separation_px)
    ratio = max(second, 0.0) / peak if peak > 0.0 else math.nan
    if not peak > 0.0:
        return _result(
            "ncc", template, ok=False, reason="no shift correlates positively", score=peak
        )
    return _result(
        "ncc", template, ok=True, shift=shift, score=peak, sharpness=sharpness, ratio=ratio
    )


def _second_peak(scores: FloatArray, j: int, i: int, separation_px: float) -> float:
    """The highest local maximum farther than ``separation_px`` from (row j, column i), or 0."""
    local_max = scores == cv2.dilate(scores, np.ones((3, 3), np.uint8))
    yy, xx = np.ogrid[: scores.shape[0], : scores.shape[1]]
    far = (xx - i) ** 2 + (yy - j) ** 2 > separation_px**2
    candidates = scores[local_max & far]
    return float(candidates.max()) if candidates.size else 0.0


def _ring_ellipses(template: Template) -> list[tuple[FloatArray, FloatArray, float]]:
    """Per ring: the fitted ellipse of its projected points: centre (2,), axes (2,), angle."""
    out = []
    for j in range(int(template.ring_index.max()) + 1):
        points = template.uv[template.ring_index == j].astype(np.float32)
        (cx, cy), (a, b), angle = cv2.fitEllipse(points)
        out.append((np.array([cx, cy]), np.array(sorted((a, b))), float(angle)))
    return out


def _to_uint8(region: npt.NDArray[np.float32]) -> npt.NDArray[np.uint8]:
    low, high = float(region.min()), float(region.max())
    return np.asarray(
        np.round((region - low) * (255.0 / (high - low))).astype(np.uint8), dtype=np.uint8
    )


def detect_ellipse(
    image: npt.ArrayLike,
    template: Template,
    *,
    window_px: int | None = None,
    edge_quantile: float = 0.9,
    low_threshold_factor: float = 0.4,
    axis_tolerance: float = 0.25,
    support_px: float = 1.5,
    offset_correction: bool = False,
) -> BaselineDetection:
    """Find a fiducial by Canny edges and ellipse fits matched to the projected rings.

    Parameters
    ----------
    image : (H, W) array_like
    template : Template
    window_px : int, optional
        Odd width of the search window, as for
        :func:`kvres_core.detection.detector.detect_fiducial`: ring
        ellipses are looked for in the template's box grown by half the window each side, and
        their centres must lie within half the window of the predicted ellipse centre.
    edge_quantile : float
        Canny's high threshold is this quantile of the gradient magnitude in the window.
    low_threshold_factor : float
        Canny's low threshold over its high one.
    axis_tolerance : float
        A fitted ellipse matches a ring when both its axes are within this relative tolerance
        of the ring's projected ellipse.
    support_px : float
        A template point is supported when an edge pixel lies this close once it is moved to
        the found place (the score).
    offset_correction : bool
        Subtract the predicted offset between each ring's ellipse centre and the plate centre
        (the foreshortening the template knows about). The plain method (False) reports the
        ellipse centre.

    Returns
    -------
    BaselineDetection
        ``ok=False`` when the template is not usable, the window leaves the image, the image is
        flat there, or no contour fits a ring.

    Notes
    -----
    Edges: ``cv2.Canny`` (L2 gradient, 3 x 3 Sobel) of the window scaled to 8 bits; contours:
    ``cv2.findContours`` of the edge map; per contour of at least six points ``cv2.fitEllipse``.
    For each ring the matching ellipse with the longest contour is kept; the estimate is the
    mean of the kept centres.
    """
    img = check_image(image)
    window_px = resolve_window(window_px, template.resolution)
    if not 0.0 < edge_quantile < 1.0:
        raise ValueError(f"edge_quantile must be in (0, 1), got {edge_quantile!r}")
    if not template.ok:
        return _result("ellipse", template, ok=False, reason=template.reason)
    half = window_px // 2
    margin = 3
    low = np.floor(template.uv.min(axis=0)).astype(np.int64) - margin - half
    high = np.ceil(template.uv.max(axis=0)).astype(np.int64) + margin + half
    width, height = (int(n) for n in high - low + 1)
    region = _window(img, int(low[0]), int(low[1]), width, height)
    if region is None:
        return _result("ellipse", template, ok=False, reason="the search window leaves the image")
    if float(region.max()) <= float(region.min()):
        return _result(
            "ellipse", template, ok=False, reason="the image is flat around the prediction"
        )
    edges = _edges(region, edge_quantile, low_threshold_factor)
    contours, _ = cv2.findContours(edges, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    rings = _ring_ellipses(template)
    matched = _match_rings(contours, rings, low, half, axis_tolerance)
    if not matched:
        return _result("ellipse", template, ok=False, reason="no edge contour fits a ring")
    correction = [
        rings[j][0] - template.centre_uv if offset_correction else 0.0 for j, _ in matched
    ]
    estimate = np.mean([c - d for (_, c), d in zip(matched, correction, strict=True)], axis=0)
    shift = np.asarray(estimate - template.centre_uv, dtype=np.float64)

    # Support: template points, moved by the shift of the matched ellipses, near an edge.
    distance = cv2.distanceTransform((edges == 0).astype(np.uint8), cv2.DIST_L2, 3)
    ellipse_shift = np.mean([c - rings[j][0] for j, c in matched], axis=0)
    moved = template.uv + ellipse_shift - low
    cols = np.clip(np.round(moved[:, 0]).astype(np.int64), 0, width - 1)
    rows = np.clip(np.round(moved[:, 1]).astype(np.int64), 0, height - 1)
    near = distance[rows, cols] <= support_px
    per_ring = np.array(
        [np.mean(near[template.ring_index == j]) for j in range(len(rings))], dtype=np.float64
    )
    balance = float(per_ring.min() / per_ring.max()) if per_ring.max() > 0.0 else 0.0
    return _result(
        "ellipse",
        template,
        ok=True,
        shift=shift,
        score=float(np.mean(near)),
        balance=balance,
        n_rings=len(matched),
    )


def _edges(
    region: npt.NDArray[np.float32], edge_quantile: float, low_threshold_factor: float
) -> npt.NDArray[Any]:
    """Canny edges of the region scaled to 8 bits, the high threshold a gradient quantile."""
    gray = _to_uint8(region)
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3)
    high_threshold = float(np.quantile(np.hypot(gx, gy), edge_quantile))
    return cv2.Canny(
        gray, low_threshold_factor * high_threshold, high_threshold, apertureSize=3, L2gradient=True
    )


def _match_rings(
    contours: Sequence[Any],
    rings: Sequence[tuple[FloatArray, FloatArray, float]],
    low: npt.NDArray[Any],
    half: int,
    axis_tolerance: float,
) -> list[tuple[int, FloatArray]]:
    """Per ring (index j), the centre of the longest contour whose ellipse matches it."""
    best: list[tuple[int, FloatArray] | None] = [None] * len(rings)
    for contour in contours:
        if contour.shape[0] < 6:
            continue
        (cx, cy), (a, b), _ = cv2.fitEllipse(contour)
        axes = np.array(sorted((a, b)))
        centre = np.array([cx, cy]) + low
        for j, (ring_centre, ring_axes, _) in enumerate(rings):
            if not np.all(np.abs(axes / ring_axes - 1.0) <= axis_tolerance):
                continue
            if np.any(np.abs(centre - ring_centre) > half):
                continue
            found = best[j]
            if found is None or contour.shape[0] > found[0]:
                best[j] = (int(contour.shape[0]), centre)
    return [(j, item[1]) for j, item in enumerate(best) if item is not None]
