"""What every JPL camera model shares: vector fields, value semantics, validation, internals.

The models are frozen dataclasses whose vector fields are read-only float64 arrays of shape
(3,). Two models are equal when they are of the same class and every field is identical
(``np.array_equal``); equal models hash alike, so a model can key a dict or a cache.

The small vector helpers below spell out cmod's ``dot3`` / ``cross3`` / ``mag3`` component by
component, in cmod's order of operations, so that results agree with JPL's library to the
last few ulps rather than to whatever order a BLAS call would pick.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, NamedTuple, Self, overload

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray

__all__ = ["EPSILON", "FloatArray", "Internal", "ModelBase", "cahv_internal"]


EPSILON = 1e-15
"""cmod's EPSILON: the threshold of its degenerate-case tests (linearity sign, divisors)."""


# --- cmod-order vector algebra over leading axes ------------------------------------------


def dot(a: FloatArray, b: FloatArray) -> FloatArray:
    """a . b over the last axis, summed left to right like cmod's dot3."""
    out: FloatArray = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]
    return out


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b over the last axis (cmod's cross3)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def norm(a: FloatArray) -> FloatArray:
    """|a| over the last axis (cmod's mag3)."""
    out: FloatArray = np.sqrt(dot(a, a))
    return out


def outer(a: FloatArray, b: FloatArray) -> FloatArray:
    """a b^T, (..., 3, 3) (cmod's mult313)."""
    out: FloatArray = a[..., :, None] * b[..., None, :]
    return out


def vecmat(v: FloatArray, m: FloatArray) -> FloatArray:
    """Row vector times matrix, v^T M (cmod's mult133)."""
    out: FloatArray = np.einsum("...i,...ij->...j", v, m)
    return out


def matvec(m: FloatArray, v: FloatArray) -> FloatArray:
    """Matrix times column vector, M v (cmod's mult331)."""
    out: FloatArray = np.einsum("...ij,...j->...i", m, v)
    return out


def scaled(s: FloatArray, v: FloatArray) -> FloatArray:
    """s * v with s of shape (...) and v of shape (..., k) or (k,)."""
    out: FloatArray = s[..., None] * v
    return out


IDENTITY: FloatArray = np.eye(3)
IDENTITY.setflags(write=False)


# --- internal parameters ------------------------------------------------------------------


class Internal(NamedTuple):
    """The internal parameters of the CAHV part of a model (cmod_cahv_internal).

    ``hs``, ``vs`` are the horizontal and vertical focal lengths in pixels, ``hc``, ``vc``
    the image coordinates of the A axis, ``theta`` the angle between the image axes in
    radians (about -pi/2 for a right-handed camera with square pixels).
    """

    hs: float
    hc: float
    vs: float
    vc: float
    theta: float


def cahv_internal(a: FloatArray, h: FloatArray, v: FloatArray) -> Internal:
    """hs = |A x H|, hc = A.H, vs = |A x V|, vc = A.V, theta = atan2((VxH).A, (AxV).(AxH))."""
    axh = cross(a, h)
    axv = cross(a, v)
    return Internal(
        hs=float(norm(axh)),
        hc=float(dot(a, h)),
        vs=float(norm(axv)),
        vc=float(dot(a, v)),
        theta=math.atan2(float(dot(cross(v, h), a)), float(dot(axv, axh))),
    )


# --- the shared base class ----------------------------------------------------------------


def _frozen_vector(value: Any, name: str) -> FloatArray:
    array = np.array(as_float_array(value, (3,), name=name), dtype=np.float64, copy=True)
    array.setflags(write=False)
    return array


def _dimension(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(
            f"{name} must be an integer number of pixels (-1 if unknown), got {value!r}"
        )
    if value < -1:
        raise ValueError(f"{name} must be >= -1 (-1 means unknown), got {value!r}")
    return int(value)


@dataclass(frozen=True, eq=False, init=False)
class ModelBase:
    """Fields and behaviour common to CAHV, CAHVOR and CAHVORE (not used on its own).

    Parameters
    ----------
    c : (3,) array_like
        Position of the camera's projection centre, metres, in the model's frame.
    a : (3,) array_like
        Axis: the unit normal of the image plane (used exactly as given, never
        renormalised, as cmod does).
    h, v : (3,) array_like
        Horizontal and vertical vectors, pixels: x = (p.H)/(p.A), y = (p.V)/(p.A).
    xdim, ydim : int, keyword-only
        Image width (columns) and height (rows) in pixels, -1 when unknown.

    The vectors are copied into read-only float64 arrays.
    """

    c: FloatArray
    a: FloatArray
    h: FloatArray
    v: FloatArray
    xdim: int = field(default=-1, kw_only=True)
    ydim: int = field(default=-1, kw_only=True)

    vector_fields: ClassVar[tuple[str, ...]] = ("c", "a", "h", "v")
    scalar_fields: ClassVar[tuple[str, ...]] = ("xdim", "ydim")

    def __init__(
        self,
        c: npt.ArrayLike,
        a: npt.ArrayLike,
        h: npt.ArrayLike,
        v: npt.ArrayLike,
        *,
        xdim: int = -1,
        ydim: int = -1,
    ) -> None:
        self._assign(c=c, a=a, h=h, v=v, xdim=xdim, ydim=ydim)

    def _assign(self, **values: Any) -> None:
        """Validate and set every field (the dataclass is frozen, hence object.__setattr__)."""
        for name in self.vector_fields:
            object.__setattr__(self, name, _frozen_vector(values[name], name))
        for name in ("xdim", "ydim"):
            object.__setattr__(self, name, _dimension(values[name], name))
        for name in self.scalar_fields:
            if name not in ("xdim", "ydim"):
                object.__setattr__(self, name, values[name])
        self._check_model()

    def _check_model(self) -> None:
        """Class-specific checks of the fields; raise ValueError naming the field."""

    def _key(self) -> tuple[Any, ...]:
        return (
            type(self).__name__,
            *(getattr(self, name).tobytes() for name in self.vector_fields),
            *(getattr(self, name) for name in self.scalar_fields),
        )

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, n), getattr(other, n)) for n in self.vector_fields
        ) and all(getattr(self, n) == getattr(other, n) for n in self.scalar_fields)

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        parts = [f"{n}={getattr(self, n).tolist()!r}" for n in self.vector_fields]
        parts += [f"{n}={getattr(self, n)!r}" for n in self.scalar_fields]
        return f"{type(self).__name__}({', '.join(parts)})"

    def replace(self, **changes: Any) -> Self:
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def internal(self) -> Internal:
        """hs, hc, vs, vc, theta of the model's CAHV part (cmod_cahv_internal)."""
        return cahv_internal(self.a, self.h, self.v)

    # --- projection, shared front end ---------------------------------------------------

    @overload
    def project(
        self, points: npt.ArrayLike, *, jacobian: Literal[False] = ...
    ) -> tuple[FloatArray, FloatArray]: ...

    @overload
    def project(
        self, points: npt.ArrayLike, *, jacobian: Literal[True]
    ) -> tuple[FloatArray, FloatArray, FloatArray]: ...

    def project(
        self, points: npt.ArrayLike, *, jacobian: bool = False
    ) -> tuple[FloatArray, FloatArray] | tuple[FloatArray, FloatArray, FloatArray]:
        """Project 3D points to image coordinates (cmod 3D->2D).

        Parameters
        ----------
        points : (..., 3) array_like
            Points in the model's frame, metres.
        jacobian : bool
            Also return the partial derivatives of uv with respect to the points.

        Returns
        -------
        uv : (..., 2) ndarray
            (sample, line) = (x, y) image coordinates, 0-based, pixels.
        range : (...) ndarray
            cmod's "range along A" (see the class notes: for CAHVOR and CAHVORE it is the
            distorted point's, not a distance to use).
        duv_dpoints : (..., 2, 3) ndarray, only when ``jacobian`` is true
            Row i is d uv[i] / d points, computed with cmod's formulas.

        Notes
        -----
        Points on the camera's plane (range 0) and, for CAHVORE, points beyond the model's
        reach (theta * |linearity| >= pi/2) give NaN or infinite coordinates.
        """
        p = as_float_array(points, ("*", 3), name="points", finite=False)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            uv, rng, jac = self._project(p, jacobian)
        if jacobian:
            if jac is None:  # pragma: no cover - every subclass returns it when asked
                raise RuntimeError("jacobian requested but not computed")
            return uv, rng, jac
        return uv, rng

    @overload
    def unproject(
        self, uv: npt.ArrayLike, *, jacobian: Literal[False] = ...
    ) -> tuple[FloatArray, FloatArray]: ...

    @overload
    def unproject(
        self, uv: npt.ArrayLike, *, jacobian: Literal[True]
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]: ...

    def unproject(
        self, uv: npt.ArrayLike, *, jacobian: bool = False
    ) -> tuple[FloatArray, FloatArray] | tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Back-project image coordinates to rays (cmod 2D->3D).

        Parameters
        ----------
        uv : (..., 2) array_like
            (sample, line) image coordinates, 0-based, pixels.
        jacobian : bool
            Also return the partial derivatives of the ray origin and direction.

        Returns
        -------
        origin : (..., 3) ndarray
            Ray origin: C, or for CAHVORE the shifted entrance pupil C + s*O.
        direction : (..., 3) ndarray
            Ray direction pointing into the scene (unit for CAHV and CAHVOR; for CAHVORE
            unit to the accuracy of |O|).
        dorigin_duv, ddirection_duv : (..., 3, 2) ndarray, only when ``jacobian`` is true
            Column j is the derivative with respect to uv[j], computed with cmod's formulas
            (for CAHVOR the direction partial is cmod's, taken before renormalisation).
        """
        q = as_float_array(uv, ("*", 2), name="uv", finite=False)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            origin, direction, dorigin, ddirection = self._unproject(q, jacobian)
        if jacobian:
            if dorigin is None or ddirection is None:  # pragma: no cover
                raise RuntimeError("jacobian requested but not computed")
            return origin, direction, dorigin, ddirection
        return origin, direction

    def _project(
        self, points: FloatArray, jacobian: bool
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        raise NotImplementedError

    def _unproject(
        self, uv: FloatArray, jacobian: bool
    ) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]:
        raise NotImplementedError


def ray_basis(model: ModelBase, uv: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """f = V - y*A, g = H - x*A and f x g: the undistorted ray of a pixel, unscaled."""
    x = uv[..., 0]
    y = uv[..., 1]
    f = model.v - scaled(y, model.a)
    g = model.h - scaled(x, model.a)
    return f, g, cross(f, g)
