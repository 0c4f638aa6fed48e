"""Jacobians of a fiducial's position in the rover frame, for fitting arm effects.

With the deflected model of :mod:`kvres_core.arm.kinematics`, the fiducial at ``x`` in the tool
frame is

    p = T_rover_from_tool(theta) · x,   theta = theta0 + K · tau(theta0),   theta0 = q + offset

where tau is evaluated on the rigid frames built from theta0 (spec: gravity deflection). So

    dp/dq = J_theta · (I + K · dtau/dtheta0)

with the geometric Jacobian J_theta[:, i] = z_{i-1} × (p − o_{i-1}) on the deflected frames, and
for a model parameter b

    dp/db = (∂p/∂b at theta) + J_theta · K · ∂tau/∂b (at theta0).

Both parts are analytic: each parameter moves the frames distal of some joint rigidly (a
rotation about an axis, or a translation), and ∂tau follows from how that motion moves the
axes z_{i-1}, origins o_{i-1} and centres of mass c_j (see :func:`_torque_rate`).

Parameter vector order (:func:`fiducial_jacobian_params`, :func:`apply_param_deltas`): the
groups in :data:`PARAM_GROUPS` order, each expanded per joint (1-based) or per axis (x, y, z):

=====================  ==========================================================  =======
group                  meaning                                                     unit
=====================  ==========================================================  =======
``joint_offset``       added to theta_offset (true angle = commanded + offset)     rad
``compliance``         added to the joint compliance                               rad/N·m
``link_a``             added to the link length a                                  m
``link_d``             added to the link offset d                                  m
``base_rotation``      rotation vector, rover frame, about the base origin         rad
``base_translation``   base position, rover frame                                  m
``tool_translation``   fiducial / tool offset along the tool axes                  m
``tool_rotation``      rotation vector, tool frame, about the tool origin          rad
=====================  ==========================================================  =======

Names read ``joint_offset[3]``, ``link_a[2]``, ``base_rotation[x]``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray
from kvres_core.arm.kinematics import (
    apply_arm_changes,
    centres_of_mass,
    dh_frames,
    flat_inputs,
    torques_from_frames,
)
from kvres_core.arm.model import ArmModel

__all__ = [
    "PARAM_GROUPS",
    "apply_param_deltas",
    "fiducial_jacobian_joints",
    "fiducial_jacobian_params",
    "param_names",
]


PARAM_GROUPS: tuple[str, ...] = (
    "joint_offset",
    "compliance",
    "link_a",
    "link_d",
    "base_rotation",
    "base_translation",
    "tool_translation",
    "tool_rotation",
)
_PER_JOINT = ("joint_offset", "compliance", "link_a", "link_d")
_AXES = ("x", "y", "z")


def param_names(arm: ArmModel, params: Sequence[str] = PARAM_GROUPS) -> tuple[str, ...]:
    """The names of the parameter vector for the groups ``params``, in order."""
    names: list[str] = []
    for group in _check_groups(params):
        if group in _PER_JOINT:
            names += [f"{group}[{i}]" for i in range(1, arm.n_joints + 1)]
        else:
            names += [f"{group}[{axis}]" for axis in _AXES]
    return tuple(names)


def _check_groups(params: Sequence[str]) -> tuple[str, ...]:
    if isinstance(params, str):
        params = (params,)
    for group in params:
        if group not in PARAM_GROUPS:
            raise ValueError(f"params must name groups of {PARAM_GROUPS}, got {group!r}")
    return tuple(params)


class _State:
    """Rigid frames (theta0), deflected frames (theta), centres of mass, gravity, the point."""

    def __init__(
        self,
        arm: ArmModel,
        joint_angles: npt.ArrayLike,
        xyz_in_tool: npt.ArrayLike,
        attitude_rad: npt.ArrayLike | None,
        deflection: bool,
    ) -> None:
        q, self.gravity, self.lead = flat_inputs(arm, joint_angles, attitude_rad)
        self.x_tool = as_float_array(xyz_in_tool, (3,), name="xyz_in_tool")
        self.arm = arm
        self.deflection = deflection
        self.rigid = dh_frames(arm, q + arm.theta_offset_rad)
        self.k = arm.compliance_rad_per_nm if deflection else np.zeros(arm.n_joints)
        self.tau = torques_from_frames(arm, self.rigid, self.gravity)
        bent = q + arm.theta_offset_rad + self.k * self.tau
        self.frames = dh_frames(arm, bent) if deflection else self.rigid
        self.coms = centres_of_mass(arm, self.rigid)
        self.tool = self.frames[:, -1] @ arm.tool.matrix()
        self.point = self.tool[:, :3, :3] @ self.x_tool + self.tool[:, :3, 3]
        z, o = self.frames[:, :-1, :3, 2], self.frames[:, :-1, :3, 3]
        # geometric Jacobian on the deflected frames, (M, 3, J)
        self.j_theta = np.cross(z, self.point[:, None, :] - o).transpose(0, 2, 1)

    def through_deflection(self, dtau: FloatArray) -> FloatArray:
        """J_theta · K · dtau for dtau (M, J) -> (M, 3)."""
        return np.asarray(np.einsum("maj,mj->ma", self.j_theta, self.k * dtau))


def _torque_rate(
    state: _State,
    start: int,
    *,
    omega: FloatArray | None = None,
    pivot: FloatArray | None = None,
    velocity: FloatArray | None = None,
) -> FloatArray:
    """d tau / d b, (M, J), when b moves the rigid frames start..J (and links start..J).

    The motion is a rotation with rate ``omega`` (M, 3) about ``pivot`` (M, 3), or a
    translation with rate ``velocity`` (M, 3). With S_i = sum_{j>=i} (c_j − o_{i-1}) x F_j,
    F_j = m_j g and tau_i = z_{i-1} · S_i:

        dtau_i = dz_{i-1} · S_i + z_{i-1} · sum_{j>=i} (dc_j − do_{i-1}) x F_j.
    """
    arm, frames, g = state.arm, state.rigid, state.gravity
    masses = arm.mass_kg
    n = arm.n_joints
    weighted = masses[None, :, None] * state.coms
    w_suffix = np.concatenate(
        [np.cumsum(weighted[:, ::-1], axis=1)[:, ::-1], 0 * weighted[:, :1]], 1
    )
    m_suffix = np.append(np.cumsum(masses[::-1])[::-1], 0.0)
    out = np.zeros((frames.shape[0], n))
    for i in range(1, n + 1):
        z, o = frames[:, i - 1, :3, 2], frames[:, i - 1, :3, 3]
        axis_moves = i - 1 >= start
        first = max(i, start) - 1  # 0-based first link whose centre of mass moves
        w_moved, m_moved = w_suffix[:, first], m_suffix[first]
        if omega is not None and pivot is not None:
            dcom = np.cross(omega, w_moved - m_moved * pivot)  # sum over moved links of m_j dc_j
            term = np.cross(dcom, g)
            if axis_moves:
                s_i = np.cross(w_suffix[:, i - 1] - m_suffix[i - 1] * o, g)
                dz = np.cross(omega, z)
                do = np.cross(omega, o - pivot)
                term = term - np.cross(m_suffix[i - 1] * do, g)
                out[:, i - 1] = np.einsum("ma,ma->m", dz, s_i)
            out[:, i - 1] += np.einsum("ma,ma->m", z, term)
        elif velocity is not None:
            term = np.cross(m_moved * velocity, g)
            if axis_moves:
                term = term - np.cross(m_suffix[i - 1] * velocity, g)
            out[:, i - 1] = np.einsum("ma,ma->m", z, term)
    return out


def _joint_columns(state: _State) -> FloatArray:
    """dp/dq (M, 3, J), including the deflection's dependence on q."""
    if not state.deflection:
        return state.j_theta
    columns = np.empty_like(state.j_theta)
    for k in range(1, state.arm.n_joints + 1):
        axis = state.rigid[:, k - 1, :3, 2]
        pivot = state.rigid[:, k - 1, :3, 3]
        dtau = _torque_rate(state, k, omega=axis, pivot=pivot)
        columns[:, :, k - 1] = state.j_theta[:, :, k - 1] + state.through_deflection(dtau)
    return columns


def fiducial_jacobian_joints(
    arm: ArmModel,
    joint_angles: npt.ArrayLike,
    xyz_in_tool: npt.ArrayLike,
    *,
    attitude_rad: npt.ArrayLike | None = None,
    deflection: bool = True,
) -> FloatArray:
    """d(fiducial position in the rover frame) / d(commanded joint angles), (..., 3, J).

    Parameters
    ----------
    arm : ArmModel
    joint_angles : (..., J) array_like
    xyz_in_tool : (3,) array_like
        The fiducial centre in the tool frame (m).
    attitude_rad : (2,) or (..., 2) array_like, optional
    deflection : bool
        Differentiate the deflected model (default) or the rigid one.
    """
    state = _State(arm, joint_angles, xyz_in_tool, attitude_rad, deflection)
    return _joint_columns(state).reshape(*state.lead, 3, arm.n_joints)


def fiducial_jacobian_params(
    arm: ArmModel,
    joint_angles: npt.ArrayLike,
    xyz_in_tool: npt.ArrayLike,
    *,
    params: Sequence[str] = PARAM_GROUPS,
    attitude_rad: npt.ArrayLike | None = None,
    deflection: bool = True,
) -> tuple[FloatArray, tuple[str, ...]]:
    """d(fiducial position in the rover frame) / d(model parameters), (..., 3, P), and names.

    ``params`` selects groups of :data:`PARAM_GROUPS`; the columns follow :func:`param_names`.
    A parameter vector ``delta`` of those names changes the model as
    :func:`apply_param_deltas` does, so p(apply_param_deltas(arm, names, delta)) ≈ p + J · delta.
    """
    groups = _check_groups(params)
    state = _State(arm, joint_angles, xyz_in_tool, attitude_rad, deflection)
    n, m_poses = arm.n_joints, state.point.shape[0]
    blocks: list[FloatArray] = []
    eye = np.broadcast_to(np.eye(3), (m_poses, 3, 3))
    for group in groups:
        cols: list[FloatArray] = []
        if group == "joint_offset":
            joint_cols = _joint_columns(state)
            cols = [joint_cols[:, :, k] for k in range(n)]
        elif group == "compliance":
            cols = [state.j_theta[:, :, k] * state.tau[:, k, None] for k in range(n)]
            if not deflection:
                cols = [np.zeros((m_poses, 3)) for _ in range(n)]
        elif group in ("link_a", "link_d"):
            for k in range(1, n + 1):
                # a_k moves frames k.. along x_k; d_k along z_{k-1}
                pick = (k, 0) if group == "link_a" else (k - 1, 2)
                direct = state.frames[:, pick[0], :3, pick[1]]
                v_rigid = state.rigid[:, pick[0], :3, pick[1]]
                dtau = _torque_rate(state, k, velocity=v_rigid)
                cols.append(direct + state.through_deflection(dtau))
        elif group == "base_rotation":
            origin = state.rigid[:, 0, :3, 3]
            for axis in range(3):
                omega = eye[:, :, axis]
                direct = np.cross(omega, state.point - origin)
                dtau = _torque_rate(state, 0, omega=omega, pivot=origin)
                cols.append(direct + state.through_deflection(dtau))
        elif group == "base_translation":
            cols = [eye[:, :, axis] for axis in range(3)]
        elif group == "tool_translation":
            cols = [state.tool[:, :3, axis] for axis in range(3)]
        else:  # tool_rotation: p = T_tool · exp(r) · x, dp/dr_a = R_tool (e_a × x)
            for axis in range(3):
                in_tool = np.cross(np.eye(3)[axis], state.x_tool)
                cols.append(state.tool[:, :3, :3] @ in_tool)
        blocks.append(np.stack(cols, axis=-1))
    jac = np.concatenate(blocks, axis=-1)
    return jac.reshape(*state.lead, 3, jac.shape[-1]), param_names(arm, groups)


def apply_param_deltas(arm: ArmModel, names: Sequence[str], deltas: npt.ArrayLike) -> ArmModel:
    """Apply a parameter vector (names as :func:`param_names`) through ``apply_arm_changes``."""
    values = as_float_array(deltas, (len(names),), name="deltas")
    offsets: dict[int, float] = {}
    compliance: dict[int, float] = {}
    link: dict[tuple[int, str], float] = {}
    vectors = {g: np.zeros(3) for g in PARAM_GROUPS if g not in _PER_JOINT}
    used: set[str] = set()
    for name, value in zip(names, values, strict=True):
        group, _, rest = name.partition("[")
        index = rest.rstrip("]")
        if group not in PARAM_GROUPS or not rest.endswith("]"):
            raise ValueError(f"names must be parameter names such as 'link_a[2]', got {name!r}")
        if group in _PER_JOINT:
            if not index.isdigit():
                raise ValueError(f"names: {name!r} needs a joint number, e.g. '{group}[2]'")
            joint = int(index)
            if group == "joint_offset":
                offsets[joint] = offsets.get(joint, 0.0) + float(value)
            elif group == "compliance":
                compliance[joint] = compliance.get(joint, 0.0) + float(value)
            else:
                key = (joint, group[-1])
                link[key] = link.get(key, 0.0) + float(value)
        else:
            if index not in _AXES:
                raise ValueError(f"names: {name!r} needs an axis x, y or z, e.g. '{group}[x]'")
            vectors[group][_AXES.index(index)] += float(value)
            used.add(group)

    def vector(group: str) -> FloatArray | None:
        return vectors[group] if group in used else None

    return apply_arm_changes(
        arm,
        joint_offset=offsets,
        compliance=compliance,
        link=link,
        base_rotation=vector("base_rotation"),
        base_translation=vector("base_translation"),
        tool_translation=vector("tool_translation"),
        tool_rotation=vector("tool_rotation"),
    )
