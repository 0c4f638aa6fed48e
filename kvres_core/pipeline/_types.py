"""Value types of the pipeline's results: per camera, per fiducial, per pose."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from kvres_core.detection.detector import Detection
from kvres_core.detection.metrics import DetectionMetrics
from kvres_core.detection.plate_normal import PlateNormal
from kvres_core.detection.template import Template

__all__ = ["CAMERAS", "Camera", "CameraResult", "DetectOptions", "FiducialResult", "PoseResult"]

FloatArray = npt.NDArray[np.float64]
Camera = Literal["left", "right"]

CAMERAS: tuple[Camera, Camera] = ("left", "right")

_NAN2 = np.full(2, np.nan)
_NAN3 = np.full(3, np.nan)


@dataclass(frozen=True)
class DetectOptions:
    """Options of the template, the search and the triangulation (defaults: KVRes's).

    ``window_px`` None picks :data:`kvres_core.detection.detector.DEFAULT_WINDOW_PX` per resolution;
    the others are passed to :func:`~kvres_core.detection.template.build_template`,
    :func:`~kvres_core.detection.detector.detect_fiducial` and
    :func:`~kvres_core.geometry.stereo.triangulate`.
    """

    window_px: int | None = None
    edge_offset_px: float = 1.0
    subpixel_step_px: float = 0.1
    subpixel_half_width_px: float = 1.0
    samples_per_px: float = 1.0
    max_view_angle_deg: float = 80.0
    refine_triangulation: bool = False
    measure_normal: bool = True

    def as_dict(self) -> dict[str, Any]:
        """The options by name (JSON-serialisable), recorded with each detection."""
        return {"detector": "directed-edge", **asdict(self)}


@dataclass(frozen=True, eq=False)
class CameraResult:
    """One fiducial in one camera of a pose.

    Attributes
    ----------
    camera : {"left", "right"}
    source : {"detected", "measured", "none"}
        Where ``detected_uv`` comes from: the detector, measurements.csv, or nowhere.
    ok : bool
        A position is available (a successful detection, or a measurement).
    reason : str
        Why not, when not ``ok``.
    predicted_uv : (2,) ndarray
        Projection of the predicted fiducial centre (NaN when it does not project).
    detected_uv : (2,) ndarray
        The position used (NaN when not ``ok``).
    score : float
        Normalised peak score of the detection, or the measurement's score (NaN if none).
    accepted : bool
        The automatic verdict: measured positions are accepted; detections when they pass
        the acceptance rule.
    template, detection, metrics : optional
        The detector's working (None for measurements); ``detection`` keeps the score maps.
    """

    camera: Camera
    source: Literal["detected", "measured", "none"]
    ok: bool
    reason: str
    predicted_uv: FloatArray
    detected_uv: FloatArray
    score: float
    accepted: bool
    template: Template | None = None
    detection: Detection | None = None
    metrics: DetectionMetrics | None = None


@dataclass(frozen=True, eq=False)
class FiducialResult:
    """One fiducial of a pose in both cameras, triangulated, with its residual.

    Attributes
    ----------
    fiducial : str
    left, right : CameraResult
    ok : bool
        Both positions were found and triangulate to a point.
    reason : str
        Why not, when not ``ok`` (``"left: ..."`` / ``"right: ..."`` / ``"triangulation: ..."``).
    accepted : bool
        ``ok`` and both cameras' positions accepted: the detection is used for residuals,
        refits and the export.
    kinematic_in_rover, normal_in_rover : (3,) ndarray
        The fiducial centre (metres) and unit face normal placed by the arm model.
    vision_in_rover : (3,) ndarray
        The triangulated centre (NaN when not ``ok``).
    ray_gap_m : float
    epipolar_departure_px : float
        How far the pair departs from the epipolar field of the dataset's other poses (set by
        :func:`~kvres_core.pipeline.process_dataset`; NaN for a pose processed alone).
    residual_m : (3,) ndarray
        ``vision - kinematic``, rover frame (KVRes residual, eq. 1 of
        :mod:`kvres_core.geometry.residuals`).
    residual_mm : float
    image_residual_left_px, image_residual_right_px : (2,) ndarray
        Position minus projection of the kinematic point.
    over_spec : bool
        ``residual_mm > spec_mm``.
    plate_normal : PlateNormal, optional
        The face normal measured from the rings in both images
        (:func:`kvres_core.detection.plate_normal.measure_plate_normal`); None when a position came
        from measurements.csv or ``DetectOptions.measure_normal`` is off.
    orientation_rad, orientation_azimuth_rad, orientation_elevation_rad : float
        The orientation residual: the angle between the measured and the kinematic normal,
        and its azimuth and elevation parts
        (:func:`kvres_core.geometry.orientation.normal_residual`); NaN without a measured normal.
    """

    fiducial: str
    left: CameraResult
    right: CameraResult
    ok: bool
    reason: str
    accepted: bool
    kinematic_in_rover: FloatArray
    normal_in_rover: FloatArray
    vision_in_rover: FloatArray = field(default_factory=lambda: _NAN3.copy())
    ray_gap_m: float = math.nan
    epipolar_departure_px: float = math.nan
    residual_m: FloatArray = field(default_factory=lambda: _NAN3.copy())
    residual_mm: float = math.nan
    image_residual_left_px: FloatArray = field(default_factory=lambda: _NAN2.copy())
    image_residual_right_px: FloatArray = field(default_factory=lambda: _NAN2.copy())
    over_spec: bool = False
    plate_normal: PlateNormal | None = None
    orientation_rad: float = math.nan
    orientation_azimuth_rad: float = math.nan
    orientation_elevation_rad: float = math.nan

    def camera(self, name: str) -> CameraResult:
        """``left`` or ``right`` by name."""
        if name not in CAMERAS:
            raise ValueError(f"name must be 'left' or 'right', got {name!r}")
        return self.left if name == "left" else self.right

    @property
    def verdict(self) -> str:
        """``accepted``, ``rejected`` (found, not accepted) or ``failed`` (not found)."""
        if not self.ok:
            return "failed"
        return "accepted" if self.accepted else "rejected"


@dataclass(frozen=True, eq=False)
class PoseResult:
    """Everything :func:`process_pose` found for one pose with one model set.

    Attributes
    ----------
    pose_id : str
    sol : int
    resolution : {"full", "half"}
    model_set : str
    ok : bool
        At least one fiducial was found in both images; else ``reason`` says why the pose
        failed (a missing or unreadable image, a plate predicted out of view, no match).
    reason : str
    fiducials : tuple of FiducialResult
        One per fiducial of the dataset, in its order (empty when the images could not be
        read or the arm could not be placed).
    seconds : float
        Wall time spent on the pose.
    """

    pose_id: str
    sol: int
    resolution: str
    model_set: str
    ok: bool
    reason: str
    fiducials: tuple[FiducialResult, ...] = ()
    seconds: float = 0.0

    def fiducial(self, name: str) -> FiducialResult:
        """The result of the fiducial called ``name`` (KeyError when there is none)."""
        for f in self.fiducials:
            if f.fiducial == name:
                return f
        raise KeyError(name)
