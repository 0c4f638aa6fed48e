"""Scene geometry for the renderer: rays against spheres, cylinders and ring plates.

Everything here works on rays, not pixels: ``origins`` and ``directions`` (M, 3) in the rover
frame, as a camera model's ``unproject`` gives them, so any camera model (CAHV, CAHVOR,
CAHVORE) renders the same scene. Each primitive's :meth:`hit` returns the distance along the
ray to the first visible intersection (``inf`` when missed) and :meth:`shade` the radiance at
those hits, with a Lambertian sun and sky term:

    L = albedo · (ambient + direct · max(0, n · s))                     (s: unit vector to the sun)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from kvres_core._types import FloatArray
from kvres_core.detection.fiducials import Fiducial

__all__ = [
    "Box",
    "Cylinder",
    "Lighting",
    "Plate",
    "Primitive",
    "Sphere",
    "composite",
    "lambert",
]


@dataclass(frozen=True)
class Lighting:
    """Sun direction (unit, rover frame, pointing to the sun) and the two light levels."""

    sun: tuple[float, float, float] = (-0.3, 0.4, -0.866)
    direct: float = 0.75
    ambient: float = 0.3

    def sun_vector(self) -> FloatArray:
        s = np.asarray(self.sun, dtype=np.float64)
        return s / np.linalg.norm(s)


def lambert(
    normals: FloatArray,
    albedo: FloatArray | float,
    light: Lighting,
    *,
    direct_scale: float = 1.0,
) -> FloatArray:
    """Radiance ``albedo · (ambient + k · direct · max(0, n · s))`` for unit normals (M, 3).

    ``k = direct_scale`` is the part of the direct light that is not shadowed.
    """
    cos_sun = np.clip(normals @ light.sun_vector(), 0.0, None)
    direct = light.direct * direct_scale
    return np.asarray(albedo * (light.ambient + direct * cos_sun), dtype=np.float64)


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(np.einsum("...i,...i->...", a, b), dtype=np.float64)


class Primitive:
    """Interface of a scene object: ``hit`` gives distances, ``shade`` radiance at hits."""

    bounding_centre: FloatArray
    bounding_radius: float

    def hit(self, origins: FloatArray, directions: FloatArray) -> FloatArray:
        raise NotImplementedError

    def shade(self, points: FloatArray, directions: FloatArray, light: Lighting) -> FloatArray:
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class Sphere(Primitive):
    """A sphere of ``radius_m`` about ``centre`` with a uniform albedo."""

    centre: FloatArray
    radius_m: float
    albedo: float = 0.5

    @property
    def bounding_centre(self) -> FloatArray:  # type: ignore[override]
        return np.asarray(self.centre, dtype=np.float64)

    @property
    def bounding_radius(self) -> float:  # type: ignore[override]
        return self.radius_m

    def hit(self, origins: FloatArray, directions: FloatArray) -> FloatArray:
        # |o + t d - c|^2 = r^2 with |d| ~ 1: t = -b - sqrt(b^2 - (|o - c|^2 - r^2) / a) ...
        oc = origins - self.centre
        a = _dot(directions, directions)
        b = _dot(oc, directions)
        c = _dot(oc, oc) - self.radius_m**2
        disc = b * b - a * c
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(disc)) / a
        return np.where((disc >= 0.0) & (t > 0.0), t, np.inf)

    def shade(self, points: FloatArray, directions: FloatArray, light: Lighting) -> FloatArray:
        normals = (points - self.centre) / self.radius_m
        return lambert(normals, self.albedo, light)


def _frame_from_axis(w: FloatArray) -> FloatArray:
    """Rotation (3, 3) whose rows are two unit vectors normal to ``w`` and ``w`` itself."""
    ref = np.array([0.0, 0.0, 1.0]) if abs(w[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(w, ref)
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(w, u), w])


@dataclass(frozen=True, eq=False)
class Cylinder(Primitive):
    """A closed cylinder from ``start`` to ``end`` of ``radius_m``.

    ``stripes`` > 0 modulates the albedo around the axis (wheel cleats, cable bundles);
    ``direct_scale`` is the fraction of the direct sunlight that reaches it (0 under the
    rover's deck).
    """

    start: FloatArray
    end: FloatArray
    radius_m: float
    albedo: float = 0.5
    stripes: int = 0
    cap_albedo: float | None = None
    direct_scale: float = 1.0
    length_m: float = field(init=False)
    frame: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        w = np.asarray(self.end, dtype=np.float64) - np.asarray(self.start, dtype=np.float64)
        length = float(np.linalg.norm(w))
        object.__setattr__(self, "length_m", length)
        object.__setattr__(self, "frame", _frame_from_axis(w / length))

    @property
    def bounding_centre(self) -> FloatArray:  # type: ignore[override]
        return np.asarray(0.5 * (self.start + self.end), dtype=np.float64)

    @property
    def bounding_radius(self) -> float:  # type: ignore[override]
        return 0.5 * self.length_m + self.radius_m

    def hit(self, origins: FloatArray, directions: FloatArray) -> FloatArray:
        # In the cylinder's frame (x, y across, z along the axis) the side is x^2 + y^2 = r^2:
        # a t^2 + 2 b t + c = 0 with a = dx^2 + dy^2, b = px dx + py dy, c = px^2 + py^2 - r^2.
        p = (origins - self.start) @ self.frame.T
        d = directions @ self.frame.T
        px, py, pz = p[:, 0], p[:, 1], p[:, 2]
        dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
        r2 = self.radius_m**2
        a = dx * dx + dy * dy
        b = px * dx + py * dy
        c = px * px + py * py - r2
        disc = b * b - a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            t_side = (-b - np.sqrt(disc)) / a
            s = pz + t_side * dz
            side_ok = (disc >= 0.0) & (t_side > 0.0) & (s >= 0.0) & (s <= self.length_m)
            best = np.where(side_ok, t_side, np.inf)
            for s_cap in (0.0, self.length_m):
                t_cap = (s_cap - pz) / dz
                qx, qy = px + t_cap * dx, py + t_cap * dy
                cap_ok = (t_cap > 0.0) & (qx * qx + qy * qy <= r2) & (t_cap < best)
                best = np.where(cap_ok, t_cap, best)
        return np.asarray(best, dtype=np.float64)

    def shade(self, points: FloatArray, directions: FloatArray, light: Lighting) -> FloatArray:
        local = (points - self.start) @ self.frame.T
        s = local[:, 2]
        r = np.hypot(local[:, 0], local[:, 1])
        length = self.length_m
        on_cap = (s < 1e-7) | (s > length - 1e-7) | (r < self.radius_m * 0.999)
        w = self.frame[2]
        radial = (local[:, :2] / np.maximum(r, 1e-12)[:, None]) @ self.frame[:2]
        normals = np.where(on_cap[:, None], np.where((s < 0.5 * length)[:, None], -w, w), radial)
        albedo = np.full(len(points), self.albedo)
        if self.stripes:
            angle = np.arctan2(local[:, 1], local[:, 0])
            albedo *= np.where(np.cos(self.stripes * angle) > 0.6, 0.55, 1.0)
        if self.cap_albedo is not None:
            albedo = np.where(on_cap, self.cap_albedo, albedo)
        return lambert(normals, albedo, light, direct_scale=self.direct_scale)


@dataclass(frozen=True, eq=False)
class Box(Primitive):
    """A box of half-sizes ``half_m`` about ``centre``, edges along ``axes`` (rows, unit).

    The rover's body and deck; ``direct_scale`` as for :class:`Cylinder`.
    """

    centre: FloatArray
    half_m: FloatArray
    axes: FloatArray = field(default_factory=lambda: np.eye(3))
    albedo: float = 0.3
    direct_scale: float = 1.0

    @property
    def bounding_centre(self) -> FloatArray:  # type: ignore[override]
        return np.asarray(self.centre, dtype=np.float64)

    @property
    def bounding_radius(self) -> float:  # type: ignore[override]
        return float(np.linalg.norm(self.half_m))

    def hit(self, origins: FloatArray, directions: FloatArray) -> FloatArray:
        # slabs: the ray is inside the box between max(t_near) and min(t_far) over the 3 axes
        p = (origins - self.centre) @ self.axes.T
        d = directions @ self.axes.T
        half = np.asarray(self.half_m, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t1 = (-half - p) * inv
            t2 = (half - p) * inv
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        # (a ray in a slab's plane gives nan there, and misses: comparisons with nan fail)
        t_near = np.maximum(np.maximum(lo[:, 0], lo[:, 1]), lo[:, 2])
        t_far = np.minimum(np.minimum(hi[:, 0], hi[:, 1]), hi[:, 2])
        ok = (t_near <= t_far) & (t_near > 0.0)
        return np.where(ok, t_near, np.inf)

    def shade(self, points: FloatArray, directions: FloatArray, light: Lighting) -> FloatArray:
        local = (points - self.centre) @ self.axes.T / np.asarray(self.half_m)
        face = np.argmax(np.abs(local), axis=1)
        sign = np.sign(local[np.arange(len(points)), face])
        normals = self.axes[face] * sign[:, None]
        return lambert(normals, self.albedo, light, direct_scale=self.direct_scale)


@dataclass(frozen=True, eq=False)
class Plate(Primitive):
    """A fiducial's face: a disc of concentric rings seen only from the side it faces.

    Parameters
    ----------
    fiducial : Fiducial
        Rings and polarities (dataset.json).
    centre, normal, axis_u : (3,) ndarray
        Centre, unit face normal and an in-plane unit axis, rover frame.
    radius_m : float
        Radius of the plate around the outermost ring.
    base_albedo : float
        Albedo just outside the outermost ring.
    contrast : float
        Albedo step across each ring; the inside is brighter by it for polarity +1.
    highlight : (u_m, v_m, radius_m, gain) or None
        A specular sun glint on the metal, a Gaussian spot in plate coordinates.
    shadow : (angle_rad, offset_m, depth) or None
        A straight shadow edge across the plate: points with ``x·(cos, sin) > offset`` get
        only ``depth`` of the direct light.
    """

    fiducial: Fiducial
    centre: FloatArray
    normal: FloatArray
    axis_u: FloatArray
    radius_m: float
    base_albedo: float = 0.62
    contrast: float = 0.34
    highlight: tuple[float, float, float, float] | None = None
    shadow: tuple[float, float, float] | None = None
    albedos: tuple[float, ...] = field(init=False)

    def __post_init__(self) -> None:
        # Walk inwards across the rings: each polarity says whether the inside is brighter.
        rings = sorted(self.fiducial.rings, key=lambda ring: -ring.radius_m)
        level, levels = self.base_albedo, [self.base_albedo]
        for ring in rings:
            level = level + ring.polarity * self.contrast
            levels.append(level)
        lo, hi = min(levels), max(levels)
        if lo < 0.04 or hi > 0.98:  # keep the pattern physical: shift it into (0, 1)
            shift = 0.04 - lo if lo < 0.04 else 0.98 - hi
            levels = [v + shift for v in levels]
        object.__setattr__(self, "albedos", tuple(levels))

    @property
    def bounding_centre(self) -> FloatArray:  # type: ignore[override]
        return np.asarray(self.centre, dtype=np.float64)

    @property
    def bounding_radius(self) -> float:  # type: ignore[override]
        return self.radius_m

    def _axes(self) -> tuple[FloatArray, FloatArray]:
        v = np.cross(self.normal, self.axis_u)
        return self.axis_u, v

    def hit(self, origins: FloatArray, directions: FloatArray) -> FloatArray:
        dn = directions @ self.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((self.centre - origins) @ self.normal) / dn
        points = origins + t[:, None] * directions
        rel = points - self.centre
        inside = _dot(rel, rel) <= self.radius_m**2
        return np.where((dn < 0.0) & (t > 0.0) & inside, t, np.inf)

    def albedo_at(self, x_m: FloatArray, y_m: FloatArray) -> FloatArray:
        """Albedo of the ring pattern at plate coordinates (m) about the centre."""
        rho = np.hypot(x_m, y_m)
        radii = sorted((ring.radius_m for ring in self.fiducial.rings), reverse=True)
        albedo = np.full(rho.shape, self.albedos[0])
        for k, radius in enumerate(radii):
            albedo = np.where(rho < radius, self.albedos[k + 1], albedo)
        return albedo

    def zones(self, points: FloatArray) -> npt.NDArray[np.intp]:
        """Which part of the pattern each point (M, 3) on the plate lies in, as an integer.

        The number of rings around it, plus 100 on the shadowed side of a shadow edge: two
        points in the same zone have the same albedo and light.
        """
        u, v = self._axes()
        rel = points - self.centre
        x, y = rel @ u, rel @ v
        rho = np.hypot(x, y)
        zone = np.zeros(len(points), dtype=np.intp)
        for ring in self.fiducial.rings:
            zone += rho < ring.radius_m
        if self.shadow is not None:
            angle, offset, _ = self.shadow
            zone += 100 * (x * np.cos(angle) + y * np.sin(angle) > offset)
        return zone

    def shade(self, points: FloatArray, directions: FloatArray, light: Lighting) -> FloatArray:
        u, v = self._axes()
        rel = points - self.centre
        x, y = rel @ u, rel @ v
        albedo = self.albedo_at(x, y)
        cos_sun = max(0.0, float(self.normal @ light.sun_vector()))
        direct = np.full(len(points), light.direct * cos_sun)
        if self.shadow is not None:
            angle, offset, depth = self.shadow
            shaded = x * np.cos(angle) + y * np.sin(angle) > offset
            direct = np.where(shaded, direct * depth, direct)
        radiance = albedo * (light.ambient + direct)
        if self.highlight is not None:
            hu, hv, hr, gain = self.highlight
            radiance = radiance + gain * np.exp(-0.5 * ((x - hu) ** 2 + (y - hv) ** 2) / hr**2)
        return np.asarray(radiance, dtype=np.float64)


def composite(
    primitives: Sequence[Primitive],
    origins: FloatArray,
    directions: FloatArray,
    light: Lighting,
    *,
    candidates: Sequence[npt.NDArray[np.intp] | None] | None = None,
    common_origin: tuple[FloatArray, float] | None = None,
    unit: bool = False,
    limit: FloatArray | None = None,
) -> tuple[FloatArray, npt.NDArray[np.bool_], npt.NDArray[np.intp], FloatArray]:
    """Nearest hit of each ray among ``primitives``.

    ``candidates[k]``, when given, lists the only rays that primitive k may hit (from its
    bounding box in the image), which saves testing the others. ``common_origin`` = (point,
    spread) says that every origin lies within ``spread`` of ``point`` (a camera's C and its
    pupil's travel), and ``unit`` that the directions are unit vectors; both save work.
    ``limit`` (M,) is the distance of something already there along each ray (the rover's
    deck in the background): only nearer hits count.

    Returns
    -------
    radiance : (M,) ndarray
        Radiance of the nearest hit (0 where nothing is hit).
    hit : (M,) bool ndarray
    index : (M,) int ndarray
        Index of the primitive hit, -1 where none.
    depth : (M,) ndarray
        Distance along the ray to the hit (``limit``, or inf, where none).
    """
    m = len(origins)
    best = np.full(m, np.inf) if limit is None else np.array(limit, dtype=np.float64)
    index = np.full(m, -1, dtype=np.intp)
    if m == 0:
        return np.zeros(0), np.zeros(0, dtype=bool), index, best
    # Cull by bounding spheres first, against one common origin (CAHVORE's ray origins move by
    # a few millimetres with the pupil; the spread is added to each bounding radius).
    if common_origin is None:
        origin0 = origins.mean(axis=0)
        spread = float(np.sqrt(np.max(np.sum((origins - origin0) ** 2, axis=1)))) + 1e-4
    else:
        origin0, spread = common_origin
    unit_dirs = directions if unit else directions / np.linalg.norm(directions, axis=1)[:, None]
    if not primitives:
        return np.zeros(m), index >= 0, index, best
    # distance along each ray to the point nearest each bounding centre, all at once (M, P)
    centres = np.array([prim.bounding_centre for prim in primitives]) - origin0
    along_all = unit_dirs @ centres.T
    for k, prim in enumerate(primitives):
        pool = candidates[k] if candidates is not None else None
        if pool is not None and pool.size == 0:
            continue
        oc = centres[k]
        along = along_all[:, k] if pool is None else along_all[pool, k]
        radius = prim.bounding_radius + spread
        # the ray passes the centre closer than the radius, and not wholly behind its origin
        near = along > -radius
        near &= along * along >= float(oc @ oc) - radius**2
        cand = np.flatnonzero(near)
        if pool is not None:
            cand = pool[cand]
        if cand.size == 0:
            continue
        t = prim.hit(origins[cand], directions[cand])
        closer = t < best[cand]
        sel = cand[closer]
        best[sel] = t[closer]
        index[sel] = k
    radiance = np.zeros(m)
    for k, prim in enumerate(primitives):
        sel = np.flatnonzero(index == k)
        if sel.size:
            pts = origins[sel] + best[sel, None] * directions[sel]
            radiance[sel] = prim.shade(pts, directions[sel], light)
    return radiance, index >= 0, index, best
