"""The diagnose job and what the diagnosis page shows and saves.

The job diagnoses one dataset's accepted detections with one model set (a detection is
accepted as for the export: by its reviewers' consensus, else by its automatic verdict), in
one work item: :func:`run_diagnosis` rebuilds the nominal arm, fiducials and cameras from the
stored texts, calls :func:`kvres_core.diagnosis.diagnose.diagnose` (its own seeded train/test
split), and returns the report's ``diagnosis`` section, the
residual structure (residuals against every factor, quiver fields, 3D components; nominal and
extended) and the extended model as texts. The document is written to
``DATA_DIR/diagnoses/job_ID.json``; :func:`store_extended_model` stores the extended model as a
new arm model and/or camera model set of the dataset's rig, selectable wherever a model set is.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.errors import AppError
from app.jobs.base import JobContext, Plan, StoreOutcome
from app.models import (
    ArmModel,
    CameraModelSet,
    Dataset,
    Detection,
    Job,
    Pose,
)
from app.services.export import export_rows
from app.services.model_sets import (
    content_digest,
    link_model_set,
    made_model_entries,
    model_set_from_texts,
    model_texts,
    store_model_set,
)
from app.services.orientation import (
    measured_normal,
    orientation_observation,
    orientation_rows_of,
)
from kvres_core.arm.kinematics import arm_from_dict, arm_to_dict
from kvres_core.camera import CAHV, CAHVOR, CAHVORE, format_model
from kvres_core.detection.fiducials import fiducials_from_json
from kvres_core.diagnosis.diagnose import diagnose
from kvres_core.diagnosis.measurements import Measurements
from kvres_core.diagnosis.results import (
    DatasetDiagnosis,
    diagnosis_section,
    extended_parts,
    structure_data,
)

__all__ = [
    "diagnosis_document",
    "finish_diagnose",
    "plan_diagnose",
    "run_diagnosis",
    "store_diagnose",
    "store_extended_model",
]


def _document_path(data_dir: Path, job_id: int) -> Path:
    return data_dir / "diagnoses" / f"job_{job_id}.json"


def _targets(session: Session, job: Job) -> tuple[Dataset, CameraModelSet, ArmModel]:
    dataset = session.get(Dataset, job.params.get("dataset_id"))
    model_set = session.get(CameraModelSet, job.params.get("model_set_id"))
    if dataset is None or model_set is None:
        raise LookupError(
            f"dataset {job.params.get('dataset_id')} or model set "
            f"{job.params.get('model_set_id')} no longer exists"
        )
    arm = session.get(ArmModel, dataset.arm_model_id) if dataset.arm_model_id else None
    if arm is None:
        raise LookupError(f"dataset {dataset.id} has no arm model")
    return dataset, model_set, arm


def plan_diagnose(session: Session, job: Job, context: JobContext) -> Plan:
    """One item: the accepted detections of the dataset with the model set, and the models."""
    dataset, model_set, arm = _targets(session, job)
    if _document_path(context.data_dir, job.id).is_file():
        return Plan(items=[], total=1, done=1)
    rows = export_rows(session=session, dataset=dataset, model_set=model_set)
    poses = {
        p.pose_key: p for p in session.scalars(select(Pose).where(Pose.dataset_id == dataset.id))
    }
    detection_ids = {
        (d.pose_id, d.fiducial): d.id
        for d in session.scalars(
            select(Detection)
            .join(Pose, Pose.id == Detection.pose_id)
            .where(Pose.dataset_id == dataset.id, Detection.model_set_id == model_set.id)
        )
    }
    measured = []
    for row in rows:
        pose = poses[row["pose_id"]]
        detection_id = detection_ids.get((pose.id, row["fiducial"]))
        measured.append(
            {
                "pose_db_id": pose.id,
                "detection_id": detection_id,
                "orientation_rad": orientation_observation(
                    session=session, detection_id=detection_id
                ),
                "normal": measured_normal(session=session, detection_id=detection_id),
                "pose_key": pose.pose_key,
                "sol": pose.sol,
                "half": pose.resolution == "half",
                "joint_angles_rad": pose.joint_angles_rad,
                "attitude_rad": [pose.roll_rad or 0.0, pose.pitch_rad or 0.0],
                "lmst_h": pose.lmst_h,
                "temperature_c": pose.temperature_c,
                "fiducial": row["fiducial"],
                "uv_left": [row["left_sample"], row["left_line"]],
                "uv_right": [row["right_sample"], row["right_line"]],
            }
        )
    item = {
        "job_id": job.id,
        "dataset_id": dataset.id,
        "model_set": model_set.name,
        "model_set_id": model_set.id,
        "arm": arm.arm_json,
        "fiducials": dataset.fiducials,
        "models": model_texts(model_set),
        "spec_mm": dataset.spec_mm,
        "rows": measured,
    }
    return Plan(
        items=[item],
        total=1,
        log=[
            f"dataset {dataset.name!r}, model set {model_set.name!r} v{model_set.version}: "
            f"{len(measured)} accepted detections to diagnose"
        ],
    )


def _measurements(rows: list[dict[str, Any]]) -> Measurements:
    def column(key: str) -> np.ndarray:
        return np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=np.float64)

    return Measurements(
        np.array([r["joint_angles_rad"] for r in rows], dtype=np.float64),
        column("sol"),
        tuple(r["fiducial"] for r in rows),
        uv_left=np.array([r["uv_left"] for r in rows], dtype=np.float64),
        uv_right=np.array([r["uv_right"] for r in rows], dtype=np.float64),
        half=np.array([r["half"] for r in rows], dtype=bool),
        attitude_rad=np.array([r["attitude_rad"] for r in rows], dtype=np.float64),
        lmst_h=column("lmst_h"),
        temperature_c=column("temperature_c"),
        pose_id=tuple(r["pose_key"] for r in rows),
        normal_in_rover=np.array(
            [[math.nan] * 3 if r.get("normal") is None else r["normal"][:3] for r in rows],
            dtype=np.float64,
        ).reshape(-1, 3),
        normal_stderr_rad=np.array(
            [math.nan if r.get("normal") is None else r["normal"][3] for r in rows],
            dtype=np.float64,
        ),
    )


def run_diagnosis(item: dict[str, Any]) -> dict[str, Any]:
    """Job work function: the diagnosis document of one item (plain data in and out)."""
    arm = arm_from_dict(item["arm"], where="arm model")
    fiducials = fiducials_from_json(item["fiducials"], file="dataset")
    cams = model_set_from_texts(item["model_set"], item["models"])
    rows = item["rows"]
    if len(rows) == 0:
        return {"ok": False, "reason": "no accepted detection to diagnose", "rows": 0}
    meas = _measurements(rows)
    result = diagnose(
        meas, arm=arm, fiducials=fiducials, model_set=cams, spec_mm=float(item["spec_mm"])
    )
    wrapped = DatasetDiagnosis(result, meas, cams, fiducials)
    extended: dict[str, Any] = {"arm": None, "models": None}
    at = wrapped.last_sol
    arm_at, ext = extended_parts(result, at)
    if arm_at is not None:
        extended["arm"] = arm_to_dict(arm_at)
    if ext is not None:
        extended["models"] = {
            res: {
                side: format_model(model, comment="KVRes diagnosis")
                for side in ("left", "right")
                if isinstance(
                    model := ext[side if res == "full" else f"half_{side}"], CAHV | CAHVOR | CAHVORE
                )
            }
            for res in ("full", "half")
        }
    return {
        "ok": True,
        "rows": len(rows),
        "sol": at,
        "pose_db_id": [r["pose_db_id"] for r in rows],
        "detection_id": [r["detection_id"] for r in rows],
        "diagnosis": diagnosis_section(wrapped),
        "structure": structure_data(wrapped, orientation_rad=orientation_rows_of(rows)),
        "extended": extended,
    }


def store_diagnose(
    session: Session, job: Job, item: dict[str, Any], result: dict[str, Any], context: JobContext
) -> StoreOutcome:
    """Write the document to ``DATA_DIR/diagnoses/job_ID.json`` (overwriting is idempotent)."""
    document = {
        **result,
        "dataset_id": item["dataset_id"],
        "model_set_id": item["model_set_id"],
        "model_set": item["model_set"],
    }
    path = _document_path(context.data_dir, job.id)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, allow_nan=False) + "\n", encoding="utf-8")
    findings = (result.get("diagnosis") or {}).get("findings", [])
    names = ", ".join(f["cause"] for f in findings) or "none"
    return StoreOutcome(log=[f"{result.get('rows', 0)} detections diagnosed; findings: {names}"])


def finish_diagnose(session: Session, job: Job, context: JobContext) -> dict[str, Any]:
    """The job's result: where the document is, and its findings."""
    path = _document_path(context.data_dir, job.id)
    document = json.loads(path.read_text(encoding="utf-8"))
    section = document.get("diagnosis") or {}
    return {
        "file": str(path.relative_to(context.data_dir)),
        "ok": document.get("ok", False),
        "reason": document.get("reason", section.get("reason", "")),
        "detections": document.get("rows", 0),
        "findings": section.get("findings", []),
        "baseline": section.get("baseline"),
    }


def diagnosis_document(*, data_dir: Path, job: Job) -> dict[str, Any]:
    """The stored document of a finished diagnose job (404 when there is none)."""
    path = _document_path(data_dir, job.id)
    if job.kind != "diagnose" or not path.is_file():
        raise AppError("not_found", what="diagnosis of job", id=job.id)
    document: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return document


def store_extended_model(
    *, session: Session, data_dir: Path, job: Job, name: str | None = None
) -> dict[str, Any]:
    """Store the extended model of a diagnose job as a new arm model and/or model set.

    The arm model becomes the dataset's arm model; the camera model set (named ``name``, by
    default ``<model set>-diagnosed``, next version) is attached to the dataset, so it can be
    chosen wherever a model set is. Returns ``{"arm_model_id", "model_set_id"}`` (None for
    what the findings do not change).
    """
    document = diagnosis_document(data_dir=data_dir, job=job)
    dataset = session.get(Dataset, document["dataset_id"])
    if dataset is None:
        raise AppError("not_found", what="dataset", id=document["dataset_id"])
    extended = document.get("extended") or {}
    findings = (document.get("diagnosis") or {}).get("findings", [])
    provenance = json.dumps(
        {"diagnose_job": job.id, "from_model_set": document["model_set"], "findings": findings},
        sort_keys=True,
    )
    out: dict[str, Any] = {"arm_model_id": None, "model_set_id": None}
    if extended.get("arm") is not None:
        arm_json = extended["arm"]
        digest = content_digest(arm_json)
        arm = session.scalar(
            select(ArmModel).where(ArmModel.rig_id == dataset.rig_id, ArmModel.digest == digest)
        )
        if arm is None:
            arm = ArmModel(
                rig_id=dataset.rig_id,
                name=f"diagnosed (job {job.id})",
                digest=digest,
                arm_json=arm_json,
                provenance=provenance,
            )
            session.add(arm)
            session.flush()
        dataset.arm_model_id = arm.id
        out["arm_model_id"] = arm.id
    if extended.get("models") is not None:
        set_name = name or f"{document['model_set']}-diagnosed"
        found = store_model_set(
            session=session,
            rig_id=dataset.rig_id,
            name=set_name,
            provenance=provenance,
            models=made_model_entries(extended["models"], source=f"diagnose job {job.id}"),
        )
        link_model_set(session=session, dataset_id=dataset.id, model_set_id=found.id)
        out["model_set_id"] = found.id
    return out
