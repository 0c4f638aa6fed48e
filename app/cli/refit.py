"""``kvres refit`` and the ``refit`` section of ``kvres run``: HIPS from the command line.

``kvres refit DATASET --out DIR`` (arguments: :mod:`app.cli.parser`) takes the accepted
detections of a dataset (the pipeline's, detected with the starting model set; or a
``kvres detect`` output with ``--detections``; or the dataset's own measurements.csv with
``--measured``), keeps a data window (sols, data-set tags, resolution), refits both cameras
(:func:`kvres_core.hips.refit_camera_models`) and writes the new model set as JPL text files,
full and half resolution, with provenance:

    DIR/left.cahvore  DIR/right.cahvore  DIR/half/left.cahvore  DIR/half/right.cahvore
    DIR/provenance.json   DIR/refit.json (fits, standard errors, warnings, the comparison)

It then prints the held-out comparison: the residual statistics (count, mean, median, std,
95th percentile, share over the spec) of every model set, the new one included, in each
standard window (:func:`kvres_core.hips.compare.standard_windows`) of the accepted rows outside
the training window. When the window is the whole dataset there is nothing held out and the
table, marked so, is of the training rows.

:func:`refit_section` is what ``kvres run`` adds to report.json (``spec/dataset-v1.md``).
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from app.cli.datasets import detect_with_progress, open_dataset
from app.cli.report_text import refit_lines
from app.core.jsonready import json_ready
from app.services.hips_refit import SUBSETS, refit_pair
from kvres_core.camera.params import Subset
from kvres_core.errors import ConfigurationError
from kvres_core.hips import (
    LOSSES,
    Loss,
    RefitResult,
    mission_refit,
    save_model_set,
)
from kvres_core.hips.compare import compare_model_sets, standard_windows, window_mask
from kvres_core.hips.correspondences import (
    Correspondences,
    correspondences_from_dataset,
    correspondences_from_results,
)
from kvres_core.io.dataset import Dataset, Measurement
from kvres_core.pipeline import PoseResult

__all__ = [
    "batch_refit",
    "cmd_refit",
    "comparison_lines",
    "read_detect_output",
    "refit_section",
]

log = logging.getLogger("kvres.refit")

_STATS = (
    ("count", "n", "{:d}"),
    ("mean_mm", "mean", "{:.2f}"),
    ("median_mm", "median", "{:.2f}"),
    ("std_mm", "std", "{:.2f}"),
    ("p95_mm", "p95", "{:.2f}"),
    ("frac_over_spec", "over spec", "{:.1%}"),
)


# --- kvres run -------------------------------------------------------------------------------


def refit_section(
    dataset: Dataset,
    results: Sequence[PoseResult],
    *,
    model_set: str,
    out_dir: Path | None = None,
) -> dict[str, Any] | None:
    """The ``refit`` section of report.json, from the primary model set's pipeline results.

    A HIPS refit of ``model_set`` (camera poses) on the accepted detections up to the sol
    below which 60% of the accepted poses lie, judged on the later ones
    (:func:`kvres_core.hips.mission_refit`). None, with the reason logged, when there are too
    few accepted poses on either side. With ``out_dir`` the new set is saved in
    ``out_dir/refit/`` (JPL text files and provenance.json).
    """
    data = correspondences_from_results(results, dataset)
    held = mission_refit(data, dataset.model_sets[model_set], spec_mm=dataset.meta.spec_mm)
    if held.report is None:
        log.info("no refit section: %s", held.refit.reason)
        return None
    if out_dir is not None and held.refit.model_set is not None:
        save_model_set(held.refit.model_set, out_dir / "refit", provenance=held.refit.provenance)
    return held.report


# --- the data ----------------------------------------------------------------------------------


def read_detect_output(path: str | Path) -> list[Measurement]:
    """The accepted positions of a ``kvres detect`` output (its .json or .csv file).

    Rows whose ``stereo_verdict`` is ``accepted`` give one :class:`Measurement` per camera.
    """
    source = Path(path)
    if not source.is_file():
        raise ConfigurationError(f"{source}: no such file, expected a kvres detect output")
    rows: list[Mapping[str, Any]]
    if source.suffix.lower() == ".json":
        try:
            document = json.loads(source.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ConfigurationError(f"{source} line {exc.lineno}: not JSON ({exc.msg})") from None
        if not isinstance(document, dict) or document.get("format") != "kvres-detections":
            raise ConfigurationError(f"{source}: format is not 'kvres-detections'")
        rows = list(document.get("detections", []))
    else:
        with source.open(encoding="utf-8", newline="") as handle:
            rows = list(csv.DictReader(handle))
    out = []
    for line, row in enumerate(rows, start=2):
        if row.get("stereo_verdict") != "accepted":
            continue
        camera = row.get("camera")
        if camera not in ("left", "right"):
            raise ConfigurationError(
                f"{source} row {line}: camera is {camera!r}, expected 'left' or 'right'"
            )
        try:
            sample, position = float(row["detected_sample"]), float(row["detected_line"])
            score = row.get("score")
            out.append(
                Measurement(
                    str(row["pose_id"]),
                    "left" if camera == "left" else "right",
                    str(row["fiducial"]),
                    sample,
                    position,
                    float(score) if score not in (None, "") else None,
                )
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigurationError(
                f"{source} row {line}: an accepted detection without a position ({exc})"
            ) from None
    return out


def _accepted(
    dataset: Dataset,
    start: str,
    *,
    detections: str | None,
    measured: bool,
    workers: int | None,
) -> Correspondences:
    if detections is not None:
        found = read_detect_output(detections)
        known = {p.pose_id for p in dataset.poses}
        unknown = sorted({m.pose_id for m in found} - known)
        if unknown:
            raise ConfigurationError(
                f"{detections}: detections of poses the dataset lacks, e.g. {unknown[0]!r}"
            )
        return correspondences_from_dataset(dataset, found)
    if measured:
        return correspondences_from_dataset(dataset)
    results = detect_with_progress(dataset, start, workers)
    return correspondences_from_results(results, dataset)


# --- the table -------------------------------------------------------------------------------


def _cell(key: str, fmt: str, value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return fmt.format(int(value) if key == "count" else value)


def comparison_lines(table: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> list[str]:
    """A text table of :func:`kvres_core.hips.compare.compare_model_sets`: window, model set,
    count, mean, median, std, p95 (mm) and share over the spec."""
    head = ["window", "model set", *(label for _, label, _ in _STATS)]
    body = []
    windows = list(dict.fromkeys(w for per_set in table.values() for w in per_set))
    for window in windows:
        for name, per_set in table.items():
            if window in per_set:
                stats = per_set[window]
                body.append([window, name, *(_cell(k, f, stats.get(k)) for k, _, f in _STATS)])
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]

    def line(cells: Sequence[str]) -> str:
        left = [c.ljust(w) for c, w in zip(cells[:2], widths[:2], strict=True)]
        right = [c.rjust(w) for c, w in zip(cells[2:], widths[2:], strict=True)]
        return "  ".join(left + right).rstrip()

    return [line(head), "  ".join("-" * w for w in widths), *(line(r) for r in body)]


# --- kvres refit -------------------------------------------------------------------------------


def batch_refit(
    dataset_path: str | Path,
    out_dir: str | Path,
    *,
    model_set: str | None = None,
    subset: Subset = "pose+intrinsics",
    sol_min: int | None = None,
    sol_max: int | None = None,
    data_sets: Sequence[str] | None = None,
    resolution: str | None = None,
    loss: Loss = "linear",
    weights: str = "unity",
    target_m: Sequence[float] | None = None,
    name: str = "hips",
    detections: str | None = None,
    measured: bool = False,
    workers: int | None = None,
    stdout: TextIO | None = None,
) -> RefitResult:
    """Refit a model set on a data window, save it, print the comparison.

    Raises :class:`~kvres_core.errors.ConfigurationError` (one line for the CLI) for bad
    options and when the refit cannot be made (too few accepted detections in the window).
    """
    if subset not in SUBSETS:
        raise ConfigurationError(f"subset must be one of {', '.join(SUBSETS)}, got {subset!r}")
    if loss not in LOSSES:
        raise ConfigurationError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
    dataset, start_name = open_dataset(dataset_path, model_set=model_set)
    if name in dataset.model_sets:
        raise ConfigurationError(
            f"the new model set needs a name the dataset does not use; {name!r} is taken "
            "(choose one with --name)"
        )
    start = dataset.model_sets[start_name]
    data = _accepted(dataset, start_name, detections=detections, measured=measured, workers=workers)
    window = {
        "sol_min": sol_min,
        "sol_max": sol_max,
        "data_sets": None if data_sets is None else list(data_sets),
        "resolution": resolution,
    }
    mask = window_mask(data, **window)  # type: ignore[arg-type]
    train = data.select(mask)
    if len(train) == 0:
        raise ConfigurationError(
            f"no accepted detection in the window {_describe(window)} "
            f"({len(data)} accepted in the dataset)"
        )
    source = (
        f"detections {detections}" if detections else "measurements.csv" if measured else "pipeline"
    )
    result, described = refit_pair(
        train,
        start,
        subset=subset,
        weights=weights,
        target_m=target_m,
        loss=loss,
        name=name,
        provenance={
            "dataset": dataset.meta.name,
            "rig": dataset.meta.rig,
            "window": {k: v for k, v in window.items() if v is not None},
            "detections": source,
            "job": "kvres refit",
        },
        spec_mm=dataset.meta.spec_mm,
    )
    for warning in result.warnings:
        log.warning("%s", warning)
    if not result.ok or result.model_set is None:
        raise ConfigurationError(f"no model set was made: {result.reason}")
    out = Path(out_dir)
    save_model_set(result.model_set, out, provenance=result.provenance)
    held_out = ~mask if np.any(~mask) else mask
    test = data.select(held_out)
    sets = {**dataset.model_sets, name: result.model_set}
    table = compare_model_sets(test, sets, standard_windows(test), spec_mm=dataset.meta.spec_mm)
    document = {
        **result.as_dict(),
        "comparison": {"held_out": bool(np.any(~mask)), "rows": len(test), "table": table},
    }
    text = json.dumps(json_ready(document), indent=2, allow_nan=False)
    (out / "refit.json").write_text(text + "\n", encoding="utf-8")
    if stdout is not None:
        fits = [f for f in (result.left, result.right) if f is not None]
        rms = ", ".join(
            f"{f.camera} {f.rms_before_px:.2f} -> {f.rms_after_px:.2f} px" for f in fits
        )
        stdout.write(
            f"refit {start_name} -> {name} ({subset}, {described}, loss {loss}) on "
            f"{len(train)} accepted detections of {int(train.poses.size)} poses; image RMS "
            f"{rms}; wrote {out}\n"
        )
        what = "held-out" if np.any(~mask) else "training (nothing held out)"
        stdout.write(f"residual of the {what} rows ({len(test)}), mm:\n")
        stdout.write("\n".join(comparison_lines(table)) + "\n")
        summary = _summary_lines(table, start_name, name, int(train.poses.size), what)
        stdout.write("\n".join(summary) + "\n")
    return result


def _summary_lines(
    table: Mapping[str, Mapping[str, Mapping[str, Any]]],
    start: str,
    new: str,
    n_train: int,
    what: str,
) -> list[str]:
    before = table.get(start, {}).get("all", {})
    after = table.get(new, {}).get("all", {})
    section = {
        "from_model_set": start,
        "new_model_set": new,
        "train": {"poses": n_train},
        "test": {
            "poses": before.get("count"),
            "mean_mm_before": before.get("mean_mm"),
            "mean_mm_after": after.get("mean_mm"),
        },
    }
    lines = refit_lines(section)
    if what != "held-out":
        lines.append("    (nothing held out: the figures are of the training rows)")
    return lines


def _describe(window: Mapping[str, Any]) -> str:
    parts = [f"{k}={v}" for k, v in window.items() if v is not None]
    return "(" + (", ".join(parts) or "everything") + ")"


def cmd_refit(args: argparse.Namespace) -> int:
    """``kvres refit``: the summary, nothing (``--quiet``) or refit.json (``--json``)."""
    batch_refit(
        args.dataset,
        args.out,
        model_set=args.model_set,
        subset=args.subset,
        sol_min=args.sol_min,
        sol_max=args.sol_max,
        data_sets=args.data_set or None,
        resolution=args.resolution,
        loss=args.loss,
        weights=args.weights,
        target_m=args.target,
        name=args.name,
        detections=args.detections,
        measured=args.measured,
        workers=args.workers,
        stdout=None if args.quiet or args.json else sys.stdout,
    )
    if args.json:
        sys.stdout.write(Path(args.out, "refit.json").read_text(encoding="utf-8"))
    return 0
