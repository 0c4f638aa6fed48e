"""The refit job (HIPS), the comparison of model sets, and model-set export as JPL files.

A refit takes the curated detections of a dataset with one model set, exactly the selection
an export holds (:func:`app.services.curated.curated_selection`), inside a data window (sols,
data-set tags, resolution), refits both cameras with :func:`kvres_core.hips.refit_camera_models`
and stores the result as a new version of a
camera model set, with provenance (data window, subset, weights, loss, job, date), linked to
the dataset. Its result carries the selection's manifest and names the latest export of the
same selection (``export_job_id``, same ``selection_sha256``) when there is one. It then
queues a detect job with the new set, so that its residuals join the trend and the comparison
(the verdicts of poses already judged carry over to it).

:func:`compare_sets` judges model sets on the same curated 5D data (the accepted detections
of one set): the statistics of each standard window and the trend panels, side by side.
:func:`model_set_zip` is a model set as JPL text files (full and half resolution) with its
provenance.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Sequence
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.errors import AppError
from app.core.jsonready import json_ready
from app.jobs.base import JobContext, Plan, StoreOutcome
from app.models import CameraModelSet, Dataset, DatasetModelSet, Job, Pose, User
from app.services.audit import record_event
from app.services.curated import Selection, curated_selection
from app.services.hips_refit import refit_pair
from app.services.jobs import create_job
from app.services.model_sets import (
    core_model_set,
    link_model_set,
    made_model_entries,
    model_set_from_texts,
    model_texts,
    store_model_set,
)
from kvres_core.camera import CameraParametrisation, format_model
from kvres_core.hips.compare import compare_model_sets, evaluate_model_set, standard_windows, trend
from kvres_core.hips.correspondences import Correspondences
from kvres_core.io.dataset import ModelSet

__all__ = [
    "DEFAULT_REFIT_PARAMS",
    "accepted_correspondences",
    "compare_sets",
    "finish_refit",
    "model_set_zip",
    "plan_refit",
    "run_refit",
    "start_refit",
    "store_refit",
]

#: The refit options a caller leaves out (the defaults of ``kvres refit`` and the API).
DEFAULT_REFIT_PARAMS: dict[str, Any] = {
    "subset": "pose+intrinsics",
    "weights": "unity",
    "loss": "linear",
    "name": "hips",
    "sol_min": None,
    "sol_max": None,
    "data_sets": None,
    "resolution": None,
    "target_m": None,
}


# --- the data ----------------------------------------------------------------------------------


def accepted_correspondences(
    *,
    session: Session,
    dataset: Dataset,
    model_set: CameraModelSet,
    sol_min: int | None = None,
    sol_max: int | None = None,
    data_sets: Sequence[str] | None = None,
    resolution: str | None = None,
    selection: Selection | None = None,
) -> Correspondences:
    """The curated detections (with both image positions) of a data window, as 5D data."""
    tags = {
        key: tag
        for key, tag in session.execute(
            select(Pose.pose_key, Pose.data_set).where(Pose.dataset_id == dataset.id)
        )
    }
    if selection is None:
        selection = curated_selection(session=session, dataset=dataset, model_set=model_set)
    rows = [
        r
        for r in selection.rows
        if r["right_sample"] is not None
        and r["kinematic_x_m"] is not None
        and (sol_min is None or r["sol"] >= sol_min)
        and (sol_max is None or r["sol"] <= sol_max)
        and (resolution is None or r["resolution"] == resolution)
        and (data_sets is None or (tags.get(r["pose_id"]) or "") in data_sets)
    ]
    n = len(rows)
    return Correspondences(
        pose_id=np.asarray([r["pose_id"] for r in rows], dtype=np.str_),
        fiducial=np.asarray([r["fiducial"] for r in rows], dtype=np.str_),
        sol=np.array([r["sol"] for r in rows], dtype=np.int64),
        resolution=np.asarray([r["resolution"] for r in rows], dtype=np.str_),
        points_in_rover=np.array(
            [[r["kinematic_x_m"], r["kinematic_y_m"], r["kinematic_z_m"]] for r in rows]
        ).reshape(n, 3),
        uv_left=np.array([[r["left_sample"], r["left_line"]] for r in rows]).reshape(n, 2),
        uv_right=np.array([[r["right_sample"], r["right_line"]] for r in rows]).reshape(n, 2),
        data_set=np.asarray([tags.get(r["pose_id"]) or "" for r in rows], dtype=np.str_),
    )


def _data_to_item(data: Correspondences) -> dict[str, Any]:
    return {
        "pose_id": data.pose_id.tolist(),
        "fiducial": data.fiducial.tolist(),
        "sol": data.sol.tolist(),
        "resolution": data.resolution.tolist(),
        "points_in_rover": data.points_in_rover.tolist(),
        "uv_left": data.uv_left.tolist(),
        "uv_right": data.uv_right.tolist(),
        "data_set": data.data_set.tolist(),
    }


def _item_to_data(item: dict[str, Any]) -> Correspondences:
    n = len(item["pose_id"])
    return Correspondences(
        pose_id=np.asarray(item["pose_id"], dtype=np.str_),
        fiducial=np.asarray(item["fiducial"], dtype=np.str_),
        sol=np.asarray(item["sol"], dtype=np.int64),
        resolution=np.asarray(item["resolution"], dtype=np.str_),
        points_in_rover=np.asarray(item["points_in_rover"], dtype=np.float64).reshape(n, 3),
        uv_left=np.asarray(item["uv_left"], dtype=np.float64).reshape(n, 2),
        uv_right=np.asarray(item["uv_right"], dtype=np.float64).reshape(n, 2),
        data_set=np.asarray(item["data_set"], dtype=np.str_),
    )


# --- starting a refit ---------------------------------------------------------------------------


def _window(params: dict[str, Any]) -> dict[str, Any]:
    keys = ("sol_min", "sol_max", "data_sets", "resolution")
    return {k: params.get(k) for k in keys}


def start_refit(
    *,
    session: Session,
    user: User,
    dataset: Dataset,
    model_set: CameraModelSet,
    params: dict[str, Any],
    kinds: Sequence[str],
) -> Job:
    """Check the options and the data, then queue a refit job.

    ``params``: ``subset``, ``weights``, ``loss``, ``name``, ``target_m`` and the window
    (``sol_min``, ``sol_max``, ``data_sets``, ``resolution``); what is left out is
    :data:`DEFAULT_REFIT_PARAMS`. Too few accepted detections in the window is a 409
    (``refit_too_few``).
    """
    params = {**DEFAULT_REFIT_PARAMS, **params}
    linked = session.get(DatasetModelSet, (dataset.id, model_set.id))
    if linked is None:
        raise AppError("model_set_not_in_dataset", model_set_id=model_set.id, dataset_id=dataset.id)
    if params["weights"] == "target" and params.get("target_m") is None:
        raise AppError("refit_bad_option", reason="weights 'target' need target_m [x, y, z]")
    data = accepted_correspondences(
        session=session, dataset=dataset, model_set=model_set, **_window(params)
    )
    start = core_model_set(model_set)
    size = CameraParametrisation.from_model(start.left, params["subset"]).size
    need = max(size, size // 2 + 1)
    if len(data) < need:
        raise AppError(
            "refit_too_few",
            count=len(data),
            need=need,
            size=size,
            subset=params["subset"],
        )
    job_params = {"dataset_id": dataset.id, "model_set_id": model_set.id, **params}
    return create_job(session=session, kind="refit", params=job_params, user=user, kinds=kinds)


# --- the job ------------------------------------------------------------------------------------


def _matching_export(session: Session, job: Job, digest: str) -> int | None:
    """The latest succeeded export of the same dataset and model set with this selection."""
    for export in session.scalars(
        select(Job).where(Job.kind == "export", Job.status == "succeeded").order_by(Job.id.desc())
    ):
        same = export.params.get("dataset_id") == job.params.get("dataset_id") and (
            export.params.get("model_set_id") == job.params.get("model_set_id")
        )
        if same and (export.result or {}).get("selection_sha256") == digest:
            return export.id
    return None


def plan_refit(session: Session, job: Job, context: JobContext) -> Plan:
    """One item: the window's accepted detections, read now, and the starting models."""
    if job.result and job.result.get("model_set_id"):
        return Plan(items=[], total=1, done=1)
    dataset = session.get(Dataset, job.params.get("dataset_id"))
    model_set = session.get(CameraModelSet, job.params.get("model_set_id"))
    if dataset is None or model_set is None:
        raise LookupError("the dataset or model set of this refit no longer exists")
    selection = curated_selection(session=session, dataset=dataset, model_set=model_set)
    data = accepted_correspondences(
        session=session,
        dataset=dataset,
        model_set=model_set,
        selection=selection,
        **_window(job.params),
    )
    manifest = {
        **selection.manifest,
        "rows_in_window": len(data),
        "export_job_id": _matching_export(session, job, selection.manifest["selection_sha256"]),
    }
    item = {
        "data": _data_to_item(data),
        "start": {"name": model_set.name, "models": model_texts(model_set)},
        "params": dict(job.params),
        "spec_mm": dataset.spec_mm,
        "provenance": {
            "dataset": dataset.name,
            "rig_id": dataset.rig_id,
            "from_model_set": f"{model_set.name} v{model_set.version}",
            "window": {k: v for k, v in _window(job.params).items() if v is not None},
            "job": job.id,
            "acceptance": selection.manifest["selection_rule"],
            "selection_sha256": selection.manifest["selection_sha256"],
            "export_job_id": manifest["export_job_id"],
        },
        "manifest": manifest,
    }
    return Plan(
        items=[item],
        total=1,
        log=[f"{len(data)} accepted detections of {int(data.poses.size)} poses to refit"],
    )


def run_refit(item: dict[str, Any]) -> dict[str, Any]:
    """Job work function: refit the pair, return the new models' texts and the result."""
    data = _item_to_data(item["data"])
    params = item["params"]
    start = model_set_from_texts(item["start"]["name"], item["start"]["models"])
    result, _ = refit_pair(
        data,
        start,
        subset=params["subset"],
        weights=params["weights"],
        target_m=params.get("target_m"),
        loss=params["loss"],
        name=params["name"],
        provenance=item["provenance"],
        spec_mm=item["spec_mm"],
    )
    out: dict[str, Any] = {"refit": json_ready(result.as_dict())}
    if result.ok and result.model_set is not None:
        texts: dict[str, dict[str, str]] = {}
        for resolution in ("full", "half"):
            left, right = result.model_set.for_resolution(resolution)
            texts[resolution] = {"left": format_model(left), "right": format_model(right)}
        out["models"] = texts
    return out


def store_refit(
    session: Session, job: Job, item: dict[str, Any], result: dict[str, Any], context: JobContext
) -> StoreOutcome:
    """Store the new model set (next version of its name), link it, queue its detect job."""
    refit = result["refit"]
    manifest = item["manifest"]
    if "models" not in result:
        job.result = {"refit": refit, "manifest": manifest}
        return StoreOutcome(log=[f"no model set was made: {refit['reason']}"], failed=True)
    dataset = session.get(Dataset, job.params["dataset_id"])
    if dataset is None:
        raise LookupError("the dataset of this refit no longer exists")
    name = job.params["name"]
    found = store_model_set(
        session=session,
        rig_id=dataset.rig_id,
        name=name,
        provenance=json.dumps(refit["provenance"], sort_keys=True),
        models=made_model_entries(result["models"], source=f"refit job {job.id}"),
    )
    link_model_set(session=session, dataset_id=dataset.id, model_set_id=found.id)
    detect = create_job(
        session=session,
        kind="detect",
        params={"dataset_id": dataset.id, "model_set_id": found.id},
        user=None,
        kinds=("detect",),
    )
    job.result = {
        "model_set_id": found.id,
        "model_set": {"id": found.id, "name": found.name, "version": found.version},
        "detect_job_id": detect.id,
        "refit": refit,
        "manifest": manifest,
        "export_job_id": manifest["export_job_id"],
    }
    creator = session.get(User, job.created_by_id) if job.created_by_id is not None else None
    record_event(
        session=session,
        user=creator,
        action="refit",
        dataset_id=dataset.id,
        detail={
            "job_id": job.id,
            "model_set": job.result["model_set"],
            "rows": manifest["rows_in_window"],
            "selection_sha256": manifest["selection_sha256"],
            "export_job_id": manifest["export_job_id"],
        },
    )
    after = refit["after"].get("mean_mm")
    before = refit["before"].get("mean_mm")
    return StoreOutcome(
        log=[
            f"stored model set {found.name} v{found.version} (id {found.id}); mean residual "
            f"of the fitted data {before} -> {after} mm; queued detect job {detect.id}"
        ]
    )


def finish_refit(session: Session, job: Job, context: JobContext) -> dict[str, Any]:
    return dict(job.result or {})


# --- comparison and export --------------------------------------------------------------------


def compare_sets(
    *,
    session: Session,
    dataset: Dataset,
    data_model_set: CameraModelSet,
    model_sets: Sequence[CameraModelSet],
    sols_per_bin: int = 10,
) -> dict[str, Any]:
    """Statistics per window and model set, and trend panels, on the same curated data.

    The data are the accepted detections of ``data_model_set`` in ``dataset``; every set of
    ``model_sets`` triangulates them (KVRes section 4).
    """
    data = accepted_correspondences(session=session, dataset=dataset, model_set=data_model_set)
    sets = {f"{m.name} v{m.version}": (m, core_model_set(m)) for m in model_sets}
    renamed = [ModelSet(label, *_pair(ms)) for label, (_, ms) in sets.items()]
    windows = standard_windows(data)
    table = compare_model_sets(data, renamed, windows, spec_mm=dataset.spec_mm)
    panels = []
    for label, (row, ms) in sets.items():
        evaluation = evaluate_model_set(data, ms)
        panels.append(
            {
                "model_set": {"id": row.id, "name": row.name, "version": row.version},
                "label": label,
                "bins": trend(data, evaluation, sols_per_bin=sols_per_bin, spec_mm=dataset.spec_mm),
            }
        )
    out: dict[str, Any] = json_ready(
        {
            "dataset_id": dataset.id,
            "data_model_set_id": data_model_set.id,
            "rows": len(data),
            "spec_mm": dataset.spec_mm,
            "windows": list(windows),
            "table": table,
            "panels": panels,
        }
    )
    return out


def _pair(ms: ModelSet) -> tuple[Any, ...]:
    if ms.half_explicit:
        return (ms.left, ms.right, ms.half_left, ms.half_right)
    return (ms.left, ms.right)


def model_set_zip(model_set: CameraModelSet) -> bytes:
    """The set as JPL text files in a zip: ``NAME/left.<class>``, ``NAME/half/...`` and
    ``NAME/provenance.json``."""
    root = f"{model_set.name}-v{model_set.version}"
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for m in sorted(model_set.models, key=lambda m: (m.resolution, m.camera)):
            sub = "" if m.resolution == "full" else "half/"
            archive.writestr(f"{root}/{sub}{m.camera}.{m.model_type.lower()}", m.model_text)
        try:
            provenance: Any = json.loads(model_set.provenance or "{}")
        except json.JSONDecodeError:
            provenance = {"source": model_set.provenance}
        document = {
            "name": model_set.name,
            "version": model_set.version,
            "rig_id": model_set.rig_id,
            "created_at": model_set.created_at.isoformat(),
            "provenance": provenance,
        }
        archive.writestr(f"{root}/provenance.json", json.dumps(document, indent=2) + "\n")
    return buffer.getvalue()
