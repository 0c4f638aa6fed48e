"""The batch report as an analyst reads it at the terminal.

Each function takes a section of report.json (``spec/dataset-v1.md``, "The batch report") and
returns printed lines, in readable units: angles in mrad (and degrees), lengths in mm. So
``kvres run``, ``kvres diagnose``, ``kvres refit`` and ``kvres simulate`` (the effects it
hides) say the same thing the same way.

>>> finding_lines(1, {"cause": "joint_offset", "params": {"joint": 3},
...     "estimate": {"offset_rad": 0.004}, "stderr": {"offset_rad": 0.00015},
...     "onset_sol": 199, "drift_per_sol": None, "gain": 0.87})[0]
' 1. joint_offset of joint 3: offset +4.000 ± 0.150 mrad (+0.229°)'
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = [
    "cause_label",
    "diagnosis_lines",
    "effect_lines",
    "estimate_text",
    "finding_lines",
    "model_set_lines",
    "refit_lines",
    "run_summary",
    "unexplained_lines",
]

#: estimate key -> (label, display unit, factor from SI to the display unit)
_UNITS: Mapping[str, tuple[str, str, float]] = {
    "rotation_rad": ("rotation", "mrad", 1e3),
    "offset_rad": ("offset", "mrad", 1e3),
    "translation_m": ("translation", "mm", 1e3),
    "delta_m": ("length change", "mm", 1e3),
    "compliance_rad_per_nm": ("compliance", "mrad/N·m", 1e3),
}

#: pose factor (a poses.csv column) -> its unit, for "per unit" of a driver
_FACTOR_UNITS: Mapping[str, str] = {
    "temperature_c": "°C",
    "lmst_h": "h",
    "roll_rad": "rad",
    "pitch_rad": "rad",
    "sol": "sol",
}


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _num(value: Any, fmt: str = "{:.2f}") -> str:
    return fmt.format(value) if _finite(value) else "n/a"


def cause_label(cause: str, params: Mapping[str, Any]) -> str:
    """``joint_offset of joint 3``, ``camera_rotation of the right camera``, ..."""
    if "camera" in params:
        camera = params["camera"]
        where = "both cameras (head)" if camera == "head" else f"the {camera} camera"
        return f"{cause} of {where}"
    if "joint" in params:
        term = f" ({params['term']} term)" if "term" in params else ""
        return f"{cause} of joint {params['joint']}{term}"
    if "fiducial" in params:
        return f"{cause} of fiducial {params['fiducial']}"
    return cause


def _scaled(value: Any, factor: float, signed: bool = True) -> str:
    fmt = "{:+.3f}" if signed else "{:.3f}"
    if isinstance(value, list | tuple):
        return "(" + ", ".join(_num(factor * v, fmt) if _finite(v) else "n/a" for v in value) + ")"
    return _num(factor * value, fmt) if _finite(value) else "n/a"


def _degrees(key: str, value: Any) -> str:
    if not key.endswith("_rad") or key.startswith("compliance"):
        return ""
    if isinstance(value, list | tuple):
        if not all(_finite(v) for v in value):
            return ""
        return f" (|{_UNITS[key][0]}| {math.degrees(math.sqrt(sum(v * v for v in value))):.3f}°)"
    return f" ({math.degrees(value):+.3f}°)" if _finite(value) else ""


def estimate_text(key: str, value: Any, stderr: Any = None) -> str:
    """``offset +4.000 ± 0.150 mrad (+0.229°)``: an estimate in its display unit."""
    label, unit, factor = _UNITS.get(key, (key, key.rsplit("_", 1)[-1], 1.0))
    text = f"{label} {_scaled(value, factor)}"
    if stderr is not None:
        text += f" ± {_scaled(stderr, factor, signed=False)}"
    return f"{text} {unit}{_degrees(key, value)}"


def _timing(entry: Mapping[str, Any], key: str) -> str:
    onset = entry.get("onset_sol")
    span = entry.get("onset_sol_range")
    text = "present throughout" if onset is None else f"from sol {onset}"
    if onset is not None and isinstance(span, list | tuple) and len(span) == 2:
        text += f" (95 % range {span[0]}-{span[1]})"
    drift = entry.get("drift_per_sol")
    if drift is not None:
        _, unit, factor = _UNITS.get(key, (key, key, 1.0))
        se = entry.get("drift_stderr")
        spread = "" if se is None else f" ± {_scaled(se, factor, signed=False)}"
        text += f", drifting {_scaled(drift, factor)}{spread} {unit} per sol"
    return text


def _driver(driver: Mapping[str, Any], key: str) -> str:
    factor_name = str(driver.get("factor"))
    unit = _FACTOR_UNITS.get(factor_name, "rad" if factor_name.startswith("joint") else "unit")
    _, shown, scale = _UNITS.get(key, (key, key, 1.0))
    per = (driver.get("per_unit") or {}).get(key)
    se = (driver.get("per_unit_stderr") or {}).get(key)
    spread = "" if se is None else f" ± {_scaled(se, scale, signed=False)}"
    reference = driver.get("reference")
    about = f" about {factor_name} = {_num(reference, '{:g}')} {unit}" if _finite(reference) else ""
    return f"follows {factor_name}: {_scaled(per, scale)}{spread} {shown} per {unit}{about}"


def finding_lines(
    rank: int, finding: Mapping[str, Any], *, baseline_mm: float | None = None
) -> list[str]:
    """One finding of the report: what, how large ± its standard error, when, why, the gain."""
    estimate = dict(finding.get("estimate") or {})
    (key,) = estimate or {"estimate": None}
    stderr = (finding.get("stderr") or {}).get(key)
    lines = [
        f"{rank:2d}. {cause_label(finding['cause'], finding.get('params') or {})}: "
        f"{estimate_text(key, estimate.get(key), stderr)}"
    ]
    lines.append(f"    {_timing(finding, key)}")
    driver = finding.get("driver")
    if isinstance(driver, Mapping) and driver.get("factor"):
        params = finding.get("params") or {}
        own_angle = finding["cause"] == "joint_offset" and driver["factor"] == (
            f"joint{params.get('joint')}"
        )
        lines.append(
            f"    {_driver(driver, key)}" + (" (an encoder scale error)" if own_angle else "")
        )
    after, gain = finding.get("test_mean_mm_after"), finding.get("gain")
    if gain is not None or after is not None:
        before = f"{_num(baseline_mm)} -> " if _finite(baseline_mm) else ""
        p = finding.get("p_value")
        lines.append(
            f"    gain {_num(gain)}: held-out mean residual {before}{_num(after)} mm"
            + (f" (p = {p:.2g})" if _finite(p) else "")
        )
    for other in finding.get("confounded_with") or []:
        (okey,) = other.get("estimate") or {"estimate": None}
        lines.append(
            f"    or, as well: {cause_label(other['cause'], other.get('params') or {})}, "
            f"{estimate_text(okey, (other.get('estimate') or {}).get(okey))}"
        )
    return lines


def unexplained_lines(unexplained: Mapping[str, Any] | None) -> list[str]:
    """The ``unexplained`` verdict: is anything left beyond the detector's noise?"""
    if not unexplained:
        return []
    rms, noise = unexplained.get("test_rms_px"), unexplained.get("noise_rms_px")
    p = unexplained.get("p_value")
    figures = f"held-out RMS {_num(rms, '{:.3f}')} px against noise {_num(noise, '{:.3f}')} px" + (
        f", p = {p:.2g}" if _finite(p) else ""
    )
    if not unexplained.get("significant"):
        return [f"unexplained: nothing beyond detection noise ({figures})"]
    lines = [f"unexplained: the model still misses something ({figures})"]
    factor = unexplained.get("strongest_factor")
    if factor:
        corr = unexplained.get("correlation")
        lines.append(
            f"    what is left follows {factor} most closely"
            + (f" (correlation {corr:+.2f})" if _finite(corr) else "")
        )
    return lines


def diagnosis_lines(diagnosis: Mapping[str, Any]) -> list[str]:
    """The ``diagnosis`` section: the nominal model's held-out figures, findings, verdict."""
    name = diagnosis.get("model_set", "?")
    if diagnosis.get("ok") is False:
        return [f"diagnosis of {name}: none ({diagnosis.get('reason')})"]
    base = diagnosis.get("baseline") or {}
    baseline_mm = base.get("test_mean_mm")
    lines = [
        f"diagnosis of {name}: nominal model held-out mean residual {_num(baseline_mm)} mm, "
        f"image RMS {_num(base.get('train_rms_px'))} px training, "
        f"{_num(base.get('test_rms_px'))} px held out"
    ]
    findings = diagnosis.get("findings") or []
    if not findings:
        lines.append("    no effect found beyond noise")
    for rank, finding in enumerate(findings, start=1):
        lines.extend(finding_lines(rank, finding, baseline_mm=baseline_mm))
    for dropped in diagnosis.get("not_confirmed") or []:
        lines.append(
            "    not confirmed (no better on held-out data): "
            f"{cause_label(dropped['cause'], dropped.get('params') or {})}, "
            f"gain {_num(dropped.get('gain'))}"
        )
    lines.extend(unexplained_lines(diagnosis.get("unexplained")))
    return lines


def model_set_lines(
    model_sets: Mapping[str, Mapping[str, Any]], *, spec_mm: float | None = None
) -> list[str]:
    """A table of ``model_sets``: counts and residual statistics against the spec."""
    over = "over spec" if spec_mm is None else f"over {spec_mm:g} mm"
    head = ["model set", "detected", "accepted", "mean mm", "median mm", "p95 mm", over]
    rows = [
        [
            name,
            str(s.get("detected", 0)),
            str(s.get("accepted", 0)),
            _num(s.get("mean_mm")),
            _num(s.get("median_mm")),
            _num(s.get("p95_mm")),
            _num(s.get("frac_over_spec"), "{:.1%}"),
        ]
        for name, s in model_sets.items()
    ]
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = []
    for r in [head, *rows]:
        cells = [c.rjust(w) for c, w in zip(r[1:], widths[1:], strict=True)]
        lines.append("  ".join([r[0].ljust(widths[0]), *cells]))
    for name, s in model_sets.items():
        o = s.get("orientation")
        if isinstance(o, Mapping):
            lines.append(
                f"{name} orientation residual over {o.get('measured')} poses: mean "
                f"{_num(o.get('mean_deg'))}°, median {_num(o.get('median_deg'))}°, p95 "
                f"{_num(o.get('p95_deg'))}°, {_num(o.get('frac_over_spec'), '{:.1%}')} over spec"
            )
    return lines


def refit_lines(refit: Mapping[str, Any] | None) -> list[str]:
    """The ``refit`` section: what was refitted on what, and the held-out residual before/after."""
    if not refit:
        return ["refit: none (too few accepted poses on one side of the split)"]
    train, test = refit.get("train") or {}, refit.get("test") or {}
    window = f" up to sol {train['sol_max']}" if "sol_max" in train else ""
    return [
        f"refit {refit.get('from_model_set')} -> {refit.get('new_model_set')} on "
        f"{train.get('poses')} training poses{window}: held-out mean residual "
        f"{_num(test.get('mean_mm_before'))} -> {_num(test.get('mean_mm_after'))} mm "
        f"over {test.get('poses')} held-out poses"
    ]


def effect_lines(effects: Sequence[Mapping[str, Any]]) -> list[str]:
    """Hidden effects (the simulator's truth) in the words of a finding, without errors."""
    lines = []
    for rank, effect in enumerate(effects, start=1):
        (key,) = effect.get("estimate") or {"estimate": None}
        lines.append(
            f"{rank:2d}. {cause_label(effect['cause'], effect.get('params') or {})}: "
            f"{estimate_text(key, effect['estimate'][key])}, {_timing(effect, key)}"
        )
    return lines


def run_summary(
    report: Mapping[str, Any], *, spec_mm: float | None = None, written: Sequence[str] = ()
) -> str:
    """What ``kvres run`` prints: model sets, refit, diagnosis, and where the files are."""
    lines = [f"dataset {report.get('dataset')}: {report.get('poses')} poses"]
    lines.extend(model_set_lines(report.get("model_sets") or {}, spec_mm=spec_mm))
    if "refit" in report or "diagnosis" in report:
        lines.extend(refit_lines(report.get("refit")))
    if "diagnosis" in report:
        lines.extend(diagnosis_lines(report["diagnosis"]))
    if written:
        lines.append("wrote " + " and ".join(written))
    return "\n".join(lines) + "\n"
