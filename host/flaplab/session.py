"""flaplab.session: run one episode on a rig (SIL or board) and get its result. No bytes here.

    session = RigSession.open("sil://?seed=1&noise=1", experiment)   # or "/dev/ttyACM0"
    ep = session.run_episode(trajectory)                               # -> Episode
    ep.integrals.abs_u, ep.telemetry["q1_rad"], ep.timing_dict()
    session.close()                                    # soft stop to rest, close the port

Session setup (RigSession.open / RigSession.attach), in order:
  1. the link's HELLO check (protocol version + schema hash, flaplab.link), then this session's
     needs against HELLO: harmonics per axis, the action's frequency range inside
     [freq_min_hz, freq_max_hz], the experiment's position limits within the device's hard limits;
  2. GET_STATUS: latched faults are cleared only when told (clear_faults=True, the CLI's
     --clear-faults); otherwise a clear error names them. A device still moving from an earlier
     session (HOLD) is soft-stopped (STOP) and waited for until IDLE;
  3. SET_CONFIG: the device's current CONFIG with the experiment's ControllerSettings overrides and
  the
     position limits of the action space (so the firmware's trajectory check and the host's
     flaplab.action check use the same limits), read back with GET_CONFIG and compared;
  4. the first episode id: above every id the device has seen (STATUS; EPISODE_STALE tells the
     device's highest accepted id if a queued one was higher).

run_episode(trajectory, timing):
  - LOAD_TRAJECTORY with a fresh episode id. The link retries lost frames with the same seq (the
    device executes a command at most once); if the link gives up, the same LOAD is sent again in
    a new frame -- the same episode id makes the device answer "duplicate" instead of queueing it
    twice. So an episode is never run twice, and never silently lost.
  - START when the device is at rest, or in the soft stop's STOPPING after a fault was cleared
    (SPEC 6.2: the episode's BLEND begins from the soft stop's reference; in HOLD a new load
    starts at once, blending from the running trajectory).
  - wait for its EPISODE_RESULT (keepalive PINGs meanwhile, on the link's clock). If it does not
    come in time: GET_RESULT(id) (the device keeps the last 4); if the device does not hold it,
    GET_STATUS tells whether the episode is still running (keep waiting) or gone (error).
  - NACKs: COEFF_BOUND / FREQ_RANGE / Q1_LIMIT / Q2_LIMIT -> OutOfBoundsNack (the run loop turns it
    into the punishment; the trajectory was not executed); anything else -> RigError naming it.
  - result COMPLETE -> Episode; FAULTED -> EpisodeFaulted (faults named); ABORTED -> RigError.

run_episode = collect(submit(...)). A host that never lets the rig wait (flaplab.train's ask
ahead) submits the next episode with behind=True while one runs: the device queues it and chains
into it when the running one ends, without HOLD in between; still_queued(sub) tells whether a
STOP, a fault or a recovery has emptied the queue since (then it never ran and is submitted
again, under a new id).

Link faults are the link's, never the action's (LinkFault): a command the device does not answer
after every retry, an EPISODE_RESULT that never comes, or a WATCHDOG the device latched because
host frames were lost (or because the host was busy between episodes while the device held its
trajectory) ends the attempt with LinkFault; nothing of it is recorded. recover() then brings
the device back to rest (a latched WATCHDOG alone is cleared: its only cause is the host's
silence, and the device soft-stopped) and the caller runs the same trajectory again under a new
episode id. Setup clears a latched WATCHDOG alone in the same way (an earlier session's host
went silent); any other latched fault needs clear_faults=True. Faults of the motion
(POSITION_LIMIT, TRACKING_LIMIT, ENCODER, ...) are EpisodeFaulted, for the experiment to decide.

Episode units: integrals from the wire sums, integral |u| dt = sum_abs_u_q8 / 256 / loop_rate_hz
[counts s], integral u dt likewise, integral u^2 dt = sum_u2_q16 / 65536 / loop_rate_hz
[counts^2 s]; telemetry arrays sample_index (ticks from the start of RECORD), q1_rad, q1_ref_rad,
q2_cmd_rad, u_counts; timing in seconds (wall clock, device ticks, link clock).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import protocol as P
from .action import Trajectory
from .errors import FlaplabError
from .link import Link, LinkTimeout, NackError
from .rewards import Integrals

#: NACK codes that mean "this trajectory is out of bounds" (rule 8) rather than a fault of ours.
OOB_CODES = frozenset(
    {P.NackCode.COEFF_BOUND, P.NackCode.FREQ_RANGE, P.NackCode.Q1_LIMIT, P.NackCode.Q2_LIMIT}
)
AT_REST = (P.State.IDLE, P.State.FAULT)


class RigError(FlaplabError):
    """The rig could not do what was asked (the message says what and what to do)."""


class OutOfBoundsNack(RigError):
    """The device refused a trajectory as out of bounds; it was not executed."""

    def __init__(
        self,
        code: P.NackCode | int,
        detail_index: int,
        detail_value: float,
        limit_rad: float | None,
        port: str,
    ):
        self.code = code
        self.code_name = str(code)  # as recorded (train.py's oob_reason)
        self.detail_index = detail_index
        self.detail_value = detail_value
        # Q1_LIMIT / Q2_LIMIT carry the firmware's bound: degrees over the limit
        self.degrees_out = (
            max(0.0, math.degrees(detail_value - limit_rad))
            if limit_rad is not None and code in (P.NackCode.Q1_LIMIT, P.NackCode.Q2_LIMIT)
            else 0.0
        )
        super().__init__(
            f"the device on {port} refused the trajectory as out of bounds: {code} "
            f"(detail_index {detail_index}, detail_value {detail_value:g})"
        )


class HoldFault(RigError):
    """A fault of the motion latched between episodes, before the next one was loaded or
    started: while the device held the last trajectory (HOLD, SPEC §6.3) for a host that was not
    ready, or while a cleared fault's soft stop still blended (its own tracking error again).
    Nothing of it is recorded (the episode that trajectory belonged to is); an experiment whose
    faults are part of the search (on_fault "punish") clears it and goes on, any other stops
    here."""


class LinkFault(RigError):
    """The link, not the motion, ended this attempt (lost replies, a lost result, a WATCHDOG
    from host silence). Nothing was recorded; recover() and run the trajectory again."""


#: attempts (each of the link's 1 + retries tries) at a LOAD_TRAJECTORY before the link is the
#: episode's fault, while the device answers a PING between them: the 165-byte frame is the
#: first to suffer on a bad link (with 1 % of the bytes lost and 1 % altered each way, one try in
#: 35 gets its ACK back; 32 attempts of 16 tries fail once in 10^6)
LOAD_ATTEMPTS = 32

#: the faults a host's silence (lost frames) causes; everything else is the motion's or the rig's
LINK_FAULT_BITS = 1 << int(P.FaultBit.WATCHDOG)

#: how long clear_faults keeps clearing a fault that latches again (its cause persists: the wing
#: still swinging after its current was cut) before it says the cause is still present
CLEAR_PATIENCE_S = 20.0
#: the wing has come to rest when q1 (GET_DIAG) spans less than STILL_SPAN_RAD over
#: STILL_WINDOW_S
STILL_SPAN_RAD = 0.05
STILL_WINDOW_S = 0.5
#: past blend_s after a fault's report: its soft stop has ended (the report comes after the
#: fault latched, so this only covers the STATUS round trip)
REST_MARGIN_S = 0.02
#: the faults that cut the effort at once (SPEC 6.4, level 2): no soft stop to start from, the
#: wing hangs and may swing
CUT_EFFORT_BITS = (
    (1 << int(P.FaultBit.ESTOP)) | (1 << int(P.FaultBit.ENCODER)) | (1 << int(P.FaultBit.RUNAWAY))
)
#: while a soft stop still blends, a fault its own tracking error latches again (the wing still
#: far from the fading reference just after the fault) is cleared again this much later; a
#: clearing that leaves STOPPING is looked at again this much later before it is done
SOFT_STOP_RETRY_S = 0.01
#: states in which a clearing is done: at rest, or the soft stop still blending to rest (a START
#: there begins the next episode from it, SPEC 6.2)
CLEARED_STATES = (P.State.IDLE, P.State.STOPPING)


def link_fault_only(bits: int) -> bool:
    """True if `bits` holds faults and all of them are the link's (WATCHDOG)."""
    return bits != 0 and bits & ~LINK_FAULT_BITS == 0


class EpisodeFaulted(RigError):
    """A fault ended the episode; the device soft-stopped (or cut effort) and latched it."""

    def __init__(self, episode: Episode | None, fault_bits: int, port: str):
        self.episode = episode
        self.fault_bits = fault_bits
        self.fault_names = fault_names(fault_bits)
        eid = episode.episode_id if episode is not None else "?"
        super().__init__(
            f"episode {eid} on {port} ended in a fault: "
            f"{', '.join(self.fault_names) or 'unknown'}; "
            "inspect the rig, then continue with --clear-faults"
        )


def id_above_stale(detail_value: float) -> int:
    """The lowest safe episode id after NACK(EPISODE_STALE): detail_value is the device's highest
    accepted id as an f32, rounded to nearest (exact up to 2^24, SPEC §6.2), so the id is at most
    half an f32 step above it; one whole step above is above it for sure."""
    v = np.float32(detail_value)
    if not np.isfinite(v) or v < 0:
        return 1
    return int(float(v) + float(np.spacing(v))) + 1


def fault_names(bits: int) -> list[str]:
    return [f.name for f in P.FaultBit if bits & (1 << int(f))]


@dataclass
class Episode:
    """One executed episode: result, telemetry and timing."""

    episode_id: int
    trajectory: Trajectory
    status: str
    integrals: Integrals
    sample_count: int
    max_tracking_error_rad: float
    saturated_ticks: int
    fault_bits: int
    episode_ticks: int
    loop_rate_hz: float
    telemetry: dict[str, np.ndarray] = field(default_factory=dict)
    telemetry_sent: int = 0
    telemetry_dropped: int = 0
    wall_s: float = 0.0
    link_s: float = 0.0
    recovered: bool = False  # the result came from GET_RESULT after the unsolicited one was lost

    @property
    def device_s(self) -> float:
        return self.episode_ticks / self.loop_rate_hz

    def integrals_dict(self) -> dict[str, float]:
        i = self.integrals
        return {
            "abs_u_counts_s": i.abs_u,
            "u_counts_s": i.u,
            "u2_counts2_s": i.u2,
            "duration_s": i.duration_s,
        }

    def result_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "device_episode_id": self.episode_id,
            "sample_count": self.sample_count,
            "max_tracking_error_rad": self.max_tracking_error_rad,
            "saturated_ticks": self.saturated_ticks,
            "fault_bits": self.fault_bits,
            "episode_ticks": self.episode_ticks,
            "loop_rate_hz": self.loop_rate_hz,
            "telemetry_sent": self.telemetry_sent,
            "telemetry_dropped": self.telemetry_dropped,
            "telemetry_received": int(len(self.telemetry.get("sample_index", ()))),
            "recovered_by_get_result": self.recovered,
        }

    def timing_dict(self) -> dict[str, float]:
        return {"device_s": self.device_s, "link_s": self.link_s, "rig_wall_s": self.wall_s}

    def telemetry_arrays(self) -> dict[str, np.ndarray] | None:
        return self.telemetry if len(self.telemetry.get("sample_index", ())) else None


@dataclass(frozen=True)
class Submitted:
    """An episode the device accepted (loaded, and started or queued): what collect() needs."""

    episode_id: int
    trajectory: Trajectory
    unrecorded_half_periods: int
    recorded_periods: int
    t_wall: float  # perf_counter at its LOAD
    t_link: float  # the link's clock at its LOAD
    queue_epoch: int  # RigSession.queue_epoch when it was accepted


def integrals_from_result(r, loop_rate_hz: float) -> Integrals:
    """EPISODE_RESULT wire sums -> integrals (SPEC §9, EPISODE_RESULT)."""
    return Integrals(
        abs_u=r.sum_abs_u_q8 / P.EpisodeResult.sum_abs_u_q8_scale / loop_rate_hz,
        u=r.sum_u_q8 / P.EpisodeResult.sum_u_q8_scale / loop_rate_hz,
        u2=r.sum_u2_q16 / P.EpisodeResult.sum_u2_q16_scale / loop_rate_hz,
        duration_s=r.sample_count / loop_rate_hz,
    )


def _f32(x: float) -> float:
    return float(np.float32(x))


class RigSession:
    """A session with one device over a flaplab.link.Link (see the module docstring)."""

    def __init__(self, link, name: str | None = None):
        self.link = link
        self.name: str = name or str(getattr(link, "name", "device"))
        self.info = link.info
        self.config = getattr(link, "config", None)
        self.loop_rate_hz = float(self.info.loop_rate_hz)
        self._next_id = 1
        self._moving = False
        self._limits_rad: tuple[float, float] | None = None
        self.cleared_faults = 0
        self.cleared_link_faults = 0  # WATCHDOGs cleared by this session (never the motion's)
        #: counts the events that empty the device's queue (STOP, a fault, recovery, a restart):
        #: an episode queued behind a running one still runs only if it has not changed since
        self.queue_epoch = 0
        self._cleared_at = -math.inf  # the link's clock at the last CLEAR_FAULTS
        self._held: list[Any] = []  # telemetry that arrived for a later (queued) episode

    # ---------------------------------------------------------------- session
    @classmethod
    def open(
        cls, url: str, experiment=None, clear_faults: bool = False, options=None
    ) -> RigSession:

        link = Link.open(url, options)
        try:
            rig = cls(link, url)
            rig.setup(experiment, clear_faults=clear_faults)
        except BaseException:
            link.close()
            raise
        return rig

    @classmethod
    def attach(cls, link, experiment=None, clear_faults: bool = False) -> RigSession:
        rig = cls(link)
        rig.setup(experiment, clear_faults=clear_faults)
        return rig

    @property
    def device_freq_range_hz(self) -> tuple[float, float]:
        return (float(self.info.freq_min_hz), float(self.info.freq_max_hz))

    def setup(self, experiment=None, clear_faults: bool = False) -> None:
        if experiment is not None:
            self._check_needs(experiment)
        status = self.link.request(P.GetStatus())
        if status.state is P.State.CALIBRATING:
            raise RigError(
                f"the device on {self.name} is calibrating; wait for it to finish (or STOP it) "
                "and retry"
            )
        if status.state in P.MOVING_STATES or status.state is P.State.STOPPING:
            self.link.request(P.Stop())
            status = self._wait_state(AT_REST, timeout_s=self._blend_s() + 5.0)
        if link_fault_only(int(status.faults)):
            # a host's silence latched it: not the rig's
            self.clear_faults(int(status.faults), at_rest=True)
            self.cleared_link_faults += 1
            status = self.link.request(P.GetStatus())
        if status.faults:
            names = ", ".join(fault_names(status.faults))
            if not clear_faults:
                raise RigError(
                    f"the device on {self.name} has latched faults ({names}); inspect the rig, "
                    "then run again with --clear-faults to clear them"
                )
            self.clear_faults(status.faults, at_rest=True)
            status = self.link.request(P.GetStatus())
        if experiment is not None:
            self._configure(experiment)
        self._next_id = max(int(status.active_episode_id), int(status.last_result_episode_id)) + 1
        self._moving = False

    def _check_needs(self, experiment) -> None:
        info, action = self.info, experiment.action
        need = max(action.q1.harmonics, action.q2.harmonics)
        if need > int(info.harmonics_per_axis):
            raise RigError(
                f"experiment {experiment.name} needs {need} harmonics per axis; the device on "
                f"{self.name} holds {info.harmonics_per_axis}"
            )
        lo, hi = action.frequency_range_hz()
        if _f32(lo) < info.freq_min_hz or _f32(hi) > info.freq_max_hz:
            raise RigError(
                f"experiment {experiment.name} needs {lo:g}-{hi:g} Hz; the device on {self.name} "
                f"runs {info.freq_min_hz:g}-{info.freq_max_hz:g} Hz"
            )
        for ax, hard, j in (
            (action.q1, info.q1_hard_limit_rad, 1),
            (action.q2, info.q2_hard_limit_rad, 2),
        ):
            if ax.position_limit_deg is not None and ax.position_limit_rad32 > hard:
                raise RigError(
                    f"experiment {experiment.name} allows q{j} up to {ax.position_limit_deg:g} "
                    "deg; "
                    f"the device on {self.name} is hard-limited to {math.degrees(hard):.4g} deg"
                )

    def _configure(self, experiment) -> None:
        current = self.link.request(P.GetConfig())
        values = {f.name: getattr(current, f.name) for f in P.SetConfig.SPEC.fields}
        values.update(experiment.controller.overrides())
        action = experiment.action
        values["q1_limit_rad"] = action.q1.position_limit_rad32
        values["q2_limit_rad"] = action.q2.position_limit_rad32
        want = P.SetConfig(**values)
        try:
            self.link.request(want)
        except Exception as exc:
            if isinstance(exc, NackError) and exc.code is P.NackCode.BAD_VALUE:
                names = [f.name for f in P.SetConfig.SPEC.fields]
                field_name = (
                    names[exc.detail_index]
                    if 0 <= exc.detail_index < len(names)
                    else f"#{exc.detail_index}"
                )
                raise RigError(
                    f"the device on {self.name} refused the experiment's controller setting "
                    f"{field_name} = {values.get(field_name)!r} (BAD_VALUE)"
                ) from None
            raise
        got = self.link.request(P.GetConfig())
        for f in P.SetConfig.SPEC.fields:
            if getattr(got, f.name) != getattr(want, f.name):
                raise RigError(
                    f"the device on {self.name} reports {f.name} = {getattr(got, f.name)!r} after "
                    f"SET_CONFIG {getattr(want, f.name)!r}"
                )
        self.config = got
        self.link.config = got
        self._limits_rad = (got.q1_limit_rad, got.q2_limit_rad)

    def clear_faults(self, mask: int | None, at_rest: bool = False) -> None:
        """Clear latched faults (deliberately: callers pass what they decided to clear; None =
        every fault latched now) and wait until the device is IDLE or in the soft stop's
        STOPPING (so the next START begins its episode from the soft stop: SPEC 6.2); at_rest:
        until it is IDLE (the soft stop ended: e.g. before a SET_CONFIG).

        A level-1 fault (the tracking or position limit, the watchdog, an overrun) soft-stops
        with the loop driving: its faults are cleared at once, the soft stop blends on in
        STOPPING, and the rig need not wait it out. While that soft stop still blends, a fault
        its own tracking error latches again (the wing still far from the fading reference just
        after the fault) is cleared again SOFT_STOP_RETRY_S later (and a clearing that leaves
        STOPPING is only done when the state still holds SOFT_STOP_RETRY_S later, so the next
        episode does not begin with the soft stop's tracking error). A level-2 fault (ESTOP,
        ENCODER, RUNAWAY: the effort cut, the wing hanging) is cleared once blend_s has passed
        since the link saw its report (a host busy meanwhile does not wait again), or since this
        call when it saw none. If a fault latches again otherwise (its cause persists: the wing
        still swings after its current was cut and RUNAWAY's velocity check fires in IDLE), the
        host lets any soft stop end and waits until q1 is still (GET_DIAG) before it clears
        again, for up to CLEAR_PATIENCE_S; only then is the cause still present (RigError)."""
        every = mask is None
        self._moving = False
        self.queue_epoch += 1
        blend = self._blend_s()
        soft_stop_end = self._soft_stop_end(blend)  # of the fault that latched first
        deadline = self.link.clock() + CLEAR_PATIENCE_S
        status = self.link.request(P.GetStatus())
        if int(status.faults) & CUT_EFFORT_BITS:
            self._wait_soft_stop(blend)
        while True:
            # every: what is latched now (the fault and any its soft stop added)
            bits = int(status.faults) if mask is None else int(mask)
            bits &= 0xFFFFFFFF
            self.link.request(P.ClearFaults(mask=bits))
            self.cleared_faults |= bits
            self._cleared_at = self.link.clock()
            status = self.link.request(P.GetStatus())
            if status.state is P.State.STOPPING and not status.faults:
                # the soft stop blends on: its own tracking error may latch again on the next
                # ticks (the wing still far from the fading reference), so look once more
                self.link.pump(SOFT_STOP_RETRY_S)
                status = self.link.request(P.GetStatus())
            if at_rest and status.state is P.State.STOPPING and not status.faults:
                status = self._wait_state(AT_REST, timeout_s=blend + 5.0)  # IDLE, or latched
            if status.state in CLEARED_STATES and not status.faults:
                self.link.drain()  # the FAULT reports of what was just cleared are dealt with
                return
            if status.state is not P.State.FAULT:  # (STOPPING with faults left: not ours)
                status = self._wait_state(AT_REST, timeout_s=blend + 5.0)
                if status.state is P.State.IDLE:
                    self.link.drain()
                    return
            if not every and not status.faults & bits:
                break  # other faults than the ones we were told to clear
            if self.link.clock() >= deadline:
                break
            if not int(status.faults) & CUT_EFFORT_BITS and self.link.clock() < soft_stop_end:
                self.link.pump(SOFT_STOP_RETRY_S)  # the soft stop's own tracking error
            else:
                # the cause persisted: its soft stop ends and the wing comes to rest first
                self._wait_soft_stop(blend)
                self._wait_still(deadline)
            status = self.link.request(P.GetStatus())
        raise RigError(
            f"the device on {self.name} still reports {', '.join(fault_names(status.faults))} "
            f"after CLEAR_FAULTS (the cause is still present after {CLEAR_PATIENCE_S:g} s)"
        )

    def _soft_stop_end(self, blend_s: float) -> float:
        """When the latched fault's soft stop ends, on the link's clock: blend_s (+
        REST_MARGIN_S) after the link saw its report (one reported after the last clearing),
        else after now."""
        now = self.link.clock()
        seen = getattr(self.link, "fault_seen_at", None)
        since = seen if seen is not None and self._cleared_at < seen <= now else now
        return since + blend_s + REST_MARGIN_S

    def _wait_soft_stop(self, blend_s: float) -> None:
        """Until the latched fault's soft stop has ended (_soft_stop_end)."""
        wait = self._soft_stop_end(blend_s) - self.link.clock()
        if wait > 0:
            self.link.pump(wait)

    def _wait_still(self, deadline: float) -> None:
        """Until q1 (GET_DIAG) spans less than STILL_SPAN_RAD over STILL_WINDOW_S (the wing no
        longer swings), or the deadline."""
        samples: list[tuple[float, float]] = []
        while (now := self.link.clock()) < deadline:
            q1 = float(self.link.request(P.GetDiag()).q1_rad)
            samples = [(t, q) for t, q in samples if now - t <= STILL_WINDOW_S] + [(now, q1)]
            qs = [q for _, q in samples]
            if now - samples[0][0] >= STILL_WINDOW_S * 0.9 and max(qs) - min(qs) < STILL_SPAN_RAD:
                return
            self.link.pump(STILL_WINDOW_S / 10)

    def clear_faults_of_episode(self) -> None:
        """clear_faults(None) after an episode the motion faulted, retrying what the link
        loses (the faults are the motion's; only their clearing may suffer from the link)."""
        for attempt in range(3):
            try:
                return self.clear_faults(None)
            except LinkTimeout:
                if attempt == 2:
                    raise

    def _blend_s(self) -> float:
        return float(getattr(self.config, "blend_s", 1.0) or 1.0)

    def _wait_state(self, states: tuple[P.State, ...], timeout_s: float):
        deadline = self.link.clock() + timeout_s
        while True:
            status = self.link.request(P.GetStatus())
            if status.state in states:
                return status
            if self.link.clock() >= deadline:
                raise RigError(
                    f"the device on {self.name} stays in {status.state} (waited "
                    f"{timeout_s:g} s "
                    f"for {' or '.join(map(str, states))})"
                )
            self.link.pump(0.05)

    def session_record(self) -> dict[str, Any]:
        """What versions.json keeps about this session."""

        def msg_dict(m):
            if m is None:
                return None
            return {
                f.name: (
                    str(getattr(m, f.name))
                    if f.name in ("device_kind", "state")
                    else getattr(m, f.name)
                )
                for f in m.SPEC.fields
                if f.name != "re_seq"
            }

        info = msg_dict(self.info)
        if info is not None:
            info["schema_hash"] = f"0x{self.info.schema_hash:08X}"
        return {
            "rig": self.name,
            "hello": info,
            "config": msg_dict(self.config),
            "first_episode_id": self._next_id,
            "cleared_faults": fault_names(self.cleared_faults),
        }

    # ---------------------------------------------------------------- episodes
    def run_episode(self, trajectory: Trajectory, timing=None) -> Episode:
        """One episode: submit() then collect() (see the module docstring)."""
        return self.collect(self.submit(trajectory, timing))

    def submit(self, trajectory: Trajectory, timing=None, behind: bool = False) -> Submitted:
        """LOAD the trajectory under a fresh episode id, and START it when the device is at rest.
        behind=True: an episode is running and this one is queued behind it, so the device
        chains into it when the running one ends (SPEC §6.3: BLEND from the running trajectory);
        the running episode's messages are left for its collect(). NACKs and faults as
        run_episode's."""
        if not trajectory.is_finite():
            raise RigError(
                "refusing to send a trajectory with a non-finite coefficient or frequency"
            )
        uh = getattr(timing, "unrecorded_half_periods", 1)
        rp = getattr(timing, "recorded_periods", 1)
        q1, q2 = trajectory.wire_coeffs()
        t_wall, t_link = time.perf_counter(), self.link.clock()
        if not behind:
            self._discard_stale_messages()
        for attempt in range(2):
            eid = self._next_id
            load = P.LoadTrajectory(
                episode_id=eid,
                frequency_hz=trajectory.frequency_hz,
                unrecorded_half_periods=uh,
                recorded_periods=rp,
                reserved=0,
                q1_coeffs_rad=tuple(q1),
                q2_coeffs_rad=tuple(q2),
            )
            try:
                # a long frame over a bad link: more attempts (each one is 1 + retries tries)
                self._request_idempotent(load, attempts=LOAD_ATTEMPTS)
                break
            except NackError as nack:
                code = nack.code
                if code is P.NackCode.EPISODE_STALE and attempt == 0:
                    self._next_id = max(self._next_id + 1, id_above_stale(nack.detail_value))
                    continue
                if code is P.NackCode.BUSY:  # STOPPING: what the host knew of the device was lost
                    raise LinkFault(
                        f"the device on {self.name} is busy (stopping) at episode {eid}"
                    ) from None
                if code is P.NackCode.FAULT_ACTIVE:
                    status = self.link.request(P.GetStatus())
                    self._moving = False
                    self.queue_epoch += 1
                    if link_fault_only(int(status.faults)):
                        raise LinkFault(
                            f"the device on {self.name} latched "
                            f"{', '.join(fault_names(status.faults))} before episode {eid} "
                            "(host frames lost, or the host silent too long)"
                        ) from None
                    raise HoldFault(
                        f"the device on {self.name} has latched faults "
                        f"({', '.join(fault_names(status.faults))}); episode {eid} was not loaded; "
                        "inspect the rig, then continue with --clear-faults"
                    ) from None
                if code in OOB_CODES:
                    limit = None
                    if self._limits_rad is not None:
                        on_q1 = code is P.NackCode.Q1_LIMIT
                        limit = self._limits_rad[0] if on_q1 else self._limits_rad[1]
                    raise OutOfBoundsNack(
                        code, int(nack.detail_index), float(nack.detail_value), limit, self.name
                    ) from None
                raise RigError(
                    f"the device on {self.name} refused episode {eid}: {code} "
                    f"(detail_index {nack.detail_index}, detail_value {nack.detail_value:g})"
                ) from None
        self._next_id = eid + 1
        if not self._moving:
            try:
                self._request_idempotent(P.Start())
            except NackError as nack:
                code = nack.code
                if code is P.NackCode.FAULT_ACTIVE:
                    status = self.link.request(P.GetStatus())
                    self._stop_quietly()
                    self.queue_epoch += 1  # the fault cleared the queue: the load never ran
                    if link_fault_only(int(status.faults)):
                        raise LinkFault(
                            f"the device on {self.name} latched "
                            f"{', '.join(fault_names(status.faults))} before episode {eid} started"
                        ) from None
                    # between the LOAD and the START: a soft stop's own tracking error latched
                    # again after its faults were cleared (the rig waited for the host, not
                    # this episode's motion)
                    raise HoldFault(
                        f"the device on {self.name} has latched faults "
                        f"({', '.join(fault_names(status.faults))}); episode {eid} was not "
                        "started; inspect the rig, then continue with --clear-faults"
                    ) from None
                if code is P.NackCode.NOTHING_LOADED:  # the load's effect was lost with the link
                    raise LinkFault(
                        f"the device on {self.name} holds nothing to START for episode {eid}"
                    ) from None
                if code is not P.NackCode.BUSY:  # BUSY: already moving, the load starts by itself
                    raise RigError(f"the device on {self.name} refused START: {code}") from None
            self._moving = True
        return Submitted(eid, trajectory, uh, rp, t_wall, t_link, self.queue_epoch)

    def still_queued(self, sub: Submitted) -> bool:
        """Whether nothing has emptied the device's queue since `sub` was accepted (so it runs,
        or ran, when the episode before it ended)."""
        return sub.queue_epoch == self.queue_epoch

    def collect(self, sub: Submitted) -> Episode:
        """Wait for a submitted episode's EPISODE_RESULT and telemetry -> Episode; a FAULTED or
        ABORTED result raises as run_episode does."""
        eid, trajectory = sub.episode_id, sub.trajectory
        uh, rp, t_wall, t_link = (
            sub.unrecorded_half_periods,
            sub.recorded_periods,
            sub.t_wall,
            sub.t_link,
        )
        result, recovered = self._await_result(eid, trajectory.frequency_hz, uh, rp)
        telemetry = self._collect_telemetry(eid)
        status = str(result.status)  # the name, as recorded
        ep = Episode(
            episode_id=eid,
            trajectory=trajectory,
            status=status,
            integrals=integrals_from_result(result, self.loop_rate_hz),
            sample_count=int(result.sample_count),
            max_tracking_error_rad=float(result.max_tracking_error_rad),
            saturated_ticks=int(result.saturated_ticks),
            fault_bits=int(result.fault_bits),
            episode_ticks=int(result.episode_ticks),
            loop_rate_hz=self.loop_rate_hz,
            telemetry=telemetry,
            telemetry_sent=int(result.telemetry_sent),
            telemetry_dropped=int(result.telemetry_dropped),
            wall_s=time.perf_counter() - t_wall,
            link_s=self.link.clock() - t_link,
            recovered=recovered,
        )
        if result.status is not P.ResultStatus.COMPLETE:
            self.queue_epoch += 1  # a fault or an abort cleared the device's queue
        if result.status is P.ResultStatus.FAULTED:
            self._moving = False
            if link_fault_only(ep.fault_bits):
                raise LinkFault(
                    f"episode {eid} on {self.name} ended in "
                    f"{', '.join(fault_names(ep.fault_bits))}: host frames did not reach the "
                    "device in time (the link's fault)"
                )
            raise EpisodeFaulted(ep, ep.fault_bits, self.name)
        if result.status is not P.ResultStatus.COMPLETE:
            self._moving = False
            raise RigError(
                f"episode {eid} on {self.name} was {status} (a STOP or ESTOP from elsewhere?)"
            )
        return ep

    def _request_idempotent(self, msg, attempts: int = 3):
        """request(), and if the link gives up, the same command again in a new frame: safe for
        LOAD_TRAJECTORY (same episode id -> duplicate ACK) and START (BUSY if already moving).
        Between attempts a PING must be answered: a device that answers nothing is not tried
        `attempts` times (a lossy link answers the short PING long before a long command)."""

        for i in range(attempts):
            try:
                return self.link.request(msg)
            except LinkTimeout:
                if i == attempts - 1:
                    raise LinkFault(
                        f"the device on {self.name} does not answer {msg.NAME} "
                        f"({attempts} x the link's retries); is it connected and powered?"
                    ) from None
            try:
                self.link.request(P.Ping(token=i))
            except LinkTimeout:
                raise LinkFault(
                    f"the device on {self.name} answers neither {msg.NAME} nor a PING; is it "
                    "connected and powered?"
                ) from None

    def _expected_s(self, f_hz: float, uh: int, rp: int) -> float:
        return self._blend_s() + (uh / 2.0 + rp) / f_hz

    def _await_result(self, eid: int, f_hz: float, uh: int, rp: int):

        expected = self._expected_s(f_hz, uh, rp)
        timeout = 1.5 * expected + 2.0
        for _round in range(4):
            try:
                msg = self.link.wait_for(
                    P.EpisodeResult,
                    P.Hello,
                    timeout_s=timeout,
                    where=lambda m: isinstance(m, P.Hello) or m.episode_id == eid,
                )
            except LinkTimeout:
                msg = None
            if isinstance(msg, P.Hello):
                self._rebooted(f"during episode {eid}")
            if msg is not None:
                return msg, False
            # the unsolicited result may have been lost: ask for it
            try:
                return self.link.request(P.GetResult(episode_id=eid)), True
            except NackError as nack:
                if nack.code is not P.NackCode.UNKNOWN_EPISODE:
                    raise RigError(
                        f"GET_RESULT({eid}) refused by {self.name}: {nack.code}"
                    ) from None
            except LinkTimeout:
                continue
            status = self.link.request(P.GetStatus())
            if int(status.active_episode_id) == eid and status.state in P.MOVING_STATES:
                timeout = expected + 2.0  # still running (a slow clock?): wait once more
                continue
            raise LinkFault(
                f"episode {eid} on {self.name} neither finished nor runs (device state "
                f"{status.state}, faults {', '.join(fault_names(status.faults)) or 'none'})"
            )
        raise LinkFault(f"no result for episode {eid} from {self.name} after {4 * timeout:.3g} s")

    def _rebooted(self, when: str) -> None:
        self._moving = False
        self.queue_epoch += 1
        raise RigError(
            f"the device on {self.name} restarted (an unsolicited HELLO) {when}: it lost this "
            "session's settings and the episode did not finish; nothing was recorded for it. "
            "Check the rig's power and USB, then `flaplab resume RUN`"
        )

    def _discard_stale_messages(self) -> None:
        """Unsolicited messages between episodes: telemetry of HOLD is not recorded; a FAULT or a
        restart of the device is an error."""
        self._held = []
        for m in self.link.drain():
            if isinstance(m, P.Hello):
                self._rebooted("between episodes")
            if isinstance(m, P.Fault):
                self._moving = False
                self.queue_epoch += 1
                if link_fault_only(int(m.new_faults)):
                    # the device held its trajectory while the host was busy (or its frames were
                    # lost) and its watchdog fired: the rig is at rest, nothing was running
                    raise LinkFault(f"the device on {self.name} latched WATCHDOG between episodes")
                raise HoldFault(
                    f"the device on {self.name} reported a fault between episodes: "
                    f"{', '.join(fault_names(m.new_faults))}; inspect the rig, then continue with "
                    "--clear-faults"
                )

    def _collect_telemetry(self, eid: int) -> dict[str, np.ndarray]:
        """The episode's TELEMETRY; that of a later episode (queued behind it, already running)
        is kept for its own collect()."""
        arrived = self._held + self.link.drain()
        self._held = [m for m in arrived if isinstance(m, P.Telemetry) and m.episode_id > eid]
        rows = [m for m in arrived if isinstance(m, P.Telemetry) and m.episode_id == eid]
        rows.sort(key=lambda m: m.sample_index)
        return {
            "sample_index": np.array([m.sample_index for m in rows], dtype=np.uint32),
            "q1_rad": np.array([m.q1_rad for m in rows], dtype=np.float32),
            "q1_ref_rad": np.array([m.q1_ref_rad for m in rows], dtype=np.float32),
            "q2_cmd_rad": np.array([m.q2_cmd_rad for m in rows], dtype=np.float32),
            "u_counts": np.array([m.u_counts for m in rows], dtype=np.float32),
        }

    def recover(self) -> None:
        """After a LinkFault: bring the device to rest with no link fault latched, ready for the
        same trajectory again (a fresh episode id). Raises RigError if a fault of the motion or
        the rig is latched (for the operator), LinkFault if the device still does not answer.
        Anything queued is dropped (STOP empties the queue)."""
        self._moving = False
        self.queue_epoch += 1
        try:
            # STOP in every state: a moving device soft-stops, and a load whose reply was lost
            # leaves nothing queued behind
            self._request_idempotent(P.Stop())
            status = self._wait_state(AT_REST, timeout_s=self._blend_s() + 5.0)
            if link_fault_only(int(status.faults)):
                self.clear_faults(int(status.faults), at_rest=True)
                self.cleared_link_faults += 1
                status = self._request_idempotent(P.GetStatus())
        except LinkTimeout:
            raise LinkFault(f"the device on {self.name} does not answer") from None
        if status.faults:
            raise RigError(
                f"the device on {self.name} has latched faults "
                f"({', '.join(fault_names(status.faults))}); inspect the rig, then continue with "
                "--clear-faults"
            )
        self._next_id = max(
            self._next_id + 1,  # the lost attempt's id may have been accepted: never reuse it
            int(status.active_episode_id) + 1,
            int(status.last_result_episode_id) + 1,
        )
        self.link.drain()

    # ---------------------------------------------------------------- SIL restarts
    @property
    def restartable(self) -> bool:
        """The device is a SIL (HELLO device_kind SIL): SIL_RESTART keys it (SPEC 8.3)."""
        return getattr(self.info, "device_kind", None) is P.DeviceKind.SIL

    def restart_keyed(self, episode: int, attempt: int = 0) -> None:
        """SIL_RESTART(episode, attempt): the SIL starts again at rest as the SIL of that key
        (its plant, sensor noise and the link's fault draws; its config, episode ids and kept
        results stay), so what it does next depends on the key alone. A running episode or a
        soft stop is stopped first (it is given up: only a lost attempt restarts mid-way)."""
        msg = P.SilRestart(episode=int(episode), attempt=int(attempt))
        try:
            self._request_idempotent(msg)
        except NackError as nack:
            if nack.code is not P.NackCode.BUSY:
                raise RigError(
                    f"the device on {self.name} refused SIL_RESTART: {nack.code}"
                ) from None
            self._request_idempotent(P.Stop())
            self._wait_state(AT_REST, timeout_s=self._blend_s() + 5.0)
            self._request_idempotent(msg)
        self._moving = False
        self.link.drain()  # what the SIL said before it started again

    # ---------------------------------------------------------------- closing
    def stop(self) -> None:
        """Soft stop to rest (STOP) and wait for IDLE."""
        self.link.request(P.Stop())
        self._moving = False
        self.queue_epoch += 1
        self._wait_state(AT_REST, timeout_s=self._blend_s() + 5.0)

    def _stop_quietly(self) -> None:
        try:
            self.link.request(P.Stop())
        except Exception:  # noqa: BLE001 - best effort on the way out
            pass
        self._moving = False
        self.queue_epoch += 1

    def close(self, stop: bool = True) -> None:
        """Stop to rest (when moving) and close the link. stop=False: close the link only, for
        a SIL that is thrown away after this (a twin episode's fresh twin: flaplab.twin)."""
        try:
            if self._moving and stop:
                self.stop()
        except Exception:  # noqa: BLE001 - closing must not mask the error that got us here
            pass
        finally:
            self.link.close()
