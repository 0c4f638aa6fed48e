"""``kvres simulate``: render a simulated mission or lab dataset with hidden effects."""

from __future__ import annotations

import argparse
import sys

from app.cli.progress import progress_bar
from app.cli.report_text import effect_lines
from kvres_core.sim import simulate
from kvres_core.sim.effects import effect_to_dict

__all__ = ["cmd_simulate"]


def cmd_simulate(args: argparse.Namespace) -> int:
    """Write the dataset, then (unless ``--quiet``) what was written and the hidden effects."""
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
