"""Export: the cleaned dataset, accepted detections with their 5D data and provenance.

A detection is *accepted* when its reviewers' consensus is ``found``, or, when no reviewer
gave a decisive verdict, when its automatic verdict is ``accepted``. Each exported row holds
the kinematic 3D point (rover frame, metres) and the detected image position in each camera
(pixels), with the model set, the detector configuration and the reviewers' verdicts.

Files, in ``DATA_DIR/exports/job_ID/``: ``detections.csv``, ``detections.json`` and, for a
dataset ingested from a v1 folder, ``dataset/``: a v1 folder whose ``measurements.csv`` holds
the accepted detections (its poses carry no images; the measurements cover them) and, spec
v1.1, ``orientations.csv``: the measured plate normals of those detections where one was
observable, with their orientation residual.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.jobs.base import JobContext, Plan, StoreOutcome
from app.models import (
    CameraModelSet,
    Dataset,
    DatasetModelSet,
    Detection,
    Job,
    Orientation,
    Pose,
    Residual,
    Review,
    User,
)
from app.services.reviews import consensus
from kvres_core.camera import parse_model
from kvres_core.dataset import Measurement, ModelSet, read_dataset, write_dataset
from kvres_core.report import ORIENTATION_COLUMNS

__all__ = [
    "EXPORT_COLUMNS",
    "export_rows",
    "finish_export",
    "plan_export",
    "store_export",
    "write_export",
]

EXPORT_COLUMNS = (
    "pose_id",
    "sol",
    "resolution",
    "fiducial",
    "kinematic_x_m",
    "kinematic_y_m",
    "kinematic_z_m",
    "left_sample",
    "left_line",
    "right_sample",
    "right_line",
    "residual_mm",
    "auto_verdict",
    "consensus",
    "reviews",
    "model_set",
    "detector_config",
)


def export_rows(
    *, session: Session, dataset: Dataset, model_set: CameraModelSet
) -> list[dict[str, Any]]:
    """The accepted detections of a dataset with a model set, as export rows."""
    query = (
        select(Detection, Pose, Residual)
        .join(Pose, Pose.id == Detection.pose_id)
        .outerjoin(Residual, Residual.detection_id == Detection.id)
        .where(Pose.dataset_id == dataset.id, Detection.model_set_id == model_set.id)
        .order_by(Pose.sol, Pose.pose_key, Detection.fiducial)
    )
    rows = []
    for detection, pose, residual in session.execute(query):
        reviews = list(
            session.scalars(
                select(Review).where(Review.detection_id == detection.id).order_by(Review.id)
            )
        )
        verdict = consensus(reviews)
        accepted = verdict == "found" or (verdict is None and detection.auto_verdict == "accepted")
        if not accepted or detection.detected_left_sample is None:
            continue
        names = {
            u.id: u.username
            for u in session.scalars(select(User).where(User.id.in_([r.user_id for r in reviews])))
        }
        kinematic = residual.kinematic_m if residual is not None else [None, None, None]
        rows.append(
            {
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
                "consensus": verdict,
                "reviews": [
                    {"reviewer": names.get(r.user_id), "verdict": r.verdict} for r in reviews
                ],
                "model_set": f"{model_set.name} v{model_set.version}",
                "detector_config": detection.detector_config,
                **_orientation_fields(detection.orientation),
            }
        )
    return rows


def _orientation_fields(row: Orientation | None) -> dict[str, Any]:
    """The measured plate normal (rover frame) and its residual in degrees, of an observable
    measurement (None otherwise): the export's orientations.csv (spec v1.1)."""
    if row is None or not row.observable or row.normal is None or row.angle_rad is None:
        return {"normal": None, "orientation_deg": None}
    return {"normal": row.normal, "orientation_deg": math.degrees(row.angle_rad)}


def _write_orientations(rows: list[dict[str, Any]], path: Path) -> None:
    with path.open("w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(ORIENTATION_COLUMNS)
        for r in rows:
            if r.get("normal") is not None and r.get("orientation_deg") is not None:
                nx, ny, nz = (repr(float(v)) for v in r["normal"])
                writer.writerow(
                    [r["pose_id"], r["fiducial"], nx, ny, nz, repr(r["orientation_deg"])]
                )


def write_export(item: dict[str, Any]) -> dict[str, Any]:
    """Job work function: write the export files of ``item`` (rows, folder, source)."""
    out = Path(item["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = item["rows"]
    with (out / "detections.csv").open("w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(EXPORT_COLUMNS)
        for row in rows:
            values = dict(row)
            values["reviews"] = ";".join(f"{r['reviewer']}:{r['verdict']}" for r in row["reviews"])
            values["detector_config"] = json.dumps(row["detector_config"], sort_keys=True)
            writer.writerow(["" if values[c] is None else values[c] for c in EXPORT_COLUMNS])
    document = {
        "format": "kvres-export",
        "version": 1,
        "provenance": item["provenance"],
        "rows": rows,
    }
    (out / "detections.json").write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
    files = ["detections.csv", "detections.json"]
    if item.get("source_format") == "v1":
        source = read_dataset(item["source_path"])
        keys = {r["pose_id"] for r in rows}
        poses = [
            dataclasses.replace(p, left_image=None, right_image=None)
            for p in source.poses
            if p.pose_id in keys
        ]
        measurements = [
            Measurement(
                pose_id=r["pose_id"],
                camera=camera,
                fiducial=r["fiducial"],
                sample=float(r[f"{camera}_sample"]),
                line=float(r[f"{camera}_line"]),
            )
            for r in rows
            for camera in ("left", "right")
            if r[f"{camera}_sample"] is not None
        ]
        model_sets = dict(source.model_sets)
        for name, texts in item.get("model_sets", {}).items():  # e.g. refits: full resolution
            if name not in model_sets:
                left, right = (parse_model(texts[side]) for side in ("left", "right"))
                model_sets[name] = ModelSet(name, left, right)
        write_dataset(
            out / "dataset",
            meta=source.meta,
            fiducials=source.fiducials,
            arm=source.arm,
            model_sets=model_sets,
            poses=poses,
            measurements=measurements,
        )
        _write_orientations(rows, out / "dataset" / "orientations.csv")
        files.append("dataset/")
    return {"files": files, "rows": len(rows)}


def _stored_model_sets(session: Session, dataset: Dataset) -> dict[str, dict[str, str]]:
    """The full-resolution model texts of the dataset's sets, by ``name`` (the latest
    version) so that sets made here (HIPS refits) join the exported dataset's cameras/."""
    sets = session.scalars(
        select(CameraModelSet)
        .join(DatasetModelSet, DatasetModelSet.model_set_id == CameraModelSet.id)
        .where(DatasetModelSet.dataset_id == dataset.id)
        .order_by(CameraModelSet.version)
    )
    out: dict[str, dict[str, str]] = {}
    for model_set in sets:
        texts = {m.camera: m.model_text for m in model_set.models if m.resolution == "full"}
        if set(texts) == {"left", "right"}:
            out[model_set.name] = texts
    return out


def plan_export(session: Session, job: Job, context: JobContext) -> Plan:
    """One item: the accepted rows, read now, and where to write them."""
    dataset = session.get(Dataset, job.params.get("dataset_id"))
    model_set = session.get(CameraModelSet, job.params.get("model_set_id"))
    if dataset is None or model_set is None:
        raise LookupError("the dataset or model set of this export no longer exists")
    rows = export_rows(session=session, dataset=dataset, model_set=model_set)
    item = {
        "out_dir": str((context.data_dir / "exports" / f"job_{job.id}").resolve()),
        "rows": rows,
        "source_format": dataset.source_format,
        "source_path": dataset.source_path,
        "model_sets": _stored_model_sets(session, dataset),
        "provenance": {
            "dataset": dataset.name,
            "model_set": {"id": model_set.id, "name": model_set.name, "version": model_set.version},
            "acceptance": "reviewers' consensus 'found', else the automatic verdict 'accepted'",
        },
    }
    return Plan(items=[item], total=1, log=[f"{len(rows)} accepted detections to export"])


def store_export(
    session: Session, job: Job, item: dict[str, Any], result: dict[str, Any], context: JobContext
) -> StoreOutcome:
    """Record the files written."""
    job.result = {"folder": f"exports/job_{job.id}", **result}
    return StoreOutcome(log=[f"wrote {', '.join(result['files'])}"])


def finish_export(session: Session, job: Job, context: JobContext) -> dict[str, Any]:
    return dict(job.result or {})
