from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import kvres_core.geometry.stereo as stereo_module
from kvres_core.camera import CAHV, CAHVORE, read_model
from kvres_core.geometry.stereo import closest_approach, refine_points, triangulate

BASELINE_M = np.array([0.0, 0.1, 0.0])  # right hazcam ~10 cm along rover +y (MER_FACTS §2)


def _stereo_pair(model: CAHV | CAHVORE) -> tuple[CAHV | CAHVORE, CAHV | CAHVORE]:
    return model, model.replace(c=model.c + BASELINE_M)


def _unit_axes(model: CAHVORE) -> CAHVORE:
    """The model with A and O normalised, so that project and unproject are exact inverses.

    cmod's formulas assume |O| = 1; with the label's vectors (|O| - 1 = -2.6e-7) a ray from
    unproject misses its pixel by up to 4e-4 px (reference README, caveat 3).
    """
    return model.replace(a=model.a / np.linalg.norm(model.a), o=model.o / np.linalg.norm(model.o))


@pytest.fixture(scope="module")
def hazcam(reference_dir: Path) -> CAHVORE:
    model = read_model(reference_dir / "model_example.cahvore")
    assert isinstance(model, CAHVORE)
    return model


@pytest.fixture(scope="module")
def hazcam_cahv(reference_dir: Path) -> CAHV:
    model = read_model(reference_dir / "model_example.cahv")
    assert isinstance(model, CAHV)
    return model


def _work_volume_points(model: CAHV | CAHVORE, n: int, seed: int) -> np.ndarray:
    """Points 0.4-1.5 m in front of the left camera, seen by both (arm work volume)."""
    rng = np.random.default_rng(seed)
    origin, direction = model.unproject(rng.uniform(100.0, 900.0, (n, 2)))
    return origin + direction * rng.uniform(0.4, 1.5, (n, 1))


def test_exported_members_exist() -> None:
    for name in stereo_module.__all__:
        assert hasattr(stereo_module, name), name


def test_midpoint_recovers_points_with_cahvore(hazcam: CAHVORE) -> None:
    left, right = _stereo_pair(_unit_axes(hazcam))
    points = _work_volume_points(left, 200, seed=1)
    result = triangulate(left, right, left.project(points)[0], right.project(points)[0])
    assert result.ok.all()
    assert not result.refined and result.iterations == 0
    np.testing.assert_allclose(result.points, points, rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.ray_gap_m, 0.0, atol=1e-9)
    assert result.reprojection_error_left_px.max() < 1e-6
    assert result.reprojection_error_right_px.max() < 1e-6


def test_label_vectors_midpoint_is_close_and_refined_is_exact(hazcam: CAHVORE) -> None:
    left, right = _stereo_pair(hazcam)
    points = _work_volume_points(left, 200, seed=2)
    uv_l, uv_r = left.project(points)[0], right.project(points)[0]
    midpoint = triangulate(left, right, uv_l, uv_r)
    # The cmod round-trip miss (up to 4e-4 px) costs about a micrometre at these ranges.
    midpoint_error = np.linalg.norm(midpoint.points - points, axis=1)
    assert 1e-9 < midpoint_error.max() < 5e-6
    refined = triangulate(left, right, uv_l, uv_r, refine=True)
    assert refined.ok.all() and refined.refined
    assert 1 <= refined.iterations <= 5
    np.testing.assert_allclose(refined.points, points, rtol=0, atol=1e-9)
    assert refined.reprojection_error_left_px.max() < 1e-9
    assert refined.reprojection_error_right_px.max() < 1e-9


def test_cahv_midpoint_and_refined_recover_points(hazcam_cahv: CAHV) -> None:
    left, right = _stereo_pair(hazcam_cahv)
    points = _work_volume_points(left, 100, seed=3)
    uv_l, uv_r = left.project(points)[0], right.project(points)[0]
    for refine in (False, True):
        result = triangulate(left, right, uv_l, uv_r, refine=refine)
        assert result.ok.all()
        np.testing.assert_allclose(result.points, points, rtol=0, atol=1e-9)


def _gapped_pair(
    left: CAHV | CAHVORE, right: CAHV | CAHVORE, gap_m: float, seed: int, n: int = 20
) -> tuple[np.ndarray, np.ndarray]:
    """Image points of P_l and P_r = P_l + gap * n, with n perpendicular to both rays.

    n is perpendicular to the left ray and is turned about it so that it is also
    perpendicular to the right ray from the right ray's origin o_r to P_r:
    n . (P_l - o_r) = -gap. For CAHVORE o_r depends on the pixel; a few fixed-point passes
    settle it.
    """
    rng = np.random.default_rng(seed)
    o_l, d_l = left.unproject(rng.uniform(200.0, 800.0, (n, 2)))
    d_l = d_l / np.linalg.norm(d_l, axis=1, keepdims=True)
    p_l = o_l + d_l * rng.uniform(0.5, 1.2, (n, 1))
    o_r = np.broadcast_to(right.c, p_l.shape)
    for _ in range(6):
        w = p_l - o_r
        w_perp = w - np.sum(w * d_l, axis=1, keepdims=True) * d_l
        e1 = w_perp / np.linalg.norm(w_perp, axis=1, keepdims=True)
        e2 = np.cross(d_l, e1)
        cos_phi = -gap_m / np.linalg.norm(w_perp, axis=1, keepdims=True)
        normal = cos_phi * e1 + np.sqrt(1.0 - cos_phi**2) * e2
        p_r = p_l + gap_m * normal
        o_r, _ = right.unproject(right.project(p_r)[0])
    return left.project(p_l)[0], right.project(p_r)[0]


@pytest.mark.parametrize("gap_m", [0.001, 0.005, 0.02])
def test_ray_gap_equals_the_known_separation_cahv(hazcam_cahv: CAHV, gap_m: float) -> None:
    left, right = _stereo_pair(hazcam_cahv)
    uv_l, uv_r = _gapped_pair(left, right, gap_m, seed=4)
    result = triangulate(left, right, uv_l, uv_r)
    assert result.ok.all()
    np.testing.assert_allclose(result.ray_gap_m, gap_m, rtol=1e-9)


def test_ray_gap_equals_the_known_separation_cahvore(hazcam: CAHVORE) -> None:
    left, right = _stereo_pair(_unit_axes(hazcam))
    uv_l, uv_r = _gapped_pair(left, right, 0.005, seed=5)
    result = triangulate(left, right, uv_l, uv_r, refine=True)
    np.testing.assert_allclose(result.ray_gap_m, 0.005, rtol=1e-7)
    # Refinement does not change the gap, and inconsistent points cannot reproject exactly.
    assert result.reprojection_error_left_px.min() > 0.1


def test_closest_approach_of_skew_lines() -> None:
    approach = closest_approach([0, 0, 0], [1, 0, 0], [0, 1, 2], [0, 2, 0])
    np.testing.assert_allclose(approach.midpoint, [0.0, 0.0, 1.0])
    assert approach.gap_m == pytest.approx(2.0)
    assert approach.s_left == pytest.approx(0.0)
    assert approach.s_right == pytest.approx(-0.5)
    assert approach.sin_angle == pytest.approx(1.0)


def test_refinement_reaches_a_minimum_of_the_reprojection_error(hazcam: CAHVORE) -> None:
    left, right = _stereo_pair(hazcam)
    points = _work_volume_points(left, 50, seed=6)
    rng = np.random.default_rng(7)
    uv_l = left.project(points)[0] + rng.normal(0.0, 0.3, (50, 2))
    uv_r = right.project(points)[0] + rng.normal(0.0, 0.3, (50, 2))
    midpoint = triangulate(left, right, uv_l, uv_r)
    refined = triangulate(left, right, uv_l, uv_r, refine=True)

    def cost(result_points: np.ndarray) -> np.ndarray:
        return np.sum((left.project(result_points)[0] - uv_l) ** 2, axis=-1) + np.sum(
            (right.project(result_points)[0] - uv_r) ** 2, axis=-1
        )

    best = cost(refined.points)
    assert np.all(best <= cost(midpoint.points) + 1e-12)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            moved = refined.points.copy()
            moved[:, axis] += sign * 1e-5
            assert np.all(cost(moved) >= best)
    np.testing.assert_array_equal(refined.ray_gap_m, midpoint.ray_gap_m)


def test_failures_are_values_with_reasons(hazcam_cahv: CAHV) -> None:
    left, right = _stereo_pair(hazcam_cahv)
    front = left.c + 1.0 * left.a
    uv = np.stack(
        [
            left.project(front)[0],
            [np.nan, 10.0],
            left.project(front)[0],
            left.project(front)[0],
        ]
    )
    uv_right = np.stack(
        [
            right.project(front)[0],
            right.project(front)[0],
            # The same pixel in both cameras: parallel rays.
            left.project(front)[0],
            # Diverging rays: their lines meet behind both cameras.
            right.project(front + np.array([0.0, 2.0, 0.0]))[0],
        ]
    )
    result = triangulate(left, right, uv, uv_right, refine=True)
    assert result.ok.tolist() == [True, False, False, False]
    assert result.reason[0] == ""
    assert result.reason[1] == "missing image point"
    assert result.reason[2] == "rays are parallel"
    assert result.reason[3] == "behind both cameras"
    assert np.isnan(result.points[1]).all() and np.isnan(result.points[2]).all()


def test_leading_axes_are_kept(hazcam_cahv: CAHV) -> None:
    left, right = _stereo_pair(hazcam_cahv)
    points = _work_volume_points(left, 6, seed=8).reshape(2, 3, 3)
    result = triangulate(left, right, left.project(points)[0], right.project(points)[0])
    assert result.points.shape == (2, 3, 3)
    assert result.ok.shape == result.ray_gap_m.shape == result.reason.shape == (2, 3)
    np.testing.assert_allclose(result.points, points, atol=1e-9)


def test_bad_arguments_raise(hazcam_cahv: CAHV) -> None:
    left, right = _stereo_pair(hazcam_cahv)
    with pytest.raises(ValueError, match=r"uv_left must have shape \(\.\.\., 2\), got \(4, 3\)"):
        triangulate(left, right, np.zeros((4, 3)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="uv_left and uv_right must have the same shape"):
        triangulate(left, right, np.zeros((4, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="tolerance_m must be positive"):
        refine_points(
            left, right, np.zeros((1, 2)), np.zeros((1, 2)), np.ones((1, 3)), tolerance_m=0
        )


def test_iteration_limit_is_reported(hazcam: CAHVORE) -> None:
    left, right = _stereo_pair(hazcam)
    points = _work_volume_points(left, 5, seed=9)
    uv_l = left.project(points)[0] + 0.5
    uv_r = right.project(points)[0] - 0.5
    result = triangulate(left, right, uv_l, uv_r, refine=True, max_iterations=1)
    assert result.iterations == 1
    assert result.ok.tolist() == [False] * 5
    assert set(result.reason.tolist()) == {"refinement did not converge"}
    assert triangulate(left, right, uv_l, uv_r, refine=True).ok.all()
