"""The summary, trend and scoring kept in memory follow every write (app.services.versions).

``_direct`` computes a pair's dashboard figures as the summary did before its figures were
kept: every detection streamed with its number of reviews, the acceptance margin read from its
metrics, the residual summary by :func:`kvres_core.geometry.residuals.summarize`. The summary
must agree with it before and after verdicts, an undo, a new detection and a changed residual.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, insert, select, text, update
from sqlalchemy.orm import Session

from app.core.db import upsert
from app.core.jsonready import json_ready
from app.models import Dataset, Detection, Pose, Residual, Review, User
from app.services.consensus import policy_of
from app.services.detections import BOUNDARY_FRACTION, acceptance_margin, shipped_rule
from app.services.scoring import SCORING
from app.services.summary import FIGURES
from app.services.suspicion import refresh_suspicion
from app.services.versions import current
from kvres_core.geometry.residuals import summarize
from kvres_core.review.scoring import score_tables
from tests.bulk_rows import BulkRows, bulk_dataset
from tests.factories import login, sessions

PASSWORD = "bulk rows password"


def _direct(session: Session, rows: BulkRows, user: User) -> dict[str, Any]:
    dataset = session.get(Dataset, rows.dataset_id)
    assert dataset is not None
    policy = policy_of(session=session, dataset_id=dataset.id)
    verdicts = {
        detection_id: count
        for detection_id, count in session.execute(
            select(Review.detection_id, func.count()).group_by(Review.detection_id)
        )
    }
    mine = set(session.scalars(select(Review.detection_id).where(Review.user_id == user.id)))
    query = (
        select(Detection, Residual)
        .join(Pose, Pose.id == Detection.pose_id)
        .outerjoin(Residual, Residual.detection_id == Detection.id)
        .where(Pose.dataset_id == dataset.id, Detection.model_set_id == rows.model_set_id)
    )
    review = {"queue": 0, "over_spec": 0, "near_boundary": 0, "mine": 0}
    lengths, n, found, accepted = [], 0, 0, 0
    for detection, residual in session.execute(query):
        n += 1
        found += int(detection.ok)
        accepted += int(detection.auto_verdict == "accepted")
        if residual is not None:
            lengths.append(residual.residual_mm)
        count = verdicts.get(detection.id, 0)
        over = residual is not None and bool(residual.over_spec)
        margin = acceptance_margin(detection.metrics or {}, shipped_rule())
        near = detection.auto_verdict == "rejected" and (
            margin is None or margin >= -BOUNDARY_FRACTION
        )
        wanted = (
            count > 0
            or policy.review_all
            or (policy.review_over_spec and over)
            or (policy.review_near_boundary and near)
        )
        if (
            not wanted
            or detection.consensus.startswith("adjudicated_")
            or count >= policy.required_verdicts
        ):
            continue
        review["queue"] += 1
        review["over_spec"] += int(over)
        review["near_boundary"] += int(near)
        review["mine"] += int(detection.id not in mine)
    return {
        "detections": n,
        "found": found,
        "accepted": accepted,
        "summary": summarize(lengths, spec_mm=dataset.spec_mm),
        "review": review,
    }


def _pair(client: TestClient, rows: BulkRows) -> dict[str, Any]:
    response = client.get("/api/v1/summary")
    assert response.status_code == 200, response.text
    (pair,) = [p for p in response.json()["pairs"] if p["dataset_id"] == rows.dataset_id]
    return dict(pair)


def _agrees(client: TestClient, rows: BulkRows, username: str) -> dict[str, Any]:
    got = _pair(client, rows)
    with sessions(client)() as session:
        user = session.scalars(select(User).where(User.username == username)).one()
        expected = _direct(session, rows, user)
    assert got["review"] == expected["review"]
    assert (got["detections"], got["found"], got["accepted"]) == (
        expected["detections"],
        expected["found"],
        expected["accepted"],
    )
    assert got["summary"]["count"] == expected["summary"]["count"]
    for key in ("mean_mm", "median_mm", "std_mm", "p95_mm", "frac_over_spec"):
        assert got["summary"][key] == pytest.approx(expected["summary"][key], rel=1e-12)
    return got


@pytest.fixture
def seeded(client: TestClient) -> tuple[BulkRows, str]:
    with sessions(client)() as session:
        rows = bulk_dataset(session, detections=500, name="live", seed=3)
        username = session.get(User, rows.reviewer_ids[0]).username  # type: ignore[union-attr]
        if session.get_bind().dialect.name == "postgresql":
            # The bulk rows carry their ids: move the sequences past them for the ORM's rows.
            for table in ("pose", "detection", "residual", "review", "user"):
                session.execute(
                    text(
                        f"SELECT setval(pg_get_serial_sequence('\"{table}\"', 'id'), "
                        f'(SELECT max(id) FROM "{table}"))'
                    )
                )
            session.commit()
    login(client, username, PASSWORD)
    return rows, username


def _queue_ids(client: TestClient, n: int) -> list[int]:
    response = client.get(
        "/api/v1/detections", params={"queue": "true", "mine_unreviewed": "true", "limit": n}
    )
    assert response.status_code == 200, response.text
    return [d["id"] for d in response.json()]


def test_summary_follows_verdicts_undo_and_new_detections(
    client: TestClient, seeded: tuple[BulkRows, str]
) -> None:
    rows, username = seeded
    first = _agrees(client, rows, username)
    assert first["review"]["mine"] > 0 and first["review"]["near_boundary"] > 0

    ids = _queue_ids(client, 3)
    versions = {}
    for detection_id in ids:
        response = client.post(
            f"/api/v1/detections/{detection_id}/reviews", json={"verdict": "not_found"}
        )
        assert response.status_code == 201, response.text
        versions[detection_id] = response.json()["version"]
    after_verdicts = _agrees(client, rows, username)
    assert after_verdicts["review"]["mine"] < first["review"]["mine"]

    undone = client.post(
        f"/api/v1/detections/{ids[0]}/reviews/undo", json={"version": versions[ids[0]]}
    )
    assert undone.status_code == 200, undone.text
    after_undo = _agrees(client, rows, username)
    assert after_undo["review"]["mine"] == after_verdicts["review"]["mine"] + 1

    # A new detection written through the ORM, as the curation and the tests write them.
    with sessions(client)() as session:
        pose = Pose(
            dataset_id=rows.dataset_id,
            pose_key="late",
            sol=5000,
            resolution="full",
            joint_angles_rad=[0.0] * 5,
            measurements=[],
            extra={},
        )
        session.add(pose)
        session.flush()
        detection = Detection(
            pose_id=pose.id,
            model_set_id=rows.model_set_id,
            fiducial="mbcp",
            ok=True,
            reason="",
            metrics={"acceptance_margin": -0.1},
            auto_verdict="rejected",
            detector_config={},
        )
        session.add(detection)
        session.flush()
        session.add(
            Residual(
                detection_id=detection.id,
                vision_m=[0.0, 0.0, 0.0],
                kinematic_m=[0.0, 0.0, 0.0],
                residual_m=[0.0, 0.0, 0.05],
                residual_mm=50.0,
                ray_gap_m=0.0,
                over_spec=True,
            )
        )
        session.commit()
    with_new = _agrees(client, rows, username)
    assert with_new["detections"] == after_undo["detections"] + 1
    assert with_new["review"]["over_spec"] == after_undo["review"]["over_spec"] + 1

    # A detect job's rows: residuals upserted in bulk (the pipeline's store step).
    with sessions(client)() as session:
        longest = session.scalars(
            select(Residual.detection_id).order_by(Residual.residual_mm.desc()).limit(200)
        ).all()
        changed = [
            {
                "detection_id": d,
                "vision_m": [0.0, 0.0, 0.0],
                "kinematic_m": [0.0, 0.0, 0.0],
                "residual_m": [0.0, 0.0, 0.0],
                "residual_mm": 0.5,
                "ray_gap_m": 0.0,
                "over_spec": False,
            }
            for d in longest
        ]
        upsert(
            session,
            Residual,
            changed,
            keys=("detection_id",),
            update=("residual_mm", "over_spec", "residual_m"),
        )
        refresh_suspicion(session=session, detection_ids=longest)
        session.commit()
    redetected = _agrees(client, rows, username)
    assert redetected["summary"]["p95_mm"] < with_new["summary"]["p95_mm"]


def test_versions_rise_with_committed_writes_of_their_kind(
    client: TestClient, seeded: tuple[BulkRows, str]
) -> None:
    rows, _ = seeded
    factory = sessions(client)
    with factory() as session:
        start = current(session)
        unreviewed = select(Detection.id).where(Detection.verdict_count == 0)
        detection_id = session.scalars(unreviewed.limit(1)).one()
    with factory() as session:  # a verdict: reviews only
        session.add(
            Review(detection_id=detection_id, user_id=rows.reviewer_ids[2], verdict="found")
        )
        session.commit()
        after_review = current(session)
    assert after_review.detections == start.detections
    assert after_review.reviews == start.reviews + 1
    with factory() as session:  # rolled back: nothing
        session.execute(update(Detection).values(auto_verdict="accepted"))
        session.rollback()
        assert current(session) == after_review
    with factory() as session:  # the queue's rank alone: nothing kept reads it
        session.execute(update(Detection).values(suspicion_key=0.0))
        session.commit()
        assert current(session) == after_review
    with factory() as session:  # a consensus state: reviews
        session.execute(update(Detection).where(Detection.id == detection_id).values(consensus="x"))
        session.commit()
        after_state = current(session)
    assert after_state.reviews == after_review.reviews + 1
    assert after_state.detections == after_review.detections
    with factory() as session:  # rows inserted into a table in bulk: detections
        session.execute(
            insert(Pose.__table__),
            [
                {
                    "dataset_id": rows.dataset_id,
                    "pose_key": "bulk-late",
                    "sol": 1,
                    "resolution": "full",
                    "joint_angles_rad": [],
                    "measurements": [],
                    "extra": {},
                }
            ],
        )
        session.commit()
        after_bulk = current(session)
    assert after_bulk.detections == after_state.detections + 1
    assert after_bulk.reviews == after_state.reviews


def test_trend_and_scoring_follow_verdicts_and_residuals(
    client: TestClient, seeded: tuple[BulkRows, str]
) -> None:
    rows, _ = seeded
    scoring_path = f"/api/v1/datasets/{rows.dataset_id}/scoring"
    params = {"model_set_id": rows.model_set_id, "dataset_id": rows.dataset_id}

    def fresh(path: str, **query: Any) -> Any:
        """The answer with nothing kept: what the kept figures must equal."""
        FIGURES.clear()
        SCORING.clear()
        response = client.get(path, params=query)
        assert response.status_code == 200, response.text
        return response.json()

    def kept(path: str, **query: Any) -> Any:
        response = client.get(path, params=query)
        assert response.status_code == 200, response.text
        return response.json()

    before = kept(scoring_path, model_set_id=rows.model_set_id)
    trend = kept("/api/v1/trend", **params, max_points=100)
    assert trend["panels"][0]["binned"]
    (detection_id,) = _queue_ids(client, 1)
    response = client.post(f"/api/v1/detections/{detection_id}/reviews", json={"verdict": "found"})
    assert response.status_code == 201, response.text
    after = kept(scoring_path, model_set_id=rows.model_set_id)
    assert after != before
    assert after == fresh(scoring_path, model_set_id=rows.model_set_id)

    with sessions(client)() as session:
        session.execute(
            update(Residual).where(Residual.detection_id == detection_id).values(residual_mm=99.0)
        )
        session.commit()
    moved = kept("/api/v1/trend", **params, max_points=100)
    assert moved != trend
    assert moved == fresh("/api/v1/trend", **params, max_points=100)
    assert max(b["max_mm"] for b in moved["panels"][0]["bins"]) == 99.0


def test_scoring_tables_count_unreviewed_detections_in_aggregate_as_one_record_each(
    client: TestClient, seeded: tuple[BulkRows, str]
) -> None:
    """The report reads only the reviewed detections as records and counts the others per data
    set: its tables must equal those of one record per detection of the pair."""
    rows, _ = seeded
    for detection_id in _queue_ids(client, 3):
        response = client.post(
            f"/api/v1/detections/{detection_id}/reviews", json={"verdict": "not_found"}
        )
        assert response.status_code == 201, response.text
    SCORING.clear()
    response = client.get(
        f"/api/v1/datasets/{rows.dataset_id}/scoring", params={"model_set_id": rows.model_set_id}
    )
    assert response.status_code == 200, response.text
    report = response.json()
    with sessions(client)() as session:
        dataset = session.get(Dataset, rows.dataset_id)
        assert dataset is not None
        verdicts: dict[int, dict[str, str]] = {}
        for detection_id, username, verdict in session.execute(
            select(Review.detection_id, User.username, Review.verdict).join(
                User, User.id == Review.user_id
            )
        ):
            verdicts.setdefault(detection_id, {})[username] = verdict
        every = [
            (data_set or dataset.name, detection_id, auto, verdicts.get(detection_id, {}))
            for detection_id, auto, data_set in session.execute(
                select(Detection.id, Detection.auto_verdict, Pose.data_set)
                .join(Pose, Pose.id == Detection.pose_id)
                .where(
                    Pose.dataset_id == rows.dataset_id, Detection.model_set_id == rows.model_set_id
                )
            )
        ]
    unreviewed = sum(1 for r in every if not r[3])
    assert 0 < unreviewed < len(every)  # both kinds are there to count

    def table(t: Any) -> dict[str, Any]:
        return json.loads(
            json.dumps(
                json_ready(
                    {
                        "rows": [dataclasses.asdict(r) for r in t.rows],
                        "total": dataclasses.asdict(t.total),
                    }
                )
            )
        )

    expected = table(score_tables(every))
    assert {k: report["consensus"][k] for k in ("rows", "total")} == expected
    assert report["consensus"]["total"]["unreviewed"] == unreviewed
    assert len(report["per_reviewer"]) == len(report["reviewers"]) >= 2
    for got in report["per_reviewer"]:
        want = table(score_tables(every, reviewer=got["reviewer"]))
        assert {k: got[k] for k in ("rows", "total")} == want
