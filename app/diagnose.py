"""``kvres diagnose``: what the arm and camera models get wrong, the cause, the gain.

``kvres diagnose DATASET [--model-set S] [--out DIR]`` runs the pipeline with the primary
model set (poses that measurements.csv covers skip detection), diagnoses the accepted
detections (:mod:`kvres_core.diagnose_results`), prints the ranked findings and writes
``DIR/diagnosis.json`` (the report's ``diagnosis`` section), ``DIR/structure.json`` (the
residuals against every factor, nominal and extended, for plots) and, when there are
findings, the extended model: ``DIR/arm.json`` and/or the camera model set
``DIR/cameras/S-diagnosed/``. ``DIR`` defaults to ``DATASETNAME-diagnosis`` in the working
directory.

:func:`report_section` is the same diagnosis for ``kvres run``'s report.json.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from app.progress import progress_bar
from kvres_core.dataset import Dataset, read_dataset
from kvres_core.diagnose_results import (
    DatasetDiagnosis,
    diagnose_results,
    diagnosis_section,
    save_extended_model,
    structure_data,
)
from kvres_core.errors import ConfigurationError
from kvres_core.findings import Finding
from kvres_core.pipeline import PoseResult, process_dataset
from kvres_core.report import primary_model_set

__all__ = ["diagnose_dataset", "format_diagnosis", "format_finding", "report_section"]

log = logging.getLogger("kvres.diagnose")


def report_section(
    dataset: Dataset, results: Sequence[PoseResult], *, model_set: str
) -> dict[str, Any]:
    """The ``diagnosis`` section of report.json for the primary model set's results."""
    return diagnosis_section(diagnose_results(dataset, results, model_set=model_set))


def _value(value: float | list[float] | None, digits: int = 3) -> str:
    if value is None:
        return "none"
    if isinstance(value, list):
        return "[" + ", ".join(f"{v:.{digits}g}" for v in value) + "]"
    return f"{value:.{digits}g}"


def _params(params: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in sorted(params.items()))


def format_finding(rank: int, finding: Finding) -> str:
    """One finding as printed lines: cause, estimate ± stderr, onset, drift, gain, group."""
    d = finding.to_dict()
    (key,) = d["estimate"]
    est, se = d["estimate"][key], d["stderr"][key]
    lines = [
        f"{rank}. {d['cause']}({_params(d['params'])}): {key} = {_value(est)} ± {_value(se, 2)}"
    ]
    onset = d["onset_sol"]
    span = d["onset_sol_range"]
    timing = "present throughout" if onset is None else f"onset sol {onset}"
    if onset is not None and span is not None:
        timing += f" (95 % range {span[0]}-{span[1]})"
    drift = d["drift_per_sol"]
    if drift is not None:
        timing += f"; drift {key} per sol = {_value(drift)} ± {_value(d['drift_stderr'], 2)}"
    lines.append(f"   {timing}")
    driver = d["driver"]
    if driver is not None:
        rate, rate_se = driver["per_unit"][key], driver["per_unit_stderr"][key]
        text = (
            f"   follows {driver['factor']}: {key} per unit = {_value(rate)} ± {_value(rate_se, 2)}"
            f" from {_value(driver['reference'])}"
        )
        if finding.encoder_scale:
            text += " (an encoder scale error)"
        lines.append(text)
    after, gain = d["test_mean_mm_after"], d["gain"]
    lines.append(
        f"   held-out mean residual after: {_value(after)} mm, gain {_value(gain, 2)}"
        f" (p = {_value(d['p_value'], 2)})"
    )
    for other in d["confounded_with"]:
        (okey,) = other["estimate"]
        lines.append(
            f"   confounded with {other['cause']}({_params(other['params'])}): "
            f"{okey} = {_value(other['estimate'][okey])}"
        )
    return "\n".join(lines)


def format_diagnosis(result: DatasetDiagnosis) -> str:
    """The diagnosis as printed by ``kvres diagnose``."""
    d = result.diagnosis
    meas = result.measurements
    n = 0 if meas is None else meas.n
    n_train = int(np.sum(d.train))
    lines = [
        f"model set {d.model_set}: {n} accepted detections "
        f"({n_train} for training, {n - n_train} held out)"
    ]
    if not d.ok:
        lines.append(f"no diagnosis: {d.reason}")
        return "\n".join(lines)
    b = d.baseline
    lines.append(
        f"nominal model: training RMS {_value(b.get('train_rms_px'))} px, held-out RMS "
        f"{_value(b.get('test_rms_px'))} px, held-out mean residual "
        f"{_value(b.get('test_mean_mm'))} mm"
    )
    if not d.findings:
        lines.append("no finding: nothing beyond noise")
    for i, finding in enumerate(d.findings, start=1):
        lines.append(format_finding(i, finding))
    for f in d.not_confirmed:
        lines.append(
            f"not confirmed (no better on held-out data): {f.cause.label}, gain {_value(f.gain, 2)}"
        )
    u = d.unexplained
    if u is not None:
        verdict = "still unexplained" if u.significant else "nothing left unexplained"
        lines.append(
            f"{verdict}: held-out RMS {_value(u.test_rms_px)} px against noise "
            f"{_value(u.noise_rms_px)} px (p = {_value(u.p_value, 2)})"
            + (f", follows {u.strongest_factor}" if u.strongest_factor else "")
        )
    return "\n".join(lines)


def _write_json(path: Path, document: Any) -> None:
    path.write_text(json.dumps(document, indent=1, allow_nan=False) + "\n", encoding="utf-8")


def diagnose_dataset(
    dataset_path: str | Path,
    *,
    model_set: str | None = None,
    out: str | Path | None = None,
    workers: int | None = None,
    stdout: TextIO | None = None,
) -> DatasetDiagnosis:
    """``kvres diagnose``: the diagnosis of a dataset, printed and written (module docs)."""
    path = Path(dataset_path)
    dataset = read_dataset(path)
    for problem in dataset.problems:
        log.warning("%s", problem)
    if not dataset.poses:
        raise ConfigurationError(f"{dataset.path}: no pose could be read, nothing to diagnose")
    try:
        name = primary_model_set(dataset, model_set)
    except KeyError as exc:
        raise ConfigurationError(str(exc.args[0])) from None
    with progress_bar(f"detect {name}") as progress:
        results = process_dataset(
            dataset, model_set_name=name, max_workers=workers, progress=progress
        )
    result = diagnose_results(dataset, results, model_set=name)
    folder = Path(out) if out is not None else Path(f"{path.resolve().name}-diagnosis")
    folder.mkdir(parents=True, exist_ok=True)
    _write_json(folder / "diagnosis.json", diagnosis_section(result))
    _write_json(folder / "structure.json", structure_data(result))
    written = [folder / "diagnosis.json", folder / "structure.json"]
    if result.diagnosis.findings:
        extended = save_extended_model(result, folder)
        if extended.arm_path is not None:
            written.append(extended.arm_path)
        if extended.model_set_paths:
            written.append(extended.model_set_paths[0].parent)
    if stdout is not None:
        stdout.write(format_diagnosis(result) + "\n")
        stdout.write("wrote " + ", ".join(str(p) for p in written) + "\n")
    return result
