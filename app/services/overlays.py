"""The template overlays of a detection: the predicted and the detected rings per camera.

The predicted template is the one the detector searched with (KVRes eqs. 1-2): the plate's
rings placed with the arm model's tool pose and projected through the model set's camera
model at the pose's resolution. The detected template is the same rings moved by the shift the
detector found (detected centre minus predicted centre), as in HIPS Figs. 4-5. The rings are
recomputed from the pose, the arm model and the camera models, not stored: they are cheap.

Positions are (sample, line) pixels of the pose's resolution, with integer values at pixel
centres (dataset spec v1), so the browser draws ``(u, v)`` at ``(u + 0.5, v + 0.5)`` in an
image whose top-left corner is (0, 0).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from sqlalchemy.orm import Session

from app.models import ArmModel, CameraModel, Dataset, Detection
from kvres_core.arm.kinematics import arm_from_dict, forward_kinematics
from kvres_core.camera import parse_model
from kvres_core.detection.fiducials import fiducials_from_json
from kvres_core.detection.template import build_template
from kvres_core.errors import KVResError

__all__ = ["detection_overlays", "ring_polylines"]

FloatArray = npt.NDArray[np.float64]


def ring_polylines(
    uv: npt.ArrayLike, ring_index: npt.ArrayLike, centre_uv: npt.ArrayLike, *, max_points: int = 72
) -> list[list[list[float]]]:
    """Each ring's sample points ordered by angle about the centre, at most ``max_points``."""
    points = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    rings = np.asarray(ring_index).reshape(-1)
    centre = np.asarray(centre_uv, dtype=np.float64).reshape(2)
    out = []
    for k in np.unique(rings):
        ring = points[rings == k]
        angle = np.arctan2(ring[:, 1] - centre[1], ring[:, 0] - centre[0])
        ring = ring[np.argsort(angle)]
        step = max(1, int(np.ceil(len(ring) / max_points)))
        out.append([[round(float(u), 3), round(float(v), 3)] for u, v in ring[::step]])
    return out


def _pair(sample: float | None, line: float | None) -> list[float] | None:
    return None if sample is None or line is None else [sample, line]


def _side(
    detection: Detection, side: str, rings: list[list[list[float]]], centre: FloatArray | None
) -> dict[str, Any]:
    predicted = _pair(
        getattr(detection, f"predicted_{side}_sample"), getattr(detection, f"predicted_{side}_line")
    )
    detected = _pair(
        getattr(detection, f"detected_{side}_sample"), getattr(detection, f"detected_{side}_line")
    )
    detected_rings: list[list[list[float]]] = []
    if detected is not None and centre is not None:
        du, dv = detected[0] - centre[0], detected[1] - centre[1]
        detected_rings = [[[round(u + du, 3), round(v + dv, 3)] for u, v in ring] for ring in rings]
    return {
        "predicted": None if predicted is None else {"centre": predicted, "rings": rings},
        "detected": None if detected is None else {"centre": detected, "rings": detected_rings},
    }


def detection_overlays(*, session: Session, detection: Detection) -> dict[str, Any]:
    """Per camera: image size, predicted and detected centre and rings, and why rings lack.

    Returns
    -------
    dict
        ``{"left": {...}, "right": {...}}`` with ``image_size`` [samples, lines],
        ``predicted`` / ``detected`` (None, or ``centre`` [u, v] and ``rings``: a list of
        polylines of [u, v]) and ``note`` (why the rings could not be drawn, or "").
    """
    pose = detection.pose
    dataset = session.get(Dataset, pose.dataset_id)
    if dataset is None:  # pragma: no cover - the foreign key keeps it
        raise LookupError(f"pose {pose.id} has no dataset")
    models = {
        m.camera: m
        for m in session.query(CameraModel).filter_by(
            model_set_id=detection.model_set_id, resolution=pose.resolution
        )
    }
    half = pose.resolution == "half"
    default_size = [
        dataset.image_width // (2 if half else 1),
        dataset.image_height // (2 if half else 1),
    ]
    out: dict[str, Any] = {}
    note = ""
    T_rover_from_tool = None
    fiducial = None
    try:
        arm_row = session.get(ArmModel, dataset.arm_model_id) if dataset.arm_model_id else None
        if arm_row is None:
            raise LookupError("the dataset has no arm model")
        arm = arm_from_dict(arm_row.arm_json)
        fiducial = next(
            (f for f in fiducials_from_json(dataset.fiducials) if f.name == detection.fiducial),
            None,
        )
        if fiducial is None:
            raise LookupError(f"the dataset has no fiducial {detection.fiducial!r}")
        attitude = None
        if pose.roll_rad is not None and pose.pitch_rad is not None:
            attitude = np.array([pose.roll_rad, pose.pitch_rad])
        q = np.asarray(pose.joint_angles_rad, dtype=np.float64)
        T_rover_from_tool = forward_kinematics(arm, q, attitude_rad=attitude).T_rover_from_tool
    except (KVResError, LookupError, ValueError, KeyError) as exc:
        note = f"no template rings: {exc}"
    for side in ("left", "right"):
        rings: list[list[list[float]]] = []
        centre = None
        size = default_size
        side_note = note
        row = models.get(side)
        if row is not None and row.model_text and T_rover_from_tool is not None:
            try:
                model = parse_model(row.model_text, where=f"model set {detection.model_set_id}")
                size = [int(model.xdim), int(model.ydim)]
                template = build_template(
                    fiducial,  # type: ignore[arg-type]
                    T_rover_from_tool,
                    model,
                    resolution="half" if half else "full",
                )
                if template.ok:
                    centre = np.asarray(template.centre_uv, dtype=np.float64)
                    rings = ring_polylines(template.uv, template.ring_index, centre)
                else:
                    side_note = f"no template rings: {template.reason}"
            except (KVResError, ValueError) as exc:
                side_note = f"no template rings: {exc}"
        elif not side_note:
            side_note = "no template rings: no camera model text"
        out[side] = {"image_size": size, **_side(detection, side, rings, centre), "note": side_note}
    return out
