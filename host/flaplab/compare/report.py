"""The comparison's table (text) and figure (compare.png)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np


def _num(v: float | None) -> str:
    """A figure for a printed table: 5 significant digits, or 'none'."""
    return "none" if v is None else f"{v:.5g}"


def plain_ticks(axis, minor: bool) -> None:
    """Tick labels as plain numbers ("-1", "20", "0.1") on a log or symlog axis, not "-10^0" or
    "2x10^1"; minor ticks labelled too where `minor` (a log axis spanning less than a decade
    has no other labels)."""
    from matplotlib.ticker import FuncFormatter, NullFormatter  # noqa: PLC0415 (matplotlib is heavy)

    plain = FuncFormatter(lambda v, _: f"{v:g}")
    axis.set_major_formatter(plain)
    axis.set_minor_formatter(plain if minor else NullFormatter())


def format_table(summary: dict[str, Any]) -> str:
    """The text table: median (over seeds) noise-free reward of the recommendation per budget."""
    budgets = summary["table_budgets"]
    head = f"{'optimiser':10s}" + "".join(f"{b:>12d}" for b in budgets) + f"{'at its end':>22s}"
    lines = [
        f"{summary['experiment']} ({summary['source']}), {summary['seeds']} seeds: median "
        "noise-free reward of the recommendation (higher is better; report budget "
        f"{summary['report_budget']})",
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
        f"optimum {_num(summary['optimum'])}, best known {_num(summary['best_known'])}, "
        f"random median {_num(summary['random_median'])} ({summary['random_median_from']})"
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
    import matplotlib  # noqa: PLC0415 (matplotlib is heavy: only a plot needs it)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, 3, figsize=(17, 5.6))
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
    axes[1].set_yscale("log")
    for ax in axes:  # after every set_yscale (it resets the formatters)
        lo, hi = ax.get_xlim()
        plain_ticks(ax.xaxis, minor=hi < 100 * max(lo, 1e-9))  # minor labels over < 2 decades
        plain_ticks(ax.yaxis, minor=ax is axes[1])
    axes[0].set_ylabel("noise-free reward of the recommendation")
    axes[1].set_ylabel("best known reward - recommendation's reward")
    axes[2].set_ylabel("best observed reward so far (noisy)")
    # the legend below the panels, never over the curves
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=9)
    fig.suptitle(f"{summary['experiment']}: median and interquartile range over seeds")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path
