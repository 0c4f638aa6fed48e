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

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from app.cli.datasets import detect_with_progress, open_dataset
from app.cli.progress import stage
from app.cli.report_text import diagnosis_lines
from kvres_core.diagnosis.results import (
    DatasetDiagnosis,
    diagnose_results,
    diagnosis_section,
    save_extended_model,
    structure_data,
)
from kvres_core.io.dataset import Dataset
from kvres_core.pipeline import PoseResult

__all__ = [
    "batch_diagnose",
    "cmd_diagnose",
    "diagnosis_folder",
    "format_diagnosis",
    "report_section",
]


def report_section(
    dataset: Dataset, results: Sequence[PoseResult], *, model_set: str
) -> dict[str, Any]:
    """The ``diagnosis`` section of report.json for the primary model set's results."""
    return diagnosis_section(diagnose_results(dataset, results, model_set=model_set))


def format_diagnosis(result: DatasetDiagnosis) -> str:
    """The diagnosis as printed by ``kvres diagnose`` (:mod:`app.cli.report_text`)."""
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


def batch_diagnose(
    dataset_path: str | Path,
    *,
    model_set: str | None = None,
    out: str | Path | None = None,
    workers: int | None = None,
    stdout: TextIO | None = None,
) -> DatasetDiagnosis:
    """The diagnosis of a dataset, printed and written (module docs)."""
    path = Path(dataset_path)
    dataset, name = open_dataset(path, model_set=model_set, need_poses="diagnose")
    results = detect_with_progress(dataset, name, workers)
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


def cmd_diagnose(args: argparse.Namespace) -> int:
    """``kvres diagnose``: the summary, nothing (``--quiet``) or diagnosis.json (``--json``)."""
    batch_diagnose(
        args.dataset,
        model_set=args.model_set,
        out=args.out,
        workers=args.workers,
        stdout=None if args.quiet or args.json else sys.stdout,
    )
    if args.json:
        folder = diagnosis_folder(args.dataset, args.out)
        sys.stdout.write((folder / "diagnosis.json").read_text(encoding="utf-8"))
    return 0
