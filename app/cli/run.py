"""``kvres run DATASET --out DIR [--model-set S]``: the whole loop on a dataset, no server.

Every model set goes through the pipeline; it writes ``DIR/report.json`` (``spec/dataset-v1.md``,
"The batch report"), the detection table of each model set (``DIR/detections/SET.{csv,json}``)
and the cleaned export ``DIR/export/`` of the primary model set. The refit
(:func:`app.cli.refit.refit_section`) and the diagnosis (:func:`app.cli.diagnose.report_section`)
add their report sections through :func:`kvres_core.report.export.build_report`'s ``sections``.
It prints the report's summary (:func:`app.cli.report_text.run_summary`): the model sets
against the spec, the refit's before and after, each finding in readable units, and where the
files are.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, TextIO

from app.cli.datasets import detect_with_progress, open_dataset
from app.cli.diagnose import report_section
from app.cli.progress import stage
from app.cli.refit import refit_section
from app.cli.report_text import run_summary
from kvres_core.pipeline import PoseResult
from kvres_core.report.export import (
    build_report,
    detection_rows,
    write_detections,
    write_export,
    write_report,
)

__all__ = ["batch_run", "cmd_run"]


def batch_run(
    dataset_path: str | Path,
    out_dir: str | Path,
    *,
    model_set: str | None = None,
    workers: int | None = None,
    stdout: TextIO | None = None,
) -> dict[str, Any]:
    """Every model set through the pipeline, report.json and the export; returns the report."""
    dataset, primary = open_dataset(dataset_path, model_set=model_set, need_poses="run")
    out = Path(out_dir)
    (out / "detections").mkdir(parents=True, exist_ok=True)
    names = [f.name for f in dataset.fiducials]
    results_by_set: dict[str, list[PoseResult]] = {}
    for name in sorted(dataset.model_sets, key=lambda n: (n != primary, n)):
        results = detect_with_progress(dataset, name, workers)
        results_by_set[name] = results
        write_detections(
            detection_rows(results, names),
            out / "detections" / f"{name}.csv",
            out / "detections" / f"{name}.json",
            dataset=dataset.meta.name,
            model_set=name,
        )
    write_export(dataset, results_by_set[primary], out / "export")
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


def cmd_run(args: argparse.Namespace) -> int:
    """``kvres run``: the summary, nothing (``--quiet``) or report.json (``--json``)."""
    batch_run(
        args.dataset,
        args.out,
        model_set=args.model_set,
        workers=args.workers,
        stdout=None if args.quiet or args.json else sys.stdout,
    )
    if args.json:
        sys.stdout.write(Path(args.out, "report.json").read_text(encoding="utf-8"))
    return 0
