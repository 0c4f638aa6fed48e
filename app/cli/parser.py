"""The arguments of every ``kvres`` subcommand.

Each subcommand names its handler as ``"module:function"`` (a module of :mod:`app.cli`), which
:func:`app.cli.main` imports only when that subcommand runs: ``kvres --help`` imports neither
the numerics nor the database.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from app.services.hips_refit import LOSS_NAMES, SUBSETS, WEIGHTS
from kvres_core import __version__

__all__ = ["add_output_options", "build_parser"]

if TYPE_CHECKING:
    Subparsers = argparse._SubParsersAction[argparse.ArgumentParser]


def add_output_options(p: argparse.ArgumentParser, *, json_help: str | None = None) -> None:
    """``--quiet`` (no summary, no progress) and ``--json`` (the document on stdout)."""
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--quiet", action="store_true", help="print nothing but errors (no summary, no progress)"
    )
    if json_help is not None:
        group.add_argument("--json", action="store_true", help=json_help)


def _floats(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in metres, got {text!r}") from None
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected three numbers X,Y,Z, got {text!r}")
    return values


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {value!r}")
    return value


def _add_dataset_command(
    sub: Subparsers,
    name: str,
    help_text: str,
    *,
    model_set_help: str,
    out_help: str,
    out_required: bool = False,
) -> argparse.ArgumentParser:
    """A command over a dataset folder: DATASET, --model-set, --out and --workers."""
    p = sub.add_parser(name, help=help_text)
    p.add_argument("dataset", help="dataset folder (format v1)")
    if out_required:
        p.add_argument("--out", required=True, help=out_help)
    p.add_argument("--model-set", default=None, help=model_set_help)
    if not out_required:
        p.add_argument("--out", default=None, help=out_help)
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPU count)")
    return p


def _add_inspect(sub: Subparsers) -> None:
    p = sub.add_parser(
        "inspect",
        help="read PDS3 products or labels and Mars 2020 PDS4 labels: camera model, joint "
        "angles, arm vs flight software",
    )
    p.add_argument("paths", nargs="+", help="label or product files, or folders of them")
    p.set_defaults(handler="inspect:cmd_inspect")


def _add_server(sub: Subparsers) -> None:
    p = sub.add_parser("serve", help="start the review web app (data folder: KVRES_DATA_DIR)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port to listen on (8000)")
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=1,
        help="web worker processes (1: that process also runs the jobs; more: none of them "
        "does, one `kvres jobs` process is started beside them unless KVRES_RUN_JOBS=false)",
    )
    p.set_defaults(handler="server:cmd_serve")

    p = sub.add_parser(
        "jobs",
        help="run the job queue without a web server, until SIGTERM or SIGINT "
        "(beside web servers started with KVRES_RUN_JOBS=false)",
    )
    p.set_defaults(handler="server:cmd_jobs")

    p = sub.add_parser(
        "demo",
        help="start the review web app with a simulated demo mission for both rovers "
        "(seeded when the data folder is empty)",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port to listen on (8000)")
    p.add_argument(
        "--poses", type=int, default=None, help="simulated poses per rover (the demo's 210)"
    )
    p.add_argument("--seed", type=int, default=2004, help="simulation seed (2004)")
    p.set_defaults(handler="server:cmd_demo")

    p = sub.add_parser("db", help="database maintenance (upgrade)")
    p.add_argument("action", choices=["upgrade"], help="upgrade: apply the migrations")
    p.set_defaults(handler="server:cmd_db")

    p = sub.add_parser("user", help="manage reviewer accounts")
    p.add_argument(
        "action",
        choices=["add", "logout"],
        help="add: create an account; logout: end every login of the account at once",
    )
    p.add_argument("name", help="the username")
    p.add_argument("--role", choices=["reviewer", "lead", "admin"], default="reviewer")
    p.add_argument(
        "--password-stdin",
        action="store_true",
        help="read the password from the first line of standard input (else prompt)",
    )
    p.set_defaults(handler="server:cmd_user")


def _add_simulate(sub: Subparsers) -> None:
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
    p.set_defaults(handler="simulate:cmd_simulate")


def _add_detect_run_diagnose(sub: Subparsers) -> None:
    p = _add_dataset_command(
        sub,
        "detect",
        "detect the fiducial in every pose of a dataset; writes CSV and JSON",
        model_set_help="camera model set (default: atlo or first)",
        out_help="writes OUT.csv and OUT.json",
    )
    add_output_options(p)
    p.set_defaults(handler="detect:cmd_detect")

    p = _add_dataset_command(
        sub,
        "run",
        "the whole loop on a dataset without a server; writes report.json and an export",
        model_set_help="primary model set (default: atlo or first)",
        out_help="folder for report.json and export/",
        out_required=True,
    )
    add_output_options(p, json_help="print report.json on stdout instead of the summary")
    p.set_defaults(handler="run:cmd_run")

    p = _add_dataset_command(
        sub,
        "diagnose",
        "find what the arm and camera models get wrong, and the gain of fixing it",
        model_set_help="model set (default: atlo or first)",
        out_help="folder for diagnosis.json and the extended model",
    )
    add_output_options(p, json_help="print diagnosis.json on stdout instead of the summary")
    p.set_defaults(handler="diagnose:cmd_diagnose")


def _add_refit(sub: Subparsers) -> None:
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
    p.set_defaults(handler="refit:cmd_refit")


def _add_ingest(sub: Subparsers) -> None:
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
    p.set_defaults(handler="ingest:cmd_ingest")


def build_parser() -> argparse.ArgumentParser:
    """The ``kvres`` parser; each subcommand's ``handler`` is ``"module:function"``."""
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
    _add_inspect(sub)
    _add_server(sub)
    _add_simulate(sub)
    _add_detect_run_diagnose(sub)
    _add_refit(sub)
    _add_ingest(sub)
    return parser
