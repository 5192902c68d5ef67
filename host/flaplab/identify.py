"""flaplab.identify: a digital twin of the user's own rig from its telemetry (issue 13).

    fit = identify("/dev/ttyACM0", "rig.toml", seed=0)                  # excitation + fit
    report = validate("/dev/ttyACM0", "rig.toml", episodes=2)            # held-out replay

Excitation (ExcitationOptions): multisines, each the best of `candidates` (48) random ones, as
many episodes as the stop rule asks (StopRule: from 8 until every identifiable estimate's standard
deviation is within 1.5 % of it, 16 at most; or exactly `episodes`). A candidate is per axis a
Fourier series of the fundamental `frequency_hz` (0.5 Hz), random phases (seeded by (seed,
episode, candidate)), scaled so that rule 12's whole-period bound is exactly `q1_peak_deg` /
`q2_peak_deg`: q1 on 8, 7 or 6 harmonics in turn (`harmonics` down to `min_harmonics`) with
amplitudes n^-1 (a flat-ish spectrum up to 3-4 Hz: q1' up to ~18 rad/s, for the drag q1'|q1'|,
and every speed below it, for viscous against Coulomb friction; fewer harmonics reach more speed
within the effort cap on a heavy rig, whose swing the cap cuts); q2 slow and large, 2 harmonics
(n^-2) up to 88 deg around a random offset within +-2 deg (the servo is rate-limited: slow large
swings of the pitch give the sin^2 q2 inertia and the |cos q2| of the drag, which sets the drag
apart from the viscous term).
Choice (`ExcitationOptions.choose`, a sequential design): each candidate's q1 swing is scaled
down until the effort it needs, planned on the rig fitted from the episodes so far (the first
episode: on the base rig, under a lower cap), stays within `effort_cap_fraction` of the device's
effort limit (the planned motion is the reference through the controller's own PID, taken as
linear); of those the device's validator accepts (flaplab.action.check_many, the core's own
rule), the one after which the largest relative variance of a theta entry (planned regressor,
flaplab_sim.identify.planned_regressor) is smallest. They are ordinary trajectories: checked by
flaplab.action with the device's limits, then LOAD_TRAJECTORY'd, checked again by the firmware,
run with the device's own controller (only the telemetry rate is raised: `telemetry_decimation`
8, 812 Hz at the 6.5 kHz loop; the fit cuts an episode where the device dropped samples),
recorded for `recorded_periods` (8) periods: each episode is 16 s of recording, ~18 s on the
rig (8 episodes ~144 s, 16 ~288 s). A fault stops identification (nothing is cleared behind the
user's back). The recorded
telemetry (q1, q1 ref, q2 command, u) is kept beside rig.toml (`<rig>.episodes.npz`) and fitted
by flaplab_sim.identify (which says which parameters the signals identify and which are fixed).

Validation: held-out multisines (random candidates of another seed stream, their q1 swing scaled
within the effort cap on the identified rig) run on the rig and, in lockstep, on the
twin -- the SIL with the same firmware core, the rig's own controller config (read back from the
device) and the identified plant, sensor noise off. The twin's effort is its prediction of the
rig's; effort_nrmse = rms(u_twin - u_rig) / rms(u_rig) over every recorded sample, both efforts
low-passed at `EFFORT_CUTOFF_HZ` (zero phase): above that the rig's effort is the PID's answer to
its encoder's noise and quantisation, which no model predicts sample by sample (the raw figure,
`effort_nrmse_raw`, is reported too). The motion's own content (8 harmonics of 0.5 Hz) and the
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
from .protocol.device_config import CONFIG_FIELDS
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
    harmonics: int = 8
    min_harmonics: int = 6
    amplitude_exponent: float = 1.0
    q1_peak_deg: float = 100.0
    q2_peak_deg: float = 88.0
    q2_dc_deg: float = 2.0
    recorded_periods: int = 8
    telemetry_decimation: int = 8
    q2_harmonics: int = 2
    q2_amplitude_exponent: float = 2.0
    candidates: int = 48
    first_effort_cap_fraction: float = 0.75
    effort_cap_fraction: float = 0.85

    def __post_init__(self) -> None:
        if not 1 <= self.harmonics <= P.MAX_HARMONICS:
            raise FlaplabError(f"harmonics must be 1..{P.MAX_HARMONICS}, got {self.harmonics}")
        if not 1 <= self.min_harmonics <= self.harmonics:
            raise FlaplabError(
                f"min_harmonics must be 1..harmonics ({self.harmonics}), got {self.min_harmonics}"
            )
        if not (0 < self.q1_peak_deg < Q1_LIMIT_DEG and 0 < self.q2_peak_deg < Q2_LIMIT_DEG):
            raise FlaplabError(
                f"excitation peaks must be inside the limits (q1 < {Q1_LIMIT_DEG:g} deg, "
                f"q2 < {Q2_LIMIT_DEG:g} deg)"
            )
        if not 0 <= self.q2_dc_deg < self.q2_peak_deg:
            raise FlaplabError("q2_dc_deg must be >= 0 and below q2_peak_deg")
        if not 1 <= self.q2_harmonics <= P.MAX_HARMONICS:
            raise FlaplabError(
                f"q2_harmonics must be 1..{P.MAX_HARMONICS}, got {self.q2_harmonics}"
            )
        if not (
            self.candidates >= 1
            and 0 < self.first_effort_cap_fraction <= 1
            and 0 < self.effort_cap_fraction <= 1
        ):
            raise FlaplabError("candidates must be >= 1 and the effort cap fractions in (0, 1]")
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

    def trajectory(
        self, seed: int, episode: int, stream: int = 0, candidate: int = 0
    ) -> Trajectory:
        """One random-phase multisine, a pure function of (seed, episode, stream, candidate)."""
        rng = np.random.default_rng(
            [int(seed) & 0xFFFFFFFF, int(episode), stream, int(candidate), 0x1D]
        )
        n = np.arange(1, max(self.harmonics, self.q2_harmonics) + 1, dtype=np.float64)

        def axis(peak_deg: float, dc_deg: float, nh: int, expo: float) -> np.ndarray:
            phase = rng.uniform(0.0, 2.0 * math.pi, len(n))
            amp = n**-expo
            amp[nh:] = 0.0
            c = np.zeros(1 + 2 * len(n))
            c[1::2], c[2::2] = amp * np.cos(phase), amp * np.sin(phase)
            c *= math.radians(peak_deg) / peak_bound_rad(c)
            c[0] = math.radians(dc_deg)
            # the offset moves the bound: shrink the oscillation so dc + swing stays at the peak
            swing = peak_bound_rad(np.concatenate([[0.0], c[1:]]))
            room = math.radians(peak_deg) - abs(c[0])
            c[1:] *= max(room, 0.0) / swing
            return c

        q1 = axis(self.q1_peak_deg, 0.0, self.q1_harmonics_of(candidate), self.amplitude_exponent)
        q2 = axis(
            self.q2_peak_deg,
            rng.uniform(-self.q2_dc_deg, self.q2_dc_deg),
            self.q2_harmonics,
            self.q2_amplitude_exponent,
        )
        return Trajectory(self.frequency_hz, q1, q2)

    def q1_harmonics_of(self, candidate: int) -> int:
        """The q1 harmonics of candidate `candidate`: harmonics, harmonics - 1, ...,
        min_harmonics in turn (fewer harmonics: less effort for the inertia at a given speed,
        so a heavy rig reaches higher speeds within the effort cap)."""
        return self.harmonics - int(candidate) % (self.harmonics - self.min_harmonics + 1)

    def effort_caps_counts(self, effort_limit_counts: float) -> tuple[float, float]:
        """The planned-effort caps (first episode, later ones) for a device's effort limit."""
        return (
            self.first_effort_cap_fraction * effort_limit_counts,
            self.effort_cap_fraction * effort_limit_counts,
        )

    def within_effort(
        self,
        traj: Trajectory,
        base: RigParams,
        cap_counts: float,
        controller: ControllerSettings | None = None,
    ) -> tuple[Trajectory, np.ndarray] | None:
        """The trajectory with its q1 swing scaled down (steps of 10 %, then 15 %, 10 % at least)
        until the effort planned on `base` (planned_regressor_of) stays within cap_counts, and
        its planned regressor (columns times design_theta); None when even 10 % needs more."""
        theta = sid.design_theta(base)
        c1 = np.asarray(traj.q1_coeffs_rad, dtype=np.float64)
        for scale in _Q1_SCALES:
            t = Trajectory(traj.frequency_hz, c1 * scale, traj.q2_coeffs_rad)
            y = planned_regressor_of(t, base, controller) * theta
            if np.max(np.abs(y.sum(axis=1))) / base.torque_constant_nm_per_count <= cap_counts:
                return t, y
        return None

    def choose(
        self,
        seed: int,
        episode: int,
        information: np.ndarray,
        base: RigParams,
        cap_counts: float,
        controller: ControllerSettings | None = None,
        stream: int = 0,
    ) -> tuple[Trajectory, np.ndarray]:
        """Episode `episode`'s excitation given the experiment so far (`information`, the sum
        of Phi^T Phi / n of the episodes chosen before): of `candidates` random-phase multisines,
        each scaled within the effort cap on `base` (within_effort) and accepted by the device's
        own validator (ActionSpace.check_many), the one after which the largest relative
        variance of a theta entry, max_i [(information + Phi^T Phi / n)^-1]_ii, is smallest
        (Phi = Y diag(design_theta(base)): each entry's variance relative to its value).
        Returns it and the new information. FlaplabError when no candidate is feasible."""
        feasible = []
        for c in range(self.candidates):
            fit = self.within_effort(
                self.trajectory(seed, episode, stream, c), base, cap_counts, controller
            )
            if fit is not None:
                feasible.append(fit)
        verdicts = self.experiment().action.check_many([t for t, _ in feasible])
        best: tuple[float, Trajectory, np.ndarray] | None = None
        for (traj, y), verdict in zip(feasible, verdicts, strict=True):
            if verdict.out_of_bounds:
                continue
            trial = information + y.T @ y / len(y)
            try:
                score = float(np.max(np.diag(np.linalg.inv(trial))))
            except np.linalg.LinAlgError:
                continue
            if best is None or score < best[0]:
                best = (score, traj, trial)
        if best is None:
            raise FlaplabError(
                f"no excitation candidate of episode {episode} is within the limits and "
                f"{cap_counts:g} counts of planned effort; lower the peaks"
            )
        return best[1], best[2]

    def design(
        self,
        seed: int,
        episodes: int,
        base: RigParams | None = None,
        effort_limit_counts: float = 115.0,
        controller: ControllerSettings | None = None,
        stream: int = 0,
    ) -> list[Trajectory]:
        """The excitation planned on one rig (`base`, default the placeholder) for all episodes
        at once: `choose` episode after episode. `identify` replans each episode on the rig
        fitted so far instead. A pure function of its arguments."""
        base = base or RigParams()
        first, later = self.effort_caps_counts(effort_limit_counts)
        info = np.zeros((len(sid.THETA_NAMES), len(sid.THETA_NAMES)))
        out = []
        for k in range(episodes):
            traj, info = self.choose(
                seed, k, info, base, first if k == 0 else later, controller, stream
            )
            out.append(traj)
        return out


#: The q1 swings `within_effort` tries, largest first.
_Q1_SCALES = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.15, 0.1)

#: Samples per period of the planned motion an excitation candidate is weighed on.
_PLAN_SAMPLES_PER_PERIOD = 400


def planned_regressor_of(
    traj: Trajectory, base: RigParams, controller: ControllerSettings | None = None
) -> np.ndarray:
    """flaplab_sim.identify.planned_regressor over one period of the q1 motion the controller
    makes of the trajectory's reference (the second of two, so the servo's start from rest has
    died out). The loop is taken as linear: q1 = T(s) q1_ref with T(s) = k_t (kp s + ki) /
    (J s^3 + k_t (kd s^2 + kp s + ki)) (the PID, derivative on the measurement, gravity
    compensated), J the base rig's q1 inertia; `controller`'s gains (None: the device defaults)."""
    ctl = controller or ControllerSettings()
    defaults = {f.name: f.default for f in CONFIG_FIELDS}
    kp, ki, kd = (
        float(defaults[name] if getattr(ctl, name) is None else getattr(ctl, name))
        for name in ("kp_counts_per_rad", "ki_counts_per_rad_s", "kd_counts_s_per_rad")
    )
    w = 2.0 * math.pi * traj.frequency_hz
    t = np.arange(2 * _PLAN_SAMPLES_PER_PERIOD) / (_PLAN_SAMPLES_PER_PERIOD * traj.frequency_hz)
    c = np.asarray(traj.q1_coeffs_rad, dtype=np.float64)
    n = np.arange(1, (len(c) - 1) // 2 + 1, dtype=np.float64)[:, None]
    kt, j = base.torque_constant_nm_per_count, base.q1_inertia_kg_m2[0]
    s = 1j * n[:, 0] * w
    loop = kt * (kp * s + ki) / (j * s**3 + kt * (kd * s * s + kp * s + ki))
    z = (c[1::2] - 1j * c[2::2]) * loop  # a cos + b sin = Re[(a - i b) e^(i phase)]
    a, b = z.real[:, None], -z.imag[:, None]
    ph = n * w * t[None, :]
    cos, sin = np.cos(ph), np.sin(ph)
    q1 = c[0] + (a * cos + b * sin).sum(axis=0)
    q1d = (n * w * (b * cos - a * sin)).sum(axis=0)
    q1dd = (-((n * w) ** 2) * (a * cos + b * sin)).sum(axis=0)
    q2 = traj.evaluate(t)[1]
    y = sid.planned_regressor(t, q1, q1d, q1dd, q2, base)
    return y[_PLAN_SAMPLES_PER_PERIOD:]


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


@dataclass(frozen=True)
class StopRule:
    """When `identify` stops adding excitation episodes (without --episodes): after
    `min_episodes`, as soon as every identifiable estimate's standard deviation is within
    `target_rel_std` of its value (the fit after each episode: the one the next episode is
    planned on), and at `max_episodes` at the latest. A rig whose small terms the signals carry
    poorly (little drag, little friction) gets more episodes; the printed standard deviations
    say how far the last one got. An estimate of about 0 (a rig without that term) never meets
    a relative target: such a rig runs `max_episodes`."""

    min_episodes: int = 8
    max_episodes: int = 16
    target_rel_std: float = 0.015

    def __post_init__(self) -> None:
        if not 1 <= self.min_episodes <= self.max_episodes:
            raise FlaplabError(
                f"the stop rule needs 1 <= min_episodes <= max_episodes, got "
                f"{self.min_episodes} and {self.max_episodes}"
            )
        if not self.target_rel_std > 0:
            raise FlaplabError(f"target_rel_std must be > 0, got {self.target_rel_std}")

    @staticmethod
    def worst_rel_std(fit) -> tuple[str, float]:
        """The identifiable estimate with the largest std / |value| and that ratio (inf for an
        estimate of 0)."""
        worst = ("", 0.0)
        for name, v, s in zip(sid.THETA_NAMES, fit.theta, fit.theta_std, strict=True):
            if name in fit.fixed:
                continue
            rel = math.inf if v == 0 else float(s / abs(v))
            if not rel <= worst[1]:
                worst = (name, rel)
        return worst

    def done(self, episodes: int, fit) -> bool:
        if episodes >= self.max_episodes:
            return True
        if episodes < self.min_episodes or fit is None:
            return False
        return self.worst_rel_std(fit)[1] <= self.target_rel_std


@dataclass
class Identified:
    """What `identify` did: the fit, where it wrote, the rig episodes and rig time it cost.
    history: after each episode, the estimate with the largest relative std and that std
    (None where the episodes so far could not be fitted); stop: why it stopped."""

    fit: Any  # flaplab_sim.identify.Fit
    out: Path
    episodes: int
    rig_device_s: float
    rig_wall_s: float
    history: list[tuple[str, float] | None] = dataclasses.field(default_factory=list)
    stop: str = ""

    def summary(self) -> dict[str, Any]:
        f = self.fit
        return {
            "out": str(self.out),
            "episodes": self.episodes,
            "rig_device_s": self.rig_device_s,
            "rig_wall_s": self.rig_wall_s,
            "stop": self.stop,
            "worst_rel_std_per_episode": [
                None if h is None else {"name": h[0], "rel_std": h[1]} for h in self.history
            ],
            "samples": f.samples,
            "effort_rms_counts": f.effort_rms_counts,
            "fixed": list(f.fixed),
            "estimates": f.table(),
        }


def identify(
    url: str,
    out: str | Path,
    episodes: int | None = None,
    seed: int = 0,
    options: ExcitationOptions = ExcitationOptions(),
    base=None,
    clear_faults: bool = False,
    log=None,
    stop: StopRule = StopRule(),
) -> Identified:
    """Run the excitation on the rig at `url`, fit, write rig.toml to `out` (see the module
    docstring). `episodes`: exactly that many; None: as many as `stop` asks for. `base`: the
    RigParams holding the fixed values (default: flaplab_sim.rig's)."""

    if episodes is not None:
        if episodes < 1:
            raise FlaplabError("--episodes must be >= 1")
        stop = StopRule(min_episodes=episodes, max_episodes=episodes)
    out = Path(out)
    if not out.parent.is_dir():
        raise FlaplabError(f"--out {out}: the directory {out.parent} does not exist")
    base = base or RigParams()
    exp = options.experiment()
    t0 = time.perf_counter()
    session = _open_session(url, exp, clear_faults)
    eps: list[Any] = []
    try:
        controller = controller_of(session.config)
        first_cap, cap = options.effort_caps_counts(float(session.config.effort_limit_counts))
        information = np.zeros((len(sid.THETA_NAMES), len(sid.THETA_NAMES)))
        plan_rig = base
        history: list[tuple[str, float] | None] = []
        while True:
            k = len(eps)
            # each episode planned on the rig fitted from the episodes so far (the first on the
            # base rig, with the lower effort cap): the most informative candidate that rig
            # can follow within the cap
            traj, information = options.choose(
                seed, k, information, plan_rig, first_cap if k == 0 else cap, controller
            )
            eps.append(_run(session, exp, traj))
            try:
                so_far = sid.fit(_records(eps), base)
                plan_rig = so_far.params
                history.append(StopRule.worst_rel_std(so_far))
            except ValueError:
                so_far = None
                plan_rig = base  # too little excitation so far to fit: plan on the base rig
                history.append(None)
            if log:
                worst = (
                    ""
                    if history[-1] is None
                    else (f"; largest std {100 * history[-1][1]:.2g} % ({history[-1][0]})")
                )
                log(
                    f"identify: episode {k + 1} (of {stop.min_episodes}-{stop.max_episodes}) "
                    f"recorded ({eps[-1].device_s:.1f} s){worst}"
                )
            if stop.done(len(eps), so_far):
                break
    finally:
        session.close()
    if episodes is not None:
        reason = f"the {episodes} episodes asked for"
    elif history[-1] is not None and history[-1][1] <= stop.target_rel_std:
        reason = f"every std within {100 * stop.target_rel_std:g} % of its estimate"
    else:
        reason = f"max_episodes ({stop.max_episodes})"
    wall = time.perf_counter() - t0
    save_episodes(episodes_path(out), eps)
    try:
        fit = sid.fit(_records(eps), base)
    except ValueError as exc:
        raise FlaplabError(f"identification failed: {exc}") from None
    result = Identified(
        fit, out, len(eps), float(sum(e.device_s for e in eps)), wall, history, reason
    )
    info = {
        "source": url,
        "episodes": len(eps),
        "stop": reason,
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
        identified = load_rig(rig_toml)
    except RigFileError as exc:
        raise FlaplabError(str(exc)) from None
    if episodes < 1:
        raise FlaplabError("--episodes must be >= 1")
    exp = options.experiment()
    session = _open_session(url, exp, clear_faults)
    try:
        controller = controller_of(session.config)
        _, cap = options.effort_caps_counts(float(session.config.effort_limit_counts))
        twin_exp = exp.replace(controller=controller)
        twin = _open_session(twin_url(rig_toml), twin_exp)
        try:
            pairs = []
            for k in range(episodes):
                # a random candidate of the excitation's family (another seed stream), its q1
                # swing scaled so the identified rig follows it within the effort cap
                traj = _within_effort_or_error(
                    options,
                    options.trajectory(seed, k, stream=_VALIDATION_STREAM),
                    identified,
                    cap,
                    controller,
                )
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


def _within_effort_or_error(
    options: ExcitationOptions,
    traj: Trajectory,
    rig: RigParams,
    cap_counts: float,
    controller: ControllerSettings,
) -> Trajectory:
    fit = options.within_effort(traj, rig, cap_counts, controller)
    if fit is None:
        raise FlaplabError(
            f"the held-out trajectory needs more than {cap_counts:g} counts on the identified "
            "rig even at 10 % of its swing; lower the peaks"
        )
    check = options.experiment().action.check(fit[0])
    if check.out_of_bounds:
        raise FlaplabError(f"the held-out trajectory is out of bounds ({check.reason})")
    return fit[0]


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
