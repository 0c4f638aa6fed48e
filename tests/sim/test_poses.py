"""The lab grid: every position at every orientation, for any seed."""

from __future__ import annotations

import numpy as np
import pytest

from kvres_core.arm.kinematics import forward_kinematics
from kvres_core.sim import lab_rig
from kvres_core.sim.poses import lab_poses

RIG = lab_rig()
AZIMUTHS = (-0.25, 0.0, 0.25)
ELEVATIONS = (0.0, 0.25, 0.5)


def _plate_centres_and_normals(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tool = forward_kinematics(RIG.arm, q, deflection=False).T_rover_from_tool
    centre_in_tool = np.mean([f.xyz_m for f in RIG.fiducials], axis=0)
    centres = tool[:, :3, :3] @ centre_in_tool + tool[:, :3, 3]
    return centres, tool[:, :3, :3] @ RIG.fiducials[0].unit_normal


@pytest.mark.parametrize(
    ("seed", "n_positions"),
    [
        # with 20 rounds, seeds 0 and 6 ran out one position short of 24 (some 20 s each)
        pytest.param(0, 24, marks=pytest.mark.slow),
        pytest.param(6, 24, marks=pytest.mark.slow),
        (1, 3),
        (2, 3),
        (3, 3),
    ],
)
def test_lab_poses_finds_every_position_at_every_orientation(seed: int, n_positions: int) -> None:
    q, labels = lab_poses(RIG, np.random.default_rng(seed), n_positions=n_positions)
    grid = [(pos, az, el) for pos in range(n_positions) for az in AZIMUTHS for el in ELEVATIONS]
    assert labels == grid
    lo = np.array([j.min_rad for j in RIG.arm.joints])
    hi = np.array([j.max_rad for j in RIG.arm.joints])
    assert q.shape == (len(grid), len(lo))
    assert np.all((q >= lo) & (q <= hi))
    centres, normals = _plate_centres_and_normals(q)
    centres = centres.reshape(n_positions, 9, 3)
    normals = normals.reshape(n_positions, 3, 3, 3)  # position, azimuth, elevation
    # the nine orientations of a position hold the plate centre at one point (0.1 mm each)
    assert np.max(np.linalg.norm(centres - centres[:, :1], axis=-1)) < 2e-4
    # and tilt its normal up by the elevations, at each azimuth
    tilt = np.arccos(np.clip(np.sum(normals * normals[:, :, :1], axis=-1), -1.0, 1.0))
    np.testing.assert_allclose(tilt, np.broadcast_to(ELEVATIONS, tilt.shape), atol=3e-4)


def test_lab_poses_does_not_depend_on_the_round_limit_when_it_is_not_reached() -> None:
    q, labels = lab_poses(RIG, np.random.default_rng(5), n_positions=2)
    q_20, labels_20 = lab_poses(RIG, np.random.default_rng(5), n_positions=2, max_rounds=20)
    assert labels_20 == labels
    np.testing.assert_array_equal(q_20, q)


def test_lab_poses_that_run_out_of_rounds_says_how_far_it_got() -> None:
    with pytest.raises(
        RuntimeError, match=r"^found only 1 of 5 lab positions in max_rounds=1 rounds of draws$"
    ):
        lab_poses(RIG, np.random.default_rng(4), n_positions=5, max_rounds=1)
    with pytest.raises(ValueError, match="max_rounds must be >= 1, got 0"):
        lab_poses(RIG, np.random.default_rng(4), max_rounds=0)
