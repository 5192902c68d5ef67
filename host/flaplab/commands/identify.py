"""flaplab identify PORT|URL: fit the rig model to this rig's telemetry, or validate a fit.

    flaplab identify /dev/ttyACM0 --out rig.toml [--episodes N | --max-episodes 16] [--seed 0]
    flaplab identify /dev/ttyACM0 --validate rig.toml [--episodes 2] [--plot validate.png] [--json]

See flaplab.identify (the excitation, the twin replay) and flaplab_sim.identify (the fit: what
the signals identify and what stays fixed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import FlaplabError
from ..identify import StopRule, identify, validate
from .argtypes import positive_int, seed

HELP = (
    "identify the rig model from telemetry (--out rig.toml) or validate one (--validate rig.toml)"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("port", help="a serial port (e.g. /dev/ttyACM0), a pyserial URL, or sil://...")
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--out", metavar="FILE", help="write the identified rig.toml here")
    mode.add_argument(
        "--validate", metavar="FILE", help="replay held-out trajectories on the rig and its twin"
    )
    p.add_argument(
        "--episodes",
        type=positive_int,
        default=None,
        help=(
            "episodes (identify: exactly N; default: from 8 until every estimate's std is "
            "within 1.5 %% of it, at most --max-episodes; validate: default 2)"
        ),
    )
    p.add_argument(
        "--max-episodes",
        type=positive_int,
        default=None,
        help="identify without --episodes: stop at this many at the latest (default 16)",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the excitation's phases")
    p.add_argument("--plot", metavar="PNG", help="validation plot (default: <rig>.validate.png)")
    p.add_argument("--json", action="store_true", help="last line: one JSON object of the figures")
    p.add_argument(
        "--clear-faults", action="store_true", help="clear faults latched on the device first"
    )


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:

    if args.max_episodes is not None and (args.episodes is not None or args.out is None):
        raise FlaplabError("--max-episodes is for identify without --episodes")
    if args.out is not None:
        rule = StopRule()
        if args.max_episodes is not None:
            rule = StopRule(
                min_episodes=min(rule.min_episodes, args.max_episodes),
                max_episodes=args.max_episodes,
                target_rel_std=rule.target_rel_std,
            )
        result = identify(
            args.port,
            args.out,
            episodes=args.episodes,
            seed=args.seed,
            clear_faults=args.clear_faults,
            log=_say,
            stop=rule,
        )
        f = result.fit
        print(
            f"identified {args.port} from {result.episodes} episodes "
            f"({result.rig_device_s:.1f} s on the rig, {result.rig_wall_s:.1f} s wall; "
            f"stopped at {result.stop}) -> {args.out}"
        )
        for name, e in f.table().items():
            fixed = " (fixed)" if e["std"] == 0 else ""
            print(
                f"  {name:32s} {e['value']:.5g} +- {e['std']:.2g}   "
                f"[{e['value_counts']:.5g} +- {e['std_counts']:.2g} counts]{fixed}"
            )
        name, rel = StopRule.worst_rel_std(f)
        if args.episodes is None and rel > rule.target_rel_std:
            print(
                f"  {name}'s std is {100 * rel:.2g} % of it after {result.episodes} episodes, "
                f"above the {100 * rule.target_rel_std:g} % the stop rule aims at: more "
                "episodes (--episodes N) would narrow it"
            )
        if args.json:
            print(json.dumps(result.summary()))
        return 0
    plot = args.plot or str(Path(args.validate).with_suffix(".validate.png"))
    v = validate(
        args.port,
        args.validate,
        episodes=2 if args.episodes is None else args.episodes,
        seed=args.seed,
        plot=plot,
        clear_faults=args.clear_faults,
    )
    print(f"held-out effort on {args.port}: twin {args.validate} vs rig, {v.episodes} episodes")
    for k, (e, (um, up)) in enumerate(zip(v.per_episode_nrmse, v.abs_effort_counts_s, strict=True)):
        print(
            f"  episode {k}: NRMSE {100 * e:.2f} % of the effort's RMS; integral |u| dt "
            f"measured {um:.4g}, predicted {up:.4g} counts s ({100 * (up / um - 1):+.2f} %)"
        )
    print(
        f"  all: NRMSE {100 * v.effort_nrmse:.2f} % (below 10 Hz; {100 * v.effort_nrmse_raw:.1f} "
        "% raw) "
        f"of the effort RMS {v.effort_rms_counts:.3g} counts; plot: {v.plot}"
    )
    if args.json:
        print(json.dumps(v.as_dict()))
    return 0
