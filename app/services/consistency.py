"""The detect job's last step: epipolar departures over the dataset, and the final verdicts.

Each pose is judged in its worker by the per-detection part of the acceptance rule; once the
dataset's poses are in, :func:`judge_epipolar` measures every stereo pair's departure from the
epipolar field of the other poses (:mod:`kvres_core.geometry.epipolar`, one field per resolution),
stores it as the detection's ``epipolar_departure_px`` metric and sets ``auto_verdict`` from
the whole rule. The verdict is recomputed from the stored per-camera metrics, so running the
step again (a resumed job, more poses) gives the same answer as running it once.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import CameraModelSet, Dataset, Detection, Pose
from app.services.model_sets import core_model_set
from kvres_core.detection.acceptance import BATCH_METRICS, AcceptanceRule
from kvres_core.geometry.epipolar import epipolar_departures
from kvres_core.pipeline import default_rule

__all__ = ["judge_epipolar"]


def _side_accepted(metrics: dict[str, Any], side: str, rule: AcceptanceRule) -> bool:
    """One camera's verdict by ``rule`` from the stored metrics (its own, ``NAME_SIDE``, and
    the pair's, ``NAME``); a side with none of its own is a measured position, accepted as it
    is (as :func:`kvres_core.pipeline.judge_dataset` does)."""
    suffix = f"_{side}"
    if not any(key.endswith(suffix) for key in metrics):
        return True

    def value(name: str) -> float:
        stored = metrics.get(name if name in BATCH_METRICS else name + suffix)
        return math.nan if stored is None else float(stored)

    table = {name: np.array([value(name)]) for name in rule.thresholds}
    table["ok"] = np.array([1.0])
    return bool(rule.accept(table)[0])


def judge_epipolar(
    *,
    session: Session,
    dataset: Dataset,
    model_set: CameraModelSet,
    rule: AcceptanceRule | None = None,
) -> dict[str, int]:
    """Store each found detection's epipolar departure and its verdict by the whole rule.

    Returns
    -------
    dict
        ``pairs`` (detections measured) and ``rejected`` (of those, how many the departure
        alone rejects).
    """
    rule = rule if rule is not None else default_rule()
    per_detection = rule.per_detection()
    models = core_model_set(model_set)
    rows = session.execute(
        select(Detection, Pose.sol, Pose.resolution)
        .join(Pose, Pose.id == Detection.pose_id)
        .where(
            Pose.dataset_id == dataset.id,
            Detection.model_set_id == model_set.id,
            Detection.ok,
        )
        .order_by(Pose.sol, Pose.id, Detection.fiducial)
    ).all()
    pairs = rejected = 0
    for resolution in sorted({res for _, _, res in rows}):
        group = [(d, sol) for d, sol, res in rows if res == resolution]
        left, right = models.for_resolution(resolution)
        uv = {
            side: np.array(
                [
                    [getattr(d, f"detected_{side}_sample"), getattr(d, f"detected_{side}_line")]
                    for d, _ in group
                ],
                dtype=np.float64,
            )
            for side in ("left", "right")
        }
        departures = epipolar_departures(
            left, right, uv["left"], uv["right"], np.array([sol for _, sol in group], float)
        )
        for (detection, _), departure in zip(group, departures, strict=True):
            metrics = dict(detection.metrics)
            metrics["epipolar_departure_px"] = float(departure) if np.isfinite(departure) else None
            before = all(_side_accepted(metrics, s, per_detection) for s in ("left", "right"))
            after = all(_side_accepted(metrics, s, rule) for s in ("left", "right"))
            detection.metrics = metrics
            detection.auto_verdict = "accepted" if after else "rejected"
            pairs += 1
            rejected += int(before and not after)
    session.flush()
    return {"pairs": pairs, "rejected": rejected}
