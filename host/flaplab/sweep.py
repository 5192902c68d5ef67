"""Sweeps: a grid of experiments x optimisers x seeds (x any experiment field overridden by
name), every trial an ordinary run directory, run as Ray tasks (flaplab.execute).

    spec = SweepSpec(experiments=("energy_sil", "ratio_2"), optimisers=("ac", "cmaes"),
                     seeds=(0, 1, 2), overrides=(("noise_scalar", (0.1, 0.8)),), episodes=200,
                     out_dir=Path("runs/sweep"))
    rows = sweep(spec, Backend("ray"))

Layout: <out>/sweep.json (the grid as last run) and one run directory per trial,
<out>/<experiment>/<optimiser>-s<seed>[-<field>=<value>...]/, which `flaplab resume`, `plot`,
`summary` and `export` take like any run. Its config.json holds the experiment as run (with the
overrides applied) and "sweep": {"experiment", "optimiser", "seed", "overrides"}.

Running the same sweep again finishes only what is missing: a complete trial is left alone, an
interrupted one resumed where it stopped (flaplab.train.resume_run: nothing lost, nothing run
twice), a missing one started. A directory that holds another run (other experiment settings,
seed or budget) is refused, never overwritten.

Overrides: FIELD is a key of the experiment's config (Experiment.to_dict()), dotted for nested
keys (`optimiser_config.warmup_episodes`, `action.q1.harmonics`, `controller.kp_counts_per_rad`)
or a bare name that occurs exactly once (`warmup_episodes`). Several values make a grid axis. A
field of one optimiser's config applies to the trials of that optimiser; a field no trial has is
an error. The changed experiment is validated as any experiment file is.
"""

from __future__ import annotations

import ast
import itertools
import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import FlaplabError
from .execute import Backend, Task, run_tasks
from .experiments import Experiment, load_experiment
from .optim import REGISTRY
from .runs import CONFIG, RunDir, atomic_write_json
from .train import build_optimiser, resume_run, rig_url, run_config


@dataclass(frozen=True)
class SweepSpec:
    """One sweep. optimisers None: each experiment's own optimiser; episodes None: each
    experiment's own budget; rig: 'sil' or a port for every rig experiment; board: the port of
    the board the board experiments (rig="board") run on, while SIL experiments stay on the SIL."""

    experiments: tuple[str, ...]
    seeds: tuple[int, ...]
    out_dir: Path
    optimisers: tuple[str, ...] | None = None
    overrides: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    episodes: int | None = None
    rig: str | None = None
    board: str | None = None

    def rig_of(self, experiment) -> str | None:
        """The rig of a trial: --rig for every rig experiment, else --board for the experiments
        that run on a board (rig="board"), else the experiment's own (sil)."""
        if not experiment.needs_rig:
            return None
        if self.rig:
            return self.rig
        return self.board if experiment.rig == "board" else None

    def __post_init__(self):
        if not self.experiments or not self.seeds:
            raise FlaplabError("a sweep needs at least one experiment and one seed")
        if self.optimisers is not None and not self.optimisers:
            raise FlaplabError("a sweep needs at least one optimiser")
        if self.episodes is not None and self.episodes < 1:
            raise FlaplabError("--episodes must be >= 1")
        for name, values in self.overrides:
            if not values:
                raise FlaplabError(f"--set {name}: no value")


@dataclass(frozen=True)
class Trial:
    """One run of the sweep (what `sweep_trial` gets)."""

    experiment: str
    optimiser: str
    seed: int
    overrides: dict[str, Any]
    budget: int
    url: str
    run_dir: Path
    experiment_config: dict[str, Any] = field(repr=False, compare=False)

    @property
    def name(self) -> str:
        return f"{self.experiment}/{self.run_dir.name}"

    @property
    def needs_board(self) -> bool:
        return self.url != "shape" and not self.url.startswith("sil://")


# ------------------------------------------------------------------------------------------------
# overrides


def parse_override(text: str) -> tuple[str, tuple[Any, ...]]:
    """'FIELD=V1[,V2...]' -> (FIELD, values). Values are Python literals where they parse (1, 0.3,
    (16, 16), None, True), else strings; commas inside brackets do not split."""
    name, sep, rest = text.partition("=")
    name = name.strip()
    if not sep or not name or not rest.strip():
        raise FlaplabError(f"--set: expected FIELD=VALUE[,VALUE...], got {text!r}")
    parts, depth, cur = [], 0, ""
    for ch in rest:
        depth += ch in "([{"
        depth -= ch in ")]}"
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    parts.append(cur)
    values = []
    for part in parts:
        part = part.strip()
        if not part:
            raise FlaplabError(f"--set {name}: an empty value in {rest!r}")
        try:
            values.append(ast.literal_eval(part))
        except (ValueError, SyntaxError):
            values.append(part)
    return name, tuple(values)


def _paths(d: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for k, v in d.items():
        out.append((*prefix, k))
        if isinstance(v, dict):
            out += _paths(v, (*prefix, k))
    return out


def resolve_field(config: dict[str, Any], name: str) -> tuple[str, ...] | None:
    """The key path of `name` in an experiment config (see the module docstring); None if the
    config has no such field; FlaplabError if a bare name is ambiguous."""
    paths = _paths(config)
    if "." in name:
        path = tuple(name.split("."))
        return path if path in paths else None
    hits = [p for p in paths if p[-1] == name]
    if len(hits) > 1:
        shortest = min(len(p) for p in hits)
        top = [p for p in hits if len(p) == shortest]
        if len(top) > 1:
            raise FlaplabError(
                f"--set {name}: ambiguous, give one of {', '.join('.'.join(p) for p in top)}"
            )
        return top[0]
    return hits[0] if hits else None


def apply_overrides(config: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """A copy of the experiment config with the overrides set (fields it lacks are skipped)."""
    out = json.loads(json.dumps(config))
    for name, value in overrides.items():
        path = resolve_field(out, name)
        if path is None:
            continue
        node = out
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = list(value) if isinstance(value, tuple) else value
    return out


def _tag(overrides: dict[str, Any]) -> str:
    def clean(v: Any) -> str:
        if isinstance(v, (tuple, list)):
            return "x".join(clean(x) for x in v)
        s = str(v).replace(" ", "")
        return re.sub(r"[^A-Za-z0-9._=+-]", "_", s)

    return "".join(f"-{k}={clean(v)}" for k, v in overrides.items())


# ------------------------------------------------------------------------------------------------
# the grid


def trials(spec: SweepSpec) -> list[Trial]:
    """Every trial of the grid, validated (bad settings fail here, before anything runs)."""

    names = [n for n, _ in spec.overrides]
    for n in names:
        if n.split(".")[0] in ("optimiser", "name"):
            raise FlaplabError(f"--set {n}: choose optimisers with --optimisers, not --set")
    if len(set(names)) != len(names):
        raise FlaplabError("--set names a field twice; give its values in one --set FIELD=V1,V2")
    combos = [
        dict(zip(names, values, strict=True))
        for values in itertools.product(*(v for _, v in spec.overrides))
    ] or [{}]
    out: list[Trial] = []
    used: set[str] = set()
    for exp_name in spec.experiments:
        base = load_experiment(exp_name)
        for opt in spec.optimisers or (base.optimiser,):
            if opt not in REGISTRY:
                raise FlaplabError(f"unknown optimiser {opt!r} (known: {', '.join(REGISTRY)})")
            exp = base if opt == base.optimiser else base.with_optimiser(opt)
            for combo in combos:
                config = exp.to_dict()
                applies = {k: v for k, v in combo.items() if resolve_field(config, k) is not None}
                used |= set(applies)
                try:
                    changed = Experiment.from_dict(apply_overrides(config, applies))
                except FlaplabError as exc:
                    raise FlaplabError(f"{exp_name} with {applies}: {exc}") from None
                budget = spec.episodes or changed.episodes
                for seed in spec.seeds:
                    build_optimiser(changed, seed, budget)  # config errors now, not in a worker
                    try:
                        url = rig_url(changed, spec.rig_of(changed), seed)
                    except FlaplabError as exc:
                        raise FlaplabError(f"{exc} (sweep: --board PORT or --rig PORT)") from None
                    run_dir = Path(spec.out_dir) / base.name / f"{opt}-s{seed}{_tag(applies)}"
                    out.append(
                        Trial(
                            base.name,
                            opt,
                            int(seed),
                            applies,
                            budget,
                            url,
                            run_dir,
                            changed.to_dict(),
                        )
                    )
    unused = [n for n in names if n not in used]
    if unused:
        raise FlaplabError(
            f"--set: no experiment of the sweep has a field {', '.join(map(repr, unused))} "
            "(see the keys of a run's config.json 'experiment')"
        )
    return out


def check_same_run(run_dir: Path, experiment_config: dict, seed: int, budget: int) -> None:
    """FlaplabError unless run_dir holds this run (same experiment settings, seed and budget)."""

    run, _ = RunDir.open(run_dir)
    stored = run.config
    same_experiment = json.loads(json.dumps(stored.get("experiment"))) == json.loads(
        json.dumps(experiment_config)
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


def sweep_trial(
    experiment_config: dict, url: str, seed: int, budget: int, run_dir: str, meta: dict
) -> dict[str, Any]:
    """One trial (a Ray task): start, resume or leave alone its run directory; its summary row."""

    path = Path(run_dir)
    t0 = time.perf_counter()
    if (path / CONFIG).exists():
        check_same_run(path, experiment_config, seed, budget)
        run, partial = RunDir.open(path)
        complete = len(run.episodes) >= budget and run.state.get("completed") and not partial
        status = "complete" if complete else "resumed"
    else:
        exp = Experiment.from_dict(experiment_config)
        RunDir.create(path, run_config(exp, seed, budget, url, sweep=meta), budget).close()
        status = "ran"
    if status != "complete":
        resume_run(path, progress=False, log=lambda m: None)
    run, _ = RunDir.open(path)
    rewards = run.rewards()
    return {
        **meta,
        "run": str(path),
        "status": status,
        "episodes": len(rewards),
        "best_reward": float(rewards.max()) if len(rewards) else None,
        "wall_s": time.perf_counter() - t0,
    }


def sweep(
    spec: SweepSpec, backend: Backend, progress: bool = True, say=None
) -> list[dict[str, Any]]:
    """Run (or finish) every trial; the rows in grid order. Writes <out>/sweep.json first."""

    grid = trials(spec)
    out = Path(spec.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(
        out / "sweep.json",
        {
            "experiments": list(spec.experiments),
            "optimisers": None if spec.optimisers is None else list(spec.optimisers),
            "seeds": list(spec.seeds),
            "overrides": {n: list(v) for n, v in spec.overrides},
            "episodes": spec.episodes,
            "rig": spec.rig,
            "board": spec.board,
            "trials": [
                {
                    "experiment": t.experiment,
                    "optimiser": t.optimiser,
                    "seed": t.seed,
                    "overrides": t.overrides,
                    "run": str(t.run_dir.relative_to(out)),
                }
                for t in grid
            ],
            "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        },
    )
    tasks = [
        Task(
            t.name,
            sweep_trial,
            (
                t.experiment_config,
                t.url,
                t.seed,
                t.budget,
                str(t.run_dir),
                {
                    "experiment": t.experiment,
                    "optimiser": t.optimiser,
                    "seed": t.seed,
                    "overrides": t.overrides,
                },
            ),
            board=t.needs_board,
        )
        for t in grid
    ]
    return run_tasks(tasks, backend, progress=progress, desc=f"sweep {out.name}", say=say)


def parse_seeds(text: str) -> tuple[int, ...]:
    """'5' -> 0..4; '0-4' -> 0..4; '1,3,7' -> those."""
    text = text.strip()
    try:
        if re.fullmatch(r"\d+", text):
            n = int(text)
            if n < 1:
                raise FlaplabError("--seeds must be >= 1")
            return tuple(range(n))
        if m := re.fullmatch(r"(\d+)-(\d+)", text):
            a, b = int(m[1]), int(m[2])
            if b < a:
                raise ValueError
            return tuple(range(a, b + 1))
        seeds = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise FlaplabError(f"--seeds: expected K, A-B or S1,S2,..., got {text!r}") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise FlaplabError(f"--seeds: expected distinct seeds, got {text!r}")
    return seeds
