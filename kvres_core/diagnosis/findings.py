"""What a diagnosis found: the terms of its model, the findings and the result.

:class:`Finding` is one cause found, in the report's vocabulary (spec: ``diagnosis.findings``),
with its time form (:data:`FORMS`), estimate, standard error, onset and drift, held-out
residual and gain; :class:`Diagnosis` is the result of
:func:`kvres_core.diagnosis.diagnose.diagnose`,
whose :meth:`~Diagnosis.to_report` is the ``diagnosis`` section of report.json and whose
:meth:`~Diagnosis.extended_arm` and :meth:`~Diagnosis.extended_cameras` are the extended model.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from kvres_core._checks import finite_or_none
from kvres_core._types import BoolArray, FloatArray
from kvres_core.arm.kinematics import ArmModel, apply_arm_changes
from kvres_core.camera import CameraModel
from kvres_core.diagnosis.causes import Cause, World, apply_causes
from kvres_core.diagnosis.changepoint import gate

__all__ = [
    "DRIFTING_FORMS",
    "DRIVEN",
    "FORMS",
    "SCANNED_FORMS",
    "SLOPED_FORMS",
    "Confound",
    "Diagnosis",
    "Driver",
    "Finding",
    "Term",
    "Unexplained",
    "held_out_summary",
    "split_train_test",
]


FORMS = ("constant", "step", "drift", "step_drift")
DRIVEN = "driven"
"""The form of a cause that follows a pose factor: value = estimate + per_unit (f - reference)."""
SCANNED_FORMS = ("step", "step_drift")
"""Forms with an onset scanned over the sols."""
DRIFTING_FORMS = ("drift", "step_drift")
"""Forms with a rate per sol."""
SLOPED_FORMS = ("drift", "step_drift", DRIVEN)
"""Forms with a second block of k columns in the design matrix."""


@dataclass(frozen=True, eq=False)
class Driver:
    """A pose factor a cause may follow: its values, reference (the training mean) and scale.

    The driven columns use z = (values - reference) / scale, of unit size like the others.
    """

    name: str
    values: FloatArray  # (N,) every row
    reference: float
    scale: float

    def z(self, rows: BoolArray | slice = slice(None)) -> FloatArray:
        return np.asarray((self.values[rows] - self.reference) / self.scale)


@dataclass(frozen=True)
class Term:
    """A cause in the model with its time form (and, for steps, the onset of the fit).

    ``onset`` is the first sol with data at which the effect is present (the gate of the fit).
    """

    cause: Cause
    form: str
    onset: float | None = None
    driver: str | None = None

    def columns(
        self, jac: FloatArray, sol: FloatArray, scale: float, drive: FloatArray | None = None
    ) -> FloatArray:
        """Design columns (N, D, k or 2k) from the cause's scaled Jacobian (N, D, k).

        ``drive`` (N,) is the standardised factor z of :class:`Driver` (driven form only).
        """
        step, ramp = gate(sol, self.onset if self.form in SCANNED_FORMS else None, scale=scale)
        cols = [jac * step[:, None, None]]
        if self.form in DRIFTING_FORMS:
            cols.append(jac * ramp[:, None, None])
        elif self.form == DRIVEN:
            if drive is None:
                raise ValueError(f"a driven term needs the values of {self.driver!r}")
            cols.append(jac * drive[:, None, None])
        return np.concatenate(cols, axis=2)


@dataclass(frozen=True, eq=False)
class Finding:
    """One cause found, in the report's vocabulary (spec: ``diagnosis.findings``).

    Attributes
    ----------
    cause : Cause
    form : str
        One of :data:`FORMS`.
    estimate, stderr : (k,) ndarray
        The change (at the onset for steps, at sol 0 for drifts) and its standard error.
    onset_sol : int or None
        First sol at which the effect is present; None for constant and drift forms.
    onset_range : (int, int) or None
        Onsets within the 95 % likelihood-ratio interval.
    drift_per_sol, drift_stderr : (k,) ndarray or None
    test_mean_mm_after : float
        Held-out mean 3D residual with this finding and all stronger ones in the model.
    gain : float
        1 - test_mean_mm_after / the nominal model's.
    confounded_with : tuple of (Cause, (k,) ndarray, driver name or None, (k,) ndarray or None)
        Causes (or the same cause following another factor) that explain the data about as
        well, with their own estimates and, when driven, factor and per-unit rate.
    driver : str or None
        The pose factor the effect follows (driven form), else None.
    reference : float
        The factor's value at which the effect equals ``estimate`` (the training mean).
    per_unit, per_unit_stderr : (k,) ndarray or None
        Change of the effect per unit of the factor, and its standard error.
    delta_rss : float
        Training residual sum of squares removed by this finding (others kept).
    p_value : float
        F-test p-value when it was selected (before the Bonferroni factor; of the decrease net
        of the systematic allowance, :mod:`kvres_core.diagnosis.selection`).
    """

    cause: Cause
    form: str
    estimate: FloatArray
    stderr: FloatArray
    onset_sol: int | None = None
    onset_range: tuple[int, int] | None = None
    drift_per_sol: FloatArray | None = None
    drift_stderr: FloatArray | None = None
    test_mean_mm_after: float = float("nan")
    gain: float = float("nan")
    confounded_with: tuple[Confound, ...] = ()
    delta_rss: float = 0.0
    p_value: float = float("nan")
    driver: str | None = None
    reference: float = 0.0
    per_unit: FloatArray | None = None
    per_unit_stderr: FloatArray | None = None

    def value_at(
        self, sol: npt.ArrayLike, factors: Mapping[str, npt.ArrayLike] | None = None
    ) -> FloatArray:
        """The cause's value at each sol, (N, k) (module docs: the forms).

        A driven finding follows ``factors[driver]`` (N,); without it, the value at the
        reference (the extended model at a typical pose).
        """
        s = np.atleast_1d(np.asarray(sol, dtype=np.float64))
        present = np.ones_like(s) if self.onset_sol is None else (s >= self.onset_sol) * 1.0
        start = 0.0 if self.onset_sol is None else float(self.onset_sol)
        value = np.broadcast_to(self.estimate, (s.size, self.cause.size)).copy()
        if self.drift_per_sol is not None:
            value = value + (s - start)[:, None] * self.drift_per_sol
        if self.driver is not None and self.per_unit is not None and factors is not None:
            f = np.broadcast_to(np.asarray(factors[self.driver], dtype=np.float64), s.shape)
            value = value + (f - self.reference)[:, None] * self.per_unit
        return np.asarray(value * present[:, None])

    @property
    def encoder_scale(self) -> bool:
        """A joint offset that follows its own joint's angle: an encoder scale error."""
        return (
            self.cause.cause == "joint_offset"
            and self.driver == f"joint{self.cause.param('joint')}"
        )

    def to_dict(self) -> dict[str, Any]:
        """The finding as report.json writes it (plus the optional ``onset_sol_range``)."""
        key = self.cause.kind.estimate
        size = self.cause.size

        def shaped(v: FloatArray | None) -> float | list[float] | None:
            if v is None:
                return None
            return float(v[0]) if size == 1 else [float(x) for x in v]

        return {
            "cause": self.cause.cause,
            "params": dict(self.cause.params),
            "estimate": {key: shaped(self.estimate)},
            "stderr": {key: shaped(self.stderr)},
            "onset_sol": self.onset_sol,
            "drift_per_sol": shaped(self.drift_per_sol),
            "driver": self.driver_dict(),
            "test_mean_mm_after": finite_or_none(self.test_mean_mm_after),
            "gain": finite_or_none(self.gain),
            "confounded_with": [c.to_dict() for c in self.confounded_with],
            "onset_sol_range": None if self.onset_range is None else list(self.onset_range),
            "drift_stderr": shaped(self.drift_stderr),
            "p_value": finite_or_none(self.p_value),
        }

    def driver_dict(self) -> dict[str, Any] | None:
        """The report's ``driver`` object (spec v1.1), None when the effect follows no factor."""
        if self.driver is None or self.per_unit is None:
            return None
        return _driver_dict(
            self.cause, self.driver, self.reference, self.per_unit, self.per_unit_stderr
        )

    def names(self) -> tuple[Cause, ...]:
        """This cause and every cause it is confounded with."""
        return (self.cause, *(c.cause for c in self.confounded_with))

    def drivers(self) -> tuple[str | None, ...]:
        """This finding's factor and those of its confounded group (None: follows none)."""
        return (self.driver, *(c.driver for c in self.confounded_with))


def _driver_dict(
    cause: Cause,
    name: str,
    reference: float,
    per_unit: FloatArray,
    stderr: FloatArray | None,
) -> dict[str, Any]:
    key = cause.kind.estimate
    out: dict[str, Any] = {
        "factor": name,
        "reference": float(reference),
        "per_unit": cause.estimate_dict(per_unit),
    }
    out["per_unit_stderr"] = {key: None} if stderr is None else cause.estimate_dict(stderr)
    return out


@dataclass(frozen=True, eq=False)
class Confound:
    """A cause (or the same cause following another factor) that explains the data about as
    well as a finding: its estimate and, when driven, factor, reference and per-unit rate."""

    cause: Cause
    estimate: FloatArray
    driver: str | None = None
    reference: float = 0.0
    per_unit: FloatArray | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "cause": self.cause.cause,
            "params": dict(self.cause.params),
            "estimate": self.cause.estimate_dict(self.estimate),
        }
        if self.driver is not None and self.per_unit is not None:
            out["driver"] = _driver_dict(
                self.cause, self.driver, self.reference, self.per_unit, None
            )
        return out


def held_out_summary(residual_m: npt.ArrayLike, *, spec_mm: float = 10.0) -> dict[str, float]:
    """Mean, median and share over ``spec_mm`` of 3D residual lengths (N, 3) metres, in mm."""
    r = np.asarray(residual_m, dtype=np.float64)
    mm = 1000.0 * np.linalg.norm(r, axis=-1)
    mm = mm[np.isfinite(mm)]
    if mm.size == 0:
        return {"mean_mm": float("nan"), "median_mm": float("nan"), "frac_over_spec": float("nan")}
    return {
        "mean_mm": float(np.mean(mm)),
        "median_mm": float(np.median(mm)),
        "frac_over_spec": float(np.mean(mm > spec_mm)),
    }


@dataclass(frozen=True)
class Unexplained:
    """What the extended model still leaves, judged against the detector's own noise.

    The report's ``unexplained`` section (spec v1.1); see :mod:`kvres_core.diagnosis.lack_of_fit`.
    ``test_rms_px`` and ``noise_rms_px`` are RMS lengths per image point, like the baseline's.
    """

    significant: bool
    p_value: float
    test_rms_px: float
    noise_rms_px: float
    strongest_factor: str | None
    correlation: float
    noise_from: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "significant": self.significant,
            "p_value": finite_or_none(self.p_value),
            "test_rms_px": finite_or_none(self.test_rms_px),
            "noise_rms_px": finite_or_none(self.noise_rms_px),
            "strongest_factor": self.strongest_factor,
            "correlation": finite_or_none(self.correlation),
            "noise_from": self.noise_from,
        }


@dataclass(frozen=True, eq=False)
class Diagnosis:
    """The result of :func:`diagnose`.

    Attributes
    ----------
    ok : bool
        False when the data were too few to diagnose (``reason`` says why); then ``findings``
        is empty and the baseline may be partial.
    reason : str
    model_set : str
    kind : str
        ``"image"`` or ``"points"``.
    baseline : dict
        ``train_rms_px``, ``test_rms_px`` (RMS length of the image-plane residual per image
        point; for points, ``train_rms_mm`` and ``test_rms_mm`` instead) and ``test_mean_mm``.
    findings : tuple of Finding
        Strongest first; empty when nothing beyond noise was found.
    held_out : dict
        ``{"nominal": summary, "extended": summary}`` (see :func:`held_out_summary`).
    nominal : World
    sigma : float
        Noise level of the final fit (pixels or metres per number).
    train : (N,) ndarray of bool
    unexplained : Unexplained or None
        The lack-of-fit verdict (image measurements only).
    not_confirmed : tuple of Finding
        Selected causes dropped because they did not lower the held-out residual.
    """

    ok: bool
    reason: str
    model_set: str
    kind: str
    baseline: Mapping[str, float | None]
    findings: tuple[Finding, ...]
    held_out: Mapping[str, Mapping[str, float]]
    nominal: World
    sigma: float
    train: BoolArray = field(repr=False)
    unexplained: Unexplained | None = None
    not_confirmed: tuple[Finding, ...] = ()

    def changes(
        self, sol: npt.ArrayLike, factors: Mapping[str, npt.ArrayLike] | None = None
    ) -> list[tuple[Cause, FloatArray]]:
        """Each finding's value at each of ``sol`` (N,) (and pose ``factors``, for driven
        ones): the extended model as changes for
        :func:`~kvres_core.diagnosis.causes.predict_changed`,
        ``residual_3d`` or :func:`kvres_core.diagnosis.structure.residual_structure`."""
        return [(f.cause, f.value_at(sol, factors)) for f in self.findings]

    def world_at(self, sol: float) -> World:
        """The nominal world extended by every finding, at ``sol``."""
        return apply_causes(self.nominal, [(f.cause, f.value_at(sol)[0]) for f in self.findings])

    def extended_arm(self, sol: float, *, fold_tool_offset: bool = True) -> ArmModel:
        """The extended arm model at ``sol``, ready for :func:`kvres_core.arm.kinematics.write_arm`.

        With a single target, a tool offset is folded into the arm's tool transform (the
        target moves by it in the tool frame, as the cause says); with several it stays in
        :meth:`world_at`'s targets.
        """
        world = self.world_at(sol)
        arm = world.arm
        if fold_tool_offset and len(self.nominal.targets) == 1:
            (_, before), (_, after) = self.nominal.targets[0], world.targets[0]
            if np.any(after != before):
                arm = apply_arm_changes(arm, tool_translation=after - before)
        return arm

    def extended_cameras(self, sol: float) -> dict[str, CameraModel | None]:
        """The extended camera models at ``sol``: ``left``, ``right``, ``half_left``,
        ``half_right`` (a model set, see :class:`kvres_core.io.dataset.ModelSet`)."""
        w = self.world_at(sol)
        return {
            "left": w.left,
            "right": w.right,
            "half_left": w.half_left,
            "half_right": w.half_right,
        }

    def to_report(self) -> dict[str, Any]:
        """The ``diagnosis`` section of report.json (spec: batch report)."""
        return {
            "model_set": self.model_set,
            "baseline": {
                k: finite_or_none(v) if v is not None else None for k, v in self.baseline.items()
            },
            "findings": [f.to_dict() for f in self.findings],
            "held_out": {
                name: {k: finite_or_none(v) for k, v in summary.items()}
                for name, summary in self.held_out.items()
            },
            "ok": self.ok,
            "reason": self.reason,
            **({"unexplained": self.unexplained.to_dict()} if self.unexplained is not None else {}),
            "not_confirmed": [f.to_dict() for f in self.not_confirmed],
        }


def split_train_test(
    n: int,
    *,
    test_fraction: float = 0.3,
    seed: int | np.random.Generator = 0,
    sol: npt.ArrayLike | None = None,
) -> BoolArray:
    """A training mask of ``n`` rows, about ``test_fraction`` held out, spread evenly over sols.

    The rows are ordered by ``sol`` (ties, and with ``sol`` None the whole order, broken at
    random), cut into m = round(test_fraction · n) runs of nearly equal length, and one row of
    each run, drawn at random, is held out (stratified sampling). So every stretch of the
    mission has its share in both halves: a change late in the mission has training rows to
    be fitted on and held-out rows to be checked on, whatever the seed.

    Parameters
    ----------
    n : int
    test_fraction : float
        In (0, 1).
    seed : int or numpy.random.Generator
    sol : (n,) array_like, optional
        The rows' sols; without them the split is a random one.

    Returns
    -------
    (n,) ndarray of bool
        True for the training rows.

    >>> mask = split_train_test(10, test_fraction=0.3, sol=np.arange(10.0))
    >>> int(np.sum(~mask)), bool(np.any(~mask[:4]) and np.any(~mask[-4:]))
    (3, True)
    """
    if not 0.0 < test_fraction < 1.0:
        raise ValueError(f"test_fraction must lie in (0, 1), got {test_fraction!r}")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n!r}")
    rng = np.random.default_rng(seed)
    shuffled = rng.permutation(n)
    if sol is None:
        order = shuffled
    else:
        s = np.asarray(sol, dtype=np.float64)
        if s.shape != (n,):
            raise ValueError(f"sol must have shape ({n},), got {s.shape}")
        order = shuffled[np.argsort(s[shuffled], kind="stable")]
    m = round(test_fraction * n)
    train = np.ones(n, dtype=bool)
    if m == 0:
        return train
    edges = np.round(np.linspace(0.0, n, m + 1)).astype(np.int64)
    picks = edges[:-1] + np.floor(rng.random(m) * np.diff(edges)).astype(np.int64)
    train[order[picks]] = False
    return train
