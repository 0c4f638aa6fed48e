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

In the diagnosis. :func:`orientation_observations` gives, for measurements that carry measured
normals (:attr:`~kvres_core.diagnosis.measurements.Measurements.normal_in_rover`), the same two
rows per pose for every cause of the vocabulary, so that :func:`kvres_core.diagnosis.diagnose.
diagnose` stacks them beside the image positions: the selection's criteria, its F-tests and a
finding's estimate then use them. The position rows are not whitened (their noise is fitted),
so the orientation rows are put on the same footing: whitened by their standard error, then
multiplied by the position's noise per number (``scale``: the detector's noise measured by the
epipolar departures, :func:`kvres_core.diagnosis.lack_of_fit.epipolar_noise`), so that both kinds
of rows have the same variance. What a cause does to a measured normal
(:func:`predict_normals`): an arm or target change turns the kinematic normal; a camera turned
by R shows the plate turned by Rᵀ (the normal is read through the nominal cameras), and a
normal read from both images takes the mean of the two cameras' views; a camera translation
leaves it (to first order). Rows without an observable normal are left out (NaN).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray
from kvres_core.arm.jacobian import apply_param_deltas
from kvres_core.arm.kinematics import fiducial_in_rover, forward_kinematics
from kvres_core.arm.model import ArmModel
from kvres_core.camera import CameraModel
from kvres_core.detection.fiducials import Fiducial, plane_basis
from kvres_core.diagnosis.causes import Cause, World, apply_cause
from kvres_core.diagnosis.measurements import Measurements
from kvres_core.diagnosis.structure import ResidualStructure
from kvres_core.transforms import apply_transform

__all__ = [
    "ORIENTATION_RESIDUALS",
    "OrientationObservations",
    "OrientationRows",
    "camera_turn",
    "detection_z",
    "normal_jacobians",
    "orientation_observations",
    "orientation_rows",
    "pose_jacobians",
    "predict_normals",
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


# --- the diagnosis's orientation observations -------------------------------------------------


def camera_turn(reference: CameraModel, model: CameraModel) -> FloatArray:
    """The rotation R (3, 3) that turns ``reference``'s axes into ``model``'s.

    :func:`kvres_core.camera.rotate_model` maps A, H, V to R A, R H, R V; so with
    M = [A H V], R = M' M⁻¹ (made orthonormal by its polar decomposition).
    """
    before = np.stack([reference.a, reference.h, reference.v], axis=1)
    after = np.stack([model.a, model.h, model.v], axis=1)
    turn = after @ np.linalg.inv(before)
    u, _, vt = np.linalg.svd(turn)
    return np.asarray(u @ vt, dtype=np.float64)


def predict_normals(
    world: World,
    meas: Measurements,
    normals_in_tool: Mapping[str, npt.ArrayLike],
    *,
    reference: World | None = None,
) -> FloatArray:
    """The unit normal (N, 3) a plate measurement would read under ``world`` (module notes).

    Parameters
    ----------
    world : World
        The world the images were taken in.
    meas : Measurements
    normals_in_tool : {name: (3,) array_like}
        Each target's face normal in the tool frame.
    reference : World, optional
        The world whose cameras the normal is read through (the nominal one); by default
        ``world`` itself (the kinematic normal).
    """
    out = np.empty((meas.n, 3))
    names = np.asarray(meas.fiducial, dtype=object)
    for name in sorted(set(meas.fiducial)):
        if name not in normals_in_tool:
            raise ValueError(
                f"normals_in_tool must give the normal of {name!r}, got {sorted(normals_in_tool)}"
            )
        rows = names == name
        att = None if meas.attitude_rad is None else meas.attitude_rad[rows]
        _, normals = fiducial_in_rover(
            world.arm, meas.joint_angles[rows], world.target(name), normals_in_tool[name],
            attitude_rad=att,
        )  # fmt: skip
        out[rows] = normals
    if reference is None or world.left is None or world.right is None:
        return out
    if reference.left is None or reference.right is None:
        raise ValueError("reference must have camera models when world has them")
    turns = [camera_turn(reference.left, world.left), camera_turn(reference.right, world.right)]
    seen = 0.5 * sum(np.einsum("ji,pj->pi", turn, out) for turn in turns)  # mean of R^T n
    return np.asarray(seen / np.linalg.norm(seen, axis=1, keepdims=True), dtype=np.float64)


def normal_jacobians(
    world: World,
    meas: Measurements,
    normals_in_tool: Mapping[str, npt.ArrayLike],
    causes: Sequence[Cause],
) -> dict[Cause, FloatArray]:
    """d measured normal / d value of each cause at ``world``, (N, 3, k) per unit value, by
    central differences of :func:`predict_normals` (with the cameras read as ``world``'s)."""
    out: dict[Cause, FloatArray] = {}
    for cause in causes:
        h = cause.kind.step
        cols = []
        for axis in range(cause.size):
            e = np.zeros(cause.size)
            e[axis] = h
            plus = predict_normals(
                apply_cause(world, cause, e), meas, normals_in_tool, reference=world
            )
            minus = predict_normals(
                apply_cause(world, cause, -e), meas, normals_in_tool, reference=world
            )
            cols.append((plus - minus) / (2.0 * h))
        out[cause] = np.stack(cols, axis=-1)
    return out


@dataclass(frozen=True, eq=False)
class OrientationObservations:
    """The orientation rows of a diagnosis problem, aligned with its measurements.

    ``residual`` (N, 2): the measured normal's tilt from the nominal world's about two
    directions perpendicular to it, whitened by its standard error and multiplied by
    ``scale`` (N,), the position's noise per number (module notes), NaN where no observable
    normal was measured; ``jacobian`` maps each cause to its (N, 2, k) rows per unit value,
    in the same units.
    """

    residual: FloatArray
    jacobian: dict[Cause, FloatArray]
    scale: FloatArray

    @property
    def n_used(self) -> int:
        """Poses whose normal is used."""
        return int(np.count_nonzero(np.all(np.isfinite(self.residual), axis=1)))


def orientation_observations(
    world: World,
    meas: Measurements,
    normals_in_tool: Mapping[str, npt.ArrayLike],
    causes: Sequence[Cause],
    *,
    scale: npt.ArrayLike,
) -> OrientationObservations:
    """The whitened orientation rows of ``meas`` and their Jacobians (module notes).

    Parameters
    ----------
    world : World
        The nominal world.
    meas : Measurements
        With ``normal_in_rover`` and ``normal_stderr_rad``.
    normals_in_tool : {name: (3,) array_like}
    causes : sequence of Cause
    scale : (N,) array_like
        The position's noise per number of each row (pixels of its image); rows where it is
        not finite and positive are left out.
    """
    if meas.normal_in_rover is None or meas.normal_stderr_rad is None:
        raise ValueError("meas must carry normal_in_rover and normal_stderr_rad")
    weight = as_float_array(scale, (meas.n,), name="scale", finite=False)
    nominal = predict_normals(world, meas, normals_in_tool)
    t0, t1 = plane_basis(nominal)
    tangent = np.stack([t0, t1], axis=1)  # (N, 2, 3)
    sigma = meas.normal_stderr_rad
    keep = (
        np.all(np.isfinite(meas.normal_in_rover), axis=1)
        & np.isfinite(sigma)
        & (sigma > 0.0)
        & np.isfinite(weight)
        & (weight > 0.0)
    )
    factor = np.where(keep, weight / np.where(keep, sigma, 1.0), np.nan)
    measured = np.nan_to_num(meas.normal_in_rover)
    residual = np.einsum("pij,pj->pi", tangent, measured - nominal) * factor[:, None]
    rows_factor = np.where(keep, factor, 0.0)  # rows left out: NaN residual, zero columns
    jacobian = {
        cause: np.einsum("pij,pjk->pik", tangent, jac) * rows_factor[:, None, None]
        for cause, jac in normal_jacobians(world, meas, normals_in_tool, causes).items()
    }
    return OrientationObservations(np.asarray(residual, dtype=np.float64), jacobian, weight)
