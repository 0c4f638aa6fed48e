"""The detect job: detect, triangulate and compute residuals for a dataset and a model set.

One work item per pose that has no detection yet with that model set (so a resumed job does
only what is left); each item's outcome is written with upserts keyed by (pose, model set,
fiducial), so an item done twice is still stored once. Verdicts given on another model set's
detection of the same pose and position carry over (:mod:`app.services.carry_over`).
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.core.db import upsert
from app.jobs.base import JobContext, Plan, StoreOutcome
from app.models import (
    ArmModel,
    CameraModelSet,
    Dataset,
    DatasetModelSet,
    Detection,
    Job,
    Orientation,
    Pose,
    Residual,
)
from app.services.carry_over import carry_over_verdicts
from app.services.consistency import judge_epipolar
from app.services.suspicion import refresh_suspicion
from kvres_core.geometry.residuals import summarize

__all__ = ["ORIENTATION_FIELDS", "finish_detect", "plan_detect", "store_detect"]

_DETECTION_FIELDS = (
    "job_id",
    "ok",
    "reason",
    "predicted_left_sample",
    "predicted_left_line",
    "predicted_right_sample",
    "predicted_right_line",
    "detected_left_sample",
    "detected_left_line",
    "detected_right_sample",
    "detected_right_line",
    "score_left",
    "score_right",
    "metrics",
    "auto_verdict",
    "score_map_left_path",
    "score_map_right_path",
    "detector_config",
)
ORIENTATION_FIELDS = (
    "ok",
    "reason",
    "observable",
    "observability",
    "normal",
    "kinematic_normal",
    "angle_rad",
    "azimuth_rad",
    "elevation_rad",
    "stderr_rad",
    "azimuth_stderr_rad",
    "elevation_stderr_rad",
    "view_angle_left_rad",
    "view_angle_right_rad",
    "rms_px",
)
_RESIDUAL_FIELDS = (
    "vision_m",
    "kinematic_m",
    "residual_m",
    "residual_mm",
    "ray_gap_m",
    "image_residual_left_px",
    "image_residual_right_px",
    "over_spec",
)


def _targets(session: Session, job: Job) -> tuple[Dataset, CameraModelSet]:
    dataset = session.get(Dataset, job.params.get("dataset_id"))
    model_set = session.get(CameraModelSet, job.params.get("model_set_id"))
    if dataset is None or model_set is None:
        raise LookupError(
            f"dataset {job.params.get('dataset_id')} or model set "
            f"{job.params.get('model_set_id')} no longer exists"
        )
    return dataset, model_set


def _models(model_set: CameraModelSet) -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = {"full": {}, "half": {}}
    for m in model_set.models:
        out.setdefault(m.resolution, {})[m.camera] = m.model_text
    return out


def plan_detect(session: Session, job: Job, context: JobContext) -> Plan:
    """Every pose of the dataset without a detection with the model set yet."""
    dataset, model_set = _targets(session, job)
    arm = session.get(ArmModel, dataset.arm_model_id) if dataset.arm_model_id else None
    if arm is None:
        raise LookupError(
            f"dataset {dataset.id} ({dataset.name!r}) has no arm model, so nothing can be "
            "predicted or detected; ingest it again with one (kvres ingest FOLDER --arm arm.json)"
        )
    poses = list(
        session.scalars(select(Pose).where(Pose.dataset_id == dataset.id).order_by(Pose.id))
    )
    done_ids = set(
        session.scalars(
            select(Detection.pose_id)
            .join(Pose, Pose.id == Detection.pose_id)
            .where(Pose.dataset_id == dataset.id, Detection.model_set_id == model_set.id)
        )
    )
    models = _models(model_set)
    score_dir = context.data_dir / "score_maps" / f"dataset_{dataset.id}"
    to_worker = context.worker_paths.to_worker
    items = []
    for pose in poses:
        if pose.id in done_ids:
            continue
        request = {
            "pose_id": pose.id,
            "pose_key": pose.pose_key,
            "resolution": pose.resolution,
            "joint_angles_rad": pose.joint_angles_rad,
            "left_image": pose.left_image and to_worker(pose.left_image),
            "right_image": pose.right_image and to_worker(pose.right_image),
            "roll_rad": pose.roll_rad,
            "pitch_rad": pose.pitch_rad,
            "measurements": pose.measurements,
            "arm": arm.arm_json,
            "fiducials": dataset.fiducials,
            "models": models.get(pose.resolution, {}),
            "spec_mm": dataset.spec_mm,
            "score_map_dir": to_worker(str(score_dir.resolve())),
            "score_map_prefix": f"pose{pose.id}_set{model_set.id}",
        }
        items.append({"pose_id": pose.id, "pipeline": context.pipeline, "request": request})
    upsert(
        session,
        DatasetModelSet,
        [{"dataset_id": dataset.id, "model_set_id": model_set.id}],
        keys=("dataset_id", "model_set_id"),
    )
    return Plan(
        items=items,
        total=len(poses),
        done=len(done_ids),
        log=[
            f"dataset {dataset.name!r}, model set {model_set.name!r} v{model_set.version}: "
            f"{len(poses)} poses, {len(done_ids)} already processed"
        ],
    )


def _split(uv: list[float] | None) -> tuple[float | None, float | None]:
    return (None, None) if uv is None else (uv[0], uv[1])


def store_detect(
    session: Session, job: Job, item: dict[str, Any], outcome: dict[str, Any], context: JobContext
) -> StoreOutcome:
    """Upsert the pose's detections and residuals."""
    pose_id = item["pose_id"]
    model_set_id = job.params["model_set_id"]
    if outcome.get("error"):
        reason = f"pose {item['request']['pose_key']}: {outcome['error']}"
        return StoreOutcome(log=[reason], failed=True)
    score_dir = context.data_dir / "score_maps" / f"dataset_{job.params['dataset_id']}"
    rows = []
    for d in outcome["detections"]:
        row: dict[str, Any] = {
            "pose_id": pose_id,
            "model_set_id": model_set_id,
            "fiducial": d["fiducial"],
            "job_id": job.id,
            "ok": bool(d["ok"]),
            "reason": d.get("reason", ""),
            "score_left": d.get("score_left"),
            "score_right": d.get("score_right"),
            "metrics": d.get("metrics", {}),
            "auto_verdict": d.get("auto_verdict"),
            "detector_config": d.get("detector_config", {}),
        }
        for kind in ("predicted", "detected"):
            for side in ("left", "right"):
                sample, line = _split(d.get(f"{kind}_{side}"))
                row[f"{kind}_{side}_sample"] = sample
                row[f"{kind}_{side}_line"] = line
        for side in ("left", "right"):
            name = d.get(f"score_map_{side}")
            path = None if name is None else (score_dir / name).relative_to(context.data_dir)
            row[f"score_map_{side}_path"] = None if path is None else path.as_posix()
        rows.append(row)
    upsert(
        session,
        Detection,
        rows,
        keys=("pose_id", "model_set_id", "fiducial"),
        update=_DETECTION_FIELDS,
    )
    ids = {
        fiducial: detection_id
        for fiducial, detection_id in session.execute(
            select(Detection.fiducial, Detection.id).where(
                Detection.pose_id == pose_id, Detection.model_set_id == model_set_id
            )
        )
    }
    residuals = [
        {"detection_id": ids[d["fiducial"]], **d["residual"]}
        for d in outcome["detections"]
        if d.get("residual") is not None
    ]
    upsert(session, Residual, residuals, keys=("detection_id",), update=_RESIDUAL_FIELDS)
    refresh_suspicion(session=session, detection_ids=ids.values())
    orientations = [
        {"detection_id": ids[d["fiducial"]], **d["orientation"]}
        for d in outcome["detections"]
        if d.get("orientation") is not None
    ]
    upsert(session, Orientation, orientations, keys=("detection_id",), update=ORIENTATION_FIELDS)
    carried = carry_over_verdicts(session=session, detection_ids=list(ids.values()))
    if carried:
        return StoreOutcome(log=[f"pose {item['request']['pose_key']}: verdicts carried over"])
    return StoreOutcome()


def finish_detect(session: Session, job: Job, context: JobContext) -> dict[str, Any]:
    """The epipolar pass over the dataset (:func:`judge_epipolar`), then counts of the
    dataset's detections with the model set, and residual statistics."""
    dataset, model_set = _targets(session, job)
    epipolar = judge_epipolar(session=session, dataset=dataset, model_set=model_set)
    base = (
        select(Detection)
        .join(Pose, Pose.id == Detection.pose_id)
        .where(Pose.dataset_id == dataset.id, Detection.model_set_id == model_set.id)
    )
    detections = session.scalar(select(func.count()).select_from(base.subquery())) or 0
    found = (
        session.scalar(select(func.count()).select_from(base.where(Detection.ok).subquery())) or 0
    )
    residual_mm = list(
        session.scalars(
            select(Residual.residual_mm)
            .join(Detection, Detection.id == Residual.detection_id)
            .join(Pose, Pose.id == Detection.pose_id)
            .where(Pose.dataset_id == dataset.id, Detection.model_set_id == model_set.id)
        )
    )
    result: dict[str, Any] = {
        "dataset_id": dataset.id,
        "model_set_id": model_set.id,
        "detections": detections,
        "found": found,
        "residuals": len(residual_mm),
        "epipolar": epipolar,
    }
    if residual_mm:
        result["summary"] = summarize(residual_mm, spec_mm=dataset.spec_mm)
    return result
