"""flaplab train EXPERIMENT: run an experiment of flaplab/experiment_files/ (or a .py file) into
a run directory."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import live
from ..errors import FlaplabError
from ..experiments import list_experiments, load_experiment
from ..train import default_run_dir, start_run
from .argtypes import positive_int, seed

HELP = "run an experiment (square wave: no rig; energy/ratio: --rig sil or a board's PORT)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "experiment",
        nargs="?",
        help="an experiment name (see --list) or the path of an experiment .py file",
    )
    p.add_argument("--list", action="store_true", help="list the shipped experiments and exit")
    p.add_argument(
        "--rig",
        help="'sil' for the SIL emulator, or a serial port / pyserial URL of a board "
        "(default: the experiment's rig)",
    )
    p.add_argument(
        "--episodes", type=positive_int, help="episodes to run (default: the experiment's budget)"
    )
    p.add_argument(
        "--seed", type=seed, help="seed of the optimiser and the SIL (default: the experiment's)"
    )
    p.add_argument(
        "--run", metavar="DIR", help="run directory (default: runs/<experiment>-s<seed>-<time>)"
    )
    p.add_argument(
        "--clear-faults",
        action="store_true",
        help="clear faults latched on the device before starting",
    )
    p.add_argument(
        "--twin",
        metavar="RIG_TOML",
        help="learn on this identified twin (flaplab identify) and the rig together (flaplab.twin)",
    )
    p.add_argument(
        "--refit-every",
        type=int,
        metavar="N",
        help="with --twin: refit the twin from the recorded rig episodes every N rig episodes",
    )
    p.add_argument(
        "--ask-ahead",
        action="store_true",
        help="a rig that never waits: ask the next action while an episode runs and chain it "
        "on the device (bo, cmaes, random; BO's asks then differ from a serial run's by design; "
        "resume keeps it)",
    )
    live.add_arguments(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:

    if args.list:
        for name in list_experiments():
            e = load_experiment(name)
            print(f"{name:28s} {e.rig:6s} {e.episodes:6d} episodes  {e.source}")
        return 0
    if not args.experiment:
        raise FlaplabError("name an experiment (flaplab train --list shows them)")
    exp = load_experiment(args.experiment)
    seed_ = exp.seed if args.seed is None else args.seed
    run_dir = args.run or default_run_dir(exp, seed_)
    try:
        with live.following(run_dir, args):
            path = start_run(
                exp,
                rig=args.rig,
                episodes=args.episodes,
                seed=seed_,
                run_dir=run_dir,
                progress=not args.no_progress,
                clear_faults=args.clear_faults,
                twin=args.twin,
                refit_every=args.refit_every,
                ask_ahead=args.ask_ahead,
            )
    except KeyboardInterrupt:
        if (Path(run_dir) / "config.json").is_file():
            print(
                "flaplab train: interrupted; every finished episode is recorded: flaplab resume "
                f"{run_dir}",
                file=sys.stderr,
            )
        else:
            print(
                "flaplab train: interrupted while starting, before the run directory was made: "
                "nothing to resume",
                file=sys.stderr,
            )
        return 130
    print(f"run: {path}")
    print(f"plot it: flaplab plot {path}")
    return 0
