"""flaplab resume DIR: continue a stopped run with nothing lost and nothing repeated."""

from __future__ import annotations

import argparse
import sys

from .. import live
from ..train import resume_run
from .argtypes import positive_int

HELP = "continue a stopped or killed run (or extend a finished one with --episodes)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", metavar="DIR", help="the run directory")
    p.add_argument(
        "--episodes",
        type=positive_int,
        help="total episodes the run should reach (default: its target)",
    )
    p.add_argument("--rig", help="another rig than the run's own (e.g. the board's new port)")
    p.add_argument(
        "--clear-faults",
        action="store_true",
        help="clear faults latched on the device before continuing",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="continue even if the replayed optimiser diverges from the record",
    )
    live.add_arguments(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:

    try:
        with live.following(args.run, args):
            path = resume_run(
                args.run,
                episodes=args.episodes,
                rig=args.rig,
                progress=not args.no_progress,
                clear_faults=args.clear_faults,
                force=args.force,
            )
    except KeyboardInterrupt:
        print(
            "flaplab resume: interrupted; every finished episode is recorded: flaplab resume "
            f"{args.run}",
            file=sys.stderr,
        )
        return 130
    print(f"run: {path}")
    return 0
