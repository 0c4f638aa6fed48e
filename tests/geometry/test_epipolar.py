"""Epipolar departures: the ray gap less the field every pose of a dataset shares."""

from __future__ import annotations

import numpy as np
import pytest

from kvres_core.camera import rotate_model
from kvres_core.geometry.epipolar import epipolar_departures, field_departures, stereo_gaps
from kvres_core.geometry.stereo import triangulate
from tests.factories import hazcam_pair


def _scene(
    n: int, seed: int, *, turn_from: int | None = None, turn_rad: float = 5e-3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n plates in the working volume seen by the pair, with 0.03 px of noise; the right
    camera turned by ``turn_rad`` about the rover's y axis (the baseline) and 0.4 of that about
    its x axis from pose ``turn_from`` on (the
    analysis keeps the nominal models). Returns uv_left, uv_right (n, 2) and the sols (n,)."""
    left, right = hazcam_pair()
    turned = rotate_model(right, [0.4 * turn_rad, turn_rad, 0.0])
    rng = np.random.default_rng(seed)
    uv_left = rng.uniform(150.0, 870.0, (n, 2))
    origin, direction = left.unproject(uv_left)
    points = origin + rng.uniform(0.7, 1.2, (n, 1)) * direction
    uv_right = np.array(
        [
            (turned if turn_from is not None and k >= turn_from else right).project(p)[0]
            for k, p in enumerate(points)
        ]
    )
    uv_left = uv_left + rng.normal(0.0, 0.03, (n, 2))
    uv_right = uv_right + rng.normal(0.0, 0.03, (n, 2))
    return uv_left, uv_right, np.arange(n, dtype=np.float64) * 3.0


def test_signed_gap_is_the_ray_gap_with_the_sign_of_the_miss() -> None:
    left, right = hazcam_pair()
    for turn in (4e-3, -4e-3):
        uv_left, uv_right, _ = _scene(30, 1, turn_from=0, turn_rad=turn)
        gaps = stereo_gaps(left, right, uv_left, uv_right)
        tri = triangulate(left, right, uv_left, uv_right)
        np.testing.assert_allclose(np.abs(gaps.signed_gap_m), tri.ray_gap_m, rtol=1e-9)
        # A camera turned about the baseline misses every point on the same side.
        assert np.all(np.sign(gaps.signed_gap_m) == np.sign(gaps.signed_gap_m[0]))
        assert np.all(np.abs(gaps.signed_gap_m) > 1e-3)
        np.testing.assert_allclose(gaps.range_m, np.linalg.norm(tri.points - left.c, axis=1), 1e-2)
    # The two turns miss on opposite sides.
    a = stereo_gaps(left, right, *_scene(5, 1, turn_from=0, turn_rad=4e-3)[:2]).signed_gap_m
    b = stereo_gaps(left, right, *_scene(5, 1, turn_from=0, turn_rad=-4e-3)[:2]).signed_gap_m
    assert np.all(a * b < 0)


def test_departures_follow_a_moved_camera_and_single_out_wrong_detections() -> None:
    left, right = hazcam_pair()
    uv_left, uv_right, sols = _scene(120, 2, turn_from=60)
    wrong_across = [10, 63, 100]  # off the epipolar line
    uv_right[wrong_across] += [0.0, 1.5]
    wrong_along = 40  # along it: no pair geometry can see this one
    uv_right[wrong_along] += [1.5, 0.0]

    departures = epipolar_departures(left, right, uv_left, uv_right, sols)

    assert np.all(departures[wrong_across] > 1.0), departures[wrong_across]
    good = np.setdiff1d(np.arange(120), [*wrong_across, wrong_along])
    assert np.max(departures[good]) < 0.3, np.sort(departures[good])[-5:]
    assert departures[wrong_along] < 0.3
    # The raw gap, in the same pixels, would reject every pose after the turn.
    gaps = stereo_gaps(left, right, uv_left, uv_right)
    raw_px = np.abs(gaps.signed_gap_m) * gaps.px_per_m
    assert np.min(raw_px[good[good >= 60]]) > 1.0
    assert np.max(raw_px[good[good < 60]]) < 0.3


def test_a_field_is_fitted_on_each_side_of_a_step() -> None:
    """Right after the step (poses 60-63) the preceding field misses by the turn and the
    following one fits; a single field over the whole mission would miss half of it."""
    left, right = hazcam_pair()
    uv_left, uv_right, sols = _scene(120, 3, turn_from=60)
    gaps = stereo_gaps(left, right, uv_left, uv_right)
    departures = field_departures(
        gaps.signed_gap_m,
        design=gaps.design,
        px_per_m=gaps.px_per_m,
        order=sols,
    )
    assert np.max(departures[56:64]) < 0.3
    one_field = field_departures(
        gaps.signed_gap_m,
        design=gaps.design,
        px_per_m=gaps.px_per_m,
        order=sols,
        window=1000,
        min_pairs=200,  # neither side has enough: every other pair, one field
    )
    assert np.median(one_field) > 0.5


def test_small_sets_fall_back_to_a_constant_then_to_the_gap() -> None:
    gaps = np.array([2e-3, 2.2e-3, 1.9e-3, 2.1e-3, 2e-3])
    kwargs = {"design": np.zeros((5, 6)), "px_per_m": np.full(5, 500.0)}
    constant = field_departures(gaps, order=np.arange(5.0), **kwargs)
    assert np.max(constant) < 0.2  # a shared 2 mm gap is the field, not a departure
    two = field_departures(
        gaps[:2],
        order=np.arange(2.0),
        design=np.zeros((2, 6)),
        px_per_m=np.full(2, 500.0),
    )
    np.testing.assert_allclose(two, 500.0 * gaps[:2])  # no field: the gap itself


def test_missing_pairs_get_nan_and_are_not_fitted() -> None:
    left, right = hazcam_pair()
    uv_left, uv_right, sols = _scene(40, 4)
    uv_right[5] = np.nan
    departures = epipolar_departures(left, right, uv_left, uv_right, sols)
    assert np.isnan(departures[5])
    assert np.all(np.isfinite(np.delete(departures, 5)))
    assert np.nanmax(departures) < 0.3


def test_bad_shapes_and_options_are_refused() -> None:
    left, right = hazcam_pair()
    with pytest.raises(ValueError, match=r"uv_left and uv_right must have the same shape"):
        stereo_gaps(left, right, np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"design must have shape \(3, 6\)"):
        field_departures(np.zeros(3), design=np.ones((3, 4)), px_per_m=np.ones(3), order=[0, 1, 2])
    with pytest.raises(ValueError, match="min_pairs >= 7"):
        field_departures(
            np.zeros(3),
            design=np.zeros((3, 6)),
            px_per_m=np.ones(3),
            order=[0, 1, 2],
            min_pairs=2,
        )
