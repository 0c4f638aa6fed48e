"""The true world under each kind of effect moves the fiducial the way its geometry says."""

from __future__ import annotations

import numpy as np
import pytest

from kvres_core.arm.kinematics import fiducial_in_rover, forward_kinematics, gravity_torques
from kvres_core.errors import ConfigurationError
from kvres_core.sim import mer_rig, parse_effect, true_world
from kvres_core.sim.world import camera_pair_midpoint
from kvres_core.transforms import matrix_from_rotvec

RIG = mer_rig("merb")
# an arm reaching forward over the ground in front of the rover, plate facing the cameras
Q = np.array([[0.2, 0.34, 2.01, -0.73, 1.62], [-0.45, 0.14, 0.48, 0.39, 1.78]])


def _truth_uv(world, side: str) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    fid = world.fiducials[0]
    points, _ = fiducial_in_rover(world.arm, Q, fid.xyz_m, fid.normal)
    model = world.left if side == "left" else world.right
    uv, _ = model.project(points)
    return points, uv


def test_no_effect_is_the_nominal_world() -> None:
    world = true_world(RIG, (), 300)
    assert world.arm == RIG.arm
    assert world.left == RIG.left
    assert world.right == RIG.right
    assert world.fiducials == RIG.fiducials


def test_camera_rotation_of_one_camera_is_the_inverse_motion_of_the_points() -> None:
    r = np.array([0.0, 0.0044, -0.002])
    world = true_world(
        RIG, [parse_effect(f"camera_rotation:camera=right,rotation_rad={r[0]};{r[1]};{r[2]}")], 0
    )
    points, uv = _truth_uv(world, "right")
    c = RIG.right.c
    # a camera turned by R about C sees P where the nominal camera sees C + R^T (P - C)
    moved = c + (points - c) @ matrix_from_rotvec(r)
    expected, _ = RIG.right.project(moved)
    np.testing.assert_allclose(uv, expected, atol=1e-6)
    _, uv_left = _truth_uv(world, "left")
    nominal_left, _ = RIG.left.project(points)
    np.testing.assert_array_equal(uv_left, nominal_left)
    # 4.4 mrad of pitch is about 2 pixels at the hazcam's 2.2 mrad per pixel
    shift = np.linalg.norm(uv - RIG.right.project(points)[0], axis=1)
    assert np.all((shift > 1.2) & (shift < 3.5))


def test_head_rotation_turns_both_cameras_about_their_midpoint() -> None:
    r = np.array([0.001, -0.002, 0.003])
    effect = parse_effect("camera_rotation:camera=head,rotation_rad=[0.001,-0.002,0.003]")
    world = true_world(RIG, [effect], 0)
    mid = camera_pair_midpoint(RIG.left, RIG.right)
    rot = matrix_from_rotvec(r)
    for side, nominal in (("left", RIG.left), ("right", RIG.right)):
        points, uv = _truth_uv(world, side)
        expected, _ = nominal.project(mid + (points - mid) @ rot)
        np.testing.assert_allclose(uv, expected, atol=1e-6)


def test_camera_translation_shifts_the_camera_centre() -> None:
    t = np.array([0.0, 0.003, -0.001])
    world = true_world(
        RIG, [parse_effect("camera_translation:camera=left,translation_m=[0,0.003,-0.001]")], 0
    )
    points, uv = _truth_uv(world, "left")
    expected, _ = RIG.left.project(points - t)
    np.testing.assert_allclose(uv, expected, atol=1e-9)


def test_joint_offset_is_an_encoder_offset() -> None:
    world = true_world(RIG, [parse_effect("joint_offset:joint=1,offset_rad=0.004")], 0)
    fid = RIG.fiducials[0]
    true_points, _ = fiducial_in_rover(world.arm, Q, fid.xyz_m, fid.normal)
    shifted = Q + np.array([0.004, 0, 0, 0, 0])
    expected, _ = fiducial_in_rover(RIG.arm, shifted, fid.xyz_m, fid.normal)
    np.testing.assert_allclose(true_points, expected, atol=1e-12)
    # joint 1 turns about the (vertical) z axis of the base: the move is 4 mrad times the
    # horizontal distance of the plate from that axis, and horizontal
    base = RIG.arm.base.xyz_m
    nominal, _ = fiducial_in_rover(RIG.arm, Q, fid.xyz_m, fid.normal)
    radius = np.hypot(nominal[:, 0] - base[0], nominal[:, 1] - base[1])
    move = true_points - nominal
    np.testing.assert_allclose(np.linalg.norm(move[:, :2], axis=1), 0.004 * radius, rtol=0.02)


def test_link_length_moves_along_the_link() -> None:
    world = true_world(RIG, [parse_effect("link_length:joint=2,term=a,delta_m=0.002")], 0)
    fid = RIG.fiducials[0]
    rigid_true, _ = fiducial_in_rover(world.arm, Q, fid.xyz_m, fid.normal, deflection=False)
    rigid_nom, _ = fiducial_in_rover(RIG.arm, Q, fid.xyz_m, fid.normal, deflection=False)
    x2 = forward_kinematics(RIG.arm, Q, deflection=False).frames_in_rover[:, 2, :3, 0]
    np.testing.assert_allclose(rigid_true - rigid_nom, 0.002 * x2, atol=1e-12)


def test_tool_offset_moves_the_plate_in_the_tool_frame() -> None:
    world = true_world(
        RIG, [parse_effect("tool_offset:fiducial=mbcp,translation_m=[0.003,0,0]")], 0
    )
    tool = forward_kinematics(RIG.arm, Q).T_rover_from_tool
    fid = world.fiducials[0]
    points, _ = fiducial_in_rover(world.arm, Q, fid.xyz_m, fid.normal)
    nominal, _ = fiducial_in_rover(RIG.arm, Q, RIG.fiducials[0].xyz_m, fid.normal)
    np.testing.assert_allclose(points - nominal, 0.003 * tool[:, :3, 0], atol=1e-12)


def test_base_translation_and_rotation_are_rigid_motions() -> None:
    fid = RIG.fiducials[0]
    nominal, _ = fiducial_in_rover(RIG.arm, Q, fid.xyz_m, fid.normal, deflection=False)
    moved = true_world(RIG, [parse_effect("base_translation:translation_m=[0.001,-0.002,0]")], 0)
    p, _ = fiducial_in_rover(moved.arm, Q, fid.xyz_m, fid.normal, deflection=False)
    np.testing.assert_allclose(p - nominal, [[0.001, -0.002, 0.0]] * 2, atol=1e-12)
    turned = true_world(RIG, [parse_effect("base_rotation:rotation_rad=[0,0,0.003]")], 0)
    p, _ = fiducial_in_rover(turned.arm, Q, fid.xyz_m, fid.normal, deflection=False)
    base = np.asarray(RIG.arm.base.xyz_m)
    expected = base + (nominal - base) @ matrix_from_rotvec([0, 0, 0.003]).T
    np.testing.assert_allclose(p, expected, atol=1e-9)


def test_softer_shoulder_turns_the_arm_about_joint_2_by_compliance_times_torque() -> None:
    extra = 2e-4
    world = true_world(
        RIG, [parse_effect(f"joint_compliance:joint=2,compliance_rad_per_nm={extra}")], 0
    )
    fid = RIG.fiducials[0]
    soft, _ = fiducial_in_rover(world.arm, Q, fid.xyz_m, fid.normal)
    nominal, _ = fiducial_in_rover(RIG.arm, Q, fid.xyz_m, fid.normal)
    tau = gravity_torques(RIG.arm, Q)[:, 1]
    frames = forward_kinematics(RIG.arm, Q).frames_in_rover
    axis, origin = frames[:, 1, :3, 2], frames[:, 1, :3, 3]
    # first order: a small extra turn d = extra * tau of joint 2 moves p by d z1 x (p - o1)
    expected = (extra * tau)[:, None] * np.cross(axis, nominal - origin)
    np.testing.assert_allclose(soft - nominal, expected, atol=0.05 * np.abs(expected).max())
    assert expected[1, 2] > 0.0005  # the reaching pose droops (+z is down) by over 0.5 mm


def test_onset_and_drift_change_the_truth_with_the_sol() -> None:
    effect = parse_effect("joint_offset:joint=3,offset_rad=0.002,onset_sol=100,drift_per_sol=1e-5")
    assert true_world(RIG, [effect], 99).arm == RIG.arm
    at_200 = true_world(RIG, [effect], 200).arm
    delta = at_200.joints[2].theta_offset_rad - RIG.arm.joints[2].theta_offset_rad
    assert delta == pytest.approx(0.002 + 100 * 1e-5)


def test_effect_on_a_missing_joint_or_fiducial_is_refused() -> None:
    with pytest.raises(ConfigurationError, match=r"joints 1\.\.5"):
        true_world(RIG, [parse_effect("joint_offset:joint=6,offset_rad=0.1")], 0)
    with pytest.raises(ConfigurationError, match="fiducial is 'triad1'"):
        true_world(RIG, [parse_effect("tool_offset:fiducial=triad1,translation_m=[0,0,0]")], 0)


def test_driven_effect_needs_the_pose_factors_and_follows_them() -> None:
    effect = parse_effect("joint_offset:joint=2,driver=joint2,per_unit=0.004")
    checked = true_world(RIG, [effect], 0)  # validation only: at its reference
    assert checked.arm == RIG.arm
    world = true_world(RIG, [effect], 0, {"joint2": 0.5})
    offset = world.arm.theta_offset_rad[1] - RIG.arm.theta_offset_rad[1]
    assert offset == pytest.approx(0.002)


def test_driver_on_a_joint_the_arm_lacks_is_refused() -> None:
    effect = parse_effect("joint_offset:joint=2,driver=joint9,per_unit=0.004")
    with pytest.raises(ConfigurationError, match="driver is 'joint9', the merb arm has joints"):
        true_world(RIG, [effect], 0)
