"""Plots of a chapter 4 run: the total reward per episode, as in the report's figure 4.5.

For `flaplab plot DIR` (the host's command): dispatch on config.json ``"kind" == "rl"`` to

    plot_run(run_dir, out_dir=None) -> list[pathlib.Path]

which reads ``config.json`` and ``episodes.jsonl`` (a truncated last line is skipped with a
warning on stderr; any other damage is a FlaplabError naming the file and line), writes PNGs under
``out_dir`` (default ``<run_dir>/plots/``) and returns their paths, in this order:

    reward_per_episode.png        every episode's total reward, with its 30-episode moving mean
                                  (uniform filter, drawn at the window centres, as the chapter 5
                                  plots)
    reward_per_episode_zoom.png   the same rewards zoomed to the range of the episodes that stayed
                                  in bounds (out-of-bounds steps cost -10 each and dwarf the rest),
                                  with the 30-episode moving *median* (the mean is dragged far out
                                  of that range by single out-of-bounds episodes); episodes below
                                  the range are ticked on the lower edge

Episodes where a flap counted are marked in green in both.

It only reads the run; it never changes episodes.jsonl or config.json.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import FlaplabError
from .run import read_config, read_episodes

MOVING_EPISODES = 30  # the report's 30-sample uniform filter (chapter 5 plots use it too)


def plot_run(run_dir: Path | str, out_dir: Path | str | None = None) -> list[Path]:
    run_dir = Path(run_dir)
    meta = read_config(run_dir)
    episodes, warning = read_episodes(run_dir)
    if warning:
        print(f"flaplab: warning: {warning}", file=sys.stderr)
    if not episodes:
        raise FlaplabError(f"{run_dir} has no finished episode to plot yet")

    import matplotlib  # noqa: PLC0415 (heavy; loaded only when used)

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt  # noqa: PLC0415 (heavy; loaded only when used)

    reward = np.array([e["reward"] for e in episodes], dtype=float)
    index = np.arange(len(reward))
    in_bounds = np.array([e.get("out_of_bounds_steps", 0) == 0 for e in episodes])
    flapped = np.array([e.get("flaps", 0) > 0 for e in episodes])
    punishment = meta.get("config", {}).get("env", {}).get("punishment", "?")
    steps = episodes[-1].get("step", "?")
    title = (
        f"{meta.get('name', run_dir.name)} — punishment '{punishment}', "
        f"{len(reward)} episodes, {steps} steps"
    )

    out_dir = Path(out_dir) if out_dir is not None else run_dir / "plots"
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for zoom in (False, True):
        fig, ax = plt.subplots(figsize=(10, 4.5), layout="constrained")
        ax.plot(
            index, reward, lw=0.6, color="tab:blue", alpha=0.7, label="total reward per episode"
        )
        x, smooth = _moving(reward, MOVING_EPISODES, np.median if zoom else np.mean)
        if len(x):
            ax.plot(
                x,
                smooth,
                lw=1.8,
                color="tab:orange",
                label=f"moving {'median' if zoom else 'mean'} over {MOVING_EPISODES} episodes",
            )
        ax.scatter(
            index[flapped],
            reward[flapped],
            s=12,
            color="tab:green",
            zorder=3,
            label="a flap counted in the episode",
        )
        if zoom:
            lo, hi = _zoom_limits(reward, in_bounds)
            below = reward < lo
            if below.any():
                ax.scatter(
                    index[below],
                    np.full(below.sum(), lo),
                    marker="v",
                    s=14,
                    color="tab:red",
                    clip_on=False,
                    zorder=3,
                    label="episode below the zoomed range (out of bounds)",
                )
            ax.set_ylim(lo, hi)
        ax.axhline(0.0, color="black", lw=0.6)
        ax.set_xlabel("episode")
        ax.set_ylabel("total reward")
        ax.set_title(("zoomed: " if zoom else "") + title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        path = out_dir / ("reward_per_episode_zoom.png" if zoom else "reward_per_episode.png")
        tmp = path.with_name(path.stem + ".tmp.png")
        fig.savefig(tmp, dpi=120)
        plt.close(fig)
        tmp.replace(path)
        paths.append(path)
    return paths


def _moving(values: np.ndarray, width: int, statistic) -> tuple[np.ndarray, np.ndarray]:
    """`statistic` over each full window of `width` episodes, placed at the window centres."""
    if len(values) < width:
        return np.array([]), np.array([])
    windows = np.lib.stride_tricks.sliding_window_view(values, width)
    return np.arange(len(windows)) + (width - 1) / 2.0, statistic(windows, axis=1)


def _zoom_limits(reward: np.ndarray, in_bounds: np.ndarray) -> tuple[float, float]:
    """The range of the in-bounds episodes' rewards (or the 5-95 % range if none), with 0 in it."""
    chosen = reward[in_bounds] if in_bounds.any() else reward
    if in_bounds.any():
        lo, hi = float(chosen.min()), float(chosen.max())
    else:
        lo, hi = (float(v) for v in np.percentile(chosen, [5, 95]))
    lo, hi = min(lo, 0.0), max(hi, 0.0)
    pad = 0.08 * (hi - lo) if hi > lo else 1.0
    return lo - pad, hi + pad
