from __future__ import annotations

import numpy as np
import pytest

from kvres_core._checks import as_float_array, check_shape, finite_or_none
from kvres_core.transforms import (
    invert_transform,
    make_transform,
    matrix_from_rotvec,
    matrix_from_rpy,
    rot_x,
    rot_y,
    rot_z,
    rotvec_from_matrix,
    rpy_from_matrix,
)


def test_check_shape_names_argument_and_shapes() -> None:
    with pytest.raises(
        ValueError, match=r"points_in_rover must have shape \(\.\.\., 3\), got \(5, 2\)"
    ):
        check_shape(np.zeros((5, 2)), ("*", 3), name="points_in_rover")


def test_as_float_array_rejects_nan_with_index() -> None:
    with pytest.raises(ValueError, match=r"joint_angles must be finite, got nan at index \(1, 2\)"):
        as_float_array([[0, 0, 0], [0, 0, np.nan]], ("N", 3), name="joint_angles")


def test_rpy_matches_spec_order() -> None:
    r, p, y = 0.1, -0.2, 0.3
    expected = rot_z(y) @ rot_y(p) @ rot_x(r)
    np.testing.assert_allclose(matrix_from_rpy([r, p, y]), expected, atol=1e-15)
    np.testing.assert_allclose(rpy_from_matrix(expected), [r, p, y], atol=1e-12)


def test_rotvec_round_trip_and_axis() -> None:
    rng = np.random.default_rng(3)
    v = rng.normal(size=(10, 3)) * 0.5
    np.testing.assert_allclose(rotvec_from_matrix(matrix_from_rotvec(v)), v, atol=1e-12)
    np.testing.assert_allclose(matrix_from_rotvec([0, 0, 0.4]), rot_z(0.4), atol=1e-15)


def test_invert_transform() -> None:
    t = make_transform(matrix_from_rpy([0.3, 0.2, -1.0]), [1.0, -2.0, 0.5])
    np.testing.assert_allclose(invert_transform(t) @ t, np.eye(4), atol=1e-14)


def test_finite_or_none_keeps_numbers_and_drops_nan_and_infinities() -> None:
    value = finite_or_none(np.float64(1.25))
    assert value == 1.25 and type(value) is float
    assert finite_or_none(3) == 3.0
    assert [finite_or_none(x) for x in (np.nan, np.inf, -np.inf)] == [None, None, None]
