"""Arm state from PDS3 labels: joint angles, sol, local time, gravity and the tool frame.

MER labels carry ``IDD_ARTICULATION_STATE`` and ``IDD_COORDINATE_SYSTEM``; MSL labels carry
``ARM_ARTICULATION_STATE`` and ``ARM_COORDINATE_SYSTEM`` (MER_FACTS §1). The joint angles used
for kinematics are the encoder values (``JOINT n ...-ENCODER``); the potentiometers (MER) or
resolvers (MSL) are returned separately. ``ARTICULATION_DEVICE_TEMP`` uses 1e+30 for "invalid",
returned as ``None``.

>>> text = '''PDS_VERSION_ID = PDS3
... INSTRUMENT_HOST_ID = MER1
... PLANET_DAY_NUMBER = 4000
... LOCAL_TRUE_SOLAR_TIME = 12:30:00
... GROUP = IDD_ARTICULATION_STATE
...   ARTICULATION_DEVICE_ANGLE = (0.1 <rad>, 0.2 <rad>, 0.11 <rad>, 0.21 <rad>)
...   ARTICULATION_DEVICE_ANGLE_NAME = ("JOINT 1 AZIMUTH-ENCODER", "JOINT 2 ELEVATION-ENCODER",
...     "JOINT 1 AZIMUTH-POTENTIOMETER", "JOINT 2 ELEVATION-POTENTIOMETER")
... END_GROUP = IDD_ARTICULATION_STATE
... END
... '''
>>> state = read_articulation(text)
>>> state.rover, state.sol, state.ltst_h, state.joint_angles_rad
('merb', 4000, 12.5, (0.1, 0.2))
"""

from __future__ import annotations

import datetime
import math
import re
from dataclasses import dataclass
from typing import Any

import pvl

from kvres_core._types import Vector3
from kvres_core.arm.kinematics import attitude_from_gravity, mer_tool_from_frame
from kvres_core.errors import LabelError
from kvres_core.io.pds import LabelSource, load_label

__all__ = ["INVALID_SENTINEL", "ArmState", "read_articulation", "rover_from_host"]

#: Values at or above this magnitude mean "invalid" in MER/MSL labels (1e+30).
INVALID_SENTINEL = 1e29

_ARM_GROUPS = ("IDD_ARTICULATION_STATE", "ARM_ARTICULATION_STATE")
_FRAME_GROUPS = ("IDD_COORDINATE_SYSTEM", "ARM_COORDINATE_SYSTEM")
_SECONDARY = ("POTENTIOMETER", "RESOLVER")
_TIME = re.compile(r"^\s*(\d{1,2}):(\d{2}):(\d{2}(?:\.\d*)?)\s*$")


@dataclass(frozen=True)
class ArmState:
    """The arm's state at one image, as the label records it.

    Attributes
    ----------
    source : str
        The file the label came from (or ``<label text>``).
    host_id : str or None
        ``INSTRUMENT_HOST_ID`` (``MER1``, ``MER2``, ``MSL``).
    rover : str or None
        Rig name: ``merb`` (MER1, Opportunity), ``mera`` (MER2, Spirit), ``msl``.
    product_id, instrument_id : str or None
        ``PRODUCT_ID`` and the camera's ``INSTRUMENT_ID``.
    sol : int or None
        ``PLANET_DAY_NUMBER``.
    ltst_h : float or None
        ``LOCAL_TRUE_SOLAR_TIME`` in hours.
    joint_angles_rad : tuple of float
        The encoder angles, joint 1 first.
    joint_names : tuple of str
        Their ``ARTICULATION_DEVICE_ANGLE_NAME`` entries.
    secondary_angles_rad : tuple of float
        Potentiometer (MER) or resolver (MSL) angles, joint 1 first; empty when absent.
    secondary_kind : str or None
        ``"potentiometer"`` or ``"resolver"``.
    gravity_unit : (3,) tuple or None
        ``ARTICULATION_DEV_VECTOR`` named GRAVITY: unit gravity in the rover frame (+z down).
    instrument : str or None
        The active tool, ``ARTICULATION_DEV_INSTRUMENT_ID`` (``APXS``, ``MI``, ...).
    mode : str or None
        ``ARTICULATION_DEVICE_MODE``.
    temperatures_c : tuple of (str, float or None)
        ``ARTICULATION_DEVICE_TEMP`` by name; ``None`` where the label says invalid (1e+30).
    tool_frame : str or None
        ``COORDINATE_SYSTEM_NAME`` of the arm coordinate system (``APXS_FRAME``, ...).
    tool_origin_m : (3,) tuple or None
        ``ORIGIN_OFFSET_VECTOR``: the tool-frame origin in the reference frame.
    tool_quaternion : (4,) tuple or None
        ``ORIGIN_ROTATION_QUATERNION``, scalar first (s, x, y, z): tool to reference rotation.
    tool_reference_frame : str or None
        ``REFERENCE_COORD_SYSTEM_NAME`` of that group (``ROVER_FRAME``).
    """

    source: str
    host_id: str | None
    rover: str | None
    product_id: str | None
    instrument_id: str | None
    sol: int | None
    ltst_h: float | None
    joint_angles_rad: tuple[float, ...]
    joint_names: tuple[str, ...]
    secondary_angles_rad: tuple[float, ...] = ()
    secondary_kind: str | None = None
    gravity_unit: Vector3 | None = None
    instrument: str | None = None
    mode: str | None = None
    temperatures_c: tuple[tuple[str, float | None], ...] = ()
    tool_frame: str | None = None
    tool_origin_m: Vector3 | None = None
    tool_quaternion: tuple[float, float, float, float] | None = None
    tool_reference_frame: str | None = None

    @property
    def tool(self) -> str | None:
        """The MER tool name of :data:`kvres_core.arm.kinematics.MER_TOOLS` for ``tool_frame``, if
        any."""
        return None if self.tool_frame is None else mer_tool_from_frame(self.tool_frame)

    @property
    def attitude_rad(self) -> tuple[float, float] | None:
        """Rover (roll, pitch) implied by ``gravity_unit`` (see ``attitude_from_gravity``)."""
        if self.gravity_unit is None:
            return None
        roll, pitch = attitude_from_gravity(self.gravity_unit)
        return float(roll), float(pitch)


def rover_from_host(host_id: str) -> str | None:
    """Rig name of an ``INSTRUMENT_HOST_ID``: MER2 -> ``mera``, MER1 -> ``merb``, MSL -> ``msl``."""
    key = re.sub(r"[\s_-]", "", host_id).upper()
    if "MER2" in key or key == "MERA":
        return "mera"
    if "MER1" in key or key == "MERB":
        return "merb"
    if key.startswith("MSL"):
        return "msl"
    return None


def _plain(value: Any) -> Any:
    """A pvl Quantity's value, anything else unchanged."""
    return value.value if isinstance(value, pvl.collections.Quantity) else value


def _float(value: Any, where: str, field: str) -> float:
    raw = _plain(value)
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise LabelError(f"{where}: {field} is {raw!r}, expected a number")
    return float(raw)


def _floats(value: Any, where: str, field: str) -> tuple[float, ...]:
    items = value if isinstance(value, list | tuple) else [value]
    return tuple(_float(v, where, f"{field}[{i}]") for i, v in enumerate(items))


def _text(value: Any) -> str | None:
    if value is None:
        return None
    return str(value).strip()


def _vector3(value: Any, where: str, field: str) -> Vector3 | None:
    if value is None:
        return None
    numbers = _floats(value, where, field)
    if len(numbers) != 3:
        raise LabelError(f"{where}: {field} has {len(numbers)} values, expected 3")
    return numbers[0], numbers[1], numbers[2]


def _ltst_hours(value: Any, where: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, datetime.time):
        return value.hour + value.minute / 60 + (value.second + value.microsecond * 1e-6) / 3600
    match = _TIME.match(str(value))
    if match is None:
        raise LabelError(f"{where}: LOCAL_TRUE_SOLAR_TIME is {value!r}, expected hh:mm:ss")
    hours, minutes, seconds = int(match[1]), int(match[2]), float(match[3])
    return hours + minutes / 60 + seconds / 3600


def _split_angles(
    group: Any, where: str, name: str
) -> tuple[tuple[float, ...], tuple[str, ...], tuple[float, ...], str | None]:
    field = f"{name}.ARTICULATION_DEVICE_ANGLE"
    if "ARTICULATION_DEVICE_ANGLE" not in group:
        raise LabelError(f"{where}: {field} is missing, expected the joint angles")
    angles = _floats(group["ARTICULATION_DEVICE_ANGLE"], where, field)
    raw_names = group.get("ARTICULATION_DEVICE_ANGLE_NAME")
    if raw_names is None:
        # without names, MER and MSL list the encoders first and the second sensor after
        half = len(angles) // 2 if len(angles) % 2 == 0 else len(angles)
        names = tuple(f"JOINT {i + 1}" for i in range(half))
        return angles[:half], names, angles[half:], None
    names_all = tuple(str(n) for n in (raw_names if isinstance(raw_names, list) else [raw_names]))
    if len(names_all) != len(angles):
        raise LabelError(
            f"{where}: {name}.ARTICULATION_DEVICE_ANGLE_NAME has {len(names_all)} names for "
            f"{len(angles)} angles, expected one name per angle"
        )
    encoders = [(a, n) for a, n in zip(angles, names_all, strict=True) if "ENCODER" in n.upper()]
    if not encoders:
        raise LabelError(
            f"{where}: {name}.ARTICULATION_DEVICE_ANGLE_NAME has no ENCODER entry, "
            f"expected names like 'JOINT 1 AZIMUTH-ENCODER', got {names_all!r}"
        )
    kind = next((k for k in _SECONDARY if any(k in n.upper() for n in names_all)), None)
    secondary = tuple(
        a for a, n in zip(angles, names_all, strict=True) if kind and kind in n.upper()
    )
    return (
        tuple(a for a, _ in encoders),
        tuple(n for _, n in encoders),
        secondary,
        None if kind is None else kind.lower(),
    )


def _temperatures(group: Any, where: str, name: str) -> tuple[tuple[str, float | None], ...]:
    raw = group.get("ARTICULATION_DEVICE_TEMP")
    if raw is None:
        return ()
    values = _floats(raw, where, f"{name}.ARTICULATION_DEVICE_TEMP")
    raw_names = group.get("ARTICULATION_DEVICE_TEMP_NAME")
    if isinstance(raw_names, list | tuple) and len(raw_names) == len(values):
        labels = [str(n) for n in raw_names]
    elif isinstance(raw_names, str) and len(values) == 1:
        labels = [raw_names]
    else:
        labels = [f"TEMP {i + 1}" for i in range(len(values))]
    return tuple(
        (label, None if not math.isfinite(v) or abs(v) >= INVALID_SENTINEL else v)
        for label, v in zip(labels, values, strict=True)
    )


def _where(label: LabelSource) -> str:
    if isinstance(label, pvl.PVLModule):
        return "<label>"
    if isinstance(label, str) and ("\n" in label or "=" in label):
        return "<label text>"
    return str(label)


def read_articulation(label: LabelSource) -> ArmState:
    """Read the arm state of a MER (IDD) or MSL (ARM) product label.

    Parameters
    ----------
    label : path, label text or pvl module
        A detached label, a product with an attached label, its text, or a parsed label.

    Raises
    ------
    LabelError
        When the label has no arm articulation group, or a field in it is malformed.
    """
    module = load_label(label)
    where = _where(label)
    name = next((g for g in _ARM_GROUPS if g in module), None)
    if name is None:
        raise LabelError(
            f"{where}: no arm articulation group, expected {_ARM_GROUPS[0]} (MER) "
            f"or {_ARM_GROUPS[1]} (MSL)"
        )
    group = module[name]
    encoders, names, secondary, kind = _split_angles(group, where, name)
    gravity = None
    vector_name = _text(group.get("ARTICULATION_DEV_VECTOR_NAME"))
    if "ARTICULATION_DEV_VECTOR" in group and (vector_name or "GRAVITY").upper() == "GRAVITY":
        gravity = _vector3(
            group["ARTICULATION_DEV_VECTOR"], where, f"{name}.ARTICULATION_DEV_VECTOR"
        )
    frame_group = next((module[g] for g in _FRAME_GROUPS if g in module), None)
    frame_name = frame_origin = quaternion = reference = None
    if frame_group is not None:
        frame_name = _text(frame_group.get("COORDINATE_SYSTEM_NAME"))
        reference = _text(frame_group.get("REFERENCE_COORD_SYSTEM_NAME"))
        frame_origin = _vector3(
            frame_group.get("ORIGIN_OFFSET_VECTOR"), where, "ORIGIN_OFFSET_VECTOR"
        )
        raw_q = frame_group.get("ORIGIN_ROTATION_QUATERNION")
        if raw_q is not None:
            q = _floats(raw_q, where, "ORIGIN_ROTATION_QUATERNION")
            if len(q) != 4:
                raise LabelError(
                    f"{where}: ORIGIN_ROTATION_QUATERNION has {len(q)} values, expected 4"
                )
            quaternion = (q[0], q[1], q[2], q[3])
    host = _text(module.get("INSTRUMENT_HOST_ID"))
    sol_raw = module.get("PLANET_DAY_NUMBER")
    sol = None if sol_raw is None else int(_float(sol_raw, where, "PLANET_DAY_NUMBER"))
    return ArmState(
        source=where,
        host_id=host,
        rover=None if host is None else rover_from_host(host),
        product_id=_text(module.get("PRODUCT_ID")),
        instrument_id=_text(module.get("INSTRUMENT_ID")),
        sol=sol,
        ltst_h=_ltst_hours(module.get("LOCAL_TRUE_SOLAR_TIME"), where),
        joint_angles_rad=encoders,
        joint_names=names,
        secondary_angles_rad=secondary,
        secondary_kind=kind,
        gravity_unit=gravity,
        instrument=_text(group.get("ARTICULATION_DEV_INSTRUMENT_ID")),
        mode=_text(group.get("ARTICULATION_DEVICE_MODE")),
        temperatures_c=_temperatures(group, where, name),
        tool_frame=frame_name,
        tool_origin_m=frame_origin,
        tool_quaternion=quaternion,
        tool_reference_frame=reference,
    )
