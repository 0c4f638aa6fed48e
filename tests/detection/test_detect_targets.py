"""The detector issue's accuracy targets, on simulated hazcam pairs with fixed seeds.

Targets: median centre error <= 0.05 px on noise-free full-resolution images and <= 0.15 px
with realistic noise, and more accurate than the feature-based detector. The images come from
the simulator (terrain, lighting, the plate rendered through the true camera models, the
sensor), the prediction from the nominal arm with a seeded error of a few millimetres, as in
``benchmarks/bench_detect.py``; the speed and type I figures are the benchmark's.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kvres_core.arm.kinematics import forward_kinematics
from kvres_core.detection.baselines import detect_ellipse
from kvres_core.detection.detector import detect_fiducial
from kvres_core.detection.template import build_template
from kvres_core.io.dataset import read_dataset, read_image
from kvres_core.sim import NuisanceRates, simulate
from kvres_core.transforms import matrix_from_rotvec

N_POSES = 6


def errors_px(folder: Path, seed: int) -> dict[str, list[float]]:
    """Centre errors of this detector and of the ellipse fit on every visible plate."""
    dataset = read_dataset(folder)
    truth = json.loads((folder / "truth.json").read_text())
    by_pose = {p["pose_id"]: p for p in truth["poses"]}
    fiducial = dataset.fiducials[0]
    rng = np.random.default_rng(seed)
    out: dict[str, list[float]] = {"kvres": [], "ellipse": [], "prediction": []}
    for pose in dataset.poses:
        attitude = [pose.roll_rad or 0.0, pose.pitch_rad or 0.0]
        T = forward_kinematics(dataset.arm, pose.joint_angles, attitude_rad=attitude)
        T_predicted = T.T_rover_from_tool.copy()
        T_predicted[:3, :3] = matrix_from_rotvec(rng.normal(0.0, 0.005, 3)) @ T_predicted[:3, :3]
        T_predicted[:3, 3] += rng.normal(0.0, 0.004, 3)
        cameras = dataset.model_sets["atlo"].for_resolution(pose.resolution)
        for side, camera, path in zip(
            ("left", "right"), cameras, (pose.left_image, pose.right_image), strict=True
        ):
            (entry,) = by_pose[pose.pose_id]["cameras"][side]["fiducials"]
            if not entry["visible"]:
                continue
            true_uv = np.array(entry["sample_line"])
            image = read_image(path)
            template = build_template(fiducial, T_predicted, camera, resolution=pose.resolution)
            assert template.ok, template.reason
            ours = detect_fiducial(image, template)
            theirs = detect_ellipse(image, template)
            assert ours.ok, ours.reason
            out["kvres"].append(float(np.linalg.norm(ours.detected_uv - true_uv)))
            out["ellipse"].append(float(np.linalg.norm(theirs.detected_uv - true_uv)))
            out["prediction"].append(float(np.linalg.norm(template.centre_uv - true_uv)))
    return out


@pytest.fixture(scope="module")
def noise_free(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[float]]:
    folder = tmp_path_factory.mktemp("noise-free")
    simulate(
        "mission",
        seed=11,
        out_dir=folder,
        n_poses=N_POSES,
        resolution="full",
        nuisances=NuisanceRates.none(),
        noise=False,
    )
    return errors_px(folder, seed=11)


@pytest.fixture(scope="module")
def noisy(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[float]]:
    folder = tmp_path_factory.mktemp("noisy")
    simulate(
        "mission",
        seed=12,
        out_dir=folder,
        n_poses=N_POSES,
        resolution="full",
        nuisances=NuisanceRates.none(),
    )
    return errors_px(folder, seed=12)


def test_median_error_noise_free_full_resolution_within_five_hundredths_px(
    noise_free: dict[str, list[float]],
) -> None:
    assert len(noise_free["kvres"]) >= 2 * N_POSES - 2  # nearly every plate is in view
    assert np.median(noise_free["prediction"]) > 2.0  # the search had work to do
    assert np.median(noise_free["kvres"]) <= 0.05


def test_median_error_with_realistic_noise_within_fifteen_hundredths_px(
    noisy: dict[str, list[float]],
) -> None:
    assert len(noisy["kvres"]) >= 2 * N_POSES - 2
    assert np.median(noisy["kvres"]) <= 0.15


def test_more_accurate_than_the_feature_based_detector(
    noise_free: dict[str, list[float]], noisy: dict[str, list[float]]
) -> None:
    for errors in (noise_free, noisy):
        ellipse = np.nan_to_num(errors["ellipse"], nan=np.inf)  # a miss counts as a large error
        assert np.median(errors["kvres"]) < 0.5 * np.median(ellipse)
