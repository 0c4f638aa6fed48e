"""A batch of measured target positions, the input of the diagnosis.

:class:`Measurements` holds, per pose, the commanded joint angles, the sol and either the
image positions of a target in both cameras (``kind == "image"``: the vector
[u_left, v_left, u_right, v_right] in pixels) or its 3D position in the rover frame
(``kind == "points"``, metres: e.g. the tool positions a flight software reported), with the
factors an analyst looks at (attitude, local time, temperature). The predictions a world makes
for them are in :mod:`kvres_core.diagnosis.causes`; :mod:`kvres_core.diagnosis.results` builds them
from the pipeline's accepted detections.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import BoolArray, FloatArray

__all__ = ["Measurements"]


def _optional(value: npt.ArrayLike | None, n: int, name: str) -> FloatArray | None:
    if value is None:
        return None
    return as_float_array(value, (n,), name=name, finite=False)


@dataclass(frozen=True, eq=False)
class Measurements:
    """A batch of N measured target positions and the poses they were taken at.

    Parameters
    ----------
    joint_angles : (N, J) array_like
        Commanded joint angles, radians.
    sol : (N,) array_like
    fiducial : sequence of N str
        Which target each row measures (a name of the world's targets).
    uv_left, uv_right : (N, 2) array_like, optional
        Measured image positions (pixels, at the image's resolution); NaN where missing.
    points_m : (N, 3) array_like, optional
        Measured 3D positions in the rover frame (metres); give these or the image positions.
    half : (N,) array_like of bool, optional
        Half-resolution images (default all full).
    attitude_rad : (N, 2) array_like, optional
        Rover (roll, pitch).
    lmst_h, temperature_c : (N,) array_like, optional
        Local time and temperature (NaN where unknown); used only to show structure.
    pose_id : sequence of N str, optional
    normal_in_rover : (N, 3) array_like, optional
        The target's measured unit normal, rover frame (image measurements of ring plates,
        :func:`kvres_core.detection.plate_normal.measure_plate_normal`); NaN where none was
        measured or it was not observable.
    normal_stderr_rad : (N,) array_like, optional
        Standard error of one tilt component of each measured normal; given with
        ``normal_in_rover``. The diagnosis uses these as observations
        (:mod:`kvres_core.diagnosis.orientation_evidence`).
    """

    joint_angles: FloatArray
    sol: FloatArray
    fiducial: tuple[str, ...]
    uv_left: FloatArray | None = None
    uv_right: FloatArray | None = None
    points_m: FloatArray | None = None
    half: BoolArray | None = None
    attitude_rad: FloatArray | None = None
    lmst_h: FloatArray | None = None
    temperature_c: FloatArray | None = None
    pose_id: tuple[str, ...] | None = None
    normal_in_rover: FloatArray | None = None
    normal_stderr_rad: FloatArray | None = None

    def __post_init__(self) -> None:
        q = as_float_array(self.joint_angles, ("N", "N"), name="joint_angles")
        n = q.shape[0]
        set_ = object.__setattr__
        set_(self, "joint_angles", q)
        set_(self, "sol", as_float_array(self.sol, (n,), name="sol"))
        fid = tuple(str(f) for f in self.fiducial)
        if len(fid) != n:
            raise ValueError(f"fiducial must hold {n} names, got {len(fid)}")
        set_(self, "fiducial", fid)
        images = (self.uv_left is not None, self.uv_right is not None)
        if images[0] != images[1]:
            raise ValueError("uv_left and uv_right must be given together")
        if images[0] == (self.points_m is not None):
            raise ValueError("give either uv_left and uv_right, or points_m")
        if self.uv_left is not None and self.uv_right is not None:
            set_(
                self, "uv_left", as_float_array(self.uv_left, (n, 2), name="uv_left", finite=False)
            )
            set_(
                self,
                "uv_right",
                as_float_array(self.uv_right, (n, 2), name="uv_right", finite=False),
            )
        elif self.points_m is not None:
            set_(
                self,
                "points_m",
                as_float_array(self.points_m, (n, 3), name="points_m", finite=False),
            )
        half = np.zeros(n, dtype=bool) if self.half is None else np.asarray(self.half, dtype=bool)
        if half.shape != (n,):
            raise ValueError(f"half must have shape ({n},), got {half.shape}")
        set_(self, "half", half)
        if self.attitude_rad is not None:
            set_(
                self, "attitude_rad", as_float_array(self.attitude_rad, (n, 2), name="attitude_rad")
            )
        set_(self, "lmst_h", _optional(self.lmst_h, n, "lmst_h"))
        set_(self, "temperature_c", _optional(self.temperature_c, n, "temperature_c"))
        if self.pose_id is not None:
            ids = tuple(str(p) for p in self.pose_id)
            if len(ids) != n:
                raise ValueError(f"pose_id must hold {n} ids, got {len(ids)}")
            set_(self, "pose_id", ids)
        self._set_normals(n)

    def _set_normals(self, n: int) -> None:
        if (self.normal_in_rover is None) != (self.normal_stderr_rad is None):
            raise ValueError("normal_in_rover and normal_stderr_rad must be given together")
        if self.normal_in_rover is None or self.normal_stderr_rad is None:
            return
        normal = as_float_array(self.normal_in_rover, (n, 3), name="normal_in_rover", finite=False)
        stderr = as_float_array(
            self.normal_stderr_rad, (n,), name="normal_stderr_rad", finite=False
        )
        length = np.linalg.norm(normal, axis=1)
        bad = np.flatnonzero(np.isfinite(length) & (np.abs(length - 1.0) > 1e-6))
        if bad.size:
            raise ValueError(
                f"normal_in_rover row {int(bad[0])} must be a unit vector, got length "
                f"{float(length[bad[0]])!r}"
            )
        negative = np.flatnonzero(stderr <= 0.0)
        if negative.size:
            raise ValueError(
                f"normal_stderr_rad row {int(negative[0])} must be > 0 (or NaN), got "
                f"{float(stderr[negative[0]])!r}"
            )
        object.__setattr__(self, "normal_in_rover", normal)
        object.__setattr__(self, "normal_stderr_rad", stderr)

    @property
    def has_normals(self) -> bool:
        """Measured normals are given for at least one row."""
        if self.normal_in_rover is None or self.normal_stderr_rad is None:
            return False
        finite = np.all(np.isfinite(self.normal_in_rover), axis=1)
        return bool(np.any(finite & np.isfinite(self.normal_stderr_rad)))

    @property
    def n(self) -> int:
        return int(self.joint_angles.shape[0])

    @property
    def kind(self) -> str:
        """``"image"`` or ``"points"``."""
        return "points" if self.points_m is not None else "image"

    @property
    def dims(self) -> int:
        """Numbers per measurement: 4 (u, v in each camera) or 3 (x, y, z)."""
        return 3 if self.kind == "points" else 4

    def factor_names(self) -> tuple[str, ...]:
        """The numeric pose factors these measurements carry (spec: a finding's ``driver``):
        ``temperature_c``, ``lmst_h``, ``roll_rad``, ``pitch_rad`` when given, and
        ``joint1`` ... ``jointN``."""
        names = [k for k in ("temperature_c", "lmst_h") if getattr(self, k) is not None]
        if self.attitude_rad is not None:
            names += ["roll_rad", "pitch_rad"]
        return (*names, *(f"joint{j + 1}" for j in range(self.joint_angles.shape[1])))

    def factor(self, name: str) -> FloatArray:
        """The values (N,) of pose factor ``name`` (one of :meth:`factor_names`)."""
        if name in ("temperature_c", "lmst_h") and getattr(self, name) is not None:
            return np.asarray(getattr(self, name))
        if name in ("roll_rad", "pitch_rad") and self.attitude_rad is not None:
            return self.attitude_rad[:, 0 if name == "roll_rad" else 1]
        if name.startswith("joint") and name[5:].isdigit():
            j = int(name[5:])
            if 1 <= j <= self.joint_angles.shape[1]:
                return self.joint_angles[:, j - 1]
        raise ValueError(f"factor must be one of {list(self.factor_names())}, got {name!r}")

    def factors(self) -> dict[str, FloatArray]:
        """``{name: (N,) values}`` of every factor of :meth:`factor_names`."""
        return {name: self.factor(name) for name in self.factor_names()}

    def observed(self) -> FloatArray:
        """The measured vector, (N, 4) pixels or (N, 3) metres; NaN where missing."""
        if self.points_m is not None:
            return self.points_m
        if self.uv_left is None or self.uv_right is None:  # pragma: no cover - by construction
            raise RuntimeError("image measurements without image positions")
        return np.concatenate([self.uv_left, self.uv_right], axis=1)

    def subset(self, rows: npt.ArrayLike) -> Measurements:
        """The measurements of ``rows`` (a boolean mask or integer indices)."""
        index = np.arange(self.n)[np.asarray(rows)]
        changes: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            if isinstance(value, tuple):
                changes[f.name] = tuple(value[i] for i in index)
            else:
                changes[f.name] = value[index]
        return dataclasses.replace(self, **changes)
