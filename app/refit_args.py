"""The arguments and handler of ``kvres refit``, kept apart from :mod:`app.refit` so that
``kvres --help`` does not import the refit's numerics."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from app.cli_options import add_output_options

if TYPE_CHECKING:
    from kvres_core.camera.params import Subset

__all__ = ["LOSS_NAMES", "SUBSETS", "WEIGHTS", "add_arguments", "cmd_refit"]

SUBSETS: tuple[Subset, ...] = ("pose", "pose+intrinsics", "all")
WEIGHTS = ("unity", "target", "approach")
LOSS_NAMES = ("linear", "soft_l1", "huber")


def _floats(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in metres, got {text!r}") from None
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected three numbers X,Y,Z, got {text!r}")
    return values


def cmd_refit(args: argparse.Namespace) -> int:
    """The handler of ``kvres refit``: the summary, nothing (``--quiet``) or refit.json."""
    from app.refit import refit_dataset

    refit_dataset(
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
        from pathlib import Path

        sys.stdout.write(Path(args.out, "refit.json").read_text(encoding="utf-8"))
    return 0


def add_arguments(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``refit`` subcommand to the ``kvres`` parser."""
    p = sub.add_parser(
        "refit",
        help="refit camera models from curated detections (HIPS); writes JPL model files",
    )
    p.add_argument("dataset", help="dataset folder (format v1)")
    p.add_argument("--out", required=True, help="folder for the new model set's files")
    p.add_argument("--model-set", default=None, help="model set to start from (atlo or first)")
    p.add_argument("--subset", choices=SUBSETS, default="pose+intrinsics", help="free parameters")
    p.add_argument("--sol-min", type=int, default=None, help="first sol of the data window")
    p.add_argument("--sol-max", type=int, default=None, help="last sol of the data window")
    p.add_argument(
        "--data-set", action="append", default=[], metavar="TAG", help="data-set tag (repeatable)"
    )
    p.add_argument("--resolution", choices=["full", "half"], default=None)
    p.add_argument("--loss", choices=LOSS_NAMES, default="linear")
    p.add_argument("--weights", choices=WEIGHTS, default="unity")
    p.add_argument(
        "--target", type=_floats, default=None, metavar="X,Y,Z", help="metres, for --weights target"
    )
    p.add_argument("--name", default="hips", help="name of the new model set (hips)")
    source = p.add_mutually_exclusive_group()
    source.add_argument(
        "--detections", default=None, metavar="FILE", help="a kvres detect output (.json/.csv)"
    )
    source.add_argument(
        "--measured", action="store_true", help="use the dataset's measurements.csv as it is"
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPU count)")
    add_output_options(p, json_help="print refit.json on stdout instead of the summary")
    p.set_defaults(handler=cmd_refit)
