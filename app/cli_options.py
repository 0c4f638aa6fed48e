"""Options shared by the long ``kvres`` commands: what they print."""

from __future__ import annotations

import argparse

__all__ = ["add_output_options"]


def add_output_options(p: argparse.ArgumentParser, *, json_help: str | None = None) -> None:
    """``--quiet`` (no summary, no progress) and ``--json`` (the document on stdout)."""
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--quiet", action="store_true", help="print nothing but errors (no summary, no progress)"
    )
    if json_help is not None:
        group.add_argument("--json", action="store_true", help=json_help)
