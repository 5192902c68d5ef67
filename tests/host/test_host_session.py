"""flaplab.session against a small fake device: session setup, episodes, retries, NACKs and
faults."""

import dataclasses
import json
import math

import numpy as np
import pytest
from host_fake_device import K_COUNTS_PER_RAD, FakeLink

from flaplab import protocol as P
from flaplab.action import ActionSpace, AxisSpec, Trajectory
from flaplab.experiments import ControllerSettings, EpisodeTiming, load_experiment
from flaplab.rewards import AMPS_PER_COUNT
from flaplab.session import EpisodeFaulted, HoldFault, OutOfBoundsNack, RigError, RigSession
from flaplab.train import resume_run, start_run

EXP = load_experiment("energy_sil").replace(
    controller=ControllerSettings(blend_s=0.25, telemetry_decimation=650)
)
COS = Trajectory(1.0, [0.0, 0.5, 0.0])  # q1 = 0.5 cos(2 pi t)


def attach(link=None, exp=EXP, **kw):
    link = link or FakeLink()
    return link, RigSession.attach(link, exp, **kw)


def test_setup_sends_the_experiments_controller_settings_and_the_action_limits():
    link, rig = attach()
    assert link.commands[:4] == ["GET_STATUS", "GET_CONFIG", "SET_CONFIG", "GET_CONFIG"]
    assert link.cfg["blend_s"] == 0.25 and link.cfg["telemetry_decimation"] == 650
    assert link.cfg["q1_limit_rad"] == np.float32(math.pi) and link.cfg[
        "q2_limit_rad"
    ] == np.float32(math.pi / 2)
    assert link.cfg["kp_counts_per_rad"] == pytest.approx(859.4)  # not overridden: the device's own
    rec = rig.session_record()
    assert rec["hello"]["schema_hash"].startswith("0x") and rec["config"]["blend_s"] == 0.25


def test_an_episode_returns_integrals_in_wire_units_converted_telemetry_and_timing():
    link, rig = attach()
    ep = rig.run_episode(COS, EpisodeTiming(1, 1))
    # u = K q1_ref over one period of 0.5 cos: closed forms
    assert ep.status == "COMPLETE" and ep.sample_count == 6500
    assert ep.integrals.duration_s == pytest.approx(1.0)
    assert ep.integrals.u == pytest.approx(0.0, abs=1e-3)
    assert ep.integrals.abs_u == pytest.approx(K_COUNTS_PER_RAD * 0.5 * 2 / math.pi, rel=1e-4)
    assert ep.integrals.u2 == pytest.approx(K_COUNTS_PER_RAD**2 * 0.25 / 2, rel=1e-4)
    assert list(ep.telemetry["sample_index"]) == list(range(0, 6500, 650))
    assert ep.telemetry["u_counts"][0] == pytest.approx(K_COUNTS_PER_RAD * 0.5)
    assert ep.link_s == pytest.approx(0.25 + 0.5 + 1.0)  # blend + half period + period
    assert ep.device_s == pytest.approx(6600 / 6500)
    assert link.executed == [ep.episode_id]


def test_the_next_episode_chains_from_hold_without_a_start():
    link, rig = attach()
    a = rig.run_episode(COS)
    b = rig.run_episode(COS)
    assert b.episode_id == a.episode_id + 1
    assert link.commands.count("START") == 1 and link.executed == [a.episode_id, b.episode_id]


def test_a_lost_result_is_fetched_with_get_result_and_the_episode_runs_once():
    link, rig = attach()
    link.drop_result_of.add(1)
    ep = rig.run_episode(COS)
    assert ep.recovered and "GET_RESULT" in link.commands
    assert link.executed == [1] and ep.sample_count == 6500


def test_a_load_whose_reply_was_lost_is_resent_and_answered_duplicate_never_run_twice():
    link, rig = attach()
    link.lose_reply_of_load.add(1)
    rig.run_episode(COS)
    assert link.commands.count("LOAD_TRAJECTORY") == 2
    assert link.executed == [1]


def test_an_out_of_bounds_nack_is_an_out_of_bounds_outcome_and_nothing_runs():
    link, rig = attach()
    with pytest.raises(OutOfBoundsNack) as info:
        rig.run_episode(
            Trajectory(1.0, [0.0, math.pi, 0.0])
        )  # the curvature margin puts it over 180 deg
    assert info.value.code is P.NackCode.Q1_LIMIT and info.value.degrees_out > 0
    assert link.executed == []


@pytest.mark.parametrize("code", ["HARMONIC_CAPACITY", "NOT_FINITE", "QUEUE_FULL", "BAD_PERIODS"])
def test_other_nacks_are_clear_errors_naming_the_code(code):
    link, rig = attach()
    link.nack_load[1] = code
    with pytest.raises(RigError, match=code):
        rig.run_episode(COS)
    assert link.executed == []


def test_episode_ids_continue_above_what_the_device_has_accepted_before():
    link, rig = attach(FakeLink(highest=41))  # an earlier session left a higher id queued
    ep = rig.run_episode(COS)
    assert ep.episode_id == 42 and link.executed == [42]


def test_a_fault_ends_the_episode_with_its_name_and_the_next_start_is_refused():
    link, rig = attach()
    link.fault_in[1] = 3  # TRACKING_LIMIT
    with pytest.raises(EpisodeFaulted, match="TRACKING_LIMIT") as info:
        rig.run_episode(COS)
    assert info.value.fault_names == ["TRACKING_LIMIT"]
    with pytest.raises(RigError, match="latched faults .*TRACKING_LIMIT.*--clear-faults"):
        rig.run_episode(COS)
    rig.clear_faults(info.value.fault_bits)
    assert rig.run_episode(COS).status == "COMPLETE"


def test_a_soft_stops_faults_are_cleared_at_once_and_the_next_episode_starts_from_it():
    link, rig = attach()
    link.fault_in[1] = 3  # TRACKING_LIMIT: the device soft-stops over blend_s (0.25 s here)
    with pytest.raises(EpisodeFaulted):
        rig.run_episode(COS)
    t_fault = link.fault_seen_at
    rig.clear_faults(None)  # at once: the soft stop blends on in STOPPING
    assert link.clear_times[-1] < t_fault + 0.01 and link.state == "STOPPING"
    assert rig.run_episode(COS).status == "COMPLETE"
    assert link.started_in == ["IDLE", "STOPPING"]  # START from the soft stop, no wait
    link.fault_in[3] = 3
    with pytest.raises(EpisodeFaulted):
        rig.run_episode(COS)
    t_fault = link.fault_seen_at
    link.pump(2.0)  # a host busy meanwhile (an ask): the soft stop ended long ago
    t_called = link.t
    rig.clear_faults(None)
    assert t_fault + 2.0 <= link.clear_times[-1] < t_called + 0.01 and link.state == "IDLE"
    assert rig.run_episode(COS).status == "COMPLETE"
    assert link.started_in[-1] == "IDLE"


def test_a_cut_effort_is_cleared_once_blend_s_has_passed_since_its_report():
    link, rig = attach()
    link.fault_in[1] = int(P.FaultBit.RUNAWAY)  # level 2: the effort cut, no soft stop
    with pytest.raises(EpisodeFaulted):
        rig.run_episode(COS)
    t_fault = link.fault_seen_at
    rig.clear_faults(None)
    assert link.clear_times[-1] >= t_fault + 0.25 and link.state == "IDLE"
    assert rig.run_episode(COS).status == "COMPLETE"


def test_a_fault_the_soft_stop_latches_again_before_the_start_is_cleared_and_the_episode_rerun():
    link, rig = attach()
    link.fault_in[1] = 3
    with pytest.raises(EpisodeFaulted):
        rig.run_episode(COS)
    rig.clear_faults(None)
    assert link.state == "STOPPING"
    link.latch_before_start = 1 << int(P.FaultBit.TRACKING_LIMIT)  # after the LOAD's ACK
    with pytest.raises(HoldFault, match="TRACKING_LIMIT.*not started"):
        rig.run_episode(COS)
    rig.clear_faults(None)
    ep = rig.run_episode(COS)
    assert ep.status == "COMPLETE" and link.executed == [1, ep.episode_id]


def test_a_fault_the_swinging_wing_latches_again_is_cleared_once_q1_is_still():
    link, rig = attach()
    link.fault_in[1] = 3
    with pytest.raises(EpisodeFaulted):
        rig.run_episode(COS)
    link.swing_until = link.t + 3.0  # the current was cut: the wing swings for 3 s
    rig.clear_faults(None)
    assert link.state == "IDLE" and link.faults == 0
    assert len(link.clear_times) >= 2 and link.clear_times[-1] >= link.swing_until
    assert "GET_DIAG" in link.commands
    assert rig.run_episode(COS).status == "COMPLETE"


def test_a_fault_whose_cause_stays_stops_the_run_with_its_name():
    link, rig = attach()
    link.fault_in[1] = 3
    with pytest.raises(EpisodeFaulted):
        rig.run_episode(COS)
    link.swing_until = math.inf  # it never comes to rest
    with pytest.raises(RigError, match="still reports RUNAWAY after CLEAR_FAULTS"):
        rig.clear_faults(None)
    with pytest.raises(RigError, match="RUNAWAY"):
        rig.run_episode(COS)  # nothing starts while it is latched
    assert link.executed == [1]


def test_faults_latched_before_the_session_are_cleared_only_when_told():
    with pytest.raises(RigError, match="TRACKING_LIMIT.*--clear-faults"):
        attach(FakeLink(faults=1 << 3, state="FAULT"))
    link, rig = attach(FakeLink(faults=1 << 3, state="FAULT"), clear_faults=True)
    assert "CLEAR_FAULTS" in link.commands and link.faults == 0
    assert rig.session_record()["cleared_faults"] == ["TRACKING_LIMIT"]


def test_faults_cleared_at_setup_during_their_soft_stop_are_waited_out_before_the_config():
    for bit in (3, 1):  # TRACKING_LIMIT (told to clear), WATCHDOG (the link's: cleared anyway)
        link = FakeLink(faults=1 << bit, state="FAULT")
        link.soft_stop_until = 0.2  # the earlier session's fault still soft-stops
        link, rig = attach(link, clear_faults=True)
        assert link.faults == 0 and link.state == "IDLE" and link.clear_times[0] < 0.2
        assert link.commands.index("SET_CONFIG") > link.commands.index("CLEAR_FAULTS")
        assert rig.run_episode(COS).status == "COMPLETE"


def test_a_watchdog_alone_latched_before_the_session_is_the_links_and_is_cleared():
    # an earlier host went silent: the device soft-stopped; no motion fault to look at
    link, rig = attach(FakeLink(faults=1 << 1, state="FAULT"))
    assert "CLEAR_FAULTS" in link.commands and link.faults == 0
    assert rig.cleared_link_faults == 1
    assert rig.run_episode(COS).status == "COMPLETE"


def test_a_device_still_moving_from_an_earlier_session_is_stopped_first():
    link, _ = attach(FakeLink(state="HOLD"))
    assert link.commands[:2] == ["GET_STATUS", "STOP"] and link.state == "IDLE"


def test_closing_stops_the_motion_and_the_port():
    link, rig = attach()
    rig.run_episode(COS)
    rig.close()
    assert link.commands[-2:] == ["STOP", "GET_STATUS"] and link.closed


@pytest.mark.parametrize(
    "action, message",
    [
        (
            ActionSpace(
                q1=AxisSpec(8, 90, 0, 180),
                q2=AxisSpec(1, 10, 0, 90),
                frequency_bounds_hz=(0.05, 1.0),
            ),
            "needs 0.05-1 Hz",
        ),
        (
            ActionSpace(q1=AxisSpec(4, 90, 0, 200), q2=AxisSpec(1, 10, 0, 90), frequency_hz=1.0),
            "hard-limited",
        ),
    ],
)
def test_an_experiment_the_device_cannot_run_is_refused_at_setup(action, message):
    with pytest.raises(RigError, match=message):
        attach(exp=EXP.replace(action=action))


def test_the_run_loop_never_sends_an_out_of_bounds_action_and_records_both_kinds(
    monkeypatch, tmp_path
):

    from flaplab.optim.random_search import RandomSearchConfig  # noqa: PLC0415 (heavy; loaded only when used)

    links = []

    def fake_open(cls, url, experiment=None, clear_faults=False, options=None):
        links.append(FakeLink(name=url))
        return RigSession.attach(links[-1], experiment, clear_faults)

    monkeypatch.setattr(RigSession, "open", classmethod(fake_open))
    action = ActionSpace(
        q1=AxisSpec(4, 60.0, 0.0, 180.0), q2=AxisSpec(2, 20.0, 20.0, 90.0), frequency_hz=1.0
    )
    exp = EXP.replace(
        action=action, episodes=40, optimiser="random", optimiser_config=RandomSearchConfig()
    )
    run = start_run(exp, rig="fake://rig", run_dir=tmp_path / "r", progress=False)
    eps = [json.loads(l) for l in (run / "episodes.jsonl").read_text().splitlines()]
    oob = [e for e in eps if e["out_of_bounds"]]
    ran = [e for e in eps if not e["out_of_bounds"]]
    assert oob and ran, "the test needs both kinds of action"
    assert links[0].executed == [e["result"]["device_episode_id"] for e in ran]
    for e in oob:
        assert e["integrals"] is None and "telemetry" not in e
        assert (
            e["reward"] == pytest.approx(-(70.0 + 4.0 * e["degrees_out"]))
            and e["punishment"] == e["reward"]
        )
        assert action.check(Trajectory.from_dict(e)).out_of_bounds
    for e in ran:
        assert e["reward"] == pytest.approx(
            -5.0 * AMPS_PER_COUNT * e["integrals"]["abs_u_counts_s"]
        )
        assert (run / e["telemetry"]).is_file() and e["timing"]["device_s"] > 0
    session = json.loads((run / "versions.json").read_text())["sessions"][0]
    assert session["rig"] == "fake://rig" and session["hello"]["device_kind"] == "BOARD"
    assert links[0].closed


SIL_KILL = """
from flaplab.experiments import load_experiment

from flaplab.action import ActionSpace, AxisSpec

BASE = load_experiment("energy_sil")
EXPERIMENT = BASE.replace(
    name="sil_kill",
    # smaller than table 5.2's limits, so that most actions run on the SIL
    action=ActionSpace(
        q1=AxisSpec(3, 40.0, 0.0, 180.0), q2=AxisSpec(2, 20.0, 20.0, 90.0), frequency_hz=1.0
    ),
    episodes=60,
    checkpoint_every=7,
).with_optimiser("random")  # the run loop and the rig are under test here, not the optimiser
"""


@pytest.mark.slow
def test_a_sil_run_killed_mid_run_resumes_with_every_episode_exactly_once(tmp_path):

    from host_helpers import train_and_kill  # noqa: PLC0415 (heavy; loaded only when used)

    exp_file = tmp_path / "sil_kill.py"
    exp_file.write_text(SIL_KILL)
    d = tmp_path / "run"
    killed_at = train_and_kill(d, exp_file, "--rig", "sil", after_episodes=20)
    jsonl = d / "episodes.jsonl"
    assert 20 <= killed_at < 60

    resume_run(d, progress=False, log=lambda m: None)
    eps = [json.loads(l) for l in jsonl.read_text().splitlines()]
    assert [e["episode"] for e in eps] == list(range(60))
    assert json.loads((d / "state.json").read_text())["completed"] is True
    sessions = json.loads((d / "versions.json").read_text())["sessions"]
    assert [s["first_episode"] for s in sessions] == [0, sessions[1]["first_episode"]]
    assert killed_at <= sessions[1]["first_episode"] <= killed_at + 1
    assert all(s["hello"]["device_kind"] == "SIL" for s in sessions)
    ran = [e for e in eps if e["result"]]
    assert len(ran) > 30 and all(e["result"]["status"] == "COMPLETE" or e["fault"] for e in ran)
    # each session's SIL (restarted for every episode, SPEC 8.3) kept its ids rising, never
    # repeating; the resumed session's is a new SIL
    for lo, hi in ((0, sessions[1]["first_episode"]), (sessions[1]["first_episode"], 60)):
        ids = [e["result"]["device_episode_id"] for e in ran if lo <= e["episode"] < hi]
        assert ids == sorted(set(ids))


def test_over_a_link_that_drops_and_corrupts_bytes_every_episode_runs_exactly_once():

    # At 0.4 % bad bytes a 158-byte LOAD frame is lost about half the time, and three lost in a
    # row would trip the device's 500 ms watchdog: the safe
    # outcome, but not what this test is about. A 2 s watchdog lets it count episodes.
    exp = EXP.replace(
        controller=dataclasses.replace(load_experiment("energy_sil").controller, watchdog_ms=2000)
    )
    rig = RigSession.open("sil://?seed=5&noise=1&drop=0.002&corrupt=0.002", exp)
    try:
        traj = Trajectory(1.0, [0.0, 0.0, math.radians(40)], [0.0, 0.0, 0.2])
        eps = [rig.run_episode(traj, exp.episode_timing) for _ in range(12)]
        c = rig.link.counters
        assert c.crc_errors + c.framing_errors > 0 and c.retries > 0  # the faults did happen
        assert [e.episode_id for e in eps] == list(range(1, 13))
        assert all(e.status == "COMPLETE" and e.sample_count == 6500 for e in eps)
        status = rig.link.request(P.GetStatus())
        assert status.last_result_episode_id == 12 and status.faults == 0
    finally:
        rig.close()


def test_a_device_that_restarts_mid_run_is_a_clear_error_not_a_silent_default_config():
    # the real SIL, reset (power cycle) during the second episode: its config is gone
    rig = RigSession.open(
        "sil://?seed=2&reset_at=4.0",
        EXP.replace(controller=load_experiment("energy_sil").controller),
    )
    try:
        traj = Trajectory(1.0, [0.0, 0.0, 0.3])
        first = rig.run_episode(traj)
        assert first.status == "COMPLETE"
        with pytest.raises(RigError, match="restarted .*during episode 2.*nothing was recorded"):
            rig.run_episode(traj)
    finally:
        rig.close()
