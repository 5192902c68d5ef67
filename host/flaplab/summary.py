"""What a run did, in one row: `flaplab summary RUN...|SWEEP` (read only).

    rows = [summarise_run(RunDir.open(p)[0]) for p in find_runs(["runs/sweep1"])]
    print(format_rows(rows)); write_csv(rows, "summary.csv")

Columns of a row (RunSummary):
  run, experiment, optimiser, seed, overrides   what ran (overrides: a sweep's --set values)
  episodes                                      recorded episodes (of `budget`)
  best_reward, best_episode                     the best recorded reward and its episode (from 0)
  episodes_to_90, episodes_to_99                episodes until the best so far first reached 90%
                                                (99%) of the best: reward >= best * f for a
                                                positive best, reward >= best / f for a negative
                                                one (at most 1/f - 1 worse: the convention of
                                                `make bench-optim`); None for a zero best
  out_of_bounds                                 episodes punished out of bounds (never run)
  faults                                        faulted episodes by fault kind ("POSITION_LIMIT=3")
  wall_s                                        wall time of the episodes (sum of their timing)
  rig_s                                         device time of the executed episodes (the rig's
                                                own clock; 0 for the shape-only square wave)
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FlaplabError
from .runs import CONFIG, RunDir


@dataclass(frozen=True)
class RunSummary:
    run: str
    experiment: str
    optimiser: str
    seed: int
    overrides: str
    episodes: int
    budget: int
    best_reward: float | None
    best_episode: int | None
    episodes_to_90: int | None
    episodes_to_99: int | None
    out_of_bounds: int
    faults: str
    wall_s: float
    rig_s: float


def episodes_to_fraction(rewards: np.ndarray, fraction: float) -> int | None:
    """Episodes until the best so far first reached `fraction` of the best (module docstring)."""
    if not len(rewards):
        return None
    best = float(np.max(rewards))
    if best == 0.0:
        return None
    threshold = best * fraction if best > 0 else best / fraction
    return int(np.argmax(rewards >= threshold)) + 1


def fault_counts(episodes: Iterable[dict[str, Any]]) -> Counter:
    """Faulted episodes by fault kind (an episode latching two kinds counts for both)."""
    out: Counter = Counter()
    for e in episodes:
        faults = e.get("fault")
        if isinstance(faults, str):
            faults = [faults]
        for f in faults or ():
            out[str(f)] += 1
    return out


def summarise_run(run: RunDir) -> RunSummary:
    """One row for a run (pure: reads only what RunDir.open loaded)."""
    eps = run.episodes
    r = run.rewards()
    exp = run.config.get("experiment", {})
    meta = run.config.get("sweep", {})
    best = int(np.argmax(r)) if len(r) else None
    timing = [e.get("timing") or {} for e in eps]
    faults = fault_counts(eps)
    return RunSummary(
        run=str(run.path),
        experiment=str(meta.get("experiment") or exp.get("name", "?")),
        optimiser=str(exp.get("optimiser", "?")),
        seed=int(run.config.get("seed", -1)),
        overrides=" ".join(f"{k}={v}" for k, v in (meta.get("overrides") or {}).items()),
        episodes=len(eps),
        budget=int(run.config.get("budget", len(eps))),
        best_reward=None if best is None else float(r[best]),
        best_episode=best,
        episodes_to_90=episodes_to_fraction(r, 0.9),
        episodes_to_99=episodes_to_fraction(r, 0.99),
        out_of_bounds=sum(bool(e.get("out_of_bounds")) for e in eps),
        faults=" ".join(f"{k}={n}" for k, n in sorted(faults.items())),
        wall_s=float(sum(float(t.get("wall_s") or 0.0) for t in timing)),
        rig_s=float(sum(float(t.get("device_s") or 0.0) for t in timing)),
    )


def find_runs(paths: Sequence[str | Path]) -> list[Path]:
    """Run directories: each path a run (has config.json) or a directory holding runs (a sweep,
    a comparison: every config.json below it), in sorted order per path."""
    out: list[Path] = []
    for p in map(Path, paths):
        if (p / CONFIG).is_file():
            out.append(p)
        elif p.is_dir():
            found = sorted(c.parent for c in p.rglob(CONFIG))
            if not found:
                raise FlaplabError(f"{p} holds no run directory (no config.json below it)")
            out += found
        else:
            raise FlaplabError(f"no run directory at {p}")
    return out


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.1f}" if abs(v) >= 1000 else f"{v:.4g}"
    return str(v)


def format_rows(rows: Sequence[RunSummary], root: Path | None = None) -> str:
    """A fixed-width text table (numbers to 4 significant digits; runs relative to `root`)."""
    cols = [f.name for f in fields(RunSummary)]
    heads = {
        "episodes_to_90": "to 90%",
        "episodes_to_99": "to 99%",
        "best_reward": "best",
        "best_episode": "at",
        "out_of_bounds": "OOB",
    }
    table = []
    for row in rows:
        d = asdict(row)
        if root is not None:
            try:
                d["run"] = str(Path(d["run"]).relative_to(root))
            except ValueError:
                pass
        table.append([_cell(d[c]) for c in cols])
    keep = [i for i, c in enumerate(cols) if c != "overrides" or any(t[i] != "" for t in table)]
    header = [heads.get(cols[i], cols[i]) for i in keep]
    widths = [max(len(header[k]), *(len(t[i]) for t in table)) for k, i in enumerate(keep)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
    for t in table:
        lines.append("  ".join(t[i].ljust(w) for i, w in zip(keep, widths, strict=True)))
    return "\n".join(lines)


def write_csv(rows: Sequence[RunSummary], path: Path | str) -> Path:
    """Every column of every row, full precision (a table for pandas/polars/spreadsheets)."""
    path = Path(path)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[fl.name for fl in fields(RunSummary)])
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if v is None else v) for k, v in asdict(row).items()})
    return path
