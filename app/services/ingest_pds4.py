"""Ingest a folder of Mars 2020 PDS4 products: each ``.xml`` label beside its image.

:func:`read_pds4_folder` makes the same ingest payload as a PDS3 folder
(:func:`app.services.ingest.read_pds_folder`): left and right images are paired by their
product ids (the same id but for the eye letter, the second character: ``FLF_...`` /
``FRF_...``), each pair is a pose, the camera models are the labels' own (model set ``label``),
the joint angles the Hall-sensor readings (:mod:`kvres_core.io.pds4` says why; both readings are
kept in the pose's ``extra``), ``temperature_c`` the camera's temperature, the attitude from the
gravity vector. KVRes ships no arm model for Mars 2020: without ``arm_path`` the dataset has
none, the payload's ``missing`` says so, and detection refuses to run until one is given.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.services.model_sets import content_digest, model_entry
from kvres_core.arm.model import arm_to_dict, read_arm
from kvres_core.camera import CameraModel, half_resolution
from kvres_core.detection.fiducials import fiducial_to_json, mbcp
from kvres_core.errors import DatasetError, KVResError
from kvres_core.io.pds4 import Pds4Label, Sensor, is_pds4_label, read_pds4_label

__all__ = ["NO_ARM_MODEL", "arm_entry", "pds4_files", "read_pds4_folder"]

#: rig name of Mars 2020 products
RIG = "m2020"
NO_ARM_MODEL = (
    "no arm model: KVRes ships none for rig {rig!r}; the poses are stored but cannot be "
    "detected until one is given (kvres ingest FOLDER --arm arm.json, format of spec arm.json)"
)
_ROVER_FRAMES = ("ROVER_NAV_FRAME", "ROVER_FRAME")

Progress = Callable[[int, int], None]


def pds4_files(path: Path) -> list[Path]:
    """The PDS4 labels of a folder, sorted."""
    return sorted(p for p in path.iterdir() if is_pds4_label(p))


def arm_entry(arm_path: str | Path, *, n_joints: int | None = None) -> dict[str, Any]:
    """The payload's ``arm`` from a user's arm.json (checked against the labels' joints)."""
    arm = read_arm(arm_path)
    if n_joints is not None and arm.n_joints != n_joints:
        raise DatasetError(
            f"{arm_path}: the arm model has {arm.n_joints} joints, the labels give "
            f"{n_joints} joint angles"
        )
    return {"name": arm.name, "document": arm_to_dict(arm), "provenance": str(arm_path)}


def _problem(file: str, field: str | None, message: str) -> dict[str, Any]:
    return {"file": file, "line": None, "field": field, "message": message}


def _model_entries(model: CameraModel, camera: str, source: str) -> list[dict[str, Any]]:
    return [
        model_entry(model, resolution="full", camera=camera, derived=False, source=source),
        model_entry(
            half_resolution(model), resolution="half", camera=camera, derived=True, source=""
        ),
    ]


def _pair_key(label: Pds4Label) -> str:
    pid = label.product_id
    return pid[:1] + "_" + pid[2:] if len(pid) > 2 else pid


def _check(label: Pds4Label) -> str | None:
    """Why this label cannot make (half) a pose, or None."""
    if label.camera_model is None:
        return "no geom:Camera_Model_Parameters, expected the image's CAHVORE model"
    frame = label.model_frame or "?"
    if not frame.startswith(_ROVER_FRAMES):
        return f"camera model given in {frame}, expected the rover frame (ROVER_NAV_FRAME)"
    if label.sol is None:
        return "no sol number (msn:start_sol_number)"
    if not label.joint_angles_rad:
        return "no ARM joint angles (geom:Articulation_Device_Parameters of device ARM)"
    if label.eye is None:
        return "neither left nor right (img:Frame/frame_id)"
    return None


def _read_labels(
    files: list[Path], problems: list[dict[str, Any]], progress: Progress | None, sensor: Sensor
) -> dict[str, dict[str, Pds4Label]]:
    pairs: dict[str, dict[str, Pds4Label]] = {}
    for k, file in enumerate(files, start=1):
        try:
            label = read_pds4_label(file, sensor=sensor)
        except KVResError as exc:
            problems.append(_problem(file.name, None, str(exc)))
        else:
            reason = _check(label)
            if reason is not None:
                problems.append(_problem(file.name, None, f"{reason}; image left out"))
            else:
                pairs.setdefault(_pair_key(label), {})[label.eye or "left"] = label
        if progress is not None:
            progress(k, len(files))
    return pairs


def _extra(label: Pds4Label) -> dict[str, str]:
    def text(values: tuple[float, ...]) -> str:
        return " ".join(repr(v) for v in values)

    extra = {
        "joint_sensor": label.sensor,
        "hall_angles_rad": text(label.hall_angles_rad),
        "resolver_angles_rad": text(label.resolver_angles_rad),
        "camera_model_frame": label.model_frame or "",
        "ltst_h": "" if label.ltst_h is None else repr(label.ltst_h),
    }
    for name, value in label.joint_temperatures_c:
        extra["temp_" + name.lower().replace(" ", "_") + "_c"] = repr(value)
    return extra


def _pose(key: str, eyes: dict[str, Pds4Label], digest: str) -> dict[str, Any]:
    label = eyes.get("left") or eyes["right"]
    attitude = label.attitude_rad
    images = {
        eye: (str(Path(lab.source).resolve()) if _image_present(lab) else None)
        for eye, lab in eyes.items()
    }
    return {
        "pose_key": key,
        "sol": label.sol,
        "resolution": "full",
        "joint_angles_rad": list(label.joint_angles_rad),
        "left_image": images.get("left"),
        "right_image": images.get("right"),
        "lmst_h": label.lmst_h,
        "data_set": None,
        "temperature_c": label.camera_temperature_c,
        "roll_rad": None if attitude is None else attitude[0],
        "pitch_rad": None if attitude is None else attitude[1],
        "instrument": label.selected_instrument,
        "measurements": [],
        "extra": {"label_model_digest": digest, **_extra(label)},
    }


def _image_present(label: Pds4Label) -> bool:
    return label.image_file is not None and Path(label.source).with_name(label.image_file).is_file()


def read_pds4_folder(
    path: Path,
    *,
    name: str | None = None,
    arm_path: str | Path | None = None,
    progress: Progress | None = None,
    sensor: Sensor = "hall",
) -> dict[str, Any]:
    """The ingest payload of a folder of Mars 2020 PDS4 labels (module docs).

    A label that cannot be read, or lacks what a pose needs, is a problem of its own file; the
    others go on. ``sensor`` picks the joint angles (``hall`` or ``resolver``; both are kept).
    Raises DatasetError when no label could be read, or ``arm_path`` is bad.
    """
    files = pds4_files(path)
    problems: list[dict[str, Any]] = []
    pairs = _read_labels(files, problems, progress, sensor)
    if not pairs:
        detail = f": {problems[0]['file']}: {problems[0]['message']}" if problems else ""
        raise DatasetError(f"{path}: no usable PDS4 label (.xml){detail}")
    poses: list[dict[str, Any]] = []
    model_sets: dict[str, dict[str, Any]] = {}
    for key, eyes in sorted(pairs.items()):
        if len(eyes) == 1:
            (eye,) = eyes
            problems.append(_problem(key, None, f"only the {eye} image; a one-eyed pose"))
        models = [
            entry
            for eye, label in sorted(eyes.items())
            if label.camera_model is not None
            for entry in _model_entries(label.camera_model, eye, label.source)
        ]
        digest = content_digest(
            sorted((m["resolution"], m["camera"], m["model_text"]) for m in models)
        )
        model_sets.setdefault(
            digest, {"name": "label", "provenance": f"PDS4 labels in {path}", "models": models}
        )
        poses.append(_pose(key, eyes, digest))
    n_joints = len(poses[0]["joint_angles_rad"])
    first = next(iter(next(iter(pairs.values())).values()))
    size = list(first.image_size) if first.image_size is not None else [1024, 1024]
    arm = (
        arm_entry(arm_path, n_joints=n_joints)
        if arm_path is not None
        else {"name": f"{RIG}-none", "document": {}, "provenance": ""}
    )
    return {
        "format": "pds4",
        "path": str(path.resolve()),
        "name": name or f"{RIG}-{path.name}",
        "rig": RIG,
        "description": f"Mars 2020 PDS4 products of {path.name}",
        "spec_mm": 10.0,
        "image_size": size,
        "fiducials": [fiducial_to_json(mbcp())],
        "meta_extra": {},
        "arm": arm,
        "model_sets": list(model_sets.values()),
        "poses": poses,
        "problems": problems,
        "missing": [] if arm["document"] else [NO_ARM_MODEL.format(rig=RIG)],
    }
