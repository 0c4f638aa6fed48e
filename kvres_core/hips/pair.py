"""A stereo pair's HIPS refit: the new model set with provenance, JPL files, a target."""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from os import PathLike
from pathlib import Path
from typing import Any

import numpy.typing as npt

from kvres_core.camera import write_model
from kvres_core.camera.params import Subset
from kvres_core.geometry.residuals import DEFAULT_SPEC_MM
from kvres_core.geometry.stereo import Triangulation, triangulate
from kvres_core.hips.compare import evaluate_model_set
from kvres_core.hips.correspondences import Correspondences
from kvres_core.hips.fit import CameraFit, Jacobian, Loss, fit_camera
from kvres_core.io.dataset import ModelSet

__all__ = ["RefitResult", "designate_target", "refit_camera_models", "save_model_set"]


@dataclass(frozen=True, eq=False)
class RefitResult:
    """A HIPS refit of a stereo pair (see :func:`refit_camera_models`).

    Attributes
    ----------
    ok : bool
    reason : str
        Why no model set was made ("" when ok).
    model_set : ModelSet or None
        The new set (full resolution, half resolution derived by scaling).
    left, right : CameraFit or None
        The fit of each camera (None when no fit was tried).
    provenance : dict
        Starting set, subset, fixed names, weights, loss, data window, job, date.
    before, after : dict
        Kinematic-vision residual statistics on the fitting data with the starting and the
        new model set (:meth:`kvres_core.hips.compare.Evaluation.summary`); ``after`` is empty
        when not ok.
    warnings : tuple of str
    """

    ok: bool
    reason: str
    model_set: ModelSet | None
    left: CameraFit | None
    right: CameraFit | None
    provenance: dict[str, Any]
    before: dict[str, Any]
    after: dict[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary for reports and job results."""
        return {
            "ok": self.ok,
            "reason": self.reason,
            "model_set": None if self.model_set is None else self.model_set.name,
            "provenance": self.provenance,
            "cameras": {
                side: None if fit is None else fit.as_dict()
                for side, fit in (("left", self.left), ("right", self.right))
            },
            "before": self.before,
            "after": self.after,
            "warnings": list(self.warnings),
        }


def refit_camera_models(
    data: Correspondences,
    start: ModelSet,
    *,
    subset: Subset = "pose+intrinsics",
    fixed: Iterable[str] = (),
    weights: npt.ArrayLike | None = None,
    weights_description: str | None = None,
    loss: Loss = "linear",
    loss_scale_px: float = 1.0,
    name: str = "hips",
    provenance: Mapping[str, Any] | None = None,
    jacobian: Jacobian = "analytic",
    max_nfev: int = 200,
    condition_limit: float = 1e6,
    spec_mm: float = DEFAULT_SPEC_MM,
) -> RefitResult:
    """Refit both cameras of ``start`` to curated correspondences (HIPS eq. 1 per camera).

    Parameters
    ----------
    data : Correspondences
        The accepted detections of the chosen window; each camera uses the rows detected in
        its image, at their resolution.
    start : ModelSet
        The model set to start from (its full-resolution models are refitted).
    subset, fixed, loss, loss_scale_px, jacobian, max_nfev, condition_limit
        As for :func:`fit_camera`.
    weights : (N,) array_like, optional
        W_i of each row (:func:`target_weights`, :func:`approach_weights`); unity by default.
    weights_description : str, optional
        How the weights were made, for the provenance (``"unity"`` or ``"custom"`` if absent).
    name : str
        Name of the new model set.
    provenance : mapping, optional
        Caller's record (data window, job id, ...), merged into the result's provenance; a
        ``date`` is added when it has none.
    spec_mm : float
        Specification for the residual statistics.

    Returns
    -------
    RefitResult
        ``ok`` is False, with the reason, when either camera cannot be fitted.
    """
    fixed_names = tuple(fixed)
    kw: dict[str, Any] = {
        "subset": subset,
        "fixed": fixed_names,
        "loss": loss,
        "loss_scale_px": loss_scale_px,
        "jacobian": jacobian,
        "max_nfev": max_nfev,
        "condition_limit": condition_limit,
    }
    fits = {
        side: fit_camera(
            model,
            data.points_in_rover,
            uv,
            resolution=data.resolution,
            weights=weights,
            camera=side,
            **kw,
        )
        for side, model, uv in (
            ("left", start.left, data.uv_left),
            ("right", start.right, data.uv_right),
        )
    }
    record: dict[str, Any] = {
        "from_model_set": start.name,
        "subset": subset,
        "fixed": list(fixed_names),
        "weights": weights_description or ("unity" if weights is None else "custom"),
        "loss": loss,
        "loss_scale_px": float(loss_scale_px),
        "rows": len(data),
        "poses": int(data.poses.size),
        "sols": [int(data.sol.min()), int(data.sol.max())] if len(data) else [],
        "resolutions": sorted(set(data.resolution.tolist())),
    }
    record.update(dict(provenance or {}))
    record.setdefault("date", datetime.now(UTC).isoformat(timespec="seconds"))
    before = evaluate_model_set(data, start).summary(spec_mm=spec_mm)
    warnings = tuple(w for fit in fits.values() for w in fit.warnings)
    failed = [fit.reason for fit in fits.values() if not fit.ok]
    if failed:
        return RefitResult(
            False, "; ".join(failed), None, fits["left"], fits["right"], record, before,
            warnings=warnings,
        )  # fmt: skip
    new = ModelSet(name, fits["left"].model, fits["right"].model)
    after = evaluate_model_set(data, new).summary(spec_mm=spec_mm)
    return RefitResult(True, "", new, fits["left"], fits["right"], record, before, after, warnings)


def save_model_set(
    model_set: ModelSet,
    folder: str | PathLike[str],
    *,
    provenance: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write a model set as JPL text files, full and half resolution, like a dataset's set.

    Writes ``folder/left.<class>``, ``folder/right.<class>``, ``folder/half/left.<class>``,
    ``folder/half/right.<class>`` and, when given, ``folder/provenance.json``. Returns the
    paths written.
    """
    root = Path(folder)
    (root / "half").mkdir(parents=True, exist_ok=True)
    written = []
    comment = f"KVRes model set {model_set.name}"
    for sub, (left, right) in (
        ("", model_set.for_resolution("full")),
        ("half", model_set.for_resolution("half")),
    ):
        for side, model in (("left", left), ("right", right)):
            path = root / sub / f"{side}.{type(model).__name__.lower()}"
            write_model(model, path, comment=comment + (" (half resolution)" if sub else ""))
            written.append(path)
    if provenance is not None:
        path = root / "provenance.json"
        text = json.dumps(dict(provenance), indent=2, sort_keys=True, default=str)
        path.write_text(text + "\n", encoding="utf-8")
        written.append(path)
    return written


def designate_target(
    model_set: ModelSet,
    uv_left: npt.ArrayLike,
    uv_right: npt.ArrayLike,
    *,
    resolution: str = "full",
) -> Triangulation:
    """The 3D target of a pixel chosen in each image: how HIPS commands the arm.

    ``uv_left`` / ``uv_right`` are (..., 2) pixels of ``resolution`` images; the points are
    triangulated with the set's models and refined by reprojection. ``.points`` is the target
    in the rover frame, ``.ok`` / ``.reason`` tell whether the two pixels make one.
    """
    left, right = model_set.for_resolution(resolution)
    return triangulate(left, right, uv_left, uv_right, refine=True)
