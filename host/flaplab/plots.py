"""The report's figures from a stored run (read only: plotting never changes a run).

    plot_run(run_dir, out_dir=None) -> [paths]   writes into <run>/plots/ by default:

  rewards.png      reward per episode, raw and filtered with the report's uniform convolution 30
                   samples wide (figures 5.3, 5.9); the random warm-up shaded yellow as in the
                   report; out-of-bounds episodes marked; the square wave's exact optimum drawn
  trajectories.png the best and the last episode's trajectory (figures 5.4, 5.11): for the square
                   wave, the square wave and the window the reward covers; for a rig, q1 and q2
                   references over the episode and, where recorded, the measured q1 and effort
  amplitude.png    mean absolute coefficient amplitude of each episode's action (figure 5.10),
                   raw and filtered

Chapter-4 runs (config "kind": "rl") are drawn by the RL part's own flaplab.rl.plots.plot_run.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from .action import Trajectory
from .errors import FlaplabError
from .experiments import Experiment
from .runs import RunDir, _read_json

FILTER_SAMPLES = 30  # the report's "uniform convolution of 30 samples wide"


def uniform_filter(
    values: np.ndarray, width: int = FILTER_SAMPLES
) -> tuple[np.ndarray, np.ndarray]:
    """(x, filtered): the mean of each full window of `width` samples, placed at its centre."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) < width:
        return np.array([]), np.array([])
    filtered = np.convolve(v, np.ones(width) / width, mode="valid")
    x = np.arange(len(filtered)) + (width - 1) / 2.0
    return x, filtered


def plot_run(run_dir: Path | str, out_dir: Path | str | None = None) -> list[Path]:
    run_dir = Path(run_dir)
    config = _read_json(run_dir / "config.json", "config")
    if config.get("kind") == "rl":
        try:
            from .rl.plots import plot_run as rl_plot_run  # noqa: PLC0415 (heavy; loaded only when used)
        except ImportError as exc:
            raise FlaplabError(
                f"{run_dir} is a chapter-4 (rl) run, and its plotting is unavailable ({exc})"
            ) from None
        return list(rl_plot_run(run_dir, out_dir))
    run, partial = RunDir.open(run_dir)
    if partial:
        print(
            f"flaplab plot: note: {run_dir / 'episodes.jsonl'} ends in a cut-off line "
            f"(episode {len(run.episodes)}, not recorded); plotting the {len(run.episodes)} "
            "complete episodes",
            file=sys.stderr,
        )
    if not run.episodes:
        raise FlaplabError(f"{run_dir} has no recorded episode to plot yet")

    exp = Experiment.from_dict(run.config["experiment"])
    out = Path(out_dir) if out_dir is not None else run_dir / "plots"
    out.mkdir(parents=True, exist_ok=True)

    import matplotlib  # noqa: PLC0415 (heavy; loaded only when used)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (heavy; loaded only when used)

    paths = [
        _rewards(plt, run, exp, out),
        _trajectories(plt, run, exp, out),
        _amplitude(plt, run, exp, out),
    ]
    return paths


def _warmup(exp) -> int:
    return int(getattr(exp.optimiser_config, "warmup_episodes", 0) or 0)


def _shade_warmup(ax, exp, n: int) -> None:
    """Shade the random warm-up the run actually ran (not the planned one of a longer run)."""
    planned = _warmup(exp)
    w = min(planned, n)
    if w > 0:
        what = f"random warm-up: episodes 0-{w - 1}"
        if w < planned:
            what += f" (of {planned} planned)"
        ax.axvspan(-0.5, w - 0.5, color="gold", alpha=0.25, lw=0, label=what)


def zoom_on(values: np.ndarray, keep: np.ndarray) -> tuple[float, float] | None:
    """y limits that show the `keep` values (from their 1st percentile to their maximum, padded),
    or None when there are fewer than two of them or nothing else to hide."""
    if keep.sum() < 2 or keep.all():
        return None
    lo, hi = np.percentile(values[keep], [1, 100])
    pad = 0.1 * (hi - lo or 1.0)
    return float(lo - pad), float(hi + pad)


def off_scale_note(values: np.ndarray, limits: tuple[float, float] | None, what: str) -> str:
    """'N <what> below the axis (down to X)' for the values a zoomed axis hides, else ''."""
    if limits is None:
        return ""
    below = values < limits[0]
    if not below.any():
        return ""
    return f"{int(below.sum())} {what} below the axis (down to {float(values[below].min()):.4g})"


def legend_outside(ax) -> None:
    """The legend to the right of the axes, never over the data."""
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _rewards(plt, run: RunDir, exp, out: Path) -> Path:
    r = run.rewards()
    ep = np.arange(len(r))
    oob = np.array([bool(e.get("out_of_bounds")) for e in run.episodes])
    faulted = np.array([bool(e.get("fault")) for e in run.episodes]) & ~oob
    scored = ~oob & ~faulted
    fig, (a_raw, a_f) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for ax in (a_raw, a_f):
        _shade_warmup(ax, exp, len(r))
    if scored.any():
        a_raw.plot(ep[scored], r[scored], ".", ms=3, color="C0", label="run and scored")
    if oob.any():
        a_raw.plot(
            ep[oob], r[oob], ".", ms=3, color="C3", label="out of bounds (punished, not run)"
        )
    if faulted.any():
        a_raw.plot(ep[faulted], r[faulted], ".", ms=3, color="C1", label="faulted (punished)")
    a_raw.plot(ep, np.maximum.accumulate(r), "-", color="k", lw=1, label="best so far")
    x, f = uniform_filter(r)
    a_f.plot(x, f, "-", color="C0", label=f"uniform filter, {FILTER_SAMPLES} episodes")
    if hasattr(exp.reward, "optimum_reward") and not exp.action.free_frequency:
        opt = exp.reward.optimum_reward(exp.action.q1.harmonics)
        for ax in (a_raw, a_f):
            ax.axhline(opt, color="C2", ls="--", lw=1, label=f"exact optimum {opt:.4g}")
    a_raw.set_ylabel("reward")
    a_f.set_ylabel(f"reward ({FILTER_SAMPLES}-episode mean)")
    a_f.set_xlabel("episode")
    a_raw.set_title(f"{exp.name}: reward per episode", fontsize=10)
    a_f.set_title(exp.source, fontsize=8)
    # the punishments can dwarf the rewards: zoom the raw panel onto the episodes that ran (and
    # the faulted ones), and say how many out-of-bounds points that hides
    limits = zoom_on(r, scored | faulted)
    if limits is not None:
        a_raw.set_ylim(*limits)
        note = off_scale_note(r[oob], limits, "out-of-bounds episodes")
        a_raw.set_title(
            f"{exp.name}: reward per episode, zoomed on the episodes that ran"
            + (f"\n{note}" if note else ""),
            fontsize=10,
        )
    for ax in (a_raw, a_f):
        ax.grid(alpha=0.3)
        legend_outside(ax)
    fig.tight_layout()
    path = out / "rewards.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _traj_of(rec) -> Trajectory:
    return Trajectory(
        rec["frequency_hz"], np.asarray(rec["q1_coeffs_rad"]), np.asarray(rec["q2_coeffs_rad"])
    )


def _trajectories(plt, run: RunDir, exp, out: Path) -> Path:
    r = run.rewards()
    best, last = int(np.argmax(r)), len(r) - 1
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for ax, idx, what in ((axes[0], best, "best"), (axes[1], last, "last")):
        rec = run.episodes[idx]
        traj = _traj_of(rec)
        title = f"{what}: episode {idx}, reward {rec['reward']:.4g}, f = {traj.frequency_hz:.3g} Hz"
        if not exp.needs_rig:
            sw = exp.reward
            t0, t1 = sw.window_s
            span = t1 - t0
            t = np.linspace(t0 - 0.5 * span, t1 + 0.5 * span, 2000)
            ax.axvspan(t0, t1, color="C0", alpha=0.12, label="reward window")
            ax.plot(t, np.degrees(sw.square(t)), color="C2", label="square wave")
            ax.plot(t, np.degrees(traj.evaluate(t)[0]), color="C3", label="action (q1)")
            ax.set_xlabel("t [s]")
        else:
            T = traj.period_s
            t = np.linspace(0.0, T, 600)
            q = np.degrees(traj.evaluate(t))
            ax.plot(t, q[0], color="C1", label="q1 reference")
            ax.plot(t, q[1], color="C5", label="q2 reference")
            tel = run.telemetry(idx)
            if tel is not None and len(tel.get("sample_index", [])):
                rate = float(rec.get("result", {}).get("loop_rate_hz") or 6500.0)
                ts = tel["sample_index"] / rate
                ax.plot(ts, np.degrees(tel["q1_rad"]), ".", ms=2, color="C0", label="q1 measured")
                ax2 = ax.twinx()
                ax2.plot(ts, tel["u_counts"], color="0.6", lw=0.8, label="effort u")
                ax2.set_ylabel("u [counts]", color="0.4")
            if rec.get("out_of_bounds"):
                title += f" -- out of bounds by {rec.get('degrees_out', 0):.3g} deg, not run"
            ax.axhline(exp.action.q1.position_limit_deg, color="C3", ls=":", lw=1)
            ax.axhline(-exp.action.q1.position_limit_deg, color="C3", ls=":", lw=1)
            ax.set_xlabel("t within the recorded period [s]")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=4)
    axes[0].set_ylabel("angle [deg]")
    fig.suptitle(f"{exp.name}: best and last trajectory", fontsize=10)
    fig.tight_layout()
    path = out / "trajectories.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _amplitude(plt, run: RunDir, exp, out: Path) -> Path:
    amp = np.array([e.get("mean_amplitude_deg", math.nan) for e in run.episodes], dtype=np.float64)
    fig, ax = plt.subplots(figsize=(11, 4))
    _shade_warmup(ax, exp, len(amp))
    ax.plot(np.arange(len(amp)), amp, ".", ms=3, color="C0", alpha=0.5, label="per episode")
    x, f = uniform_filter(amp)
    ax.plot(x, f, "-", color="C0", label=f"uniform filter, {FILTER_SAMPLES} episodes")
    ax.set_xlabel("episode")
    ax.set_ylabel("mean |coefficient| [deg]")
    ax.set_title(f"{exp.name}: mean coefficient amplitude of the action", fontsize=10)
    ax.grid(alpha=0.3)
    legend_outside(ax)
    fig.tight_layout()
    path = out / "amplitude.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------------------
# several runs overlaid (the report's figures 5.9, 5.13, 5.14: three runs, raw and filtered)


def _label_parts(run: RunDir) -> dict[str, str]:
    exp = run.config.get("experiment", {})
    meta = run.config.get("sweep", {})
    parts = {
        "experiment": str(meta.get("experiment") or exp.get("name", "?")),
        "optimiser": str(exp.get("optimiser", "?")),
        "seed": f"seed {run.config.get('seed', '?')}",
    }
    for k, v in (meta.get("overrides") or {}).items():
        parts[k] = f"{k}={v}"
    return parts


def run_labels(runs: list[RunDir]) -> list[str]:
    """Legend entries: what differs between the runs (optimiser, seed, overrides), else names."""
    parts = [_label_parts(r) for r in runs]
    keys = [k for k in parts[0] if k != "experiment"] if parts else []
    keys += [k for p in parts for k in p if k not in keys and k != "experiment"]
    differ = [k for k in keys if len({p.get(k, "") for p in parts}) > 1]
    if not differ:
        return [r.path.name for r in runs]
    return [" ".join(p.get(k, "") for k in differ if p.get(k)) for p in parts]


def plot_overlay(run_dirs: list[Path], out: Path | str) -> Path:
    """One figure of several runs: per experiment a column, raw rewards on top (zoomed on the
    episodes that ran, the hidden out-of-bounds points counted) and the 30-episode uniform
    filter below; each run one colour, labelled by what differs between the runs."""
    runs = []
    for d in run_dirs:
        run, _ = RunDir.open(Path(d))
        if run.kind != "fourier":
            raise FlaplabError(f"{d} is a {run.kind!r} run: overlays take Fourier runs")
        if run.episodes:
            runs.append(run)
    if not runs:
        raise FlaplabError("none of the runs has a recorded episode to plot yet")
    groups: dict[str, list[RunDir]] = {}
    for run in runs:
        groups.setdefault(_label_parts(run)["experiment"], []).append(run)

    import matplotlib  # noqa: PLC0415 (heavy; loaded only when used)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (heavy; loaded only when used)

    n = len(groups)
    fig, axes = plt.subplots(2, n, figsize=(6.5 * n + 2.5, 7.5), squeeze=False, sharex="col")
    for col, (name, members) in enumerate(groups.items()):
        a_raw, a_f = axes[0, col], axes[1, col]
        labels = run_labels(members)
        ran_all, oob_all = [], []
        for k, (run, label) in enumerate(zip(members, labels, strict=True)):
            r = run.rewards()
            oob = np.array([bool(e.get("out_of_bounds")) for e in run.episodes])
            c = f"C{k % 10}"
            a_raw.plot(np.arange(len(r)), r, ".", ms=2.5, color=c, alpha=0.6, label=label)
            x, f = uniform_filter(r)
            if len(f):
                a_f.plot(x, f, "-", color=c, lw=1.3, label=label)
            ran_all.append(r[~oob])
            oob_all.append(r[oob])
        ran, punished = np.concatenate(ran_all), np.concatenate(oob_all)
        values = np.concatenate([ran, punished])
        keep = np.concatenate([np.ones(len(ran), bool), np.zeros(len(punished), bool)])
        limits = zoom_on(values, keep)
        title = f"{name}: reward per episode ({len(members)} runs)"
        if limits is not None:
            a_raw.set_ylim(*limits)
            note = off_scale_note(punished, limits, "out-of-bounds episodes")
            title += f"\nzoomed on the episodes that ran; {note}" if note else ""
        a_raw.set_title(title, fontsize=9)
        a_f.set_title(f"uniform filter, {FILTER_SAMPLES} episodes", fontsize=9)
        a_f.set_xlabel("episode")
        for ax in (a_raw, a_f):
            ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("reward")
    axes[1, 0].set_ylabel(f"reward ({FILTER_SAMPLES}-episode mean)")
    for col in range(n):  # below each column's lower panel, never over the curves
        handles, labels = axes[0, col].get_legend_handles_labels()
        axes[1, col].legend(
            handles,
            labels,
            fontsize=8,
            markerscale=4,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.14),
            ncol=3,
        )
    fig.tight_layout()
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
