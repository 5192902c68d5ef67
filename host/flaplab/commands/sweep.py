"""flaplab sweep EXPERIMENT...: a grid of experiments x optimisers x seeds (x overridden fields)
as Ray tasks, every trial a run directory (see flaplab.sweep)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import FlaplabError
from ..execute import Backend
from ..paths import runs_dir
from ..sweep import SweepSpec, parse_override, parse_seeds, sweep

HELP = "run a grid of experiments x optimisers x seeds (x --set FIELD=V1,V2) as Ray tasks"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("experiments", nargs="+", metavar="EXPERIMENT", help="names or .py files")
    p.add_argument(
        "--optimisers", help="comma-separated optimiser names (default: each experiment's own)"
    )
    p.add_argument("--seeds", default="1", help="K (0..K-1), A-B or S1,S2,... (default: 0)")
    p.add_argument("--episodes", type=int, help="episodes per trial (default: the experiment's)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=V1[,V2...]",
        help="override an experiment field by name (dotted or a unique bare name, e.g. "
        "warmup_episodes=50 or action.q1.harmonics=3,5); several values make a grid axis",
    )
    p.add_argument("--rig", help="'sil' or a board's serial port for every rig experiment")
    p.add_argument(
        "--board",
        metavar="PORT",
        help="the board's port for the board experiments (rig 'board'); SIL experiments of the "
        "same sweep stay on the SIL and run in parallel",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="sweep directory (default: runs/sweep-<time>); an existing one is continued: "
        "complete trials are left alone, interrupted ones resumed, missing ones run",
    )
    p.add_argument("--address", help="a running Ray cluster (auto, HOST:PORT); default: embedded")
    p.add_argument("--cpus", type=int, help="CPUs of the embedded Ray instance (default: all)")
    p.add_argument(
        "--serial", action="store_true", help="run the trials one after another here, no Ray"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    optimisers = None
    if args.optimisers is not None:
        optimisers = tuple(n.strip() for n in args.optimisers.split(",") if n.strip())
        if not optimisers:
            raise FlaplabError("--optimisers: no optimiser named")
    if args.serial and (args.address or args.cpus):
        raise FlaplabError("--serial runs here without Ray: leave out --address and --cpus")
    backend = (
        Backend("serial")
        if args.serial
        else Backend("ray", address=args.address, num_cpus=args.cpus)
    )
    out = Path(args.out) if args.out else runs_dir() / f"sweep-{time.strftime('%Y%m%d-%H%M%S')}"
    spec = SweepSpec(
        experiments=tuple(args.experiments),
        seeds=parse_seeds(args.seeds),
        out_dir=out,
        optimisers=optimisers,
        overrides=tuple(parse_override(s) for s in args.set),
        episodes=args.episodes,
        rig=args.rig,
        board=args.board,
    )
    rows = sweep(spec, backend, progress=not args.no_progress)
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ran", "resumed", "complete")}
    print(
        f"sweep: {len(rows)} trials ({counts['ran']} run, {counts['resumed']} resumed, "
        f"{counts['complete']} already complete) in {out}"
    )
    print(f"see them: flaplab summary {out}; flaplab plot {out}")
    return 0
