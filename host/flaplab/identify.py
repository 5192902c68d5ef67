"""flaplab.identify: a digital twin of the user's own rig from its telemetry (issue 13).

    fit = identify("/dev/ttyACM0", "rig.toml", episodes=8, seed=0)     # excitation + fit
    report = validate("/dev/ttyACM0", "rig.toml", episodes=2)            # held-out replay

Excitation: `episodes` random multisines (ExcitationOptions): per axis a Fourier series of the
fundamental `frequency_hz` with `harmonics` harmonics, amplitudes falling as n^-amplitude_exponent,
random phases (seeded by (seed, episode)), scaled so that rule 12's whole-period bound is exactly
`q1_peak_deg` / `q2_peak_deg` (q2 around a random offset within +-q2_dc_deg). They are ordinary
trajectories: checked by flaplab.action with the device's limits, then LOAD_TRAJECTORY'd, checked
again by the firmware, run with the device's own controller (only the telemetry rate is raised to
`telemetry_decimation`), recorded for `recorded_periods` periods. A fault stops identification
(nothing is cleared behind the user's back). The recorded telemetry (q1, q1 ref, q2 command, u)
is kept beside rig.toml (`<rig>.episodes.npz`) and fitted by flaplab_sim.identify (which says
which parameters the signals identify and which are fixed).

Validation: held-out multisines (another seed stream) run on the rig and, in lockstep, on the
twin -- the SIL with the same firmware core, the rig's own controller config (read back from the
device) and the identified plant, sensor noise off. The twin's effort is its prediction of the
rig's; effort_nrmse = rms(u_twin - u_rig) / rms(u_rig) over every recorded sample, both efforts
low-passed at `EFFORT_CUTOFF_HZ` (zero phase): above that the rig's effort is the PID's answer to
its encoder's noise and quantisation, which no model predicts sample by sample (the raw figure,
`effort_nrmse_raw`, is reported too). The motion's own content (7 harmonics of 0.5 Hz) and the
6 Hz loop are below the cutoff.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from flaplab_sim import identify as sid
from flaplab_sim.identify import Record
from flaplab_sim.rig import RigParams
from flaplab_sim.rigfile import RigFileError, dump_rig, load_rig

from . import core_validator
from . import protocol as P
from .action import ActionSpace, AxisSpec, Trajectory
from .errors import FlaplabError
from .experiments import (
    Q1_LIMIT_DEG,
    Q2_LIMIT_DEG,
    ControllerSettings,
    EpisodeTiming,
    Experiment,
)
from .rewards import Energy, Punishment
from .session import RigSession

#: The validation's effort low-pass (Hz), see the module docstring.
EFFORT_CUTOFF_HZ = 10.0

#: Seed-stream offsets: identification and validation never share a trajectory.
_VALIDATION_STREAM = 0x7A11


@dataclass(frozen=True)
class ExcitationOptions:
    """The identification trajectories (see the module docstring). Units in the names."""

    frequency_hz: float = 0.5
    harmonics: int = 7
    amplitude_exponent: float = 2.0
    q1_peak_deg: float = 100.0
    q2_peak_deg: float = 70.0
    q2_dc_deg: float = 15.0
    recorded_periods: int = 4
    telemetry_decimation: int = 13

    def __post_init__(self) -> None:
        if not 1 <= self.harmonics <= P.MAX_HARMONICS:
            raise FlaplabError(f"harmonics must be 1..{P.MAX_HARMONICS}, got {self.harmonics}")
        if not (0 < self.q1_peak_deg < Q1_LIMIT_DEG and 0 < self.q2_peak_deg < Q2_LIMIT_DEG):
            raise FlaplabError(
                f"excitation peaks must be inside the limits (q1 < {Q1_LIMIT_DEG:g} deg, "
                f"q2 < {Q2_LIMIT_DEG:g} deg)"
            )
        if not 0 <= self.q2_dc_deg < self.q2_peak_deg:
            raise FlaplabError("q2_dc_deg must be >= 0 and below q2_peak_deg")
        if not (self.frequency_hz > 0 and self.telemetry_decimation >= 1):
            raise FlaplabError("frequency_hz must be > 0 and telemetry_decimation >= 1")

    def experiment(self, controller: ControllerSettings | None = None) -> Experiment:
        """The session's experiment: the action space the excitation lives in (position limits of
        the report's experiments), the device's controller with the raised telemetry rate."""
        from .optim.random_search import RandomSearchConfig  # noqa: PLC0415 (heavy; loaded only when used)

        ctl = controller or ControllerSettings()
        ctl = dataclasses.replace(ctl, telemetry_decimation=self.telemetry_decimation)
        return Experiment(
            name="identify",
            source="issue 13: excitation for identification",
            action=ActionSpace(
                q1=AxisSpec(
                    harmonics=self.harmonics,
                    coeff_limit_deg=Q1_LIMIT_DEG,
                    position_limit_deg=Q1_LIMIT_DEG,
                ),
                q2=AxisSpec(
                    harmonics=self.harmonics,
                    coeff_limit_deg=Q2_LIMIT_DEG,
                    dc_limit_deg=Q2_LIMIT_DEG,
                    position_limit_deg=Q2_LIMIT_DEG,
                ),
                frequency_hz=self.frequency_hz,
            ),
            reward=Energy(),
            punishment=Punishment(),
            optimiser="random",
            optimiser_config=RandomSearchConfig(),
            episodes=1,
            rig="board",
            controller=ctl,
            episode_timing=self.timing,
        )

    @property
    def timing(self) -> EpisodeTiming:
        return EpisodeTiming(unrecorded_half_periods=1, recorded_periods=self.recorded_periods)

    def trajectory(self, seed: int, episode: int, stream: int = 0) -> Trajectory:
        """One multisine, a pure function of (seed, episode, stream)."""
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(episode), stream, 0x1D])
        n = np.arange(1, self.harmonics + 1, dtype=np.float64)

        def axis(peak_deg: float, dc_deg: float) -> np.ndarray:
            phase = rng.uniform(0.0, 2.0 * math.pi, len(n))
            amp = n**-self.amplitude_exponent
            c = np.zeros(1 + 2 * len(n))
            c[1::2], c[2::2] = amp * np.cos(phase), amp * np.sin(phase)
            c *= math.radians(peak_deg) / peak_bound_rad(c)
            c[0] = math.radians(dc_deg)
            # the offset moves the bound: shrink the oscillation so dc + swing stays at the peak
            swing = peak_bound_rad(np.concatenate([[0.0], c[1:]]))
            room = math.radians(peak_deg) - abs(c[0])
            c[1:] *= max(room, 0.0) / swing
            return c

        q1 = axis(self.q1_peak_deg, 0.0)
        q2 = axis(self.q2_peak_deg, rng.uniform(-self.q2_dc_deg, self.q2_dc_deg))
        return Trajectory(self.frequency_hz, q1, q2)


def peak_bound_rad(coeffs) -> float:
    """Rule 12's whole-period bound on |q| of one axis's coefficients (a0, a1, b1, ...), as the
    firmware core computes it (flaplab.core_validator), so a scaled excitation is accepted."""
    c = np.asarray(coeffs, dtype=np.float64)
    v = core_validator.validate(
        core_validator.DeviceLimits(), [1.0], c[None, :], np.zeros((1, len(c)))
    )
    return float(v.q1_bound_rad[0])


def _open_session(url: str, experiment: Experiment, clear_faults: bool = False):

    return RigSession.open(url, experiment, clear_faults=clear_faults)


def _run(session, experiment: Experiment, traj: Trajectory):
    """One excitation episode, with the same host-side check as every other action."""
    check = experiment.action.check(traj, session.device_freq_range_hz)
    if check.out_of_bounds:
        raise FlaplabError(
            f"the excitation trajectory is out of bounds ({check.reason}); lower the peaks"
        )
    return session.run_episode(traj, experiment.episode_timing)


def _records(episodes) -> list:

    return [Record.from_telemetry(ep.telemetry, ep.loop_rate_hz) for ep in episodes]


def episodes_path(rig_toml: str | Path) -> Path:
    p = Path(rig_toml)
    return p.with_name(p.stem + ".episodes.npz")


def save_episodes(path: Path, episodes) -> None:
    arrays: dict[str, np.ndarray] = {}
    for k, ep in enumerate(episodes):
        for name, a in ep.telemetry.items():
            arrays[f"{k:04d}/{name}"] = np.asarray(a)
        arrays[f"{k:04d}/loop_rate_hz"] = np.asarray(ep.loop_rate_hz)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, allow_pickle=False, **arrays)
    tmp.replace(path)


@dataclass
class Identified:
    """What `identify` did: the fit, where it wrote, the rig episodes and rig time it cost."""

    fit: Any  # flaplab_sim.identify.Fit
    out: Path
    episodes: int
    rig_device_s: float
    rig_wall_s: float

    def summary(self) -> dict[str, Any]:
        f = self.fit
        return {
            "out": str(self.out),
            "episodes": self.episodes,
            "rig_device_s": self.rig_device_s,
            "rig_wall_s": self.rig_wall_s,
            "samples": f.samples,
            "effort_rms_counts": f.effort_rms_counts,
            "fixed": list(f.fixed),
            "estimates": f.table(),
        }


def identify(
    url: str,
    out: str | Path,
    episodes: int = 8,
    seed: int = 0,
    options: ExcitationOptions = ExcitationOptions(),
    base=None,
    clear_faults: bool = False,
    log=None,
) -> Identified:
    """Run the excitation on the rig at `url`, fit, write rig.toml to `out` (see the module
    docstring). `base`: the RigParams holding the fixed values (default: flaplab_sim.rig's)."""

    if episodes < 1:
        raise FlaplabError("--episodes must be >= 1")
    out = Path(out)
    if not out.parent.is_dir():
        raise FlaplabError(f"--out {out}: the directory {out.parent} does not exist")
    base = base or RigParams()
    exp = options.experiment()
    t0 = time.perf_counter()
    session = _open_session(url, exp, clear_faults)
    eps = []
    try:
        for k in range(episodes):
            eps.append(_run(session, exp, options.trajectory(seed, k)))
            if log:
                log(f"identify: episode {k + 1}/{episodes} recorded ({eps[-1].device_s:.1f} s)")
    finally:
        session.close()
    wall = time.perf_counter() - t0
    save_episodes(episodes_path(out), eps)
    try:
        fit = sid.fit(_records(eps), base)
    except ValueError as exc:
        raise FlaplabError(f"identification failed: {exc}") from None
    result = Identified(fit, out, len(eps), float(sum(e.device_s for e in eps)), wall)
    info = {
        "source": url,
        "episodes": len(eps),
        "seed": int(seed),
        "rig_device_s": result.rig_device_s,
        "fixed": list(fit.fixed) + list(sid.FIXED_FIELDS),
        "estimates": fit.table(),
    }
    dump_rig(
        fit.params,
        out,
        identification=info,
        comment=(
            f"flaplab identify {url} --episodes {len(eps)} --seed {seed}\n"
            "[params]: the rig model's parameters (flaplab_sim.rig.RigParams, SI units);\n"
            "[identification]: the estimates of the identifiable combinations, 1-sigma (std),\n"
            "in N m units at the fixed torque constant and in effort counts (value / k_t)."
        ),
    )
    return result


@dataclass
class Validation:
    effort_nrmse: float
    episodes: int
    effort_rms_counts: float
    per_episode_nrmse: list[float]
    plot: Path | None
    rig_device_s: float
    effort_nrmse_raw: float
    abs_effort_counts_s: list[tuple[float, float]]  # per episode: (rig, twin) integral |u| dt

    def as_dict(self) -> dict[str, Any]:
        return {
            "effort_nrmse": self.effort_nrmse,
            "episodes": self.episodes,
            "effort_nrmse_raw": self.effort_nrmse_raw,
            "effort_cutoff_hz": EFFORT_CUTOFF_HZ,
            "abs_effort_counts_s": [list(p) for p in self.abs_effort_counts_s],
            "effort_rms_counts": self.effort_rms_counts,
            "per_episode_nrmse": self.per_episode_nrmse,
            "rig_device_s": self.rig_device_s,
            "plot": None if self.plot is None else str(self.plot),
        }


def twin_url(rig_toml: str | Path, seed: int = 0, noise: float = 0.0) -> str:
    """The sil:// URL of the twin of a rig.toml."""
    path = quote(str(Path(rig_toml).resolve()), safe="/")
    return f"sil://?seed={seed}&noise={noise:g}&rig={path}"


def controller_of(config) -> ControllerSettings:
    """The session's controller settings copied from a device's CONFIG (so the twin runs the
    rig's own gains, gravity gain, limits and telemetry rate)."""
    names = {f.name for f in dataclasses.fields(ControllerSettings)}
    values = {f.name: getattr(config, f.name) for f in config.SPEC.fields if f.name in names}
    return ControllerSettings(**values)


def validate(
    url: str,
    rig_toml: str | Path,
    episodes: int = 2,
    seed: int = 0,
    options: ExcitationOptions = ExcitationOptions(),
    plot: str | Path | None = None,
    clear_faults: bool = False,
) -> Validation:
    """Held-out multisines on the rig and on its twin; the effort the twin predicts vs measured."""

    try:
        load_rig(rig_toml)
    except RigFileError as exc:
        raise FlaplabError(str(exc)) from None
    if episodes < 1:
        raise FlaplabError("--episodes must be >= 1")
    exp = options.experiment()
    session = _open_session(url, exp, clear_faults)
    try:
        twin_exp = exp.replace(controller=controller_of(session.config))
        twin = _open_session(twin_url(rig_toml), twin_exp)
        try:
            pairs = []
            for k in range(episodes):
                traj = options.trajectory(seed, k, stream=_VALIDATION_STREAM)
                measured = _run(session, exp, traj)
                predicted = _run(twin, twin_exp, traj)
                pairs.append((measured, predicted))
        finally:
            twin.close()
    finally:
        session.close()
    errs, refs, raw, per = [], [], [], []
    for m, p in pairs:
        um, up = _aligned(m.telemetry, p.telemetry)
        raw.append(up - um)
        fs = m.loop_rate_hz / max(1, int(np.median(np.diff(m.telemetry["sample_index"]))))
        um, up = _lowpass(um, fs), _lowpass(up, fs)
        errs.append(up - um)
        refs.append(um)
        per.append(float(np.sqrt(np.mean((up - um) ** 2)) / np.sqrt(np.mean(um**2))))
    e, r = np.concatenate(errs), np.concatenate(refs)
    rms = float(np.sqrt(np.mean(r**2)))
    nrmse = float(np.sqrt(np.mean(e**2)) / rms)
    nrmse_raw = float(np.sqrt(np.mean(np.concatenate(raw) ** 2)) / rms)
    plot_path = None
    if plot is not None:
        plot_path = Path(plot)
        _plot(pairs, plot_path, nrmse)
    return Validation(
        nrmse,
        len(pairs),
        rms,
        per,
        plot_path,
        float(sum(m.device_s for m, _ in pairs)),
        nrmse_raw,
        [(m.integrals.abs_u, p.integrals.abs_u) for m, p in pairs],
    )


def _lowpass(u: np.ndarray, fs_hz: float) -> np.ndarray:
    from scipy.signal import butter, sosfiltfilt  # noqa: PLC0415 (heavy; loaded only when used)

    if fs_hz <= 2.5 * EFFORT_CUTOFF_HZ or len(u) < 32:
        return u
    sos = butter(4, EFFORT_CUTOFF_HZ, fs=fs_hz, output="sos")
    return sosfiltfilt(sos, u)


def _aligned(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The efforts of two episodes of one trajectory at their common sample indices."""
    common, ia, ib = np.intersect1d(a["sample_index"], b["sample_index"], return_indices=True)
    if len(common) == 0:
        raise FlaplabError("the rig and the twin recorded no common telemetry samples")
    return (
        np.asarray(a["u_counts"], dtype=np.float64)[ia],
        np.asarray(b["u_counts"], dtype=np.float64)[ib],
    )


def _plot(pairs, path: Path, nrmse: float) -> None:
    import matplotlib  # noqa: PLC0415 (heavy; loaded only when used)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (heavy; loaded only when used)

    fig, axes = plt.subplots(len(pairs), 1, figsize=(10, 2.6 * len(pairs)), squeeze=False)
    for ax, (m, p) in zip(axes[:, 0], pairs, strict=False):
        t = np.asarray(m.telemetry["sample_index"], dtype=np.float64) / m.loop_rate_hz
        um, up = _aligned(m.telemetry, p.telemetry)
        t = t[: len(um)]
        ax.plot(t, um, lw=0.8, label="measured (rig)")
        ax.plot(t, up, lw=0.8, label="predicted (twin)")
        ax.plot(t, up - um, lw=0.6, color="0.5", label="predicted - measured")
        ax.set_ylabel("effort u [counts]")
        ax.legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel("time in the recorded periods [s]")
    axes[0, 0].set_title(f"held-out effort, twin vs rig: NRMSE {100 * nrmse:.2f} % of the RMS")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
