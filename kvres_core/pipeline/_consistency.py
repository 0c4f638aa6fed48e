"""The dataset's pass over the poses' results: epipolar departures and the final verdicts.

:func:`process_pose` judges one pose by the per-detection part of the acceptance rule. Once
every pose of a dataset is in, :func:`judge_dataset` measures how far each stereo pair departs
from the epipolar field of the other poses (:mod:`kvres_core.geometry.epipolar`, one field per
resolution, since each resolution has its own camera models), stores it in the pair's and
both cameras' metrics, and applies the rule's thresholds on it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from kvres_core.detection.acceptance import AcceptanceRule
from kvres_core.geometry.epipolar import (
    DEFAULT_MIN_PAIRS,
    DEFAULT_NOISE_PX,
    DEFAULT_WINDOW,
    epipolar_departures,
)
from kvres_core.io.dataset import ModelSet
from kvres_core.pipeline._types import CameraResult, FiducialResult, PoseResult

__all__ = ["judge_dataset"]


def _judged(camera: CameraResult, departure: float, rule: AcceptanceRule) -> CameraResult:
    if camera.metrics is None:  # a measured position: accepted as it is
        return camera
    metrics = replace(camera.metrics, epipolar_departure_px=departure)
    accepted = camera.accepted
    for metric, threshold in rule.batch_thresholds().items():
        value = np.array([getattr(metrics, metric)])
        accepted = accepted and bool(threshold.passes(value)[0])
    return replace(camera, metrics=metrics, accepted=accepted)


def judge_dataset(
    results: Sequence[PoseResult],
    model_set: ModelSet,
    rule: AcceptanceRule,
    *,
    window: int = DEFAULT_WINDOW,
    min_pairs: int = DEFAULT_MIN_PAIRS,
    noise_px: float = DEFAULT_NOISE_PX,
) -> list[PoseResult]:
    """The results with every stereo pair's epipolar departure and the final verdicts.

    Parameters
    ----------
    results : sequence of PoseResult
        One dataset's poses with one model set, judged per detection (:func:`process_pose`).
    model_set : ModelSet
        The model set they were processed with.
    rule : AcceptanceRule
        The full rule; its thresholds on :data:`kvres_core.detection.acceptance.BATCH_METRICS` are
        applied here to the detections that passed the rest.
    window, min_pairs, noise_px
        As for :func:`kvres_core.geometry.epipolar.field_departures`.

    Returns
    -------
    list of PoseResult
        In the order given. A camera's verdict can only go from accepted to rejected here.
    """
    departures: dict[tuple[int, int], float] = {}
    for resolution in sorted({r.resolution for r in results}):
        keys = [
            (k, j)
            for k, r in enumerate(results)
            if r.resolution == resolution
            for j, f in enumerate(r.fiducials)
            if f.ok
        ]
        if not keys:
            continue
        pairs = [results[k].fiducials[j] for k, j in keys]
        left_model, right_model = model_set.for_resolution(resolution)
        values = epipolar_departures(
            left_model,
            right_model,
            np.array([f.left.detected_uv for f in pairs]),
            np.array([f.right.detected_uv for f in pairs]),
            np.array([results[k].sol for k, _ in keys], dtype=np.float64),
            window=window,
            min_pairs=min_pairs,
            noise_px=noise_px,
        )
        departures.update(zip(keys, (float(v) for v in values), strict=True))

    out = []
    for k, result in enumerate(results):
        fiducials: list[FiducialResult] = []
        for j, f in enumerate(result.fiducials):
            departure = departures.get((k, j), math.nan)
            if not f.ok:
                fiducials.append(f)
                continue
            left, right = _judged(f.left, departure, rule), _judged(f.right, departure, rule)
            fiducials.append(
                replace(
                    f,
                    left=left,
                    right=right,
                    accepted=left.accepted and right.accepted,
                    epipolar_departure_px=departure,
                )
            )
        out.append(replace(result, fiducials=tuple(fiducials)))
    return out
