"""Scoring the detector against the reviewers, per data set (KVRes Tables 1 and 2).

The records are the detections of one dataset and model set: ``(data-set tag, detection id,
automatic verdict, {reviewer: verdict})``; the statistics are :mod:`kvres_core.review.scoring`'s
(consensus and per-reviewer tables, Cohen's kappa per pair, Fleiss' kappa overall with
confidence intervals, the disagreements to adjudicate). Poses without a data-set tag count
under the dataset's name.

The consensus tables count a lead's standing adjudication as the manual verdict of its
detection. Each disagreement carries its consensus state and, for leads and admins, the link
to settle it on the adjudication page.

Blind mode: the per-reviewer verdicts of a disagreement (and their counts) are shown to leads
and admins, and to a reviewer only on the detections they reviewed themselves.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from sqlalchemy import and_, case, exists, func, or_, select
from sqlalchemy.orm import Session

from app.core.jsonready import json_ready
from app.models import Adjudication, Dataset, Detection, Pose, Review, User
from app.services.audit import sees_all
from app.services.judgement import pair_states, pair_verdicts
from app.services.versions import FigureCache, current
from kvres_core.review.scoring import (
    KappaResult,
    ScoreRecord,
    ScoreTable,
    agreement_matrix,
    disagreements,
    score_tables,
)

__all__ = ["SCORING", "score_records", "scoring_report"]

SCORING = FigureCache(maxsize=8)
"""The reports' figures per dataset and model set, and the states per user, by data version."""


def score_records(
    *, session: Session, dataset: Dataset, model_set_id: int
) -> tuple[list[ScoreRecord], dict[int, tuple[str, int]], dict[str, tuple[int, int]]]:
    """The records of the dataset's detections with the model set that someone reviewed or a
    lead adjudicated, each detection's ``(pose key, sol)``, and per data set the others'
    ``(detections, accepted)`` (they count in the tables only as unreviewed: one aggregate
    query instead of a record each)."""
    of_pair = and_(Pose.dataset_id == dataset.id, Detection.model_set_id == model_set_id)
    judged = or_(
        exists().where(Review.detection_id == Detection.id),
        exists().where(Adjudication.detection_id == Detection.id, Adjudication.active),
    )
    rows = list(
        session.execute(
            select(Detection.id, Detection.auto_verdict, Pose.data_set, Pose.pose_key, Pose.sol)
            .join(Pose, Pose.id == Detection.pose_id)
            .where(of_pair, judged)
            .order_by(Pose.sol, Detection.id)
        )
    )
    verdicts = pair_verdicts(session=session, dataset_id=dataset.id, model_set_id=model_set_id)
    records = [
        ScoreRecord(data_set or dataset.name, detection_id, auto, verdicts.get(detection_id, {}))
        for detection_id, auto, data_set, _, _ in rows
    ]
    accepted = func.sum(case((Detection.auto_verdict == "accepted", 1), else_=0))
    others: dict[str, tuple[int, int]] = {}
    for data_set, n, n_accepted in session.execute(
        select(Pose.data_set, func.count(), accepted)
        .join(Pose, Pose.id == Detection.pose_id)
        .where(of_pair, ~judged)
        .group_by(Pose.data_set)
    ):
        name = data_set or dataset.name
        before = others.get(name, (0, 0))  # an untagged data set and one named as the dataset
        others[name] = (before[0] + int(n), before[1] + int(n_accepted or 0))
    poses = {detection_id: (key, sol) for detection_id, _, _, key, sol in rows}
    return records, poses, others


def _table(table: ScoreTable) -> dict[str, Any]:
    return {
        "reviewer": table.reviewer,
        "rows": [json_ready(dataclasses.asdict(r)) for r in table.rows],
        "total": json_ready(dataclasses.asdict(table.total)),
    }


def _kappa(result: KappaResult) -> dict[str, Any]:
    return dict(json_ready(dataclasses.asdict(result)))


def _figures(session: Session, dataset: Dataset, model_set_id: int) -> dict[str, Any]:
    """What the report shows whoever asks: the tables, the agreement, the disagreements."""
    records, poses, others = score_records(
        session=session, dataset=dataset, model_set_id=model_set_id
    )
    reviewers = sorted({name for r in records for name in r.verdicts})
    truth = _adjudicated(session, dataset.id, model_set_id)
    agreement = None
    if len(reviewers) >= 2:
        matrix = agreement_matrix(records, n_boot=500)
        agreement = {
            "reviewers": list(matrix.reviewers),
            "pairs": [
                {"a": a, "b": b, **_kappa(result)} for (a, b), result in matrix.pairs.items()
            ],
            "overall": _kappa(matrix.overall),
        }
    listed = disagreements(records)
    return {
        "adjudicated": len(truth),
        "consensus": _table(score_tables(records, truth=truth, unreviewed=others)),
        "reviewers": reviewers,
        "per_reviewer": [
            _table(score_tables(records, reviewer=name, unreviewed=others)) for name in reviewers
        ],
        "agreement": agreement,
        "disagreements": listed,
        "poses": {int(d.pose_id): poses[int(d.pose_id)] for d in listed},  # type: ignore[call-overload]
    }


def scoring_report(
    *, session: Session, dataset: Dataset, model_set_id: int, user: User
) -> dict[str, Any]:
    """Tables 1 and 2 by consensus and per reviewer, agreement, and the disagreements.

    The figures and the states of the disagreements are kept (:data:`SCORING`) under the data
    versions read first (:mod:`app.services.versions`): computed again after any write of
    detections or reviews, the states also per user.

    Returns
    -------
    dict
        ``consensus`` (a table: ``rows`` per data set and ``total``), ``reviewers`` (names),
        ``per_reviewer`` (one table each), ``agreement`` (``pairs``: Cohen's kappa per pair
        with ``low``/``high``; ``overall``: Fleiss' kappa), ``disagreements`` (most contested
        first, with the detection id to open).
    """
    versions = current(session)
    pair = (versions, dataset.id, model_set_id)
    figures = SCORING.get(("figures", *pair), lambda: _figures(session, dataset, model_set_id))
    listed = figures["disagreements"]
    states = (
        SCORING.get(
            ("states", *pair, user.id),
            lambda: _listed_states(session, dataset.id, model_set_id, user, listed),
        )
        if listed
        else {}
    )
    report: dict[str, Any] = {
        "dataset_id": dataset.id,
        "model_set_id": model_set_id,
        "can_adjudicate": sees_all(user),
        "adjudicated": figures["adjudicated"],
        "consensus": figures["consensus"],
        "reviewers": figures["reviewers"],
        "per_reviewer": figures["per_reviewer"],
        "agreement": figures["agreement"],
        "disagreements": [],
    }
    for d in listed:
        detection_id = int(d.pose_id)
        pose_key, sol = figures["poses"][detection_id]
        may_see = sees_all(user) or user.username in d.verdicts
        report["disagreements"].append(
            {
                "detection_id": detection_id,
                "pose_key": pose_key,
                "sol": sol,
                "data_set": d.data_set,
                "auto_verdict": d.auto_verdict,
                "n_found": d.n_found if may_see else None,
                "n_not_found": d.n_not_found if may_see else None,
                "n_unsure": d.n_unsure if may_see else None,
                "consensus": d.consensus if may_see else None,
                "state": states[detection_id],
                "contest": d.contest if may_see else None,
                "verdicts": dict(d.verdicts) if may_see else None,
                "adjudication_url": _adjudication_url(dataset, model_set_id, detection_id)
                if sees_all(user)
                else None,
            }
        )
    return report


def _listed_states(
    session: Session, dataset_id: int, model_set_id: int, user: User, listed: list[Any]
) -> dict[int, str]:
    """The states of the listed disagreements as ``user`` may see them (only theirs kept)."""
    states = pair_states(
        session=session, dataset_id=dataset_id, model_set_id=model_set_id, user=user
    )
    return {int(d.pose_id): states[int(d.pose_id)] for d in listed}


def _adjudicated(session: Session, dataset_id: int, model_set_id: int) -> dict[Any, str]:
    """The standing adjudications of the pair's detections: ``{detection id: verdict}``."""
    rows = session.execute(
        select(Adjudication.detection_id, Adjudication.verdict)
        .join(Detection, Detection.id == Adjudication.detection_id)
        .join(Pose, Pose.id == Detection.pose_id)
        .where(
            Pose.dataset_id == dataset_id,
            Detection.model_set_id == model_set_id,
            Adjudication.active,
        )
    )
    return {detection_id: verdict for detection_id, verdict in rows}


def _adjudication_url(dataset: Dataset, model_set_id: int, detection_id: int) -> str:
    return (
        f"/adjudication?dataset_id={dataset.id}&model_set_id={model_set_id}"
        f"&detection={detection_id}"
    )
