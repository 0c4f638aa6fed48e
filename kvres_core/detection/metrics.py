"""False-positive metrics of a detection, and whether a detection is correct.

KVRes ("Verification of Fiducial Detection Results") judges each detection by the geometry of
the view (how obliquely the plate is seen, where its normal points in the image, how
foreshortened it is), by the image (the contrast of each ring at the detected place, how much
of it is saturated), by the score map (peak height, sharpness, the best separated runner-up,
how far the peak moved from the prediction) and, once both images are in, by the ray gap of
the triangulated point, and once a whole dataset is in, by how far the pair departs from the
epipolar field of the others (:mod:`kvres_core.geometry.epipolar`).
:mod:`kvres_core.detection.acceptance` turns these into an automatic verdict.

Scoring a verdict needs labels: :func:`is_correct` (within a tolerance of the true centre) and,
for simulated data, :func:`is_detectable` (whether any detector could be asked to find the
plate in that image), which judges from the true geometry only, never from the detector.

Every metric is a float with its unit in its name; NaN means "not available" (no ray gap for
a single image, no peak for a failed detection), which an acceptance rule treats as failing.

>>> import numpy as np
>>> is_correct([[10.0, 10.0], [10.0, 11.2]], [10.2, 10.1], resolution="full").tolist()
[True, False]
>>> is_correct([10.0, 10.6], [10.0, 10.0], resolution="half").tolist()
False
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import BoolArray, FloatArray
from kvres_core.detection.detector import Detection, edge_points, sample_image
from kvres_core.detection.fiducials import plane_basis
from kvres_core.detection.template import CameraLike, Resolution, Template

__all__ = [
    "DEFAULT_TOLERANCE_PX",
    "MAX_DETECTABLE_VIEW_ANGLE_DEG",
    "METRIC_NAMES",
    "MIN_DETECTABLE_MINOR_PX",
    "DetectionMetrics",
    "detection_metrics",
    "is_correct",
    "is_detectable",
    "metrics_table",
    "ring_minor_radius_px",
    "saturation_level",
]


DEFAULT_TOLERANCE_PX: dict[str, float] = {"full": 1.0, "half": 0.5}
"""A detection is correct within this distance of the true centre (KVRes: 1 px at full
resolution, 0.5 px at half)."""

MAX_DETECTABLE_VIEW_ANGLE_DEG = 75.0
"""A plate seen more obliquely than this is not counted as detectable (see
:func:`is_detectable`)."""

MIN_DETECTABLE_MINOR_PX = 1.5
"""A plate whose innermost ring projects to a shorter minor semi-axis than this, in pixels of
the image, is not counted as detectable (see :func:`is_detectable`)."""


@dataclass(frozen=True)
class DetectionMetrics:
    """The false-positive metrics of one detection (all floats; NaN = not available).

    Attributes
    ----------
    ok : bool
        The detection's own verdict (a failed search is never accepted).
    view_angle_deg : float
        Angle between the plate's face normal (predicted pose) and the ray from the detected
        point back to the camera.
    normal_image_x_px, normal_image_y_px : float
        Where the plate's normal line meets the image: the vanishing point of the line through
        the plate centre along the normal, running away from the camera. Seen head on it is
        the centre itself; it moves off as the plate turns away.
    normal_offset_px : float
        Distance from the detected point to that vanishing point.
    ring_contrast : float
        The smallest, over rings, of the mean polarity-signed step across the ring at the
        detected place, over the patch contrast (1 = a sharp edge of the patch's full range,
        0 = no edge, negative = the wrong way round).
    ring_balance : float
        Smallest over largest ring step (1 when every ring shows alike).
    aspect_ratio : float
        Minor over major axis of the projected outer ring.
    ray_gap_mm : float
        Closest approach of the two cameras' rays through the detections.
    peak_score, peak_sharpness, second_peak_ratio : float
        From the detection (see :class:`kvres_core.detection.detector.Detection`).
    saturated_fraction : float
        Fraction of the points read by the score whose pixels include a saturated one.
    shift_px : float
        Distance of the detection from the prediction.
    epipolar_departure_px : float
        How far the stereo pair sits off the epipolar field of the dataset's other poses
        (:mod:`kvres_core.geometry.epipolar`): known only once a whole dataset is in, so NaN from
        :func:`detection_metrics` and filled in by :func:`kvres_core.pipeline.process_dataset`.
    """

    ok: bool
    view_angle_deg: float
    normal_image_x_px: float
    normal_image_y_px: float
    normal_offset_px: float
    ring_contrast: float
    ring_balance: float
    aspect_ratio: float
    ray_gap_mm: float
    peak_score: float
    peak_sharpness: float
    second_peak_ratio: float
    saturated_fraction: float
    shift_px: float
    epipolar_departure_px: float = math.nan

    def as_dict(self) -> dict[str, float]:
        """All metrics by name, ``ok`` as 1.0 or 0.0."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


METRIC_NAMES: tuple[str, ...] = tuple(f.name for f in fields(DetectionMetrics) if f.name != "ok")
"""The metric names, in the order of :class:`DetectionMetrics`."""


def saturation_level(image: npt.NDArray[np.generic]) -> float:
    """The value at which ``image`` saturates: 255 for 8-bit, 4095 for 16-bit images holding
    12 significant bits (no value above 4095), 65535 for other 16-bit ones, +inf for floats."""
    if image.dtype == np.uint8:
        return 255.0
    if image.dtype == np.uint16:
        return 4095.0 if int(image.max(initial=0)) <= 4095 else 65535.0
    if np.issubdtype(image.dtype, np.integer):
        return float(np.iinfo(image.dtype.type).max)  # type: ignore[type-var]
    return math.inf


def _normal_image_point(
    camera: CameraLike, centre: FloatArray, normal: FloatArray, *, far_m: float = 1.0e4
) -> FloatArray:
    # The vanishing point of the normal line, taken as the image of a point far along it.
    uv, rng = camera.project(centre - far_m * normal)
    uv = np.asarray(uv, dtype=np.float64)
    if not (np.all(np.isfinite(uv)) and float(rng) > 0.0):
        return np.full(2, np.nan)
    return uv


def _view_angle_deg(camera: CameraLike, template: Template, point: FloatArray) -> float:
    """Angle between the plate normal and the line of sight through ``point``, degrees."""
    origin, _ = camera.unproject(np.asarray(point, dtype=np.float64))
    to_camera = np.asarray(origin, dtype=np.float64) - template.centre_in_rover
    cos_angle = float(to_camera @ template.normal_in_rover / np.linalg.norm(to_camera))
    return math.degrees(math.acos(min(1.0, max(-1.0, cos_angle))))


def _saturated_fraction(img: npt.NDArray[Any], points: FloatArray, level: float) -> float:
    """Share of the points whose 2 x 2 interpolation neighbourhood holds a pixel >= level."""
    base = np.floor(points).astype(np.int64)
    hit = np.zeros(points.shape[0], dtype=bool)
    for dx in (0, 1):
        for dy in (0, 1):
            col = np.clip(base[:, 0] + dx, 0, img.shape[1] - 1)
            row = np.clip(base[:, 1] + dy, 0, img.shape[0] - 1)
            hit |= img[row, col] >= level
    return float(np.mean(hit))


def detection_metrics(
    image: npt.ArrayLike,
    template: Template,
    detection: Detection,
    *,
    camera: CameraLike,
    ray_gap_m: float | None = None,
    saturation_dn: float | None = None,
) -> DetectionMetrics:
    """Measure one detection for false-positive rejection.

    Parameters
    ----------
    image : (H, W) array_like
        The image the detection was made in.
    template : Template
        The template it was made with.
    detection : Detection
    camera : camera model
        The image's camera model.
    ray_gap_m : float, optional
        The ray gap of the pair's triangulation at this fiducial, metres.
    saturation_dn : float, optional
        Saturation level; default :func:`saturation_level` of the image.

    Returns
    -------
    DetectionMetrics
        Template-only metrics (aspect ratio, view angle at the prediction) even for a failed
        detection; the rest NaN there.
    """
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"image must have shape (H, W), got {img.shape}")
    if detection.fiducial_name != template.fiducial_name:
        raise ValueError(
            f"detection is of fiducial {detection.fiducial_name!r} but template of "
            f"{template.fiducial_name!r}"
        )
    gap_mm = math.nan if ray_gap_m is None else 1000.0 * float(ray_gap_m)
    nan = math.nan
    found = bool(detection.ok) and bool(np.all(np.isfinite(detection.detected_uv)))
    point = detection.detected_uv if found else template.centre_uv

    view_angle = nan
    normal_uv = np.full(2, np.nan)
    if template.ok:
        view_angle = _view_angle_deg(camera, template, point)
        normal_uv = _normal_image_point(camera, template.centre_in_rover, template.normal_in_rover)
    if not (template.ok and found):
        return DetectionMetrics(
            ok=False,
            view_angle_deg=view_angle,
            normal_image_x_px=float(normal_uv[0]),
            normal_image_y_px=float(normal_uv[1]),
            normal_offset_px=nan,
            ring_contrast=nan,
            ring_balance=nan,
            aspect_ratio=template.aspect_ratio,
            ray_gap_mm=gap_mm,
            peak_score=nan,
            peak_sharpness=nan,
            second_peak_ratio=nan,
            saturated_fraction=nan,
            shift_px=nan,
        )

    # Per-ring steps at the detected place (the terms of KVRes eq. 3, grouped by ring).
    points, _ = edge_points(template, edge_offset_px=detection.edge_offset_px)
    points = points + detection.shift_px
    values = sample_image(img, points)
    m = template.n_samples
    steps = template.polarity * (values[:m] - values[m:]) / detection.contrast
    ring_steps = np.array(
        [np.mean(steps[template.ring_index == j]) for j in np.unique(template.ring_index)]
    )
    largest = float(np.max(ring_steps))
    balance = float(np.min(ring_steps)) / largest if largest > 0.0 else nan
    level = saturation_level(img) if saturation_dn is None else float(saturation_dn)
    saturated = _saturated_fraction(img, points, level) if math.isfinite(level) else 0.0

    return DetectionMetrics(
        ok=True,
        view_angle_deg=view_angle,
        normal_image_x_px=float(normal_uv[0]),
        normal_image_y_px=float(normal_uv[1]),
        normal_offset_px=float(np.linalg.norm(normal_uv - detection.detected_uv)),
        ring_contrast=float(np.min(ring_steps)),
        ring_balance=balance,
        aspect_ratio=template.aspect_ratio,
        ray_gap_mm=gap_mm,
        peak_score=detection.peak_score,
        peak_sharpness=detection.peak_sharpness,
        second_peak_ratio=detection.second_peak_ratio,
        saturated_fraction=saturated,
        shift_px=float(np.linalg.norm(detection.shift_px)),
    )


def metrics_table(metrics: Sequence[DetectionMetrics]) -> dict[str, FloatArray]:
    """Column arrays (N,) by metric name, plus ``ok`` as 1.0 / 0.0, from N detections."""
    names = [f.name for f in fields(DetectionMetrics)]
    return {
        name: np.array([float(getattr(m, name)) for m in metrics], dtype=np.float64)
        for name in names
    }


def is_correct(
    detected_uv: npt.ArrayLike,
    true_uv: npt.ArrayLike,
    *,
    resolution: Resolution,
    tolerance_px: float | None = None,
) -> npt.NDArray[np.bool_]:
    """Whether detections lie within a tolerance of the true centres.

    Parameters
    ----------
    detected_uv, true_uv : (..., 2) array_like
        Broadcast against each other; NaN detections are not correct.
    resolution : {"full", "half"}
        Picks the default tolerance, :data:`DEFAULT_TOLERANCE_PX`.
    tolerance_px : float, optional
        Overrides the default.

    Returns
    -------
    (...) ndarray of bool
    """
    if resolution not in DEFAULT_TOLERANCE_PX:
        raise ValueError(f"resolution must be 'full' or 'half', got {resolution!r}")
    tol = DEFAULT_TOLERANCE_PX[resolution] if tolerance_px is None else float(tolerance_px)
    if not tol > 0.0:
        raise ValueError(f"tolerance_px must be positive, got {tolerance_px!r}")
    detected = as_float_array(detected_uv, ("*", 2), name="detected_uv", finite=False)
    truth = as_float_array(true_uv, ("*", 2), name="true_uv")
    with np.errstate(invalid="ignore"):
        distance = np.linalg.norm(detected - truth, axis=-1)
        return np.asarray(distance <= tol)


def ring_minor_radius_px(
    camera: CameraLike,
    centre_in_rover: npt.ArrayLike,
    normal_in_rover: npt.ArrayLike,
    radius_m: float,
    *,
    n_samples: int = 72,
) -> FloatArray:
    """The minor semi-axis, in pixels, of the image of a circle on a plate.

    Parameters
    ----------
    camera : camera model
        At the image's resolution (a half-resolution model for half-resolution images).
    centre_in_rover, normal_in_rover : (..., 3) array_like
        The circle's centre and its plane's normal, rover frame.
    radius_m : float
        The circle's radius.
    n_samples : int
        Points sampled on the circle.

    Returns
    -------
    (...) ndarray
        The smallest distance from the image of the centre to the image of a point of the
        circle (NaN where a point does not project).
    """
    if not radius_m > 0.0:
        raise ValueError(f"radius_m must be positive, got {radius_m!r}")
    if n_samples < 8:
        raise ValueError(f"n_samples must be at least 8, got {n_samples!r}")
    centre = as_float_array(centre_in_rover, ("*", 3), name="centre_in_rover")
    normal = as_float_array(normal_in_rover, ("*", 3), name="normal_in_rover")
    centre, normal = np.broadcast_arrays(centre, normal)
    lead = centre.shape[:-1]
    centres, normals = centre.reshape(-1, 3), normal.reshape(-1, 3)
    angles = np.linspace(0.0, 2.0 * np.pi, n_samples, endpoint=False)
    out = np.empty(centres.shape[0])
    for k, (c, n) in enumerate(zip(centres, normals, strict=True)):
        u, v = plane_basis(n)
        ring = c + radius_m * (np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v)
        uv, _ = camera.project(np.vstack([c[None, :], ring]))
        uv = np.asarray(uv, dtype=np.float64)
        out[k] = float(np.min(np.linalg.norm(uv[1:] - uv[0], axis=1)))
    return out.reshape(lead)


def is_detectable(
    *,
    visible: npt.ArrayLike,
    view_angle_deg: npt.ArrayLike,
    inner_minor_px: npt.ArrayLike,
    max_view_angle_deg: float = MAX_DETECTABLE_VIEW_ANGLE_DEG,
    min_minor_px: float = MIN_DETECTABLE_MINOR_PX,
) -> BoolArray:
    """Whether plates were truly visible and detectable, from the true geometry only.

    Parameters
    ----------
    visible : (...) array_like of bool
        The plate is in the image, faces the camera and nothing hides its centre (the
        simulator's truth.json ``visible``).
    view_angle_deg : (...) array_like
        True angle between the plate's normal and the ray to the camera.
    inner_minor_px : (...) array_like
        True minor semi-axis of the innermost ring's image, pixels of the image
        (:func:`ring_minor_radius_px`).
    max_view_angle_deg, min_minor_px : float
        The limits (:data:`MAX_DETECTABLE_VIEW_ANGLE_DEG`, :data:`MIN_DETECTABLE_MINOR_PX`).

    Returns
    -------
    (...) ndarray of bool

    Notes
    -----
    The yield target ("accept >= 90 % of the plates that are truly visible and detectable",
    issue 4) counts a plate when all three hold:

    - *visible*: a plate out of the image, turned away or behind the arm is not there to find;
    - *view angle* at most 75 deg: beyond it the rings' images are slivers, foreshortened to
      under a quarter of their width;
    - the innermost ring's image at least 1.5 px in minor semi-axis: the score (KVRes eq. 3)
      reads each ring 1 px inside and outside its edge, so below this the inside reads of the
      inner ring's two near sides fall within a pixel of each other, on a disc whose two edges
      the optics (0.6 px blur) and, at half resolution, the 2x2 averaging have merged. Only
      half-resolution images of oblique or distant plates fall below it.

    Saturation and low contrast are not clauses: on the simulated sets a plate whose face
    saturates still shows its dark ring (the detector finds nine in ten of them), and the
    weakest ring step (low exposure and dust together) stays several times the per-pixel
    noise, summed over every sample of the ring, so such plates count as detectable.
    """
    seen = np.asarray(visible, dtype=bool)
    angle = np.asarray(view_angle_deg, dtype=np.float64)
    minor = np.asarray(inner_minor_px, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.asarray(seen & (angle <= max_view_angle_deg) & (minor >= min_minor_px))
