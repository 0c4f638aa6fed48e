"""Injected effects: how the simulated truth differs from the nominal model.

Every cause of the ``spec/dataset-v1.md`` vocabulary can be injected, optionally starting at an
onset sol, growing linearly per sol, and following a numeric factor of the pose (``driver``:
``temperature_c``, ``lmst_h``, ``roll_rad``, ``pitch_rad`` or a joint's column ``joint1`` ...).
An effect is written on the command line as::

    joint_offset:joint=3,offset_rad=0.004,onset_sol=200
    camera_rotation:camera=right,rotation_rad=[0,0.0044,0]
    tool_offset:fiducial=mbcp,translation_m=0.003;0;0,drift_per_sol=1e-6;0;0
    camera_rotation:camera=right,driver=temperature_c,per_unit=[0,2.6e-4,0],reference=-40
    joint_offset:joint=2,driver=joint2,per_unit=0.004
    joint_compliance:joint=2,driver=pitch_rad,per_unit=0.005
    camera_translation:camera=right,translation_m=[0,0.002,0],period_sol=120,wave=square

(vectors in brackets, or with ``;`` between their three components) and parsed with
:func:`parse_effect`. :func:`effect_value` gives its size at a sol (and pose factors f):

    value = 0                                               for sol < onset_sol
    value = estimate + drift_per_sol * (sol - onset)        otherwise (onset = 0 when absent)
            + per_unit * (f[driver] - reference)            when driven (reference 0 by default)

With ``period_sol`` the value is multiplied by a wave of that period in sols (``wave``:
``square``, the default, jumps between +value and -value; ``sine``): an effect outside every
form the diagnosis knows. ``per_unit`` is in the estimate's unit per unit of the factor;
``estimate`` defaults to zero when a driver or a drift is given. A joint offset driven by its
own joint's angle with ``per_unit`` = 0.004 is an encoder that reads 0.4 % short (true
angle = commanded x 1.004).

>>> e = parse_effect("joint_offset:joint=3,offset_rad=0.004,onset_sol=200")
>>> float(effect_value(e, 100)[0]), float(effect_value(e, 300)[0])
(0.0, 0.004)
>>> s = parse_effect("joint_offset:joint=2,driver=joint2,per_unit=0.004")
>>> round(float(effect_value(s, 0, {"joint2": 0.5})[0]), 6)
0.002
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from kvres_core._types import FloatArray
from kvres_core.errors import ConfigurationError

__all__ = [
    "CAUSES",
    "DRIVERS",
    "Effect",
    "EffectKind",
    "effect_from_dict",
    "effect_to_dict",
    "effect_value",
    "effects_at",
    "parse_effect",
    "parse_effects",
]


@dataclass(frozen=True)
class EffectKind:
    """What one cause takes: its parameters (name -> allowed values or type) and its estimate."""

    params: Mapping[str, tuple[str, ...] | type]
    estimate: str
    size: int  # 1 for a scalar estimate, 3 for a vector


CAUSES: Mapping[str, EffectKind] = {
    "camera_rotation": EffectKind({"camera": ("left", "right", "head")}, "rotation_rad", 3),
    "camera_translation": EffectKind({"camera": ("left", "right", "head")}, "translation_m", 3),
    "joint_offset": EffectKind({"joint": int}, "offset_rad", 1),
    "joint_compliance": EffectKind({"joint": int}, "compliance_rad_per_nm", 1),
    "link_length": EffectKind({"joint": int, "term": ("a", "d")}, "delta_m", 1),
    "tool_offset": EffectKind({"fiducial": str}, "translation_m", 3),
    "base_rotation": EffectKind({}, "rotation_rad", 3),
    "base_translation": EffectKind({}, "translation_m", 3),
}


@dataclass(frozen=True)
class Effect:
    """One injected difference between the true and the nominal world.

    Parameters
    ----------
    cause : str
        One of :data:`CAUSES`.
    params : tuple of (name, value) pairs
        The cause's parameters (``camera``, ``joint``, ``term``, ``fiducial``), sorted by name.
    estimate : tuple of float
        Size of the effect (length 1 or 3) in the units of the cause's estimate key.
    onset_sol : int or None
        First sol at which the effect is present; None when present throughout.
    drift_per_sol : tuple of float or None
        Linear growth per sol (same length and units as ``estimate``); None when constant.
    driver : str or None
        The pose factor the effect follows (a numeric column of poses.csv), else None.
    per_unit : tuple of float or None
        Change per unit of the driver (same length as ``estimate``).
    reference : float
        The driver's value at which the driven part is zero.
    period_sol : float or None
        Period of the wave the value is multiplied by; None for none.
    wave : str
        ``square`` or ``sine``.
    """

    cause: str
    params: tuple[tuple[str, str | int], ...]
    estimate: tuple[float, ...]
    onset_sol: int | None = None
    drift_per_sol: tuple[float, ...] | None = None
    driver: str | None = None
    per_unit: tuple[float, ...] | None = None
    reference: float = 0.0
    period_sol: float | None = None
    wave: str = "square"

    def param(self, name: str) -> str | int:
        """The value of parameter ``name`` (KeyError when the cause has none)."""
        return dict(self.params)[name]

    @property
    def kind(self) -> EffectKind:
        return CAUSES[self.cause]


def _fail(text: str, why: str) -> ConfigurationError:
    return ConfigurationError(f"effect {text!r}: {why}")


def _split_items(body: str) -> list[str]:
    """Split ``a=1,b=[1,2,3]`` at commas outside brackets."""
    items: list[str] = []
    current: list[str] = []
    depth = 0
    for ch in body:
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        if ch == "," and depth == 0:
            items.append("".join(current))
            current = []
        else:
            current.append(ch)
    items.append("".join(current))
    return [item.strip() for item in items if item.strip()]


def _parse_numbers(text: str, key: str, size: int, where: str) -> tuple[float, ...]:
    raw = text.strip()
    if raw.startswith("[") and raw.endswith("]"):
        raw = raw[1:-1]
    parts = [p for p in re.split(r"[;,\s]+", raw.strip()) if p]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise _fail(where, f"{key} is {text!r}, expected {_shape_text(size)}") from None
    if len(values) != size or not all(math.isfinite(v) for v in values):
        raise _fail(where, f"{key} is {text!r}, expected {_shape_text(size)}")
    return values


def _shape_text(size: int) -> str:
    return "a finite number" if size == 1 else "3 finite numbers like [0,0.004,0] or 0;0.004;0"


def _check_param(cause: str, name: str, value: Any, where: str) -> str | int:
    rule = CAUSES[cause].params[name]
    if rule is int:
        try:
            number = int(str(value))
        except ValueError:
            raise _fail(where, f"{name} is {value!r}, expected a 1-based joint number") from None
        if number < 1:
            raise _fail(where, f"{name} is {number}, expected a 1-based joint number (>= 1)")
        return number
    if rule is str:
        text = str(value).strip()
        if not text:
            raise _fail(where, f"{name} is empty, expected a fiducial name")
        return text
    allowed = rule if isinstance(rule, tuple) else ()
    if str(value) not in allowed:
        raise _fail(where, f"{name} is {value!r}, expected one of {', '.join(allowed)}")
    return str(value)


DRIVERS = ("temperature_c", "lmst_h", "roll_rad", "pitch_rad")
"""Pose factors an effect may follow, besides the joint columns ``joint1`` ... ``jointN``."""


def _check_driver(driver: Any, where: str) -> str:
    name = str(driver).strip()
    joint = name.startswith("joint") and name[5:].isdigit() and int(name[5:]) >= 1
    if name not in DRIVERS and not joint:
        raise _fail(where, f"driver is {driver!r}, expected one of {', '.join(DRIVERS)} or jointN")
    return name


def _build(
    cause: str,
    params: Mapping[str, Any],
    estimate: Any,
    onset_sol: Any,
    drift: Any,
    where: str,
    drive: Mapping[str, Any] | None = None,
) -> Effect:
    if cause not in CAUSES:
        raise _fail(where, f"unknown cause {cause!r}, expected one of {', '.join(CAUSES)}")
    kind = CAUSES[cause]
    unknown = sorted(set(params) - set(kind.params))
    if unknown:
        raise _fail(where, f"unknown parameter {unknown[0]!r} for {cause}")
    missing = sorted(set(kind.params) - set(params))
    if missing:
        raise _fail(where, f"{cause} needs parameter {missing[0]!r}")
    checked = tuple(sorted((k, _check_param(cause, k, v, where)) for k, v in params.items()))

    def numbers(value: Any, key: str) -> tuple[float, ...]:
        if isinstance(value, str):
            return _parse_numbers(value, key, kind.size, where)
        flat = np.atleast_1d(np.asarray(value, dtype=object)).tolist()
        return _parse_numbers(";".join(str(v) for v in flat), key, kind.size, where)

    drive = dict(drive or {})
    driver = drive.get("driver")
    if (driver is None) != (drive.get("per_unit") is None):
        raise _fail(where, "driver and per_unit must be given together")
    if driver is None and drive.get("reference") is not None:
        raise _fail(where, "reference needs a driver")
    if estimate is None and drift is None and driver is None:
        raise _fail(where, f"{cause} needs {kind.estimate} (or drift_per_sol, or a driver)")
    value = numbers(estimate, kind.estimate) if estimate is not None else (0.0,) * kind.size
    rate = numbers(drift, "drift_per_sol") if drift is not None else None
    per_unit = numbers(drive["per_unit"], "per_unit") if driver is not None else None
    reference = 0.0
    if drive.get("reference") is not None:
        reference = _parse_numbers(str(drive["reference"]), "reference", 1, where)[0]
    onset: int | None = None
    if onset_sol is not None:
        try:
            onset = int(str(onset_sol))
        except ValueError:
            raise _fail(where, f"onset_sol is {onset_sol!r}, expected a whole sol number") from None
        if onset < 0:
            raise _fail(where, f"onset_sol is {onset}, expected a sol >= 0")
    name = _check_driver(driver, where) if driver is not None else None
    period, wave = drive.get("period_sol"), str(drive.get("wave") or "square")
    if wave not in ("square", "sine"):
        raise _fail(where, f"wave is {wave!r}, expected square or sine")
    if drive.get("wave") is not None and period is None:
        raise _fail(where, "wave needs period_sol")
    period_sol = None
    if period is not None:
        period_sol = _parse_numbers(str(period), "period_sol", 1, where)[0]
        if period_sol <= 0:
            raise _fail(where, f"period_sol is {period!r}, expected a positive number of sols")
    return Effect(cause, checked, value, onset, rate, name, per_unit, reference, period_sol, wave)


def parse_effect(text: str) -> Effect:
    """Parse ``cause:key=value,...`` into an :class:`Effect`.

    Raises
    ------
    ConfigurationError
        Naming the text and what was wrong (unknown cause or key, bad number, missing part).
    """
    cause, sep, body = text.strip().partition(":")
    cause = cause.strip()
    if not sep and cause not in CAUSES:
        raise _fail(text, "expected 'cause:key=value,...'")
    values: dict[str, str] = {}
    for item in _split_items(body):
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise _fail(text, f"item {item!r} is not key=value")
        if key in values:
            raise _fail(text, f"{key} is given twice")
        values[key] = value.strip()
    if cause not in CAUSES:
        raise _fail(text, f"unknown cause {cause!r}, expected one of {', '.join(CAUSES)}")
    kind = CAUSES[cause]
    estimate = values.pop(kind.estimate, None)
    onset = values.pop("onset_sol", None)
    drift = values.pop("drift_per_sol", None)
    keys = ("driver", "per_unit", "reference", "period_sol", "wave")
    drive = {k: values.pop(k, None) for k in keys}
    return _build(cause, values, estimate, onset, drift, text, drive)


def parse_effects(texts: Iterable[str]) -> tuple[Effect, ...]:
    """Parse several effect strings (see :func:`parse_effect`)."""
    return tuple(parse_effect(t) for t in texts)


def effect_to_dict(effect: Effect) -> dict[str, Any]:
    """The effect in the report's vocabulary: cause, params, estimate, onset_sol, drift."""
    kind = effect.kind

    def shaped(values: tuple[float, ...]) -> float | list[float]:
        return values[0] if kind.size == 1 else list(values)

    out: dict[str, Any] = {
        "cause": effect.cause,
        "params": dict(effect.params),
        "estimate": {kind.estimate: shaped(effect.estimate)},
        "onset_sol": effect.onset_sol,
        "drift_per_sol": None if effect.drift_per_sol is None else shaped(effect.drift_per_sol),
    }
    if effect.driver is not None and effect.per_unit is not None:
        out["driver"] = {
            "factor": effect.driver,
            "reference": effect.reference,
            "per_unit": {kind.estimate: shaped(effect.per_unit)},
        }
    if effect.period_sol is not None:
        out["period_sol"] = effect.period_sol
        out["wave"] = effect.wave
    return out


def effect_from_dict(data: Mapping[str, Any]) -> Effect:
    """Inverse of :func:`effect_to_dict`."""
    cause = str(data.get("cause", ""))
    where = f"{cause}:{data!r}"
    if cause not in CAUSES:
        raise _fail(where, f"unknown cause {cause!r}, expected one of {', '.join(CAUSES)}")
    key = CAUSES[cause].estimate
    estimate = dict(data.get("estimate") or {}).get(key)
    driver = data.get("driver")
    drive: dict[str, Any] = {"period_sol": data.get("period_sol"), "wave": data.get("wave")}
    if driver:
        drive |= {
            "driver": driver.get("factor"),
            "per_unit": dict(driver.get("per_unit") or {}).get(key),
            "reference": driver.get("reference"),
        }
    return _build(
        cause,
        dict(data.get("params") or {}),
        estimate,
        data.get("onset_sol"),
        data.get("drift_per_sol"),
        where,
        drive,
    )


def effect_value(
    effect: Effect, sol: float, factors: Mapping[str, float] | None = None
) -> FloatArray:
    """Size of ``effect`` at ``sol``: zeros before the onset, else estimate + drift * elapsed,
    plus per_unit * (factor - reference) for a driven effect.

    Raises
    ------
    ConfigurationError
        When the effect is driven and ``factors`` lacks its driver.
    """
    start = 0 if effect.onset_sol is None else effect.onset_sol
    if sol < start:
        return np.zeros(len(effect.estimate))
    value = np.asarray(effect.estimate, dtype=np.float64)
    if effect.drift_per_sol is not None:
        value = value + np.asarray(effect.drift_per_sol, dtype=np.float64) * (sol - start)
    if effect.driver is not None and effect.per_unit is not None:
        if factors is None or effect.driver not in factors:
            known = sorted(factors or {})
            raise ConfigurationError(
                f"effect {effect.cause}: driver is {effect.driver!r}, the pose has {known}"
            )
        x = float(factors[effect.driver]) - effect.reference
        value = value + np.asarray(effect.per_unit, dtype=np.float64) * x
    if effect.period_sol is not None:
        phase = 2.0 * math.pi * (sol - start) / effect.period_sol
        value = value * (math.sin(phase) if effect.wave == "sine" else _square(phase))
    return value


def _square(phase: float) -> float:
    return 1.0 if math.sin(phase) >= 0.0 else -1.0


def effects_at(
    effects: Sequence[Effect], sol: float, factors: Mapping[str, float] | None = None
) -> list[tuple[Effect, FloatArray]]:
    """The effects present at ``sol`` (and pose ``factors``; non-zero size) with their sizes."""
    out = []
    for effect in effects:
        value = effect_value(effect, sol, factors)
        if np.any(value != 0.0):
            out.append((effect, value))
    return out
