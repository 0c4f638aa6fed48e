"""Export: the cleaned dataset, accepted detections with their 5D data and provenance.

An export holds the curated selection (:mod:`app.services.curated`): by default what the
reviewers agreed was found or a lead adjudicated found, and automatic acceptances where the
review policy lets them suffice and no reviewer rejected them. Each exported row holds
the kinematic 3D point (rover frame, metres) and the detected image position in each camera
(pixels), with the model set, the detector configuration and the reviewers' verdicts.

Files, in ``DATA_DIR/exports/job_ID/``: ``detections.csv``, ``detections.json`` and, for a
dataset ingested from a v1 folder, ``dataset/``: a v1 folder whose ``measurements.csv`` holds
the accepted detections (its poses carry no images; the measurements cover them); and
``manifest.json``: the policy, counts per consensus state (included and excluded), reviewers,
model set, acceptance rule, code version, time and the SHA-256 of every other file. The export
is made as its creator may see it: a reviewer's export hides others' verdicts on detections
that reviewer did not judge; and, spec v1.1,
``dataset/orientations.csv``: the measured plate normals of the exported detections where one
was observable, with their orientation residual.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.jobs.base import JobContext, Plan, StoreOutcome
from app.models import (
    CameraModelSet,
    Dataset,
    DatasetModelSet,
    Job,
    User,
)
from app.services.audit import record_event
from app.services.curated import curated_selection
from kvres_core.camera import parse_model
from kvres_core.io.dataset import Measurement, ModelSet, read_dataset
from kvres_core.report.export import OrientationRow, write_export_dataset

__all__ = [
    "EXPORT_COLUMNS",
    "MANIFEST",
    "export_rows",
    "finish_export",
    "plan_export",
    "store_export",
    "write_export_files",
    "write_manifest",
]

MANIFEST = "manifest.json"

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
    "included_as",
    "reviews",
    "model_set",
    "detector_config",
)


def export_rows(
    *, session: Session, dataset: Dataset, model_set: CameraModelSet, viewer: User | None = None
) -> list[dict[str, Any]]:
    """The curated detections of a dataset with a model set, as export rows
    (:func:`app.services.curated.curated_selection`)."""
    return curated_selection(
        session=session, dataset=dataset, model_set=model_set, viewer=viewer
    ).rows


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_manifest(out: Path, manifest: dict[str, Any]) -> dict[str, Any]:
    """Write ``manifest.json`` beside the files of ``out``, with the SHA-256 of each file."""
    files = sorted(
        p for p in out.rglob("*") if p.is_file() and p.relative_to(out).as_posix() != MANIFEST
    )
    document = {
        **manifest,
        "files": {p.relative_to(out).as_posix(): _sha256(p) for p in files},
    }
    (out / MANIFEST).write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
    return document


def _orientation_rows(rows: list[dict[str, Any]]) -> Iterator[OrientationRow]:
    for r in rows:
        if r.get("normal") is not None and r.get("orientation_deg") is not None:
            yield r["pose_id"], r["fiducial"], r["normal"], r["orientation_deg"]


def write_export_files(item: dict[str, Any]) -> dict[str, Any]:
    """Job work function: write the export files of ``item`` (rows, folder, source)."""
    out = Path(item["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = item["rows"]
    with (out / "detections.csv").open("w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(EXPORT_COLUMNS)
        for row in rows:
            values = dict(row)
            values["reviews"] = (
                "hidden"
                if row["reviews"] is None
                else ";".join(f"{r['reviewer']}:{r['verdict']}" for r in row["reviews"])
            )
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
        write_export_dataset(
            source,
            out / "dataset",
            poses=poses,
            measurements=measurements,
            orientations=_orientation_rows(rows),
            model_sets=model_sets,
        )
        files.append("dataset/")
    write_manifest(out, item["manifest"])
    files.append(MANIFEST)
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
    creator = session.get(User, job.created_by_id) if job.created_by_id is not None else None
    selection = curated_selection(
        session=session, dataset=dataset, model_set=model_set, viewer=creator
    )
    rows = selection.rows
    item = {
        "out_dir": str((context.data_dir / "exports" / f"job_{job.id}").resolve()),
        "rows": rows,
        "source_format": dataset.source_format,
        "source_path": dataset.source_path,
        "model_sets": _stored_model_sets(session, dataset),
        "provenance": {
            "dataset": dataset.name,
            "model_set": {"id": model_set.id, "name": model_set.name, "version": model_set.version},
            "acceptance": selection.manifest["selection_rule"],
        },
        "manifest": {**selection.manifest, "job_id": job.id},
    }
    return Plan(items=[item], total=1, log=[f"{len(rows)} curated detections to export"])


def store_export(
    session: Session, job: Job, item: dict[str, Any], result: dict[str, Any], context: JobContext
) -> StoreOutcome:
    """Record the files written, and the export in the curation history."""
    manifest = item["manifest"]
    job.result = {
        "folder": f"exports/job_{job.id}",
        **result,
        "selection_sha256": manifest["selection_sha256"],
        "counts": manifest["counts"],
        "included_by": manifest["included_by"],
    }
    creator = session.get(User, job.created_by_id) if job.created_by_id is not None else None
    record_event(
        session=session,
        user=creator,
        action="export",
        dataset_id=manifest["dataset"]["id"],
        detail={
            "job_id": job.id,
            "model_set": manifest["model_set"],
            "rows": result["rows"],
            "included_by": manifest["included_by"],
            "selection_sha256": manifest["selection_sha256"],
        },
    )
    return StoreOutcome(log=[f"wrote {', '.join(result['files'])}"])


def finish_export(session: Session, job: Job, context: JobContext) -> dict[str, Any]:
    return dict(job.result or {})
