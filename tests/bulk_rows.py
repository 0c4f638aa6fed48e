"""A large database fast: one rig, model set and dataset, then poses, detections, residuals
and reviews by bulk inserts into the models' tables (ids assigned here, foreign keys valid).

The rows vary as real ones do: a tenth over the spec, a third rejected (some with a stored
acceptance margin, some with the rule's metrics, some with none), a few without a residual or
not found, reviews by several reviewers on a share of the detections, a few adjudicated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sqlalchemy import func, insert, select
from sqlalchemy.orm import Session

from app.core.security import hash_password
from app.models import (
    CameraModel,
    CameraModelSet,
    Dataset,
    DatasetModelSet,
    Detection,
    Pose,
    Residual,
    Review,
    Rig,
    User,
)
from app.services.suspicion import backfill_suspicion

__all__ = ["BulkRows", "bulk_dataset"]

_BATCH = 20_000
_VERDICTS = ("found", "not_found", "unsure")
_STATES = ("pending", "agreed_found", "disputed", "unsure", "adjudicated_found")


@dataclass(frozen=True)
class BulkRows:
    """What :func:`bulk_dataset` made."""

    dataset_id: int
    model_set_id: int
    rig_id: int
    reviewer_ids: tuple[int, ...]
    detections: int


def _next_id(session: Session, column: object) -> int:
    return int(session.scalar(select(func.coalesce(func.max(column), 0))) or 0) + 1


def _metrics(kind: int, value: float) -> dict[str, float]:
    if kind == 0:
        return {"acceptance_margin": value}
    if kind == 1:
        return {"peak_score": 0.08180559830710128 * (1.0 + value), "view_angle_deg": 30.0}
    return {}


def _insert(session: Session, table: object, rows: list[dict[str, object]]) -> None:
    for start in range(0, len(rows), _BATCH):
        session.execute(insert(table), rows[start : start + _BATCH])  # type: ignore[arg-type]


def _pose_rows(dataset_id: int, ids: np.ndarray, sols: np.ndarray) -> list[dict[str, object]]:
    return [
        {
            "id": int(i),
            "dataset_id": dataset_id,
            "pose_key": f"p{k}",
            "sol": int(s),
            "resolution": "full" if k % 4 else "half",
            "joint_angles_rad": [0.0] * 5,
            "data_set": f"set{k % 3}",
            "measurements": [],
            "extra": {},
        }
        for k, (i, s) in enumerate(zip(ids, sols, strict=True))
    ]


def _catalogue(session: Session, name: str, users: int) -> tuple[int, int, int, list[int]]:
    rig = Rig(name=f"rig-{name}")
    session.add(rig)
    session.flush()
    model_set = CameraModelSet(
        rig_id=rig.id,
        name="atlo",
        digest=name,
        models=[
            CameraModel(resolution="full", camera=c, model_type="CAHV", model_text="")
            for c in ("left", "right")
        ],
    )
    dataset = Dataset(
        name=name,
        rig_id=rig.id,
        source_format="v1",
        source_path="/nowhere",
        image_width=1024,
        image_height=1024,
    )
    password = hash_password("bulk rows password")
    people = [User(username=f"{name}-r{i}", password_hash=password) for i in range(users)]
    session.add_all([model_set, dataset, *people])
    session.flush()
    session.add(DatasetModelSet(dataset_id=dataset.id, model_set_id=model_set.id))
    return rig.id, model_set.id, dataset.id, [u.id for u in people]


def bulk_dataset(
    session: Session,
    *,
    detections: int,
    name: str = "bulk",
    reviewers: int = 3,
    review_share: float = 0.25,
    seed: int = 0,
) -> BulkRows:
    """Insert a dataset of ``detections`` poses with one detection each; commit."""
    rng = np.random.default_rng(seed)
    rig_id, model_set_id, dataset_id, user_ids = _catalogue(session, name, reviewers)
    n = detections
    pose_ids = _next_id(session, Pose.id) + np.arange(n)
    detection_ids = _next_id(session, Detection.id) + np.arange(n)
    residual_id = _next_id(session, Residual.id)
    review_id = _next_id(session, Review.id)
    sols = np.sort(rng.integers(0, 2000, n))
    _insert(session, Pose.__table__, _pose_rows(dataset_id, pose_ids, sols))
    residual_mm = np.round(rng.gamma(2.0, 3.0, n), 6)
    ok = rng.random(n) > 0.02
    rejected = rng.random(n) < 0.33
    kinds = rng.integers(0, 3, n)
    margins = np.round(rng.uniform(-0.6, 0.4, n), 6)
    reviewed = rng.random(n) < review_share
    states = rng.integers(0, len(_STATES), n)
    _insert(
        session,
        Detection.__table__,
        [
            {
                "id": int(detection_ids[k]),
                "pose_id": int(pose_ids[k]),
                "model_set_id": model_set_id,
                "fiducial": "mbcp",
                "ok": bool(ok[k]),
                "reason": "",
                "metrics": _metrics(int(kinds[k]), float(margins[k])),
                "auto_verdict": "rejected" if rejected[k] else "accepted",
                "detector_config": {},
                "consensus": _STATES[states[k]] if reviewed[k] else "unreviewed",
            }
            for k in range(n)
        ],
    )
    with_residual = np.flatnonzero(ok)
    _insert(
        session,
        Residual.__table__,
        [
            {
                "id": residual_id + j,
                "detection_id": int(detection_ids[k]),
                "vision_m": [1.0, 0.0, 0.5],
                "kinematic_m": [1.0, 0.0, 0.5],
                "residual_m": [0.0, 0.0, float(residual_mm[k]) / 1e3],
                "residual_mm": float(residual_mm[k]),
                "over_spec": bool(residual_mm[k] > 10.0),
            }
            for j, k in enumerate(with_residual)
        ],
    )
    review_rows = []
    for k in np.flatnonzero(reviewed):
        for user_id in user_ids[: 1 + int(k) % len(user_ids)]:
            review_rows.append(
                {
                    "id": review_id + len(review_rows),
                    "detection_id": int(detection_ids[k]),
                    "user_id": user_id,
                    "verdict": _VERDICTS[(int(k) + user_id) % 3],
                    "comment": "",
                    "version": 1,
                }
            )
    _insert(session, Review.__table__, review_rows)
    backfill_suspicion(session.connection(), after_id=int(detection_ids[0]) - 1)
    session.commit()
    return BulkRows(dataset_id, model_set_id, rig_id, tuple(user_ids), n)
