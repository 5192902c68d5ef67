"""`flaplab rl train`: the report's chapter 4 — DDPG as a torque feedback law on the pendulum.

    flaplab rl train --punishment end|step [--steps N] [--seed S] [--run DIR]

Writes a run directory (default runs/ddpg-<punishment>-seed<S>-<UTC time>; see flaplab.rl.run),
then its reward plots (flaplab.rl.plots), and prints where they are.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
from pathlib import Path

from ..paths import runs_dir
from .argtypes import positive_int, seed

HELP = (
    "chapter 4: train DDPG on the pendulum with the ratio reward (rl train --punishment end|step)"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    train = sub.add_parser("train", help="train DDPG (table 4.1) on flaplab/FlapPendulum-v0")
    train.add_argument(
        "--punishment",
        choices=("end", "step"),
        required=True,
        help="guiding punishment: at the end of a flapless episode, or every step "
        "until the 0.1 rad thresholds are reached (report 4.3.2)",
    )
    train.add_argument(
        "--steps",
        type=positive_int,
        default=100_000,
        help="environment steps of 0.02 s (default 100000, table 4.1)",
    )
    train.add_argument("--seed", type=seed, default=0, help="seed of the whole run (default 0)")
    train.add_argument(
        "--run",
        type=Path,
        default=None,
        help="run directory to create (new or empty; default under runs/)",
    )
    train.add_argument(
        "--checkpoint-every",
        type=positive_int,
        default=10_000,
        metavar="N",
        help="save the model every N steps (default 10000)",
    )
    train.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from ..rl.ddpg import DDPGConfig  # noqa: PLC0415 (heavy; loaded only when used)
    from ..rl.env import FlapPendulumConfig  # noqa: PLC0415 (heavy; loaded only when used)
    from ..rl.plots import plot_run  # noqa: PLC0415 (heavy; loaded only when used)
    from ..rl.train import train  # noqa: PLC0415 (heavy; loaded only when used)

    config = DDPGConfig(
        env=FlapPendulumConfig(punishment=args.punishment),
        seed=args.seed,
        total_steps=args.steps,
        checkpoint_every_steps=args.checkpoint_every,
    )
    if args.steps != 100_000:
        config = dataclasses.replace(config, run_name=f"{config.run_name}-{args.steps}steps")
    run_dir = args.run
    if run_dir is None:
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%d-%H%M%S")
        run_dir = runs_dir() / f"{config.run_name}-{stamp}"
    print(f"flaplab rl train: run {config.run_name} -> {run_dir}", flush=True)
    result = train(config, run_dir, progress=not args.no_progress)
    print(
        f"flaplab rl train: {result.status}: {result.steps} steps, {result.episodes} episodes, "
        f"{result.wall_s:.1f} s wall -> {result.run_dir}"
    )
    if result.episodes == 0:
        print("flaplab rl train: no episode finished within the steps; nothing to plot")
    else:
        for path in plot_run(result.run_dir):
            print(f"flaplab rl train: plot {path}")
    return 0 if result.status == "completed" else 130
