"""The comparison's runs: one trial per (optimiser, seed), run in segments to take each grid
budget's recommendation, then the recommendations judged on the noise-free objective (see
flaplab.compare). Trials run through flaplab.execute (serially, or as Ray tasks), the same path
as `flaplab sweep`."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlencode

import numpy as np

from ..errors import FlaplabError
from ..execute import Backend, Task, run_tasks
from ..experiments import Experiment, load_experiment
from ..optim import REGISTRY, AskQueue
from ..runs import RunDir, atomic_write_json
from ..sweep import check_same_run
from ..train import build_optimiser, open_evaluator, replay_episode, resume_run, rig_url, run_config
from .summary import TABLE_BUDGETS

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
    address: str | None = None
    board_reruns: int = 5
    random_probe: int = 256
    extra_budgets: tuple[int, ...] = ()

    def backend(self) -> Backend:
        """jobs 1 and no address: serially in this process; else Ray (embedded with `jobs` CPUs,
        or the cluster at `address`)."""
        if self.address:
            return Backend("ray", address=self.address)
        return Backend("serial") if self.jobs <= 1 else Backend("ray", num_cpus=self.jobs)

    def budget_of(self, optimiser: str, experiment) -> int:
        if optimiser in self.episodes:
            return int(self.episodes[optimiser])
        return int(self.default_episodes or experiment.episodes)


# ------------------------------------------------------------------------------------------------
# experiment variants


def experiment_for(experiment, optimiser: str, on_sil: bool):
    """The experiment run with `optimiser`: its own config if it is the experiment's optimiser
    (the report's table settings for the actor-critic), else the optimiser's default config."""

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
        check_same_run(run_dir, exp.to_dict(), seed, budget)
        run, _ = RunDir.open(run_dir)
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
        for b, rec in zip(missing, recommendations(run_dir, missing), strict=True):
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
    asked = AskQueue(opt) if run.config.get("ask_ahead") else None  # as the run asked
    for rec in run.episodes[: max(wanted)]:
        try:
            replay_episode(opt, rec, asked=asked)
        except FlaplabError as exc:
            raise FlaplabError(f"{run_dir}: {exc}") from None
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
        # unkeyed: each of the reruns of one action sees its own sensor noise (a SIL restarted
        # for one key would give them all the same)
        self._evaluator = open_evaluator(exp, url, keyed=False)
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


def fresh_rewards(run_dir: Path, budget: int) -> list[float]:
    """The rewards of the distinct actions of a run (random search re-runs its incumbent: those
    re-evaluations are not fresh random draws)."""

    run = RunDir.open(Path(run_dir))[0]
    seen: set[bytes] = set()
    out = []
    for z, reward in zip(run.actions(), run.rewards()[:budget], strict=False):
        if z.tobytes() not in seen:
            seen.add(z.tobytes())
            out.append(float(reward))
    return out


def compare_trial(
    exp_dict: dict,
    rig: str | None,
    seed: int,
    budget: int,
    run_dir: str,
    extra: tuple[int, ...],
    reruns: int,
) -> dict[str, Any]:
    """One (optimiser, seed) as a task: run + evaluate, cached in <run>.eval.json (a finished
    trial costs nothing the next time)."""

    exp = Experiment.from_dict(exp_dict)
    path = Path(run_dir)
    t0 = time.perf_counter()
    eval_path = path.with_name(path.name + ".eval.json")
    if eval_path.exists():
        try:
            cached = json.loads(eval_path.read_text())
            if cached.get("budget") == budget and cached.get("grid") == grid_for(budget, extra):
                if exp.optimiser == "random" and "fresh_rewards" not in cached:
                    cached["fresh_rewards"] = fresh_rewards(path, budget)
                return cached
        except (OSError, json.JSONDecodeError):
            pass
    result = evaluate_run(path, exp, rig, seed, budget, extra, reruns)
    if exp.optimiser == "random":
        result["fresh_rewards"] = fresh_rewards(path, budget)
    result["wall_s"] = time.perf_counter() - t0
    atomic_write_json(eval_path, result)
    return result


def random_probe_trial(exp_dict: dict, rig: str | None, n: int, reruns: int, path: str):
    """`n` uniformly random actions (rng seed 0) on the noise-free objective, cached in `path`:
    the random reference when random search is not among the compared optimisers."""

    cache = Path(path)
    if cache.exists():
        try:
            cached = json.loads(cache.read_text())
            if cached.get("n") == n and cached.get("experiment") == exp_dict:
                return cached["values"]
        except (OSError, json.JSONDecodeError):
            pass
    exp = Experiment.from_dict(exp_dict)
    ev = NoiseFreeEvaluator(exp, rig, 0, reruns)
    try:
        rng = np.random.default_rng(0)
        values = [ev(exp.action.sample(rng)) for _ in range(n)]
    finally:
        ev.close()
    atomic_write_json(cache, {"n": n, "experiment": exp_dict, "values": values})
    return values


@dataclass
class Trials:
    """What the comparison's trials produced: the per-run results and the random reference."""

    base: Any
    results: list[dict[str, Any]]
    random_median: float
    random_median_from: str


def run_trials(spec: CompareSpec, say: Callable[[str], None], progress: bool) -> Trials:
    """Run (or finish) every trial of the comparison (and the random probe if needed)."""

    base = load_experiment(spec.experiment)
    if not spec.optimisers or not spec.seeds:
        raise FlaplabError("compare needs at least one optimiser and one seed")
    on_board = base.needs_rig and (spec.rig or base.rig) not in ("sil",)
    out = Path(spec.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tasks: list[tuple[int, int, Task]] = []
    for name in spec.optimisers:
        exp = experiment_for(base, name, on_sil=base.needs_rig and not on_board)
        budget = spec.budget_of(name, base)
        for seed in spec.seeds:
            args = (
                exp.to_dict(),
                spec.rig,
                int(seed),
                budget,
                str(out / _run_name(name, seed)),
                tuple(spec.extra_budgets),
                spec.board_reruns,
            )
            task = Task(_run_name(name, seed), compare_trial, args, board=on_board)
            tasks.append((_COST.get(name, 1), int(seed), task))
    tasks.sort(key=lambda t: (t[0], t[1]))  # the most expensive first: the pool ends together
    ordered = [t for _, _, t in tasks]
    probe = "random" not in spec.optimisers
    if probe:
        exp = experiment_for(base, base.optimiser, on_sil=base.needs_rig and not on_board)
        probe_args = (
            exp.to_dict(),
            spec.rig,
            spec.random_probe,
            spec.board_reruns,
            str(out / "random_probe.json"),
        )
        ordered.append(Task("random-probe", random_probe_trial, probe_args, board=on_board))
    backend = spec.backend()
    if on_board and backend.kind == "ray" and not backend.address:
        say("compare: one board is one device: its runs go one after another")
    got = run_tasks(ordered, backend, progress=progress, desc=f"compare {base.name}", say=say)
    if probe:
        values = got.pop()
        return Trials(
            base,
            got,
            float(np.median(values)),
            f"median of {spec.random_probe} uniformly random actions, noise-free",
        )
    fresh = [v for r in got if r["optimiser"] == "random" for v in r["fresh_rewards"]]
    return Trials(
        base,
        got,
        float(np.median(fresh)),
        f"median of the {len(fresh)} fresh random actions of the random-search runs",
    )
