"""Stand-in pipelines for the detect job's tests (named by KVRES_PIPELINE)."""

from __future__ import annotations

import math
import time
from typing import Any


def process_pose(request: dict[str, Any]) -> dict[str, Any]:
    """A detection per fiducial, 0.1 s per pose, residual = pose id mm (deterministic)."""
    time.sleep(0.1)
    residual_mm = float(request["pose_id"])
    return {
        "detections": [
            {
                "fiducial": f["name"],
                "ok": True,
                "reason": "",
                "predicted_left": [500.0, 400.0],
                "predicted_right": [480.0, 400.0],
                "detected_left": [501.0, 401.0],
                "detected_right": [481.0, 401.0],
                "score_left": 0.9,
                "score_right": 0.8,
                "metrics": {"peak_score": 0.9},
                "auto_verdict": "accepted",
                "score_map_left": None,
                "score_map_right": None,
                "detector_config": {"detector": "fake"},
                "residual": {
                    "vision_m": [1.0, 0.0, residual_mm / 1e3],
                    "kinematic_m": [1.0, 0.0, 0.0],
                    "residual_m": [0.0, 0.0, residual_mm / 1e3],
                    "residual_mm": residual_mm,
                    "ray_gap_m": 0.001,
                    "image_residual_left_px": [1.0, 1.0],
                    "image_residual_right_px": [1.0, 1.0],
                    "over_spec": residual_mm > 10.0,
                },
                "orientation": _orientation(float(request["pose_id"])),
            }
            for f in request["fiducials"]
        ]
    }


def _orientation(angle_deg: float) -> dict[str, Any]:
    """A measured normal turned ``angle_deg`` (the pose id) from the kinematic -z."""
    a = math.radians(angle_deg)
    return {
        "ok": True,
        "reason": "",
        "observable": True,
        "observability": "",
        "normal": [0.0, math.sin(a), -math.cos(a)],
        "kinematic_normal": [0.0, 0.0, -1.0],
        "angle_rad": a,
        "azimuth_rad": 0.0,
        "elevation_rad": -a,
        "stderr_rad": 0.005,
        "azimuth_stderr_rad": 0.005,
        "elevation_stderr_rad": 0.005,
        "view_angle_left_rad": 0.5,
        "view_angle_right_rad": 0.55,
        "rms_px": 0.1,
    }


def broken(request: dict[str, Any]) -> dict[str, Any]:
    """Fails on every second pose, as a pipeline with a bug would."""
    if request["pose_id"] % 2 == 0:
        raise RuntimeError(f"pose {request['pose_key']} broke the pipeline")
    return process_pose(request)


def bad_data(request: dict[str, Any]) -> dict[str, Any]:
    """Every second pose has data the pipeline refuses (as safe_detect_pose_request reports it)."""
    if request["pose_id"] % 2 == 0:
        return {"error": f"image of pose {request['pose_key']} is unreadable", "detections": []}
    return process_pose(request)
