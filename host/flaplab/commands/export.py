"""flaplab export RUN: the run's episodes as one Parquet or CSV table (see flaplab.export)."""

from __future__ import annotations

import argparse

from ..export import FORMATS, export_run

HELP = "a run's episodes as a Parquet or CSV table (action, trajectory and result columns)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", metavar="RUN", help="the run directory")
    p.add_argument("--out", metavar="FILE", help="output file (default RUN/episodes.<format>)")
    p.add_argument(
        "--format",
        choices=FORMATS,
        help="parquet or csv (default: --out's suffix, else parquet)",
    )


def run(args: argparse.Namespace) -> int:
    print(export_run(args.run, args.out, args.format))
    return 0
