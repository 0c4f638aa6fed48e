"""The per-pose pipeline: predict, detect, triangulate, verify and measure the residual.

For one pose and one camera model set, :func:`process_pose` places every fiducial with the arm
model (forward kinematics with gravity deflection and the rover's attitude), builds its
directed-edge template in both images (KVRes eqs. 1-2), searches for it (eq. 3), triangulates
the two detections, measures the false-positive metrics (with the ray gap) and gives each
detection the automatic verdict of an acceptance rule, then computes the kinematic-vision
residual. Positions that measurements.csv gives for a (camera, fiducial) are used as they are,
without detection, and count as accepted.

Expected failures are values: a missing or unreadable image, or a plate predicted out of view,
gives a :class:`PoseResult` with ``ok=False`` and a ``reason``; the rest of a batch goes on.
:func:`process_dataset` runs every pose of a dataset through a
:class:`concurrent.futures.Executor` (a process pool by default): each pose is independent and
its inputs are picklable. Once every pose is in, :func:`judge_dataset` measures each stereo
pair's departure from the epipolar field of the others (:mod:`kvres_core.geometry.epipolar`) and
applies the rule's thresholds on it: a pose processed alone has only the per-detection verdict.

The automatic verdict uses the shipped rule ``kvres_core/data/acceptance/mbcp-v1.json``
(:func:`default_rule`, from :mod:`kvres_core.detection.acceptance`) unless another is given;
``benchmarks/fit_acceptance.py`` fits it.
"""

from __future__ import annotations

from kvres_core.detection.acceptance import DEFAULT_RULE_NAME, default_rule
from kvres_core.pipeline._batch import process_dataset, save_score_maps
from kvres_core.pipeline._consistency import judge_dataset
from kvres_core.pipeline._pose import ImageLoader, load_image, process_pose
from kvres_core.pipeline._types import (
    CAMERAS,
    CameraResult,
    DetectOptions,
    FiducialResult,
    PoseResult,
)

__all__ = [
    "CAMERAS",
    "DEFAULT_RULE_NAME",
    "CameraResult",
    "DetectOptions",
    "FiducialResult",
    "ImageLoader",
    "PoseResult",
    "default_rule",
    "judge_dataset",
    "load_image",
    "process_dataset",
    "process_pose",
    "save_score_maps",
]
