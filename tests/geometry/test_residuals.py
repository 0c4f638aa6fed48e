from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import kvres_core.geometry.residuals as residuals_module
from kvres_core.camera import CAHVORE, read_model
from kvres_core.geometry.residuals import kinematic_vision_residual, summarize
from kvres_core.geometry.stereo import triangulate


@pytest.fixture(scope="module")
def pair(reference_dir: Path) -> tuple[CAHVORE, CAHVORE]:
    left = read_model(reference_dir / "model_example.cahvore")
    assert isinstance(left, CAHVORE)
    return left, left.replace(c=left.c + np.array([0.0, 0.1, 0.0]))


def _points(left: CAHVORE, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    origin, direction = left.unproject(rng.uniform(150.0, 850.0, (n, 2)))
    return origin + direction * rng.uniform(0.5, 1.2, (n, 1))


def test_exported_members_exist() -> None:
    for name in residuals_module.__all__:
        assert hasattr(residuals_module, name), name


def test_residual_is_vision_minus_kinematic(pair: tuple[CAHVORE, CAHVORE]) -> None:
    left, right = pair
    kinematic = _points(left, 8, seed=1)
    offset_m = np.array([0.003, -0.004, 0.012])  # |offset| = 13 mm
    vision = kinematic + offset_m
    result = kinematic_vision_residual(
        vision_in_rover=vision,
        kinematic_in_rover=kinematic,
        uv_left=left.project(vision)[0],
        uv_right=right.project(vision)[0],
        left=left,
        right=right,
    )
    np.testing.assert_allclose(result.residual_m, np.broadcast_to(offset_m, (8, 3)), atol=1e-15)
    np.testing.assert_allclose(result.residual_mm, 13.0, rtol=1e-12)
    assert result.over_spec.all()
    assert result.spec_mm == 10.0
    assert np.isnan(result.ray_gap_m).all()
    # Detected at the vision point: the image residual is the image of the 3D shift.
    for model, image_residual in (
        (left, result.image_residual_left_px),
        (right, result.image_residual_right_px),
    ):
        shift_px = model.project(vision)[0] - model.project(kinematic)[0]
        np.testing.assert_allclose(image_residual, shift_px, atol=1e-12)
        assert np.linalg.norm(image_residual, axis=1).max() > 2.0


def test_consistent_detections_have_zero_residuals(pair: tuple[CAHVORE, CAHVORE]) -> None:
    left, right = pair
    kinematic = _points(left, 20, seed=2)
    uv_l, uv_r = left.project(kinematic)[0], right.project(kinematic)[0]
    stereo = triangulate(left, right, uv_l, uv_r, refine=True)
    result = kinematic_vision_residual(
        vision_in_rover=stereo.points,
        kinematic_in_rover=kinematic,
        uv_left=uv_l,
        uv_right=uv_r,
        left=left,
        right=right,
        ray_gap_m=stereo.ray_gap_m,
    )
    assert result.residual_mm.max() < 1e-6
    np.testing.assert_array_equal(result.image_residual_left_px, 0.0)
    np.testing.assert_array_equal(result.ray_gap_m, stereo.ray_gap_m)
    assert not result.over_spec.any()


def test_spec_flag_and_missing_detections(pair: tuple[CAHVORE, CAHVORE]) -> None:
    left, right = pair
    kinematic = _points(left, 3, seed=3)
    vision = kinematic + np.array([[0.0, 0.0, 0.009], [0.0, 0.0, 0.011], [np.nan] * 3])
    uv = left.project(kinematic)[0]
    result = kinematic_vision_residual(
        vision_in_rover=vision,
        kinematic_in_rover=kinematic,
        uv_left=uv,
        uv_right=np.full((3, 2), np.nan),
        left=left,
        right=right,
        spec_mm=10.0,
    )
    assert result.over_spec.tolist() == [False, True, False]
    assert math.isnan(result.residual_mm[2])
    assert np.isnan(result.image_residual_right_px).all()
    loose = kinematic_vision_residual(
        vision_in_rover=vision,
        kinematic_in_rover=kinematic,
        uv_left=uv,
        uv_right=uv,
        left=left,
        right=right,
        spec_mm=20.0,
    )
    assert not loose.over_spec.any()


def test_shapes_are_checked(pair: tuple[CAHVORE, CAHVORE]) -> None:
    left, right = pair
    with pytest.raises(
        ValueError, match=r"kinematic_in_rover must have shape \(4, 3\), got \(3, 3\)"
    ):
        kinematic_vision_residual(
            vision_in_rover=np.zeros((4, 3)),
            kinematic_in_rover=np.zeros((3, 3)),
            uv_left=np.zeros((4, 2)),
            uv_right=np.zeros((4, 2)),
            left=left,
            right=right,
        )
    with pytest.raises(ValueError, match="spec_mm must be a positive number"):
        summarize([1.0], spec_mm=0.0)


def test_summarize_measures_the_distribution() -> None:
    values = np.arange(1.0, 21.0)  # 1 .. 20 mm
    summary = summarize(np.append(values, np.nan), spec_mm=10.0)
    assert summary == {
        "count": 20,
        "mean_mm": 10.5,
        "median_mm": 10.5,
        "std_mm": pytest.approx(math.sqrt((20**2 - 1) / 12)),
        "p95_mm": pytest.approx(19.05),
        "frac_over_spec": 0.5,
    }
    assert all(type(v) is float for k, v in summary.items() if k != "count")


def test_summarize_empty_gives_nans_without_warnings() -> None:
    for empty in ([], [np.nan, np.nan]):
        summary = summarize(empty)
        assert summary["count"] == 0
        assert all(math.isnan(summary[k]) for k in summary if k != "count")
