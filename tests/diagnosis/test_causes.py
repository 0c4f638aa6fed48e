"""Causes as world changes: the simulator's vocabulary and sign convention, linear Jacobians."""

from __future__ import annotations

import numpy as np
import pytest

from kvres_core.diagnosis.causes import (
    CAUSE_KINDS,
    Cause,
    Measurements,
    apply_cause,
    candidate_causes,
    cause_jacobian,
    cause_jacobians,
    predict,
    predict_changed,
    residual_3d,
    world_from_models,
)
from kvres_core.sim import CAUSES, Effect, mer_rig, true_world
from tests.diagnose_scenes import make_scene, nominal_world

EXAMPLES = [
    ("camera_rotation", {"camera": "right"}, (0.001, -0.003, 0.002)),
    ("camera_rotation", {"camera": "head"}, (0.002, 0.001, -0.001)),
    ("camera_translation", {"camera": "left"}, (0.002, 0.0, -0.001)),
    ("joint_offset", {"joint": 3}, (0.004,)),
    ("joint_compliance", {"joint": 2}, (0.0004,)),
    ("link_length", {"joint": 2, "term": "a"}, (0.002,)),
    ("link_length", {"joint": 4, "term": "d"}, (-0.001,)),
    ("tool_offset", {"fiducial": "mbcp"}, (0.003, -0.001, 0.002)),
    ("base_rotation", {}, (0.001, 0.002, -0.003)),
    ("base_translation", {}, (0.002, -0.002, 0.001)),
]


def test_vocabulary_is_the_simulators() -> None:
    assert set(CAUSE_KINDS) == set(CAUSES)
    for name, kind in CAUSE_KINDS.items():
        assert kind.estimate == CAUSES[name].estimate
        assert kind.size == CAUSES[name].size
        assert set(kind.params) == set(CAUSES[name].params)


@pytest.mark.parametrize(("cause", "params", "value"), EXAMPLES)
def test_apply_cause_is_the_simulators_truth(
    cause: str, params: dict[str, str | int], value: tuple[float, ...]
) -> None:
    rig = mer_rig("merb")
    scene = make_scene([], seed=81, n_poses=150, pose_seed=2, noise_px=0.0)
    truth = true_world(rig, [Effect(cause, tuple(sorted(params.items())), value)], 100.0)
    expected = predict(
        world_from_models(truth.arm, truth.fiducials, left=truth.left, right=truth.right),
        scene.measurements,
    )
    changed = apply_cause(nominal_world(), Cause.make(cause, **params), value)
    got = predict(changed, scene.measurements)
    np.testing.assert_allclose(got, expected, atol=1e-9)
    assert np.max(np.abs(got - predict(nominal_world(), scene.measurements))) > 0.3  # it moved


@pytest.mark.parametrize(("cause", "params", "value"), EXAMPLES)
def test_jacobian_predicts_the_change_of_a_real_sized_effect(
    cause: str, params: dict[str, str | int], value: tuple[float, ...]
) -> None:
    scene = make_scene([], seed=82, n_poses=150, pose_seed=2, noise_px=0.0)
    world, meas = nominal_world(), scene.measurements
    c = Cause.make(cause, **params)
    jac = cause_jacobian(world, meas, c)
    assert jac.shape == (150, 4, c.size)
    change = predict(apply_cause(world, c, value), meas) - predict(world, meas)
    linear = jac @ np.asarray(value)
    # effects of real size are nearly linear: the remainder is a few percent at most
    assert np.linalg.norm(change - linear) < 0.03 * np.linalg.norm(change)


def test_per_pose_changes_and_3d_residual() -> None:
    scene = make_scene([], seed=83, n_poses=150, pose_seed=2, noise_px=0.0)
    world, meas = nominal_world(), scene.measurements
    cause = Cause.make("joint_offset", joint=2)
    values = np.where(meas.sol >= 450, 0.003, 0.0)[:, None]
    got = predict_changed(world, meas, [(cause, values)])
    late = meas.sol >= 450
    np.testing.assert_allclose(got[~late], predict(world, meas.subset(~late)), atol=1e-9)
    shifted = predict(apply_cause(world, cause, [0.003]), meas.subset(late))
    np.testing.assert_allclose(got[late], shifted, atol=1e-9)
    # exact measurements: the 3D residual is zero (to the CAHVORE unprojection's 1e-7 m)
    assert np.nanmax(np.abs(residual_3d(world, meas))) < 1e-6
    moved = residual_3d(world, meas, [(cause, values)])
    assert np.nanmax(np.abs(moved[~late])) < 1e-6
    assert np.nanmin(np.linalg.norm(moved[late], axis=1)) > 1e-4


def test_candidates_cover_the_vocabulary() -> None:
    world = nominal_world()
    image = candidate_causes(world, kind="image")
    points = candidate_causes(world, kind="points")
    assert {c.cause for c in image} == set(CAUSE_KINDS)
    assert not any(c.kind.cameras for c in points)
    assert len(image) == 6 + 5 + 5 + 10 + 1 + 2
    with pytest.raises(ValueError, match="kind must be"):
        candidate_causes(world, kind="video")


def test_bad_causes_and_measurements_raise() -> None:
    with pytest.raises(ValueError, match="cause must be one of"):
        Cause("camera_wobble")
    with pytest.raises(ValueError, match="takes params"):
        Cause.make("joint_offset", camera="left")
    with pytest.raises(ValueError, match="camera must be one of"):
        Cause.make("camera_rotation", camera="middle")
    with pytest.raises(ValueError, match=r"joint must be 1\.\.5"):
        apply_cause(nominal_world(), Cause.make("joint_offset", joint=7), [0.1])
    with pytest.raises(ValueError, match="value must have shape"):
        apply_cause(nominal_world(), Cause.make("base_rotation"), [0.1])
    with pytest.raises(ValueError, match="uv_left must have shape"):
        Measurements(
            np.zeros((2, 5)),
            [0, 1],
            ["a", "a"],
            uv_left=np.zeros((3, 2)),
            uv_right=np.zeros((2, 2)),
        )
    with pytest.raises(ValueError, match="fiducial must hold 2"):
        Measurements(np.zeros((2, 5)), [0, 1], ["a"], points_m=np.zeros((2, 3)))
    assert Cause.make("link_length", term="a", joint=2).label == "link_length(joint=2,term=a)"


def test_analytic_jacobians_agree_with_central_differences() -> None:
    scene = make_scene([], seed=84, n_poses=150, pose_seed=2, noise_px=0.0, half_before_sol=300)
    world, meas = nominal_world(), scene.measurements
    causes = candidate_causes(world)
    analytic = cause_jacobians(world, meas, causes)
    for cause in causes:
        numeric = cause_jacobian(world, meas, cause)
        scale = max(float(np.max(np.abs(numeric))), 1e-3)
        assert np.max(np.abs(analytic[cause] - numeric)) < 1e-4 * scale, cause.label
