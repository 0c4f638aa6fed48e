"""Refit on the earlier part of a mission, judge on the later: ``kvres run``'s ``refit``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from kvres_core._checks import finite_or_none
from kvres_core.camera.params import Subset
from kvres_core.geometry.residuals import DEFAULT_SPEC_MM
from kvres_core.hips.compare import evaluate_model_set
from kvres_core.hips.correspondences import Correspondences, Split, default_sol_max, time_split
from kvres_core.hips.pair import RefitResult, refit_camera_models
from kvres_core.io.dataset import ModelSet

__all__ = ["HeldOutRefit", "held_out_refit", "mission_refit"]


@dataclass(frozen=True, eq=False)
class HeldOutRefit:
    """A refit judged on held-out data (see :func:`held_out_refit`).

    ``report`` is the ``refit`` section of report.json (``spec/dataset-v1.md``), or None when
    the refit could not be made (``refit.reason`` says why).
    """

    refit: RefitResult
    split: Split
    test_before: dict[str, Any]
    test_after: dict[str, Any]
    report: dict[str, Any] | None


def held_out_refit(
    data: Correspondences,
    start: ModelSet,
    *,
    split: Split | None = None,
    sol_fraction: float = 0.6,
    new_name: str = "refit",
    min_train_poses: int = 10,
    min_test_poses: int = 1,
    spec_mm: float = DEFAULT_SPEC_MM,
    **refit_options: Any,
) -> HeldOutRefit:
    """Refit on the training rows, report the residual of the test rows before and after.

    By default the split is in time: training poses up to the sol at or below which
    ``sol_fraction`` of the poses lie (:func:`~kvres_core.hips.compare.default_sol_max`), test
    poses after it. ``refit_options`` go to :func:`refit_camera_models`.
    """
    if split is None:
        split = time_split(data, default_sol_max(data, sol_fraction)) if len(data) else None
    if split is None:
        raise ValueError("data has no rows to split")
    train, test = data.select(split.train), data.select(split.test)
    options = dict(refit_options)
    options.setdefault("provenance", {"window": split.description})
    n_train, n_test = int(train.poses.size), int(test.poses.size)
    if n_train < min_train_poses or n_test < min_test_poses:
        reason = (
            f"{n_train} training and {n_test} test poses; at least {min_train_poses} and "
            f"{min_test_poses} needed"
        )
        before = evaluate_model_set(test, start).summary(spec_mm=spec_mm)
        refit = RefitResult(False, reason, None, None, None, dict(options["provenance"]), {})
        return HeldOutRefit(refit, split, before, {}, None)
    refit = refit_camera_models(train, start, name=new_name, spec_mm=spec_mm, **options)
    before = evaluate_model_set(test, start).summary(spec_mm=spec_mm)
    if not refit.ok or refit.model_set is None:
        return HeldOutRefit(refit, split, before, {}, None)
    after = evaluate_model_set(test, refit.model_set).summary(spec_mm=spec_mm)
    train_info: dict[str, Any] = {"poses": n_train}
    if "sol_max" in split.description:
        train_info = {"sol_max": split.description["sol_max"], "poses": n_train}
    report = {
        "from_model_set": start.name,
        "new_model_set": new_name,
        "train": train_info,
        "test": {
            "poses": n_test,
            "mean_mm_before": before["mean_mm"],
            "mean_mm_after": after["mean_mm"],
        },
    }
    return HeldOutRefit(refit, split, before, after, report)


def mission_refit(
    data: Correspondences,
    start: ModelSet,
    *,
    sol_max: int | None = None,
    sol_fraction: float = 0.6,
    subset: Subset = "pose",
    new_name: str = "refit",
    min_train_poses: int = 8,
    min_test_poses: int = 3,
    spec_mm: float = DEFAULT_SPEC_MM,
    **refit_options: Any,
) -> HeldOutRefit:
    """The ``refit`` section of ``kvres run``: refit on the earlier mission, judge the later.

    Parameters
    ----------
    data : Correspondences
        The accepted detections of the primary model set
        (:func:`~kvres_core.hips.compare.correspondences_from_results`), never the truth.
    start : ModelSet
        The primary model set.
    sol_max : int, optional
        Last training sol (the spec's ``train.sol_max``); by default the sol at or below which
        ``sol_fraction`` of the poses lie.
    subset : str
        Free parameters of each camera. ``"pose"`` by default: what changes after a bench
        calibration is where a camera looks (the landing shift, a bracket that settled), and
        six parameters a camera are well determined by the few poses of a short mission.
    min_train_poses, min_test_poses : int
        Fewer poses on either side give no report (``report`` None, ``refit.reason`` why).
    refit_options
        Further options of :func:`~kvres_core.hips.refit_camera_models`.

    Returns
    -------
    HeldOutRefit
        ``report`` is the section, or None when there are too few poses or the fit failed.
    """
    if len(data) == 0:
        refit = RefitResult(False, "no accepted detection to refit", None, None, None, {}, {})
        empty = Split(np.zeros(0, bool), np.zeros(0, bool), {"kind": "time"})
        return HeldOutRefit(refit, empty, {}, {}, None)
    cut = default_sol_max(data, sol_fraction) if sol_max is None else int(sol_max)
    held = held_out_refit(
        data,
        start,
        split=time_split(data, cut),
        subset=subset,
        new_name=new_name,
        min_train_poses=min_train_poses,
        min_test_poses=min_test_poses,
        spec_mm=spec_mm,
        **refit_options,
    )
    if held.report is None:
        return held
    test = held.report["test"]
    for key in ("mean_mm_before", "mean_mm_after"):  # JSON has no NaN
        test[key] = finite_or_none(test[key])
    return held
