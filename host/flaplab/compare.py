"""Compare optimisers on one experiment over seeds: sample efficiency, measured honestly.

    summary = compare(CompareSpec(experiment="square_fixed",
                                  optimisers=("ac", "random", "cmaes", "bo"),
                                  seeds=(0, 1, 2, 3, 4), episodes={"bo": 300},
                                  out_dir=Path("runs/cmp")))

What it does, per (optimiser, seed):
  1. a run like any other (a run directory <out>/<opt>-s<seed>/ with episodes.jsonl and
     checkpoints, planned for its whole budget), driven by flaplab.train.resume_run in segments:
     it stops at each budget of a grid (10, 20, 30, 50, ..., the table budgets, the end), where
     the optimiser restored from the segment's final checkpoint names its recommend(), then
     resumes exactly. An existing run is continued where it stopped, so a comparison killed at
     any point continues; a run that passed a grid budget without stopping (one made by
     `flaplab train`) is replayed through a fresh optimiser for the missing recommendations;
  2. (see 1: the recommendation at each grid budget, without evaluating anything);
  3. the honest figure: each recommendation's reward on the noise-free objective -- the SIL with
     its sensor noise off (same plant, same controller; episodes of a noise-free SIL repeat to
     ~1e-5 relative, the residue being the blend from the previous trajectory), the shape-only
     objective as it is, on a board the mean of `board_reruns` re-runs. Out-of-bounds
     recommendations get the experiment's punishment, as in the runs. Rewards are cached per
     distinct action, so a recommendation that did not change costs nothing.
  Runs of different optimisers and seeds are independent: with jobs > 1 they run in that many
  processes (SIL only; a board is one device), each with one torch thread.

Then, across seeds: median and interquartile range of (a) the noise-free reward of the
recommendation and (b) the best observed (noisy) reward so far, against episodes; a table at the
budgets 100, 300, 1,000, 3,000 and the experiment's own (the report's) budget; compare.json and
compare.png in the output directory.

Reference values in the summary:
  optimum       the exact optimum where one is known (the fixed-frequency square wave: its
                truncated Fourier series, flaplab.rewards.SquareWave.optimum_reward), else None
  best_known    the best noise-free reward of any recommendation of any run (or the optimum)
  random_median the median reward of a uniformly random action: the random-search runs' own
                fresh draws (not their re-evaluations) when random is compared, else
                `random_probe` random actions evaluated noise-free
  gap closed    (reward - random_median) / (best_known - random_median), per method and budget

SIL runs use on_fault="punish" (a faulted episode is recorded with the minimum punishment and
the run goes on; the experiment files leave that choice to the SIL); on a board the experiment's
own choice stands.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlencode

import numpy as np
from tqdm import tqdm

from .errors import FlaplabError
from .experiments import Experiment, load_experiment
from .rewards import SquareWave
from .runs import RunDir, atomic_write_json
from .train import build_optimiser, open_evaluator, resume_run, rig_url, run_config

#: The budgets of the table (plus the experiment's own budget).
TABLE_BUDGETS = (100, 300, 1000, 3000)
#: Budgets at which recommendations are evaluated (plus every table budget and each run's end).
GRID = (
    10,
    20,
    30,
    50,
    75,
    100,
    150,
    200,
    250,
    300,
    400,
    500,
    750,
    1000,
    1300,
    1500,
    2000,
    2500,
    3000,
    4000,
    5000,
    6000,
)
#: Tolerance of a replayed ask against the recorded action (flaplab.train uses the same).
REPLAY_ATOL = 1e-9
#: Cost order for scheduling (most expensive first).
_COST = {"bo": 0, "ac": 1, "cmaes": 2, "random": 3}


@dataclass(frozen=True)
class CompareSpec:
    """One comparison. episodes: per-optimiser budgets; `default_episodes` for the rest (None:
    the experiment's own budget)."""

    experiment: str
    optimisers: tuple[str, ...]
    seeds: tuple[int, ...]
    out_dir: Path
    episodes: dict[str, int] = field(default_factory=dict)
    default_episodes: int | None = None
    rig: str | None = None
    jobs: int = 1
    board_reruns: int = 5
    random_probe: int = 256
    extra_budgets: tuple[int, ...] = ()

    def budget_of(self, optimiser: str, experiment) -> int:
        if optimiser in self.episodes:
            return int(self.episodes[optimiser])
        return int(self.default_episodes or experiment.episodes)


# ------------------------------------------------------------------------------------------------
# experiment variants


def experiment_for(experiment, optimiser: str, on_sil: bool):
    """The experiment run with `optimiser`: its own config if it is the experiment's optimiser
    (the report's table settings for the actor-critic), else the optimiser's default config."""
    from .optim import REGISTRY  # noqa: PLC0415 (heavy; loaded only when used)

    if optimiser not in REGISTRY:
        raise FlaplabError(f"unknown optimiser {optimiser!r} (known: {', '.join(REGISTRY)})")
    exp = experiment if optimiser == experiment.optimiser else experiment.with_optimiser(optimiser)
    if on_sil and exp.on_fault != "punish":
        exp = exp.replace(on_fault="punish")
    return exp


def noise_free_sil_options(options: str) -> str:
    """The sil:// query with the sensor noise off (noise=0) and no link faults."""
    pairs = [
        (k, v)
        for k, v in parse_qsl(options, keep_blank_values=True)
        if k
        not in ("noise", "drop", "corrupt", "delay", "delay_ms", "silent_after", "reset_at", "seed")
    ]
    return urlencode(pairs + [("noise", "0")])


def exact_optimum(experiment) -> float | None:
    """The exact optimum reward where the experiment has one (see the module docstring)."""

    r, a = experiment.reward, experiment.action
    if not isinstance(r, SquareWave) or a.free_frequency:
        return None
    if not math.isclose(a.frequency_hz, 1.0 / r.period_s, rel_tol=1e-9):
        return None
    m = a.q1.harmonics
    series = r.series_coeffs_rad(m)
    limits = np.deg2rad(a.q1.limits_deg())
    if np.any(np.abs(series) > limits + 1e-12) or (not a.q1.has_dc and series[0] != 0.0):
        return None  # the series is not reachable inside the box
    return float(r.optimum_reward(m))


# ------------------------------------------------------------------------------------------------
# one run: train (or reuse / resume), then the recommendations


def _run_name(optimiser: str, seed: int) -> str:
    return f"{optimiser}-s{seed}"


def grid_for(budget: int, extra: Sequence[int] = ()) -> list[int]:
    return sorted({b for b in (*GRID, *TABLE_BUDGETS, *extra) if 1 <= b <= budget} | {budget})


def _recommend_from_checkpoint(run_dir: Path, episodes: int) -> np.ndarray | None:
    """recommend() of the optimiser restored from the run's checkpoint, if it covers exactly
    `episodes` episodes (the end of a segment always does)."""

    run, _ = RunDir.open(run_dir)
    covered, state = run.load_checkpoint()
    if state is None or covered != episodes or len(run.episodes) != episodes:
        return None
    exp = Experiment.from_dict(run.config["experiment"])
    opt = build_optimiser(exp, int(run.config["seed"]), int(run.config["budget"]))
    opt.load_state_dict(state)
    return np.asarray(opt.recommend(), dtype=np.float64).copy()


def run_in_segments(
    exp,
    rig: str | None,
    budget: int,
    seed: int,
    run_dir: Path,
    grid: Sequence[int],
    log: Callable[[str], None],
) -> dict[int, np.ndarray]:
    """A run of `budget` episodes in run_dir (planned for `budget` from its first episode: the
    actor-critic's noise schedule and every optimiser's budget rules see the whole budget),
    stopped at each grid budget to take the optimiser's recommendation from its checkpoint, then
    resumed (flaplab.train.resume_run: exact, nothing lost or repeated). The recommendations are
    kept in <run>.recs.json as they come, so a comparison killed at any point continues."""

    recs_path = run_dir.with_name(run_dir.name + ".recs.json")
    recs: dict[int, np.ndarray] = {}
    if recs_path.exists():
        try:
            recs = {
                int(k): np.asarray(v, dtype=np.float64)
                for k, v in json.loads(recs_path.read_text()).items()
            }
        except (OSError, ValueError, json.JSONDecodeError):
            recs = {}
    if (run_dir / "config.json").exists():
        run, _ = RunDir.open(run_dir)
        stored = run.config
        same_experiment = json.loads(json.dumps(stored.get("experiment"))) == json.loads(
            json.dumps(exp.to_dict())
        )
        if (
            int(stored.get("budget", -1)) != budget
            or int(stored.get("seed", -1)) != seed
            or not same_experiment
        ):
            what = (
                "another experiment or optimiser config"
                if not same_experiment
                else f"budget {stored.get('budget')}, seed {stored.get('seed')}"
            )
            raise FlaplabError(f"{run_dir} holds another run ({what}); use another --out")
        done = len(run.episodes)
        run.close()
    else:
        # as flaplab.train.start_run creates it, but run in segments: one stop per grid budget
        config = run_config(
            exp, seed, budget, rig_url(exp, rig, seed), compare={"grid": list(grid)}
        )
        RunDir.create(run_dir, config, target_episodes=budget).close()
        done = 0
    for b in grid:
        if b in recs:
            continue
        if done > b:
            continue  # passed without a stop (a run made elsewhere): replayed below
        if done < b:
            resume_run(run_dir, episodes=b, progress=False, log=log)
            done = b
        rec = _recommend_from_checkpoint(run_dir, b)
        if rec is not None:
            recs[b] = rec
            atomic_write_json(
                recs_path, {str(k): [float(x) for x in v] for k, v in sorted(recs.items())}
            )
    missing = [b for b in grid if b not in recs]
    if missing:
        log(f"{run_dir.name}: replaying the run for the recommendations at {missing}")
        for b, rec in zip(missing, recommendations(run_dir, missing), strict=False):
            recs[b] = rec
    RunDir.open(run_dir)[0].set_state(target_episodes=budget, completed=done >= budget)
    return recs


def recommendations(run_dir: Path, grid: Sequence[int]) -> list[np.ndarray]:
    """Replay a stored run through a fresh optimiser built from its own config (every replayed
    ask must equal the recorded action); its recommend() after each grid budget. For runs that
    were not stopped at those budgets (e.g. made by `flaplab train`)."""

    run, _ = RunDir.open(run_dir)
    exp = Experiment.from_dict(run.config["experiment"])
    opt = build_optimiser(exp, int(run.config["seed"]), int(run.config["budget"]))
    wanted = set(int(b) for b in grid)
    if max(wanted) > len(run.episodes):
        raise FlaplabError(
            f"{run_dir} holds {len(run.episodes)} episodes, fewer than the budget {max(wanted)}"
        )
    out: list[np.ndarray] = []
    for rec in run.episodes[: max(wanted)]:
        z = np.asarray(rec["action"], dtype=np.float64)
        asked = opt.ask()
        if asked.shape != z.shape or not np.allclose(asked, z, rtol=0.0, atol=REPLAY_ATOL):
            raise FlaplabError(
                f"{run_dir}: replaying episode {rec['episode']}, the optimiser asks another action "
                "than the run recorded (other software versions or thread counts?)"
            )
        opt.tell(z, float(rec["reward"]))
        if rec["episode"] + 1 in wanted:
            out.append(np.asarray(opt.recommend(), dtype=np.float64).copy())
    return out


class NoiseFreeEvaluator:
    """Reward of an action on the noise-free objective, cached per action (see the module
    docstring). One device session for all evaluations."""

    def __init__(self, experiment, rig: str | None, seed: int, reruns: int):

        self.experiment = experiment
        if experiment.needs_rig:
            kind = rig or experiment.rig
            if kind == "sil":
                exp = experiment.replace(sil_options=noise_free_sil_options(experiment.sil_options))
                url, self.reruns = rig_url(exp, "sil", seed), 1
            else:
                exp, url, self.reruns = (
                    experiment,
                    rig_url(experiment, kind, seed),
                    max(1, int(reruns)),
                )
        else:
            exp, url, self.reruns = experiment, "shape", 1
        self.url = url
        self._evaluator = open_evaluator(exp, url)
        self._cache: dict[bytes, float] = {}

    def __call__(self, z: np.ndarray) -> float:
        z = np.asarray(z, dtype=np.float64)
        key = z.tobytes()
        if key not in self._cache:
            self._cache[key] = float(
                np.mean([self._evaluator(z).reward for _ in range(self.reruns)])
            )
        return self._cache[key]

    def close(self) -> None:
        self._evaluator.close()


def evaluate_run(
    run_dir: Path,
    exp,
    rig: str | None,
    seed: int,
    budget: int,
    extra: Sequence[int],
    reruns: int,
    log: Callable[[str], None] = lambda m: None,
) -> dict[str, Any]:
    """Run (or finish) one run in segments, then evaluate its recommendations noise-free: the
    per-run result compare() aggregates (also written beside the run as <run>.eval.json)."""

    grid = grid_for(budget, extra)
    by_budget = run_in_segments(exp, rig, budget, seed, run_dir, grid, log)
    recs = [by_budget[b] for b in grid]
    run, _ = RunDir.open(run_dir)
    rewards = run.rewards()[:budget]
    best_so_far = np.maximum.accumulate(rewards)
    ev = NoiseFreeEvaluator(exp, rig, seed, reruns)
    try:
        values = [ev(z) for z in recs]
    finally:
        ev.close()
    return {
        "run": str(run_dir),
        "optimiser": exp.optimiser,
        "seed": seed,
        "budget": budget,
        "grid": grid,
        "recommendation": [[float(v) for v in z] for z in recs],
        "noise_free_reward": values,
        "best_observed": [float(best_so_far[b - 1]) for b in grid],
        "observed_rewards_median": float(np.median(rewards)),
        "evaluated_with": ev.url,
        "wall_s": None,
    }


def _task(args: tuple) -> dict[str, Any]:
    """One (optimiser, seed): run + evaluate. Runs in a worker process when jobs > 1."""
    exp_dict, rig, seed, budget, run_dir, extra, reruns, threads = args
    if threads:
        import torch  # noqa: PLC0415 (heavy; loaded only when used)

        torch.set_num_threads(threads)

    exp = Experiment.from_dict(exp_dict)
    run_dir = Path(run_dir)
    t0 = time.perf_counter()
    eval_path = run_dir.with_name(run_dir.name + ".eval.json")
    if eval_path.exists():
        try:
            cached = json.loads(eval_path.read_text())
            if cached.get("budget") == budget and cached.get("grid") == grid_for(budget, extra):
                return cached
        except (OSError, json.JSONDecodeError):
            pass
    result = evaluate_run(run_dir, exp, rig, seed, budget, extra, reruns)
    result["wall_s"] = time.perf_counter() - t0

    atomic_write_json(eval_path, result)
    return result


# ------------------------------------------------------------------------------------------------
# the comparison


def compare(
    spec: CompareSpec, log: Callable[[str], None] | None = None, progress: bool = True
) -> dict[str, Any]:
    """Run (or finish) every run of the comparison, evaluate, aggregate, write compare.json/png."""

    say = log or (lambda m: print(m, file=sys.stderr, flush=True))
    base = load_experiment(spec.experiment)
    if not spec.optimisers or not spec.seeds:
        raise FlaplabError("compare needs at least one optimiser and one seed")
    on_board = base.needs_rig and (spec.rig or base.rig) not in ("sil",)
    jobs = max(1, int(spec.jobs))
    if on_board and jobs > 1:
        say("compare: one board is one device: running the runs one after another")
        jobs = 1
    out = Path(spec.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tasks = []
    for name in spec.optimisers:
        exp = experiment_for(base, name, on_sil=base.needs_rig and not on_board)
        budget = spec.budget_of(name, base)
        for seed in spec.seeds:
            tasks.append(
                (
                    _COST.get(name, 1),
                    name,
                    seed,
                    (
                        exp.to_dict(),
                        spec.rig,
                        int(seed),
                        budget,
                        str(out / _run_name(name, seed)),
                        tuple(spec.extra_budgets),
                        spec.board_reruns,
                        1 if jobs > 1 else 0,
                    ),
                )
            )
    tasks.sort(key=lambda t: (t[0], t[2]))
    results: list[dict[str, Any]] = []

    bar = tqdm(
        total=len(tasks),
        desc=f"compare {base.name}",
        unit="run",
        disable=not progress,
        file=sys.stderr,
    )
    try:
        if jobs == 1:
            for _, name, seed, args in tasks:
                results.append(_task(args))
                bar.update(1)
                bar.set_postfix(last=f"{name}-s{seed}", refresh=False)
        else:
            with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
                futures = {pool.submit(_task, args): (name, seed) for _, name, seed, args in tasks}
                for fut in as_completed(futures):
                    results.append(fut.result())
                    bar.update(1)
                    bar.set_postfix(last="{}-s{}".format(*futures[fut]), refresh=False)
    finally:
        bar.close()
    summary = summarise(base, spec, results, say)
    atomic_write_json(out / "compare.json", summary)
    try:
        summary["plot"] = str(plot_summary(summary, out / "compare.png"))
    except Exception as exc:  # a plot failure must not lose the figures
        say(
            f"compare: plotting failed ({type(exc).__name__}: {exc}); the figures are in "
            f"{out / 'compare.json'}"
        )
    atomic_write_json(out / "compare.json", summary)
    return summary


def _random_median(base, spec: CompareSpec, results: list[dict[str, Any]]) -> tuple[float, str]:

    rnd = [r for r in results if r["optimiser"] == "random"]
    if rnd:
        rewards = []
        for r in rnd:  # fresh draws only: random search also re-runs its incumbent
            run = RunDir.open(Path(r["run"]))[0]
            seen: set[bytes] = set()
            for z, reward in zip(run.actions(), run.rewards()[: r["budget"]], strict=False):
                if z.tobytes() not in seen:
                    seen.add(z.tobytes())
                    rewards.append(reward)
        return (
            float(np.median(rewards)),
            f"median of the {len(rewards)} fresh random actions of the random-search runs",
        )
    exp = experiment_for(
        base, base.optimiser, on_sil=base.needs_rig and (spec.rig or base.rig) == "sil"
    )
    ev = NoiseFreeEvaluator(exp, spec.rig, 0, spec.board_reruns)
    try:
        rng = np.random.default_rng(0)
        values = [ev(exp.action.sample(rng)) for _ in range(spec.random_probe)]
    finally:
        ev.close()
    return float(
        np.median(values)
    ), f"median of {spec.random_probe} uniformly random actions, noise-free"


def _quantiles(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64)
    q25, q50, q75 = np.quantile(v, [0.25, 0.5, 0.75])
    return {"median": float(q50), "q25": float(q25), "q75": float(q75), "n": int(len(v))}


def summarise(base, spec: CompareSpec, results: list[dict[str, Any]], say=print) -> dict[str, Any]:
    optimum = exact_optimum(base)
    random_median, random_how = _random_median(base, spec, results)
    all_values = [v for r in results for v in r["noise_free_reward"]]
    best_known = max(all_values + ([optimum] if optimum is not None else []))
    table_budgets = sorted({int(b) for b in (*TABLE_BUDGETS, base.episodes, *spec.extra_budgets)})
    per_opt: dict[str, Any] = {}
    for name in spec.optimisers:
        runs = [r for r in results if r["optimiser"] == name]
        if not runs:
            continue
        grid = sorted(set.intersection(*(set(r["grid"]) for r in runs)))
        curve = {}
        for b in grid:
            nf = [r["noise_free_reward"][r["grid"].index(b)] for r in runs]
            ob = [r["best_observed"][r["grid"].index(b)] for r in runs]
            curve[str(b)] = {"noise_free": _quantiles(nf), "best_observed": _quantiles(ob)}
        per_opt[name] = {
            "seeds": sorted(r["seed"] for r in runs),
            "episodes": runs[0]["budget"],
            "curve": curve,
            "median_best": {
                str(b): curve[str(b)]["noise_free"]["median"]
                for b in table_budgets
                if str(b) in curve
            },
            "runs": [r["run"] for r in runs],
        }
    span = best_known - random_median
    for d in per_opt.values():
        d["gap_closed"] = {
            b: (v - random_median) / span if span > 0 else None for b, v in d["median_best"].items()
        }
        if optimum is not None and optimum < 0:
            d["fraction_of_optimum"] = {
                b: optimum / v if v < 0 else 1.0 for b, v in d["median_best"].items()
            }
    return {
        "experiment": base.name,
        "source": base.source,
        "report_budget": base.episodes,
        "seeds": len(spec.seeds),
        "optimum": optimum,
        "best_known": best_known,
        "random_median": random_median,
        "random_median_from": random_how,
        "table_budgets": table_budgets,
        "optimisers": per_opt,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


# ------------------------------------------------------------------------------------------------
# output


def format_table(summary: dict[str, Any]) -> str:
    """The text table: median (over seeds) noise-free reward of the recommendation per budget."""
    budgets = summary["table_budgets"]
    head = f"{'optimiser':10s}" + "".join(f"{b:>12d}" for b in budgets) + f"{'at its end':>22s}"
    lines = [
        f"{summary['experiment']} ({summary['source']}), {summary['seeds']} seeds: median "
        "noise-free reward of the "
        f"recommendation (higher is better; report budget {summary['report_budget']})",
        head,
    ]
    for name, d in summary["optimisers"].items():
        cells = []
        for b in budgets:
            v = d["median_best"].get(str(b))
            cells.append(f"{v:>12.5g}" if v is not None else f"{'-':>12s}")
        end = d["curve"][str(d["episodes"])]["noise_free"]["median"]
        cells.append(f"{end:>14.5g} @{d['episodes']:<6d}")
        lines.append(f"{name:10s}" + "".join(cells))
    lines.append(
        f"optimum {summary['optimum']!r}, best known {summary['best_known']:.6g}, "
        f"random median {summary['random_median']:.6g} ({summary['random_median_from']})"
    )
    lines.append("gap closed (reward - random median) / (best known - random median):")
    for name, d in summary["optimisers"].items():
        cells = []
        for b in budgets:
            v = d["gap_closed"].get(str(b))
            cells.append(f"{v:>12.4f}" if v is not None else f"{'-':>12s}")
        lines.append(f"{name:10s}" + "".join(cells))
    return "\n".join(lines)


def plot_summary(summary: dict[str, Any], path: Path) -> Path:
    """compare.png: (1) noise-free reward of the recommendation, (2) its distance to the best
    known reward (log), (3) the best observed (noisy) reward so far -- median and interquartile
    band across seeds, against episodes."""
    import matplotlib  # noqa: PLC0415 (heavy; loaded only when used)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (heavy; loaded only when used)

    fig, axes = plt.subplots(1, 3, figsize=(17, 5))
    best, rnd, opt = summary["best_known"], summary["random_median"], summary["optimum"]
    colours = {"ac": "tab:red", "random": "tab:gray", "cmaes": "tab:blue", "bo": "tab:green"}
    for name, d in summary["optimisers"].items():
        xs = np.array([int(b) for b in d["curve"]])
        order = np.argsort(xs)
        xs = xs[order]
        c = colours.get(name)
        for ax, key, transform in (
            (axes[0], "noise_free", None),
            (axes[1], "noise_free", "regret"),
            (axes[2], "best_observed", None),
        ):
            q = [d["curve"][str(b)][key] for b in xs]
            med, lo, hi = (np.array([v[k] for v in q]) for k in ("median", "q25", "q75"))
            if transform == "regret":
                med, lo, hi = best - med, best - hi, best - lo
                floor = max(1e-12, 1e-9 * max(abs(best), 1.0))
                med, lo, hi = (np.maximum(a, floor) for a in (med, lo, hi))
            ax.plot(xs, med, label=f"{name} ({len(d['seeds'])} seeds)", color=c)
            ax.fill_between(xs, lo, hi, alpha=0.2, color=c)
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("episodes")
        ax.grid(True, which="both", alpha=0.3)
    for ax in (axes[0], axes[2]):
        ax.set_yscale("symlog", linthresh=max(1e-3, abs(best) if best != 0 else 1e-3))
        ax.axhline(rnd, color="k", ls=":", lw=1, label="random median")
        ax.set_ylim(top=best + 0.15 * max(abs(best), 1e-3))
        if opt is not None:
            ax.axhline(opt, color="k", ls="--", lw=1, label="exact optimum")
    axes[0].set_ylabel("noise-free reward of the recommendation")
    axes[1].set_yscale("log")
    axes[1].set_ylabel("best known reward - recommendation's reward")
    axes[2].set_ylabel("best observed reward so far (noisy)")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{summary['experiment']}: median and interquartile range over seeds")
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path
