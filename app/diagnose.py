"""``kvres diagnose``: what the arm and camera models get wrong, the cause, the gain.

``kvres diagnose DATASET [--model-set S] [--out DIR]`` runs the pipeline with the primary
model set (poses that measurements.csv covers skip detection), diagnoses the accepted
detections (:mod:`kvres_core.diagnosis.results`), prints the ranked findings and writes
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
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from app.progress import progress_bar, stage
from app.report_text import diagnosis_lines
from kvres_core.diagnosis.results import (
    DatasetDiagnosis,
    diagnose_results,
    diagnosis_section,
    save_extended_model,
    structure_data,
)
from kvres_core.errors import ConfigurationError
from kvres_core.io.dataset import Dataset, read_dataset
from kvres_core.pipeline import PoseResult, process_dataset
from kvres_core.report.export import primary_model_set

__all__ = ["diagnose_dataset", "diagnosis_folder", "format_diagnosis", "report_section"]

log = logging.getLogger("kvres.diagnose")


def report_section(
    dataset: Dataset, results: Sequence[PoseResult], *, model_set: str
) -> dict[str, Any]:
    """The ``diagnosis`` section of report.json for the primary model set's results."""
    return diagnosis_section(diagnose_results(dataset, results, model_set=model_set))


def format_diagnosis(result: DatasetDiagnosis) -> str:
    """The diagnosis as printed by ``kvres diagnose`` (:mod:`app.report_text`)."""
    d = result.diagnosis
    meas = result.measurements
    n = 0 if meas is None else meas.n
    n_train = int(np.sum(d.train))
    lines = [
        f"model set {d.model_set}: {n} accepted detections "
        f"({n_train} for training, {n - n_train} held out)",
        *diagnosis_lines(diagnosis_section(result)),
    ]
    return "\n".join(lines)


def _write_json(path: Path, document: Any) -> None:
    path.write_text(json.dumps(document, indent=1, allow_nan=False) + "\n", encoding="utf-8")


def diagnosis_folder(dataset_path: str | Path, out: str | Path | None) -> Path:
    """Where ``kvres diagnose`` writes: ``out``, else ``DATASETNAME-diagnosis`` here."""
    if out is not None:
        return Path(out)
    return Path(f"{Path(dataset_path).resolve().name}-diagnosis")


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
    with stage(f"diagnose {name}"):
        result = diagnose_results(dataset, results, model_set=name)
    folder = diagnosis_folder(path, out)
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
