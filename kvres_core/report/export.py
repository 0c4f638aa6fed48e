"""What a batch run writes: the detection table, ``report.json`` and the cleaned export.

The report is the contract of ``spec/dataset-v1.md`` ("The batch report"): other programs read
it, so its keys are fixed. :func:`build_report` assembles it from one function per section
(:func:`poses_section`, :func:`model_sets_section`); later sections (``refit``,
``diagnosis``) are computed by their own functions and passed in ``sections``, in the order
the spec lists them. Values that do not exist (the mean residual of a model set with no
accepted detection) are written as ``null``: JSON has no NaN.

The detection table (:func:`detection_rows`) has one row per pose, fiducial and camera:
predicted and detected positions, scores, false-positive metrics, the automatic verdict and
the reason; ``kvres detect`` writes it as CSV and JSON.

The cleaned export (:func:`write_export`) is a v1 dataset folder whose measurements.csv holds
the accepted detections of one model set: the image positions of each accepted fiducial centre
in both cameras.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import shutil
from collections.abc import Iterable, Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any, Literal

import numpy as np

from kvres_core._checks import finite_or_none
from kvres_core.detection.metrics import METRIC_NAMES
from kvres_core.geometry.residuals import summarize
from kvres_core.io.dataset import (
    DEFAULT_ORIENTATION_SPEC_DEG,
    Dataset,
    Measurement,
    ModelSet,
    Pose,
    copy_unknown_files,
    write_dataset,
)
from kvres_core.pipeline import CameraResult, FiducialResult, PoseResult

__all__ = [
    "DETECTION_COLUMNS",
    "ORIENTATION_COLUMNS",
    "REPORT_FORMAT",
    "REPORT_VERSION",
    "OrientationRow",
    "accepted_measurements",
    "build_report",
    "detection_rows",
    "model_set_summary",
    "model_sets_section",
    "orientation_summary",
    "poses_section",
    "primary_model_set",
    "write_detections",
    "write_export",
    "write_export_dataset",
    "write_orientation_rows",
    "write_orientations",
    "write_report",
]

#: One row of orientations.csv: pose id, fiducial, unit normal (rover frame), residual (deg).
OrientationRow = tuple[str, str, Iterable[float], float]

REPORT_FORMAT = "kvres-report"
REPORT_VERSION = 1
DETECTIONS_FORMAT = "kvres-detections"

DETECTION_COLUMNS: tuple[str, ...] = (
    "pose_id",
    "sol",
    "resolution",
    "model_set",
    "fiducial",
    "camera",
    "source",
    "ok",
    "verdict",
    "stereo_verdict",
    "reason",
    "predicted_sample",
    "predicted_line",
    "detected_sample",
    "detected_line",
    "score",
    *METRIC_NAMES,
    "residual_mm",
    "over_spec",
)
"""Columns of the detection table, in order. ``verdict`` is this camera's automatic verdict
(``accepted``, ``rejected`` or ``failed``), ``stereo_verdict`` the fiducial's (accepted only
when both cameras are); the metrics are those of
:class:`kvres_core.detection.metrics.DetectionMetrics`;
``residual_mm`` is the fiducial's kinematic-vision residual."""


# --- the detection table -------------------------------------------------------------------


def _camera_verdict(camera: CameraResult) -> str:
    if not camera.ok:
        return "failed"
    return "accepted" if camera.accepted else "rejected"


def _row(
    result: PoseResult, fiducial: str, camera: str, f: FiducialResult | None
) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(DETECTION_COLUMNS)
    row.update(
        pose_id=result.pose_id,
        sol=result.sol,
        resolution=result.resolution,
        model_set=result.model_set,
        fiducial=fiducial,
        camera=camera,
        source="none",
        ok=False,
        verdict="failed",
        stereo_verdict="failed",
        reason=result.reason,
        over_spec=False,
    )
    if f is None:
        return row
    c = f.camera(camera)
    reason = c.reason if not c.ok else f.reason
    row.update(
        source=c.source,
        ok=c.ok,
        verdict=_camera_verdict(c),
        stereo_verdict=f.verdict,
        reason=reason,
        predicted_sample=finite_or_none(c.predicted_uv[0]),
        predicted_line=finite_or_none(c.predicted_uv[1]),
        detected_sample=finite_or_none(c.detected_uv[0]),
        detected_line=finite_or_none(c.detected_uv[1]),
        score=finite_or_none(c.score),
        residual_mm=finite_or_none(f.residual_mm),
        over_spec=f.over_spec,
    )
    if c.metrics is not None:
        values = c.metrics.as_dict()
        row.update({name: finite_or_none(values[name]) for name in METRIC_NAMES})
    else:  # a measured position: the pair's own metrics only
        row["ray_gap_mm"] = finite_or_none(1000.0 * f.ray_gap_m)
        row["epipolar_departure_px"] = finite_or_none(f.epipolar_departure_px)
    return row


def detection_rows(
    results: Sequence[PoseResult], fiducial_names: Sequence[str]
) -> list[dict[str, Any]]:
    """The detection table: one row (dict of :data:`DETECTION_COLUMNS`) per pose, fiducial
    and camera. A failed pose gives rows with its reason and no positions."""
    rows = []
    for result in results:
        found = {f.fiducial: f for f in result.fiducials}
        for name in fiducial_names:
            for camera in ("left", "right"):
                rows.append(_row(result, name, camera, found.get(name)))
    return rows


def _csv_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_detections(
    rows: Sequence[Mapping[str, Any]],
    csv_path: str | PathLike[str],
    json_path: str | PathLike[str],
    *,
    dataset: str,
    model_set: str,
) -> None:
    """Write the detection table as CSV (empty cells for missing values) and as JSON
    (``{"format": "kvres-detections", "version": 1, "dataset", "model_set", "detections":
    [rows]}``, null for missing values)."""
    buffer = io.StringIO(newline="")
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(DETECTION_COLUMNS)
    for row in rows:
        writer.writerow([_csv_cell(row.get(c)) for c in DETECTION_COLUMNS])
    Path(csv_path).write_text(buffer.getvalue(), encoding="utf-8", newline="")
    document = {
        "format": DETECTIONS_FORMAT,
        "version": 1,
        "dataset": dataset,
        "model_set": model_set,
        "detections": [dict(row) for row in rows],
    }
    text = json.dumps(document, indent=1, allow_nan=False) + "\n"
    Path(json_path).write_text(text, encoding="utf-8")


# --- report.json -----------------------------------------------------------------------------


def primary_model_set(dataset: Dataset, requested: str | None = None) -> str:
    """The primary model set: ``requested``, else ``atlo`` when present, else the first by
    name. A ``requested`` name the dataset lacks raises KeyError naming the ones it has."""
    if requested is not None:
        if requested not in dataset.model_sets:
            raise KeyError(
                f"model set {requested!r} is not in the dataset; it has "
                f"{sorted(dataset.model_sets)!r}"
            )
        return requested
    if "atlo" in dataset.model_sets:
        return "atlo"
    if not dataset.model_sets:
        raise KeyError("the dataset has no camera model set")
    return sorted(dataset.model_sets)[0]


def poses_section(dataset: Dataset) -> int:
    """``poses``: the number of poses read from the dataset."""
    return len(dataset.poses)


def measured_orientation(f: FiducialResult) -> bool:
    """An accepted detection whose plate normal was measured and is observable."""
    return bool(
        f.accepted
        and f.plate_normal is not None
        and f.plate_normal.observable
        and math.isfinite(f.orientation_rad)
    )


def orientation_summary(
    results: Sequence[PoseResult], *, orientation_spec_deg: float = DEFAULT_ORIENTATION_SPEC_DEG
) -> dict[str, Any] | None:
    """``model_sets.NAME.orientation`` (spec v1.1), or None when no normal was measured.

    Over the accepted detections with an observable measured normal: their number and the
    mean, median and 95th percentile of the orientation residual (degrees), and the share over
    ``orientation_spec_deg``.
    """
    angles = np.degrees(
        [f.orientation_rad for r in results for f in r.fiducials if measured_orientation(f)]
    )
    if angles.size == 0:
        return None
    return {
        "measured": int(angles.size),
        "mean_deg": float(np.mean(angles)),
        "median_deg": float(np.median(angles)),
        "p95_deg": float(np.percentile(angles, 95)),
        "frac_over_spec": float(np.mean(angles > orientation_spec_deg)),
    }


def model_set_summary(
    results: Sequence[PoseResult],
    *,
    spec_mm: float,
    orientation_spec_deg: float = DEFAULT_ORIENTATION_SPEC_DEG,
) -> dict[str, Any]:
    """One entry of ``model_sets``.

    ``detected``: fiducials found in both images and triangulated (one per pose for the
    MBCP); ``accepted``: those the automatic acceptance kept; ``mean_mm``, ``median_mm``,
    ``p95_mm`` and ``frac_over_spec``: of the accepted detections' residuals (null when none);
    ``orientation`` (v1.1, when any normal was measured): :func:`orientation_summary`.
    """
    found = [f for r in results for f in r.fiducials if f.ok]
    accepted = [f.residual_mm for f in found if f.accepted]
    stats = summarize(np.array(accepted, dtype=np.float64), spec_mm=spec_mm)
    out: dict[str, Any] = {
        "detected": len(found),
        "accepted": len(accepted),
        "mean_mm": finite_or_none(stats["mean_mm"]),
        "median_mm": finite_or_none(stats["median_mm"]),
        "p95_mm": finite_or_none(stats["p95_mm"]),
        "frac_over_spec": finite_or_none(stats["frac_over_spec"]),
    }
    orientation = orientation_summary(results, orientation_spec_deg=orientation_spec_deg)
    if orientation is not None:
        out["orientation"] = orientation
    return out


def model_sets_section(
    results_by_set: Mapping[str, Sequence[PoseResult]],
    *,
    spec_mm: float,
    orientation_spec_deg: float = DEFAULT_ORIENTATION_SPEC_DEG,
) -> dict[str, dict[str, Any]]:
    """``model_sets``: :func:`model_set_summary` per model set, by name."""
    return {
        name: model_set_summary(results, spec_mm=spec_mm, orientation_spec_deg=orientation_spec_deg)
        for name, results in sorted(results_by_set.items())
    }


def build_report(
    dataset: Dataset,
    results_by_set: Mapping[str, Sequence[PoseResult]],
    *,
    sections: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The report document of ``kvres run``.

    Parameters
    ----------
    dataset : Dataset
    results_by_set : mapping of str to list of PoseResult
        The pipeline's results with each model set.
    sections : mapping, optional
        Further sections already computed (``refit``, ``diagnosis``), added after
        ``model_sets`` in the given order; JSON-serialisable.
    """
    report: dict[str, Any] = {
        "format": REPORT_FORMAT,
        "version": REPORT_VERSION,
        "dataset": dataset.meta.name,
        "poses": poses_section(dataset),
        "model_sets": model_sets_section(
            results_by_set,
            spec_mm=dataset.meta.spec_mm,
            orientation_spec_deg=dataset.meta.orientation_spec_deg,
        ),
    }
    for name, section in (sections or {}).items():
        if name in report:
            raise ValueError(f"sections must not replace the {name!r} section")
        report[name] = section
    return report


def write_report(report: Mapping[str, Any], path: str | PathLike[str]) -> Path:
    """Write the report as indented JSON (no NaN: missing values must be None)."""
    out = Path(path)
    out.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return out


# --- the cleaned export ----------------------------------------------------------------------


def accepted_measurements(results: Sequence[PoseResult]) -> list[Measurement]:
    """The accepted fiducials' positions in both cameras, as measurements.csv rows."""
    out = []
    for result in results:
        for f in result.fiducials:
            if not f.accepted:
                continue
            for c in (f.left, f.right):
                score = finite_or_none(c.score)
                out.append(
                    Measurement(
                        result.pose_id,
                        c.camera,
                        f.fiducial,
                        float(c.detected_uv[0]),
                        float(c.detected_uv[1]),
                        score,
                    )
                )
    return out


ORIENTATION_COLUMNS: tuple[str, ...] = ("pose_id", "fiducial", "nx", "ny", "nz", "angle_deg")
"""The export's ``orientations.csv`` (spec v1.1)."""


def write_orientation_rows(rows: Iterable[OrientationRow], path: str | PathLike[str]) -> Path:
    """``orientations.csv`` (spec v1.1) of ``rows``: the header, then one line a row with the
    normal's components and the residual in degrees written exactly (``repr``)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(ORIENTATION_COLUMNS)
    for pose_id, fiducial, normal, angle_deg in rows:
        writer.writerow([pose_id, fiducial, *(repr(float(v)) for v in normal), repr(angle_deg)])
    out = Path(path)
    out.write_text(buffer.getvalue(), encoding="utf-8")
    return out


def _orientation_rows(results: Sequence[PoseResult]) -> Iterable[OrientationRow]:
    for result in results:
        for f in result.fiducials:
            if measured_orientation(f) and f.plate_normal is not None:
                normal = f.plate_normal.normal_in_rover
                yield result.pose_id, f.fiducial, normal, math.degrees(f.orientation_rad)


def write_orientations(results: Sequence[PoseResult], path: str | PathLike[str]) -> Path:
    """``orientations.csv``: the measured unit normal (rover frame) and its residual, degrees,
    of every accepted detection with an observable measured normal (header only when none)."""
    return write_orientation_rows(_orientation_rows(results), path)


def write_export_dataset(
    dataset: Dataset,
    path: str | PathLike[str],
    *,
    poses: Sequence[Pose],
    measurements: Sequence[Measurement],
    orientations: Iterable[OrientationRow],
    model_sets: Mapping[str, ModelSet] | None = None,
) -> Path:
    """The cleaned v1 folder of an export: ``dataset``'s metadata, fiducials, arm, model sets
    (``model_sets`` when given) and unknown files (spec: kept on export), with ``poses``,
    ``measurements`` and ``orientations.csv``. Both exports write their folder here: the
    batch one (:func:`write_export`) and the web app's of the curated detections."""
    root = Path(path)
    write_dataset(
        root,
        meta=dataset.meta,
        fiducials=dataset.fiducials,
        arm=dataset.arm,
        model_sets=dataset.model_sets if model_sets is None else model_sets,
        poses=poses,
        measurements=measurements,
    )
    copy_unknown_files(dataset, root)
    write_orientation_rows(orientations, root / "orientations.csv")
    return root


def _place_image(source: Path, target: Path, mode: str) -> Path | None:
    if mode == "none":
        return None
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.exists():
        target.unlink()
    if mode == "link":
        try:
            os.link(source, target)
            return target
        except OSError:
            pass  # another file system, or links not allowed: copy instead
    shutil.copy2(source, target)
    return target


def write_export(
    dataset: Dataset,
    results: Sequence[PoseResult],
    path: str | PathLike[str],
    *,
    images: Literal["link", "copy", "none"] = "link",
) -> Path:
    """Write the cleaned export: a v1 dataset folder of the poses with accepted detections.

    Parameters
    ----------
    dataset : Dataset
        The dataset the results are of; its metadata, fiducials, arm, every model set and
        its unknown files are carried over.
    results : sequence of PoseResult
        The primary model set's results.
    path : path-like
        The export folder; a previous export there (a folder with dataset.json) is replaced.
    images : {"link", "copy", "none"}
        How the poses' images come along: hard links (copies where links are not possible),
        copies, or not at all (poses.csv then leaves the image cells empty, which the
        measurements cover).

    Returns
    -------
    Path
        The export folder. Its measurements.csv holds :func:`accepted_measurements`; its
        poses.csv the poses that have at least one; its orientations.csv (v1.1) the measured
        normals (:func:`write_orientations`).
    """
    if images not in ("link", "copy", "none"):
        raise ValueError(f"images must be 'link', 'copy' or 'none', got {images!r}")
    root = Path(path)
    if (root / "dataset.json").is_file():
        shutil.rmtree(root)
    root.mkdir(parents=True, exist_ok=True)
    measurements = accepted_measurements(results)
    kept = {m.pose_id for m in measurements}
    poses: list[Pose] = []
    for pose in dataset.poses:
        if pose.pose_id not in kept:
            continue
        # The reader keeps image paths inside the dataset folder: mirror them.
        left, right = (
            None
            if source is None
            else _place_image(source, root / source.relative_to(dataset.path), images)
            for source in (pose.left_image, pose.right_image)
        )
        poses.append(dataclasses.replace(pose, left_image=left, right_image=right))
    orientations = _orientation_rows(results)
    write_export_dataset(
        dataset, root, poses=poses, measurements=measurements, orientations=orientations
    )
    return root
