"""The curated selection: which detections reach an export or a refit, and its manifest.

By default a detection is selected when its consensus is ``agreed_found`` or
``adjudicated_found`` or, where the dataset's review policy lets an automatic acceptance
suffice (the detection is not one the policy says must be reviewed: by default not over the
spec and not rejected near the boundary), when the acceptance rule accepted it and no reviewer
challenged it (every verdict, if any, is ``found``: a ``not_found`` or an ``unsure`` sends it
to the reviewers and the lead instead). It also needs a detected image position.

The export and the refit call the same :func:`curated_selection`, so a refit uses exactly
what an export of the same dataset and model set holds; the manifest's ``selection_sha256``
(the SHA-256 of the selected detection ids) names that selection.

Blind mode: rows made for a ``viewer`` who is a reviewer show others' verdicts (and the
consensus) only on the detections that reviewer judged.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import (
    Adjudication,
    CameraModelSet,
    Dataset,
    Detection,
    Orientation,
    Pose,
    Residual,
    Review,
    User,
    utcnow,
)
from app.services.audit import sees_all
from app.services.consensus import (
    CONSENSUS_STATES,
    Policy,
    policy_of,
    policy_requires,
    recompute_dataset,
    visible_consensus,
)
from app.services.detections import near_boundary, shipped_rule
from kvres_core import __version__

__all__ = [
    "INCLUDED_AS",
    "Selection",
    "curated_selection",
    "orientation_fields",
    "selection_digest",
]

INCLUDED_AS = ("agreed_found", "adjudicated_found", "automatic")


@dataclass(frozen=True)
class Selection:
    """The selected rows (export rows, see :mod:`app.services.export`) and the manifest."""

    rows: list[dict[str, Any]]
    manifest: dict[str, Any] = field(default_factory=dict)


def selection_digest(detection_ids: list[int]) -> str:
    """SHA-256 of the sorted detection ids, as JSON: what names a selection."""
    return hashlib.sha256(json.dumps(sorted(detection_ids)).encode()).hexdigest()


def _included_as(
    detection: Detection, residual: Residual | None, policy: Policy, verdicts: list[str]
) -> str | None:
    if detection.detected_left_sample is None or detection.detected_left_line is None:
        return None
    if detection.consensus in ("agreed_found", "adjudicated_found"):
        return detection.consensus
    near = near_boundary(detection)
    over = bool(residual.over_spec) if residual is not None else False
    if (
        policy.auto_accept_suffices
        and detection.auto_verdict == "accepted"
        and not policy_requires(policy, over_spec=over, near_boundary=near)
        and all(v == "found" for v in verdicts)
        and detection.consensus != "adjudicated_not_found"
    ):
        return "automatic"
    return None


def _reviews(session: Session, ids: list[int]) -> dict[int, list[tuple[int, str, str]]]:
    out: dict[int, list[tuple[int, str, str]]] = defaultdict(list)
    for detection_id, user_id, username, verdict in session.execute(
        select(Review.detection_id, Review.user_id, User.username, Review.verdict)
        .join(User, User.id == Review.user_id)
        .where(Review.detection_id.in_(ids))
        .order_by(Review.id)
    ):
        out[detection_id].append((user_id, username, verdict))
    return out


def _row(
    detection: Detection,
    pose: Pose,
    residual: Residual | None,
    model_set: CameraModelSet,
    *,
    included_as: str,
    consensus: str,
    reviews: list[dict[str, Any]] | None,
) -> dict[str, Any]:
    kinematic = residual.kinematic_m if residual is not None else [None, None, None]
    return {
        "detection_id": detection.id,
        "pose_id": pose.pose_key,
        "sol": pose.sol,
        "resolution": pose.resolution,
        "fiducial": detection.fiducial,
        "kinematic_x_m": kinematic[0],
        "kinematic_y_m": kinematic[1],
        "kinematic_z_m": kinematic[2],
        "left_sample": detection.detected_left_sample,
        "left_line": detection.detected_left_line,
        "right_sample": detection.detected_right_sample,
        "right_line": detection.detected_right_line,
        "residual_mm": None if residual is None else residual.residual_mm,
        "auto_verdict": detection.auto_verdict,
        "consensus": consensus,
        "included_as": included_as,
        "reviews": reviews,
        "model_set": f"{model_set.name} v{model_set.version}",
        "detector_config": detection.detector_config,
        **orientation_fields(detection.orientation),
    }


def orientation_fields(row: Orientation | None) -> dict[str, Any]:
    """The measured plate normal (rover frame) and its residual in degrees, of an observable
    measurement (None otherwise): the export's orientations.csv (spec v1.1)."""
    if row is None or not row.observable or row.normal is None or row.angle_rad is None:
        return {"normal": None, "orientation_deg": None}
    return {"normal": row.normal, "orientation_deg": math.degrees(row.angle_rad)}


def curated_selection(
    *, session: Session, dataset: Dataset, model_set: CameraModelSet, viewer: User | None = None
) -> Selection:
    """The selected detections of a dataset with a model set, and the manifest (module
    docstring); ``viewer`` None sees everything (jobs that expose no verdicts)."""
    recompute_dataset(session=session, dataset_id=dataset.id)
    policy = policy_of(session=session, dataset_id=dataset.id)
    found = list(
        session.execute(
            select(Detection, Pose, Residual)
            .join(Pose, Pose.id == Detection.pose_id)
            .outerjoin(Residual, Residual.detection_id == Detection.id)
            .where(Pose.dataset_id == dataset.id, Detection.model_set_id == model_set.id)
            .order_by(Pose.sol, Pose.pose_key, Detection.fiducial)
        )
    )
    reviews = _reviews(session, [d.id for d, _, _ in found])
    counts = {s: {"included": 0, "excluded": 0} for s in CONSENSUS_STATES}
    included_by: Counter[str] = Counter()
    rows = []
    for detection, pose, residual in found:
        given = reviews.get(detection.id, [])
        how = _included_as(detection, residual, policy, [v for _, _, v in given])
        counts[detection.consensus]["included" if how else "excluded"] += 1
        if how is None:
            continue
        included_by[how] += 1
        judged = viewer is None or any(uid == viewer.id for uid, _, _ in given)
        show = viewer is None or sees_all(viewer) or judged or not given
        rows.append(
            _row(
                detection,
                pose,
                residual,
                model_set,
                included_as=how,
                consensus=detection.consensus
                if viewer is None
                else visible_consensus(detection.consensus, user=viewer, judged=judged),
                reviews=[{"reviewer": n, "verdict": v} for _, n, v in given] if show else None,
            )
        )
    manifest = _manifest(session, dataset, model_set, policy, rows, counts, included_by, reviews)
    return Selection(rows=rows, manifest=manifest)


def _manifest(
    session: Session,
    dataset: Dataset,
    model_set: CameraModelSet,
    policy: Policy,
    rows: list[dict[str, Any]],
    counts: dict[str, dict[str, int]],
    included_by: Counter[str],
    reviews: dict[int, list[tuple[int, str, str]]],
) -> dict[str, Any]:
    ids = [int(r["detection_id"]) for r in rows]
    leads = session.scalars(
        select(User.username)
        .join(Adjudication, Adjudication.user_id == User.id)
        .where(Adjudication.detection_id.in_(list(reviews) or [-1]))
        .distinct()
    )
    rule = shipped_rule()
    return {
        "format": "kvres-export-manifest",
        "version": 1,
        "created_at": utcnow().isoformat(),
        "code_version": __version__,
        "dataset": {"id": dataset.id, "name": dataset.name},
        "model_set": {"id": model_set.id, "name": model_set.name, "version": model_set.version},
        "policy": policy.as_dict(),
        "acceptance_rule": {
            "name": None if rule is None else rule.name,
            "version": None if rule is None else rule.version,
        },
        "selection_rule": "consensus agreed_found or adjudicated_found; or, where the policy "
        "lets automatic acceptance suffice, accepted by the rule and challenged by no reviewer "
        "(no not_found or unsure verdict)",
        "counts": counts,
        "included_by": {k: included_by.get(k, 0) for k in INCLUDED_AS},
        "rows": len(rows),
        "reviewers": sorted({name for given in reviews.values() for _, name, _ in given}),
        "leads": sorted(leads),
        "selection_sha256": selection_digest(ids),
    }
