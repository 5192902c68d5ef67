"""flaplab summary RUN...|SWEEP: a table of what each run did, and the same as CSV."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from ..runs import CONFIG, RunDir
from ..summary import find_runs, format_rows, summarise_run, write_csv

HELP = (
    "a table per run: best reward and episode, episodes to 90/99% of the best, out-of-bounds "
    "and fault counts, wall and rig time (also written as CSV)"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", metavar="RUN", help="run directories or a sweep directory")
    p.add_argument(
        "--csv",
        metavar="FILE",
        help="where the CSV goes (default: summary.csv in the sweep directory, or in the run's)",
    )


def run(args: argparse.Namespace) -> int:
    dirs = find_runs(args.runs)
    rows = [summarise_run(RunDir.open(d)[0]) for d in dirs]
    root = Path(os.path.commonpath([str(Path(d).resolve()) for d in args.runs]))
    if (root / CONFIG).is_file() and len(dirs) > 1:
        root = root.parent
    print(format_rows(rows, root=root if len(dirs) > 1 else None))
    path = Path(args.csv) if args.csv else root / "summary.csv"
    print(f"csv: {write_csv(rows, path)}")
    return 0
