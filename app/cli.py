"""The ``kvres`` command line.

Every subcommand is a thin layer: parse the arguments, call the service or science function,
print the result. ``kvres --help`` lists them all.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

from kvres_core import __version__
from kvres_core.errors import KVResError

__all__ = ["main"]

log = logging.getLogger("kvres")

Handler = Callable[[argparse.Namespace], int]


def _cmd_inspect(args: argparse.Namespace) -> int:
    from app.inspect import inspect_products

    return inspect_products(args.paths, out=sys.stdout)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from app.progress import progress_bar
    from kvres_core.sim import simulate

    with progress_bar(f"simulate {args.scenario}") as progress:
        result = simulate(
            args.scenario,
            seed=args.seed,
            out_dir=args.out,
            n_poses=args.poses,
            effects=args.effect,
            resolution=args.resolution,
            rig=args.rig,
            bit_depth=args.bit_depth,
            noise=not args.noise_free,
            with_landing_shift=not args.no_landing_shift,
            progress=progress,
        )
    effects = ", ".join(e.cause for e in result.effects) or "none"
    sys.stdout.write(
        f"wrote {result.n_poses} poses to {result.path} in {result.total_seconds:.1f} s "
        f"(hidden effects: {effects}; the truth is in truth.json)\n"
    )
    return 0


def _cmd_detect(args: argparse.Namespace) -> int:
    from app.batch import detect_dataset

    return detect_dataset(
        args.dataset,
        model_set=args.model_set,
        out=args.out,
        workers=args.workers,
        stdout=sys.stdout,
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from app.batch import run_dataset

    run_dataset(
        args.dataset, args.out, model_set=args.model_set, workers=args.workers, stdout=sys.stdout
    )
    return 0


def _cmd_diagnose(args: argparse.Namespace) -> int:
    from app.diagnose import diagnose_dataset

    diagnose_dataset(
        args.dataset,
        model_set=args.model_set,
        out=args.out,
        workers=args.workers,
        stdout=sys.stdout,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="kvres",
        description=(
            "Kinematic-vision residuals: find the arm's fiducial in stereo images, triangulate "
            "it, compare with the arm model, review, refit camera models and diagnose."
        ),
    )
    parser.add_argument("--version", action="version", version=f"kvres {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "inspect",
        help="read PDS3 products or labels: camera model, joint angles, arm vs flight software",
    )
    p.add_argument("paths", nargs="+", help="label or product files, or folders of them")
    p.set_defaults(handler=_cmd_inspect)

    from app.commands import add_arguments

    add_arguments(sub)

    p = sub.add_parser(
        "simulate", help="render a simulated mission or lab dataset with hidden effects"
    )
    p.add_argument("--scenario", choices=["mission", "lab"], default="mission")
    p.add_argument("--seed", type=int, required=True, help="the same seed gives the same bytes")
    p.add_argument("--out", required=True, help="dataset folder to write (format v1)")
    p.add_argument("--poses", type=int, default=None, help="number of poses")
    p.add_argument(
        "--effect",
        action="append",
        default=[],
        metavar="CAUSE:KEY=VALUE,...",
        help="hidden effect, e.g. 'joint_offset:joint=3,offset_rad=0.004,onset_sol=200', or "
        "one that follows a pose factor: 'camera_rotation:camera=right,driver=temperature_c,"
        "per_unit=[0,2.6e-4,0],reference=-40' (driver: temperature_c, lmst_h, roll_rad, "
        "pitch_rad or jointN; 'joint_offset:joint=2,driver=joint2,per_unit=0.004' is an "
        "encoder reading 0.4%% short) (repeatable)",
    )
    p.add_argument("--resolution", choices=["full", "half", "mixed"], default="mixed")
    p.add_argument("--rig", choices=["mera", "merb"], default=None, help="mission rover")
    p.add_argument("--bit-depth", type=int, choices=[8, 16], default=16)
    p.add_argument("--noise-free", action="store_true", help="no noise or blur (geometry tests)")
    p.add_argument(
        "--no-landing-shift",
        action="store_true",
        help="mission: leave out the post-landing right-camera shift the atlo models do not know",
    )
    p.set_defaults(handler=_cmd_simulate)

    p = sub.add_parser(
        "detect", help="detect the fiducial in every pose of a dataset; writes CSV and JSON"
    )
    p.add_argument("dataset", help="dataset folder (format v1)")
    p.add_argument("--model-set", default=None, help="camera model set (default: atlo or first)")
    p.add_argument("--out", default=None, help="writes OUT.csv and OUT.json")
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPU count)")
    p.set_defaults(handler=_cmd_detect)

    p = sub.add_parser(
        "run",
        help="the whole loop on a dataset without a server; writes report.json and an export",
    )
    p.add_argument("dataset", help="dataset folder (format v1)")
    p.add_argument("--out", required=True, help="folder for report.json and export/")
    p.add_argument("--model-set", default=None, help="primary model set (default: atlo or first)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPU count)")
    p.set_defaults(handler=_cmd_run)

    p = sub.add_parser(
        "diagnose",
        help="find what the arm and camera models get wrong, and the gain of fixing it",
    )
    p.add_argument("dataset", help="dataset folder (format v1)")
    p.add_argument("--model-set", default=None, help="model set (default: atlo or first)")
    p.add_argument("--out", default=None, help="folder for diagnosis.json and the extended model")
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPU count)")
    p.set_defaults(handler=_cmd_diagnose)

    from app.refit import add_arguments as add_refit_arguments

    add_refit_arguments(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 2
    try:
        return handler(args)
    except KVResError as exc:
        sys.stderr.write(f"kvres {args.command}: {exc}\n")
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
