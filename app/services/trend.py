"""Residual trend (KVRes Figs. 5-12): residual length against sol, one panel per model set.

Each panel holds the points of one camera model set (a detection with a residual: its sol,
length in mm, resolution, data-set tag, consensus state as the user may see it, and whether
the acceptance rule rejected it) and their summary: count, mean,
median and share over the spec (:func:`kvres_core.residuals.summarize`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import CameraModelSet, Dataset, Detection, Pose, Residual, Rig, User
from app.services.judgement import review_states
from kvres_core.residuals import DEFAULT_SPEC_MM, summarize

__all__ = ["residual_trend"]


def _number(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def residual_trend(
    *,
    session: Session,
    user: User,
    model_set_ids: Sequence[int],
    rig_id: int | None = None,
    dataset_id: int | None = None,
    resolution: str | None = None,
    data_set: str | None = None,
    sol_min: int | None = None,
    sol_max: int | None = None,
) -> dict[str, Any]:
    """The panels of the trend plot (module docstring), in the order of ``model_set_ids``.

    Returns
    -------
    dict
        ``spec_mm`` and ``panels``: a list of ``{"model_set": {id, name, version, rig_id},
        "points": [{detection_id, pose_id, pose_key, sol, residual_mm, resolution, data_set,
        state, auto_rejected}], "summary": {count, mean_mm, median_mm, frac_over_spec, ...}}``.
    """
    spec_mm = DEFAULT_SPEC_MM
    if dataset_id is not None:
        dataset = session.get(Dataset, dataset_id)
        spec_mm = dataset.spec_mm if dataset is not None else spec_mm
    panels = []
    for model_set_id in model_set_ids:
        model_set = session.get(CameraModelSet, model_set_id)
        if model_set is None:
            continue
        query = (
            select(Detection.id, Pose, Residual.residual_mm, Detection.auto_verdict)
            .join(Pose, Pose.id == Detection.pose_id)
            .join(Residual, Residual.detection_id == Detection.id)
            .where(Detection.model_set_id == model_set_id)
        )
        if rig_id is not None or dataset_id is None:
            query = query.join(Dataset, Dataset.id == Pose.dataset_id)
        if rig_id is not None:
            query = query.where(Dataset.rig_id == rig_id)
        if dataset_id is not None:
            query = query.where(Pose.dataset_id == dataset_id)
        if resolution is not None:
            query = query.where(Pose.resolution == resolution)
        if data_set is not None:
            query = query.where(Pose.data_set == data_set)
        if sol_min is not None:
            query = query.where(Pose.sol >= sol_min)
        if sol_max is not None:
            query = query.where(Pose.sol <= sol_max)
        rows = list(session.execute(query.order_by(Pose.sol, Detection.id)))
        states = review_states(session=session, detection_ids=[r[0] for r in rows], user=user)
        points = [
            {
                "detection_id": detection_id,
                "pose_id": pose.id,
                "pose_key": pose.pose_key,
                "sol": pose.sol,
                "residual_mm": residual_mm,
                "resolution": pose.resolution,
                "data_set": pose.data_set,
                "state": states[detection_id],
                "auto_rejected": auto_verdict == "rejected",
            }
            for detection_id, pose, residual_mm, auto_verdict in rows
        ]
        summary = summarize([float(r[2]) for r in rows], spec_mm=spec_mm)
        panels.append(
            {
                "model_set": {
                    "id": model_set.id,
                    "name": model_set.name,
                    "version": model_set.version,
                    "rig_id": model_set.rig_id,
                    "rig": rig.name if (rig := session.get(Rig, model_set.rig_id)) else "",
                },
                "points": points,
                "summary": {
                    k: (_number(v) if isinstance(v, float) else v) for k, v in summary.items()
                },
            }
        )
    return {"spec_mm": spec_mm, "panels": panels}
