"""Jacobians of a fiducial's rover-frame position: every column against central differences."""

from __future__ import annotations

import numpy as np
import pytest

import kvres_core.arm.jacobian as jacobian_module
from kvres_core.arm.jacobian import (
    PARAM_GROUPS,
    apply_param_deltas,
    fiducial_jacobian_joints,
    fiducial_jacobian_params,
    param_names,
)
from kvres_core.arm.kinematics import apply_arm_changes, fiducial_in_rover, mer_arm

XYZ = np.array([0.012, -0.02, 0.031])


def _arm():
    """MER-B with every joint compliant and non-trivial base and tool rotations."""
    arm = mer_arm("merb")
    arm = apply_arm_changes(arm, compliance={1: 3e-3, 4: 4e-3, 5: 5e-3})
    return apply_arm_changes(arm, base_rotation=[0.02, -0.03, 0.05], tool_rotation=[0.1, 0.2, -0.1])


def _poses(seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.2, 1.2, size=(4, 5)), rng.uniform(-0.3, 0.3, size=(4, 2))


def _point(arm, q, att, deflection=True):
    return fiducial_in_rover(arm, q, XYZ, [0, 0, 1], attitude_rad=att, deflection=deflection)[0]


def test_public_api_is_exported() -> None:
    for name in jacobian_module.__all__:
        assert hasattr(jacobian_module, name), name


def test_param_names_follow_the_documented_order() -> None:
    names = param_names(mer_arm("merb"))
    assert len(names) == 4 * 5 + 4 * 3
    assert names[:2] == ("joint_offset[1]", "joint_offset[2]")
    assert names[5] == "compliance[1]" and names[15] == "link_d[1]"
    assert names[20:23] == ("base_rotation[x]", "base_rotation[y]", "base_rotation[z]")
    assert names[-1] == "tool_rotation[z]"
    assert param_names(mer_arm("merb"), ("tool_translation", "link_a")) == (
        "tool_translation[x]",
        "tool_translation[y]",
        "tool_translation[z]",
        *(f"link_a[{i}]" for i in range(1, 6)),
    )
    with pytest.raises(ValueError, match="params must name groups"):
        param_names(mer_arm("merb"), ("camera_rotation",))


@pytest.mark.parametrize("deflection", [True, False])
def test_joint_jacobian_matches_central_differences(deflection: bool) -> None:
    arm = _arm()
    q, att = _poses()
    jac = fiducial_jacobian_joints(arm, q, XYZ, attitude_rad=att, deflection=deflection)
    assert jac.shape == (4, 3, 5)
    h = 1e-6
    for k in range(5):
        step = np.zeros(5)
        step[k] = h
        numeric = (
            _point(arm, q + step, att, deflection) - _point(arm, q - step, att, deflection)
        ) / (2 * h)
        np.testing.assert_allclose(jac[:, :, k], numeric, rtol=0, atol=1e-6 * np.abs(numeric).max())


def test_deflection_changes_the_joint_jacobian() -> None:
    arm = _arm()
    q, att = _poses()
    bent = fiducial_jacobian_joints(arm, q, XYZ, attitude_rad=att)
    rigid = fiducial_jacobian_joints(arm, q, XYZ, attitude_rad=att, deflection=False)
    assert np.abs(bent - rigid).max() > 1e-3  # the derivative of the sag is not negligible


@pytest.mark.parametrize("seed", [1, 2])
def test_every_parameter_column_matches_central_differences(seed: int) -> None:
    arm = _arm()
    q, att = _poses(seed)
    jac, names = fiducial_jacobian_params(arm, q, XYZ, attitude_rad=att)
    assert jac.shape == (4, 3, len(names)) and names == param_names(arm)
    groups = [name.partition("[")[0] for name in names]
    for c, name in enumerate(names):
        # a column near zero (turret compliance) is judged against the scale of its group
        group_scale = max(
            np.abs(jac[:, :, k]).max() for k, g in enumerate(groups) if g == groups[c]
        )
        h = 1e-6
        step = np.zeros(len(names))
        step[c] = h
        numeric = (
            _point(apply_param_deltas(arm, names, step), q, att)
            - _point(apply_param_deltas(arm, names, -step), q, att)
        ) / (2 * h)
        tol = 1e-6 * max(np.abs(numeric).max(), group_scale)
        np.testing.assert_allclose(jac[:, :, c], numeric, rtol=0, atol=tol, err_msg=name)


def test_rigid_parameter_jacobian_has_no_compliance_columns() -> None:
    arm = _arm()
    q, att = _poses()
    jac, names = fiducial_jacobian_params(
        arm, q, XYZ, params=("compliance", "link_a"), attitude_rad=att, deflection=False
    )
    np.testing.assert_array_equal(jac[:, :, :5], 0.0)
    h = 1e-6
    step = np.zeros(len(names))
    step[7] = h  # link_a[3]
    numeric = (
        _point(apply_param_deltas(arm, names, step), q, att, False)
        - _point(apply_param_deltas(arm, names, -step), q, att, False)
    ) / (2 * h)
    np.testing.assert_allclose(jac[:, :, 7], numeric, atol=1e-8)


def test_leading_axes_are_kept() -> None:
    arm = mer_arm("mera")
    q = np.random.default_rng(3).uniform(-1, 1, size=(2, 3, 5))
    jac, _ = fiducial_jacobian_params(arm, q, XYZ, params=("base_translation",))
    assert jac.shape == (2, 3, 3, 3)
    np.testing.assert_array_equal(jac, np.broadcast_to(np.eye(3), (2, 3, 3, 3)))
    assert fiducial_jacobian_joints(arm, q[0, 0], XYZ).shape == (3, 5)


def test_linear_prediction_of_a_small_change() -> None:
    arm = mer_arm("merb")
    q, att = _poses(4)
    jac, names = fiducial_jacobian_params(arm, q, XYZ, attitude_rad=att)
    delta = np.random.default_rng(5).normal(scale=1e-4, size=len(names))
    delta[5:10] *= 1e-2  # compliances
    moved = _point(apply_param_deltas(arm, names, delta), q, att)
    predicted = _point(arm, q, att) + jac @ delta
    np.testing.assert_allclose(moved, predicted, atol=1e-7)


def test_apply_param_deltas_rejects_unknown_names() -> None:
    arm = mer_arm("merb")
    with pytest.raises(ValueError, match="names must be parameter names"):
        apply_param_deltas(arm, ["camera_rotation[x]"], [0.1])
    with pytest.raises(ValueError, match="needs a joint number"):
        apply_param_deltas(arm, ["link_a[x]"], [0.1])
    with pytest.raises(ValueError, match="needs an axis"):
        apply_param_deltas(arm, ["base_rotation[2]"], [0.1])
    with pytest.raises(ValueError, match=r"deltas must have shape \(2,\)"):
        apply_param_deltas(arm, ["link_a[1]", "link_a[2]"], [0.1])
    assert set(PARAM_GROUPS) >= {"joint_offset", "tool_rotation"}
