"""Arm model: standard Denavit-Hartenberg kinematics with a first-order gravity-deflection term.

An :class:`ArmModel` is what ``arm.json`` holds (``spec/dataset-v1.md``): a base pose in the
rover frame, N joints with DH parameters, link masses, centres of mass and joint compliances,
and a tool pose in the last DH frame. Joint i (1-based) with angle q_i contributes

    A_i = Rz(q_i + theta_offset_i) · Tz(d_i) · Tx(a_i) · Rx(alpha_i)           (spec: arm.json)

and frame i = base · A_1 ··· A_i. Gravity sags the arm: with the frames built from the
undeflected angles q_i + theta_offset_i, the gravity torque about joint i is

    tau_i = z_{i-1} · sum_{j >= i} (c_j - o_{i-1}) x (m_j g)                    (spec: deflection)

and the angle used for the forward kinematics is q_i + theta_offset_i + compliance_i · tau_i.
The gravity vector is g = gravity_m_s2 · R_attᵀ · [0, 0, 1] with R_att = Ry(pitch) · Rx(roll)
from the rover attitude (level when absent). Rover frame: +x forward, +y right, +z down.

The two MER IDD models ship as data (``mera`` = Spirit, ``merb`` = Opportunity), see
:func:`mer_arm`.

>>> arm = mer_arm("merb", tool="mb")
>>> fk = forward_kinematics(arm, [[-0.11828, -0.9, 0.5, 1.5707, -1.5709]])
>>> fk.T_rover_from_tool.shape
(1, 4, 4)
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray
from kvres_core.arm.model import (
    ArmModel,
    Joint,
    RigidPose,
    arm_from_dict,
    arm_to_dict,
    read_arm,
    write_arm,
)
from kvres_core.transforms import matrix_from_rotvec, rpy_from_matrix

__all__ = [
    "MER_TOOLS",
    "ArmModel",
    "Joint",
    "Kinematics",
    "RigidPose",
    "apply_arm_changes",
    "arm_from_dict",
    "arm_to_dict",
    "attitude_from_gravity",
    "centres_of_mass",
    "dh_frames",
    "fiducial_in_rover",
    "flat_inputs",
    "forward_kinematics",
    "gravity_torques",
    "gravity_vector",
    "mer_arm",
    "mer_tool",
    "mer_tool_from_frame",
    "read_arm",
    "torques_from_frames",
    "within_limits",
    "write_arm",
]


#: MER IDD tools: (length L from the turret origin in m, angle theta about turret y in rad),
#: identical for both rovers (MER_FACTS §4, from the flight software's kinematics tables).
MER_TOOLS: Mapping[str, tuple[float, float]] = {
    "mi": (0.1306, 0.0),
    "rat": (0.1636, 1.570796),
    "mb": (0.1301, 3.3161),
    "apxs": (0.1293, 4.7124),
    "turret": (0.0, 0.0),
    "stow": (0.0314, 0.5863),
}

_MER_FRAMES = {
    "MI_FRAME": "mi",
    "RAT_FRAME": "rat",
    "MB_FRAME": "mb",
    "APXS_FRAME": "apxs",
    "IDD_TURRET_FRAME": "turret",
    "TURRET_FRAME": "turret",
    "IDD_STOW_T_FRAME": "stow",
}


# --- MER IDD --------------------------------------------------------------------------------


def mer_tool(name: str) -> RigidPose:
    """The pose of a MER IDD tool in the turret (last DH) frame.

    ``tool`` = {xyz_m: [L sin θ, 0, L cos θ], rpy_rad: [0, θ, 0]} (MER_FACTS §3, §4).
    """
    key = name.lower()
    if key not in MER_TOOLS:
        raise ValueError(f"tool must be one of {sorted(MER_TOOLS)}, got {name!r}")
    length_m, theta_rad = MER_TOOLS[key]
    return RigidPose(
        xyz_m=(length_m * float(np.sin(theta_rad)), 0.0, length_m * float(np.cos(theta_rad))),
        rpy_rad=(0.0, theta_rad, 0.0),
    )


def mer_tool_from_frame(frame_name: str) -> str | None:
    """The :data:`MER_TOOLS` key of a label's tool frame name (``APXS_FRAME`` -> ``apxs``)."""
    return _MER_FRAMES.get(frame_name.strip().upper())


def mer_arm(rover: str, *, tool: str = "mb") -> ArmModel:
    """The shipped MER IDD model of ``rover`` (``"mera"`` Spirit, ``"merb"`` Opportunity).

    The DH table and base offsets are the flight software's (MER_FACTS §3); theta offsets are
    zero, as there. Masses are assumed: 4 kg of arm over links 1-4 and 2 kg of turret payload on
    link 5, each centre of mass mid-link. Joint limits are assumed too (none were published).

    The compliances of joints 2 and 3 (6.13e-4 and 2.491e-3 rad/(N·m); the others 0) were
    fitted by least squares to the tool origins that the flight software wrote into the 12
    MER-1 EDR labels of sols 4000-4386 (8 distinct arm states: extended, near-stowed and an MI
    placement), with those labels' encoder angles and gravity vectors. The fit takes the RMS
    difference from 7.3 mm (rigid) to 1.4 mm, and the downward part to under 1 mm; it sags the
    straight, horizontal arm by about 7 mm. Spirit uses the same values, which were not fitted
    to any Spirit data.

    Parameters
    ----------
    rover : str
        ``"mera"`` or ``"merb"``.
    tool : str
        One of :data:`MER_TOOLS`; becomes the model's ``tool`` transform.
    """
    key = rover.lower()
    if key not in ("mera", "merb"):
        raise ValueError(f"rover must be 'mera' or 'merb', got {rover!r}")
    source = resources.files("kvres_core").joinpath("data", "arms", f"{key}.json")
    arm = arm_from_dict(json.loads(source.read_text(encoding="utf-8")), where=f"{key}.json")
    return dataclasses.replace(arm, tool=mer_tool(tool))


# --- kinematics -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Kinematics:
    """Forward kinematics of one or many poses (leading axes ``...`` as given).

    Attributes
    ----------
    frames_in_rover : (..., J+1, 4, 4) ndarray
        ``T_rover_from_frame_i`` for i = 0 (base) ... J.
    T_rover_from_tool : (..., 4, 4) ndarray
    theta_rad : (..., J) ndarray
        The DH angles used: q + theta_offset + deflection.
    deflection_rad : (..., J) ndarray
        compliance · tau (zero when deflection is off).
    """

    frames_in_rover: FloatArray
    T_rover_from_tool: FloatArray
    theta_rad: FloatArray
    deflection_rad: FloatArray


def _joint_angles(arm: ArmModel, joint_angles: npt.ArrayLike) -> FloatArray:
    return as_float_array(joint_angles, ("*", arm.n_joints), name="joint_angles")


def _attitude(attitude_rad: npt.ArrayLike | None, lead: tuple[int, ...]) -> FloatArray:
    if attitude_rad is None:
        return np.zeros((*lead, 2))
    att = as_float_array(attitude_rad, ("*", 2), name="attitude_rad")
    try:
        return np.broadcast_to(att, (*lead, 2))
    except ValueError as exc:
        raise ValueError(
            f"attitude_rad must have shape (2,) or broadcast to {(*lead, 2)}, got {att.shape}"
        ) from exc


def gravity_vector(arm: ArmModel, attitude_rad: npt.ArrayLike | None = None) -> FloatArray:
    """Gravity in the rover frame, (..., 3) m/s², from the attitude (..., 2) = (roll, pitch).

    g = gravity_m_s2 · R_attᵀ · [0, 0, 1], R_att = Ry(pitch) · Rx(roll) (spec: deflection), i.e.
    g / |g| = (-sin p, sin r cos p, cos r cos p).
    """
    att = (
        np.zeros(2)
        if attitude_rad is None
        else as_float_array(attitude_rad, ("*", 2), name="attitude_rad")
    )
    roll, pitch = att[..., 0], att[..., 1]
    unit = np.stack(
        [-np.sin(pitch), np.sin(roll) * np.cos(pitch), np.cos(roll) * np.cos(pitch)], axis=-1
    )
    return np.asarray(arm.gravity_m_s2 * unit, dtype=np.float64)


def attitude_from_gravity(g_unit_in_rover: npt.ArrayLike) -> FloatArray:
    """(roll, pitch) (..., 2) whose :func:`gravity_vector` points along ``g_unit_in_rover``.

    Inverts g / |g| = (-sin p, sin r cos p, cos r cos p): roll = atan2(g_y, g_z),
    pitch = atan2(-g_x, sqrt(g_y² + g_z²)). MER labels give this vector as
    ``ARTICULATION_DEV_VECTOR`` (name GRAVITY); it need not be exactly unit length.
    """
    g = as_float_array(g_unit_in_rover, ("*", 3), name="g_unit_in_rover")
    if np.any(np.linalg.norm(g, axis=-1) == 0.0):
        raise ValueError("g_unit_in_rover must be non-zero")
    roll = np.arctan2(g[..., 1], g[..., 2])
    pitch = np.arctan2(-g[..., 0], np.hypot(g[..., 1], g[..., 2]))
    return np.stack([roll, pitch], axis=-1)


def _dh_transforms(arm: ArmModel, theta: FloatArray) -> FloatArray:
    """A_i for angles theta (M, J): (M, J, 4, 4) (spec: arm.json)."""
    a, alpha, d = arm.a_m, arm.alpha_rad, arm.d_m
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    out = np.zeros((*theta.shape, 4, 4))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2], out[..., 0, 3] = ct, -st * ca, st * sa, a * ct
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2], out[..., 1, 3] = st, ct * ca, -ct * sa, a * st
    out[..., 2, 1], out[..., 2, 2], out[..., 2, 3] = sa, ca, d
    out[..., 3, 3] = 1.0
    return out


def dh_frames(arm: ArmModel, theta_rad: FloatArray) -> FloatArray:
    """Frames 0..J in the rover frame, (M, J+1, 4, 4), for DH angles ``theta_rad`` (M, J)."""
    links = _dh_transforms(arm, theta_rad)
    frames = np.empty((theta_rad.shape[0], arm.n_joints + 1, 4, 4))
    frames[:, 0] = arm.base.matrix()
    for i in range(arm.n_joints):
        frames[:, i + 1] = frames[:, i] @ links[:, i]
    return frames


def centres_of_mass(arm: ArmModel, frames: FloatArray) -> FloatArray:
    """Link centres of mass c_j in the rover frame, (M, J, 3), from frames (M, J+1, 4, 4)."""
    rot, origin = frames[:, 1:, :3, :3], frames[:, 1:, :3, 3]
    return np.asarray(np.einsum("mjab,jb->mja", rot, arm.com_m) + origin, dtype=np.float64)


def torques_from_frames(arm: ArmModel, frames: FloatArray, gravity: FloatArray) -> FloatArray:
    """tau_i = z_{i-1} · sum_{j>=i} (c_j - o_{i-1}) x (m_j g), (M, J) (spec: deflection)."""
    masses = arm.mass_kg
    weighted = masses[None, :, None] * centres_of_mass(arm, frames)
    # suffix sums over links j >= i: W_i = sum m_j c_j, M_i = sum m_j
    w_suffix = np.cumsum(weighted[:, ::-1], axis=1)[:, ::-1]
    m_suffix = np.cumsum(masses[::-1])[::-1]
    z_prev, o_prev = frames[:, :-1, :3, 2], frames[:, :-1, :3, 3]
    moment = np.cross(w_suffix - m_suffix[None, :, None] * o_prev, gravity[:, None, :])
    return np.asarray(np.einsum("mja,mja->mj", z_prev, moment), dtype=np.float64)


def flat_inputs(
    arm: ArmModel, joint_angles: npt.ArrayLike, attitude_rad: npt.ArrayLike | None
) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
    """Joint angles as (M, J), gravity vectors as (M, 3) and the leading shape of the poses."""
    q = _joint_angles(arm, joint_angles)
    lead = q.shape[:-1]
    att = _attitude(attitude_rad, lead)
    flat_q = q.reshape(-1, arm.n_joints)
    flat_g = gravity_vector(arm, att.reshape(-1, 2))
    return flat_q, flat_g, lead


def gravity_torques(
    arm: ArmModel, joint_angles: npt.ArrayLike, *, attitude_rad: npt.ArrayLike | None = None
) -> FloatArray:
    """Gravity torque about each joint axis, (..., J) in N·m, at the undeflected angles.

    Parameters
    ----------
    arm : ArmModel
    joint_angles : (..., J) array_like
        Commanded joint angles q (radians); theta_offset is added.
    attitude_rad : (2,) or (..., 2) array_like, optional
        Rover (roll, pitch); level when absent.
    """
    q, g, lead = flat_inputs(arm, joint_angles, attitude_rad)
    frames = dh_frames(arm, q + arm.theta_offset_rad)
    return torques_from_frames(arm, frames, g).reshape(*lead, arm.n_joints)


def forward_kinematics(
    arm: ArmModel,
    joint_angles: npt.ArrayLike,
    *,
    attitude_rad: npt.ArrayLike | None = None,
    deflection: bool = True,
) -> Kinematics:
    """Every DH frame and the tool frame in the rover frame, for one or many poses.

    Parameters
    ----------
    arm : ArmModel
    joint_angles : (..., J) array_like
        Commanded joint angles q (radians).
    attitude_rad : (2,) or (..., 2) array_like, optional
        Rover (roll, pitch), which tilts gravity; level when absent.
    deflection : bool
        Apply the first-order gravity sag (spec: deflection); ``False`` gives the rigid arm.

    Returns
    -------
    Kinematics
        Frames (..., J+1, 4, 4), tool (..., 4, 4), DH angles used and deflections (..., J).
    """
    q, g, lead = flat_inputs(arm, joint_angles, attitude_rad)
    theta0 = q + arm.theta_offset_rad
    frames = dh_frames(arm, theta0)
    if deflection:
        bend = arm.compliance_rad_per_nm * torques_from_frames(arm, frames, g)
        frames = dh_frames(arm, theta0 + bend)
    else:
        bend = np.zeros_like(theta0)
    tool = frames[:, -1] @ arm.tool.matrix()
    n = arm.n_joints
    return Kinematics(
        frames_in_rover=frames.reshape(*lead, n + 1, 4, 4),
        T_rover_from_tool=tool.reshape(*lead, 4, 4),
        theta_rad=(theta0 + bend).reshape(*lead, n),
        deflection_rad=bend.reshape(*lead, n),
    )


def fiducial_in_rover(
    arm: ArmModel,
    joint_angles: npt.ArrayLike,
    xyz_in_tool: npt.ArrayLike,
    normal_in_tool: npt.ArrayLike,
    *,
    attitude_rad: npt.ArrayLike | None = None,
    deflection: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """A fiducial's centre (..., 3) and unit normal (..., 3) in the rover frame.

    ``xyz_in_tool`` (3,) and ``normal_in_tool`` (3,) are in the tool frame (dataset.json
    ``fiducials``); the normal is normalised.
    """
    xyz = as_float_array(xyz_in_tool, (3,), name="xyz_in_tool")
    normal = as_float_array(normal_in_tool, (3,), name="normal_in_tool")
    length = float(np.linalg.norm(normal))
    if length == 0.0:
        raise ValueError("normal_in_tool must be non-zero, got [0, 0, 0]")
    tool = forward_kinematics(
        arm, joint_angles, attitude_rad=attitude_rad, deflection=deflection
    ).T_rover_from_tool
    points = tool[..., :3, :3] @ xyz + tool[..., :3, 3]
    normals = tool[..., :3, :3] @ (normal / length)
    return points, normals


def within_limits(arm: ArmModel, joint_angles: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """Whether every commanded angle lies in [min_rad, max_rad], shape (...)."""
    q = _joint_angles(arm, joint_angles)
    lo = np.array([j.min_rad for j in arm.joints])
    hi = np.array([j.max_rad for j in arm.joints])
    return np.asarray(np.all((q >= lo) & (q <= hi), axis=-1))


# --- perturbations --------------------------------------------------------------------------


def _joint_index(arm: ArmModel, joint: int, name: str) -> int:
    if isinstance(joint, bool) or not isinstance(joint, int) or not 1 <= joint <= arm.n_joints:
        raise ValueError(f"{name} keys must be joint numbers 1..{arm.n_joints}, got {joint!r}")
    return joint - 1


def _vector3(value: npt.ArrayLike | None, name: str) -> FloatArray | None:
    return None if value is None else as_float_array(value, (3,), name=name)


def apply_arm_changes(
    arm: ArmModel,
    *,
    joint_offset: Mapping[int, float] | None = None,
    compliance: Mapping[int, float] | None = None,
    link: Mapping[tuple[int, str], float] | None = None,
    base_rotation: npt.ArrayLike | None = None,
    base_translation: npt.ArrayLike | None = None,
    tool_translation: npt.ArrayLike | None = None,
    tool_rotation: npt.ArrayLike | None = None,
) -> ArmModel:
    """A new model with the effects of the diagnosis vocabulary (spec: cause table) applied.

    Parameters
    ----------
    joint_offset : {joint: rad}
        True angle = commanded + offset: added to theta_offset of that (1-based) joint.
    compliance : {joint: rad/(N·m)}
        Added to the joint's compliance.
    link : {(joint, "a" | "d"): m}
        Added to the link length a or offset d of that joint.
    base_rotation : (3,) array_like
        Rotation vector r in the rover frame turning the base about its origin:
        R_base <- exp(r) · R_base.
    base_translation : (3,) array_like
        Added to the base position, rover frame (m).
    tool_translation : (3,) array_like
        Moves the tool by this vector in the tool frame (m): T_tool <- T_tool · Tr(t).
    tool_rotation : (3,) array_like
        Rotation vector in the tool frame about the tool origin: R_tool <- R_tool · exp(r).

    Examples
    --------
    >>> arm = mer_arm("mera")
    >>> changed = apply_arm_changes(arm, joint_offset={3: 0.004}, link={(2, "a"): 0.002})
    >>> round(changed.joints[2].theta_offset_rad - arm.joints[2].theta_offset_rad, 6)
    0.004
    """
    joints = list(arm.joints)
    for joint, delta in (joint_offset or {}).items():
        i = _joint_index(arm, joint, "joint_offset")
        joints[i] = dataclasses.replace(
            joints[i], theta_offset_rad=joints[i].theta_offset_rad + float(delta)
        )
    for joint, delta in (compliance or {}).items():
        i = _joint_index(arm, joint, "compliance")
        joints[i] = dataclasses.replace(
            joints[i], compliance_rad_per_nm=joints[i].compliance_rad_per_nm + float(delta)
        )
    for key, delta in (link or {}).items():
        if not (isinstance(key, tuple) and len(key) == 2 and key[1] in ("a", "d")):
            raise ValueError(f"link keys must be (joint, 'a' | 'd'), got {key!r}")
        i = _joint_index(arm, key[0], "link")
        field = "a_m" if key[1] == "a" else "d_m"
        joints[i] = dataclasses.replace(
            joints[i], **{field: getattr(joints[i], field) + float(delta)}
        )
    base, tool = arm.base, arm.tool
    r_base = _vector3(base_rotation, "base_rotation")
    t_base = _vector3(base_translation, "base_translation")
    if r_base is not None:
        rotated = matrix_from_rotvec(r_base) @ base.rotation()
        base = RigidPose(xyz_m=base.xyz_m, rpy_rad=_rpy_tuple(rotated))
    if t_base is not None:
        base = RigidPose(xyz_m=_add(base.xyz_m, t_base), rpy_rad=base.rpy_rad)
    t_tool = _vector3(tool_translation, "tool_translation")
    r_tool = _vector3(tool_rotation, "tool_rotation")
    if t_tool is not None:
        tool = RigidPose(xyz_m=_add(tool.xyz_m, tool.rotation() @ t_tool), rpy_rad=tool.rpy_rad)
    if r_tool is not None:
        tool = RigidPose(
            xyz_m=tool.xyz_m, rpy_rad=_rpy_tuple(tool.rotation() @ matrix_from_rotvec(r_tool))
        )
    return dataclasses.replace(arm, joints=tuple(joints), base=base, tool=tool)


def _add(xyz: tuple[float, float, float], delta: FloatArray) -> tuple[float, float, float]:
    return (xyz[0] + float(delta[0]), xyz[1] + float(delta[1]), xyz[2] + float(delta[2]))


def _rpy_tuple(rotation: FloatArray) -> tuple[float, float, float]:
    rpy = rpy_from_matrix(rotation)
    return (float(rpy[0]), float(rpy[1]), float(rpy[2]))
