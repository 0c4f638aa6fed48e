"""The diagnosis of a dataset's pipeline results: measurements, report section, extended model.

The batch report (``kvres run``), ``kvres diagnose`` and the app's diagnose job all diagnose
the same thing: the accepted detections of the primary model set (their measured image
positions in both cameras, never a truth), with the nominal arm and fiducials of the dataset
and the model set's cameras. :func:`measurements_from_results` turns the pipeline's
:class:`~kvres_core.pipeline.PoseResult` list into :class:`~kvres_core.diagnosis.measurements.
Measurements`, :func:`diagnose_results` runs :func:`kvres_core.diagnosis.diagnose.diagnose` on them
with its own train/test split (a seeded random 30 % held out), :func:`diagnosis_section` is
the report's ``diagnosis`` section, :func:`structure_data` the residual structure the app plots
(nominal and extended), and :func:`save_extended_model` writes the extended arm model and/or
camera model set.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from kvres_core._types import FloatArray
from kvres_core.arm.kinematics import ArmModel, write_arm
from kvres_core.camera import CameraModel
from kvres_core.detection.fiducials import Fiducial
from kvres_core.detection.plate_normal import PlateNormal
from kvres_core.diagnosis.causes import world_from_models
from kvres_core.diagnosis.diagnose import diagnose
from kvres_core.diagnosis.findings import Diagnosis, held_out_summary
from kvres_core.diagnosis.measurements import Measurements
from kvres_core.diagnosis.orientation_evidence import with_orientation
from kvres_core.diagnosis.structure import factor_trends, residual_structure
from kvres_core.hips import save_model_set
from kvres_core.io.dataset import Dataset, ModelSet
from kvres_core.pipeline import PoseResult

__all__ = [
    "DatasetDiagnosis",
    "ExtendedModel",
    "diagnose_results",
    "diagnosis_section",
    "extended_parts",
    "measurements_from_results",
    "save_extended_model",
    "separating_data",
    "structure_data",
]


def _or_nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


def measurements_from_results(
    dataset: Dataset, results: Sequence[PoseResult]
) -> Measurements | None:
    """The accepted detections of ``results`` as image measurements, one row per fiducial.

    Rows are in the order of the results; each carries its pose's joint angles, sol,
    resolution, attitude (level when the pose has none), local time and temperature, and the
    plate's measured normal with its standard error where it was observable (NaN elsewhere),
    which the diagnosis uses as observations too. Returns None when no detection was accepted.
    """
    poses = {p.pose_id: p for p in dataset.poses}
    rows: list[tuple[Any, ...]] = []
    normals: list[tuple[FloatArray, float]] = []
    for result in results:
        pose = poses.get(result.pose_id)
        if pose is None:
            continue
        for f in result.fiducials:
            if not f.accepted:
                continue
            rows.append((pose, f.fiducial, f.left.detected_uv, f.right.detected_uv))
            normals.append(_observable_normal(f.plate_normal))
    if not rows:
        return None
    poses_of = [p for p, *_ in rows]
    return Measurements(
        np.array([p.joint_angles for p in poses_of], dtype=np.float64),
        np.array([p.sol for p in poses_of], dtype=np.float64),
        tuple(name for _, name, _, _ in rows),
        uv_left=np.array([uv for _, _, uv, _ in rows], dtype=np.float64),
        uv_right=np.array([uv for *_, uv in rows], dtype=np.float64),
        half=np.array([p.resolution == "half" for p in poses_of], dtype=bool),
        attitude_rad=np.array(
            [[p.roll_rad or 0.0, p.pitch_rad or 0.0] for p in poses_of], dtype=np.float64
        ),
        lmst_h=np.array([_or_nan(p.lmst_h) for p in poses_of]),
        temperature_c=np.array([_or_nan(p.temperature_c) for p in poses_of]),
        pose_id=tuple(p.pose_id for p in poses_of),
        normal_in_rover=np.array([n for n, _ in normals], dtype=np.float64),
        normal_stderr_rad=np.array([se for _, se in normals], dtype=np.float64),
    )


def _observable_normal(measured: PlateNormal | None) -> tuple[FloatArray, float]:
    """A detection's measured normal and its standard error, or NaN when not observable."""
    if measured is None or not measured.observable:
        return np.full(3, np.nan), math.nan
    normal = np.asarray(measured.normal_in_rover, dtype=np.float64)
    return normal / np.linalg.norm(normal), float(measured.stderr_rad)


@dataclass(frozen=True, eq=False)
class DatasetDiagnosis:
    """A dataset's diagnosis with the measurements it was made on.

    ``measurements`` is None when no detection was accepted (then ``diagnosis.ok`` is False).
    """

    diagnosis: Diagnosis
    measurements: Measurements | None
    model_set: ModelSet
    fiducials: tuple[Fiducial, ...] = ()

    @property
    def last_sol(self) -> float:
        """The latest sol of the data: the extended model is written as it is then."""
        m = self.measurements
        return float(np.max(m.sol)) if m is not None and m.n else 0.0


def diagnose_results(
    dataset: Dataset,
    results: Sequence[PoseResult],
    *,
    model_set: str,
    seed: int = 0,
    **options: Any,
) -> DatasetDiagnosis:
    """Diagnose the accepted detections of ``results`` (made with ``model_set``).

    Parameters
    ----------
    dataset : Dataset
        Gives the nominal arm, the fiducials and the model set's cameras.
    results : sequence of PoseResult
        The pipeline's results with ``model_set``.
    model_set : str
    seed : int
        Seed of the random train/test split.
    **options
        Further keywords of :func:`kvres_core.diagnosis.diagnose.diagnose`.
    """
    cams = dataset.model_sets[model_set]
    meas = measurements_from_results(dataset, results)
    if meas is None:
        world = world_from_models(dataset.arm, dataset.fiducials, left=cams.left, right=cams.right)
        nan = held_out_summary(np.zeros((0, 3)))
        result = Diagnosis(
            False,
            "no accepted detection to diagnose",
            model_set,
            "image",
            {"train_rms_px": None, "test_rms_px": None, "test_mean_mm": None},
            (),
            {"nominal": nan, "extended": nan},
            world,
            math.nan,
            np.zeros(0, dtype=bool),
        )
        return DatasetDiagnosis(result, None, cams, dataset.fiducials)
    options.setdefault("spec_mm", dataset.meta.spec_mm)
    result = diagnose(
        meas, arm=dataset.arm, fiducials=dataset.fiducials, model_set=cams, seed=seed, **options
    )
    return DatasetDiagnosis(result, meas, cams, dataset.fiducials)


def diagnosis_section(result: DatasetDiagnosis | Diagnosis) -> dict[str, Any]:
    """The ``diagnosis`` section of report.json (spec: batch report), JSON-ready."""
    diagnosis = result.diagnosis if isinstance(result, DatasetDiagnosis) else result
    return diagnosis.to_report()


def structure_data(
    result: DatasetDiagnosis, *, bins: int = 8, orientation_rad: npt.ArrayLike | None = None
) -> dict[str, Any]:
    """The residual structure of the measurements, nominal and extended, for plots.

    ``{"pose_id", "train", "nominal": {factors, residuals}, "extended": {...},
    "trends": {factor: ...}}`` (see :mod:`kvres_core.diagnosis.structure`), with NaN as None; the
    trends are of the nominal model, strongest first. Empty dict without measurements.
    ``orientation_rad`` (N, 3), per measurement row the orientation residual and its azimuth
    and elevation parts (NaN where none), adds them to the nominal residuals
    (:func:`kvres_core.diagnosis.orientation_evidence.with_orientation`).
    """
    meas = result.measurements
    if meas is None:
        return {}
    diagnosis = result.diagnosis
    normals = {f.name: np.asarray(f.normal, dtype=np.float64) for f in result.fiducials}
    nominal = residual_structure(diagnosis.nominal, meas, normals=normals)
    if orientation_rad is not None:
        nominal = with_orientation(nominal, orientation_rad)
    extended = residual_structure(
        diagnosis.nominal,
        meas,
        changes=diagnosis.changes(meas.sol, meas.factors()),
        normals=normals,
    )

    def clean(trends: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        return {
            name: {**t, "strongest": [t["strongest"][0], float(t["strongest"][1])]}
            for name, t in trends.items()
        }

    return {
        "pose_id": list(meas.pose_id or ()),
        "train": [bool(x) for x in diagnosis.train],
        "nominal": nominal.to_dict(),
        "extended": extended.to_dict(),
        "trends": clean(factor_trends(nominal, bins=bins)),
        "extended_trends": clean(factor_trends(extended, bins=bins)),
        "separate": separating_data(diagnosis, meas),
    }


_FACTOR_WORDS = {
    "temperature_c": "temperature",
    "lmst_h": "time of day",
    "roll_rad": "rover roll",
    "pitch_rad": "rover pitch",
    "sol": "time (sol)",
}


def _words(name: str | None) -> str:
    if name is None:
        return "time"
    if name.startswith("joint"):
        return f"joint {name[5:]}'s angle"
    return _FACTOR_WORDS.get(name, name)


def _parting_poses(a: str, b: str, values: dict[str, np.ndarray]) -> str:
    """What poses would tell factor ``a`` from factor ``b``."""
    pair = {a, b}
    if pair == {"temperature_c", "lmst_h"}:
        lo, hi = np.nanmin(values["lmst_h"]), np.nanmax(values["lmst_h"])
        return (
            f"poses in the morning or evening (outside {lo:.1f}-{hi:.1f} h local time), or at "
            "the same hour in another season, would tell temperature from time of day"
        )
    other = b if a.startswith("joint") else a
    if other in values and np.any(np.isfinite(values[other])):
        lo, hi = np.nanmin(values[other]), np.nanmax(values[other])
        return (
            f"poses outside {lo:.3g}..{hi:.3g} of {_words(other)}, or at the same "
            f"{_words(other)} with another {_words(b if other == a else a)}, would tell them apart"
        )
    return f"poses where {_words(a)} and {_words(b)} do not move together would tell them apart"


def separating_data(diagnosis: Diagnosis, meas: Measurements) -> list[str]:
    """Plain sentences: for each finding the diagnosis is unsure of, what data would separate
    its candidates; and what the unexplained part of the residual follows."""
    values = {**meas.factors(), "sol": meas.sol}
    out: list[str] = []
    for i, f in enumerate(diagnosis.findings):
        for c in f.confounded_with:
            if c.cause == f.cause and f.driver and c.driver:
                out.append(
                    f"Finding {i + 1}: {f.cause.label} follows {_words(f.driver)} or "
                    f"{_words(c.driver)} equally well here; "
                    + _parting_poses(f.driver, c.driver, values)
                    + "."
                )
            elif c.cause != f.cause:
                span = (
                    "joint angles and rover attitudes" if "base" in c.cause.cause else "arm poses"
                )
                out.append(
                    f"Finding {i + 1}: {f.cause.label} and {c.cause.label} move the target "
                    f"alike over these poses; a wider spread of {span} would tell them apart."
                )
    u = diagnosis.unexplained
    if u is not None and u.significant:
        if u.strongest_factor is not None:
            out.append(
                f"What is left follows {_words(u.strongest_factor)} (rank correlation "
                f"{u.correlation:.2f}): poses over a wider range of it would show its form."
            )
        else:
            out.append(
                "What is left follows no single factor: an effect outside every form (a camera "
                "that moves back and forth, a periodic error); more poses spread in time would "
                "show its pattern."
            )
    return out


@dataclass(frozen=True)
class ExtendedModel:
    """What :func:`save_extended_model` wrote: the arm file and/or the camera model set."""

    arm_path: Path | None
    model_set_name: str | None
    model_set_paths: tuple[Path, ...]
    sol: float


def extended_parts(
    diagnosis: Diagnosis, sol: float
) -> tuple[ArmModel | None, dict[str, CameraModel | None] | None]:
    """The model extended by the findings at ``sol``: the arm when a finding changes it (or
    a target), the cameras (:meth:`Diagnosis.extended_cameras`) when one changes them; None
    for what no finding changes. Files (:func:`save_extended_model`) and the web app's
    stored models are both made of these."""
    findings = diagnosis.findings
    arm = diagnosis.extended_arm(sol) if any(not f.cause.kind.cameras for f in findings) else None
    cams = diagnosis.extended_cameras(sol) if any(f.cause.kind.cameras for f in findings) else None
    return arm, cams


def save_extended_model(
    result: DatasetDiagnosis,
    folder: str | PathLike[str],
    *,
    name: str | None = None,
    sol: float | None = None,
) -> ExtendedModel:
    """Write the model extended by the findings, as it is at ``sol`` (default: the last).

    Writes ``folder/arm.json`` when a finding changes the arm (or a target) and the camera
    model set ``folder/cameras/NAME/`` (default ``NAME`` = ``<model set>-diagnosed``) when one
    changes the cameras, each with a ``provenance.json`` naming the findings. Nothing is
    written without findings.
    """
    diagnosis = result.diagnosis
    at = result.last_sol if sol is None else float(sol)
    root = Path(folder)
    provenance = {
        "from_model_set": diagnosis.model_set,
        "sol": at,
        "findings": [f.to_dict() for f in diagnosis.findings],
    }
    arm_path = None
    set_name = None
    set_paths: tuple[Path, ...] = ()
    arm, cams = extended_parts(diagnosis, at)
    if arm is not None:
        root.mkdir(parents=True, exist_ok=True)
        arm_path = root / "arm.json"
        write_arm(arm, arm_path)
        text = json.dumps(provenance, indent=2, sort_keys=True) + "\n"
        (root / "arm.provenance.json").write_text(text, encoding="utf-8")
    if cams is not None:
        left, right = cams["left"], cams["right"]
        if left is not None and right is not None:
            set_name = name or f"{diagnosis.model_set}-diagnosed"
            extended = ModelSet(
                set_name, left, right, half_left=cams["half_left"], half_right=cams["half_right"]
            )
            set_paths = tuple(
                save_model_set(extended, root / "cameras" / set_name, provenance=provenance)
            )
    return ExtendedModel(arm_path, set_name, set_paths, at)
