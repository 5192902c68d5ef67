"""The comparison's figures from its trials' results: pure (no episode is run, no file read)."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ..rewards import SquareWave

#: The budgets of the table (plus the experiment's own budget).
TABLE_BUDGETS = (100, 300, 1000, 3000)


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


def _quantiles(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64)
    q25, q50, q75 = np.quantile(v, [0.25, 0.5, 0.75])
    return {"median": float(q50), "q25": float(q25), "q75": float(q75), "n": int(len(v))}


def summarise(
    base, spec, results: list[dict[str, Any]], random_median: float, random_how: str
) -> dict[str, Any]:
    """The comparison's figures from the trials' results (pure: runs nothing, reads nothing):
    per optimiser the median and IQR over seeds at each grid budget, the table budgets' medians,
    the gap closed, and the reference values (see flaplab.compare)."""
    optimum = exact_optimum(base)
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
