"""The ``kvres`` command line.

Every subcommand is a thin layer: parse the arguments, call the service or science function,
print the result. ``kvres --help`` lists them all.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from app.cli_options import add_output_options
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
    from app.report_text import effect_lines
    from kvres_core.sim import simulate
    from kvres_core.sim.effects import effect_to_dict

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
    if args.quiet:
        return 0
    out = sys.stdout
    out.write(f"wrote {result.n_poses} poses to {result.path} in {result.total_seconds:.1f} s\n")
    if not result.effects:
        out.write("hidden effects: none (the truth is in truth.json)\n")
        return 0
    out.write("hidden effects (the truth is in truth.json; the analysis never reads it):\n")
    for line in effect_lines([effect_to_dict(e) for e in result.effects]):
        out.write(line + "\n")
    landing = args.scenario == "mission" and not args.no_landing_shift
    if landing:
        out.write(
            "    (1 is the post-landing shift of the right camera that the atlo models do not "
            "know, as on the real rovers; --no-landing-shift leaves it out)\n"
        )
    return 0


def _cmd_detect(args: argparse.Namespace) -> int:
    from app.batch import detect_dataset

    return detect_dataset(
        args.dataset,
        model_set=args.model_set,
        out=args.out,
        workers=args.workers,
        stdout=None if args.quiet else sys.stdout,
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from app.batch import run_dataset

    run_dataset(
        args.dataset,
        args.out,
        model_set=args.model_set,
        workers=args.workers,
        stdout=None if args.quiet or args.json else sys.stdout,
    )
    if args.json:
        sys.stdout.write(Path(args.out, "report.json").read_text(encoding="utf-8"))
    return 0


def _cmd_diagnose(args: argparse.Namespace) -> int:
    from app.diagnose import diagnose_dataset, diagnosis_folder

    diagnose_dataset(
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


def _cmd_ingest(args: argparse.Namespace) -> int:
    from app.ingest_cli import ingest_folder

    return ingest_folder(
        args.folder,
        name=args.name,
        arm=args.arm,
        joint_sensor=args.joint_sensor,
        stdout=None if args.quiet else sys.stdout,
        as_json=args.json,
    )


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
        help="read PDS3 products or labels and Mars 2020 PDS4 labels: camera model, joint "
        "angles, arm vs flight software",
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
    add_output_options(p)
    p.set_defaults(handler=_cmd_simulate)

    p = sub.add_parser(
        "detect", help="detect the fiducial in every pose of a dataset; writes CSV and JSON"
    )
    p.add_argument("dataset", help="dataset folder (format v1)")
    p.add_argument("--model-set", default=None, help="camera model set (default: atlo or first)")
    p.add_argument("--out", default=None, help="writes OUT.csv and OUT.json")
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPU count)")
    add_output_options(p)
    p.set_defaults(handler=_cmd_detect)

    p = sub.add_parser(
        "run",
        help="the whole loop on a dataset without a server; writes report.json and an export",
    )
    p.add_argument("dataset", help="dataset folder (format v1)")
    p.add_argument("--out", required=True, help="folder for report.json and export/")
    p.add_argument("--model-set", default=None, help="primary model set (default: atlo or first)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPU count)")
    add_output_options(p, json_help="print report.json on stdout instead of the summary")
    p.set_defaults(handler=_cmd_run)

    p = sub.add_parser(
        "diagnose",
        help="find what the arm and camera models get wrong, and the gain of fixing it",
    )
    p.add_argument("dataset", help="dataset folder (format v1)")
    p.add_argument("--model-set", default=None, help="model set (default: atlo or first)")
    p.add_argument("--out", default=None, help="folder for diagnosis.json and the extended model")
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPU count)")
    add_output_options(p, json_help="print diagnosis.json on stdout instead of the summary")
    p.set_defaults(handler=_cmd_diagnose)

    from app.refit_args import add_arguments as add_refit_arguments

    add_refit_arguments(sub)

    p = sub.add_parser(
        "ingest",
        help="store a dataset folder, PDS3 products or Mars 2020 PDS4 products in the "
        "database the web app uses (KVRES_DATABASE_URL)",
    )
    p.add_argument("folder", help="a v1 dataset folder, or a folder of PDS3 or PDS4 products")
    p.add_argument("--name", default=None, help="dataset name (default: from the folder)")
    p.add_argument(
        "--arm",
        default=None,
        metavar="ARM.JSON",
        help="the arm model (spec arm.json) for a rover KVRes ships none for (Mars 2020)",
    )
    p.add_argument(
        "--joint-sensor",
        choices=["hall", "resolver"],
        default="hall",
        help="Mars 2020: which joint angles to use (hall; both are kept with each pose)",
    )
    add_output_options(p, json_help="print the ingest summary as JSON")
    p.set_defaults(handler=_cmd_ingest)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    quiet = bool(getattr(args, "quiet", False))
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING if quiet else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 2
    if not args.verbose:  # the migrations' set-up chatter is for debugging
        logging.getLogger("alembic").setLevel(logging.WARNING)
    from app.progress import set_quiet

    set_quiet(quiet)
    try:
        return handler(args)
    except KVResError as exc:
        sys.stderr.write(f"kvres {args.command}: {exc}\n")
        return 1
    finally:
        set_quiet(False)  # main() may be called again in the same process


if __name__ == "__main__":
    raise SystemExit(main())
