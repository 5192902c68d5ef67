"""flaplab plot DIR: the report's figures from a stored run (written to DIR/plots/)."""

from __future__ import annotations

import argparse

HELP = (
    "plot a run: reward per episode (raw and 30-episode filtered), "
    "best/last trajectory, mean amplitude"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", metavar="DIR", help="the run directory")
    p.add_argument("--out", metavar="DIR", help="where the figures go (default: DIR/plots)")


def run(args: argparse.Namespace) -> int:
    from ..plots import plot_run  # noqa: PLC0415 (heavy; loaded only when used)

    for path in plot_run(args.run, args.out):
        print(path)
    return 0
