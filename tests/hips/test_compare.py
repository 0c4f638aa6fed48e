"""Model-set comparison: correspondences, evaluation, windows, splits, efficiency."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import kvres_core.hips.compare as compare
import kvres_core.hips.correspondences as correspondences
from kvres_core.arm.kinematics import fiducial_in_rover
from kvres_core.hips.correspondences import Correspondences
from kvres_core.io.dataset import (
    DatasetMeta,
    Measurement,
    ModelSet,
    Pose,
    read_dataset,
    write_dataset,
)
from kvres_core.sim import mer_rig

from .test_hips import _placements, mer_scene


def _rows(n: int, **overrides: object) -> dict[str, object]:
    base: dict[str, object] = {
        "pose_id": [f"p{k}" for k in range(n)],
        "fiducial": "mbcp",
        "sol": np.arange(n),
        "resolution": "full",
        "points_in_rover": np.ones((n, 3)),
        "uv_left": np.zeros((n, 2)),
        "uv_right": np.zeros((n, 2)),
    }
    base.update(overrides)
    return base


@pytest.fixture(scope="module")
def scene():
    return mer_scene(n_poses=360, seed=7)


def test_correspondences_validate_their_columns():
    with pytest.raises(ValueError, match=r"uv_left must have shape \(3, 2\), got \(2, 2\)"):
        Correspondences(**_rows(3, uv_left=np.zeros((2, 2))))
    with pytest.raises(ValueError, match="resolution must be 'full' or 'half', got 'quarter'"):
        Correspondences(**_rows(2, resolution=["full", "quarter"]))
    with pytest.raises(ValueError, match=r"sol must be \(2,\) integers"):
        Correspondences(**_rows(2, sol=[0.5, 1.0]))
    with pytest.raises(ValueError, match="points_in_rover must be finite"):
        Correspondences(**_rows(2, points_in_rover=[[0, 0, np.nan], [0, 0, 0]]))


def test_correspondences_are_read_only_and_select_rows():
    data = Correspondences(**_rows(4, pose_id=["a", "a", "b", "c"], data_set="alpha"))
    with pytest.raises(ValueError, match="read-only"):
        data.uv_left[0, 0] = 1.0
    assert data.poses.tolist() == ["a", "b", "c"]
    picked = data.select(data.sol >= 2)
    assert picked.pose_id.tolist() == ["b", "c"]
    assert picked.data_set.tolist() == ["alpha", "alpha"]
    assert len(data.select([0, 3])) == 2
    with pytest.raises(ValueError, match=r"rows must be a mask of shape \(4,\)"):
        data.select(np.array([True, False]))
    gappy = Correspondences(**_rows(2, uv_right=[[1.0, 2.0], [np.nan, np.nan]]))
    assert gappy.stereo.tolist() == [True, False]


def test_correspondences_from_a_dataset_folder(tmp_path: Path):
    rig = mer_rig("merb")
    angles = _placements("merb", 360, 7)[:2]
    poses = [
        Pose("p0", sol=0, resolution="half", joint_angles=angles[0], data_set="beta"),
        Pose("p1", sol=20, resolution="full", joint_angles=angles[1], pitch_rad=0.05),
    ]
    measurements = [
        Measurement("p0", "left", "mbcp", 100.5, 200.25),
        Measurement("p0", "right", "mbcp", 90.0, 201.0),
        Measurement("p1", "left", "mbcp", 300.0, 310.0),
        Measurement("p1", "right", "mbcp", 280.0, 311.0),
    ]
    write_dataset(
        tmp_path / "ds",
        meta=DatasetMeta(name="tiny", rig="merb"),
        fiducials=rig.fiducials,
        arm=rig.arm,
        model_sets=[ModelSet("atlo", rig.left, rig.right)],
        poses=poses,
        measurements=measurements,
    )
    dataset = read_dataset(tmp_path / "ds")
    assert dataset.problems == []
    data = correspondences.correspondences_from_dataset(dataset)
    assert data.pose_id.tolist() == ["p0", "p1"]
    assert data.resolution.tolist() == ["half", "full"]
    assert data.sol.tolist() == [0, 20]
    assert data.data_set.tolist() == ["beta", ""]
    np.testing.assert_array_equal(data.uv_left, [[100.5, 200.25], [300.0, 310.0]])
    np.testing.assert_array_equal(data.uv_right, [[90.0, 201.0], [280.0, 311.0]])
    plate = rig.fiducials[0]
    level, _ = fiducial_in_rover(rig.arm, angles[0], plate.xyz_m, plate.normal)
    tilted, _ = fiducial_in_rover(
        rig.arm, angles[1], plate.xyz_m, plate.normal, attitude_rad=[0.0, 0.05]
    )
    np.testing.assert_allclose(data.points_in_rover, [level, tilted], atol=1e-12)
    # accepted detections only: the right one of p1 was rejected
    accepted = [m for m in dataset.measurements if (m.pose_id, m.camera) != ("p1", "right")]
    some = correspondences.correspondences_from_dataset(dataset, accepted)
    assert np.all(np.isnan(some.uv_right[1]))
    assert some.stereo.tolist() == [True, False]
    with pytest.raises(ValueError, match="pose 'p9', which the dataset lacks"):
        correspondences.correspondences_from_dataset(
            dataset, [Measurement("p9", "left", "mbcp", 1, 1)]
        )


def test_evaluation_with_exact_detections_and_the_true_models_is_zero(scene):
    data, _, truth = scene
    exact = Correspondences(
        pose_id=data.pose_id, fiducial=data.fiducial, sol=data.sol, resolution=data.resolution,
        points_in_rover=data.points_in_rover,
        uv_left=np.where((data.resolution == "half")[:, None],
                         truth.half_left.project(data.points_in_rover)[0],
                         truth.left.project(data.points_in_rover)[0]),
        uv_right=np.where((data.resolution == "half")[:, None],
                          truth.half_right.project(data.points_in_rover)[0],
                          truth.right.project(data.points_in_rover)[0]),
    )  # fmt: skip
    ev = compare.evaluate_model_set(exact, truth)
    assert ev.model_set == "truth"
    assert np.nanmax(ev.residual_mm) < 1e-3  # CAHVORE rays: to 0.2 um
    assert np.nanmax(np.abs(ev.image_residual_right_px)) < 1e-6
    summary = ev.summary()
    assert summary["count"] == len(data)
    assert summary["rms_left_px"] < 1e-6


def test_evaluation_leaves_out_rows_seen_by_one_camera(scene):
    data, nominal, _ = scene
    uv_r = data.uv_right.copy()
    uv_r[:5] = np.nan
    gappy = Correspondences(
        pose_id=data.pose_id, fiducial=data.fiducial, sol=data.sol, resolution=data.resolution,
        points_in_rover=data.points_in_rover, uv_left=data.uv_left, uv_right=uv_r,
    )  # fmt: skip
    ev = compare.evaluate_model_set(gappy, nominal)
    assert np.all(np.isnan(ev.residual_mm[:5]))
    assert np.all(np.isfinite(ev.image_residual_left_px[:5]))
    assert ev.summary()["count"] == len(data) - 5


def test_compare_model_sets_in_the_standard_windows(scene):
    data, nominal, truth = scene
    windows = compare.standard_windows(data)
    # the scene has no training tag
    assert list(windows) == ["early_half", "recent", "all_full", "all"]
    assert windows["early_half"].sum() == 108
    recent_sols = data.sol[windows["recent"]]
    assert recent_sols.min() >= np.quantile(data.sol, 0.75) - 1
    assert windows["recent"].mean() == pytest.approx(0.25, abs=0.02)
    table = compare.compare_model_sets(data, [nominal, truth], windows)
    assert set(table) == {"atlo", "truth"}
    for window in windows:
        assert table["truth"][window]["mean_mm"] < table["atlo"][window]["mean_mm"] / 5.0
    assert table["atlo"]["all"]["count"] == len(data)
    assert set(table["atlo"]["all"]) >= {
        "mean_mm", "median_mm", "std_mm", "p95_mm", "frac_over_spec", "rms_left_px",
    }  # fmt: skip
    assert table["atlo"]["all"]["frac_over_spec"] > 0.3 > table["truth"]["all"]["frac_over_spec"]


def test_trend_bins_the_residual_by_sol(scene):
    data, nominal, truth = scene
    ev = compare.evaluate_model_set(data, nominal)
    panel = compare.trend(data, ev, sols_per_bin=100)
    assert [row["sol_min"] for row in panel] == list(range(0, 900, 100))
    assert panel[-1]["sol_max"] == 899
    assert sum(row["count"] for row in panel) == len(data)
    early = (data.sol >= 100) & (data.sol <= 199)
    assert panel[1]["mean_mm"] == pytest.approx(np.mean(ev.residual_mm[early]))
    beside = compare.trend(data, compare.evaluate_model_set(data, truth), sols_per_bin=100)
    assert [r["sol_min"] for r in beside] == [r["sol_min"] for r in panel]
    assert all(t["mean_mm"] < n["mean_mm"] for t, n in zip(beside, panel, strict=True))
    with pytest.raises(ValueError, match="sols_per_bin must be a positive integer"):
        compare.trend(data, ev, sols_per_bin=0)
    with pytest.raises(ValueError, match="evaluation must be of data"):
        compare.trend(data.select(np.arange(3)), ev)


def test_window_mask_combines_conditions():
    data = Correspondences(
        **_rows(6, resolution=["half"] * 3 + ["full"] * 3,
                data_set=["alpha", "training", "alpha", "beta", "beta", "gamma"])
    )  # fmt: skip
    assert compare.window_mask(data, sol_min=1, sol_max=4).tolist() == [0, 1, 1, 1, 1, 0]
    mask = compare.window_mask(data, data_sets=["beta", "training"], resolution="full")
    assert mask.tolist() == [0, 0, 0, 1, 1, 0]
    assert compare.window_mask(data, pose_ids=["p5"]).tolist() == [0, 0, 0, 0, 0, 1]
    assert list(compare.standard_windows(data))[:2] == ["early_half", "training"]
    with pytest.raises(ValueError, match="resolution must be 'full', 'half' or None"):
        compare.window_mask(data, resolution="both")


def test_time_split_at_the_default_sol():
    data = Correspondences(**_rows(10, sol=np.array([0, 0, 1, 2, 3, 5, 8, 9, 9, 12])))
    sol_max = correspondences.default_sol_max(data)
    assert sol_max == 5  # 6 of the 10 poses lie at or below sol 5
    split = correspondences.time_split(data, sol_max)
    assert split.train.sum() == 6
    assert not np.any(split.train & split.test)
    assert split.description == {"kind": "time", "sol_max": 5, "train_poses": 6, "test_poses": 4}


def test_random_split_keeps_each_pose_on_one_side():
    pose_id = np.repeat([f"p{k}" for k in range(50)], 3)
    data = Correspondences(**_rows(150, pose_id=pose_id))
    split = correspondences.random_split(data, seed=4, n_train=20)
    assert split.n_train_poses == 20 and split.n_test_poses == 30
    assert split.train.sum() == 60
    train_poses = set(data.pose_id[split.train])
    assert not train_poses & set(data.pose_id[split.test])
    again = correspondences.random_split(data, seed=4, n_train=20)
    np.testing.assert_array_equal(again.train, split.train)
    other = correspondences.random_split(data, seed=5, n_train=20)
    assert not np.array_equal(other.train, split.train)
    assert correspondences.random_split(data, seed=1, train_fraction=0.3).n_train_poses == 15
    with pytest.raises(ValueError, match=r"n_train must be 0\.\.50"):
        correspondences.random_split(data, seed=1, n_train=51)


def test_calibration_efficiency_is_a_ratio_of_means(scene):
    data, nominal, truth = scene
    oracle = compare.evaluate_model_set(data, truth)
    nominal_ev = compare.evaluate_model_set(data, nominal)
    assert compare.calibration_efficiency(oracle, oracle) == pytest.approx(1.0)
    ratio = compare.calibration_efficiency(oracle, nominal_ev)
    want = np.nanmean(oracle.residual_mm) / np.nanmean(nominal_ev.residual_mm)
    assert ratio == pytest.approx(want)
    assert ratio < 0.2
    assert compare.calibration_efficiency(oracle, nominal_ev, [0, 1]) == pytest.approx(
        np.mean(oracle.residual_mm[:2]) / np.mean(nominal_ev.residual_mm[:2])
    )
    assert np.isnan(compare.calibration_efficiency(oracle, oracle, np.zeros(len(data), bool)))


def test_exported_names_exist():
    for name in compare.__all__:
        assert hasattr(compare, name), name
