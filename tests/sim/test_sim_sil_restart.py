"""SIL_RESTART (SPEC 8.3): a SIL restarted for (episode, attempt) runs what follows exactly as a
SIL opened fresh for that key (`sil://...&episode=E&attempt=A`), whatever it ran before, and
keeps the device's memory (config, episode ids, kept results). A board without it answers
UNSUPPORTED (firmware/test/test_core.cpp)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flaplab  # noqa: F401  (registers sil://)
from flaplab import protocol as P
from flaplab.action import Trajectory
from flaplab.experiments import load_experiment
from flaplab.session import RigSession

EXP = load_experiment("energy_sil")
T = Trajectory(1.0, [0.0, 0.0, math.radians(30)], [0.0, 0.1, 0.2])
OTHER = Trajectory(1.3, [0.0, math.radians(20), 0.0], [0.0, 0.0, 0.1])


def _episode(url: str, before: list[Trajectory], key: tuple[int, int] | None):
    rig = RigSession.open(url, EXP)
    try:
        for traj in before:
            rig.run_episode(traj, EXP.episode_timing)
        if key is not None:
            rig.restart_keyed(*key)
        return rig.run_episode(T, EXP.episode_timing), rig.link.request(P.GetStatus())
    finally:
        rig.close()


@pytest.mark.parametrize("faults", ["", "&drop=0.001"])
def test_a_restarted_sil_runs_the_episode_of_a_sil_opened_fresh_for_its_key(faults):
    url = f"sil://?seed=7&noise=1{faults}"
    fresh, _ = _episode(f"{url}&episode=3&attempt=1", [], None)
    restarted, status = _episode(url, [OTHER, T], (3, 1))
    assert restarted.integrals == fresh.integrals
    assert restarted.max_tracking_error_rad == fresh.max_tracking_error_rad
    if not faults:  # over the lossy link what telemetry survives is the link's
        assert np.array_equal(restarted.telemetry["q1_rad"], fresh.telemetry["q1_rad"])
    assert restarted.episode_id == 3 and status.last_result_episode_id == 3  # ids went on


def test_another_key_is_another_sil():
    a, _ = _episode("sil://?seed=7&noise=1", [], (3, 0))
    b, _ = _episode("sil://?seed=7&noise=1", [], (4, 0))
    assert a.integrals != b.integrals  # the sensor noise of episode 4, not 3's
