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


# --- the diagnosis's orientation observations ---------------------------------------------------


def _scene_world():  # type: ignore[no-untyped-def]
    from tests.diagnose_scenes import _rig, nominal_world

    return nominal_world(), {f.name: f.unit_normal for f in _rig().fiducials}


def _measurements(n: int = 3, **kw: object):  # type: ignore[no-untyped-def]
    from kvres_core.diagnosis.measurements import Measurements

    q = np.resize(Q, (n, 5))
    return Measurements(
        q, np.arange(n, dtype=float), ("mbcp",) * n, uv_left=np.zeros((n, 2)),
        uv_right=np.zeros((n, 2)), **kw,
    )  # fmt: skip


def test_camera_turn_recovers_the_rotation_a_model_was_turned_by() -> None:
    from kvres_core.camera import rotate_model
    from kvres_core.diagnosis.orientation_evidence import camera_turn
    from kvres_core.transforms import matrix_from_rotvec

    world, _ = _scene_world()
    rotvec = np.array([2e-3, -1e-3, 3e-3])
    turned = rotate_model(world.left, rotvec, about=np.zeros(3))
    np.testing.assert_allclose(
        camera_turn(world.left, turned), matrix_from_rotvec(rotvec), atol=1e-12
    )
    np.testing.assert_allclose(camera_turn(world.left, world.left), np.eye(3), atol=1e-12)


def test_predict_normals_reads_a_turned_head_as_the_plate_turned_back() -> None:
    from kvres_core.diagnosis.causes import Cause, apply_cause
    from kvres_core.diagnosis.orientation_evidence import predict_normals
    from kvres_core.transforms import matrix_from_rotvec

    world, faces = _scene_world()
    meas = _measurements()
    kinematic = predict_normals(world, meas, faces)
    np.testing.assert_allclose(kinematic, _normals(world.arm), atol=1e-12)
    rotvec = np.array([0.0, 4e-3, -2e-3])
    head = apply_cause(world, Cause.make("camera_rotation", camera="head"), rotvec)
    seen = predict_normals(head, meas, faces, reference=world)
    np.testing.assert_allclose(seen, kinematic @ matrix_from_rotvec(rotvec), atol=1e-12)  # R^T n
    # one camera turned: the normal read from both images turns half as much
    left = apply_cause(world, Cause.make("camera_rotation", camera="left"), rotvec)
    half = predict_normals(left, meas, faces, reference=world)
    turn = np.degrees(np.arccos(np.clip(np.sum(half * kinematic, axis=1), -1, 1)))
    full = np.degrees(np.arccos(np.clip(np.sum(seen * kinematic, axis=1), -1, 1)))
    np.testing.assert_allclose(turn, full / 2, rtol=1e-3)
    with pytest.raises(ValueError, match="normals_in_tool must give the normal of 'mbcp'"):
        predict_normals(world, meas, {})


def test_normal_jacobians_agree_with_the_arm_jacobian_and_ignore_translations() -> None:
    from kvres_core.diagnosis.causes import Cause
    from kvres_core.diagnosis.orientation_evidence import normal_jacobians

    world, faces = _scene_world()
    meas = _measurements()
    wrist = Cause.make("joint_offset", joint=5)
    shift = Cause.make("camera_translation", camera="right")
    jac = normal_jacobians(world, meas, faces, [wrist, shift])
    _, dn = pose_jacobians(world.arm, Q, FIDUCIAL, ["joint_offset[5]"])
    np.testing.assert_allclose(jac[wrist], dn, atol=1e-6)
    assert jac[shift].shape == (3, 3, 3) and np.all(np.abs(jac[shift]) < 1e-9)


def test_orientation_observations_whiten_scale_and_leave_out_unmeasured_rows() -> None:
    from kvres_core.diagnosis.causes import Cause, apply_cause
    from kvres_core.diagnosis.orientation_evidence import orientation_observations, predict_normals

    world, faces = _scene_world()
    wrist = Cause.make("joint_offset", joint=5)
    hidden = 2e-3
    measured = predict_normals(apply_cause(world, wrist, [hidden]), _measurements(), faces)
    measured[1] = np.nan  # not observable
    sigma = math.radians(0.2)
    meas = _measurements(normal_in_rover=measured, normal_stderr_rad=np.full(3, sigma))
    rows = orientation_observations(world, meas, faces, [wrist], scale=np.full(3, 0.5))
    assert rows.n_used == 2 and np.all(np.isnan(rows.residual[1]))
    assert np.all(rows.jacobian[wrist][1] == 0.0)
    keep = [0, 2]
    j = rows.jacobian[wrist][keep].reshape(-1, 1)
    estimate = np.linalg.lstsq(j, rows.residual[keep].reshape(-1), rcond=None)[0][0]
    assert estimate == pytest.approx(hidden, rel=2e-3)
    # whitened by sigma, in units of the position's noise: a turn of sigma is 0.5 "px"
    np.testing.assert_allclose(
        np.linalg.norm(rows.residual[keep], axis=1),
        0.5 / sigma * np.linalg.norm(measured[keep] - _normals(world.arm)[keep], axis=1),
        rtol=1e-3,
    )


def test_measurements_refuse_normals_that_are_not_unit_or_without_errors() -> None:
    with pytest.raises(ValueError, match="normal_in_rover and normal_stderr_rad must be given"):
        _measurements(normal_in_rover=np.tile([0.0, 0.0, 1.0], (3, 1)))
    with pytest.raises(ValueError, match="normal_in_rover row 2 must be a unit vector, got length"):
        _measurements(
            normal_in_rover=[[0, 0, 1], [0, 1, 0], [0, 0, 2]], normal_stderr_rad=[0.1, 0.1, 0.1]
        )
    with pytest.raises(
        ValueError, match=r"normal_stderr_rad row 0 must be > 0 \(or NaN\), got -0.1"
    ):
        _measurements(
            normal_in_rover=np.tile([0.0, 0.0, 1.0], (3, 1)), normal_stderr_rad=[-0.1, 0.1, 0.1]
        )
    nan_rows = _measurements(normal_in_rover=np.full((3, 3), np.nan), normal_stderr_rad=[0.1] * 3)
    assert not nan_rows.has_normals and nan_rows.subset([0, 2]).normal_in_rover.shape == (2, 3)


def _diagnose(scene, **kw):  # type: ignore[no-untyped-def]
    from kvres_core.diagnosis.diagnose import diagnose
    from kvres_core.io.dataset import ModelSet
    from tests.diagnose_scenes import _rig

    w = scene.nominal
    return diagnose(
        scene.measurements, arm=w.arm, fiducials=_rig().fiducials,
        model_set=ModelSet("atlo", w.left, w.right), seed=0,
        **{"noise_ratio": 1.0, **kw},  # the scenes' noise is independent in the two images
    )  # fmt: skip


def test_diagnosis_uses_the_normals_a_wrist_offset_turns() -> None:
    from kvres_core.diagnosis.causes import Cause
    from kvres_core.sim import Effect
    from tests.diagnose_scenes import make_scene

    hidden = 1.5e-3
    effect = Effect("joint_offset", (("joint", 5),), (hidden,))
    # image noise of 0.6 px: the plate's normal (0.25 deg) then carries much of the information
    scene = make_scene([effect], seed=11, n_poses=60, noise_px=0.6, normal_stderr_deg=0.25)
    alone, both = _diagnose(scene, orientation=False), _diagnose(scene)
    wrist = Cause.make("joint_offset", joint=5)
    assert both.findings and both.findings[0].cause == wrist
    top = both.findings[0]
    assert abs(top.estimate[0] - hidden) <= 3.0 * top.stderr[0]
    with_alone = [f for f in alone.findings if f.cause == wrist]
    # the normals shrink the standard error (information adds up), or find what position misses
    assert not with_alone or top.stderr[0] < 0.9 * with_alone[0].stderr[0]


def test_diagnosis_with_normals_finds_nothing_in_a_null_mission() -> None:
    from tests.diagnose_scenes import make_scene

    scene = make_scene([], seed=12, n_poses=60, normal_stderr_deg=0.25)
    assert _diagnose(scene).findings == ()
