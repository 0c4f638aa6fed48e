"""Value types of a dataset in format v1 and the names the format fixes."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from kvres_core.arm.kinematics import ArmModel
from kvres_core.camera import CameraModel, half_resolution
from kvres_core.detection.fiducials import Fiducial

__all__ = [
    "DEFAULT_ORIENTATION_SPEC_DEG",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "Camera",
    "Dataset",
    "DatasetMeta",
    "Measurement",
    "ModelSet",
    "Pose",
    "Problem",
    "Resolution",
    "joint_count",
]

FORMAT_NAME = "kvres-dataset"
FORMAT_VERSION = 1

Resolution = Literal["full", "half"]
Camera = Literal["left", "right"]
FloatArray = npt.NDArray[np.float64]

MODEL_SUFFIXES = (".cahv", ".cahvor", ".cahvore")
OPTIONAL_FLOAT_COLUMNS = ("lmst_h", "temperature_c", "roll_rad", "pitch_rad")
OPTIONAL_TEXT_COLUMNS = ("data_set", "instrument")
OPTIONAL_POSE_COLUMNS = (
    "lmst_h",
    "data_set",
    "temperature_c",
    "roll_rad",
    "pitch_rad",
    "instrument",
)
MEASUREMENT_COLUMNS = ("pose_id", "camera", "fiducial", "sample", "line")
KNOWN_TOP_FILES = ("dataset.json", "arm.json", "poses.csv", "measurements.csv", "truth.json")
FLOAT_WHAT = {
    "lmst_h": "a number of hours",
    "temperature_c": "a number in degrees Celsius",
    "roll_rad": "a number in radians",
    "pitch_rad": "a number in radians",
}


@dataclass(frozen=True)
class Problem:
    """One item of a dataset that could not be read; the rest was.

    ``str(problem)`` reads ``"poses.csv line 17: joint3 is 'abc', expected a number in
    radians"``. ``line`` is 1-based, None for a whole file or folder; ``field`` names the
    column or key, None for a whole row or file.
    """

    file: str
    line: int | None
    field: str | None
    message: str

    def __str__(self) -> str:
        where = self.file if self.line is None else f"{self.file} line {self.line}"
        return f"{where}: {self.message}"


DEFAULT_ORIENTATION_SPEC_DEG = 5.0
"""The IDD's orientation accuracy for novel science targets, the default of dataset.json's
``orientation_spec_deg`` (v1.1)."""


@dataclass(frozen=True)
class DatasetMeta:
    """The metadata of dataset.json (fiducials apart); ``extra`` keeps unknown keys."""

    name: str
    rig: str = ""
    description: str = ""
    spec_mm: float = 10.0
    image_size: tuple[int, int] = (1024, 1024)
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        if not (np.isfinite(self.spec_mm) and self.spec_mm > 0):
            raise ValueError(f"spec_mm must be a positive number, got {self.spec_mm!r}")
        size = tuple(self.image_size)
        if len(size) != 2 or not all(isinstance(s, int) and s > 0 for s in size):
            raise ValueError(
                f"image_size must be two positive integers [samples, lines], got {size!r}"
            )
        object.__setattr__(self, "image_size", (size[0], size[1]))
        object.__setattr__(self, "spec_mm", float(self.spec_mm))

    @property
    def orientation_spec_deg(self) -> float:
        """dataset.json's ``orientation_spec_deg`` (v1.1), default 5 degrees."""
        value = self.extra.get("orientation_spec_deg", DEFAULT_ORIENTATION_SPEC_DEG)
        return float(value)


@dataclass(frozen=True, eq=False)
class ModelSet:
    """A named pair of left/right camera models, at full and half resolution.

    When ``half_left`` / ``half_right`` are not given they are derived from the full-resolution
    models with :func:`kvres_core.camera.half_resolution`; ``half_explicit`` tells which.
    """

    name: str
    left: CameraModel
    right: CameraModel
    half_left: CameraModel | None = None
    half_right: CameraModel | None = None
    half_explicit: bool = field(init=False, default=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise ValueError(f"name must be a non-empty folder name, got {self.name!r}")
        if (self.half_left is None) != (self.half_right is None):
            raise ValueError("half_left and half_right must be given together, or neither")
        object.__setattr__(self, "half_explicit", self.half_left is not None)
        if self.half_left is None:
            object.__setattr__(self, "half_left", half_resolution(self.left))
            object.__setattr__(self, "half_right", half_resolution(self.right))

    def for_resolution(self, resolution: str) -> tuple[CameraModel, CameraModel]:
        """The (left, right) models for ``"full"`` or ``"half"`` resolution images."""
        if resolution == "full":
            return self.left, self.right
        if resolution == "half" and self.half_left is not None and self.half_right is not None:
            return self.half_left, self.half_right
        raise ValueError(f"resolution must be 'full' or 'half', got {resolution!r}")


def _optional_equal(a: object, b: object) -> bool:
    return a is b or a == b


@dataclass(frozen=True, eq=False)
class Pose:
    """One row of poses.csv.

    ``joint_angles`` is (J,) radians; image paths are absolute, or None when the row left
    them empty (measurements.csv covers the pose) or the file is missing (see problems).
    ``extra`` keeps unknown columns by name, as text.
    """

    pose_id: str
    sol: int
    resolution: Resolution
    joint_angles: FloatArray
    left_image: Path | None = None
    right_image: Path | None = None
    lmst_h: float | None = None
    data_set: str | None = None
    temperature_c: float | None = None
    roll_rad: float | None = None
    pitch_rad: float | None = None
    instrument: str | None = None
    extra: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.pose_id, str) or not self.pose_id:
            raise ValueError(f"pose_id must be a non-empty string, got {self.pose_id!r}")
        if self.resolution not in ("full", "half"):
            raise ValueError(f"resolution must be 'full' or 'half', got {self.resolution!r}")
        angles = np.array(self.joint_angles, dtype=np.float64)
        if angles.ndim != 1:
            raise ValueError(f"joint_angles must have shape (J,), got {angles.shape}")
        angles.setflags(write=False)
        object.__setattr__(self, "joint_angles", angles)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Pose):
            return NotImplemented
        names = [f for f in self.__dataclass_fields__ if f != "joint_angles"]
        return np.array_equal(self.joint_angles, other.joint_angles) and all(
            _optional_equal(getattr(self, n), getattr(other, n)) for n in names
        )

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class Measurement:
    """One row of measurements.csv: the image position of a fiducial's centre."""

    pose_id: str
    camera: Camera
    fiducial: str
    sample: float
    line: float
    score: float | None = None
    extra: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Dataset:
    """A dataset read by :func:`read_dataset`.

    Attributes
    ----------
    path : Path
        The dataset folder (absolute).
    meta : DatasetMeta
    fiducials : tuple of Fiducial
    arm : ArmModel
    model_sets : dict of str to ModelSet
        The camera model sets that could be read, by folder name, sorted by name.
    poses : list of Pose
        The rows of poses.csv that could be read, in file order.
    measurements : list of Measurement
        Rows of measurements.csv for poses that were read (empty when the file is absent).
    problems : list of Problem
        Items left out, with why.
    truth_path : Path or None
        truth.json when present. Analysis never reads it.
    unknown_files : list of Path
        Files outside the format, relative to ``path``, sorted; kept on export.
    """

    path: Path
    meta: DatasetMeta
    fiducials: tuple[Fiducial, ...]
    arm: ArmModel
    model_sets: dict[str, ModelSet]
    poses: list[Pose]
    measurements: list[Measurement] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    truth_path: Path | None = None
    unknown_files: list[Path] = field(default_factory=list)

    def fiducial(self, name: str) -> Fiducial:
        """The fiducial called ``name`` (KeyError when there is none)."""
        for f in self.fiducials:
            if f.name == name:
                return f
        raise KeyError(name)

    def measurements_for(self, pose_id: str) -> list[Measurement]:
        """The measurements of one pose, in file order."""
        return [m for m in self.measurements if m.pose_id == pose_id]


def joint_count(arm: ArmModel) -> int:
    """The number of joints of an arm model (the jointN columns of poses.csv)."""
    return arm.n_joints
