"""Faults of the link are never the action's: a WATCHDOG or a lost reply is recovered and the same
trajectory runs again (never scored); a link too bad to use, or episodes that keep faulting the
same way, stop the run with one clear line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from host_fake_device import FakeLink

from flaplab.action import ActionSpace, AxisSpec
from flaplab.errors import FlaplabError
from flaplab.experiments import ControllerSettings, load_experiment
from flaplab.optim.random_search import RandomSearchConfig
from flaplab.session import RigSession, id_above_stale
from flaplab.train import SAME_FAULT_LIMIT, RigEvaluator, start_run

EXP = load_experiment("energy_sil").replace(
    controller=ControllerSettings(blend_s=0.25, telemetry_decimation=650),
    # small limits: every action of this space is in bounds, so every one reaches the device
    action=ActionSpace(
        q1=AxisSpec(2, 20.0, 0.0, 180.0), q2=AxisSpec(1, 10.0, 10.0, 90.0), frequency_hz=1.0
    ),
    optimiser="random",
    optimiser_config=RandomSearchConfig(),
)
Z = np.zeros(EXP.action.dim)
WATCHDOG = 1  # fault bit


def evaluator(link: FakeLink, exp=EXP) -> RigEvaluator:
    return RigEvaluator(exp, RigSession.attach(link, exp))


def test_a_watchdog_that_ends_an_episode_is_rerun_and_scored_like_the_fault_free_episode():
    clean = evaluator(FakeLink())(Z)
    link = FakeLink()
    link.fault_in[1] = WATCHDOG  # host frames lost: the device's watchdog ends episode 1
    out = evaluator(link)(Z)
    first, again = link.executed  # the same trajectory again, under a new id
    assert again > first
    assert out.reward == clean.reward and out.record["integrals"] == clean.record["integrals"]
    assert out.record["punishment"] is None and "fault" not in out.record
    assert out.record["recovery"] == {"retries": 0, "reruns": 1}
    assert clean.record["recovery"] == {"retries": 0, "reruns": 0}


def test_a_watchdog_latched_while_the_device_holds_between_episodes_is_cleared_not_scored():
    link = FakeLink()
    link.watchdog_in_hold_after.add(1)  # the host thought too long after episode 1
    ev = evaluator(link)
    first, second = ev(Z), ev(Z)
    assert first.reward == second.reward  # the same action, the same score: nothing punished
    assert link.faults == 0 and len(link.executed) == 2
    assert second.record["recovery"]["reruns"] == 1
    assert ev.rig.cleared_link_faults == 1


@pytest.mark.parametrize("fault_bit", [2, 3])  # POSITION_LIMIT, TRACKING_LIMIT: the motion's
def test_a_fault_of_the_motion_is_scored_as_the_experiment_says(fault_bit):
    link = FakeLink()
    link.fault_in[1] = fault_bit
    out = evaluator(link)(Z)
    assert link.executed == [1]  # not run again
    assert out.reward == EXP.punishment.reward(0.0) and out.record["fault"]


def test_a_link_too_bad_to_use_stops_with_one_clear_line_and_nothing_scored():
    link = FakeLink()
    ev = evaluator(link)
    link.dead = True
    with pytest.raises(FlaplabError, match="too bad to use") as info:
        ev(Z)
    assert "\n" not in str(info.value)


def test_episodes_that_keep_faulting_the_same_way_stop_the_run_never_exit_with_punishments(
    monkeypatch, tmp_path
):
    links = []

    def fake_open(cls, url, experiment=None, clear_faults=False, options=None):
        links.append(FakeLink(name=url))
        links[-1].fault_in.update({i: 3 for i in range(1, 2 * SAME_FAULT_LIMIT)})  # always
        return RigSession.attach(links[-1], experiment, clear_faults)

    monkeypatch.setattr(RigSession, "open", classmethod(fake_open))
    with pytest.raises(FlaplabError, match=f"{SAME_FAULT_LIMIT} episodes in a row .*TRACKING"):
        start_run(
            EXP.replace(episodes=SAME_FAULT_LIMIT + 20),
            rig="fake://",
            run_dir=tmp_path / "r",
            progress=False,
        )
    lines = (tmp_path / "r" / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == SAME_FAULT_LIMIT - 1  # the last one is not recorded: resume reruns it
    assert all(json.loads(line)["fault"] == ["TRACKING_LIMIT"] for line in lines)


@pytest.mark.parametrize(
    "highest", [0, 5, 2**24 - 1, 2**24, 2**24 + 1, 2**24 + 3, 2**31 + 77, 2**32 - 2]
)
def test_the_id_after_episode_stale_is_above_the_devices_even_where_f32_is_inexact(highest):
    nxt = id_above_stale(float(np.float32(highest)))  # what NACK detail_value carries
    assert highest < nxt <= highest + 2 * max(1, int(np.spacing(np.float32(highest)))) + 1
