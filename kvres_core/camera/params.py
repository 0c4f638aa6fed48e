"""A gauge-free parameter vector of a camera model, for least-squares refits.

A CAHV model has 12 numbers but 11 degrees of freedom (A, H and V can be scaled together),
and O of CAHVOR/CAHVORE is a direction. Fitting the raw vectors would leave a gauge (a
direction in parameter space that changes nothing) and make the normal equations singular.
:class:`CameraParametrisation` describes a model by the numbers a camera has instead, in
this order (names in :attr:`CameraParametrisation.names`):

===========  =====  =====================================================================
name         unit   meaning
===========  =====  =====================================================================
c_x .. c_z   m      C, the projection centre
rot_x .. z   rad    rotation vector of the camera relative to the starting model, in the
                    model's frame, about C (turns A, H, V and O together)
hs, vs       px     focal lengths: |A x H| and |A x V| for unit A
hc, vc       px     image coordinates of the A axis: A.H and A.V for unit A
theta        rad    angle between the image axes, as cmod_cahv_internal (about -pi/2)
o_rot_1, _2  rad    O turned from its start about two axes normal to it (the first the
                    part of the starting horizontal image direction normal to O)
r0 .. r2     -      R, radial distortion
e0 .. e2     m      E, entrance-pupil motion (CAHVORE)
===========  =====  =====================================================================

The magnitudes of A and O (1 to within 1e-7 in real labels) are held at their starting
values: they are gauges. So is r0: for CAHVOR, P' - C = ((1 + r0) I - r0 O O^T)(P - C) + ...
is a linear map of P - C, which a change of A, H and V (the rotation and the five
intrinsics) reproduces exactly; for CAHVORE a change of r0 together with r1 and r2 does the
same. r0 is therefore in the full vector but never free. The model type and linearity of a
CAHVORE are not fitted.

A subset frees only some parameters: ``"pose"`` (C and the rotation), ``"pose+intrinsics"``
(and hs, hc, vs, vc, theta) or ``"all"`` (and o_rot_1, o_rot_2, r1, r2, and e0..e2 where
the class has them); ``fixed`` names further ones to hold.

``to_model(from_model(m).vector())`` returns ``m`` exactly: the decomposition's rounding
residual (a few ulps) is carried along as a constant offset.

>>> from kvres_core.camera import CAHV
>>> cam = CAHV([0, 0, 0], [0, 0, 1], [100, 0, 50], [0, 100, 40])
>>> par = CameraParametrisation.from_model(cam, subset="pose+intrinsics")
>>> par.names
('c_x', 'c_y', 'c_z', 'rot_x', 'rot_y', 'rot_z', 'hs', 'hc', 'vs', 'vc', 'theta')
>>> par.to_model(par.vector()) == cam
True
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal, TypeAlias

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray
from kvres_core.camera.cahv import CAHV
from kvres_core.camera.cahvor import CAHVOR
from kvres_core.camera.cahvore import CAHVORE
from kvres_core.transforms import matrix_from_rotvec

__all__ = ["PARAMETER_NAMES", "CameraParametrisation", "Subset"]

Subset: TypeAlias = Literal["pose", "pose+intrinsics", "all"]
Model: TypeAlias = CAHV | CAHVOR | CAHVORE

POSE_NAMES = ("c_x", "c_y", "c_z", "rot_x", "rot_y", "rot_z")
INTRINSIC_NAMES = ("hs", "hc", "vs", "vc", "theta")
CAHVOR_NAMES = ("o_rot_1", "o_rot_2", "r0", "r1", "r2")
CAHVORE_NAMES = ("e0", "e1", "e2")

PARAMETER_NAMES: dict[type, tuple[str, ...]] = {
    CAHV: POSE_NAMES + INTRINSIC_NAMES,
    CAHVOR: POSE_NAMES + INTRINSIC_NAMES + CAHVOR_NAMES,
    CAHVORE: POSE_NAMES + INTRINSIC_NAMES + CAHVOR_NAMES + CAHVORE_NAMES,
}
"""Every parameter of each class, in vector order."""

_SUBSETS: dict[str, tuple[str, ...]] = {
    "pose": POSE_NAMES,
    "pose+intrinsics": POSE_NAMES + INTRINSIC_NAMES,
    # r0 is a gauge (see the module notes), so no subset frees it
    "all": POSE_NAMES + INTRINSIC_NAMES + ("o_rot_1", "o_rot_2", "r1", "r2") + CAHVORE_NAMES,
}


def _unit(vector: FloatArray) -> tuple[float, FloatArray]:
    magnitude = float(np.linalg.norm(vector))
    if not magnitude > 0.0:
        raise ValueError(f"cannot parametrise a model with a zero vector, got {vector.tolist()}")
    return magnitude, vector / magnitude


@dataclass(frozen=True)
class _Frame:
    """The starting model taken apart: unit axes and magnitudes that stay fixed."""

    a_norm: float
    frame: FloatArray  # columns: horizontal unit h, a x h, unit a
    o_norm: float
    o_unit: FloatArray
    o_axes: FloatArray  # rows: the two axes O turns about

    @classmethod
    def of(cls, model: Model) -> tuple[_Frame, FloatArray]:
        """The frame of ``model`` and its full parameter vector."""
        a_norm, a_hat = _unit(model.a)
        h_par = float(model.h @ a_hat)
        hs0, h_hat = _unit(model.h - h_par * a_hat)
        v_par = float(model.v @ a_hat)
        vs0, v_hat = _unit(model.v - v_par * a_hat)
        g_hat = np.cross(a_hat, h_hat)
        frame = np.column_stack([h_hat, g_hat, a_hat])
        # cmod's theta = atan2((V x H).A, (A x V).(A x H)) = -(angle from h to v about a)
        theta = -float(np.arctan2(v_hat @ g_hat, v_hat @ h_hat))
        values = [*model.c, 0.0, 0.0, 0.0]
        values += [hs0 / a_norm, h_par / a_norm, vs0 / a_norm, v_par / a_norm, theta]
        o_norm, o_unit = 1.0, a_hat
        o_axes = frame[:, :2].T.copy()
        if isinstance(model, CAHVOR | CAHVORE):
            o_norm, o_unit = _unit(model.o)
            _, axis_1 = _unit(h_hat - float(h_hat @ o_unit) * o_unit)
            o_axes = np.stack([axis_1, np.cross(o_unit, axis_1)])
            values += [0.0, 0.0, *model.r]
        if isinstance(model, CAHVORE):
            values += [*model.e]
        return cls(a_norm, frame, o_norm, o_unit, o_axes), np.array(values, dtype=np.float64)

    def vectors(self, full: FloatArray) -> dict[str, FloatArray]:
        """The model's vector fields from a full parameter vector (before the offset)."""
        rotation = matrix_from_rotvec(np.array(full[3:6]))  # scipy wants writeable
        frame = rotation @ self.frame
        h_hat, g_hat, a_hat = frame[:, 0], frame[:, 1], frame[:, 2]
        hs, hc, vs, vc, theta = full[6:11]
        v_hat = np.cos(theta) * h_hat - np.sin(theta) * g_hat
        out = {
            "c": full[0:3].copy(),
            "a": self.a_norm * a_hat,
            "h": self.a_norm * (hc * a_hat + hs * h_hat),
            "v": self.a_norm * (vc * a_hat + vs * v_hat),
        }
        if full.size > 11:
            turn = matrix_from_rotvec(
                np.array(full[11] * self.o_axes[0] + full[12] * self.o_axes[1])
            )
            out["o"] = self.o_norm * (rotation @ (turn @ self.o_unit))
            out["r"] = full[13:16].copy()
        if full.size > 16:
            out["e"] = full[16:19].copy()
        return out


@dataclass(frozen=True, eq=False)
class CameraParametrisation:
    """Free parameters of a camera model around a starting model (see the module notes).

    Build it with :meth:`from_model`; :meth:`vector` gives the starting free parameters,
    :meth:`to_model` the model of any free-parameter vector.

    Attributes
    ----------
    reference : CAHV, CAHVOR or CAHVORE
        The starting model.
    names : tuple of str
        The free parameters, in vector order.
    """

    reference: Model
    names: tuple[str, ...]
    _frame: _Frame
    _start: FloatArray
    _start_vectors: dict[str, FloatArray]
    _free: npt.NDArray[np.intp]

    @classmethod
    def from_model(
        cls, model: Model, subset: Subset = "all", *, fixed: Iterable[str] = ()
    ) -> CameraParametrisation:
        """Parametrise ``model``, freeing the parameters of ``subset`` except ``fixed``.

        Raises ``ValueError`` for an unknown subset or a fixed name the model does not have.
        """
        if subset not in _SUBSETS:
            raise ValueError(
                f"subset must be one of {', '.join(map(repr, _SUBSETS))}, got {subset!r}"
            )
        every = PARAMETER_NAMES[type(model)]
        held = tuple(fixed)
        unknown = [name for name in held if name not in every]
        if unknown:
            raise ValueError(
                f"fixed names {unknown!r} are not parameters of a {type(model).__name__}; "
                f"they are {', '.join(every)}"
            )
        names = tuple(n for n in every if n in _SUBSETS[subset] and n not in held)
        frame, start = _Frame.of(model)
        start.setflags(write=False)
        free = np.array([every.index(n) for n in names], dtype=np.intp)
        return cls(model, names, frame, start, frame.vectors(start), free)

    @property
    def size(self) -> int:
        """Number of free parameters."""
        return len(self.names)

    @property
    def all_names(self) -> tuple[str, ...]:
        """Every parameter of the model's class, free or not, in full-vector order."""
        return PARAMETER_NAMES[type(self.reference)]

    def vector(self) -> FloatArray:
        """The free parameters of the starting model, shape (size,)."""
        return np.array(self._start[self._free], dtype=np.float64)

    def full_vector(self, vector: npt.ArrayLike) -> FloatArray:
        """Every parameter (:attr:`all_names` order) with the free ones set from ``vector``."""
        free = as_float_array(vector, (self.size,), name="vector")
        full = np.array(self._start, dtype=np.float64)
        full[self._free] = free
        return full

    def to_model(self, vector: npt.ArrayLike) -> Model:
        """The model of a free-parameter vector (size,); the starting vector gives the start."""
        built = self._frame.vectors(self.full_vector(vector))
        ref = self.reference
        # ref + (G(p) - G(p0)): exact at p0, and the rounding residual of the decomposition
        # (a few ulps) does not depend on p
        changes = {
            name: getattr(ref, name) + (built[name] - self._start_vectors[name]) for name in built
        }
        return ref.replace(**changes)

    def as_dict(self, vector: npt.ArrayLike) -> dict[str, float]:
        """The free parameters by name, for reports."""
        free = as_float_array(vector, (self.size,), name="vector")
        return dict(zip(self.names, (float(x) for x in free), strict=True))
