"""The ``kvres`` command line: a package of small command modules over the services.

:mod:`app.cli.parser` holds every subcommand's arguments; each names its handler
(``cmd_<command>`` in a module of this package), which :func:`main` imports only when that
subcommand runs, so ``kvres --help`` starts quickly. ``kvres --help`` lists them all.

=================  ====================================================================
module             subcommands
=================  ====================================================================
``inspect``        ``inspect`` (PDS3 and PDS4 products)
``simulate``       ``simulate``
``detect``         ``detect``
``run``            ``run`` (the whole loop without a server)
``diagnose``       ``diagnose``
``refit``          ``refit``
``ingest``         ``ingest`` (into the web app's database)
``server``         ``serve``, ``jobs``, ``demo``, ``db upgrade``, ``user add|logout``
=================  ====================================================================

``datasets`` (reading a dataset folder and detecting with a progress bar), ``progress`` and
``report_text`` (what the commands print) are shared by the command modules.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Callable, Sequence

from app.cli.parser import build_parser
from kvres_core.errors import KVResError

__all__ = ["build_parser", "main"]

log = logging.getLogger("kvres")

Handler = Callable[[argparse.Namespace], int]


def _handler(name: str) -> Handler:
    """The handler ``"module:function"`` of a subcommand, imported now."""
    module, function = name.split(":")
    handler: Handler = getattr(importlib.import_module(f"app.cli.{module}"), function)
    return handler


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    quiet = bool(getattr(args, "quiet", False))
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING if quiet else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    name: str | None = getattr(args, "handler", None)
    if name is None:
        parser.print_help()
        return 2
    if not args.verbose:  # the migrations' set-up chatter is for debugging
        logging.getLogger("alembic").setLevel(logging.WARNING)
    from app.cli.progress import set_quiet

    set_quiet(quiet)
    try:
        return _handler(name)(args)
    except KVResError as exc:
        sys.stderr.write(f"kvres {args.command}: {exc}\n")
        return 1
    finally:
        set_quiet(False)  # main() may be called again in the same process
