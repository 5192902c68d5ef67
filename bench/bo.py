"""The cost of a Bayesian-optimisation ask (make bench): bo_ask_s_median_at_300.

    .venv/bin/python bench/bo.py [--dim 29] [--observations 300] [--asks 10] [--out FILE]

flaplab.optim.bo with its default settings (the ones every experiment uses) on one core (torch
single-threaded, as `flaplab compare` runs it) in --dim dimensions: the optimiser's state is
loaded with --observations random points of the box and their rewards (the cost of an ask depends
on how many points there are, not much on where they lie: the GP is capped at max_train_points),
then --asks asks at --observations, --observations + 1, ... are timed, each told a reward before
the next (the first refits the hyperparameters from scratch, as every refit_every-th does). The
objective is a noisy quadratic (a smooth bowl with noise, like the experiments' rewards near their
optimum).

bo_ask_s_median_at_300: the median CPU seconds of those asks (process time: what one dedicated
core gives when others load the machine). Also written: the mean, the slowest (an ask that
refits the GP's hyperparameters, every BOConfig.refit_every episodes), the wall-clock median and
the load average. Only this script's keys in bench.json are updated.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from benchjson import merge_json
from flaplab.optim.bo import BayesOpt, BOConfig

ROOT = Path(__file__).resolve().parents[1]


def bench_asks(dim: int, observations: int, asks: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-0.5, 0.5, dim)

    def reward(z: np.ndarray) -> float:
        return -float(np.sum((z - centre) ** 2)) + 0.05 * float(rng.standard_normal())

    opt = BayesOpt(BOConfig(), dim, seed=seed, budget=observations + asks)
    state = opt.state_dict()
    z = rng.uniform(-1.0, 1.0, (observations, dim))
    state["U"] = (z + 1.0) / 2.0
    state["Y"] = np.array([reward(v) for v in z])
    opt.load_state_dict(state)
    cpu, wall = [], []
    for _ in range(asks):
        t0, w0 = time.process_time(), time.perf_counter()
        z = opt.ask()
        cpu.append(time.process_time() - t0)
        wall.append(time.perf_counter() - w0)
        opt.tell(z, reward(z))
    return {"cpu": cpu, "wall": wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dim", type=int, default=29)
    ap.add_argument("--observations", type=int, default=300)
    ap.add_argument("--asks", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "bench.json")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    load0 = os.getloadavg()[0]
    r = bench_asks(args.dim, args.observations, args.asks, args.seed)
    load1 = os.getloadavg()[0]
    cpu = np.array(r["cpu"])
    key = f"bo_ask_s_median_at_{args.observations}"
    out = {
        key: round(float(np.median(cpu)), 3),
        "bo_ask_detail": {
            "dim": args.dim,
            "observations": args.observations,
            "asks": args.asks,
            "cpu_s": [round(float(v), 3) for v in cpu],
            "mean_cpu_s": round(float(cpu.mean()), 3),
            "max_cpu_s": round(float(cpu.max()), 3),
            "median_wall_s": round(float(np.median(r["wall"])), 3),
            "torch_threads": torch.get_num_threads(),
            "refit_every": getattr(BOConfig(), "refit_every", 1),
            "load_average_1min": [round(load0, 2), round(load1, 2)],
            "cpus": os.cpu_count(),
        },
    }
    merge_json(args.out, out)
    d = out["bo_ask_detail"]
    print(
        f"{key} {out[key]}  (CPU s, {args.dim} dimensions, {args.asks} asks; mean "
        f"{d['mean_cpu_s']}, slowest {d['max_cpu_s']} (a hyperparameter refit), wall median "
        f"{d['median_wall_s']}; load average {load0:.2f} -> {load1:.2f} on {os.cpu_count()} cores)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
