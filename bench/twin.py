"""make bench-twin: twin-assisted optimisation on rigs the code has never seen -> build/twin.json.

Rigs: `flaplab_sim.identify.perturbed_rig(seed)` for the first 3 seeds from 9101 whose rig the
board can hold (`rig_seeds`; each physical parameter of the placeholder, friction and drag
included, times 1 +- U(0.3, 0.5); seeds no test or tuning used),
simulated by the SIL (sil://?rig=truth.toml) with its sensor noise on (noise=1). For each rig and
each seed (3 x 3):

  identify   `flaplab identify` (its default stop rule: 8-16 excitation episodes, until every
             estimate's std is within 1.5 % of it) -> rig.toml; the identified theta / k_t
             against the truth's (flaplab_sim.identify.relative_errors) and its standard
             deviation (z = |error| / std); `--validate` on 2 held-out episodes -> effort NRMSE
             (below 10 Hz, flaplab.identify). All 9 identifications run first, before any
             training (`--identify-only` stops there: `make bench-twin-identify`)
  twin       `flaplab train EXP --twin rig.toml` for the budget; its rig episodes count after the
             identification's episodes (as many as that identification ran: its json's
             "episodes")
  bo         BO on the rig alone, the same budget
  ac         the report's actor-critic (the experiment's own optimiser), the same budget

Experiments: energy (energy_sil, table 5.2 limits; budget 30, goal: within 10 % of the best known
reward on that rig) and ratio_2 (table 5.3 II; budget 60, goal: 95 % of the best known, i.e.
within 5 %). Best known on a rig: the best reward of the reference searches on it
(REFERENCE_SEARCHES: CMA-ES on its SIL, noise on, one from the centre with a small step for the
experiment's "reference_episodes" and one from a random point with restarts; run once, then
reused from --out) or of any episode any method ran on it, whichever is higher (twin.json gives
both: "reference_best" and "best_known"). The reward's noise is small against the 5 % and 10 %
of the goals (a ratio of ~12 repeats within ~0.1 %), so a best single draw is a fair best. A
method's
figure: the rig episodes (identification included for the twin) until the first episode whose
reward reaches the goal; the median over rigs x seeds (null when fewer than half reach it within
the budget). A run not finished (still running in another process, or the bench was stopped) is
summarised as far as it got ("complete": false in per_run): it counts in the median only once it
has reached the goal. Rewards are the recorded episode rewards (one noisy draw each, as on a rig).

build/twin.json:
    {"identify": {"param_rel_err_max", "param_rel_err": {name: max}, "effort_nrmse" (median),
                  "effort_nrmse_max", "episodes", "rig_device_s", "rig_wall_s" (medians),
                  "episodes_max", "rig_device_s_max",
                  "coverage_2sigma": {name: fraction of cases with z <= 2},
                  "param_rel_std_median": {name: median std / truth}, "identifications"},
     "energy"|"ratio_2": {"rig_episodes_to_goal": {"twin", "bo", "ac"} (medians),
                          "per_run": {...}, "best_known": {rig: r}, "goal": ..., "budget": ...},
     "rigs", "seeds", "updated", "wall_s"}

Written after every finished unit, so an interrupted bench leaves what it measured; running it
again reuses every finished run in --out.

    python bench/twin.py [--out DIR] [--result FILE] [--rigs 3] [--seeds 3] [--quick]
                         [--only-seed K] [--only-rig K] [--only-experiment energy|ratio_2]
                         [--only-method twin,bo,ac]  (a part of it: another process)
                         [--summary-only]
                         [--identify-only] [--first-rig-seed 9101] [--first-seed 100]
(e.g. rigs and seeds the excitation was not tuned on: --identify-only --first-rig-seed 9200
--rigs 6 --seeds 2 --first-seed 200)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from flaplab.errors import FlaplabError
from flaplab.experiments import load_experiment
from flaplab.identify import identify, twin_url, validate
from flaplab.optim.cmaes import CMAESConfig
from flaplab.train import resume_run, start_run
from flaplab_sim.identify import THETA_NAMES, perturbed_rig, relative_errors, theta_counts_of
from flaplab_sim.rigfile import dump_rig

ROOT = Path(__file__).resolve().parents[1]

#: The first three seeds from FIRST_RIG_SEED whose rig the board can hold: gravity needs at most
#: 70 % of the firmware's 115-count effort limit (perturbed_rig can draw rigs heavier than the
#: motor can lift at 90 deg; on those the energy experiment's wing falls past the position limit).
FIRST_RIG_SEED = 9101
MAX_GRAVITY_COUNTS = 0.7 * 115.0
EXPERIMENTS = {
    "energy": {"file": "energy_sil", "budget": 30, "within": 0.10, "reference_episodes": 300},
    "ratio_2": {"file": "ratio_2", "budget": 60, "within": 0.05, "reference_episodes": 3000},
}
#: The reference searches on each rig (CMA-ES on the rig itself, noise on): one from the centre
#: of the box with a small step for the experiment's "reference_episodes" (the small-motion basin
#: the ratio's optimum lies in -- on rig 9101 a centre start found 22.4 in 2,000 episodes where
#: 600 from a random point found 12.5 -- and the energy's no-motion optimum), one from a random
#: point with cma's usual step and BIPOP restarts (at most 300 episodes: the previous
#: reference's kind, kept as a check), and 30 episodes around the centre with a tiny step (the
#: energy's optimum is no motion: a step of 0.15 in 29 dimensions never comes close to it in 300
#: episodes). Their best reward, or any method's best on that rig if higher, is the rig's best
#: known.
REFERENCE_SEARCHES = {
    "centre": (CMAESConfig(x0="centre", sigma0=0.15), None),  # the experiment's reference_episodes
    "random": (CMAESConfig(), 300),
    "polish": (CMAESConfig(x0="centre", sigma0=0.01), 30),  # the centre itself (energy: no motion)
}


def rig_seeds(n: int, first: int = FIRST_RIG_SEED) -> list[int]:
    out, seed = [], first
    while len(out) < n:
        if perturbed_rig(seed).gravity_gain_counts <= MAX_GRAVITY_COUNTS:
            out.append(seed)
        seed += 1
    return out


def log(msg: str) -> None:
    print(f"[bench-twin {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def rewards_of(run: Path) -> list[float]:
    path = run / "episodes.jsonl"
    if not path.is_file():
        return []
    return [json.loads(line)["reward"] for line in path.read_text().splitlines() if line.strip()]


def complete(run: Path) -> bool:
    try:
        return bool(json.loads((run / "state.json").read_text()).get("completed"))
    except (OSError, ValueError):
        return False


def ensure_run(run: Path, make, budget: int) -> list[float]:
    """The rewards of a finished run: reused, resumed or started."""
    if complete(run) and len(rewards_of(run)) >= budget:
        return rewards_of(run)
    if (run / "config.json").is_file():
        resume_run(run, episodes=budget, progress=False, log=log)
    else:
        make(run)
    return rewards_of(run)


def episodes_to_goal(rewards: list[float], goal: float, offset: int = 0) -> int | None:
    for k, r in enumerate(rewards):
        if r >= goal:
            return offset + k + 1
    return None


def median_or_null(values: list[int | None]) -> float | None:
    """Median with 'never' as +inf; null when the median itself is 'never'."""
    if not values:
        return None
    m = float(np.median([math.inf if v is None else v for v in values]))
    return None if math.isinf(m) else m


def ensure_identified(rdir: Path, truth, truth_toml: Path, seed: int, summary_only: bool):
    """One identification of a rig (reused from rdir when done): `flaplab identify` on its SIL
    with sensor noise, `--validate` on 2 held-out episodes; errors, std and z per theta entry."""
    toml = rdir / f"identified-s{seed}.toml"
    ifile = rdir / f"identified-s{seed}.json"
    if ifile.is_file():
        return json.loads(ifile.read_text())
    if summary_only:
        return None
    t0 = time.process_time()
    res = identify(twin_url(truth_toml, seed=seed, noise=1.0), toml, seed=seed)
    fit_cpu_s = time.process_time() - t0
    val = validate(
        twin_url(truth_toml, seed=seed + 50, noise=1.0),
        toml,
        episodes=2,
        seed=seed,
        plot=rdir / f"validate-s{seed}.png",
    )
    kt = res.fit.params.torque_constant_nm_per_count
    err = relative_errors(res.fit.theta, kt, truth)
    true_theta = theta_counts_of(truth) * kt
    z = np.abs(res.fit.theta - true_theta) / res.fit.theta_std
    info = {
        "rig": rdir.name,
        "seed": seed,
        "episodes": res.episodes,
        "stop": res.stop,
        "rig_device_s": res.rig_device_s,
        "rig_wall_s": res.rig_wall_s,
        "identify_cpu_s": fit_cpu_s,
        "param_rel_err": dict(zip(THETA_NAMES, map(float, err), strict=True)),
        "param_rel_std": dict(
            zip(THETA_NAMES, map(float, res.fit.theta_std / np.abs(true_theta)), strict=True)
        ),
        "param_z": dict(zip(THETA_NAMES, map(float, z), strict=True)),
        "effort_nrmse": val.effort_nrmse,
        "effort_nrmse_raw": val.effort_nrmse_raw,
        "validate_rig_device_s": val.rig_device_s,
    }
    ifile.write_text(json.dumps(info, indent=1))
    return info


def reference_best(rdir: Path, key: str, exp, episodes: int) -> float:
    """The best reward of the reference searches on one rig (REFERENCE_SEARCHES), run once and
    reused from their run directories (a finished one is never run again). A reference search
    the SIL stops early (a fault it cannot clear) still counts with the episodes it recorded."""
    top = -math.inf
    for name, (config, cap) in REFERENCE_SEARCHES.items():
        n = episodes if cap is None else min(cap, episodes)
        run = rdir / f"{key}-ref-{name}"
        ref_exp = exp.with_optimiser("cmaes", config)
        try:
            r = ensure_run(
                run,
                lambda p, e=ref_exp, n=n: start_run(
                    e, rig="sil", episodes=n, seed=1, run_dir=p, progress=False
                ),
                n,
            )
        except FlaplabError as exc:
            r = rewards_of(run)
            log(f"{rdir.name} {key}: reference {name} stopped at {len(r)} episodes ({exc})")
        if r:
            top = max(top, max(r))
            log(f"{rdir.name} {key}: reference {name} best {max(r):.4g} over {len(r)} episodes")
    if not math.isfinite(top):
        raise SystemExit(f"{rdir.name} {key}: no reference episode recorded")
    return top


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "build" / "bench-twin"))
    ap.add_argument("--result", default=str(ROOT / "build" / "twin.json"))
    ap.add_argument("--rigs", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="smoke run: 1 rig, 1 seed, short budgets")
    ap.add_argument(
        "--only-seed", type=int, default=None, help="run only this seed index (a second process)"
    )
    ap.add_argument(
        "--only-rig", type=int, default=None, help="run only this rig index (a second process)"
    )
    ap.add_argument(
        "--only-experiment", choices=list(EXPERIMENTS), default=None, help="run only this one"
    )
    ap.add_argument(
        "--only-method",
        default=None,
        help="comma-separated subset of twin,bo,ac to run (the others are only summarised)",
    )
    ap.add_argument(
        "--first-rig-seed",
        type=int,
        default=FIRST_RIG_SEED,
        help="rigs: perturbed_rig of the first --rigs holdable seeds from here",
    )
    ap.add_argument("--first-seed", type=int, default=100, help="seeds: --seeds of them from here")
    ap.add_argument(
        "--identify-only",
        action="store_true",
        help="identify every rig x seed (and validate), then stop: the identification figures",
    )
    ap.add_argument(
        "--summary-only",
        action="store_true",
        help="start nothing: summarise the units already finished in --out",
    )
    args = ap.parse_args()
    only_methods = set((args.only_method or "twin,bo,ac").split(","))
    if not only_methods <= {"twin", "bo", "ac"}:
        ap.error(f"--only-method: twin, bo or ac, got {args.only_method!r}")

    out = Path(args.out + ("-quick" if args.quick else ""))
    out.mkdir(parents=True, exist_ok=True)
    n_rigs, n_seeds = (1, 1) if args.quick else (args.rigs, args.seeds)
    t_start = time.time()
    ident: list[dict] = []
    runs: dict[str, dict[str, dict]] = {k: {} for k in EXPERIMENTS}
    best: dict[str, dict[str, float]] = {k: {} for k in EXPERIMENTS}
    refs: dict[str, dict[str, float]] = {k: {} for k in EXPERIMENTS}

    def write() -> None:
        result = summarise(ident, runs, best, refs, n_rigs, n_seeds, THETA_NAMES)
        result["wall_s"] = time.time() - t_start
        result["out_dir"] = str(out)
        Path(args.result).parent.mkdir(parents=True, exist_ok=True)
        Path(args.result).write_text(json.dumps(result, indent=1) + "\n")

    rigs = {}
    for i, rig_seed in enumerate(rig_seeds(n_rigs, args.first_rig_seed)):
        if args.only_rig is not None and i != args.only_rig:
            continue
        rig_name = f"rig{rig_seed}"
        rdir = out / rig_name
        rdir.mkdir(exist_ok=True)
        truth = perturbed_rig(rig_seed)
        truth_toml = rdir / "truth.toml"
        dump_rig(truth, truth_toml)
        rigs[rig_name] = (rdir, truth, truth_toml)
    # identification first, every rig x seed (a few seconds each): a bench stopped during the
    # long training runs still has all of them (it used to identify a rig just before training
    # on it, so a session that ended in the training left 2 of 9 unidentified)
    seeds = range(n_seeds) if args.only_seed is None else [args.only_seed]
    idents: dict[tuple[int, str], dict] = {}
    for s in seeds:
        for rig_name, (rdir, truth, truth_toml) in rigs.items():
            info = ensure_identified(
                rdir, truth, truth_toml, args.first_seed + s, args.summary_only
            )
            if info is None:
                continue
            idents[(s, rig_name)] = info
            ident.append(info)
            log(
                f"{rig_name} s{args.first_seed + s}: identified, max param error "
                f"{100 * max(info['param_rel_err'].values()):.2f} %, effort NRMSE "
                f"{100 * info['effort_nrmse']:.2f} %, {info['episodes']} episodes"
            )
    write()
    if args.identify_only:
        print(Path(args.result).read_text())
        return 0
    # the best known reward on each rig: the reference searches on its SIL (run once, reused)
    for rig_name, (rdir, _truth, truth_toml) in rigs.items():
        for key, spec in EXPERIMENTS.items():
            base = load_experiment(spec["file"])
            exp = base.replace(sil_options=f"noise=1&rig={truth_toml}")
            n_ref = 60 if args.quick else spec["reference_episodes"]
            refs[key][rig_name] = reference_best(rdir, key, exp, n_ref)
            best[key][rig_name] = refs[key][rig_name]
    # seeds outside, rigs inside: an interrupted bench has every rig at its first seeds
    for s in seeds:
        for rig_name, (rdir, _truth, truth_toml) in rigs.items():
            seed = args.first_seed + s
            toml = rdir / f"identified-s{seed}.toml"
            if (s, rig_name) not in idents:
                continue
            for key, spec in EXPERIMENTS.items():
                if args.only_experiment not in (None, key):
                    continue
                budget = 10 if args.quick else spec["budget"]
                base = load_experiment(spec["file"])
                exp = base.replace(sil_options=f"noise=1&rig={truth_toml}")
                bo_exp = exp.with_optimiser("bo")
                methods = {
                    "twin": lambda p, e=exp, b=budget, t=toml, sd=seed: start_run(
                        e, rig="sil", episodes=b, seed=sd, run_dir=p, progress=False, twin=t
                    ),
                    "bo": lambda p, e=bo_exp, b=budget, sd=seed: start_run(
                        e, rig="sil", episodes=b, seed=sd, run_dir=p, progress=False
                    ),
                    "ac": lambda p, e=exp, b=budget, sd=seed: start_run(
                        e, rig="sil", episodes=b, seed=sd, run_dir=p, progress=False
                    ),
                }
                for method, make in methods.items():
                    run = rdir / f"{key}-{method}-s{seed}"
                    t0 = time.time()
                    done = complete(run)
                    if (args.summary_only or method not in only_methods) and not done:
                        # a run still going (another process) or stopped: summarised as far as
                        # it got, marked incomplete (it counts only if it reached the goal)
                        rew = rewards_of(run)
                        if not rew:
                            continue
                    else:
                        try:
                            rew = ensure_run(run, make, budget)
                            done = True
                        except FlaplabError as exc:
                            log(f"{rig_name} s{seed} {key} {method}: FAILED ({exc}); skipped")
                            continue
                    best[key][rig_name] = max(best[key][rig_name], max(rew))
                    runs[key].setdefault(method, {})[f"{rig_name}-s{seed}"] = {
                        "rewards": rew,
                        # the twin's rig episodes start after its identification's
                        "offset": idents[(s, rig_name)]["episodes"] if method == "twin" else 0,
                        "rig": rig_name,
                        "wall_s": time.time() - t0,
                        "complete": done,
                    }
                    log(f"{rig_name} s{seed} {key} {method}: best {max(rew):.4g}")
                write()
    write()
    print(Path(args.result).read_text())
    return 0


def summarise(ident, runs, best, refs, n_rigs, n_seeds, theta_names) -> dict:
    result: dict = {"rigs": n_rigs, "seeds": n_seeds, "updated": time.strftime("%Y-%m-%dT%H:%M:%S")}
    if ident:
        per = {n: max(i["param_rel_err"][n] for i in ident) for n in theta_names}
        result["identify"] = {
            "param_rel_err_max": max(per.values()),
            "param_rel_err": per,
            "param_rel_err_max_inertia_gravity": max(
                per[n]
                for n in ("q1_inertia_kg_m2", "wing_pitch_inertia_kg_m2", "gravity_torque_nm")
            ),
            "effort_nrmse": float(np.median([i["effort_nrmse"] for i in ident])),
            "effort_nrmse_max": max(i["effort_nrmse"] for i in ident),
            "effort_nrmse_raw": float(np.median([i["effort_nrmse_raw"] for i in ident])),
            "episodes": float(np.median([i["episodes"] for i in ident])),
            "episodes_max": max(i["episodes"] for i in ident),
            "rig_device_s_max": max(i["rig_device_s"] for i in ident),
            "rig_device_s": float(np.median([i["rig_device_s"] for i in ident])),
            "rig_wall_s": float(np.median([i["rig_wall_s"] for i in ident])),
            "identifications": len(ident),
        }
        with_std = [i for i in ident if "param_z" in i]
        if with_std:
            # honest uncertainties: the truth within 2 sigma of the estimate on most rigs
            result["identify"]["coverage_2sigma"] = {
                n: float(np.mean([i["param_z"][n] <= 2.0 for i in with_std])) for n in theta_names
            }
            result["identify"]["param_rel_std_median"] = {
                n: float(np.median([i["param_rel_std"][n] for i in with_std])) for n in theta_names
            }
    for key, spec in EXPERIMENTS.items():
        entry: dict = {
            "budget": spec["budget"],
            "within": spec["within"],
            "best_known": best[key],
            "reference_best": refs[key],
            "reference_episodes": spec["reference_episodes"],
        }
        to_goal: dict = {}
        per_run: dict = {}
        for method, rs in runs[key].items():
            counts = []
            for name, r in rs.items():
                b = best[key][r["rig"]]
                goal = b - spec["within"] * abs(b)
                n = episodes_to_goal(r["rewards"], goal, r["offset"])
                done = r.get("complete", True)
                if done or n is not None:  # an unfinished run that has not reached it: unknown
                    counts.append(n)
                per_run.setdefault(method, {})[name] = {
                    "rig_episodes_to_goal": n,
                    "best": max(r["rewards"]),
                    "goal": goal,
                    "episodes": len(r["rewards"]),
                    "complete": done,
                    "wall_s": r["wall_s"],
                }
            to_goal[method] = median_or_null(counts)
        entry["rig_episodes_to_goal"] = to_goal
        entry["per_run"] = per_run
        result[key] = entry
    return result


if __name__ == "__main__":
    sys.exit(main())
