from __future__ import annotations

import numpy as np
import pytest

import kvres_core.detection.fiducials as fiducials_module
from kvres_core._json_lines import loads
from kvres_core.detection.fiducials import (
    Fiducial,
    Ring,
    fiducial_from_json,
    fiducial_to_json,
    fiducials_from_json,
    mbcp,
    plane_basis,
    ring_points_in_tool,
    triad,
)
from kvres_core.errors import DatasetError

SPEC_EXAMPLE = """{
  "fiducials": [
    {"name": "mbcp", "xyz_m": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0],
     "rings": [{"radius_m": 0.0095, "polarity": 1}, {"radius_m": 0.0190, "polarity": -1}]}
  ]
}"""


def test_exported_members_exist() -> None:
    for name in fiducials_module.__all__:
        assert hasattr(fiducials_module, name), name


def test_spec_example_parses_to_the_mbcp_default() -> None:
    (parsed,) = fiducials_from_json(loads(SPEC_EXAMPLE)["fiducials"])
    assert parsed == mbcp()
    assert parsed.rings == (Ring(0.0095, 1), Ring(0.019, -1))


def test_to_json_round_trips_exactly() -> None:
    fid = Fiducial(
        "odd", np.array([0.1, -0.2, 1 / 3]), np.array([0.3, 0.4, 0.5]), (Ring(0.01, -1),)
    )
    again = fiducial_from_json(fiducial_to_json(fid))
    assert again == fid
    assert again.xyz_m[2] == 1 / 3


@pytest.mark.parametrize(
    "normal",
    [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0.3, -0.4, 0.5], [1e-9, 1, 0], [1, 1, 1]],
)
def test_plane_basis_is_right_handed_orthonormal(normal: list[float]) -> None:
    u, v = plane_basis(normal)
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    frame = np.stack([u, v, n], axis=1)
    np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-15)
    assert np.linalg.det(frame) == pytest.approx(1.0)


def test_plane_basis_for_plus_z_is_x_and_y_and_is_vectorised() -> None:
    u, v = plane_basis([[0.0, 0.0, 2.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(u, [[1, 0, 0], [1, 0, 0]])
    np.testing.assert_array_equal(v, [[0, 1, 0], [0, 1, 0]])


def test_plane_basis_rejects_zero_normal() -> None:
    with pytest.raises(ValueError, match="normal must be non-zero"):
        plane_basis([0.0, 0.0, 0.0])


def test_ring_points_lie_on_the_ring_in_the_plane() -> None:
    fid = mbcp(xyz_m=(0.01, 0.02, -0.03), normal=(0.2, -0.5, 0.8))
    points = ring_points_in_tool(fid, 1, 16)
    assert points.shape == (16, 3)
    offsets = points - fid.xyz_m
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), 0.019, rtol=1e-14)
    np.testing.assert_allclose(offsets @ fid.unit_normal, 0.0, atol=1e-17)
    u, v = plane_basis(fid.normal)
    angles = np.arctan2(offsets @ v, offsets @ u)
    expected = 2 * np.pi * np.arange(16) / 16
    np.testing.assert_allclose(np.angle(np.exp(1j * (angles - expected))), 0.0, atol=1e-12)


def test_ring_points_reject_bad_index_and_count() -> None:
    with pytest.raises(
        ValueError, match=r"ring_index must be in 0\.\.1 for fiducial 'mbcp', got 2"
    ):
        ring_points_in_tool(mbcp(), 2, 8)
    with pytest.raises(ValueError, match="n must be a positive integer, got 0"):
        ring_points_in_tool(mbcp(), 0, 0)


def test_mbcp_radii_are_keywords() -> None:
    plate = mbcp(inner_radius_m=0.005, outer_radius_m=0.01)
    assert [(r.radius_m, r.polarity) for r in plate.rings] == [(0.005, 1), (0.01, -1)]
    with pytest.raises(ValueError, match="inner_radius_m must be below outer_radius_m"):
        mbcp(inner_radius_m=0.02, outer_radius_m=0.01)


def test_triad_is_an_equilateral_triangle_in_the_plane() -> None:
    fids = triad(center_m=(0.1, 0.0, 0.0), normal=(0.0, 1.0, 0.0), spacing_m=0.05)
    centres = np.array([f.xyz_m for f in fids])
    sides = [np.linalg.norm(centres[i] - centres[(i + 1) % 3]) for i in range(3)]
    np.testing.assert_allclose(sides, 0.05, rtol=1e-13)
    np.testing.assert_allclose(centres.mean(axis=0), [0.1, 0.0, 0.0], atol=1e-16)
    np.testing.assert_allclose(centres[:, 1], 0.0, atol=1e-17)
    assert [f.name for f in fids] == ["triad1", "triad2", "triad3"]
    assert all(len(f.rings) == 2 for f in fids)


def test_ring_and_fiducial_validate_arguments() -> None:
    with pytest.raises(ValueError, match="polarity must be \\+1 or -1, got 0"):
        Ring(0.01, 0)
    with pytest.raises(ValueError, match="radius_m must be a positive number of metres"):
        Ring(-0.01, 1)
    with pytest.raises(ValueError, match=r"xyz_m must have shape \(3,\), got \(2,\)"):
        Fiducial("f", np.zeros(2), np.array([0, 0, 1.0]), (Ring(0.01, 1),))
    with pytest.raises(ValueError, match="rings must have distinct radii"):
        Fiducial("f", np.zeros(3), np.array([0, 0, 1.0]), (Ring(0.01, 1), Ring(0.01, -1)))


def _bad(text: str) -> str:
    with pytest.raises(DatasetError) as info:
        fiducials_from_json(loads(text)["fiducials"])
    return str(info.value)


def test_errors_name_file_line_and_field() -> None:
    text = SPEC_EXAMPLE.replace('"polarity": -1', '"polarity": 2')
    assert _bad(text) == (
        "dataset.json line 4: fiducials[0].rings[1].polarity is 2, expected 1 or -1"
    )
    text = SPEC_EXAMPLE.replace('"radius_m": 0.0095', '"radius_m": -1')
    assert _bad(text) == (
        "dataset.json line 4: fiducials[0].rings[0].radius_m is -1, "
        "expected a positive number in metres"
    )
    text = SPEC_EXAMPLE.replace('"xyz_m": [0.0, 0.0, 0.0]', '"xyz_m": [0.0, "a"]')
    assert _bad(text) == (
        "dataset.json line 3: fiducials[0].xyz_m is [0.0, 'a'], "
        "expected three numbers in metres (tool frame)"
    )
    text = SPEC_EXAMPLE.replace('"normal": [0.0, 0.0, 1.0]', '"normal": [0, 0, 0]')
    assert "fiducials[0].normal is [0, 0, 0], expected a non-zero direction" in _bad(text)
    text = SPEC_EXAMPLE.replace('"name": "mbcp", ', "")
    assert _bad(text) == "dataset.json line 3: fiducials[0] has no 'name', expected one"


def test_duplicate_names_and_empty_list_are_rejected() -> None:
    entry = fiducial_to_json(mbcp())
    with pytest.raises(DatasetError, match=r"fiducials\[1\]\.name is 'mbcp', expected a name"):
        fiducials_from_json([entry, entry])
    with pytest.raises(DatasetError, match="fiducials is \\[\\], expected a non-empty list"):
        fiducials_from_json([])
