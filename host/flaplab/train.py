"""The run loop: ask -> evaluate -> record -> tell, the same for every optimiser and rig.

    run_dir = start_run(load_experiment("energy_sil"), rig="sil", episodes=200, seed=1)
    resume_run(run_dir)                      # after a crash, a kill or Ctrl-C; or with episodes=
                                             # to extend a finished run

Each episode, in this order:
    z = optimiser.ask()
    outcome = evaluator(z)         # out of bounds -> the punishment, never the rig; else the
                                   # square-wave reward (no rig) or rig.run_episode + reward
    run.append_episode(record)     # telemetry file, then the line: flushed + fsync'ed
    optimiser.tell(z, reward)
    every `checkpoint_every` episodes and at the end: run.save_checkpoint(optimiser.state_dict())

Resume: reopen the directory (validated; a cut-off last line is dropped with a message), restore
the checkpoint, replay the episodes recorded after it through ask/tell -- each replayed ask must
equal the recorded action, so the optimiser is exactly where the uninterrupted run would be --
then continue from the first unrecorded episode. No episode is lost, none is run twice.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from .action import Trajectory
from .errors import FlaplabError
from .experiments import Experiment
from .link import HelloTimeout, LinkTimeout
from .optim import REGISTRY, AskQueue, Optimiser
from .optim.base import MAX_AHEAD
from .paths import runs_dir
from .rewards import SquareWave
from .runs import LOCK, RunDir, lock_differences
from .session import (
    EpisodeFaulted,
    HoldFault,
    LinkFault,
    OutOfBoundsNack,
    RigSession,
    Submitted,
)

#: A replayed ask may differ from the recorded action by this much (float64 noise) and still match.
REPLAY_ATOL = 1e-9


@dataclass
class Outcome:
    """What one evaluated action produced: its reward, the record fields, and telemetry."""

    reward: float
    record: dict[str, Any]
    telemetry: dict[str, np.ndarray] | None = None


def build_optimiser(experiment: Experiment, seed: int, budget: int) -> Optimiser:
    _, opt_cls = REGISTRY[experiment.optimiser]
    return opt_cls(experiment.optimiser_config, dim=experiment.action.dim, seed=seed, budget=budget)


# ------------------------------------------------------------------------------------------------
# evaluators


class ShapeEvaluator:
    """The square-wave experiment: the reward of the trajectory's shape, no rig."""

    def __init__(self, experiment: Experiment):
        self.experiment = experiment

    def session(self) -> dict[str, Any]:
        return {"rig": "shape"}

    def __call__(self, z: np.ndarray) -> Outcome:
        exp = self.experiment
        t0 = time.perf_counter()
        started = time.time()
        traj = exp.action.to_trajectory(z)
        check = exp.action.check(traj)
        record = _trajectory_fields(exp, z, traj, check)
        if check.out_of_bounds:
            reward = exp.punishment.reward(check.degrees_out) if exp.punishment else -math.inf
            record["punishment"] = reward
        else:
            assert isinstance(exp.reward, SquareWave)  # Experiment: rig "shape" <=> SquareWave
            reward = exp.reward.reward(traj)
        record["timing"] = {"started_unix": started, "wall_s": time.perf_counter() - t0}
        return Outcome(reward, record)

    def before_episode(self, episode: int) -> None:
        """Nothing to prepare: the shape reward has no state."""

    def close(self) -> None:
        pass


#: attempts of one action lost to the link in a row before the run stops ("link too bad")
LINK_ATTEMPTS = 8
#: episodes in a row ending in the same fault before a run with on_fault="punish" stops. An
#: optimiser exploring near the limits faults in streaks (the demo's random warm-up and the
#: report's actor-critic do, out-of-bounds actions between them neither counting nor breaking
#: a streak), so only a streak this long says the rig no longer runs its motions.
SAME_FAULT_LIMIT = 100


@dataclass
class _Prepared:
    """An action on its way to the rig: its trajectory, bounds check, record so far, and the
    episode submitted for it (None: not yet, or not any more)."""

    z: np.ndarray
    traj: Trajectory
    check: Any
    record: dict[str, Any]
    t0: float
    started: float
    submitted: Submitted | None = None
    error: BaseException | None = None  # what submitting it raised (finish() handles it)
    chained: bool = False  # submitted behind the episode before it (chain())
    behind: _Prepared | None = None  # what chain() put it behind (None once begun)


class RigEvaluator:
    """A rig experiment: out-of-bounds actions get the punishment and never reach the rig; the
    rest run one episode each (flaplab.session) and score the episode's integrals.

    A fault of the link (flaplab.session.LinkFault: lost replies or result, a WATCHDOG from host
    silence) is never scored: the session recovers and the same trajectory runs again under a
    new episode id, up to LINK_ATTEMPTS times in a row; then the run stops with one line saying
    the link is too bad to use. The record's "recovery" says what it took: {"retries": frames
    the link resent, "reruns": attempts lost to the link}. Faults of the motion follow the
    experiment's on_fault; with "punish", SAME_FAULT_LIMIT episodes in a row ending in the same
    faults stop the run (a run whose every reward is a punishment is not a result).

    Keyed (`keyed=True`, what open_evaluator makes for a run that does not ask ahead), on a SIL
    (HELLO device_kind SIL: in-process `sil://` or `flaplab sil` on a pty) every attempt at
    episode e starts with SIL_RESTART(e, attempt) (SPEC 8.3): the SIL starts again at
    rest, its sensor noise keyed by the run's seed and e, the link's fault draws (`sil://?drop=`,
    ...) by the attempt too. So what the SIL does in episode e is a function of (seed, e) and
    the action alone: never of how long a process has lived, of the episodes before it, of how
    long the host took between episodes or of what the link lost. A resumed run's episode e is
    the uninterrupted run's, a run over the pty is the run in-process, and a run over a faulty
    link gives every result of the same run over a perfect one.

    Unkeyed (a run that asks ahead: the next episode is chained behind the running one, no
    restart between them) the run is cut instead, on the in-process SIL, into segments of
    `checkpoint_every` episodes, each on a fresh SIL opened for its first episode E
    (`sil://...&episode=E`); a resumed run opens the SIL of its segment and `fast_forward`s
    through the segment's recorded episodes first.
    """

    def __init__(
        self,
        experiment: Experiment,
        rig,
        url: str | None = None,
        clear_faults: bool = False,
        segment_start: int = 0,
        keyed: bool = False,
    ):
        self.experiment = experiment
        self.rig = rig
        self.reruns = 0  # attempts lost to the link, whole session
        self._same_fault: tuple[tuple[str, ...], int] = ((), 0)
        self.url = url
        self.clear_faults = clear_faults
        #: every attempt at an episode starts on a SIL restarted for it (SIL_RESTART)
        self.keyed = keyed and bool(getattr(rig, "restartable", False))
        self.episode = segment_start
        self.segment_start = segment_start
        self.segment_episodes = (
            experiment.checkpoint_every if is_inprocess_sil(url) and not self.keyed else None
        )
        self.hold_faults = 0  # faults latched while the rig held between episodes (cleared)
        self._queued: list[_Prepared] = []  # the actions chain() prepared (and queued), in order
        self._queue_unknown = False  # a chained load was lost: the device's queue is unknown

    def before_episode(self, episode: int) -> None:
        """Called by the run loop before episode `episode` (the key of its SIL); unkeyed on the
        in-process SIL, the first episode of a segment gets its fresh SIL."""
        self.episode = episode
        n = self.segment_episodes
        if n is None or self.url is None or episode == self.segment_start or episode % n:
            return
        self.rig.close()
        self.rig = open_session(sil_url_at(self.url, episode), self.experiment, self.clear_faults)
        self.segment_start = episode

    def fast_forward(
        self,
        records: list[dict[str, Any]],
        say: Callable[[str], None],
        next_actions: list[np.ndarray] = (),  # type: ignore[assignment]
    ) -> int:
        """Run the recorded episodes of the current segment again on its SIL (nothing recorded,
        nothing told), so the SIL is where the uninterrupted run left it. Each must earn its
        recorded reward bit for bit; returns how many did not (said once: a run recorded by an
        older flaplab or resumed before keyed SILs existed continues, but not bit-identically).
        A run that asked ahead chained the next episodes as its records say ("next_asked_ahead":
        how many were asked ahead of each record's tell): so does this (beyond the last record:
        `next_actions`, the actions asked and not recorded yet, left queued for the run loop's
        next begin())."""
        differ = 0
        actions = [np.asarray(r["action"], dtype=np.float64) for r in records]
        actions += [np.asarray(z, dtype=np.float64) for z in next_actions]
        for i, rec in enumerate(records):
            prep = self.begin(actions[i])
            behind = prep
            for z in actions[i + 1 : i + 1 + int(rec.get("next_asked_ahead") or 0)]:
                behind = self.chain(z, behind=behind)
            reward = float(self.finish(prep).reward)
            if reward != float(rec["reward"]):
                if not differ:
                    say(
                        f"warning: the SIL does not reproduce episode {rec['episode']}'s recorded "
                        f"reward ({reward!r}, recorded {rec['reward']!r}): the run was recorded "
                        "differently (an older flaplab, or resumed before); it continues, but not "
                        "bit for bit as one uninterrupted run"
                    )
                differ += 1
        return differ

    def restore_fault_streak(self, records: list[dict[str, Any]]) -> None:
        """The same-fault streak as the uninterrupted run had it after `records` (a resumed
        run's evaluator is new; out-of-bounds records never ran, so they neither count nor
        break the streak)."""
        names: tuple[str, ...] = ()
        n = 0
        for rec in reversed(records):
            if rec.get("out_of_bounds"):
                continue
            fault = tuple(rec.get("fault") or ())
            if not fault or (n and fault != names):
                break
            names, n = fault, n + 1
        self._same_fault = (names, n)

    def session(self) -> dict[str, Any]:
        return self.rig.session_record()

    def __call__(self, z: np.ndarray) -> Outcome:
        """Evaluate one action (serially: the rig is at rest or holding before and after)."""
        prep = self._prepare(z)
        return self.finish(prep)

    def _prepare(self, z: np.ndarray) -> _Prepared:
        exp = self.experiment
        t0 = time.perf_counter()
        started = time.time()
        traj = exp.action.to_trajectory(z)
        check = exp.action.check(traj, self.rig.device_freq_range_hz)
        record = _trajectory_fields(exp, z, traj, check)
        return _Prepared(np.array(z, dtype=np.float64), traj, check, record, t0, started)

    def begin(self, z: np.ndarray) -> _Prepared:
        """Start evaluating z: the episode chain() queued for it if it is still queued, else its
        episode is submitted now (loaded and started); an out-of-bounds z never reaches the rig.
        What the submission raised is raised by finish(), which handles it as __call__ does."""
        queued = self._queued.pop(0) if self._queued else None
        prep = None
        if queued is not None:
            sub = queued.submitted
            if sub is not None and not self.rig.still_queued(sub):
                queued.submitted = sub = None  # emptied from the device's queue: run it afresh
                queued.chained = False
            if np.array_equal(queued.z, z):
                prep = queued
            else:  # prepared for another action than the one asked: none of it may run
                self._queued = []
                if sub is not None:
                    self.rig.recover()
        if prep is None:
            prep = self._prepare(z)
        prep.behind = None  # begun: nothing before it is waiting any more
        if prep.submitted is None and not prep.check.out_of_bounds:
            try:
                if self.keyed:
                    self.rig.restart_keyed(self.episode, 0)
                prep.submitted = self.rig.submit(prep.traj, self.experiment.episode_timing)
            except (FlaplabError, LinkTimeout) as exc:
                prep.error = exc
        return prep

    def chain(self, z: np.ndarray, behind: _Prepared) -> _Prepared:
        """While `behind` (begun, or chained itself) is on its way: load the next action z into
        the device's queue so the rig goes on to it without waiting (SPEC §6.3 chaining).
        Out-of-bounds actions never reach the rig, so z goes behind the last one before it that
        runs (or starts at once if none is left to run); if that one's submission failed, z is
        not loaded yet. Out of bounds, or refused by the device: nothing is queued, and begin(z)
        / finish() handle it in its turn. A load the link lost leaves the queue unknown:
        finish() then stops the rig (STOP) after the running episode, so an episode is never
        run twice. Returns z's preparation (to chain the next one behind it)."""
        prep = self._prepare(z)
        prep.behind = behind
        self._queued.append(prep)
        if prep.check.out_of_bounds:
            return prep
        last: _Prepared | None = behind
        while last is not None and last.check.out_of_bounds and last.error is None:
            last = last.behind
        if last is not None and (last.error is not None or last.submitted is None):
            return prep  # never ahead of an episode still to run
        try:
            prep.submitted = self.rig.submit(prep.traj, self.experiment.episode_timing, behind=True)
            prep.chained = True
        except (LinkFault, LinkTimeout):
            self._queue_unknown = True
        except FlaplabError:
            pass  # refused (a NACK, a fault meanwhile): evaluated serially in its turn
        return prep

    def while_running(self, fn: Callable[[], Any]) -> Any:
        """fn() while an episode runs. On a rig with a wall clock (a board, a pty) the host
        keeps talking meanwhile (fn runs on a thread, this one pumps the link: keepalives, the
        running episode's messages), so a long ask never starves the device's watchdog. On the
        in-process SIL fn runs here: its clock advances only while the host reads, so the run
        does not depend on how long fn takes."""
        if (
            is_inprocess_sil(self.url)
            or getattr(self.rig.link, "clock", None) is not time.monotonic
        ):
            return fn()
        box: dict[str, Any] = {}

        def work() -> None:
            try:
                box["value"] = fn()
            except BaseException as exc:  # noqa: BLE001 - re-raised on the calling thread
                box["error"] = exc

        worker = threading.Thread(target=work, name="flaplab-ask-ahead", daemon=True)
        worker.start()
        worker.join(0.005)  # a quick ask (random search, CMA-ES) is back before any pumping
        while worker.is_alive():
            self.rig.link.pump(0.02)
        worker.join()
        if "error" in box:
            raise box["error"]
        return box.get("value")

    def finish(self, prep: _Prepared) -> Outcome:
        """The outcome of a begun action: its (chained or now started) episode's result, or the
        punishment of an out-of-bounds action."""
        try:
            return self._finish(prep)
        finally:
            if self._queue_unknown:
                self._queue_unknown = False
                self._queued = []
                self.rig.recover()  # STOP: whatever the lost load queued never runs

    def _finish(self, prep: _Prepared) -> Outcome:
        exp = self.experiment
        assert exp.punishment is not None  # Experiment: a rig experiment has a punishment
        traj, check, record, t0, started = prep.traj, prep.check, prep.record, prep.t0, prep.started
        reruns_before = self.reruns
        if check.out_of_bounds:
            reward = exp.punishment.reward(check.degrees_out)
            record["punishment"] = reward
            record["timing"] = {"started_unix": started, "wall_s": time.perf_counter() - t0}
            return Outcome(reward, record)
        retries0, reruns0, holds0 = self.rig.link.counters.retries, self.reruns, self.hold_faults
        try:
            ep = self._run_recovering(traj, prep)
        except OutOfBoundsNack as nack:
            # the host decides with the core's own validator, so this means the device judges
            # with other limits or another core than the session set up: it was not run
            reward = exp.punishment.reward(max(check.degrees_out, nack.degrees_out))
            record.update(
                out_of_bounds=True,
                oob_reason=nack.code_name,
                firmware_nack=nack.code_name,
                punishment=reward,
            )
            record["degrees_out"] = max(check.degrees_out, nack.degrees_out)
            record["timing"] = {"started_unix": started, "wall_s": time.perf_counter() - t0}
            return Outcome(reward, record)
        except EpisodeFaulted as fault:
            if exp.on_fault != "punish":
                raise
            self._count_same_fault(fault)
            # the experiment file decided that faults are part of the search: clear what this
            # episode latched (its fault and any the soft stop after it added); a keyed SIL is
            # not cleared but restarted (the next episode's SIL_RESTART)
            if not self.keyed:
                self.rig.clear_faults_of_episode()
            progress, past = fault_extent(exp, fault.episode, self.rig.config)
            reward = exp.punishment.fault_reward(progress, past)
            record.update(
                fault=fault.fault_names,
                punishment=reward,
                fault_progress=progress,
                fault_degrees_past=past,
            )
            record["result"] = fault.episode.result_dict() if fault.episode is not None else None
            record["timing"] = {"started_unix": started, "wall_s": time.perf_counter() - t0}
            record["recovery"] = self._recovery(retries0, reruns0, holds0)
            return Outcome(reward, record)
        self._same_fault = ((), 0)
        if prep.chained and self.reruns == reruns_before:
            record["chained"] = True  # the rig went on to it from the episode before, no wait
        record["recovery"] = self._recovery(retries0, reruns0, holds0)
        reward = exp.reward.reward(ep.integrals)
        record["integrals"] = ep.integrals_dict()
        record["result"] = ep.result_dict()
        record["timing"] = {
            "started_unix": started,
            "wall_s": time.perf_counter() - t0,
            **ep.timing_dict(),
        }
        return Outcome(reward, record, ep.telemetry_arrays())

    def _run_recovering(self, traj: Trajectory, prep: _Prepared | None = None):
        """run_episode (or: what begin() started for traj, collected, or its submission's
        error, raised), again (a new episode id) after each fault of the link: on a board after
        recover(), on a keyed SIL restarted for the episode's next attempt."""
        last: Exception | None = None
        # begin() restarted the SIL for the first attempt and submitted it (or failed to)
        begun = prep is not None and (prep.submitted is not None or prep.error is not None)
        for attempt in range(LINK_ATTEMPTS):
            try:
                if self.keyed and (attempt or not begun):
                    self.rig.restart_keyed(self.episode, attempt)
                if prep is not None and prep.error is not None:
                    error, prep.error = prep.error, None
                    raise error
                if prep is not None and prep.submitted is not None:
                    sub, prep.submitted = prep.submitted, None
                    return self.rig.collect(sub)
                return self.rig.run_episode(traj, self.experiment.episode_timing)
            except HoldFault:
                if self.experiment.on_fault != "punish":
                    raise
                self.hold_faults += 1  # the last trajectory, held, faulted: clear and go on
                self.rig.clear_faults_of_episode()
                continue
            except (LinkFault, LinkTimeout) as fault:
                self.reruns += 1
                last = fault
                if self.keyed:
                    continue
                try:
                    self.rig.recover()
                except (LinkFault, LinkTimeout) as again:
                    last = again
        c = self.rig.link.counters
        raise FlaplabError(
            f"the link to {self.rig.name} is too bad to use: {LINK_ATTEMPTS} attempts in a row "
            f"of the same episode were lost to it (last: {last}; {c.retries} retries, "
            f"{c.crc_errors} CRC errors, {c.dropped} frames dropped so far); nothing was recorded "
            "for this episode. Check the cable and port, then `flaplab resume RUN`"
        )

    def _count_same_fault(self, fault) -> None:
        names = tuple(fault.fault_names)
        last, n = self._same_fault
        n = n + 1 if names == last else 1
        self._same_fault = (names, n)
        if n >= SAME_FAULT_LIMIT:
            raise FlaplabError(
                f"{n} episodes in a row ended in {', '.join(names) or 'a fault'}: the run is "
                "stopped (every reward would be the punishment); check the rig and the "
                "experiment's controller settings and limits, then `flaplab resume RUN "
                "--clear-faults`"
            )

    def _recovery(self, retries0: int, reruns0: int, holds0: int) -> dict[str, int]:
        out = {
            "retries": self.rig.link.counters.retries - retries0,
            "reruns": self.reruns - reruns0,
        }
        if self.hold_faults > holds0:
            out["hold_faults_cleared"] = self.hold_faults - holds0
        return out

    def close(self) -> None:
        self.rig.close()


def fault_extent(exp: Experiment, episode, config) -> tuple[float, float]:
    """(progress, degrees past the limit) of a faulted episode, for the graded fault score:
    progress = recorded samples / the samples of the whole recorded window; degrees past = how
    far its tracking error exceeded the tracking limit plus how far its recorded |q1| exceeded
    the position limit (0 when the episode or the config is unknown)."""
    if episode is None:
        return 0.0, 0.0
    t = exp.episode_timing
    window = t.recorded_periods / episode.trajectory.frequency_hz * episode.loop_rate_hz
    progress = min(1.0, episode.sample_count / window) if window > 0 else 0.0
    past = 0.0
    if config is not None:
        past += max(0.0, math.degrees(episode.max_tracking_error_rad - config.tracking_limit_rad))
        q1 = episode.telemetry.get("q1_rad")
        if q1 is not None and len(q1):
            past += max(0.0, math.degrees(float(np.max(np.abs(q1))) - config.q1_limit_rad))
    return float(progress), float(past)


def _trajectory_fields(exp: Experiment, z, traj: Trajectory, check) -> dict[str, Any]:
    return {
        "action": [float(v) for v in z],
        "frequency_hz": traj.frequency_hz,
        "q1_coeffs_rad": [float(v) for v in traj.q1_coeffs_rad],
        "q2_coeffs_rad": [float(v) for v in traj.q2_coeffs_rad],
        "mean_amplitude_deg": exp.action.mean_amplitude_deg(z),
        "out_of_bounds": check.out_of_bounds,
        "oob_reason": str(check.reason or ""),  # the NACK's name, as recorded
        "degrees_out": check.degrees_out,
        "peak_bound_deg": [math.degrees(check.q1_bound_rad), math.degrees(check.q2_bound_rad)],
        "punishment": None,
        "integrals": None,
        "result": None,
    }


# ------------------------------------------------------------------------------------------------
# rigs by name


def rig_url(experiment: Experiment, rig: str | None, seed: int) -> str:
    """'shape' for the square wave; 'sil' -> a sil:// URL with the run's seed (delivering in
    batches); else a port."""
    if not experiment.needs_rig:
        if rig not in (None, "shape"):
            raise FlaplabError(
                f"experiment {experiment.name} needs no rig (square-wave shape fit); leave out "
                "--rig"
            )
        return "shape"
    rig = rig or experiment.rig
    if rig == "board":
        raise FlaplabError(
            f"experiment {experiment.name} runs on a board: give --rig PORT (e.g. /dev/ttyACM0)"
        )
    if rig == "sil":
        # deliver=batch: the link gets the frames of a whole read at once; a session drives the
        # device exactly as over deliver=first (flaplab_sim.sil.port), several times cheaper
        opts = f"&{experiment.sil_options}" if experiment.sil_options else ""
        return f"sil://?seed={seed}&deliver=batch{opts}"
    return rig


def is_inprocess_sil(url: str | None) -> bool:
    return bool(url) and str(url).startswith("sil://")


def sil_url_at(url: str, episode: int, attempt: int = 0) -> str:
    """The in-process SIL URL of `episode` (its `episode=` option keys the SIL's random streams
    by the run's seed and that episode) and of the link's `attempt` at opening it (`attempt=`
    keys the link's fault draws alone); see RigEvaluator."""
    base, _, query = url.partition("?")
    keep = [
        kv
        for kv in query.split("&")
        if kv and not kv.startswith("episode=") and not kv.startswith("attempt=")
    ]
    if episode:
        keep.append(f"episode={int(episode)}")
    if attempt:
        keep.append(f"attempt={int(attempt)}")
    return f"{base}?{'&'.join(keep)}" if keep else base


def open_evaluator(
    experiment: Experiment,
    url: str,
    clear_faults: bool = False,
    first_episode: int = 0,
    keyed: bool = True,
):
    """The evaluator of a run at `first_episode`. keyed (a run that does not ask ahead): on a
    SIL every attempt at an episode starts on the SIL restarted for it. Unkeyed on the
    in-process SIL it is opened on the SIL of that episode's segment (RigEvaluator): a caller
    starting mid-segment fast-forwards through the segment's recorded episodes first. The
    in-process SIL's setup is tried again (with other fault draws) when the link loses it: it is
    an attempt lost to the link."""
    if url == "shape":
        return ShapeEvaluator(experiment)
    if not is_inprocess_sil(url):
        return RigEvaluator(experiment, open_session(url, experiment, clear_faults), keyed=keyed)
    start = first_episode if keyed else first_episode - first_episode % experiment.checkpoint_every
    attempt = 0
    while True:
        try:
            rig = open_session(sil_url_at(url, start, attempt), experiment, clear_faults)
            break
        except (LinkTooBad, LinkTimeout):
            attempt += 1
            if attempt == LINK_ATTEMPTS:
                raise
    return RigEvaluator(experiment, rig, url, clear_faults, start, keyed=keyed)


class LinkTooBad(FlaplabError):
    """A session could not even be set up over the link (a one-line error)."""


def open_session(url: str, experiment: Experiment, clear_faults: bool) -> RigSession:
    """RigSession.open, with a link too bad to even set up as one clear line."""
    try:
        return RigSession.open(url, experiment, clear_faults=clear_faults)
    except LinkTimeout as exc:
        if isinstance(exc, HelloTimeout):
            raise
        raise LinkTooBad(f"the link to {url} is too bad to use (setting up: {exc})") from None


# ------------------------------------------------------------------------------------------------
# the loop


def check_ask_ahead(experiment: Experiment, optimiser: Optimiser, url: str) -> None:
    """A run may ask ahead only on a rig, without a twin, with an optimiser that asks ahead."""
    if url == "shape":
        raise FlaplabError(
            f"--ask-ahead: experiment {experiment.name} runs no rig (nothing waits for the host)"
        )
    if experiment.twin is not None:
        raise FlaplabError("--ask-ahead does not combine with --twin")
    if type(optimiser).ask_ahead is Optimiser.ask_ahead:
        raise FlaplabError(
            f"--ask-ahead: optimiser {experiment.optimiser!r} cannot ask ahead "
            "(bo, cmaes and random can)"
        )


def default_run_dir(experiment: Experiment, seed: int) -> Path:

    stamp = time.strftime("%Y%m%d-%H%M%S")
    return runs_dir() / f"{experiment.name}-s{seed}-{stamp}"


def run_config(experiment: Experiment, seed: int, budget: int, url: str, **extra) -> dict[str, Any]:
    """The config.json of a Fourier run (what resume_run reads back); `extra` adds keys."""
    return {
        "kind": "fourier",
        "experiment": experiment.to_dict(),
        "seed": seed,
        "budget": budget,
        "rig": url,
        **extra,
    }


def start_run(
    experiment: Experiment,
    rig: str | None = None,
    episodes: int | None = None,
    seed: int | None = None,
    run_dir: Path | str | None = None,
    progress: bool = True,
    clear_faults: bool = False,
    log: Callable[[str], None] | None = None,
    twin: str | Path | None = None,
    refit_every: int | None = None,
    ask_ahead: bool = False,
) -> Path:
    """Create a run directory and run the experiment to `episodes` (default: the experiment's).
    twin: a rig.toml makes the run twin-assisted (flaplab.twin), refit_every its refit period.
    ask_ahead: the rig never waits for the host (see _loop; BO's asks then differ from a serial
    run's by design, CMA-ES's and random search's do not)."""
    experiment = with_twin(experiment, twin, refit_every)
    seed = experiment.seed if seed is None else int(seed)
    budget = experiment.episodes if episodes is None else int(episodes)
    if budget < 1:
        raise FlaplabError("--episodes must be >= 1")
    url = rig_url(experiment, rig, seed)
    path = Path(run_dir) if run_dir is not None else default_run_dir(experiment, seed)
    optimiser = build_optimiser(
        experiment, seed, budget
    )  # before creating anything: config errors first
    if ask_ahead:
        check_ask_ahead(experiment, optimiser, url)
    if experiment.twin is not None:
        from .twin import check_twin_file  # noqa: PLC0415 (flaplab.twin uses this module)

        check_twin_file(experiment.twin)
    evaluator = open_evaluator(experiment, url, clear_faults, keyed=not ask_ahead)
    runner = None
    try:
        extra = {"ask_ahead": True} if ask_ahead else {}
        config = run_config(experiment, seed, budget, url, **extra)
        run = RunDir.create(path, config, target_episodes=budget)
        run.add_session(
            {
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "first_episode": 0,
                **evaluator.session(),
            }
        )
        if experiment.twin is not None:
            from .twin import attach_twin, prepare_run_twin  # noqa: PLC0415 (flaplab.twin uses this module)

            prepare_run_twin(run.path, experiment.twin)
            runner = attach_twin(optimiser, run, experiment, lambda: evaluator.rig.config, log)
        _loop(run, experiment, optimiser, evaluator, 0, budget, progress, log, ask_ahead=ask_ahead)
    finally:
        if runner is not None:
            runner.finish()
        evaluator.close()
    return path


def with_twin(
    experiment: Experiment, twin: str | Path | None, refit_every: int | None
) -> Experiment:
    """The experiment made twin-assisted (optimiser "twin" on the rig.toml `twin`); refits record
    the rig's telemetry at the identification rate. Unchanged when neither is given."""
    if twin is None and refit_every is None:
        return experiment
    from .twin import REFIT_TELEMETRY_DECIMATION, TwinConfig  # noqa: PLC0415 (flaplab.twin uses this module)

    if twin is None and experiment.twin is None:
        raise FlaplabError("--refit-every needs a twin (--twin rig.toml)")
    cfg = experiment.optimiser_config
    if not isinstance(cfg, TwinConfig):  # optimiser_config is for experiment.optimiser
        cfg = TwinConfig()
    if refit_every is not None:
        if refit_every < 0:
            raise FlaplabError("--refit-every must be >= 0")
        cfg = dataclasses.replace(cfg, refit_every=int(refit_every))
    controller = experiment.controller
    if cfg.refit_every:
        controller = dataclasses.replace(
            controller, telemetry_decimation=REFIT_TELEMETRY_DECIMATION
        )
    return experiment.replace(
        optimiser="twin",
        optimiser_config=cfg,
        twin=str(Path(twin).resolve()) if twin is not None else experiment.twin,
        controller=controller,
    )


def resume_run(
    run_dir: Path | str,
    episodes: int | None = None,
    rig: str | None = None,
    progress: bool = True,
    clear_faults: bool = False,
    force: bool = False,
    log: Callable[[str], None] | None = None,
) -> Path:
    """Continue a run to its target (or to `episodes` total). See the module docstring."""
    say = log or _stderr
    run, partial = RunDir.open(Path(run_dir))
    if run.kind != "fourier":
        raise FlaplabError(f"{run.path} is a {run.kind!r} run; resume it with its own command")
    experiment = Experiment.from_dict(run.config["experiment"])
    seed, budget = int(run.config["seed"]), int(run.config["budget"])
    target = int(run.state["target_episodes"]) if episodes is None else int(episodes)
    done = len(run.episodes)
    if target < done:
        raise FlaplabError(
            f"{run.path} already holds {done} episodes; --episodes must be >= {done}"
        )
    lock = run.path / LOCK
    if lock.is_file():
        changed = lock_differences(lock.read_text())
        if changed:
            more = ", ..." if len(changed) > 4 else ""
            say(
                f"warning: {run.path} was made with other library versions than this environment "
                f"has ({len(changed)} differ: {', '.join(changed[:4])}{more}); a replay may then "
                f"ask other actions. `pip install -c {lock} ...` restores them"
            )
    # restore + replay before touching anything on disk or any rig
    optimiser = build_optimiser(experiment, seed, budget)
    covered, state = run.load_checkpoint()
    if state is not None:
        optimiser.load_state_dict(state)
    runner = None
    session_holder: list = []
    if experiment.twin is not None:
        from .twin import attach_twin  # noqa: PLC0415 (flaplab.twin uses this module)

        # the twin's recorded episodes are served back during the replay; a new twin episode
        # (after the replay) opens the twin with the rig's config, read when the rig is open
        runner = attach_twin(optimiser, run, experiment, lambda: session_holder[0].rig.config, log)
    ask_ahead = bool(run.config.get("ask_ahead", False))
    asked = AskQueue(optimiser)
    for rec in run.episodes[covered:]:
        replay_episode(optimiser, rec, force=force, say=say, asked=asked if ask_ahead else None)
    if partial:
        say(
            f"{run.path / 'episodes.jsonl'}: the last line was cut off when the run stopped "
            f"({len(partial)} bytes of episode {done}); dropping it, episode {done} runs again"
        )
        run.cut_partial_line()
    if done >= target:
        if runner is not None:
            runner.finish()
        run.set_state(target_episodes=target, completed=True)
        say(f"{run.path}: complete ({done} episodes)")
        return run.path
    run.set_state(target_episodes=target, completed=False)
    # the run's own rig unless told otherwise; a sil:// URL gives a fresh simulated device
    url = rig_url(experiment, rig, seed) if rig is not None else run.config["rig"]
    try:
        evaluator = open_evaluator(
            experiment, url, clear_faults, first_episode=done, keyed=not ask_ahead
        )
    except BaseException:
        if runner is not None:
            runner.finish()
        raise
    session_holder.append(evaluator)
    try:
        if isinstance(evaluator, RigEvaluator):
            if evaluator.segment_start < done:
                evaluator.fast_forward(
                    run.episodes[evaluator.segment_start : done],
                    say,
                    next_actions=asked.outstanding(),
                )
            evaluator.restore_fault_streak(run.episodes[:done])
        run.add_session(
            {
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "first_episode": done,
                **evaluator.session(),
            }
        )
        say(
            f"{run.path}: resuming at episode {done} of {target} (checkpoint at {covered}, "
            f"replayed {done - covered})"
        )
        _loop(
            run,
            experiment,
            optimiser,
            evaluator,
            done,
            target,
            progress,
            log,
            asked=asked,
            ask_ahead=ask_ahead,
        )
    finally:
        if runner is not None:
            runner.finish()
        evaluator.close()
    return run.path


def replay_episode(
    optimiser: Optimiser,
    rec: dict[str, Any],
    force: bool = False,
    say: Callable[[str], None] = print,
    asked: AskQueue | None = None,
) -> None:
    """Replay one recorded episode through the optimiser: ask, check that it asks the recorded
    action (within REPLAY_ATOL), tell the recorded reward. A different ask is FlaplabError
    (nothing is changed), or with `force` a warning and the recorded action is told anyway.
    With `asked` (a run that asks ahead) the calls go through that queue, and a record whose
    next action was asked ahead of its tell asks it ahead again. The one replay of resume and
    of flaplab.compare."""
    z_rec = np.asarray(rec["action"], dtype=np.float64)
    if asked is None:
        z_ask = optimiser.ask()
    else:
        z_ask = asked.current()
        for _ in range(int(rec.get("next_asked_ahead") or 0)):
            if asked.ahead() is None:
                raise FlaplabError(
                    f"replaying episode {rec['episode']}: the run asked ahead here, the "
                    "optimiser cannot (different software versions?); nothing was changed"
                )
    if z_ask.shape != z_rec.shape or not np.allclose(z_ask, z_rec, rtol=0.0, atol=REPLAY_ATOL):
        diff = float(np.max(np.abs(z_ask - z_rec))) if z_ask.shape == z_rec.shape else math.inf
        msg = (
            f"replaying episode {rec['episode']}: the optimiser asks a different action than the "
            f"run recorded (max |dz| = {diff:.3g}); different software versions or thread counts?"
        )
        if not force:
            raise FlaplabError(
                msg
                + " Nothing was changed; `resume --force` continues from the recorded actions"
                + " anyway"
            )
        say(f"warning: {msg}; continuing (--force)")
    if asked is None:
        optimiser.tell(z_rec, float(rec["reward"]))
    else:
        asked.tell(z_rec, float(rec["reward"]))


def _warm_up(optimiser: Optimiser) -> None:
    """Optimiser.warm_up on its thread: a failure here is the ask's to report, where it runs."""
    try:
        optimiser.warm_up()
    except Exception:  # noqa: BLE001, S110 - the ask that needs it raises it in its place
        pass


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _loop(
    run: RunDir,
    exp: Experiment,
    optimiser: Optimiser,
    evaluator,
    start: int,
    target: int,
    progress: bool,
    log,
    asked: AskQueue | None = None,
    ask_ahead: bool = False,
) -> None:
    """Episodes start..target-1. ask_ahead (a rig evaluator only): while episode e runs, the
    action of e + 1 is asked ahead (AskQueue.ahead) and chained behind it on the device, except
    at a checkpoint (e + 1 a multiple of checkpoint_every: the checkpoint then holds no
    outstanding action, and on the in-process SIL a new segment starts there). Each record says
    whether the next action was asked ahead of its tell ("next_asked_ahead"), so a resume
    replays the same calls. `asked`: the replay's queue (what it left outstanding)."""
    asked = asked if asked is not None else AskQueue(optimiser)
    ask_ahead = ask_ahead and isinstance(evaluator, RigEvaluator)
    warming = not ask_ahead  # the optimiser's warm-up started (only a run that asks ahead)
    rewards = run.rewards()
    best = float(np.max(rewards)) if len(rewards) else -math.inf
    bar = tqdm(
        total=target,
        initial=start,
        desc=exp.name,
        unit="ep",
        disable=not progress,
        dynamic_ncols=True,
        mininterval=0.25,
        file=sys.stderr,
    )
    if best > -math.inf:
        bar.set_postfix(best=f"{best:.4g}", refresh=False)
    try:
        for e in range(start, target):
            evaluator.before_episode(e)
            z = asked.current()
            n_ahead = 0
            if ask_ahead:
                begun = evaluator.begin(z)
                behind = begun
                # the next action, and past it while the one asked is out of bounds (it never
                # occupies the rig), up to MAX_AHEAD; never one of a checkpoint's episode
                while (
                    asked.depth() == n_ahead < MAX_AHEAD
                    and e + 1 + n_ahead < target
                    and (e + 1 + n_ahead) % exp.checkpoint_every
                    and (n_ahead == 0 or behind.check.out_of_bounds)
                ):
                    z_next = evaluator.while_running(asked.ahead)
                    if z_next is None:
                        break
                    n_ahead += 1
                    behind = evaluator.chain(z_next, behind=behind)
                if not warming and (begun.submitted or behind.submitted):
                    # what the first model-based ask would load (BO: botorch), loaded while the
                    # rig runs its first motion (not before it: the first asks and loads would
                    # share the CPU with it)
                    warming = True
                    threading.Thread(
                        target=_warm_up, args=(optimiser,), name="flaplab-warm-up", daemon=True
                    ).start()
                outcome = evaluator.finish(begun)
            else:
                outcome = evaluator(z)
            reward = float(outcome.reward)
            if not math.isfinite(reward):
                raise FlaplabError(
                    f"episode {e}: the reward is not finite ({reward}); nothing recorded"
                )
            record = {"episode": e, **outcome.record, "reward": reward}

            def record_and_tell(record=record, outcome=outcome, z=z, reward=reward) -> None:
                run.append_episode(record, outcome.telemetry)
                asked.tell(z, reward)

            if ask_ahead:
                record["next_asked_ahead"] = n_ahead
                record.setdefault("chained", False)
                evaluator.while_running(record_and_tell)  # the next episode may be running
            else:
                record_and_tell()
            best = max(best, reward)
            bar.update(1)
            bar.set_postfix(best=f"{best:.4g}", last=f"{reward:.4g}", refresh=False)
            if (e + 1) % exp.checkpoint_every == 0 or e + 1 == target:
                run.save_checkpoint(e + 1, optimiser.state_dict())
        run.set_state(completed=True)
    finally:
        bar.close()
        run.close()
