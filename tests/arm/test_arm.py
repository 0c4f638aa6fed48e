"""The arm model: arm.json I/O, forward kinematics, gravity deflection, changes, MER models."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import kvres_core.arm.kinematics as arm_module
from kvres_core.arm.kinematics import (
    MER_TOOLS,
    ArmModel,
    Joint,
    RigidPose,
    apply_arm_changes,
    arm_from_dict,
    arm_to_dict,
    attitude_from_gravity,
    fiducial_in_rover,
    forward_kinematics,
    gravity_torques,
    gravity_vector,
    mer_arm,
    mer_tool,
    mer_tool_from_frame,
    read_arm,
    within_limits,
    write_arm,
)
from kvres_core.errors import ArmModelError
from kvres_core.transforms import matrix_from_rotvec

EXTENDED = np.array([-0.11828, -0.900024, 0.500028, 1.57071, -1.57093])


def test_public_api_is_exported() -> None:
    for name in arm_module.__all__:
        assert hasattr(arm_module, name), name
    assert {"mer_arm", "forward_kinematics", "fiducial_in_rover", "gravity_torques"} <= set(
        arm_module.__all__
    )


# --- arm.json -------------------------------------------------------------------------------


def test_shipped_models_are_canonical_arm_json(tmp_path: Path) -> None:
    for rover in ("mera", "merb"):
        shipped = Path(arm_module.__file__).parents[1] / "data" / "arms" / f"{rover}.json"
        arm = read_arm(shipped)
        out = tmp_path / f"{rover}.json"
        write_arm(arm, out)
        assert out.read_bytes() == shipped.read_bytes()
        assert arm.convention == "dh_standard"
        assert arm.n_joints == 5


def test_write_then_read_gives_the_same_model_and_bytes(tmp_path: Path) -> None:
    arm = apply_arm_changes(mer_arm("merb"), base_rotation=[0.01, -0.02, 0.003])
    write_arm(arm, tmp_path / "a.json")
    write_arm(read_arm(tmp_path / "a.json"), tmp_path / "b.json")
    assert read_arm(tmp_path / "a.json") == arm
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()


def test_arm_to_dict_follows_the_spec_layout() -> None:
    d = arm_to_dict(mer_arm("mera"))
    assert list(d) == ["name", "convention", "gravity_m_s2", "base", "joints", "tool"]
    assert list(d["joints"][0]) == [
        "name",
        "a_m",
        "alpha_rad",
        "d_m",
        "theta_offset_rad",
        "min_rad",
        "max_rad",
        "mass_kg",
        "com_m",
        "compliance_rad_per_nm",
    ]
    assert arm_from_dict(json.loads(json.dumps(d))) == mer_arm("mera")


def test_optional_fields_take_documented_defaults() -> None:
    arm = arm_from_dict(
        {"convention": "dh_standard", "joints": [{"a_m": 1, "alpha_rad": 0, "d_m": 0}]}
    )
    assert arm.joints[0] == Joint(name="joint1", a_m=1.0, alpha_rad=0.0, d_m=0.0)
    assert arm.gravity_m_s2 == 3.71
    assert arm.base == RigidPose() and arm.tool == RigidPose()


def _good() -> dict:
    return arm_to_dict(mer_arm("merb"))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda d: d["joints"][2].update(a_m="x"),
            "arm.json: joints[2].a_m is 'x', expected a number in metres",
        ),
        (
            lambda d: d["joints"][1].update(alpha_rad=True),
            "arm.json: joints[1].alpha_rad is True, expected a number in radians",
        ),
        (
            lambda d: d["joints"][0].pop("d_m"),
            "arm.json: joints[0].d_m is missing, expected a number in metres",
        ),
        (
            lambda d: d["joints"][4].update(com_m=[0, 1]),
            "arm.json: joints[4].com_m is [0, 1], expected 3 numbers in metres",
        ),
        (
            lambda d: d["joints"][3].update(mass_kg=-1.0),
            "arm.json: joints[3].mass_kg is -1.0, expected a mass >= 0 in kilograms",
        ),
        (
            lambda d: d["joints"][3].update(min_rad=2.0, max_rad=1.0),
            "arm.json: joints[3].min_rad is 2.0 > max_rad 1.0, expected min_rad <= max_rad",
        ),
        (
            lambda d: d.update(convention="dh_modified"),
            "arm.json: convention is 'dh_modified', expected 'dh_standard'",
        ),
        (lambda d: d.pop("convention"), "arm.json: convention is missing, expected 'dh_standard'"),
        (lambda d: d.update(joints=[]), "arm.json: joints is [], expected a non-empty list"),
        (
            lambda d: d["base"].update(rpy_rad=[0, "a", 0]),
            "arm.json: base.rpy_rad[1] is 'a', expected a number in radians",
        ),
        (lambda d: d.update(tool=3), "arm.json: tool is 3, expected an object"),
        (
            lambda d: d.update(gravity_m_s2=float("nan")),
            "arm.json: gravity_m_s2 is nan, expected a finite number in m/s²",
        ),
    ],
)
def test_bad_arm_json_names_field_and_expectation(edit, message: str) -> None:
    data = _good()
    edit(data)
    with pytest.raises(ArmModelError) as info:
        arm_from_dict(data)
    assert str(info.value) == message


def test_read_arm_names_file_and_line_of_bad_json(tmp_path: Path) -> None:
    path = tmp_path / "arm.json"
    path.write_text('{\n  "convention": "dh_standard",\n  "joints": [,]\n}\n')
    with pytest.raises(ArmModelError, match=r"^arm.json line 3: not valid JSON"):
        read_arm(path)
    with pytest.raises(ArmModelError, match="cannot read the arm model"):
        read_arm(tmp_path / "absent.json")


# --- forward kinematics ---------------------------------------------------------------------


def _closed_form_turret(arm: ArmModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MER_FACTS §3 closed form of the IDD turret pose in the rover frame (base rotation I)."""
    a1, a2, a3 = arm.a_m[:3]
    d1, d4, d5 = arm.d_m[0], arm.d_m[3], arm.d_m[4]
    c1, s1, c2, s2 = np.cos(q[0]), np.sin(q[0]), np.cos(q[1]), np.sin(q[1])
    c5, s5 = np.cos(q[4]), np.sin(q[4])
    c23, s23 = np.cos(q[1] + q[2]), np.sin(q[1] + q[2])
    c234, s234 = np.cos(q[1] + q[2] + q[3]), np.sin(q[1] + q[2] + q[3])
    r = a1 + a2 * c2 + a3 * c23 - d5 * s234
    p = np.array([c1 * r + d4 * s1, s1 * r - d4 * c1, d1 + a2 * s2 + a3 * s23 + d5 * c234])
    rot = np.array(
        [
            [c1 * c234 * c5 - s1 * s5, -c1 * s234, c1 * c234 * s5 + s1 * c5],
            [s1 * c234 * c5 + c1 * s5, -s1 * s234, s1 * c234 * s5 - c1 * c5],
            [s234 * c5, c234, s234 * s5],
        ]
    )
    return np.array(arm.base.xyz_m) + p, rot


@pytest.mark.parametrize("rover", ["mera", "merb"])
def test_rigid_fk_matches_the_idd_closed_form(rover: str) -> None:
    arm = mer_arm(rover, tool="turret")
    q = np.random.default_rng(7).uniform(-2.5, 2.5, size=(20, 5))
    fk = forward_kinematics(arm, q, deflection=False)
    for k in range(len(q)):
        p, rot = _closed_form_turret(arm, q[k])
        np.testing.assert_allclose(
            fk.T_rover_from_tool[k, :3, 3], p, atol=1e-6
        )  # alpha 1.570796 is not exactly pi/2
        np.testing.assert_allclose(fk.T_rover_from_tool[k, :3, :3], rot, atol=2e-6)


def test_fk_shapes_and_leading_axes() -> None:
    arm = mer_arm("merb")
    q = np.random.default_rng(3).uniform(-1, 1, size=(2, 3, 5))
    fk = forward_kinematics(arm, q)
    assert fk.frames_in_rover.shape == (2, 3, 6, 4, 4)
    assert fk.T_rover_from_tool.shape == (2, 3, 4, 4)
    assert fk.theta_rad.shape == fk.deflection_rad.shape == (2, 3, 5)
    single = forward_kinematics(arm, q[1, 2])
    np.testing.assert_allclose(single.T_rover_from_tool, fk.T_rover_from_tool[1, 2], atol=1e-15)
    base = np.broadcast_to(arm.base.matrix(), (2, 3, 4, 4))
    np.testing.assert_array_equal(fk.frames_in_rover[..., 0, :, :], base)
    np.testing.assert_allclose(
        fk.frames_in_rover[..., -1, :, :] @ arm.tool.matrix(), fk.T_rover_from_tool
    )


def test_fk_rejects_nan_and_wrong_joint_count() -> None:
    arm = mer_arm("merb")
    with pytest.raises(
        ValueError, match=r"^joint_angles must have shape \(\.\.\., 5\), got \(3, 4\)$"
    ):
        forward_kinematics(arm, np.zeros((3, 4)))
    with pytest.raises(
        ValueError, match=r"^joint_angles must be finite, got nan at index \(1, 2\)$"
    ):
        q = np.zeros((2, 5))
        q[1, 2] = np.nan
        forward_kinematics(arm, q)
    with pytest.raises(ValueError, match="attitude_rad"):
        forward_kinematics(arm, np.zeros((3, 5)), attitude_rad=np.zeros((2, 2)))


def test_fiducial_in_rover_is_the_tool_transform_of_the_point() -> None:
    arm = mer_arm("merb")
    q = np.random.default_rng(5).uniform(-1, 1, size=(4, 5))
    xyz, normal = np.array([0.01, 0.02, -0.03]), np.array([0.0, 0.0, 2.0])
    points, normals = fiducial_in_rover(arm, q, xyz, normal, attitude_rad=[0.1, -0.05])
    tool = forward_kinematics(arm, q, attitude_rad=[0.1, -0.05]).T_rover_from_tool
    np.testing.assert_allclose(
        points, np.einsum("nij,j->ni", tool[:, :3, :3], xyz) + tool[:, :3, 3]
    )
    np.testing.assert_allclose(normals, tool[:, :3, 2], atol=1e-15)
    with pytest.raises(ValueError, match="normal_in_tool must be non-zero"):
        fiducial_in_rover(arm, q, xyz, [0, 0, 0])


# --- gravity deflection ---------------------------------------------------------------------


def _torques_by_loops(arm: ArmModel, q: np.ndarray, g: np.ndarray) -> np.ndarray:
    """tau_i = z_{i-1} · sum_{j>=i} (c_j - o_{i-1}) x (m_j g), link by link, rigid frames."""
    frames = forward_kinematics(arm, q, deflection=False).frames_in_rover
    out = np.zeros(arm.n_joints)
    for i in range(1, arm.n_joints + 1):
        z, o = frames[i - 1, :3, 2], frames[i - 1, :3, 3]
        total = np.zeros(3)
        for j in range(i, arm.n_joints + 1):
            c = frames[j, :3, :3] @ np.array(arm.joints[j - 1].com_m) + frames[j, :3, 3]
            total += np.cross(c - o, arm.joints[j - 1].mass_kg * g)
        out[i - 1] = z @ total
    return out


def test_gravity_torques_follow_the_spec_formula() -> None:
    arm = apply_arm_changes(mer_arm("mera"), joint_offset={2: 0.1, 4: -0.2})
    rng = np.random.default_rng(11)
    q = rng.uniform(-1.5, 1.5, size=(6, 5))
    att = rng.uniform(-0.3, 0.3, size=(6, 2))
    tau = gravity_torques(arm, q, attitude_rad=att)
    g = gravity_vector(arm, att)
    for k in range(6):
        expected = _torques_by_loops(arm, q[k], g[k])
        np.testing.assert_allclose(tau[k], expected, rtol=1e-12, atol=1e-12)


def test_deflected_angles_are_commanded_plus_offset_plus_compliance_times_torque() -> None:
    arm = apply_arm_changes(mer_arm("merb"), joint_offset={1: 0.02}, compliance={4: 1e-3})
    q = np.random.default_rng(2).uniform(-1, 1, size=(5, 5))
    fk = forward_kinematics(arm, q, attitude_rad=[0.05, 0.1])
    tau = gravity_torques(arm, q, attitude_rad=[0.05, 0.1])
    np.testing.assert_allclose(fk.deflection_rad, arm.compliance_rad_per_nm * tau)
    np.testing.assert_allclose(fk.theta_rad, q + arm.theta_offset_rad + fk.deflection_rad)
    rigid = forward_kinematics(arm, q, deflection=False)
    np.testing.assert_array_equal(rigid.deflection_rad, 0.0)
    again = forward_kinematics(
        dataclasses.replace(arm), fk.theta_rad - arm.theta_offset_rad, deflection=False
    )
    np.testing.assert_allclose(again.T_rover_from_tool, fk.T_rover_from_tool, atol=1e-15)


def test_gravity_vector_and_its_inverse() -> None:
    arm = mer_arm("merb")
    np.testing.assert_allclose(gravity_vector(arm), [0.0, 0.0, 3.71])
    roll, pitch = 0.2, -0.1
    r_att = Rotation.from_euler("YX", [pitch, roll]).as_matrix()  # Ry(pitch) · Rx(roll)
    np.testing.assert_allclose(gravity_vector(arm, [roll, pitch]), 3.71 * r_att.T @ [0, 0, 1])
    att = np.random.default_rng(4).uniform(-0.6, 0.6, size=(10, 2))
    np.testing.assert_allclose(attitude_from_gravity(gravity_vector(arm, att)), att, atol=1e-14)
    # pitching the nose up (positive pitch about +y) makes gravity point backwards (-x)
    assert gravity_vector(arm, [0.0, 0.1])[0] < 0
    with pytest.raises(ValueError, match="non-zero"):
        attitude_from_gravity([0.0, 0.0, 0.0])


def test_extended_arm_sags_down_by_a_few_mm_under_mars_gravity() -> None:
    arm = mer_arm("merb")
    reach = np.array([0.0, 0.0, 0.0, 0.0, 0.0])  # links 2 and 3 horizontal, straight forward
    sag = (
        forward_kinematics(arm, reach).T_rover_from_tool[:3, 3]
        - forward_kinematics(arm, reach, deflection=False).T_rover_from_tool[:3, 3]
    )
    assert 2e-3 < sag[2] < 10e-3  # down (+z), a few millimetres
    assert abs(sag[1]) < 0.1 * sag[2]
    no_gravity = dataclasses.replace(arm, gravity_m_s2=0.0)
    np.testing.assert_array_equal(forward_kinematics(no_gravity, reach).deflection_rad, 0.0)
    doubled = gravity_torques(dataclasses.replace(arm, gravity_m_s2=7.42), reach)
    np.testing.assert_allclose(doubled, 2 * gravity_torques(arm, reach))


# --- changes --------------------------------------------------------------------------------


def test_joint_offset_is_added_to_the_true_angle() -> None:
    arm = mer_arm("merb")
    q = np.random.default_rng(8).uniform(-1, 1, size=(3, 5))
    changed = apply_arm_changes(arm, joint_offset={3: 0.004, 5: -0.01})
    shifted = q + np.array([0, 0, 0.004, 0, -0.01])
    np.testing.assert_allclose(
        forward_kinematics(changed, q).T_rover_from_tool,
        forward_kinematics(arm, shifted).T_rover_from_tool,
        atol=1e-15,
    )


def test_link_compliance_and_frame_changes() -> None:
    arm = mer_arm("merb")
    q = EXTENDED[None]
    changed = apply_arm_changes(arm, link={(2, "a"): 0.002, (4, "d"): -0.001}, compliance={2: 1e-5})
    assert changed.joints[1].a_m == pytest.approx(arm.joints[1].a_m + 0.002)
    assert changed.joints[3].d_m == pytest.approx(arm.joints[3].d_m - 0.001)
    assert changed.joints[1].compliance_rad_per_nm == pytest.approx(
        arm.joints[1].compliance_rad_per_nm + 1e-5
    )
    x = np.array([0.0, 0.0, 0.0])
    base_p = fiducial_in_rover(arm, q, x, [0, 0, 1], deflection=False)[0]
    moved = apply_arm_changes(arm, base_translation=[0.001, -0.002, 0.003])
    np.testing.assert_allclose(
        fiducial_in_rover(moved, q, x, [0, 0, 1], deflection=False)[0],
        base_p + np.array([0.001, -0.002, 0.003]),
        atol=1e-15,
    )
    rv = np.array([0.01, -0.02, 0.03])
    turned = apply_arm_changes(arm, base_rotation=rv)
    origin = np.array(arm.base.xyz_m)
    np.testing.assert_allclose(
        fiducial_in_rover(turned, q, x, [0, 0, 1], deflection=False)[0],
        origin + (base_p - origin) @ matrix_from_rotvec(rv).T,
        atol=1e-14,
    )
    tool = forward_kinematics(arm, q, deflection=False).T_rover_from_tool[0]
    offset = apply_arm_changes(arm, tool_translation=[0.003, 0.0, 0.0])
    np.testing.assert_allclose(
        fiducial_in_rover(offset, q, x, [0, 0, 1], deflection=False)[0][0],
        tool[:3, 3] + 0.003 * tool[:3, 0],
        atol=1e-15,
    )
    rotated = apply_arm_changes(arm, tool_rotation=[0.0, 0.0, 0.1])
    point, normal = fiducial_in_rover(rotated, q, [0.01, 0, 0], [1, 0, 0], deflection=False)
    expected = tool[:3, :3] @ matrix_from_rotvec([0, 0, 0.1]) @ [1, 0, 0]
    np.testing.assert_allclose(normal[0], expected, atol=1e-14)
    np.testing.assert_allclose(point[0], tool[:3, 3] + 0.01 * expected, atol=1e-15)
    assert apply_arm_changes(arm) == arm


def test_apply_arm_changes_rejects_bad_keys() -> None:
    arm = mer_arm("merb")
    with pytest.raises(ValueError, match=r"joint_offset keys must be joint numbers 1\.\.5, got 0"):
        apply_arm_changes(arm, joint_offset={0: 0.1})
    with pytest.raises(
        ValueError, match=r"link keys must be \(joint, 'a' \| 'd'\), got \(2, 'alpha'\)"
    ):
        apply_arm_changes(arm, link={(2, "alpha"): 0.1})
    with pytest.raises(ValueError, match=r"base_rotation must have shape \(3,\)"):
        apply_arm_changes(arm, base_rotation=[0.1, 0.2])


# --- MER models -----------------------------------------------------------------------------


def test_mer_models_and_tools() -> None:
    spirit, opportunity = mer_arm("mera"), mer_arm("MERB")
    assert spirit.joints[1].a_m == 0.352648 and opportunity.joints[1].a_m == 0.353552
    assert spirit.base.xyz_m == (0.56258, -0.16008, -0.18607)
    assert opportunity.base.xyz_m == (0.56245, -0.1599, -0.18654)
    for arm in (spirit, opportunity):
        masses = arm.mass_kg
        assert masses[:4].sum() == pytest.approx(4.0) and masses[4] == pytest.approx(2.0)
        assert arm.a_m[:3].sum() == pytest.approx(0.746, abs=1e-3)
    assert mer_arm("merb").tool == mer_tool("mb")
    q = np.random.default_rng(9).uniform(-1, 1, size=(3, 5))
    turret = forward_kinematics(mer_arm("merb", tool="turret"), q).T_rover_from_tool
    for name, (length, theta) in MER_TOOLS.items():
        tool = forward_kinematics(mer_arm("merb", tool=name), q).T_rover_from_tool
        local = np.array([length * math.sin(theta), 0.0, length * math.cos(theta)])
        np.testing.assert_allclose(
            tool[:, :3, 3], turret[:, :3, 3] + turret[:, :3, :3] @ local, atol=1e-15
        )
        np.testing.assert_allclose(
            tool[:, :3, :3],
            turret[:, :3, :3] @ Rotation.from_euler("y", theta).as_matrix(),
            atol=1e-15,
        )
    with pytest.raises(ValueError, match="tool must be one of"):
        mer_arm("merb", tool="drill")
    with pytest.raises(ValueError, match="rover must be 'mera' or 'merb'"):
        mer_arm("msl")
    assert mer_tool_from_frame("APXS_FRAME") == "apxs" and mer_tool_from_frame("MAST_FRAME") is None


def test_within_limits() -> None:
    arm = mer_arm("merb")
    q = np.stack([EXTENDED, EXTENDED + np.array([0, 0, 10, 0, 0])])
    np.testing.assert_array_equal(within_limits(arm, q), [True, False])
