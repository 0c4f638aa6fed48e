"""Factories for the app's tests: users, logins, dataset folders and database rows."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session, sessionmaker

from app.core.security import CSRF_HEADER
from app.models import (
    CameraModel,
    CameraModelSet,
    Dataset,
    DatasetModelSet,
    Detection,
    Pose,
    Residual,
    Rig,
    User,
)
from app.services.users import create_user
from kvres_core.arm.kinematics import mer_arm
from kvres_core.camera import CAHV
from kvres_core.detection.fiducials import mbcp
from kvres_core.io.dataset import DatasetMeta, ModelSet, write_dataset, write_image
from kvres_core.io.dataset import Pose as CorePose

PASSWORD = "correct horse battery"
_counter = itertools.count(1)


def sessions(client: TestClient) -> sessionmaker[Session]:
    """The session factory of the app behind ``client`` (its lifespan must be running)."""
    factory: sessionmaker[Session] = client.app.state.sessions  # type: ignore[attr-defined]
    return factory


def make_user(client: TestClient, username: str, *, role: str = "reviewer") -> User:
    with sessions(client)() as session:
        user = create_user(session=session, username=username, password=PASSWORD, role=role)
        session.commit()
        return user


def login(client: TestClient, username: str, password: str = PASSWORD) -> str:
    """Log ``client`` in; sets the CSRF header on it and returns the token."""
    token = client.get("/api/v1/session").json()["csrf_token"]
    response = client.post(
        "/api/v1/login",
        json={"username": username, "password": password},
        headers={CSRF_HEADER: token},
    )
    assert response.status_code == 200, response.text
    token = response.json()["csrf_token"]
    client.headers[CSRF_HEADER] = token
    return str(token)


def hazcam_pair() -> tuple[CAHV, CAHV]:
    """A plain CAHV stereo pair looking forward and down, 10 cm baseline (1024 x 1024)."""
    a = [0.703447, -0.005161, 0.710729]
    h = [351.362, 452.204, 353.494]
    v = [35.8065, -1.75143, 682.705]
    left = CAHV([0.609331, -0.041064, -0.233849], a, h, v, xdim=1024, ydim=1024)
    right = CAHV([0.609331, 0.058936, -0.233849], a, h, v, xdim=1024, ydim=1024)
    return left, right


def write_v1_dataset(root: Path, *, poses: int = 4, name: str = "lab-test") -> Path:
    """A small valid v1 dataset: MER-B arm, MBCP, model sets ``atlo`` and ``hips``."""
    left, right = hazcam_pair()
    rng = np.random.default_rng(7)
    rows = []
    for i in range(poses):
        images = []
        for side in ("l", "r"):
            image = rng.integers(0, 255, (8, 8), dtype=np.uint8)
            images.append(write_image(root / "images" / f"p{i}_{side}.png", image))
        rows.append(
            CorePose(
                f"p{i}",
                100 + 10 * i,
                "full",
                np.array([0.1 * i, -0.5, 1.0, 0.2, 0.0]),
                left_image=images[0],
                right_image=images[1],
                data_set="alpha",
            )
        )
    return write_dataset(
        root,
        meta=DatasetMeta(name=name, rig="merb", spec_mm=10.0),
        fiducials=[mbcp()],
        arm=mer_arm("merb"),
        model_sets=[ModelSet("atlo", left, right), ModelSet("hips", left, right)],
        poses=rows,
    )


def add_detection_rows(
    client: TestClient, *, poses: int = 3, residual_mm: tuple[float, ...] = (12.0, 4.0, 2.0)
) -> dict[str, Any]:
    """A rig, a model set, a dataset with ``poses`` poses and one detection (+ residual) each."""
    n = next(_counter)
    with sessions(client)() as session:
        rig = Rig(name=f"rig{n}")
        session.add(rig)
        session.flush()
        model_set = CameraModelSet(
            rig_id=rig.id,
            name="atlo",
            digest=f"d{n}",
            models=[
                CameraModel(resolution="full", camera=c, model_type="CAHV", model_text="")
                for c in ("left", "right")
            ],
        )
        dataset = Dataset(
            name=f"ds{n}",
            rig_id=rig.id,
            source_format="v1",
            source_path="/nowhere",
            image_width=1024,
            image_height=1024,
        )
        session.add_all([model_set, dataset])
        session.flush()
        session.add(DatasetModelSet(dataset_id=dataset.id, model_set_id=model_set.id))
        detection_ids = []
        for i in range(poses):
            pose = Pose(
                dataset_id=dataset.id,
                pose_key=f"p{i}",
                sol=10 * i,
                resolution="full",
                joint_angles_rad=[0.0] * 5,
                extra={},
            )
            session.add(pose)
            session.flush()
            detection = Detection(
                pose_id=pose.id,
                model_set_id=model_set.id,
                fiducial="mbcp",
                ok=True,
                detected_left_sample=500.0 + i,
                detected_left_line=400.0,
                detected_right_sample=480.0 + i,
                detected_right_line=400.0,
                predicted_left_sample=501.0 + i,
                predicted_left_line=401.0,
                auto_verdict="accepted" if i % 2 == 0 else "rejected",
            )
            session.add(detection)
            session.flush()
            r = residual_mm[i % len(residual_mm)]
            session.add(
                Residual(
                    detection_id=detection.id,
                    vision_m=[1.0, 0.0, 0.5],
                    kinematic_m=[1.0, 0.0, 0.5 - r / 1e3],
                    residual_m=[0.0, 0.0, r / 1e3],
                    residual_mm=r,
                    over_spec=r > 10.0,
                )
            )
            detection_ids.append(detection.id)
        session.commit()
        return {
            "rig_id": rig.id,
            "model_set_id": model_set.id,
            "dataset_id": dataset.id,
            "detection_ids": detection_ids,
        }


def add_second_model_set(
    client: TestClient,
    detection_ids: list[int],
    shifts_px: list[float],
    *,
    auto_verdict: str | None = None,
) -> list[int]:
    """A second model set ("hips") of the rig of ``detection_ids``, with a detection of each of
    their poses shifted by ``shifts_px`` in the right image's sample (their own automatic
    verdict, or ``auto_verdict``), and the verdicts carried over as the detect job does; the
    new detections' ids."""
    from app.services.carry_over import carry_over_verdicts

    with sessions(client)() as session:
        first = session.get(Detection, detection_ids[0])
        assert first is not None
        rig_id = session.get(CameraModelSet, first.model_set_id).rig_id  # type: ignore[union-attr]
        model_set = CameraModelSet(
            rig_id=rig_id,
            name="hips",
            digest="second",
            models=[
                CameraModel(resolution="full", camera=c, model_type="CAHV", model_text="")
                for c in ("left", "right")
            ],
        )
        session.add(model_set)
        session.flush()
        ids = []
        for detection_id, shift in zip(detection_ids, shifts_px, strict=True):
            old = session.get(Detection, detection_id)
            assert old is not None
            new = Detection(
                pose_id=old.pose_id,
                model_set_id=model_set.id,
                fiducial=old.fiducial,
                ok=True,
                detected_left_sample=old.detected_left_sample,
                detected_left_line=old.detected_left_line,
                detected_right_sample=(old.detected_right_sample or 0.0) + shift,
                detected_right_line=old.detected_right_line,
                auto_verdict=auto_verdict or old.auto_verdict,
            )
            session.add(new)
            session.flush()
            ids.append(new.id)
        carry_over_verdicts(session=session, detection_ids=ids)
        session.commit()
        return ids


def wait_for_job(
    client: TestClient,
    job_id: int,
    *,
    until: tuple[str, ...] = ("succeeded", "failed", "cancelled"),
    timeout_s: float = 30.0,
    done_at_least: int | None = None,
) -> dict[str, Any]:
    """Poll the job until its status is in ``until`` (or ``done_at_least`` items are done)."""
    import time

    deadline = time.monotonic() + timeout_s
    while True:
        job: dict[str, Any] = client.get(f"/api/v1/jobs/{job_id}").json()
        if done_at_least is not None and job["progress_done"] >= done_at_least:
            return job
        if done_at_least is None and job["status"] in until:
            return job
        if time.monotonic() > deadline:
            raise TimeoutError(f"job {job_id} still {job['status']}: {job}")
        time.sleep(0.02)


def ingest(client: TestClient, path: Path, **body: Any) -> dict[str, Any]:
    """Ingest a folder through the API (the client must be logged in as an admin)."""
    response = client.post("/api/v1/datasets/ingest", json={"path": str(path), **body})
    assert response.status_code == 202, response.text
    return wait_for_job(client, response.json()["id"])


# Joint angles (rad) of MER-B at which the plate is in view of both cameras of hazcam_pair().
_IN_VIEW_JOINTS = (
    (0.159, -0.811, 1.555, -3.007, -1.707),
    (-0.46, 0.021, 1.451, -0.35, 1.476),
    (-0.721, -0.405, 1.533, 3.093, -1.345),
    (0.538, 0.047, 1.561, -2.843, -1.82),
)


def write_browser_dataset(
    root: Path, *, offsets_px: tuple[float, ...] = (1.5, 0.4, 6.0, 0.8)
) -> Path:
    """A v1 dataset of four in-view poses with images and measured positions.

    The measured (detected) position of each pose is the predicted one moved by
    ``(offset, -offset / 2)`` px in both cameras, so every detection has distinct predicted
    and detected templates and a residual that grows with the offset.
    """
    from kvres_core.arm.kinematics import forward_kinematics
    from kvres_core.detection.template import build_template
    from kvres_core.io.dataset import Measurement

    left, right = hazcam_pair()
    arm = mer_arm("merb")
    fiducial = mbcp()
    rng = np.random.default_rng(11)
    yy, xx = np.mgrid[0:1024, 0:1024]
    background = (60 + 0.08 * xx + 0.05 * yy).astype(np.float64)
    rows, measurements = [], []
    for i, joints in enumerate(_IN_VIEW_JOINTS):
        q = np.asarray(joints)
        T = forward_kinematics(arm, q).T_rover_from_tool
        images = []
        for side, model in (("l", left), ("r", right)):
            template = build_template(fiducial, T, model)
            u, v = template.centre_uv
            image = background + rng.normal(0, 4, background.shape)
            for radius in template.ring_radius_px:
                mask = np.abs(np.hypot(xx - u, yy - v) - radius) < 1.5
                image[mask] = 220
            path = write_image(
                root / "images" / f"p{i}_{side}.png", np.clip(image, 0, 255).astype(np.uint8)
            )
            images.append(path)
            d = offsets_px[i % len(offsets_px)]
            measurements.append(
                Measurement(
                    pose_id=f"p{i}",
                    camera="left" if side == "l" else "right",
                    fiducial=fiducial.name,
                    sample=float(u + d),
                    line=float(v - d / 2),
                )
            )
        rows.append(
            CorePose(
                f"p{i}",
                100 + 50 * i,
                "full",
                q,
                left_image=images[0],
                right_image=images[1],
                data_set="alpha" if i < 2 else "beta",
            )
        )
    return write_dataset(
        root,
        meta=DatasetMeta(name="browser-test", rig="merb", spec_mm=10.0),
        fiducials=[fiducial],
        arm=arm,
        model_sets=[ModelSet("atlo", left, right)],
        poses=rows,
        measurements=measurements,
    )


def review_every_detection(client: TestClient, dataset_id: int, *, lead: str = "lead") -> None:
    """Set the dataset's policy to 'review every detection' as a new lead, then log out."""
    make_user(client, lead, role="lead")
    login(client, lead)
    response = client.put(
        f"/api/v1/datasets/{dataset_id}/review-policy",
        json={"required_verdicts": 2, "review_all": True},
    )
    assert response.status_code == 200, response.text
    client.post("/api/v1/logout")
