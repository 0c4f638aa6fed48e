"""One camera's HIPS refit (eq. 1): the solver, standard errors, correlations, warnings."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from scipy.optimize import OptimizeResult, least_squares

from kvres_core._checks import as_float_array
from kvres_core._types import FloatArray
from kvres_core.camera import CameraModel, CameraParametrisation
from kvres_core.camera.params import Subset
from kvres_core.hips._problem import Problem, resolution_maps

__all__ = ["LOSSES", "CameraFit", "Jacobian", "Loss", "fit_camera"]

Jacobian = Literal["analytic", "numeric"]
Loss = Literal["linear", "soft_l1", "huber", "cauchy", "arctan"]

LOSSES: tuple[Loss, ...] = ("linear", "soft_l1", "huber", "cauchy", "arctan")
"""Loss functions of :func:`scipy.optimize.least_squares` that a refit may use."""


@dataclass(frozen=True, eq=False)
class CameraFit:
    """The refit of one camera (see :func:`fit_camera`).

    Attributes
    ----------
    camera : str
        ``"left"`` or ``"right"``.
    ok : bool
    reason : str
        Why the fit failed ("" when ok).
    names : tuple of str
        The free parameters, in vector order.
    start, vector : (K,) ndarray
        Free parameters of the starting and the fitted model.
    stderr : (K,) ndarray
        Standard errors of ``vector`` (inf along directions the data do not constrain).
    correlation : (K, K) ndarray
        Parameter correlation matrix (NaN rows for unconstrained parameters).
    model : CameraModel
        The fitted full-resolution model (the starting one when not ok).
    n_points : int
        Detections used.
    rms_before_px, rms_after_px : float
        Root-mean-square length of the unweighted image residuals, in the detections' own
        pixels, with the starting and the fitted model.
    condition : float
        Condition number of the column-scaled Jacobian at the solution.
    nfev : int
        Residual evaluations.
    warnings : tuple of str
    """

    camera: str
    ok: bool
    reason: str
    names: tuple[str, ...]
    start: FloatArray
    vector: FloatArray
    stderr: FloatArray
    correlation: FloatArray
    model: CameraModel
    n_points: int
    rms_before_px: float
    rms_after_px: float
    condition: float
    nfev: int
    warnings: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary: parameters, changes and standard errors by name."""
        return {
            "camera": self.camera,
            "ok": self.ok,
            "reason": self.reason,
            "n_points": self.n_points,
            "rms_before_px": self.rms_before_px,
            "rms_after_px": self.rms_after_px,
            "condition": self.condition,
            "nfev": self.nfev,
            "parameters": {n: float(v) for n, v in zip(self.names, self.vector, strict=True)},
            "change": {
                n: float(v - s) for n, v, s in zip(self.names, self.vector, self.start, strict=True)
            },
            "stderr": {n: float(s) for n, s in zip(self.names, self.stderr, strict=True)},
            "warnings": list(self.warnings),
        }


def _rms(residual: FloatArray) -> float:
    sq = np.sum(residual.reshape(-1, 2) ** 2, axis=-1)
    return float(np.sqrt(np.mean(sq))) if sq.size else float("nan")


def _covariance(
    jac: FloatArray, residual: FloatArray, names: tuple[str, ...], condition_limit: float
) -> tuple[FloatArray, FloatArray, float, list[str]]:
    """Standard errors, correlation, condition number and warnings from the Jacobian.

    cov = s^2 (J^T J)^+ with s^2 = |r|^2 / (m - k), computed from the eigenvectors of the
    column-scaled normal matrix; singular values below ``s_max / condition_limit`` are treated as
    null directions, and the parameters that make them up get an infinite standard error.
    """
    m, k = jac.shape
    warnings: list[str] = []
    norms = np.linalg.norm(jac, axis=0)
    dead = ~(norms > 0.0)
    for i in np.flatnonzero(dead):
        warnings.append(f"the data do not constrain {names[i]}: it changes no residual")
    safe = np.where(dead, 1.0, norms)
    scaled = jac / safe
    # singular values of the column-scaled Jacobian from its k x k normal matrix: cheap, and
    # exact enough for the conditions (up to 1e8) this is asked to tell apart
    eigval, eigvec = np.linalg.eigh(scaled.T @ scaled)
    sing = np.sqrt(np.clip(eigval[::-1], 0.0, None))
    vt = eigvec[:, ::-1].T
    condition = float(sing[0] / sing[-1]) if sing[-1] > 0 else float("inf")
    weak = sing < sing[0] / condition_limit
    loose = dead.copy()
    for j in np.flatnonzero(weak):
        part = (np.abs(vt[j]) > 0.3) & ~dead
        if not np.any(part):
            continue
        loose |= part
        involved = ", ".join(names[i] for i in np.flatnonzero(part))
        if sing[j] <= 1e-12 * sing[0]:
            how = "a combination of them leaves the residuals unchanged"
        else:
            how = (
                f"a combination of them changes the residuals {sing[0] / sing[j]:.3g} times "
                f"less than the best-determined one (limit {condition_limit:.3g})"
            )
        warnings.append(f"the data do not constrain {involved}: {how}")
    dof = max(m - k, 1)
    s2 = float(residual @ residual) / dof
    inv = np.where(weak, 0.0, 1.0 / np.where(weak, 1.0, sing))
    cov = (vt.T * inv**2) @ vt * s2 / np.outer(safe, safe)
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    stderr[loose] = np.inf
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = cov / np.outer(stderr, stderr)
    correlation[loose, :] = np.nan
    correlation[:, loose] = np.nan
    return stderr, correlation, condition, warnings


def fit_camera(
    model: CameraModel,
    points_in_rover: npt.ArrayLike,
    uv: npt.ArrayLike,
    *,
    resolution: npt.ArrayLike | None = None,
    weights: npt.ArrayLike | None = None,
    subset: Subset = "pose+intrinsics",
    fixed: Iterable[str] = (),
    loss: Loss = "linear",
    loss_scale_px: float = 1.0,
    jacobian: Jacobian = "analytic",
    max_nfev: int = 200,
    condition_limit: float = 1e6,
    min_points: int | None = None,
    camera: str = "left",
    fd_step: float = 1e-7,
) -> CameraFit:
    """Refit one camera model to kinematic points and their detections (HIPS eq. 1).

    Parameters
    ----------
    model : CameraModel
        Starting full-resolution model, rover frame.
    points_in_rover : (N, 3) array_like
        Kinematic fiducial centres, metres.
    uv : (N, 2) array_like
        Their detected image positions, in pixels of each row's resolution; rows with NaN
        are left out.
    resolution : (N,) array_like of ``"full"`` / ``"half"``, optional
        Resolution of each detection (all full by default).
    weights : (N,) array_like, optional
        W_i >= 0 (unity by default).
    subset, fixed
        The free parameters (:meth:`CameraParametrisation.from_model`).
    loss, loss_scale_px
        Robust loss of :func:`scipy.optimize.least_squares` (:data:`LOSSES`) and its soft
        threshold, pixels.
    jacobian : {"analytic", "numeric"}
        ``"numeric"`` lets scipy difference every parameter (the baseline of the benchmark).
    max_nfev : int
        Residual evaluations at most.
    condition_limit : float
        Directions of the column-scaled Jacobian weaker than 1/condition_limit of the
        strongest are reported as unconstrained.
    min_points : int, optional
        Fewer usable detections fail the fit (default: the number of free parameters).
    camera : str
        Name carried into the result and the messages.
    fd_step : float
        Relative step of the forward differences (O, R and E).

    Returns
    -------
    CameraFit
        ``ok`` False with a ``reason`` when too few detections are usable or the solver
        fails; the starting model is returned then.

    Notes
    -----
    The standard errors are s sqrt(diag((J^T W J)^-1)) at the solution, with
    s^2 = sum_i W_i |r_i|^2 / (2N - K): the weights are read as relative inverse variances.
    With a robust loss they are those of the squared loss at the robust solution, which
    outliers inflate; the fit itself is what the loss protects.
    """
    points = as_float_array(points_in_rover, ("N", 3), name="points_in_rover", finite=False)
    n_all = points.shape[0]
    q = as_float_array(uv, (n_all, 2), name="uv", finite=False)
    w = np.ones(n_all) if weights is None else as_float_array(weights, (n_all,), name="weights")
    _check_arguments(w, loss, loss_scale_px, jacobian)
    scale, offset = resolution_maps(resolution, n_all)
    par = CameraParametrisation.from_model(model, subset, fixed=fixed)
    x0 = par.vector()
    need = par.size if min_points is None else int(min_points)
    use = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(points), axis=1) & (w > 0.0)
    n = int(np.count_nonzero(use))

    problem = Problem(par, points[use], q[use], scale[use], offset[use], np.sqrt(w[use]), fd_step)
    unweighted = Problem(par, points[use], q[use], scale[use], offset[use], np.ones(n), fd_step)
    rms_before = _rms(unweighted.residuals(x0)) if n else float("nan")

    def failed(reason: str, nfev: int = 0) -> CameraFit:
        k = par.size
        return CameraFit(
            camera, False, reason, par.names, x0, x0.copy(), np.full(k, np.nan),
            np.full((k, k), np.nan), model, n, rms_before, rms_before, float("nan"), nfev,
        )  # fmt: skip

    if n < max(need, 1) or 2 * n <= par.size:
        return failed(
            f"{camera} camera: {n} usable detections, at least {max(need, par.size // 2 + 1)} "
            f"needed to fit {par.size} parameters ({subset})"
        )
    start_residual = problem.residuals(x0)
    if not np.all(np.isfinite(start_residual)):
        bad = int(np.count_nonzero(~np.isfinite(start_residual.reshape(-1, 2)).any(axis=1)))
        return failed(f"{camera} camera: {bad} kinematic points do not project with the start")
    try:
        fit = _solve(problem, x0, jacobian, loss, loss_scale_px, max_nfev)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return failed(f"{camera} camera: the solver failed: {exc}")
    if fit.status == -1:
        return failed(f"{camera} camera: the solver failed: {fit.message}", int(fit.nfev))
    x = np.asarray(fit.x, dtype=np.float64)
    residual = problem.residuals(x)
    if not np.all(np.isfinite(residual)):
        return failed(f"{camera} camera: the fitted model does not project every point")
    stderr, correlation, condition, warnings = _covariance(
        problem.jacobian(x), residual, par.names, condition_limit
    )
    notes = [f"{camera} camera: {text}" for text in warnings]
    if fit.status == 0:
        notes.append(f"{camera} camera: stopped after {fit.nfev} evaluations (max_nfev)")
    return CameraFit(
        camera=camera,
        ok=True,
        reason="",
        names=par.names,
        start=x0,
        vector=x,
        stderr=stderr,
        correlation=correlation,
        model=par.to_model(x),
        n_points=n,
        rms_before_px=rms_before,
        rms_after_px=_rms(unweighted.residuals(x)),
        condition=condition,
        nfev=int(fit.nfev),
        warnings=tuple(notes),
    )


def _check_arguments(w: FloatArray, loss: str, loss_scale_px: float, jacobian: str) -> None:
    if np.any(w < 0.0):
        raise ValueError("weights must be >= 0, got a negative weight")
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
    if not (np.isfinite(loss_scale_px) and loss_scale_px > 0.0):
        raise ValueError(f"loss_scale_px must be a positive number, got {loss_scale_px!r}")
    if jacobian not in ("analytic", "numeric"):
        raise ValueError(f"jacobian must be 'analytic' or 'numeric', got {jacobian!r}")


def _solve(
    problem: Problem,
    x0: FloatArray,
    jacobian: Jacobian,
    loss: Loss,
    loss_scale_px: float,
    max_nfev: int,
) -> OptimizeResult:
    """Trust-region least squares from ``x0``, scaled by the Jacobian's columns."""
    return least_squares(
        problem.residuals,
        x0,
        jac=problem.jacobian if jacobian == "analytic" else "2-point",
        method="trf",
        loss=loss,
        f_scale=loss_scale_px,
        x_scale="jac",
        max_nfev=max_nfev,
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
    )
