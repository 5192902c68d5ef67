"""flaplab compare EXPERIMENT: every optimiser over seeds, judged by the noise-free reward of its
recommendation (see flaplab.compare)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import FlaplabError
from ..experiments import load_experiment
from ..paths import runs_dir
from .argtypes import positive_int

HELP = (
    "compare optimisers over seeds on one experiment "
    "(median + IQR curves, a table at 100/300/1k/3k/report budgets)"
)


def _episodes_map(text: str | None) -> dict[str, int]:
    out: dict[str, int] = {}
    for part in (text or "").split(","):
        if not part.strip():
            continue
        name, _, value = part.partition("=")
        try:
            out[name.strip()] = int(value)
        except ValueError:
            raise FlaplabError(
                f"--episodes-for: expected NAME=EPISODES[,NAME=EPISODES...], got {part!r}"
            ) from None
        if out[name.strip()] < 1:
            raise FlaplabError(f"--episodes-for: {name.strip()} needs at least 1 episode")
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "experiment", help="an experiment name (flaplab train --list) or an experiment .py file"
    )
    p.add_argument(
        "--optimisers",
        default="ac,random,cmaes,bo",
        help="comma-separated optimiser names (default: %(default)s)",
    )
    p.add_argument(
        "--seeds",
        type=positive_int,
        default=5,
        help="seeds 0..K-1 per optimiser (default: %(default)s)",
    )
    p.add_argument(
        "--episodes",
        type=positive_int,
        help="episodes per run (default: the experiment's own budget)",
    )
    p.add_argument(
        "--episodes-for", metavar="NAME=N,...", help="per-optimiser episodes, e.g. bo=300,ac=6000"
    )
    p.add_argument("--rig", help="'sil' (default for rig experiments) or a board's serial port")
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output directory (default: runs/compare-<experiment>-<time>); "
        "an existing one is continued: complete runs are reused, interrupted ones resumed",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="CPUs for independent runs: 1 runs them one after another in this process, more "
        "run them as Ray tasks on an embedded instance (default 1; a board's runs always go one "
        "at a time)",
    )
    p.add_argument(
        "--address",
        help="run the trials on this Ray cluster (auto, HOST:PORT) instead of this machine",
    )
    p.add_argument(
        "--budgets", metavar="B,...", help="extra budgets to evaluate recommendations at"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from ..compare import CompareSpec, compare, format_table  # noqa: PLC0415 (heavy; loaded only when used)
    from ..optim import REGISTRY  # noqa: PLC0415 (heavy; loaded only when used)

    names = tuple(n.strip() for n in args.optimisers.split(",") if n.strip())
    unknown = [n for n in names if n not in REGISTRY]
    if unknown or not names:
        raise FlaplabError(
            f"--optimisers: unknown {', '.join(unknown) or '(none given)'} (known: "
            f"{', '.join(REGISTRY)})"
        )
    if args.seeds < 1:
        raise FlaplabError("--seeds must be >= 1")
    if args.episodes is not None and args.episodes < 1:
        raise FlaplabError("--episodes must be >= 1")
    if args.jobs < 1:
        raise FlaplabError("--jobs must be >= 1")
    try:
        extra = tuple(int(b) for b in (args.budgets or "").split(",") if b.strip())
    except ValueError:
        raise FlaplabError(
            f"--budgets: expected comma-separated integers, got {args.budgets!r}"
        ) from None
    exp = load_experiment(args.experiment)
    out = Path(args.out or runs_dir() / f"compare-{exp.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    spec = CompareSpec(
        experiment=args.experiment,
        optimisers=names,
        seeds=tuple(range(args.seeds)),
        out_dir=Path(out),
        episodes=_episodes_map(args.episodes_for),
        default_episodes=args.episodes,
        rig=args.rig,
        jobs=args.jobs,
        address=args.address,
        extra_budgets=extra,
    )
    summary = compare(spec, progress=not args.no_progress)
    print(format_table(summary))
    print(f"runs, compare.json and compare.png: {out}")
    return 0
