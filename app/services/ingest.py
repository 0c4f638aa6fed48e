"""Ingest a folder: a dataset in format v1, a folder of PDS3 products, or of Mars 2020 PDS4
products (:mod:`app.services.ingest_pds4`).

Reading is :func:`read_folder`, a pure function of the path that runs in a job worker and
returns plain data (an "ingest payload"); :func:`store_payload` writes that payload in one
transaction, idempotently (a resumed or repeated ingest updates the same rows). Items the
reader could not read are *problems* (file, line, field, message): they are reported in the
job's log and result, and nothing is written for them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.db import upsert
from app.jobs.base import JobContext, Plan, StoreOutcome
from app.jobs.params import IngestParams, job_params
from app.models import (
    ArmModel,
    CameraModelSet,
    Dataset,
    DatasetModelSet,
    Job,
    Pose,
    Rig,
)
from app.services.ingest_pds4 import arm_entry, pds4_files, read_pds4_folder
from app.services.model_sets import content_digest, model_entry, store_model_set
from kvres_core.arm.kinematics import arm_to_dict, mer_arm
from kvres_core.camera import half_resolution
from kvres_core.detection.fiducials import fiducial_to_json, mbcp
from kvres_core.errors import DatasetError, KVResError
from kvres_core.io.articulation import read_articulation
from kvres_core.io.camera_label import from_pds_label
from kvres_core.io.dataset import Dataset as CoreDataset
from kvres_core.io.dataset import read_dataset
from kvres_core.io.pds import load_label

__all__ = [
    "finish_ingest",
    "plan_ingest",
    "read_folder",
    "read_pds_folder",
    "read_v1_folder",
    "store_ingest",
    "store_payload",
]

_PDS_SUFFIXES = {".lbl", ".img"}
_EYE_INDEX = 23  # MER product ids: ...P1214 L 0M1, the eye letter (L/R)


def _model_source(root: Path, set_name: str, side: str, half: bool) -> str:
    folder = root / "cameras" / set_name / ("half" if half else "")
    found = sorted(folder.glob(f"{side}.cahv*"))
    return str(found[0]) if found else ""


def _problem(file: str, line: int | None, field: str | None, message: str) -> dict[str, Any]:
    return {"file": file, "line": line, "field": field, "message": message}


def read_v1_folder(path: Path, *, max_image_pixels: int | None = None) -> dict[str, Any]:
    """The ingest payload of a dataset folder in format v1 (raises DatasetError if unreadable).

    A pose whose image is larger than the dataset's ``image_size`` or has more than
    ``max_image_pixels`` pixels (default: the reader's limit) is left out with a problem.
    """
    ds: CoreDataset = (
        read_dataset(path)
        if max_image_pixels is None
        else read_dataset(path, max_image_pixels=max_image_pixels)
    )
    model_sets = []
    for name, ms in ds.model_sets.items():
        models = []
        for resolution in ("full", "half"):
            left, right = ms.for_resolution(resolution)
            derived = resolution == "half" and not ms.half_explicit
            for camera, model in (("left", left), ("right", right)):
                source = (
                    "" if derived else _model_source(ds.path, name, camera, resolution == "half")
                )
                models.append(
                    model_entry(
                        model, resolution=resolution, camera=camera, derived=derived, source=source
                    )
                )
        model_sets.append(
            {"name": name, "provenance": f"{ds.path / 'cameras' / name}", "models": models}
        )
    measurements: dict[str, list[dict[str, Any]]] = {}
    for m in ds.measurements:
        measurements.setdefault(m.pose_id, []).append(
            {
                "camera": m.camera,
                "fiducial": m.fiducial,
                "sample": m.sample,
                "line": m.line,
                "score": m.score,
            }
        )
    poses = [
        {
            "pose_key": p.pose_id,
            "sol": p.sol,
            "resolution": p.resolution,
            "joint_angles_rad": [float(q) for q in p.joint_angles],
            "left_image": None if p.left_image is None else str(p.left_image),
            "right_image": None if p.right_image is None else str(p.right_image),
            "lmst_h": p.lmst_h,
            "data_set": p.data_set,
            "temperature_c": p.temperature_c,
            "roll_rad": p.roll_rad,
            "pitch_rad": p.pitch_rad,
            "instrument": p.instrument,
            "measurements": measurements.get(p.pose_id, []),
            "extra": dict(p.extra),
        }
        for p in ds.poses
    ]
    arm = arm_to_dict(ds.arm)
    return {
        "format": "v1",
        "path": str(ds.path),
        "name": ds.meta.name,
        "rig": ds.meta.rig or ds.meta.name,
        "description": ds.meta.description,
        "spec_mm": ds.meta.spec_mm,
        "image_size": list(ds.meta.image_size),
        "fiducials": [fiducial_to_json(f) for f in ds.fiducials],
        "meta_extra": dict(ds.meta.extra),
        "arm": {"name": str(arm.get("name", "arm")), "document": arm, "provenance": "arm.json"},
        "model_sets": model_sets,
        "poses": poses,
        "problems": [_problem(p.file, p.line, p.field, p.message) for p in ds.problems],
    }


def read_pds_folder(path: Path, *, name: str | None = None) -> dict[str, Any]:
    """The ingest payload of a folder of PDS3 products or labels (MER hazcam pairs).

    Products are paired by product id (the same id but for the eye letter); each pair, or
    lone product, is one pose. The camera models are the labels' own (model set ``label``,
    one version per distinct pair of models); joint angles are the encoder values.
    """
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in _PDS_SUFFIXES)
    by_stem: dict[str, Path] = {}
    for f in files:  # prefer a detached label over its product
        if f.stem not in by_stem or f.suffix.lower() == ".lbl":
            by_stem[f.stem] = f
    problems: list[dict[str, Any]] = []
    pairs: dict[str, dict[str, Any]] = {}
    rovers: set[str] = set()
    for stem, file in sorted(by_stem.items()):
        try:
            label = load_label(file)  # parsed once for both readers
            state = read_articulation(label)
            model = from_pds_label(label)
        except KVResError as exc:
            problems.append(_problem(file.name, None, None, str(exc)))
            continue
        product = state.product_id or stem
        eye = product[_EYE_INDEX] if len(product) > _EYE_INDEX else "L"
        camera = "right" if eye == "R" else "left"
        key = product[:_EYE_INDEX] + "_" + product[_EYE_INDEX + 1 :]
        image = file if file.suffix.lower() == ".img" else file.with_suffix(".IMG")
        entry = pairs.setdefault(key, {"states": {}, "models": {}, "images": {}})
        entry["states"][camera] = state
        entry["models"][camera] = model
        entry["images"][camera] = str(image) if image.is_file() else None
        if state.rover:
            rovers.add(state.rover)
    if not pairs:
        raise DatasetError(f"{path}: no readable PDS3 product or label (.LBL, .IMG)")
    rig = sorted(rovers)[0] if rovers else "unknown"
    poses: list[dict[str, Any]] = []
    model_sets: dict[str, dict[str, Any]] = {}
    for key, entry in sorted(pairs.items()):
        states = entry["states"]
        state = states.get("left") or states["right"]
        if state.sol is None:
            problems.append(_problem(key, None, "PLANET_DAY_NUMBER", "missing; pose left out"))
            continue
        models = []
        resolution = "full"
        for camera in ("left", "right"):
            model = entry["models"].get(camera)
            if model is None:
                continue
            resolution = "half" if model.xdim <= 512 else "full"
            models.append(
                model_entry(
                    model, resolution=resolution, camera=camera, derived=False, source=state.source
                )
            )
            if resolution == "full":
                models.append(
                    model_entry(
                        half_resolution(model),
                        resolution="half",
                        camera=camera,
                        derived=True,
                        source="",
                    )
                )
        digest = content_digest(
            sorted((m["resolution"], m["camera"], m["model_text"]) for m in models)
        )
        model_sets.setdefault(
            digest, {"name": "label", "provenance": f"PDS3 labels in {path}", "models": models}
        )
        poses.append(
            {
                "pose_key": key,
                "sol": state.sol,
                "resolution": resolution,
                "joint_angles_rad": list(state.joint_angles_rad),
                "left_image": entry["images"].get("left"),
                "right_image": entry["images"].get("right"),
                "lmst_h": state.ltst_h,
                "data_set": None,
                "temperature_c": None,
                "roll_rad": None if state.attitude_rad is None else state.attitude_rad[0],
                "pitch_rad": None if state.attitude_rad is None else state.attitude_rad[1],
                "instrument": state.instrument,
                "measurements": [],
                "extra": {"label_model_digest": digest, "tool": state.tool or ""},
            }
        )
    tool = next((p["extra"]["tool"] for p in poses if p["extra"]["tool"]), "mb")
    arm_doc = arm_to_dict(mer_arm(rig, tool=tool)) if rig in ("mera", "merb") else {}
    return {
        "format": "pds3",
        "path": str(path.resolve()),
        "name": name or f"{rig}-{path.name}",
        "rig": rig,
        "description": f"PDS3 products of {path.name}",
        "spec_mm": 10.0,
        "image_size": [1024, 1024],
        "fiducials": [fiducial_to_json(mbcp())],
        "meta_extra": {},
        "arm": {
            "name": f"{rig}-nominal",
            "document": arm_doc,
            "provenance": "kvres_core.arm.kinematics",
        },
        "model_sets": list(model_sets.values()),
        "poses": poses,
        "problems": problems,
    }


def read_folder(
    item: dict[str, Any], *, progress: Callable[[int, int], None] | None = None
) -> dict[str, Any]:
    """Job work function: the payload of the folder ``item["path"]`` (v1, PDS3 or PDS4).

    ``item["arm"]``, optional, is the path of an arm.json to use instead of the folder's or
    the shipped one (required to detect in Mars 2020 PDS4 products).
    """
    path = Path(item["path"])
    if not path.is_dir():
        raise DatasetError(f"{path}: not a folder")
    arm_path = item.get("arm")
    if (path / "dataset.json").is_file():
        payload = read_v1_folder(path, max_image_pixels=item.get("max_image_pixels"))
    elif pds4_files(path):
        payload = read_pds4_folder(
            path,
            name=item.get("name"),
            arm_path=arm_path,
            progress=progress,
            sensor=item.get("joint_sensor") or "hall",
        )
    else:
        payload = read_pds_folder(path, name=item.get("name"))
    if arm_path and payload["format"] != "pds4":
        payload["arm"] = arm_entry(arm_path)
    if item.get("name"):
        payload["name"] = item["name"]
    return payload


def _get_or_create_rig(session: Session, name: str) -> Rig:
    rig = session.scalar(select(Rig).where(Rig.name == name))
    if rig is None:
        rig = Rig(name=name)
        session.add(rig)
        session.flush()
    return rig


def _arm_model(session: Session, rig: Rig, arm: dict[str, Any]) -> ArmModel | None:
    if not arm["document"]:
        return None
    digest = content_digest(arm["document"])
    found = session.scalar(
        select(ArmModel).where(ArmModel.rig_id == rig.id, ArmModel.digest == digest)
    )
    if found is None:
        found = ArmModel(
            rig_id=rig.id,
            name=arm["name"],
            digest=digest,
            arm_json=arm["document"],
            provenance=arm["provenance"],
        )
        session.add(found)
        session.flush()
    return found


def _model_set(session: Session, rig: Rig, entry: dict[str, Any]) -> CameraModelSet:
    return store_model_set(
        session=session,
        rig_id=rig.id,
        name=entry["name"],
        models=entry["models"],
        provenance=entry["provenance"],
    )


_POSE_FIELDS: Sequence[str] = (
    "sol",
    "resolution",
    "joint_angles_rad",
    "left_image",
    "right_image",
    "lmst_h",
    "data_set",
    "temperature_c",
    "roll_rad",
    "pitch_rad",
    "instrument",
    "measurements",
    "extra",
)


def store_payload(*, session: Session, payload: dict[str, Any]) -> dict[str, Any]:
    """Write an ingest payload; returns the summary (dataset id, counts, problems).

    Idempotent: the rig, arm model and model sets are found by content, the dataset by name,
    poses by (dataset, pose key), so storing the same payload twice changes nothing.
    """
    rig = _get_or_create_rig(session, payload["rig"])
    arm = _arm_model(session, rig, payload["arm"])
    model_sets = [_model_set(session, rig, entry) for entry in payload["model_sets"]]
    dataset = session.scalar(select(Dataset).where(Dataset.name == payload["name"]))
    if dataset is None:
        dataset = Dataset(
            name=payload["name"],
            rig_id=rig.id,
            source_format=payload["format"],
            source_path=payload["path"],
            image_width=payload["image_size"][0],
            image_height=payload["image_size"][1],
        )
        session.add(dataset)
    dataset.arm_model_id = None if arm is None else arm.id
    dataset.description = payload["description"]
    dataset.spec_mm = payload["spec_mm"]
    dataset.fiducials = payload["fiducials"]
    dataset.meta_extra = payload["meta_extra"]
    session.flush()
    upsert(
        session,
        DatasetModelSet,
        [{"dataset_id": dataset.id, "model_set_id": ms.id} for ms in model_sets],
        keys=("dataset_id", "model_set_id"),
    )
    rows = [{"dataset_id": dataset.id, **pose} for pose in payload["poses"]]
    for start in range(0, len(rows), 500):
        upsert(
            session,
            Pose,
            rows[start : start + 500],
            keys=("dataset_id", "pose_key"),
            update=_POSE_FIELDS,
        )
    return {
        "dataset_id": dataset.id,
        "dataset": dataset.name,
        "format": payload["format"],
        "rig": rig.name,
        "poses": len(rows),
        "model_sets": [{"id": ms.id, "name": ms.name, "version": ms.version} for ms in model_sets],
        "problems": payload["problems"],
    }


def plan_ingest(session: Session, job: Job, context: JobContext) -> Plan:
    """One item, the folder; none when a previous attempt already stored it."""
    if job.result and "dataset_id" in job.result:
        return Plan(items=[], total=1, done=1)
    params = job_params(job, IngestParams)
    item = {
        "path": params.path,
        "name": params.name,
        "arm": params.arm,
        "max_image_pixels": context.max_image_pixels,
    }
    return Plan(items=[item], total=1, log=[f"reading {params.path}"])


def store_ingest(
    session: Session, job: Job, item: dict[str, Any], payload: dict[str, Any], context: JobContext
) -> StoreOutcome:
    """Write the payload; every problem becomes a warning line of the job's log."""
    summary = store_payload(session=session, payload=payload)
    missing = list(payload.get("missing", []))
    job.result = {**summary, "missing": missing} if missing else summary
    lines = [f"problem: {_problem_text(p)}" for p in summary["problems"]]
    lines.extend(f"missing: {m}" for m in missing)
    lines.append(
        f"dataset {summary['dataset']!r} (id {summary['dataset_id']}): {summary['poses']} poses, "
        f"{len(summary['model_sets'])} model sets, {len(summary['problems'])} problems"
    )
    return StoreOutcome(log=lines)


def finish_ingest(session: Session, job: Job, context: JobContext) -> dict[str, Any]:
    """The summary stored with the payload."""
    return dict(job.result or {})


def _problem_text(problem: dict[str, Any]) -> str:
    where = (
        problem["file"] if problem["line"] is None else f"{problem['file']} line {problem['line']}"
    )
    return f"{where}: {problem['message']}"
