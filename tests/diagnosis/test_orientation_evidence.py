"""Measured normals as observations of the arm's parameters, and the Table I analogue."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kvres_core.arm.jacobian import apply_param_deltas
from kvres_core.arm.kinematics import forward_kinematics, mer_arm
from kvres_core.detection.fiducials import mbcp, triad
from kvres_core.diagnosis.orientation_evidence import detection_z, orientation_rows, pose_jacobians
from kvres_core.report.orientation_table import plate_table_one

ARM = mer_arm("merb")
FIDUCIAL = mbcp()
Q = np.array(
    [
        (0.159, -0.811, 1.555, -3.007, -1.707),
        (-0.46, 0.021, 1.451, -0.35, 1.476),
        (-0.721, -0.405, 1.533, 3.093, -1.345),
    ]
)


def _normals(arm: object) -> np.ndarray:
    T = np.asarray(forward_kinematics(arm, Q).T_rover_from_tool)  # type: ignore[arg-type]
    return np.einsum("pij,j->pi", T[:, :3, :3], FIDUCIAL.unit_normal)


def test_pose_jacobians_match_a_finite_change_of_the_wrist() -> None:
    dp, dn = pose_jacobians(ARM, Q, FIDUCIAL, ["joint_offset[5]", "tool_rotation[x]"])
    assert dp.shape == dn.shape == (3, 3, 2)
    delta = math.radians(0.5)
    moved = _normals(apply_param_deltas(ARM, ["joint_offset[5]"], [delta]))
    # first order: the difference is of the order delta^2 / 2 = 4e-5
    np.testing.assert_allclose(moved - _normals(ARM), delta * dn[..., 0], atol=1e-4)
    # a wrist turn of 0.5 deg turns the face by about that, but moves the centre ~1 mm only
    turn = np.degrees(delta * np.linalg.norm(dn[..., 0], axis=1))
    assert np.all((turn > 0.3) & (turn < 0.6))
    assert np.all(delta * np.linalg.norm(dp[..., 0], axis=1) < 2e-3)


def test_orientation_rows_whiten_and_recover_a_hidden_wrist_offset() -> None:
    names = ["joint_offset[5]"]
    _, dn = pose_jacobians(ARM, Q, FIDUCIAL, names)
    hidden = math.radians(0.4)
    measured = _normals(apply_param_deltas(ARM, names, [hidden]))
    sigma = np.full(3, math.radians(0.1))
    rows = orientation_rows(measured, _normals(ARM), sigma, dn)
    assert rows.residual.shape == (6,) and rows.jacobian.shape == (6, 1)
    estimate = np.linalg.lstsq(rows.jacobian, rows.residual, rcond=None)[0][0]
    assert estimate == pytest.approx(hidden, rel=1e-3)
    assert detection_z(rows.jacobian, hidden) > 5.0
    # a row without a measured normal is left out
    measured[1] = np.nan
    assert orientation_rows(measured, _normals(ARM), sigma, dn).pose_index.tolist() == [0, 0, 2, 2]


def test_plate_table_one_refuses_a_wrong_triad() -> None:
    with pytest.raises(ValueError, match="triad must be three distinct fiducials, got 1"):
        plate_table_one({}, [FIDUCIAL])
    assert plate_table_one({}, list(triad())) == {}


def test_with_orientation_adds_the_residual_in_degrees_to_the_structure() -> None:
    from kvres_core.diagnosis.orientation_evidence import ORIENTATION_RESIDUALS, with_orientation
    from kvres_core.diagnosis.structure import ResidualStructure, factor_trends

    rng = np.random.default_rng(3)
    joint5 = rng.uniform(-1.0, 1.0, 40)
    structure = ResidualStructure(
        {"sol": np.arange(40.0), "joint5": joint5},
        {"residual_mm": rng.normal(2.0, 0.2, 40)},
        tuple(f"p{k}" for k in range(40)),
    )
    # an orientation residual that follows joint 5, one row without a measured normal
    angles = np.stack([np.radians(1.0 + joint5), np.zeros(40), np.radians(1.0 + joint5)], axis=1)
    angles[7] = np.nan
    out = with_orientation(structure, angles)
    assert set(out.residuals) == {"residual_mm", *ORIENTATION_RESIDUALS}
    assert out.residuals["orientation_deg"][0] == pytest.approx(1.0 + joint5[0])
    assert np.isnan(out.residuals["orientation_deg"][7])
    trends = factor_trends(out, bins=4)
    assert trends["joint5"]["strongest"][0] in ("orientation_deg", "orientation_elevation_deg")
    with pytest.raises(ValueError, match="orientation_rad must have shape"):
        with_orientation(structure, np.zeros((3, 3)))
