"""The detect job with the built-in pipeline (app.services.pipeline), on measured positions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import select

from app.models import CameraModelSet, Dataset, Detection, Pose
from app.services.consistency import judge_epipolar
from app.services.pipeline import detect_pose_request
from kvres_core.arm.kinematics import arm_to_dict, fiducial_in_rover, mer_arm
from kvres_core.camera import format_model
from kvres_core.detection.fiducials import fiducial_to_json, mbcp
from kvres_core.io.dataset import DatasetMeta, Measurement, ModelSet, write_dataset
from kvres_core.io.dataset import Pose as CorePose
from kvres_core.pipeline import default_rule
from tests.factories import hazcam_pair, ingest, login, make_user, wait_for_job

ANGLES = [np.array([0.1, -0.6, 1.2, 0.3, 0.0]), np.array([-0.1, -0.5, 1.0, 0.2, 0.1])]


def _measured_dataset(
    root: Path,
    offset_px: float,
    angles: list[np.ndarray] = ANGLES,
    line_offsets_px: dict[int, float] | None = None,
) -> Path:
    """Poses whose measurements.csv holds the projected kinematic centre (+ an offset along
    the left image's samples for every pose, and along its lines for the poses given)."""
    arm, plate = mer_arm("merb"), mbcp()
    left, right = hazcam_pair()
    poses, measurements = [], []
    for i, q in enumerate(angles):
        centre, _ = fiducial_in_rover(arm, q, plate.xyz_m, plate.normal)
        poses.append(CorePose(f"p{i}", 10 + i, "full", q))
        down = (line_offsets_px or {}).get(i, 0.0)
        for camera, model, shift in (("left", left, (offset_px, down)), ("right", right, (0, 0))):
            uv = model.project(centre)[0]
            measurements.append(
                Measurement(
                    f"p{i}", camera, "mbcp", float(uv[0]) + shift[0], float(uv[1]) + shift[1]
                )
            )
    return write_dataset(
        root,
        meta=DatasetMeta(name=f"measured{offset_px}", rig="merb"),
        fiducials=[plate],
        arm=arm,
        model_sets=[ModelSet("atlo", left, right)],
        poses=poses,
        measurements=measurements,
    )


def test_detect_job_on_measured_positions_gives_zero_residual(
    client: TestClient, tmp_path: Path
) -> None:
    make_user(client, "ada", role="admin")
    login(client, "ada")
    job = ingest(client, _measured_dataset(tmp_path / "ds", 0.0))
    dataset_id, model_set_id = job["result"]["dataset_id"], job["result"]["model_sets"][0]["id"]
    response = client.post(
        f"/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": model_set_id}
    )
    done = wait_for_job(client, response.json()["id"])
    assert done["status"] == "succeeded", done
    detections = client.get("/api/v1/detections", params={"dataset_id": dataset_id}).json()
    assert len(detections) == 2
    for d in detections:
        assert d["ok"] is True
        assert np.allclose(d["detected_left"], d["predicted_left"], atol=1e-9)
        assert d["residual"]["residual_mm"] < 1e-6
        assert d["residual"]["over_spec"] is False


def test_detect_pose_request_offset_in_one_image_gives_a_residual(tmp_path: Path) -> None:
    left, right = hazcam_pair()
    arm, plate = mer_arm("merb"), mbcp()
    centre, _ = fiducial_in_rover(arm, ANGLES[0], plate.xyz_m, plate.normal)
    uv_left, uv_right = left.project(centre)[0], right.project(centre)[0]
    request = {
        "pose_id": 1,
        "resolution": "full",
        "joint_angles_rad": ANGLES[0].tolist(),
        "measurements": [
            {"camera": "left", "fiducial": "mbcp", "sample": uv_left[0] + 3.0, "line": uv_left[1]},
            {"camera": "right", "fiducial": "mbcp", "sample": uv_right[0], "line": uv_right[1]},
        ],
        "arm": arm_to_dict(arm),
        "fiducials": [fiducial_to_json(plate)],
        "models": {"left": format_model(left), "right": format_model(right)},
        "spec_mm": 10.0,
        "score_map_dir": str(tmp_path),
        "score_map_prefix": "p1",
    }
    (detection,) = detect_pose_request(request)["detections"]
    residual = detection["residual"]
    assert detection["ok"] is True
    assert 0.5 < residual["residual_mm"] < 20.0
    assert abs(residual["image_residual_left_px"][0] - 3.0) < 0.5
    assert detection["predicted_left"] == [float(uv_left[0]), float(uv_left[1])]


def test_detect_job_measures_each_pair_against_the_others(
    client: TestClient, tmp_path: Path
) -> None:
    """The job's last step stores each pair's epipolar departure; one pose measured 2 px off
    its epipolar line departs. Measured positions stay accepted; a detected pair that departs
    is rejected, and the step run again gives the same verdicts."""
    rng = np.random.default_rng(5)
    angles = [ANGLES[0] + rng.normal(0.0, 0.08, 5) for _ in range(16)]
    make_user(client, "ada", role="admin")
    login(client, "ada")
    job = ingest(client, _measured_dataset(tmp_path / "ds", 0.0, angles, {7: 2.0}))
    dataset_id, model_set_id = job["result"]["dataset_id"], job["result"]["model_sets"][0]["id"]
    response = client.post(
        f"/api/v1/datasets/{dataset_id}/detect", json={"model_set_id": model_set_id}
    )
    done = wait_for_job(client, response.json()["id"])
    assert done["status"] == "succeeded", done
    assert done["result"]["epipolar"] == {"pairs": 16, "rejected": 0}
    detections = client.get("/api/v1/detections", params={"dataset_id": dataset_id}).json()
    departures = {d["pose_key"]: d["metrics"]["epipolar_departure_px"] for d in detections}
    assert departures.pop("p7") > 1.5
    assert max(departures.values()) < 0.15  # the outlier pulls the robust fit a little
    assert all(d["auto_verdict"] == "accepted" for d in detections)

    # Give every pair per-camera metrics that pass the rest of the rule, as a detector would:
    # now the departure alone decides.
    rule = default_rule()
    passing = {
        f"{m}_{side}": t.value
        for m, t in rule.per_detection().thresholds.items()
        for side in ("left", "right")
    }
    sessions = client.app.state.sessions  # type: ignore[attr-defined]
    for _ in range(2):
        with sessions() as session:
            for row in session.scalars(select(Detection)):
                row.metrics = {**row.metrics, **passing}
            dataset = session.get_one(Dataset, dataset_id)
            model_set = session.get_one(CameraModelSet, model_set_id)
            counts = judge_epipolar(session=session, dataset=dataset, model_set=model_set)
            session.commit()
            verdicts = {
                pose_key: verdict
                for pose_key, verdict in session.execute(
                    select(Pose.pose_key, Detection.auto_verdict).join(
                        Pose, Pose.id == Detection.pose_id
                    )
                )
            }
        assert counts == {"pairs": 16, "rejected": 1}
        assert verdicts.pop("p7") == "rejected"
        assert set(verdicts.values()) == {"accepted"}
