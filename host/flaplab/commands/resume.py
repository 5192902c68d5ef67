"""flaplab resume DIR: continue a stopped run with nothing lost and nothing repeated."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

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

    if _kind(args.run) == "rl":
        return _resume_rl(args)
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


def _kind(run_dir: str) -> str | None:
    try:
        meta = json.loads((Path(run_dir) / "config.json").read_text())
    except (OSError, ValueError):
        return None
    return meta.get("kind") if isinstance(meta, dict) else None


def _resume_rl(args: argparse.Namespace) -> int:
    """A chapter 4 run: continue it from its resume point (flaplab.rl.train.resume)."""
    from ..errors import FlaplabError  # noqa: PLC0415 (the rl stack loads only for rl runs)
    from ..rl.train import resume  # noqa: PLC0415

    if args.episodes is not None or args.rig is not None or args.force:
        raise FlaplabError(
            "a chapter 4 (rl) run resumes to its own --steps; --episodes, --rig and --force are "
            "for Fourier runs"
        )
    try:
        result = resume(Path(args.run), progress=not args.no_progress, say=_err)
    except KeyboardInterrupt:
        _err(f"flaplab resume: interrupted; flaplab resume {args.run} continues it")
        return 130
    print(f"run: {result.run_dir}")
    return 0 if result.status == "completed" else 130


def _err(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
