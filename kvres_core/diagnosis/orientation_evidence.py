"""Orientation residuals as observations of the arm model's parameters, for the diagnosis.

A wrist offset (joint 5) or a rotation of the tool about its mount turns the plate's face far
more than it moves the plate's centre: 0.5 degrees at the wrist moves the MBCP by about
L * 0.5 deg = 1.1 mm (L = 0.13 m, the tool's lever) but turns its normal by the full 0.5
degrees, and a rotation about the plate's own centre does not move it at all. The measured
normal (:mod:`kvres_core.detection.plate_normal`) therefore adds rows to a fit of those parameters:

    r_k = (t0 . (n_meas - n_kin), t1 . (n_meas - n_kin)) / sigma_k,
    J_k = (t0 . dn/dp, t1 . dn/dp) / sigma_k,

with (t0, t1) two unit vectors perpendicular to the kinematic normal n_kin and sigma_k the
measurement's standard error: whitened rows that stack with the position rows' own
(:func:`orientation_rows`). :func:`pose_jacobians` gives both the position's and the normal's
derivatives with respect to parameters named as in :func:`kvres_core.arm.jacobian.param_names`
(``joint_offset[5]``, ``tool_rotation[x]``, ...), by central differences of the forward
kinematics (with gravity deflection), and :func:`detection_z` the significance a parameter
change reaches from given rows. :func:`with_orientation` adds the orientation residual to the
diagnosis's residual structure, so that its trends against the factors are shown with the
position's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray
from kvres_core.arm.jacobian import apply_param_deltas
from kvres_core.arm.kinematics import forward_kinematics
from kvres_core.arm.model import ArmModel
from kvres_core.detection.fiducials import Fiducial, plane_basis
from kvres_core.diagnosis.structure import ResidualStructure
from kvres_core.transforms import apply_transform

__all__ = [
    "ORIENTATION_RESIDUALS",
    "OrientationRows",
    "detection_z",
    "orientation_rows",
    "pose_jacobians",
    "with_orientation",
]


def _place(
    arm: ArmModel, q: FloatArray, fiducial: Fiducial, attitude: FloatArray | None
) -> tuple[FloatArray, FloatArray]:
    T = np.asarray(forward_kinematics(arm, q, attitude_rad=attitude).T_rover_from_tool)
    centre = apply_transform(T, fiducial.xyz_m)
    normal = np.einsum("pij,j->pi", T[..., :3, :3], fiducial.unit_normal)
    return np.asarray(centre, dtype=np.float64), np.asarray(normal, dtype=np.float64)


def pose_jacobians(
    arm: ArmModel,
    joint_angles: npt.ArrayLike,
    fiducial: Fiducial,
    names: Sequence[str],
    *,
    attitude_rad: npt.ArrayLike | None = None,
    step: float = 1e-6,
) -> tuple[FloatArray, FloatArray]:
    """Derivatives of the fiducial's centre and unit normal with respect to arm parameters.

    Parameters
    ----------
    arm : ArmModel
    joint_angles : (P, J) array_like
    fiducial : Fiducial
    names : sequence of str
        Parameters as in :func:`kvres_core.arm.jacobian.param_names`.
    attitude_rad : (P, 2) array_like, optional
        Rover roll and pitch per pose.
    step : float
        Central-difference step, in the parameters' units (radians, metres).

    Returns
    -------
    position_jacobian : (P, 3, K) ndarray
        Metres per unit.
    normal_jacobian : (P, 3, K) ndarray
        Per unit (radians of turn per radian for rotations).
    """
    q = as_float_array(joint_angles, ("N", arm.n_joints), name="joint_angles")
    attitude = (
        None
        if attitude_rad is None
        else as_float_array(attitude_rad, (q.shape[0], 2), name="attitude_rad")
    )
    if not names:
        raise ValueError("names must name at least one parameter, got none")
    position = np.zeros((q.shape[0], 3, len(names)))
    normal = np.zeros_like(position)
    for k, name in enumerate(names):
        plus = apply_param_deltas(arm, [name], [step])
        minus = apply_param_deltas(arm, [name], [-step])
        c_p, n_p = _place(plus, q, fiducial, attitude)
        c_m, n_m = _place(minus, q, fiducial, attitude)
        position[..., k] = (c_p - c_m) / (2.0 * step)
        normal[..., k] = (n_p - n_m) / (2.0 * step)
    return position, normal


@dataclass(frozen=True, eq=False)
class OrientationRows:
    """Whitened residual rows of measured normals and their Jacobian.

    ``residual`` (2P,) and ``jacobian`` (2P, K), two rows per pose (the tilt components
    about the kinematic normal, divided by the measurement's standard error); ``pose_index``
    (2P,) says which pose a row is of.
    """

    residual: FloatArray
    jacobian: FloatArray
    pose_index: npt.NDArray[np.int64]


def orientation_rows(
    measured_normals: npt.ArrayLike,
    kinematic_normals: npt.ArrayLike,
    stderr_rad: npt.ArrayLike,
    normal_jacobian: npt.ArrayLike,
) -> OrientationRows:
    """The rows the measured normals add to a fit (module notes).

    Parameters
    ----------
    measured_normals, kinematic_normals : (P, 3) array_like
        Unit normals, rover frame; rows with a NaN are left out.
    stderr_rad : (P,) array_like
        Standard error of each measured normal's tilt (one component).
    normal_jacobian : (P, 3, K) array_like
        :func:`pose_jacobians`' second output.
    """
    measured = as_float_array(measured_normals, ("N", 3), name="measured_normals", finite=False)
    kinematic = as_float_array(kinematic_normals, measured.shape, name="kinematic_normals")
    sigma = as_float_array(stderr_rad, (measured.shape[0],), name="stderr_rad", finite=False)
    jac = as_float_array(normal_jacobian, (measured.shape[0], 3, "N"), name="normal_jacobian")
    keep = np.all(np.isfinite(measured), axis=1) & np.isfinite(sigma) & (sigma > 0.0)
    t0, t1 = plane_basis(kinematic)
    tangent = np.stack([t0, t1], axis=1)  # (P, 2, 3)
    residual = np.einsum("pij,pj->pi", tangent, np.nan_to_num(measured) - kinematic)
    rows_jac = np.einsum("pij,pjk->pik", tangent, jac)
    residual = residual[keep] / sigma[keep, None]
    rows_jac = rows_jac[keep] / sigma[keep, None, None]
    index = np.repeat(np.flatnonzero(keep), 2)
    return OrientationRows(
        residual=np.asarray(residual.reshape(-1), dtype=np.float64),
        jacobian=np.asarray(rows_jac.reshape(-1, jac.shape[-1]), dtype=np.float64),
        pose_index=index.astype(np.int64),
    )


def detection_z(jacobian: npt.ArrayLike, value: float) -> float:
    """The significance (value over its standard error) of a one-parameter change ``value``
    fitted from whitened rows with this (N, 1) or (N,) Jacobian column."""
    j = np.asarray(jacobian, dtype=np.float64).reshape(-1)
    information = float(j @ j)
    return float(abs(value) * np.sqrt(information)) if information > 0.0 else 0.0


ORIENTATION_RESIDUALS = ("orientation_deg", "orientation_azimuth_deg", "orientation_elevation_deg")
"""The residual components :func:`with_orientation` adds to a residual structure."""


def with_orientation(
    structure: ResidualStructure, orientation_rad: npt.ArrayLike
) -> ResidualStructure:
    """The residual structure with the orientation residual of each row added, in degrees.

    Parameters
    ----------
    structure : ResidualStructure
        From :func:`kvres_core.diagnosis.structure.residual_structure` (N rows).
    orientation_rad : (N, 3) array_like
        Per row the angle between the measured and the kinematic normal and its azimuth and
        elevation parts (:func:`kvres_core.geometry.orientation.normal_residual`); NaN where no
        observable normal was measured.

    Notes
    -----
    The components are named :data:`ORIENTATION_RESIDUALS`; :func:`kvres_core.diagnosis.structure.
    factor_trends` then ranks the factors by them too (a wrist offset shows against joint 5's
    angle in the orientation long before it does in the position).
    """
    n = len(next(iter(structure.factors.values()))) if structure.factors else 0
    values = as_float_array(orientation_rad, (n, 3), name="orientation_rad", finite=False)
    residuals = dict(structure.residuals)
    for k, name in enumerate(ORIENTATION_RESIDUALS):
        residuals[name] = np.degrees(values[:, k])
    return ResidualStructure(structure.factors, residuals, structure.pose_id)
