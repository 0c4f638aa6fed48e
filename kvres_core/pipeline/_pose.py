"""One pose through the pipeline: predict, detect, triangulate, verify, residual."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from kvres_core._types import FloatArray
from kvres_core.arm.kinematics import ArmModel, forward_kinematics
from kvres_core.camera import CameraModel
from kvres_core.detection.acceptance import AcceptanceRule, default_rule
from kvres_core.detection.detector import Detection, detect_fiducial
from kvres_core.detection.fiducials import Fiducial
from kvres_core.detection.metrics import DetectionMetrics, detection_metrics
from kvres_core.detection.plate_normal import measure_plate_normal
from kvres_core.detection.template import Template, build_template
from kvres_core.errors import KVResError
from kvres_core.geometry.orientation import normal_residual
from kvres_core.geometry.residuals import DEFAULT_SPEC_MM, kinematic_vision_residual
from kvres_core.geometry.stereo import triangulate
from kvres_core.io.dataset import Measurement, ModelSet, Pose
from kvres_core.io.dataset import read_image as read_png
from kvres_core.io.pds import read_image as read_pds
from kvres_core.io.pds4 import read_pds4_image
from kvres_core.pipeline._types import (
    CAMERAS,
    Camera,
    CameraResult,
    DetectOptions,
    FiducialResult,
    PoseResult,
)
from kvres_core.transforms import apply_transform

__all__ = ["ImageLoader", "load_image", "process_pose"]

ImageLoader = Callable[[Path], npt.NDArray[Any]]

# --- inputs -----------------------------------------------------------------------------------


def load_image(path: Path) -> npt.NDArray[Any]:
    """Read a PNG (dataset images), an attached-label PDS3 product (``.img``) or the image of a
    PDS4 label (``.xml``)."""
    if Path(path).suffix.lower() == ".xml":
        return np.asarray(read_pds4_image(path))
    if Path(path).suffix.lower() in (".img", ".lbl"):
        return np.asarray(read_pds(path))
    return np.asarray(read_png(path))


# --- one pose ---------------------------------------------------------------------------------


def _failed_camera(
    camera: Camera,
    predicted_uv: FloatArray,
    reason: str,
    template: Template | None = None,
    detection: Detection | None = None,
) -> CameraResult:
    nan2 = np.full(2, np.nan)
    return CameraResult(
        camera, "none", False, reason, predicted_uv, nan2, math.nan, False, template, detection
    )


def _measured_camera(camera: Camera, predicted_uv: FloatArray, m: Measurement) -> CameraResult:
    score = math.nan if m.score is None else float(m.score)
    uv = np.array([m.sample, m.line], dtype=np.float64)
    return CameraResult(camera, "measured", True, "", predicted_uv, uv, score, True)


def _check_image(image: npt.NDArray[Any], model: CameraModel, camera: Camera) -> str:
    if image.ndim != 2:
        return f"{camera} image has shape {image.shape}, expected (lines, samples)"
    size = (int(model.xdim), int(model.ydim))
    if size[0] > 0 and size[1] > 0 and image.shape != (size[1], size[0]):
        return (
            f"{camera} image is {image.shape[1]} x {image.shape[0]} pixels, the camera model "
            f"expects {size[0]} x {size[1]}"
        )
    return ""


def _load(
    pose: Pose, camera: Camera, image_loader: ImageLoader
) -> tuple[npt.NDArray[Any] | None, str]:
    path = pose.left_image if camera == "left" else pose.right_image
    if path is None:
        return None, f"no {camera} image, and measurements.csv does not cover the {camera} camera"
    try:
        return np.asarray(image_loader(Path(path))), ""
    except (KVResError, OSError, ValueError) as exc:
        return None, f"{camera} image: {exc}"


def _attitude(pose: Pose) -> FloatArray | None:
    if pose.roll_rad is None and pose.pitch_rad is None:
        return None
    return np.array([pose.roll_rad or 0.0, pose.pitch_rad or 0.0], dtype=np.float64)


def _pose_failure(pose: Pose, model_set: str, reason: str, started: float) -> PoseResult:
    return PoseResult(
        pose.pose_id,
        pose.sol,
        pose.resolution,
        model_set,
        False,
        reason,
        (),
        time.perf_counter() - started,
    )


def _accept(rule: AcceptanceRule, metrics: DetectionMetrics) -> bool:
    table = {name: np.array([value]) for name, value in metrics.as_dict().items()}
    return bool(rule.accept(table)[0])


def _detect_camera(
    fiducial: Fiducial,
    T_rover_from_tool: FloatArray,
    camera: Camera,
    model: CameraModel,
    image: npt.NDArray[Any] | None,
    resolution: str,
    options: DetectOptions,
) -> CameraResult:
    template = build_template(
        fiducial,
        T_rover_from_tool,
        model,
        resolution="half" if resolution == "half" else "full",
        samples_per_px=options.samples_per_px,
        max_view_angle_deg=options.max_view_angle_deg,
    )
    predicted = np.asarray(template.centre_uv, dtype=np.float64)
    if not template.ok:
        return _failed_camera(camera, predicted, template.reason, template)
    if image is None:
        return _failed_camera(camera, predicted, f"no {camera} image", template)
    found = detect_fiducial(
        image,
        template,
        window_px=options.window_px,
        edge_offset_px=options.edge_offset_px,
        subpixel_step_px=options.subpixel_step_px,
        subpixel_half_width_px=options.subpixel_half_width_px,
    )
    if not found.ok:
        return _failed_camera(camera, predicted, found.reason, template, found)
    return CameraResult(
        camera,
        "detected",
        True,
        "",
        predicted,
        np.asarray(found.detected_uv, dtype=np.float64),
        float(found.peak_score),
        False,
        template,
        found,
    )


def _with_metrics(
    result: CameraResult,
    image: npt.NDArray[Any] | None,
    model: CameraModel,
    ray_gap_m: float | None,
    rule: AcceptanceRule,
) -> CameraResult:
    """The camera result with its metrics (ray gap included) and automatic verdict."""
    if result.template is None or result.detection is None or image is None:
        return result
    metrics = detection_metrics(
        image, result.template, result.detection, camera=model, ray_gap_m=ray_gap_m
    )
    accepted = result.ok and _accept(rule, metrics)
    return replace(result, accepted=accepted, metrics=metrics)


def process_pose(
    pose: Pose,
    *,
    arm: ArmModel,
    fiducials: Sequence[Fiducial],
    model_set: ModelSet,
    measurements: Iterable[Measurement] = (),
    image_loader: ImageLoader = load_image,
    rule: AcceptanceRule | None = None,
    detect_options: DetectOptions | None = None,
    spec_mm: float = DEFAULT_SPEC_MM,
) -> PoseResult:
    """Predict, detect, triangulate, verify and measure every fiducial of one pose.

    Parameters
    ----------
    pose : Pose
        Joint angles (J,), resolution, image paths, attitude.
    arm : ArmModel
        The nominal arm model the prediction uses (with gravity deflection).
    fiducials : sequence of Fiducial
        The dataset's fiducials, tool frame.
    model_set : ModelSet
        Camera models; those of the pose's resolution are used, without rectification.
    measurements : iterable of Measurement
        Positions measured by another tool for this pose; a (camera, fiducial) they cover is
        not detected.
    image_loader : callable(Path) -> (H, W) ndarray
        Reads an image; its KVResError, OSError or ValueError fails the pose.
    rule : AcceptanceRule, optional
        The automatic acceptance rule; default :func:`default_rule`. A pose alone is judged by
        its :meth:`~kvres_core.detection.acceptance.AcceptanceRule.per_detection` part: the
        thresholds on the dataset's epipolar field are applied by :func:`process_dataset`.
    detect_options : DetectOptions, optional
    spec_mm : float
        Residuals longer than this are flagged (dataset.json ``spec_mm``).

    Returns
    -------
    PoseResult
        ``ok=False`` with a reason when an image needed is missing or unreadable, or no
        fiducial could be found in both images (predicted out of view, no match).
    """
    started = time.perf_counter()
    options = detect_options if detect_options is not None else DetectOptions()
    acceptance = (rule if rule is not None else default_rule()).per_detection()
    if pose.joint_angles.shape != (arm.n_joints,):
        raise ValueError(
            f"pose {pose.pose_id!r}: joint_angles must have shape ({arm.n_joints},) for this "
            f"arm, got {pose.joint_angles.shape}"
        )
    models = dict(zip(CAMERAS, model_set.for_resolution(pose.resolution), strict=True))
    measured = {(m.camera, m.fiducial): m for m in measurements if m.pose_id == pose.pose_id}
    kinematics = forward_kinematics(arm, pose.joint_angles[None, :], attitude_rad=_attitude(pose))
    T_rover_from_tool = np.asarray(kinematics.T_rover_from_tool[0], dtype=np.float64)

    images, reason = _read_images(pose, fiducials, measured, models, image_loader)
    if reason:
        return _pose_failure(pose, model_set.name, reason, started)
    results = []
    for fiducial in fiducials:
        centre = apply_transform(T_rover_from_tool, fiducial.xyz_m)
        normal = T_rover_from_tool[:3, :3] @ fiducial.unit_normal
        per_camera = {
            camera: _camera_result(
                fiducial, T_rover_from_tool, centre, camera, models[camera], measured,
                images[camera], pose.resolution, options,
            )
            for camera in CAMERAS
        }  # fmt: skip
        results.append(
            _stereo(
                fiducial, per_camera, models, images, centre, normal, acceptance, options, spec_mm
            )
        )

    found = [r for r in results if r.ok]
    reason = ""
    if not found:
        reason = "; ".join(f"{r.fiducial}: {r.reason}" for r in results) or "no fiducials"
    return PoseResult(
        pose.pose_id,
        pose.sol,
        pose.resolution,
        model_set.name,
        bool(found),
        reason,
        tuple(results),
        time.perf_counter() - started,
    )


def _read_images(
    pose: Pose,
    fiducials: Sequence[Fiducial],
    measured: Mapping[tuple[Camera, str], Measurement],
    models: Mapping[Camera, CameraModel],
    image_loader: ImageLoader,
) -> tuple[dict[Camera, npt.NDArray[Any] | None], str]:
    """The images of the cameras something must be detected in, or why one cannot be used."""
    images: dict[Camera, npt.NDArray[Any] | None] = {"left": None, "right": None}
    for camera in CAMERAS:
        if all((camera, f.name) in measured for f in fiducials):
            continue
        image, reason = _load(pose, camera, image_loader)
        if image is not None:
            reason = _check_image(image, models[camera], camera)
        if reason:
            return images, reason
        images[camera] = image
    return images, ""


def _camera_result(
    fiducial: Fiducial,
    T_rover_from_tool: FloatArray,
    centre: FloatArray,
    camera: Camera,
    model: CameraModel,
    measured: Mapping[tuple[Camera, str], Measurement],
    image: npt.NDArray[Any] | None,
    resolution: str,
    options: DetectOptions,
) -> CameraResult:
    """One fiducial in one camera: measured by another tool, or detected."""
    if (camera, fiducial.name) in measured:
        with np.errstate(invalid="ignore"):
            predicted = np.asarray(model.project(centre)[0], dtype=np.float64)
        return _measured_camera(camera, predicted, measured[(camera, fiducial.name)])
    return _detect_camera(fiducial, T_rover_from_tool, camera, model, image, resolution, options)


def _stereo(
    fiducial: Fiducial,
    per_camera: dict[Camera, CameraResult],
    models: dict[Camera, CameraModel],
    images: dict[Camera, npt.NDArray[Any] | None],
    centre: FloatArray,
    normal: FloatArray,
    rule: AcceptanceRule,
    options: DetectOptions,
    spec_mm: float,
) -> FiducialResult:
    """Triangulate one fiducial's two positions, measure and judge them, residual."""
    name = fiducial.name
    left, right = per_camera["left"], per_camera["right"]
    failures = [f"{c.camera}: {c.reason}" for c in (left, right) if not c.ok]
    gap: float | None = None
    tri = None
    if not failures:
        tri = triangulate(
            models["left"],
            models["right"],
            left.detected_uv,
            right.detected_uv,
            refine=options.refine_triangulation,
        )
        if bool(tri.ok):
            gap = float(tri.ray_gap_m)
        else:
            failures.append(f"triangulation: {tri.reason}")
    judged = {c: _with_metrics(per_camera[c], images[c], models[c], gap, rule) for c in CAMERAS}
    if tri is None or failures:
        return FiducialResult(
            name,
            judged["left"],
            judged["right"],
            False,
            "; ".join(failures),
            False,
            centre,
            normal,
        )
    residual = kinematic_vision_residual(
        vision_in_rover=tri.points,
        kinematic_in_rover=centre,
        uv_left=left.detected_uv,
        uv_right=right.detected_uv,
        left=models["left"],
        right=models["right"],
        ray_gap_m=tri.ray_gap_m,
        spec_mm=spec_mm,
    )
    return FiducialResult(
        fiducial=name,
        left=judged["left"],
        right=judged["right"],
        ok=True,
        reason="",
        accepted=judged["left"].accepted and judged["right"].accepted,
        kinematic_in_rover=centre,
        normal_in_rover=normal,
        vision_in_rover=np.asarray(tri.points, dtype=np.float64),
        ray_gap_m=float(tri.ray_gap_m),
        residual_m=np.asarray(residual.residual_m, dtype=np.float64),
        residual_mm=float(residual.residual_mm),
        image_residual_left_px=np.asarray(residual.image_residual_left_px, dtype=np.float64),
        image_residual_right_px=np.asarray(residual.image_residual_right_px, dtype=np.float64),
        over_spec=bool(residual.over_spec),
        **_orientation(fiducial, per_camera, models, images, tri.points, normal, options),
    )


def _orientation(
    fiducial: Fiducial,
    per_camera: dict[Camera, CameraResult],
    models: dict[Camera, CameraModel],
    images: dict[Camera, npt.NDArray[Any] | None],
    vision_in_rover: FloatArray,
    normal: FloatArray,
    options: DetectOptions,
) -> dict[str, Any]:
    """The plate normal measured from both images, and its residual (empty when not made)."""
    pair = [images[c] for c in CAMERAS]
    if not options.measure_normal or any(per_camera[c].source != "detected" for c in CAMERAS):
        return {}
    if pair[0] is None or pair[1] is None:
        return {}
    measured = measure_plate_normal(
        [pair[0], pair[1]],
        [models["left"], models["right"]],
        fiducial,
        centre_in_rover=np.asarray(vision_in_rover, dtype=np.float64),
        normal_in_rover=normal,
    )
    out: dict[str, Any] = {"plate_normal": measured}
    if measured.ok:
        r = normal_residual(measured.normal_in_rover, normal)
        out["orientation_rad"] = float(r.angle_rad)
        out["orientation_azimuth_rad"] = float(r.azimuth_rad)
        out["orientation_elevation_rad"] = float(r.elevation_rad)
    return out
