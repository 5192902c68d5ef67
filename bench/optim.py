"""make bench-optim: the optimiser comparison of issue 6 -> build/optim.json.

Three experiments of the report, every optimiser over K seeds (default 5), on the SIL with its
sensor noise on (the square wave needs no rig), through `flaplab compare` (flaplab.compare):

    key           experiment     report budget (actor-critic)
    square_fixed  square_fixed   1,500  (table 5.1)
    energy        energy_sil     1,300  (table 5.2)
    ratio_small   ratio_2        6,000  (table 5.3, II)

Budgets per optimiser: the actor-critic its report budget; random search and CMA-ES 3,000;
BO 1,000 (`--bo-episodes`; its ask costs ~0.2-0.3 s of CPU at a few hundred observations,
bench/bo.py). A method's figure at a budget is
the median over seeds of the noise-free reward of its recommendation at that budget (re-run on
the SIL with the noise off), never its best noisy draw.

build/optim.json:
    {"square_fixed"|"energy"|"ratio_small": {"seeds": K, "optimum": <exact or null>,
     "best_known": ..., "random_median": ..., "median_best": {"ac"|"random"|"cmaes"|"bo":
     {"<budget>": ...}}, plus "checks" (the issue's must-show criteria with their numbers),
     "episodes" (per optimiser), "gap_closed", "experiment", "out_dir", "updated", "jobs",
     "wall_s", "load_average_start_end"}}  -- the top level holds the experiment keys only.

The runs stay in build/bench-optim/<key>/ (run directories like any other, plus compare.json
and compare.png); running the bench again continues an interrupted comparison and reuses
finished runs. Wall-clock figures depend on what else the machine does (the load average at the
start and end is recorded beside each experiment's wall_s).

    python bench/optim.py [--seeds K] [--jobs J] [--out DIR] [--only square_fixed,energy]
                          [--optimisers random,bo] [--bo-episodes N] [--result FILE]
                          [--quick]   (a smoke run: 2 seeds, short budgets; its own output dir)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from flaplab.experiments import load_experiment

ROOT = Path(__file__).resolve().parents[1]

EXPERIMENTS = {
    "square_fixed": "square_fixed",
    "energy": "energy_sil",
    "ratio_small": "ratio_2",
}
OPTIMISERS = ("ac", "random", "cmaes", "bo")
#: the budget each criterion of the issue is judged at
CRITERIA_BUDGETS = {"square_fixed": (300,), "energy": (200,), "ratio_small": (300, 3000)}


#: BO's budget (its ask costs ~0.2-0.3 s of CPU at a few hundred observations, bench/bo.py)
BO_EPISODES = 1000


def budgets(key: str, report_budget: int, quick: bool, bo: int = BO_EPISODES) -> dict[str, int]:
    if quick:
        return {"ac": 60, "random": 60, "cmaes": 60, "bo": 30}
    return {"ac": report_budget, "random": 3000, "cmaes": 3000, "bo": bo}


def checks(key: str, s: dict) -> dict:
    """The issue's must-show criteria, evaluated on the summary (None where a figure is missing)."""
    mb = {name: d["median_best"] for name, d in s["optimisers"].items()}
    others = [n for n in mb if n != "ac"]

    def at(name, b):
        return mb.get(name, {}).get(str(b))

    def best_at(b):
        vals = {n: at(n, b) for n in others if at(n, b) is not None}
        if not vals:
            return None, None
        n = max(vals, key=vals.get)
        return n, vals[n]

    out: dict = {}
    if key == "square_fixed":
        n, v = best_at(300)
        opt = s["optimum"]
        out = {
            "criterion": "best optimiser reaches >= 99% of the analytic optimum reward within "
            "300 episodes (reward >= optimum / 0.99: at most 1% more error energy than the "
            "exact optimum)",
            "best_optimiser_300": n,
            "best_reward_300": v,
            "fraction_of_optimum_300": (opt / v)
            if (v is not None and opt is not None and v < 0)
            else None,
            "gap_closed_300": None
            if v is None
            else (v - s["random_median"]) / (s["best_known"] - s["random_median"]),
            "ac_1500": at("ac", 1500),
            "ac_fraction_of_optimum_1500": (opt / at("ac", 1500))
            if at("ac", 1500) and opt
            else None,
        }
        out["met"] = bool(v is not None and opt is not None and v >= opt / 0.99)
    elif key == "energy":
        n, v = best_at(200)
        span = s["best_known"] - s["random_median"]
        out = {
            "criterion": "best optimiser covers >= 95% of the gap from the median random "
            "reward to the best reward any method found, within 200 episodes",
            "best_optimiser_200": n,
            "best_reward_200": v,
            "gap_closed_200": None if v is None or span <= 0 else (v - s["random_median"]) / span,
            "ac_1300": at("ac", 1300),
            "ac_gap_closed_1300": None
            if at("ac", 1300) is None or span <= 0
            else (at("ac", 1300) - s["random_median"]) / span,
        }
        out["met"] = bool(out["gap_closed_200"] is not None and out["gap_closed_200"] >= 0.95)
    elif key == "ratio_small":
        n, v = best_at(300)
        out = {
            "criterion": "best optimiser after 300 episodes beats random search after 3,000 "
            "and the actor-critic after 6,000",
            "best_optimiser_300": n,
            "best_reward_300": v,
            "random_3000": at("random", 3000),
            "ac_6000": at("ac", 6000),
        }
        out["met"] = bool(
            v is not None
            and out["random_3000"] is not None
            and out["ac_6000"] is not None
            and v > out["random_3000"]
            and v > out["ac_6000"]
        )
    return out


def atomic_write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    os.replace(tmp, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "bench-optim")
    ap.add_argument("--result", type=Path, default=ROOT / "build" / "optim.json")
    ap.add_argument("--only", help="comma-separated keys of " + ", ".join(EXPERIMENTS))
    ap.add_argument(
        "--optimisers",
        default=",".join(OPTIMISERS),
        help="comma-separated subset of " + ", ".join(OPTIMISERS),
    )
    ap.add_argument("--bo-episodes", type=int, default=BO_EPISODES, help="BO's budget")
    ap.add_argument(
        "--quick", action="store_true", help="smoke run: 2 seeds, short budgets, own output"
    )
    args = ap.parse_args(argv)
    os.environ.setdefault("FLAPLAB_ROOT", str(ROOT))
    from flaplab.compare import CompareSpec, compare, format_table  # noqa: PLC0415 (heavy; loaded only when used)

    seeds = 2 if args.quick else args.seeds
    out_root = args.out.with_name(args.out.name + "-quick") if args.quick else args.out
    result_path = args.result.with_name("optim-quick.json") if args.quick else args.result
    keys = [k.strip() for k in (args.only or ",".join(EXPERIMENTS)).split(",") if k.strip()]
    for k in keys:
        if k not in EXPERIMENTS:
            ap.error(f"unknown key {k!r} (known: {', '.join(EXPERIMENTS)})")
    optimisers = tuple(o.strip() for o in args.optimisers.split(",") if o.strip())
    for o in optimisers:
        if o not in OPTIMISERS:
            ap.error(f"unknown optimiser {o!r} (known: {', '.join(OPTIMISERS)})")
    if args.bo_episodes < 1:
        ap.error("--bo-episodes must be >= 1")
    result = json.loads(result_path.read_text()) if result_path.exists() else {}
    result = {k: v for k, v in result.items() if k in EXPERIMENTS}  # drops the old "meta" key
    for key in keys:
        name = EXPERIMENTS[key]
        exp = load_experiment(name)
        episodes = budgets(key, exp.episodes, args.quick, args.bo_episodes)
        spec = CompareSpec(
            experiment=name,
            optimisers=optimisers,
            seeds=tuple(range(seeds)),
            out_dir=out_root / key,
            episodes=episodes,
            jobs=args.jobs,
            extra_budgets=CRITERIA_BUDGETS[key],
        )
        load0 = os.getloadavg()
        t0 = time.time()
        print(f"bench-optim: {key} ({name}) -> {spec.out_dir}", file=sys.stderr, flush=True)
        s = compare(spec)
        print(format_table(s), flush=True)
        result[key] = {
            "seeds": s["seeds"],
            "optimum": s["optimum"],
            "best_known": s["best_known"],
            "random_median": s["random_median"],
            "median_best": {n: d["median_best"] for n, d in s["optimisers"].items()},
            "gap_closed": {n: d["gap_closed"] for n, d in s["optimisers"].items()},
            "episodes": {n: d["episodes"] for n, d in s["optimisers"].items()},
            "checks": checks(key, s),
            "experiment": name,
            "out_dir": str(spec.out_dir),
            "plot": s.get("plot"),
            "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "jobs": args.jobs,
            "wall_s": time.time() - t0,
            "load_average_start_end": [load0[0], os.getloadavg()[0]],
        }
        atomic_write_json(result_path, result)
        print(f"bench-optim: {key}: {json.dumps(result[key]['checks'])}", flush=True)
    print(f"--- {result_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
