"""flaplab plot RUN [RUN ...]: the report's figures from stored runs (read only).

One run: rewards, trajectories and amplitude into RUN/plots/. Several runs, or a directory of
runs (a sweep, a comparison): one overlay figure, a column per experiment, raw and 30-episode
filtered rewards, each run a legend entry (what differs: optimiser, seed, overridden fields)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from ..plots import plot_overlay, plot_run
from ..runs import CONFIG
from ..summary import find_runs

HELP = (
    "plot runs: one run's reward (raw and 30-episode filtered), best/last trajectory and "
    "amplitude; several runs or a sweep's directory overlaid, a panel per experiment"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", metavar="RUN", help="run directories or a sweep directory")
    p.add_argument(
        "--out",
        metavar="PATH",
        help="one run: the figures' directory (default RUN/plots); several: the overlay's file "
        "(default <their common directory>/plots/rewards_overlay.png)",
    )


def run(args: argparse.Namespace) -> int:
    single = len(args.runs) == 1 and (Path(args.runs[0]) / CONFIG).is_file()
    if single:
        for path in plot_run(args.runs[0], args.out):
            print(path)
        return 0
    dirs = find_runs(args.runs)
    common = Path(os.path.commonpath([str(Path(d).resolve()) for d in args.runs]))
    if len(args.runs) > 1:
        common = common if not (common / CONFIG).is_file() else common.parent
    out = Path(args.out) if args.out else common / "plots" / "rewards_overlay.png"
    print(plot_overlay(dirs, out))
    return 0
