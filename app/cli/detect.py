"""``kvres detect DATASET [--model-set S] [--out FILE]``: the detection table of one model set.

Writes ``FILE.csv`` and ``FILE.json`` (default ``DATASET-detections.{csv,json}`` in the
working directory) with the primary model set unless ``--model-set`` names another.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TextIO

from app.cli.datasets import detect_with_progress, open_dataset
from kvres_core.report.export import detection_rows, write_detections

__all__ = ["batch_detect", "cmd_detect", "output_paths"]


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


def batch_detect(
    dataset_path: str | Path,
    *,
    model_set: str | None = None,
    out: str | None = None,
    workers: int | None = None,
    stdout: TextIO | None = None,
) -> int:
    """The detection table of one model set as CSV and JSON; returns the exit status."""
    path = Path(dataset_path)
    dataset, name = open_dataset(path, model_set=model_set)
    results = detect_with_progress(dataset, name, workers)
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


def cmd_detect(args: argparse.Namespace) -> int:
    """``kvres detect``."""
    return batch_detect(
        args.dataset,
        model_set=args.model_set,
        out=args.out,
        workers=args.workers,
        stdout=None if args.quiet else sys.stdout,
    )
