"""``kvres detect`` and ``kvres run``: the batch pipeline over a dataset, without a server.

``kvres detect DATASET [--model-set S] [--out FILE]`` writes the detection table of one model
set (default: the primary one) as ``FILE.csv`` and ``FILE.json`` (default
``DATASET-detections.{csv,json}`` in the working directory).

``kvres run DATASET --out DIR [--model-set S]`` runs every model set through the pipeline and
writes ``DIR/report.json`` (``spec/dataset-v1.md``, "The batch report"), the detection table of
each model set (``DIR/detections/SET.{csv,json}``) and the cleaned export ``DIR/export/`` of
the primary model set. Later stages add their report sections in :func:`run_dataset` through
:func:`kvres_core.report.export.build_report`'s ``sections``. It prints the report's summary
(:func:`app.report_text.run_summary`): the model sets against the spec, the refit's before and
after, each finding in readable units, and where the files are.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, TextIO

from app.diagnose import report_section
from app.progress import progress_bar, stage
from app.refit import refit_section
from app.report_text import run_summary
from kvres_core.errors import ConfigurationError
from kvres_core.io.dataset import Dataset, read_dataset
from kvres_core.pipeline import PoseResult, process_dataset
from kvres_core.report.export import (
    build_report,
    detection_rows,
    primary_model_set,
    write_detections,
    write_export,
    write_report,
)

__all__ = ["detect_dataset", "output_paths", "run_dataset"]

log = logging.getLogger("kvres.batch")


def _primary(dataset: Dataset, requested: str | None) -> str:
    try:
        return primary_model_set(dataset, requested)
    except KeyError as exc:
        raise ConfigurationError(str(exc.args[0])) from None


def _process(dataset: Dataset, model_set: str, workers: int | None) -> list[PoseResult]:
    with progress_bar(f"detect {model_set}") as progress:
        results = process_dataset(
            dataset, model_set_name=model_set, max_workers=workers, progress=progress
        )
    failed = [r for r in results if not r.ok]
    log.info(
        "model set %s: %d poses, %d failed%s",
        model_set,
        len(results),
        len(failed),
        f" (first: {failed[0].pose_id}: {failed[0].reason})" if failed else "",
    )
    return results


def output_paths(dataset_path: Path, out: str | None) -> tuple[Path, Path]:
    """The CSV and JSON files of ``kvres detect``: ``OUT`` with .csv and .json (a suffix of
    either is dropped first), or ``DATASETNAME-detections`` in the working directory."""
    if out is None:
        base = Path(f"{dataset_path.resolve().name}-detections")
    else:
        base = Path(out)
        if base.suffix.lower() in (".csv", ".json"):
            base = base.with_suffix("")
    return base.with_name(base.name + ".csv"), base.with_name(base.name + ".json")


def detect_dataset(
    dataset_path: str | Path,
    *,
    model_set: str | None = None,
    out: str | None = None,
    workers: int | None = None,
    stdout: TextIO | None = None,
) -> int:
    """``kvres detect``: the detection table of one model set as CSV and JSON."""
    path = Path(dataset_path)
    dataset = read_dataset(path)
    for problem in dataset.problems:
        log.warning("%s", problem)
    name = _primary(dataset, model_set)
    results = _process(dataset, name, workers)
    csv_path, json_path = output_paths(path, out)
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    rows = detection_rows(results, [f.name for f in dataset.fiducials])
    write_detections(rows, csv_path, json_path, dataset=dataset.meta.name, model_set=name)
    if stdout is not None:
        found = sum(f.ok for r in results for f in r.fiducials)
        accepted = sum(f.accepted for r in results for f in r.fiducials)
        stdout.write(
            f"{len(results)} poses with model set {name}: {found} found, {accepted} accepted; "
            f"wrote {csv_path} and {json_path}\n"
        )
    return 0


def run_dataset(
    dataset_path: str | Path,
    out_dir: str | Path,
    *,
    model_set: str | None = None,
    workers: int | None = None,
    stdout: TextIO | None = None,
) -> dict[str, Any]:
    """``kvres run``: every model set through the pipeline, report.json and the export.

    Returns the report document.
    """
    dataset = read_dataset(Path(dataset_path))
    for problem in dataset.problems:
        log.warning("%s", problem)
    primary = _primary(dataset, model_set)
    if not dataset.poses:
        raise ConfigurationError(f"{dataset.path}: no pose could be read, nothing to run")
    out = Path(out_dir)
    (out / "detections").mkdir(parents=True, exist_ok=True)
    names = [f.name for f in dataset.fiducials]
    results_by_set: dict[str, list[PoseResult]] = {}
    for name in sorted(dataset.model_sets, key=lambda n: (n != primary, n)):
        results = _process(dataset, name, workers)
        results_by_set[name] = results
        write_detections(
            detection_rows(results, names),
            out / "detections" / f"{name}.csv",
            out / "detections" / f"{name}.json",
            dataset=dataset.meta.name,
            model_set=name,
        )
    write_export(dataset, results_by_set[primary], out / "export")
    # refit and diagnosis sections join here, computed on results_by_set[primary].
    sections: dict[str, Any] = {}
    with stage(f"refit {primary}"):
        refit = refit_section(dataset, results_by_set[primary], model_set=primary, out_dir=out)
    if refit is not None:
        sections["refit"] = refit
    with stage(f"diagnose {primary}"):
        sections["diagnosis"] = report_section(dataset, results_by_set[primary], model_set=primary)
    report = build_report(dataset, results_by_set, sections=sections)
    write_report(report, out / "report.json")
    if stdout is not None:
        written = [str(out / "report.json"), str(out / "export")]
        stdout.write(run_summary(report, spec_mm=dataset.meta.spec_mm, written=written))
    return report
