"""Writing a dataset folder in format v1, deterministically."""

from __future__ import annotations

import csv
import io
import json
import shutil
from collections.abc import Iterable, Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from kvres_core.arm.kinematics import ArmModel, write_arm
from kvres_core.camera import CameraModel, write_model
from kvres_core.detection.fiducials import Fiducial, fiducial_to_json
from kvres_core.io.dataset._types import (
    FORMAT_NAME,
    FORMAT_VERSION,
    MEASUREMENT_COLUMNS,
    MODEL_SUFFIXES,
    OPTIONAL_POSE_COLUMNS,
    Dataset,
    DatasetMeta,
    Measurement,
    ModelSet,
    Pose,
    joint_count,
)

__all__ = ["copy_unknown_files", "write_dataset"]


def _text(value: object) -> str:
    """A CSV cell: '' for None, repr for floats (exact), str otherwise."""
    if value is None:
        return ""
    if isinstance(value, float | np.floating):
        return repr(float(value))
    return str(value)


def _write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[str]]) -> None:
    buffer = io.StringIO(newline="")
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    path.write_text(buffer.getvalue(), encoding="utf-8", newline="")


def _relative_image(root: Path, pose: Pose, column: str) -> str:
    """The poses.csv cell of an image: its path relative to the dataset folder.

    An absolute path must lie inside the folder. A relative path is taken relative to the
    working directory when that puts it inside the folder (``out / "images" / name``), else
    relative to the folder itself (``images/name``).
    """
    image: Path | None = getattr(pose, column)
    if image is None:
        return ""
    if not image.is_absolute() and not image.absolute().is_relative_to(root):
        return image.as_posix()
    try:
        return image.absolute().relative_to(root).as_posix()
    except ValueError:
        raise ValueError(
            f"pose {pose.pose_id!r}: {column} {str(image)!r} is outside the dataset folder; "
            "write or copy it under images/ first"
        ) from None


def _extra_columns(rows: Iterable[Mapping[str, str]], taken: Iterable[str]) -> list[str]:
    """Unknown columns in order of first appearance."""
    used = set(taken)
    out: list[str] = []
    for extra in rows:
        for key in extra:
            if key not in used:
                used.add(key)
                out.append(key)
    return out


def _model_file(folder: Path, side: str, model: CameraModel) -> Path:
    suffix = "." + type(model).__name__.lower()
    if suffix not in MODEL_SUFFIXES:
        raise ValueError(
            f"{side} model must be a CAHV, CAHVOR or CAHVORE, got {type(model).__name__}"
        )
    return folder / f"{side}{suffix}"


def write_dataset(
    path: str | PathLike[str],
    *,
    meta: DatasetMeta,
    fiducials: Sequence[Fiducial],
    arm: ArmModel,
    model_sets: Mapping[str, ModelSet] | Sequence[ModelSet],
    poses: Sequence[Pose],
    measurements: Sequence[Measurement] | None = None,
    truth: Mapping[str, Any] | None = None,
) -> Path:
    """Write a dataset folder in format v1 that :func:`read_dataset` accepts.

    Parameters
    ----------
    path : path-like
        The folder; created when missing. Files of the format are overwritten, others left.
    meta : DatasetMeta
    fiducials : sequence of Fiducial
        At least one, with unique names.
    arm : ArmModel
    model_sets : mapping or sequence of ModelSet
        At least one. Half-resolution models are written only when explicit.
    poses : sequence of Pose
        Unique ids, one angle per arm joint. Image paths are written relative to ``path``:
        an absolute path must lie inside it (write images there with :func:`write_image`).
    measurements : sequence of Measurement, optional
        Written to measurements.csv when given (even empty).
    truth : mapping, optional
        Written to truth.json (simulated datasets only).

    Returns
    -------
    Path
        The dataset folder.

    Notes
    -----
    The output is deterministic: keys and columns in a fixed order (unknown ones after the
    known, in order of first appearance), floats written with ``repr`` so they read back
    identical. Camera-model files are written by :func:`kvres_core.camera.write_model`.
    """
    root = Path(path).absolute()
    sets = list(model_sets.values()) if isinstance(model_sets, Mapping) else list(model_sets)
    n_joints = joint_count(arm)
    _check_inputs(sets, fiducials, poses, n_joints)
    root.mkdir(parents=True, exist_ok=True)

    document: dict[str, Any] = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "name": meta.name,
        "rig": meta.rig,
        "description": meta.description,
        "spec_mm": meta.spec_mm,
        "image_size": list(meta.image_size),
        "fiducials": [fiducial_to_json(f) for f in fiducials],
    }
    document.update({k: v for k, v in meta.extra.items() if k not in document})
    _write_json(root / "dataset.json", document)
    write_arm(arm, root / "arm.json")
    for model_set in sorted(sets, key=lambda s: s.name):
        _write_model_set(root, model_set)
    _write_poses(root, poses, n_joints)
    if measurements is not None:
        _write_measurements(root, measurements)
    if truth is not None:
        _write_json(root / "truth.json", truth)
    return root


def _check_inputs(
    sets: Sequence[ModelSet], fiducials: Sequence[Fiducial], poses: Sequence[Pose], n_joints: int
) -> None:
    if not sets:
        raise ValueError("model_sets must hold at least one ModelSet, got none")
    if len({s.name for s in sets}) != len(sets):
        raise ValueError(f"model_sets must have unique names, got {[s.name for s in sets]!r}")
    if not fiducials or len({f.name for f in fiducials}) != len(fiducials):
        raise ValueError(
            "fiducials must be at least one, with unique names, got "
            f"{[f.name for f in fiducials]!r}"
        )
    ids = [p.pose_id for p in poses]
    if len(set(ids)) != len(ids):
        raise ValueError("poses must have unique pose_id values")
    for pose in poses:
        if pose.joint_angles.shape != (n_joints,):
            raise ValueError(
                f"pose {pose.pose_id!r}: joint_angles must have shape ({n_joints},) for this "
                f"arm, got {pose.joint_angles.shape}"
            )


def _write_model_set(root: Path, model_set: ModelSet) -> None:
    """``cameras/NAME/``: both models, and ``half/`` when the half-resolution ones are explicit."""
    folder = root / "cameras" / model_set.name
    folder.mkdir(parents=True, exist_ok=True)
    pairs = [("left", folder, model_set.left), ("right", folder, model_set.right)]
    if model_set.half_explicit and model_set.half_left and model_set.half_right:
        (folder / "half").mkdir(exist_ok=True)
        pairs += [("left", folder / "half", model_set.half_left)]
        pairs += [("right", folder / "half", model_set.half_right)]
    for side, where, model in pairs:
        write_model(model, _model_file(where, side, model))


def _write_poses(root: Path, poses: Sequence[Pose], n_joints: int) -> None:
    joints = [f"joint{i}" for i in range(1, n_joints + 1)]
    fixed = ["pose_id", "sol", "resolution", *joints, "left_image", "right_image"]
    optional = [c for c in OPTIONAL_POSE_COLUMNS if any(getattr(p, c) is not None for p in poses)]
    extra = _extra_columns((p.extra for p in poses), [*fixed, *optional])
    rows = []
    for pose in poses:
        row = [pose.pose_id, str(pose.sol), pose.resolution]
        row += [_text(float(q)) for q in pose.joint_angles]
        row += [
            _relative_image(root, pose, "left_image"),
            _relative_image(root, pose, "right_image"),
        ]
        row += [_text(getattr(pose, c)) for c in optional]
        row += [pose.extra.get(c, "") for c in extra]
        rows.append(row)
    _write_csv(root / "poses.csv", [*fixed, *optional, *extra], rows)


def _write_measurements(root: Path, measurements: Sequence[Measurement]) -> None:
    columns = list(MEASUREMENT_COLUMNS)
    if any(m.score is not None for m in measurements):
        columns.append("score")
    extra = _extra_columns((m.extra for m in measurements), columns)
    rows = []
    for m in measurements:
        row = [m.pose_id, m.camera, m.fiducial, _text(float(m.sample)), _text(float(m.line))]
        if "score" in columns:
            row.append(_text(m.score))
        rows.append(row + [m.extra.get(c, "") for c in extra])
    _write_csv(root / "measurements.csv", columns + extra, rows)


def _write_json(path: Path, document: Mapping[str, Any]) -> None:
    text = json.dumps(document, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
    path.write_text(text, encoding="utf-8", newline="")


def copy_unknown_files(dataset: Dataset, destination: str | PathLike[str]) -> list[Path]:
    """Copy ``dataset.unknown_files`` into ``destination``, keeping their relative paths.

    Returns the copied files' paths relative to ``destination``.
    """
    target = Path(destination)
    for rel in dataset.unknown_files:
        (target / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(dataset.path / rel, target / rel)
    return list(dataset.unknown_files)
