"""The plate's orientation per detection, for the review page and the trend's second panel.

A detection's ``orientation`` row holds the plate normal measured from both images
(:func:`kvres_core.detection.plate_normal.measure_plate_normal`) and the orientation residual
against the
arm model's normal. :func:`detection_orientation` adds what the review page draws: per camera,
the measured normal as a short arrow from the triangulated centre, and the kinematic one from
the kinematic centre, projected through the detection's camera models (pixels of the pose's
resolution, integer values at pixel centres). :func:`orientation_trend` gives, per model set,
the orientation residual (degrees) against sol with the orientation spec (dataset.json
``orientation_spec_deg``, default 5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from pydantic import BaseModel
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import CameraModel, CameraModelSet, Dataset, Detection, Orientation, Pose
from kvres_core.camera import parse_model
from kvres_core.errors import KVResError
from kvres_core.io.dataset import DEFAULT_ORIENTATION_SPEC_DEG

__all__ = [
    "ARROW_LENGTH_M",
    "Arrow",
    "OrientationOut",
    "dataset_orientation_spec_deg",
    "detection_orientation",
    "measured_normal",
    "orientation_observation",
    "orientation_rows_of",
    "orientation_trend",
]

ARROW_LENGTH_M = 0.04
"""Length of the drawn normals in the rover frame: about the plate's diameter."""


class Arrow(BaseModel):
    """A normal drawn in one image: from the centre's image to the image of a point
    ``ARROW_LENGTH_M`` along the normal, [sample, line] pixels."""

    start: list[float]
    end: list[float]


class OrientationOut(BaseModel):
    """A detection's measured plate normal and orientation residual (degrees at this edge)."""

    detection_id: int
    measured: bool
    reason: str
    observable: bool
    observability: str
    normal: list[float] | None
    kinematic_normal: list[float] | None
    angle_deg: float | None
    azimuth_deg: float | None
    elevation_deg: float | None
    stderr_deg: float | None
    view_angle_left_deg: float | None
    view_angle_right_deg: float | None
    spec_deg: float
    over_spec: bool
    arrows: dict[str, dict[str, Arrow | None]]


def _deg(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else math.degrees(value)


def dataset_orientation_spec_deg(dataset: Dataset | None) -> float:
    """dataset.json's ``orientation_spec_deg`` as ingested (kept with the unknown keys)."""
    if dataset is None:
        return DEFAULT_ORIENTATION_SPEC_DEG
    value = (dataset.meta_extra or {}).get("orientation_spec_deg", DEFAULT_ORIENTATION_SPEC_DEG)
    return float(value) if isinstance(value, int | float) else DEFAULT_ORIENTATION_SPEC_DEG


def _arrow(
    model: Any, centre: Sequence[float] | None, normal: Sequence[float] | None
) -> Arrow | None:
    if centre is None or normal is None:
        return None
    c = np.asarray(centre, dtype=np.float64)
    points = np.stack([c, c + ARROW_LENGTH_M * np.asarray(normal, dtype=np.float64)])
    with np.errstate(invalid="ignore", divide="ignore"):
        uv, distance = model.project(points)
    uv = np.asarray(uv, dtype=np.float64)
    if not (np.all(np.isfinite(uv)) and np.all(np.asarray(distance) > 0.0)):
        return None
    return Arrow(start=[round(float(x), 3) for x in uv[0]], end=[round(float(x), 3) for x in uv[1]])


def _arrows(
    session: Session, detection: Detection, row: Orientation | None
) -> dict[str, dict[str, Arrow | None]]:
    out: dict[str, dict[str, Arrow | None]] = {
        side: {"measured": None, "kinematic": None} for side in ("left", "right")
    }
    residual = detection.residual
    if row is None or residual is None:
        return out
    models = session.scalars(
        select(CameraModel).where(
            CameraModel.model_set_id == detection.model_set_id,
            CameraModel.resolution == detection.pose.resolution,
        )
    )
    for m in models:
        if m.camera not in out:
            continue
        try:
            model = parse_model(m.model_text, where=f"model set {detection.model_set_id}")
        except KVResError:
            continue
        out[m.camera] = {
            "measured": _arrow(model, residual.vision_m, row.normal),
            "kinematic": _arrow(model, residual.kinematic_m, row.kinematic_normal),
        }
    return out


def detection_orientation(*, session: Session, detection: Detection) -> OrientationOut:
    """The detection's orientation (None fields where nothing was measured) and its arrows."""
    row = detection.orientation
    dataset = session.get(Dataset, detection.pose.dataset_id)
    spec = dataset_orientation_spec_deg(dataset)
    angle = _deg(row.angle_rad) if row is not None else None
    return OrientationOut(
        detection_id=detection.id,
        measured=bool(row is not None and row.ok),
        reason="no plate normal was measured" if row is None else row.reason,
        observable=bool(row is not None and row.observable),
        observability="" if row is None else row.observability,
        normal=None if row is None else row.normal,
        kinematic_normal=None if row is None else row.kinematic_normal,
        angle_deg=angle,
        azimuth_deg=None if row is None else _deg(row.azimuth_rad),
        elevation_deg=None if row is None else _deg(row.elevation_rad),
        stderr_deg=None if row is None else _deg(row.stderr_rad),
        view_angle_left_deg=None if row is None else _deg(row.view_angle_left_rad),
        view_angle_right_deg=None if row is None else _deg(row.view_angle_right_rad),
        spec_deg=spec,
        over_spec=bool(angle is not None and angle > spec),
        arrows=_arrows(session, detection, row),
    )


def orientation_trend(
    *,
    session: Session,
    model_set_ids: Sequence[int],
    dataset_id: int | None = None,
    resolution: str | None = None,
    sol_min: int | None = None,
    sol_max: int | None = None,
) -> dict[str, Any]:
    """Per model set: the orientation residual of every measured detection against sol.

    Returns
    -------
    dict
        ``spec_deg`` and ``panels``: ``[{"model_set_id", "points": [{detection_id, sol,
        angle_deg, stderr_deg, observable}], "summary": {measured, median_deg,
        frac_over_spec}}]``; the summary is over the observable points.
    """
    spec = (
        dataset_orientation_spec_deg(session.get(Dataset, dataset_id))
        if dataset_id is not None
        else DEFAULT_ORIENTATION_SPEC_DEG
    )
    panels = []
    for model_set_id in model_set_ids:
        if session.get(CameraModelSet, model_set_id) is None:
            continue
        query = (
            select(Detection.id, Pose.sol, Orientation)
            .join(Pose, Pose.id == Detection.pose_id)
            .join(Orientation, Orientation.detection_id == Detection.id)
            .where(Detection.model_set_id == model_set_id, Orientation.ok.is_(True))
        )
        if dataset_id is not None:
            query = query.where(Pose.dataset_id == dataset_id)
        if resolution is not None:
            query = query.where(Pose.resolution == resolution)
        if sol_min is not None:
            query = query.where(Pose.sol >= sol_min)
        if sol_max is not None:
            query = query.where(Pose.sol <= sol_max)
        points = [
            {
                "detection_id": detection_id,
                "sol": sol,
                "angle_deg": _deg(row.angle_rad),
                "stderr_deg": _deg(row.stderr_rad),
                "observable": row.observable,
            }
            for detection_id, sol, row in session.execute(query.order_by(Pose.sol, Detection.id))
        ]
        angles = [p["angle_deg"] for p in points if p["observable"] and p["angle_deg"] is not None]
        summary = {
            "measured": len(angles),
            "median_deg": float(np.median(angles)) if angles else None,
            "frac_over_spec": float(np.mean(np.array(angles) > spec)) if angles else None,
        }
        panels.append({"model_set_id": model_set_id, "points": points, "summary": summary})
    return {"spec_deg": spec, "panels": panels}


def orientation_observation(*, session: Session, detection_id: int | None) -> list[float] | None:
    """The detection's orientation residual and its azimuth and elevation parts (radians),
    when an observable normal was measured: what the diagnosis adds to its residuals."""
    if detection_id is None:
        return None
    row = session.scalars(
        select(Orientation).where(Orientation.detection_id == detection_id)
    ).one_or_none()
    if row is None or not row.observable or row.angle_rad is None:
        return None
    parts = (row.angle_rad, row.azimuth_rad, row.elevation_rad)
    return [math.nan if v is None else float(v) for v in parts]


def measured_normal(*, session: Session, detection_id: int | None) -> list[float] | None:
    """The detection's measured unit normal (rover frame) and the standard error of one tilt
    component, ``[nx, ny, nz, stderr_rad]``, when an observable normal was measured: what the
    diagnosis takes as observations beside the image positions."""
    if detection_id is None:
        return None
    row = session.scalars(
        select(Orientation).where(Orientation.detection_id == detection_id)
    ).one_or_none()
    if row is None or not row.observable or row.normal is None or row.stderr_rad is None:
        return None
    normal = np.asarray(row.normal, dtype=np.float64)
    normal = normal / np.linalg.norm(normal)
    return [*(float(v) for v in normal), float(row.stderr_rad)]


def orientation_rows_of(rows: Sequence[dict[str, Any]]) -> np.ndarray | None:
    """(N, 3) orientation residuals of the diagnosis's rows (NaN where none), or None when no
    row has one."""
    values = [r.get("orientation_rad") for r in rows]
    if all(v is None for v in values):
        return None
    return np.array([[math.nan] * 3 if v is None else v for v in values], dtype=np.float64)
