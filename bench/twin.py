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
method's figure: the rig episodes (identification included for the twin) until the first episode
whose reward reaches the goal; the median over rigs x seeds (null when fewer than half reach it
within the budget). A run not finished (still running in another process, or the bench was
stopped) is summarised as far as it got ("complete": false in per_run): it counts in the median
only once it has reached the goal. Rewards are the recorded episode rewards (one noisy draw each,
as on a rig).

The refit figure (`--refit`, `make bench-twin-refit`): on each rig, first seed, ratio_2, the twin
run from a deliberately poor first twin -- the placeholder rig, no identification at all (0
identification episodes) -- without refits ("twin-poor") and with `--refit-every REFIT_EVERY`
("twin-poor-refit10": the twin refitted from the rig episodes' own telemetry). In twin.json under
ratio_2.refit (apart from the 3 x 3 medians).

Processes: `--jobs N` (make: JOBS, 2) runs N runs at a time, each in its own process
(flaplab.execute on Ray; every run is deterministic for its seed, so the figures do not depend on
N): the identifications first, then the reference searches, then every (rig, experiment,
method) run seed by seed, the longest first within each (an interrupted bench has the first
seeds of everything); the refit figure's runs last. A run's wall and CPU time (its process's)
are in per_run ("wall_s", "cpu_s", "twin_episodes"; from <run>/bench-unit.json, summed over the
sessions that ran it).

build/twin.json:
    {"identify": {"param_rel_err_max", "param_rel_err": {name: max}, "effort_nrmse" (median),
                  "effort_nrmse_max", "episodes", "rig_device_s", "rig_wall_s" (medians),
                  "episodes_max", "rig_device_s_max",
                  "coverage_2sigma": {name: fraction of cases with z <= 2},
                  "param_rel_std_median": {name: median std / truth}, "identifications"},
     "energy"|"ratio_2": {"rig_episodes_to_goal": {"twin", "bo", "ac"} (medians),
                          "per_run": {...}, "best_known": {rig: r}, "goal": ..., "budget": ...,
                          ["refit": {"rig_episodes_to_goal": {"twin-poor", "twin-poor-refit10"},
                                     "per_run": ...}]},
     "rigs", "seeds", "jobs", "updated", "wall_s"}

Written after every finished run, so an interrupted bench leaves what it measured; running it
again reuses every finished run in --out.

    python bench/twin.py [--out DIR] [--result FILE] [--rigs 3] [--seeds 3] [--quick] [--jobs N]
                         [--only-seed K] [--only-rig K] [--only-experiment energy|ratio_2]
                         [--only-method twin,bo,ac]  (a part of it: another process)
                         [--summary-only] [--refit]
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
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flaplab.errors import FlaplabError
from flaplab.execute import Backend, Task, run_tasks
from flaplab.experiments import load_experiment
from flaplab.identify import identify, twin_url, validate
from flaplab.optim.cmaes import CMAESConfig
from flaplab.train import resume_run, start_run
from flaplab_sim.identify import THETA_NAMES, perturbed_rig, relative_errors, theta_counts_of
from flaplab_sim.rig import RigParams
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
#: The refit figure (--refit): a deliberately poor first twin -- the placeholder rig, no
#: identification -- trained with and without --refit-every REFIT_EVERY (first seed of each rig).
POOR_TWIN = "placeholder.toml"
REFIT_EVERY = 10
REFIT_EXPERIMENTS = ("ratio_2",)
#: Rough cost of a run per episode (only to start the longest first: --jobs).
COST = {"energy": 1.0, "ratio_2": 1.5}
METHOD_COST = {"twin": 60.0, "bo": 5.0, "ac": 1.0}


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


def finished(run: Path, budget: int) -> bool:
    return complete(run) and len(rewards_of(run)) >= budget


def ensure_run(run: Path, make, budget: int) -> list[float]:
    """The rewards of a finished run: reused, resumed or started."""
    if finished(run, budget):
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


def identified_toml(rdir: Path, seed: int) -> Path:
    return Path(rdir) / f"identified-s{seed}.toml"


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


def reference_unit(rdir: str, key: str, truth_toml: str, name: str, episodes: int) -> list[float]:
    """One reference search on one rig (REFERENCE_SEARCHES), run once and reused from its run
    directory (a finished one is never run again). One the SIL stops early (a fault it cannot
    clear) still counts with the episodes it recorded."""
    config, cap = REFERENCE_SEARCHES[name]
    n = episodes if cap is None else min(cap, episodes)
    run = Path(rdir) / f"{key}-ref-{name}"
    exp = experiment_on(key, truth_toml).with_optimiser("cmaes", config)
    try:
        r = timed(
            run,
            lambda: ensure_run(
                run,
                lambda p: start_run(exp, rig="sil", episodes=n, seed=1, run_dir=p, progress=False),
                n,
            ),
        )
    except FlaplabError as exc:
        r = rewards_of(run)
        log(f"{Path(rdir).name} {key}: reference {name} stopped at {len(r)} episodes ({exc})")
    if r:
        log(f"{Path(rdir).name} {key}: reference {name} best {max(r):.4g} over {len(r)} episodes")
    return r


def experiment_on(key: str, truth_toml: str | Path):
    """The experiment `key` on the SIL of one rig (its sensor noise on)."""
    return load_experiment(EXPERIMENTS[key]["file"]).replace(
        sil_options=f"noise=1&rig={truth_toml}"
    )


def method_unit(
    run: str,
    key: str,
    truth_toml: str,
    method: str,
    seed: int,
    budget: int,
    twin_toml: str | None = None,
    refit_every: int | None = None,
) -> list[float]:
    """One training run (reused, resumed or started): the rewards of its rig episodes."""
    exp = experiment_on(key, truth_toml)
    if method == "bo":
        exp = exp.with_optimiser("bo")

    def make(p: Path) -> Path:
        return start_run(
            exp,
            rig="sil",
            episodes=budget,
            seed=seed,
            run_dir=p,
            progress=False,
            twin=twin_toml,
            refit_every=refit_every,
        )

    return timed(Path(run), lambda: ensure_run(Path(run), make, budget))


UNIT_TIMES = "bench-unit.json"


def timed(run: Path, fn: Callable[[], list[float]]) -> list[float]:
    """fn() (a run reused, resumed or started), its wall and CPU time added to run/UNIT_TIMES
    (this process's CPU: a run is one process; summed over the sessions that ran it)."""
    before = json.loads((run / UNIT_TIMES).read_text()) if (run / UNIT_TIMES).is_file() else {}
    w0, c0 = time.time(), time.process_time()
    out = fn()
    if run.is_dir():
        (run / UNIT_TIMES).write_text(
            json.dumps(
                {
                    "wall_s": before.get("wall_s", 0.0) + time.time() - w0,
                    "cpu_s": before.get("cpu_s", 0.0) + time.process_time() - c0,
                }
            )
        )
    return out


def unit_info(run: Path) -> dict:
    """What bench-twin knows of a run's cost: wall / CPU seconds, twin episodes."""
    info = json.loads((run / UNIT_TIMES).read_text()) if (run / UNIT_TIMES).is_file() else {}
    twin = run / "twin" / "episodes" / "episodes.jsonl"
    if twin.is_file():
        info["twin_episodes"] = sum(1 for line in twin.read_text().splitlines() if line.strip())
    return info


def identify_unit(rdir: str, truth_toml: str, rig_seed: int, seed: int) -> dict:
    return ensure_identified(Path(rdir), perturbed_rig(rig_seed), Path(truth_toml), seed, False)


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
        help="comma-separated subset of twin,bo,ac,refit to run (the others are only "
        "summarised; refit: the --refit figure's runs; without twin nothing is identified)",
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
    ap.add_argument(
        "--jobs", type=int, default=1, help="runs at a time, each in its own process (Ray)"
    )
    ap.add_argument(
        "--refit",
        action="store_true",
        help=f"also the refit figure: a poor first twin (the placeholder rig, no identification) "
        f"with and without --refit-every {REFIT_EVERY}, first seed, {', '.join(REFIT_EXPERIMENTS)}",
    )
    args = ap.parse_args()
    if args.jobs < 1:
        ap.error("--jobs must be >= 1")
    only_methods = set((args.only_method or "twin,bo,ac,refit").split(","))
    if not only_methods <= {"twin", "bo", "ac", "refit"}:
        ap.error(f"--only-method: twin, bo, ac or refit, got {args.only_method!r}")

    out = Path(args.out + ("-quick" if args.quick else ""))
    out.mkdir(parents=True, exist_ok=True)
    n_rigs, n_seeds = (1, 1) if args.quick else (args.rigs, args.seeds)
    t_start = time.time()
    ident: list[dict] = []
    runs: dict[str, dict[str, dict]] = {k: {} for k in EXPERIMENTS}
    # the best reward of each reference search on each rig: refs_runs[key][rig][search]
    refs_runs: dict[str, dict[str, dict[str, float]]] = {k: {} for k in EXPERIMENTS}

    def write() -> None:
        refs = {k: {g: max(v.values()) for g, v in r.items() if v} for k, r in refs_runs.items()}
        result = summarise(ident, runs, refs, n_rigs, n_seeds, THETA_NAMES)
        result["jobs"] = args.jobs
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
        truth_toml = rdir / "truth.toml"
        dump_rig(perturbed_rig(rig_seed), truth_toml)
        rigs[rig_name] = (rdir, rig_seed, truth_toml)
    backend = Backend("serial") if args.jobs <= 1 else Backend("ray", num_cpus=args.jobs)

    def run(tasks: list[Task], on_done, desc: str) -> None:
        try:
            run_tasks(tasks, backend, progress=False, desc=desc, say=log, on_done=on_done)
        except FlaplabError as exc:
            log(f"{desc}: {exc}")

    # identification first, every rig x seed (a few seconds each): a bench stopped during the
    # long training runs still has all of them (it used to identify a rig just before training
    # on it, so a session that ended in the training left 2 of 9 unidentified)
    seeds = range(n_seeds) if args.only_seed is None else [args.only_seed]
    idents: dict[tuple[int, str], dict] = {}
    id_tasks: list[Task] = []
    id_keys: list[tuple[int, str]] = []
    for s in seeds:
        for rig_name, (rdir, rig_seed, truth_toml) in rigs.items():
            seed = args.first_seed + s
            if (
                args.summary_only
                or ("twin" not in only_methods and not args.identify_only)
                or identified_toml(rdir, seed).with_suffix(".json").is_file()
            ):
                info = ensure_identified(rdir, None, truth_toml, seed, True)
                if info is not None:
                    idents[(s, rig_name)] = info
                continue
            id_keys.append((s, rig_name))
            id_tasks.append(
                Task(
                    f"identify-{rig_name}-s{seed}",
                    identify_unit,
                    (str(rdir), str(truth_toml), rig_seed, seed),
                )
            )

    def identified(i: int, info: dict) -> None:
        idents[id_keys[i]] = info

    run(id_tasks, identified, "identify")
    for (s, rig_name), info in sorted(idents.items()):
        ident.append(info)
        log(
            f"{rig_name} s{args.first_seed + s}: identified ({info['episodes']} episodes), max "
            f"param error {100 * max(info['param_rel_err'].values()):.2f} %, effort NRMSE "
            f"{100 * info['effort_nrmse']:.2f} %"
        )
    write()
    if args.identify_only:
        print(Path(args.result).read_text())
        return 0

    # every run is one task: the reference searches of each rig (the best known reward on it,
    # run once and reused) and each (rig, seed, experiment, method), the longest first
    tasks: list[tuple[tuple[int, float], Task, Callable[[list[float]], None]]] = []
    for rig_name, (rdir, _rig_seed, truth_toml) in rigs.items():
        for key, spec in EXPERIMENTS.items():
            if args.only_experiment not in (None, key):
                continue
            n_ref = 60 if args.quick else spec["reference_episodes"]
            for name, (_config, cap) in REFERENCE_SEARCHES.items():
                n = n_ref if cap is None else min(cap, n_ref)
                refs_runs[key].setdefault(rig_name, {})

                def ref_done(rew, key=key, rig_name=rig_name, name=name) -> None:
                    if rew:
                        refs_runs[key][rig_name][name] = max(rew)

                if args.summary_only or finished(rdir / f"{key}-ref-{name}", n):
                    ref_done(rewards_of(rdir / f"{key}-ref-{name}"))
                    continue
                task = Task(
                    f"{rig_name}-{key}-ref-{name}",
                    reference_unit,
                    (str(rdir), key, str(truth_toml), name, n),
                )
                tasks.append(((-1, n * COST[key]), task, ref_done))
    for s in seeds:
        seed = args.first_seed + s
        for rig_name, (rdir, _rig_seed, truth_toml) in rigs.items():
            for key, spec in EXPERIMENTS.items():
                if args.only_experiment not in (None, key):
                    continue
                budget = 10 if args.quick else spec["budget"]
                variants = [("bo", "bo", None, None), ("ac", "ac", None, None)]
                if (s, rig_name) in idents:  # identified (or being summarised as identified)
                    variants.insert(0, ("twin", "twin", idents[(s, rig_name)], None))
                if args.refit and key in REFIT_EXPERIMENTS and s == 0:
                    dump_rig(RigParams(), rdir / POOR_TWIN, comment="the placeholder rig")
                    none = {"episodes": 0}  # no identification
                    variants += [
                        ("twin-poor", "twin", none, None),
                        (f"twin-poor-refit{REFIT_EVERY}", "twin", none, REFIT_EVERY),
                    ]
                for label, method, info, refit_every in variants:
                    run_dir = rdir / f"{key}-{label}-s{seed}"
                    offset = int(info["episodes"]) if info is not None else 0

                    def done(
                        rew,
                        key=key,
                        label=label,
                        rig_name=rig_name,
                        seed=seed,
                        offset=offset,
                        run_dir=run_dir,
                    ) -> None:
                        if not rew:
                            return
                        runs[key].setdefault(label, {})[f"{rig_name}-s{seed}"] = {
                            "rewards": rew,
                            "offset": offset,
                            "rig": rig_name,
                            "complete": complete(run_dir),
                            **unit_info(run_dir),
                        }
                        log(f"{rig_name} s{seed} {key} {label}: best {max(rew):.4g}")

                    base = "refit" if "poor" in label else label
                    if args.summary_only or base not in only_methods or finished(run_dir, budget):
                        # a run still going (another process) or stopped: summarised as far as
                        # it got, marked incomplete (it counts only if it reached the goal)
                        done(rewards_of(run_dir))
                        continue
                    twin_toml = None
                    if info is not None:
                        twin_toml = str(
                            rdir / POOR_TWIN if "poor" in label else identified_toml(rdir, seed)
                        )
                    task = Task(
                        f"{rig_name}-s{seed}-{key}-{label}",
                        method_unit,
                        (
                            str(run_dir),
                            key,
                            str(truth_toml),
                            method,
                            seed,
                            budget,
                            twin_toml,
                            refit_every,
                        ),
                    )
                    group = s if "poor" not in label else n_seeds  # the refit figure last
                    tasks.append(((group, budget * COST[key] * METHOD_COST[method]), task, done))
    write()
    # the references first (every goal needs them), then seed by seed (an interrupted bench has
    # every rig, experiment and method at its first seeds), the longest first within each
    tasks.sort(key=lambda t: (t[0][0], -t[0][1]))
    log(f"{len(tasks)} runs to do, {args.jobs} at a time")
    run(
        [t for _, t, _ in tasks],
        lambda i, rew: (tasks[i][2](rew), write()),
        "bench-twin",
    )
    write()
    print(Path(args.result).read_text())
    return 0


def summarise(ident, runs, refs, n_rigs, n_seeds, theta_names) -> dict:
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
        # best known on a rig: its reference searches' best or any run's on it, if higher
        best = dict(refs[key])
        for rs in runs[key].values():
            for r in rs.values():
                best[r["rig"]] = max(best.get(r["rig"], -math.inf), max(r["rewards"]))
        entry: dict = {
            "budget": spec["budget"],
            "within": spec["within"],
            "best_known": best,
            "reference_best": refs[key],
            "reference_episodes": spec["reference_episodes"],
        }
        to_goal: dict = {}
        per_run: dict = {}
        for method, rs in runs[key].items():
            counts = []
            for name, r in rs.items():
                b = best[r["rig"]]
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
                    "identification_episodes": r["offset"],
                    "complete": done,
                    **{k: r[k] for k in ("wall_s", "cpu_s", "twin_episodes") if k in r},
                }
            to_goal[method] = median_or_null(counts)
        # the refit figure's variants apart from the 3 x 3 medians (fewer runs)
        entry["rig_episodes_to_goal"] = {m: v for m, v in to_goal.items() if "poor" not in m}
        entry["per_run"] = {m: v for m, v in per_run.items() if "poor" not in m}
        if any("poor" in m for m in to_goal):
            entry["refit"] = {
                "first_twin": "the placeholder rig (no identification)",
                "refit_every": REFIT_EVERY,
                "rig_episodes_to_goal": {m: v for m, v in to_goal.items() if "poor" in m},
                "per_run": {m: v for m, v in per_run.items() if "poor" in m},
            }
        result[key] = entry
    return result


if __name__ == "__main__":
    sys.exit(main())
