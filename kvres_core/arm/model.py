"""The arm model as data: :class:`Joint`, :class:`RigidPose`, :class:`ArmModel`, ``arm.json`` I/O.

``arm.json`` (``spec/dataset-v1.md``) holds a standard-DH arm::

    {"name": ..., "convention": "dh_standard", "gravity_m_s2": 3.71,
     "base": {"xyz_m": [x, y, z], "rpy_rad": [r, p, y]},
     "joints": [{"name", "a_m", "alpha_rad", "d_m", "theta_offset_rad", "min_rad", "max_rad",
                 "mass_kg", "com_m", "compliance_rad_per_nm"}, ...],
     "tool": {"xyz_m": [...], "rpy_rad": [...]}}

with R = Rz(y) · Ry(p) · Rx(r). ``convention`` and, per joint, ``a_m``, ``alpha_rad`` and ``d_m``
are required; the other fields default to a massless, rigid, unlimited (±π) joint, identity
base and tool, and Mars gravity. Unknown keys are ignored. A malformed field raises
:class:`~kvres_core.errors.ArmModelError` naming the file and the field:

>>> joint = {"a_m": "x", "alpha_rad": 0.0, "d_m": 0.0}
>>> arm_from_dict({"convention": "dh_standard", "joints": [joint]}, where="arm.json")
Traceback (most recent call last):
...
kvres_core.errors.ArmModelError: arm.json: joints[0].a_m is 'x', expected a number in metres
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from kvres_core._types import FloatArray, Vector3
from kvres_core.errors import ArmModelError
from kvres_core.transforms import make_transform, matrix_from_rpy

__all__ = [
    "CONVENTION",
    "MARS_GRAVITY_M_S2",
    "ArmModel",
    "Joint",
    "RigidPose",
    "arm_from_dict",
    "arm_to_dict",
    "read_arm",
    "write_arm",
]


CONVENTION = "dh_standard"
MARS_GRAVITY_M_S2 = 3.71


@dataclass(frozen=True)
class RigidPose:
    """A rigid pose: position ``xyz_m`` and rotation R = Rz(y) · Ry(p) · Rx(r) from ``rpy_rad``."""

    xyz_m: Vector3 = (0.0, 0.0, 0.0)
    rpy_rad: Vector3 = (0.0, 0.0, 0.0)

    def rotation(self) -> FloatArray:
        """The 3x3 rotation."""
        return matrix_from_rpy(self.rpy_rad)

    def matrix(self) -> FloatArray:
        """The 4x4 homogeneous transform (parent from this frame)."""
        return make_transform(self.rotation(), self.xyz_m)


@dataclass(frozen=True)
class Joint:
    """One revolute joint and the link it drives (standard DH, frame i at the link's end).

    ``com_m`` is the link's centre of mass in frame i; ``compliance_rad_per_nm`` the angle the
    joint yields per N·m of gravity torque about its axis.
    """

    name: str
    a_m: float
    alpha_rad: float
    d_m: float
    theta_offset_rad: float = 0.0
    min_rad: float = -math.pi
    max_rad: float = math.pi
    mass_kg: float = 0.0
    com_m: Vector3 = (0.0, 0.0, 0.0)
    compliance_rad_per_nm: float = 0.0


@dataclass(frozen=True)
class ArmModel:
    """A serial arm: base pose in the rover frame, joints, tool pose in the last DH frame."""

    name: str
    joints: tuple[Joint, ...]
    base: RigidPose = RigidPose()
    tool: RigidPose = RigidPose()
    gravity_m_s2: float = MARS_GRAVITY_M_S2
    convention: str = CONVENTION

    @property
    def n_joints(self) -> int:
        """Number of joints J."""
        return len(self.joints)

    def _column(self, field: str) -> FloatArray:
        return np.array([getattr(j, field) for j in self.joints], dtype=np.float64)

    @property
    def a_m(self) -> FloatArray:
        """Link lengths a_i, (J,)."""
        return self._column("a_m")

    @property
    def alpha_rad(self) -> FloatArray:
        """Link twists alpha_i, (J,)."""
        return self._column("alpha_rad")

    @property
    def d_m(self) -> FloatArray:
        """Link offsets d_i, (J,)."""
        return self._column("d_m")

    @property
    def theta_offset_rad(self) -> FloatArray:
        """Joint angle offsets, (J,)."""
        return self._column("theta_offset_rad")

    @property
    def mass_kg(self) -> FloatArray:
        """Link masses, (J,)."""
        return self._column("mass_kg")

    @property
    def com_m(self) -> FloatArray:
        """Link centres of mass in their own frames, (J, 3)."""
        return np.array([j.com_m for j in self.joints], dtype=np.float64).reshape(-1, 3)

    @property
    def compliance_rad_per_nm(self) -> FloatArray:
        """Joint compliances, (J,)."""
        return self._column("compliance_rad_per_nm")


# --- parsing --------------------------------------------------------------------------------


def _number(value: Any, where: str, field: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ArmModelError(f"{where}: {field} is {value!r}, expected a number in {unit}")
    if not math.isfinite(value):
        raise ArmModelError(f"{where}: {field} is {value!r}, expected a finite number in {unit}")
    return float(value)


def _vector(value: Any, where: str, field: str, unit: str) -> Vector3:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ArmModelError(f"{where}: {field} is {value!r}, expected 3 numbers in {unit}")
    x, y, z = (_number(v, where, f"{field}[{k}]", unit) for k, v in enumerate(value))
    return (x, y, z)


def _mapping(value: Any, where: str, field: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ArmModelError(f"{where}: {field} is {value!r}, expected an object")
    return value


def _pose(value: Any, where: str, field: str) -> RigidPose:
    data = _mapping(value, where, field)
    return RigidPose(
        xyz_m=_vector(data.get("xyz_m", [0.0, 0.0, 0.0]), where, f"{field}.xyz_m", "metres"),
        rpy_rad=_vector(data.get("rpy_rad", [0.0, 0.0, 0.0]), where, f"{field}.rpy_rad", "radians"),
    )


def _joint(value: Any, index: int, where: str) -> Joint:
    field = f"joints[{index}]"
    data = _mapping(value, where, field)
    for key, unit in (("a_m", "metres"), ("alpha_rad", "radians"), ("d_m", "metres")):
        if key not in data:
            raise ArmModelError(f"{where}: {field}.{key} is missing, expected a number in {unit}")
    name = data.get("name", f"joint{index + 1}")
    if not isinstance(name, str) or not name:
        raise ArmModelError(f"{where}: {field}.name is {name!r}, expected a non-empty string")

    def num(key: str, unit: str, default: float) -> float:
        return _number(data.get(key, default), where, f"{field}.{key}", unit)

    joint = Joint(
        name=name,
        a_m=num("a_m", "metres", 0.0),
        alpha_rad=num("alpha_rad", "radians", 0.0),
        d_m=num("d_m", "metres", 0.0),
        theta_offset_rad=num("theta_offset_rad", "radians", 0.0),
        min_rad=num("min_rad", "radians", -math.pi),
        max_rad=num("max_rad", "radians", math.pi),
        mass_kg=num("mass_kg", "kilograms", 0.0),
        com_m=_vector(data.get("com_m", [0.0, 0.0, 0.0]), where, f"{field}.com_m", "metres"),
        compliance_rad_per_nm=num("compliance_rad_per_nm", "radians per newton-metre", 0.0),
    )
    if joint.min_rad > joint.max_rad:
        raise ArmModelError(
            f"{where}: {field}.min_rad is {joint.min_rad!r} > max_rad {joint.max_rad!r}, "
            "expected min_rad <= max_rad"
        )
    if joint.mass_kg < 0.0:
        raise ArmModelError(
            f"{where}: {field}.mass_kg is {joint.mass_kg!r}, expected a mass >= 0 in kilograms"
        )
    return joint


def arm_from_dict(data: Any, *, where: str = "arm.json") -> ArmModel:
    """Build an :class:`ArmModel` from parsed ``arm.json`` content.

    ``where`` names the source in error messages.
    """
    top = _mapping(data, where, "the top level")
    if "convention" not in top:
        raise ArmModelError(f"{where}: convention is missing, expected {CONVENTION!r}")
    convention = top["convention"]
    if convention != CONVENTION:
        raise ArmModelError(f"{where}: convention is {convention!r}, expected {CONVENTION!r}")
    name = top.get("name", "arm")
    if not isinstance(name, str):
        raise ArmModelError(f"{where}: name is {name!r}, expected a string")
    gravity = _number(top.get("gravity_m_s2", MARS_GRAVITY_M_S2), where, "gravity_m_s2", "m/s²")
    if gravity < 0.0:
        raise ArmModelError(f"{where}: gravity_m_s2 is {gravity!r}, expected a value >= 0")
    joints = top.get("joints")
    if not isinstance(joints, list) or not joints:
        raise ArmModelError(f"{where}: joints is {joints!r}, expected a non-empty list")
    return ArmModel(
        name=name,
        joints=tuple(_joint(j, i, where) for i, j in enumerate(joints)),
        base=_pose(top.get("base", {}), where, "base"),
        tool=_pose(top.get("tool", {}), where, "tool"),
        gravity_m_s2=gravity,
    )


def _pose_dict(pose: RigidPose) -> dict[str, list[float]]:
    return {"xyz_m": list(pose.xyz_m), "rpy_rad": list(pose.rpy_rad)}


def arm_to_dict(arm: ArmModel) -> dict[str, Any]:
    """The ``arm.json`` content of ``arm``, keys in the order of the spec."""
    return {
        "name": arm.name,
        "convention": arm.convention,
        "gravity_m_s2": arm.gravity_m_s2,
        "base": _pose_dict(arm.base),
        "joints": [
            {
                "name": j.name,
                "a_m": j.a_m,
                "alpha_rad": j.alpha_rad,
                "d_m": j.d_m,
                "theta_offset_rad": j.theta_offset_rad,
                "min_rad": j.min_rad,
                "max_rad": j.max_rad,
                "mass_kg": j.mass_kg,
                "com_m": list(j.com_m),
                "compliance_rad_per_nm": j.compliance_rad_per_nm,
            }
            for j in arm.joints
        ],
        "tool": _pose_dict(arm.tool),
    }


def read_arm(path: str | PathLike[str]) -> ArmModel:
    """Read an ``arm.json`` file; raise :class:`ArmModelError` naming the file and field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ArmModelError(f"{path}: cannot read the arm model: {exc.strerror}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ArmModelError(
            f"{path.name} line {exc.lineno}: not valid JSON ({exc.msg}), expected an arm model"
        ) from exc
    return arm_from_dict(data, where=path.name)


def write_arm(arm: ArmModel, path: str | PathLike[str]) -> None:
    """Write ``arm`` as ``arm.json``: the same model always gives the same bytes."""
    text = json.dumps(arm_to_dict(arm), indent=2, ensure_ascii=False) + "\n"
    Path(path).write_text(text, encoding="utf-8")
