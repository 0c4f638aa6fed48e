"""The adapter between the detect job and the science: one pose in, its detections out.

:func:`detect_pose_request` is the function the detect job calls in its workers (the job names it
by the ``KVRES_PIPELINE`` setting, ``module:function``, so a test or a later pipeline can
stand in). Requests and outcomes are plain, picklable dictionaries:

request
    ``pose_id``, ``resolution``, ``joint_angles_rad``, ``left_image``, ``right_image``,
    ``roll_rad``, ``pitch_rad``, ``measurements`` (list of {camera, fiducial, sample, line}),
    ``arm`` (arm.json document), ``fiducials`` (dataset.json entries), ``models``
    ({"left": text, "right": text} at the pose's resolution), ``spec_mm``,
    ``score_map_dir`` (absolute folder for score maps), ``score_map_prefix``.
outcome
    ``{"detections": [...]}``, one per fiducial: ``fiducial``, ``ok``, ``reason``,
    ``predicted_left`` / ``predicted_right`` / ``detected_left`` / ``detected_right``
    ([sample, line] or None), ``score_left`` / ``score_right``, ``metrics`` (name → float),
    ``auto_verdict`` (``accepted`` / ``rejected`` / None), ``score_map_left`` /
    ``score_map_right`` (file names of the coarse maps in ``score_map_dir`` or None; the 0.1 px
    map is saved beside each as ``..._fine.npy``), ``detector_config``, and
    ``residual`` (None, or ``vision_m``, ``kinematic_m``, ``residual_m``, ``residual_mm``,
    ``ray_gap_m``, ``image_residual_left_px``, ``image_residual_right_px``, ``over_spec``),
    and ``orientation`` (None, or the measured plate normal and its residual: the columns of
    the ``orientation`` table).

The built-in composition is :func:`kvres_core.pipeline.process_pose`, the same one
``kvres run`` uses: prediction with the arm model (with deflection), detection (or
measurements.csv's positions), triangulation, false-positive metrics, the automatic verdict of
the shipped acceptance rule's per-detection part, and the residual; the detect job's last step
adds the dataset's epipolar check (:mod:`app.services.consistency`). This module only turns
the request into its inputs and its result into the outcome. A pose whose images cannot be
read gives ``{"error": reason, "detections": []}``.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from kvres_core.arm.kinematics import arm_from_dict
from kvres_core.camera import CameraModel, parse_model
from kvres_core.detection.acceptance import BATCH_METRICS
from kvres_core.detection.fiducials import fiducials_from_json
from kvres_core.errors import KVResError
from kvres_core.io.dataset import Measurement, ModelSet, Pose, decode_image
from kvres_core.pipeline import (
    DEFAULT_RULE_NAME,
    CameraResult,
    DetectOptions,
    FiducialResult,
    PoseResult,
    load_image,
    save_score_maps,
)
from kvres_core.pipeline import process_pose as run_pose

__all__ = [
    "DEFAULT_PIPELINE",
    "detect_pose_request",
    "resolve_pipeline",
    "run_pipeline",
    "safe_detect_pose_request",
]

DEFAULT_PIPELINE = "app.services.pipeline:safe_detect_pose_request"

Outcome = dict[str, Any]


def resolve_pipeline(name: str) -> Callable[[dict[str, Any]], Outcome]:
    """The function named ``module:function``."""
    module_name, _, attr = name.partition(":")
    if not module_name or not attr:
        raise ValueError(f"pipeline must be 'module:function', got {name!r}")
    function: Callable[[dict[str, Any]], Outcome] = getattr(
        importlib.import_module(module_name), attr
    )
    return function


def run_pipeline(item: dict[str, Any]) -> Outcome:
    """Job work function: call the pipeline the item names on the item's request."""
    return resolve_pipeline(item["pipeline"])(item["request"])


def _uv(value: Any) -> list[float] | None:
    array = np.asarray(value, dtype=np.float64)
    return [float(array[0]), float(array[1])] if np.all(np.isfinite(array)) else None


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _image_path(text: str | None, urls: dict[Path, str]) -> Path | None:
    """The image's path; an fsspec URL (``s3://...``) is kept in ``urls`` under a stand-in."""
    if not text:
        return None
    if "://" not in text:
        return Path(text)
    stand_in = Path(f"/fsspec-url-{len(urls)}") / Path(text).name
    urls[stand_in] = text
    return stand_in


def _url_loader(urls: dict[Path, str]) -> Callable[[Path], Any]:
    def load(path: Path) -> Any:
        url = urls.get(path)
        if url is None:
            return load_image(path)
        import fsspec  # only where images are fsspec URLs

        with fsspec.open(url, "rb") as source:
            return decode_image(source.read(), name=url)

    return load


def _inputs(
    request: dict[str, Any], urls: dict[Path, str]
) -> tuple[Pose, list[Measurement], ModelSet]:
    pose_id = str(request["pose_id"])
    images = [_image_path(request.get(k), urls) for k in ("left_image", "right_image")]
    pose = Pose(
        pose_id,
        int(request.get("sol") or 0),
        request["resolution"],
        np.asarray(request["joint_angles_rad"], dtype=np.float64),
        left_image=images[0],
        right_image=images[1],
        roll_rad=request.get("roll_rad"),
        pitch_rad=request.get("pitch_rad"),
    )
    measurements = [
        Measurement(
            pose_id,
            m["camera"],
            m["fiducial"],
            float(m["sample"]),
            float(m["line"]),
            None if m.get("score") is None else float(m["score"]),
        )
        for m in request.get("measurements") or []
    ]
    models: dict[str, CameraModel] = {
        side: parse_model(text, where=f"model set {side}")
        for side, text in request["models"].items()
    }
    left, right = models["left"], models["right"]
    # The request carries the models of the pose's resolution: serve them for both.
    return pose, measurements, ModelSet("request", left, right, left, right)


def _camera_entry(entry: dict[str, Any], c: CameraResult, maps: dict[Any, Any], name: str) -> None:
    side = c.camera
    entry[f"predicted_{side}"] = _uv(c.predicted_uv)
    entry[f"detected_{side}"] = _uv(c.detected_uv) if c.ok else None
    entry[f"score_{side}"] = _finite(c.score)
    path = maps.get((name, side))
    entry[f"score_map_{side}"] = None if path is None else path.name
    if c.metrics is not None:
        for metric, value in c.metrics.as_dict().items():
            if metric != "ok" and metric not in BATCH_METRICS:  # the job's last step
                entry["metrics"][f"{metric}_{side}"] = _finite(value)


def _detection(f: FiducialResult, maps: dict[Any, Any], config: dict[str, Any]) -> dict[str, Any]:
    entry: dict[str, Any] = {
        "fiducial": f.fiducial,
        "ok": f.ok,
        "reason": f.reason,
        "metrics": {},
        "auto_verdict": None if not f.ok else ("accepted" if f.accepted else "rejected"),
        "detector_config": config,
        "residual": None,
    }
    for c in (f.left, f.right):
        _camera_entry(entry, c, maps, f.fiducial)
    if f.ok:
        entry["metrics"]["ray_gap_mm"] = 1000.0 * f.ray_gap_m
        entry["residual"] = {
            "vision_m": [float(x) for x in f.vision_in_rover],
            "kinematic_m": [float(x) for x in f.kinematic_in_rover],
            "residual_m": [float(x) for x in f.residual_m],
            "residual_mm": float(f.residual_mm),
            "ray_gap_m": float(f.ray_gap_m),
            "image_residual_left_px": _uv(f.image_residual_left_px),
            "image_residual_right_px": _uv(f.image_residual_right_px),
            "over_spec": bool(f.over_spec),
        }
        entry["orientation"] = _orientation(f)
    return entry


def _orientation(f: FiducialResult) -> dict[str, Any] | None:
    """The measured plate normal and its residual (the ``orientation`` table's row)."""
    p = f.plate_normal
    if p is None:
        return None
    return {
        "ok": p.ok,
        "reason": p.reason,
        "observable": p.observable,
        "observability": p.observability,
        "normal": [float(x) for x in p.normal_in_rover] if p.ok else None,
        "kinematic_normal": [float(x) for x in f.normal_in_rover],
        "angle_rad": _finite(f.orientation_rad),
        "azimuth_rad": _finite(f.orientation_azimuth_rad),
        "elevation_rad": _finite(f.orientation_elevation_rad),
        "stderr_rad": _finite(p.stderr_rad),
        "azimuth_stderr_rad": _finite(p.azimuth_stderr_rad),
        "elevation_stderr_rad": _finite(p.elevation_stderr_rad),
        "view_angle_left_rad": _finite(float(p.view_angle_rad[0])),
        "view_angle_right_rad": _finite(float(p.view_angle_rad[1])),
        "rms_px": _finite(p.rms_px),
    }


def detect_pose_request(request: dict[str, Any]) -> Outcome:
    """Detect every fiducial of one pose in both images, triangulate, judge, residual."""
    urls: dict[Path, str] = {}
    pose, measurements, model_set = _inputs(request, urls)
    result: PoseResult = run_pose(
        pose,
        arm=arm_from_dict(request["arm"]),
        fiducials=fiducials_from_json(request["fiducials"]),
        model_set=model_set,
        measurements=measurements,
        spec_mm=float(request.get("spec_mm", 10.0)),
        image_loader=_url_loader(urls) if urls else load_image,
    )
    if not result.fiducials:
        return {"error": result.reason, "detections": []}
    # The coarse map and the 0.1 px one beside it (``..._fine.npy``): the review page shows both.
    maps = save_score_maps(
        result, request["score_map_dir"], prefix=request["score_map_prefix"], fine=True
    )
    config = {
        **DetectOptions().as_dict(),
        "resolution": pose.resolution,
        "acceptance_rule": DEFAULT_RULE_NAME,
    }
    return {"detections": [_detection(f, maps, config) for f in result.fiducials]}


def safe_detect_pose_request(request: dict[str, Any]) -> Outcome:
    """:func:`detect_pose_request`, with bad data (KVResError) turned into failed detections."""
    try:
        return detect_pose_request(request)
    except KVResError as exc:
        return {"error": str(exc), "detections": []}
