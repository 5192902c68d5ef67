"""make bench-sweep: a fixed 24-trial SIL sweep, serial and on Ray -> build/sweep.json.

The sweep: ratio_2 (table 5.3 II, on the SIL with its sensor noise) with both axes' coefficient
limits at 20 degrees (every action in bounds and run on the SIL, none faulting, so each trial is
the same SIL work) x {random, cmaes} x seeds 0-11, 150 episodes per trial, through
flaplab.sweep: once with the serial backend (one process, one trial after the other) and once
on an embedded Ray instance with 2 CPUs, each into a fresh directory. The trials are the same
(seeded); the bench checks that both produced the same episodes.

build/sweep.json:
    {"trials": 24, "serial_s": wall of the serial sweep, "ray_s": wall of the Ray sweep (from
     ray.init to ray.shutdown: start-up included), "speedup": serial_s / ray_s,
     "overhead_s_per_trial": (ray_s - serial_s / cpus) * cpus / trials -- the CPU-seconds each
     trial costs beyond its share of the serial run (Ray start-up, scheduling, worker imports),
     plus "cpus", "episodes_per_trial", "same_episodes" (and the "differing_trials"),
     "load_average_start_end", "updated"}

Wall times depend on what else the machine does (the load average is recorded).

    python bench/sweep.py [--out build/sweep.json] [--episodes 150] [--cpus 2]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from flaplab.execute import Backend
from flaplab.runs import RunDir
from flaplab.sweep import SweepSpec, sweep

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENT = "ratio_2"
OPTIMISERS = ("random", "cmaes")
OVERRIDES = (("action.q1.coeff_limit_deg", (20.0,)), ("action.q2.coeff_limit_deg", (20.0,)))
SEEDS = tuple(range(12))


def _episodes(out: Path) -> dict[str, list]:
    return {
        str(p.relative_to(out)): [(e["action"], e["reward"]) for e in RunDir.open(p)[0].episodes]
        for p in sorted(q.parent for q in out.rglob("config.json"))
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "sweep.json")
    ap.add_argument("--episodes", type=int, default=150)
    ap.add_argument("--cpus", type=int, default=2)
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    work = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        walls, got = {}, {}
        for name, backend in (
            ("serial", Backend("serial")),
            ("ray", Backend("ray", num_cpus=args.cpus)),
        ):
            spec = SweepSpec(
                experiments=(EXPERIMENT,),
                seeds=SEEDS,
                out_dir=work / name,
                optimisers=OPTIMISERS,
                overrides=OVERRIDES,
                episodes=args.episodes,
            )
            t0 = time.perf_counter()
            rows = sweep(spec, backend, progress=True)
            walls[name] = time.perf_counter() - t0
            got[name] = _episodes(work / name)
            print(f"bench-sweep: {name}: {len(rows)} trials in {walls[name]:.1f} s", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    trials = len(OPTIMISERS) * len(SEEDS)
    serial_s, ray_s = walls["serial"], walls["ray"]
    result = {
        "trials": trials,
        "serial_s": round(serial_s, 2),
        "ray_s": round(ray_s, 2),
        "speedup": round(serial_s / ray_s, 3),
        "overhead_s_per_trial": round((ray_s - serial_s / args.cpus) * args.cpus / trials, 3),
        "cpus": args.cpus,
        "episodes_per_trial": args.episodes,
        "experiment": EXPERIMENT,
        "same_episodes": got["serial"] == got["ray"],
        "differing_trials": sorted(
            k for k in got["serial"] if got["serial"][k] != got["ray"].get(k)
        ),
        "load_average_start_end": [load0, os.getloadavg()[0]],
        "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    os.replace(tmp, args.out)
    print(json.dumps(result, indent=2))
    return 0 if result["same_episodes"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
