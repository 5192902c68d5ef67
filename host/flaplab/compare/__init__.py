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
  Runs of different optimisers and seeds are independent trials (flaplab.execute, the path of
  `flaplab sweep`): serially with jobs 1, else as Ray tasks (an embedded instance with `jobs`
  CPUs, or the cluster at `address`), each with one torch thread; a board is one resource, so
  its runs go one after another.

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
                `random_probe` random actions evaluated noise-free (a trial of its own, cached
                in random_probe.json)
  gap closed    (reward - random_median) / (best_known - random_median), per method and budget

SIL runs use on_fault="punish" (a faulted episode is recorded with the minimum punishment and
the run goes on; the experiment files leave that choice to the SIL); on a board the experiment's
own choice stands.

Parts: flaplab.compare.runner (the trials: runs, recommendations, noise-free evaluation),
flaplab.compare.summary (the figures from the trials' results: pure), flaplab.compare.report
(the text table and compare.png).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..runs import atomic_write_json
from .report import format_table, plot_summary
from .runner import (
    GRID,
    CompareSpec,
    NoiseFreeEvaluator,
    evaluate_run,
    experiment_for,
    grid_for,
    noise_free_sil_options,
    recommendations,
    run_in_segments,
    run_trials,
)
from .summary import TABLE_BUDGETS, exact_optimum, summarise

__all__ = [
    "GRID",
    "TABLE_BUDGETS",
    "CompareSpec",
    "NoiseFreeEvaluator",
    "compare",
    "evaluate_run",
    "exact_optimum",
    "experiment_for",
    "format_table",
    "grid_for",
    "noise_free_sil_options",
    "plot_summary",
    "recommendations",
    "run_in_segments",
    "summarise",
]


def compare(
    spec: CompareSpec, log: Callable[[str], None] | None = None, progress: bool = True
) -> dict[str, Any]:
    """Run (or finish) every trial, summarise, write compare.json and compare.png."""
    say = log or (lambda m: print(m, file=sys.stderr, flush=True))
    trials = run_trials(spec, say, progress)
    summary = summarise(
        trials.base, spec, trials.results, trials.random_median, trials.random_median_from
    )
    out = Path(spec.out_dir)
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
