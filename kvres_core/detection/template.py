"""Directed-edge templates of ring fiducials, projected with no rectification.

A template is what the detector slides over the image: points on each ring of a fiducial,
placed with the predicted tool pose and projected through the camera model (KVRes eq. 1),
with, for each point, the unit vector from the projected fiducial centre (KVRes eq. 2) and the
ring's polarity. The score of KVRes eq. (3) compares the image just inside and just outside
each point along that vector (:mod:`kvres_core.detection.detector`).

Projecting the rings themselves, rather than a circle fitted in the image, keeps the
perspective and lens distortion of the real view: the template's centre is the image of the
plate's centre point, not the centre of the ellipse the rings make, so the detection needs no
foreshortening correction.

>>> import numpy as np
>>> from kvres_core.camera import CAHV
>>> from kvres_core.detection.fiducials import mbcp
>>> camera = CAHV([0, 0, 0], [0, 0, 1], [500, 0, 256], [0, 500, 256], xdim=512, ydim=512)
>>> T = np.eye(4); T[:3, 3] = [0.0, 0.0, 0.7]; T[:3, :3] = np.diag([1.0, -1.0, -1.0])
>>> template = build_template(mbcp(), T, camera)
>>> template.ok, template.centre_uv.tolist()
(True, [256.0, 256.0])
>>> round(float(template.ring_radius_px[1]), 2)
13.57
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray, IntArray
from kvres_core.detection.fiducials import Fiducial, plane_basis
from kvres_core.errors import ConfigurationError
from kvres_core.transforms import apply_transform

__all__ = [
    "CameraLike",
    "Resolution",
    "Template",
    "build_template",
    "build_templates",
    "clear_template_cache",
    "view_geometry",
]

Resolution = Literal["full", "half"]


class CameraLike(Protocol):
    """What the template needs of a camera model (CAHV, CAHVOR, CAHVORE all qualify)."""

    @property
    def xdim(self) -> int: ...

    @property
    def ydim(self) -> int: ...

    def project(self, points: npt.ArrayLike) -> tuple[FloatArray, FloatArray]: ...

    def unproject(self, uv: npt.ArrayLike) -> tuple[FloatArray, FloatArray]: ...


@dataclass(frozen=True, eq=False)
class Template:
    """A fiducial's directed-edge template in one image.

    Attributes
    ----------
    fiducial_name : str
    resolution : {"full", "half"}
        Which image the camera model describes; sets the detector's default window.
    ok : bool
        False when the plate cannot be seen (then ``reason`` says why and the arrays may be
        empty).
    reason : str
        Empty when ``ok``.
    centre_uv : (2,) ndarray
        Projection of the fiducial's centre point, the predicted detection (KVRes eq. 2).
    uv : (M, 2) ndarray
        Projected ring points (KVRes eq. 1), ring by ring, angle increasing.
    direction : (M, 2) ndarray
        Unit vectors from ``centre_uv`` to each point.
    polarity : (M,) ndarray
        The ring's polarity (+1 or -1) at each point, as floats.
    ring_index : (M,) ndarray of int
        Index of each point's ring in ``fiducial.rings``.
    ring_radius_px : (R,) ndarray
        Mean distance of each ring's points from ``centre_uv``, pixels.
    aspect_ratio : float
        Minor over major axis of the projected outermost ring, in (0, 1].
    centre_in_rover, normal_in_rover : (3,) ndarray
        The plate's centre (metres) and unit face normal under the predicted pose.
    view_angle_rad : float
        Angle between the face normal and the direction from the plate to the camera; above
        pi/2 the plate is seen from behind.
    """

    fiducial_name: str
    resolution: Resolution
    ok: bool
    reason: str
    centre_uv: FloatArray
    uv: FloatArray
    direction: FloatArray
    polarity: FloatArray
    ring_index: IntArray
    ring_radius_px: FloatArray
    aspect_ratio: float
    centre_in_rover: FloatArray
    normal_in_rover: FloatArray
    view_angle_rad: float

    @property
    def n_samples(self) -> int:
        """Number of template points M."""
        return int(self.uv.shape[0])

    @property
    def size_px(self) -> float:
        """Largest distance of a template point from the centre, pixels."""
        if self.n_samples == 0:
            return 0.0
        return float(np.max(np.linalg.norm(self.uv - self.centre_uv, axis=-1)))


def view_geometry(
    camera: CameraLike, centre_in_rover: npt.ArrayLike, normal_in_rover: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, float]:
    """Where a plate's centre projects and how obliquely its face is seen.

    Parameters
    ----------
    camera : camera model
    centre_in_rover : (3,) array_like
        Plate centre, metres.
    normal_in_rover : (3,) array_like
        Face normal (any length).

    Returns
    -------
    centre_uv : (2,) ndarray
        Image of the centre (NaN when it does not project).
    ray_origin : (3,) ndarray
        Origin of the camera ray through ``centre_uv`` (C, or C shifted along O for CAHVORE).
    view_angle_rad : float
        Angle between the unit normal and the unit vector from the centre to ``ray_origin``.
    """
    centre = as_float_array(centre_in_rover, (3,), name="centre_in_rover")
    normal = as_float_array(normal_in_rover, (3,), name="normal_in_rover")
    normal = normal / np.linalg.norm(normal)
    uv, _ = camera.project(centre)
    uv = np.asarray(uv, dtype=np.float64)
    if not np.all(np.isfinite(uv)):
        return uv, np.full(3, np.nan), math.nan
    origin, _ = camera.unproject(uv)
    origin = np.asarray(origin, dtype=np.float64)
    to_camera = origin - centre
    cos_angle = float(np.dot(to_camera, normal) / np.linalg.norm(to_camera))
    return uv, origin, math.acos(min(1.0, max(-1.0, cos_angle)))


def _empty(
    fiducial: Fiducial,
    resolution: Resolution,
    reason: str,
    centre_uv: FloatArray,
    centre: FloatArray,
    normal: FloatArray,
    view_angle_rad: float,
) -> Template:
    return Template(
        fiducial_name=fiducial.name,
        resolution=resolution,
        ok=False,
        reason=reason,
        centre_uv=centre_uv,
        uv=np.zeros((0, 2)),
        direction=np.zeros((0, 2)),
        polarity=np.zeros(0),
        ring_index=np.zeros(0, dtype=np.int64),
        ring_radius_px=np.zeros(len(fiducial.rings)),
        aspect_ratio=math.nan,
        centre_in_rover=centre,
        normal_in_rover=normal,
        view_angle_rad=view_angle_rad,
    )


@functools.lru_cache(maxsize=512)
def _rings_in_tool(
    xyz_m: tuple[float, ...],
    normal: tuple[float, ...],
    radii_m: tuple[float, ...],
    n: tuple[int, ...],
) -> FloatArray:
    """Points on every ring in the tool frame, ``n[j]`` on ring j (they depend only on the
    fiducial and the counts: cached, read-only)."""
    u, v = plane_basis(np.asarray(normal))
    parts = []
    for radius, count in zip(radii_m, n, strict=True):
        t = 2.0 * np.pi * np.arange(count) / count
        parts.append(np.asarray(xyz_m) + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v))
    points = np.concatenate(parts)
    points.flags.writeable = False
    return points


def clear_template_cache() -> None:
    """Forget the cached ring points, so the next build is a cold one (for benchmarks)."""
    _rings_in_tool.cache_clear()


def _rings_in_rover(
    fiducial: Fiducial, T_rover_from_tool: FloatArray, n: Sequence[int]
) -> FloatArray:
    key = (
        tuple(float(x) for x in fiducial.xyz_m),
        tuple(float(x) for x in fiducial.normal),
        tuple(float(ring.radius_m) for ring in fiducial.rings),
        tuple(int(k) for k in n),
    )
    return apply_transform(T_rover_from_tool, _rings_in_tool(*key))


def _projected(camera: CameraLike, points_in_rover: FloatArray) -> FloatArray | None:
    """The points' pixels, or None when any is behind the camera or does not project."""
    uv, ranges = camera.project(points_in_rover)
    uv = np.asarray(uv, dtype=np.float64)
    if not (np.all(np.isfinite(uv)) and np.all(np.asarray(ranges) > 0.0)):
        return None
    return uv


def build_template(
    fiducial: Fiducial,
    T_rover_from_tool: npt.ArrayLike,
    camera: CameraLike,
    *,
    resolution: Resolution = "full",
    samples_per_px: float = 1.0,
    min_samples: int = 16,
    max_samples: int = 2048,
    max_view_angle_deg: float = 80.0,
    min_radius_px: float = 2.0,
    margin_px: float = 2.0,
    image_size: Sequence[int] | None = None,
) -> Template:
    """Project a fiducial's rings into one image with the predicted tool pose.

    Parameters
    ----------
    fiducial : Fiducial
        Rings in the tool frame.
    T_rover_from_tool : (4, 4) array_like
        Predicted pose of the tool (arm model with deflection).
    camera : camera model
        For the image at hand (a half-resolution model for half-resolution images); used
        as is, with no rectification.
    resolution : {"full", "half"}
        Recorded on the template; the detector picks its default window from it.
    samples_per_px : float
        Points per pixel of projected ring circumference (KVRes: the sample count adapts to
        the projected size).
    min_samples, max_samples : int
        Bounds on the points per ring.
    max_view_angle_deg : float
        Plates seen more obliquely than this are reported as not visible.
    min_radius_px : float
        Plates whose outermost ring projects smaller than this are reported as too small.
    margin_px : float
        Every point must lie this far inside the image borders.
    image_size : (2,) ints, optional
        (samples, lines); default ``(camera.xdim, camera.ydim)``.

    Returns
    -------
    Template
        With ``ok=False`` and a reason when the plate is behind the camera, seen from
        behind or too obliquely, too small, or not wholly in view.

    Notes
    -----
    Points: ``x_k = T (c + r_j (cos t_k u + sin t_k v))`` with (u, v) spanning the plate
    (:func:`kvres_core.detection.fiducials.plane_basis`), projected to ``p_k`` (KVRes eq. 1); the
    centre ``c`` projects to ``p_0`` (eq. 2) and ``u_k = (p_k - p_0) / |p_k - p_0|``. Ring j
    gets ``clip(ceil(samples_per_px * L_j), min_samples, max_samples)`` points, ``L_j`` its
    projected circumference measured on a first pass of ``min_samples`` points.
    """
    T = as_float_array(T_rover_from_tool, (4, 4), name="T_rover_from_tool")
    _check_options(resolution, samples_per_px, min_samples, max_samples)
    width, height = _image_size(camera, image_size)

    centre = apply_transform(T, fiducial.xyz_m)
    normal = T[:3, :3] @ fiducial.unit_normal
    centre_uv, _, view_angle = view_geometry(camera, centre, normal)

    def fail(reason: str) -> Template:
        return _empty(fiducial, resolution, reason, centre_uv, centre, normal, view_angle)

    reason = _view_failure(camera, centre, view_angle, max_view_angle_deg)
    if reason:
        return fail(reason)
    sampled = _ring_samples(camera, fiducial, T, samples_per_px, min_samples, max_samples)
    if sampled is None:
        return fail("the plate is partly behind the camera")
    uv, counts = sampled
    rings = len(fiducial.rings)
    ring_index = np.repeat(np.arange(rings, dtype=np.int64), counts)
    starts = np.cumsum([0, *counts[:-1]])
    radii = np.add.reduceat(np.linalg.norm(uv - centre_uv, axis=-1), starts) / np.asarray(counts)

    outer = int(np.argmax([ring.radius_m for ring in fiducial.rings]))
    if radii[outer] < min_radius_px:
        return fail(f"the plate is too small ({radii[outer]:.2f} px < {min_radius_px} px)")
    low, high = -0.5 + margin_px, np.array([width, height]) - 0.5 - margin_px
    if np.any(uv < low) or np.any(uv > high):
        return fail("the plate is not wholly in view")

    offsets = uv - centre_uv
    lengths = np.linalg.norm(offsets, axis=-1)
    if np.any(lengths <= 1e-9):
        return fail("a ring projects onto the centre")
    polarity = np.array([ring.polarity for ring in fiducial.rings], dtype=np.float64)[ring_index]
    return Template(
        fiducial_name=fiducial.name,
        resolution=resolution,
        ok=True,
        reason="",
        centre_uv=centre_uv,
        uv=uv,
        direction=offsets / lengths[:, None],
        polarity=polarity,
        ring_index=ring_index,
        ring_radius_px=radii,
        aspect_ratio=_aspect_ratio(uv[ring_index == outer]),
        centre_in_rover=centre,
        normal_in_rover=normal,
        view_angle_rad=view_angle,
    )


def _check_options(
    resolution: str, samples_per_px: float, min_samples: int, max_samples: int
) -> None:
    if resolution not in ("full", "half"):
        raise ValueError(f"resolution must be 'full' or 'half', got {resolution!r}")
    if not samples_per_px > 0.0:
        raise ValueError(f"samples_per_px must be positive, got {samples_per_px!r}")
    if not 3 <= min_samples <= max_samples:
        raise ValueError(
            f"min_samples and max_samples must satisfy 3 <= min <= max, got "
            f"{min_samples!r} and {max_samples!r}"
        )


def _image_size(camera: CameraLike, image_size: Sequence[int] | None) -> tuple[int, int]:
    if image_size is None:
        image_size = (camera.xdim, camera.ydim)
    width, height = (int(s) for s in image_size)
    if width <= 0 or height <= 0:
        raise ConfigurationError(
            f"image_size is {(width, height)!r}: the camera model has no image dimensions, "
            "pass image_size=(samples, lines)"
        )
    return width, height


def _view_failure(
    camera: CameraLike, centre: FloatArray, view_angle: float, max_view_angle_deg: float
) -> str:
    """Why the plate cannot be seen from where it is ("" when it can)."""
    _, centre_range = camera.project(centre)
    if not (np.isfinite(view_angle) and float(centre_range) > 0.0):
        return "the plate is behind the camera"
    if view_angle >= math.pi / 2:
        return f"the plate is seen from behind (view angle {math.degrees(view_angle):.1f} deg)"
    if view_angle > math.radians(max_view_angle_deg):
        return (
            f"the plate is seen too obliquely (view angle {math.degrees(view_angle):.1f} deg "
            f"> {max_view_angle_deg} deg)"
        )
    return ""


def _ring_samples(
    camera: CameraLike,
    fiducial: Fiducial,
    T: FloatArray,
    samples_per_px: float,
    min_samples: int,
    max_samples: int,
) -> tuple[FloatArray, list[int]] | None:
    """Every ring's projected points and their counts; None when some lie behind the camera.

    A first pass of ``min_samples`` points each measures the projected circumferences, the
    second projects the counts they give.
    """
    rings = len(fiducial.rings)
    coarse_uv = _projected(camera, _rings_in_rover(fiducial, T, [min_samples] * rings))
    if coarse_uv is None:
        return None
    loops = coarse_uv.reshape(rings, min_samples, 2)
    steps = np.diff(loops, axis=1, append=loops[:, :1])
    circumference = np.sum(np.linalg.norm(steps, axis=-1), axis=1)
    counts = [
        int(np.clip(math.ceil(samples_per_px * float(c)), min_samples, max_samples))
        for c in circumference
    ]
    projected = _projected(camera, _rings_in_rover(fiducial, T, counts))
    if projected is None:
        return None
    return projected, counts


def _aspect_ratio(outer_uv: FloatArray) -> float:
    """Minor over major axis of the outer ring, from its second moments.

    For an ellipse sampled evenly in its parameter the covariance is A A^T / 2, whose
    eigenvalues are the squared semi-axes over 2 (perspective makes this an approximation,
    good to the plate's angular size).
    """
    eig = np.linalg.eigvalsh(np.cov(outer_uv.T, bias=True))
    return float(math.sqrt(max(eig[0], 0.0) / eig[1])) if eig[1] > 0 else math.nan


def build_templates(
    fiducials: Sequence[Fiducial],
    T_rover_from_tool: npt.ArrayLike,
    camera: CameraLike,
    **options: object,
) -> list[Template]:
    """:func:`build_template` for every fiducial of a tool (a triad, say), same options."""
    return [
        build_template(fiducial, T_rover_from_tool, camera, **options)  # type: ignore[arg-type]
        for fiducial in fiducials
    ]
