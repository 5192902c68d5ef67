"""A rig that never waits (flaplab.train ask_ahead): the next action is asked while an episode
runs and chained behind it on the device; every episode is still recorded once, in order, and a
killed run resumes to the uninterrupted one."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from flaplab.action import ActionSpace, AxisSpec
from flaplab.errors import FlaplabError
from flaplab.experiments import load_experiment
from flaplab.optim import REGISTRY, AskQueue
from flaplab.optim.base import MAX_AHEAD
from flaplab.optim.bo import BOConfig
from flaplab.optim.random_search import RandomSearchConfig
from flaplab.train import RigEvaluator, resume_run, start_run

RATIO = load_experiment("ratio_2")
# small limits (as tests/sim/test_sim_sil_pty_time.py), so that most actions run on the rig
SMALL = load_experiment("energy_sil").replace(
    action=ActionSpace(
        q1=AxisSpec(3, 40.0, 0.0, 180.0), q2=AxisSpec(2, 20.0, 20.0, 90.0), frequency_hz=1.0
    ),
)


def _exp(optimiser: str, config, episodes: int = 24, checkpoint_every: int = 10):
    return SMALL.replace(
        name=f"ahead_{optimiser}",
        optimiser=optimiser,
        optimiser_config=config,
        episodes=episodes,
        checkpoint_every=checkpoint_every,
    )


def _records(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "episodes.jsonl").read_text().splitlines()]


def _drive(opt, f, n: int, depth: int) -> list[np.ndarray]:
    """n episodes through AskQueue, asking up to `depth` ahead whenever allowed."""
    q, asked = AskQueue(opt), []
    for k in range(n):
        z = q.current()
        while q.depth() < depth and k + 1 + q.depth() < n and q.ahead() is not None:
            pass
        asked.append(z.copy())
        q.tell(z, f(z))
    return asked


def _bowl(z: np.ndarray) -> float:
    return -float(np.sum((z - 0.3) ** 2))


@pytest.mark.parametrize(
    "name, config, depth",
    [
        ("random", RandomSearchConfig(), 1),
        ("random", RandomSearchConfig(), 2),
        ("cmaes", REGISTRY["cmaes"][0](), 1),
        ("cmaes", REGISTRY["cmaes"][0](), 2),
    ],
)
def test_cmaes_and_random_search_asked_ahead_ask_exactly_the_serial_actions(name, config, depth):
    _, cls = REGISTRY[name]
    serial = _drive(cls(config, 6, seed=2, budget=60), _bowl, 60, depth=0)
    ahead = _drive(cls(config, 6, seed=2, budget=60), _bowl, 60, depth=depth)
    assert np.array_equal(np.array(serial), np.array(ahead))


def test_bo_asked_ahead_proposes_new_points_inside_the_box_beside_the_pending_ones():
    opt = REGISTRY["bo"][1](BOConfig(n_init=3), 4, seed=1, budget=8)
    asked = _drive(opt, _bowl, 8, depth=2)
    a = np.array(asked)
    assert np.all(np.abs(a) <= 1.0)
    assert len({tuple(r) for r in a}) == len(a), "an ask ahead repeated the pending point"


def test_bo_warmed_up_asks_exactly_what_it_asks_cold():
    cold = _drive(REGISTRY["bo"][1](BOConfig(n_init=3), 4, seed=1, budget=7), _bowl, 7, depth=1)
    warm = REGISTRY["bo"][1](BOConfig(n_init=3), 4, seed=1, budget=7)
    rng = torch.random.get_rng_state()
    np_rng = np.random.get_state()[1].copy()
    warm.warm_up()  # what the run loop runs on a thread at the start of a run asking ahead
    assert torch.equal(torch.random.get_rng_state(), rng)
    assert np.array_equal(np.random.get_state()[1], np_rng)
    assert np.array_equal(np.array(_drive(warm, _bowl, 7, depth=1)), np.array(cold))


def test_an_optimiser_that_cannot_ask_ahead_is_refused_before_anything_is_made(tmp_path):
    exp = RATIO.replace(episodes=4)  # the report's actor-critic
    with pytest.raises(FlaplabError, match="cannot ask ahead"):
        start_run(exp, rig="sil", run_dir=tmp_path / "r", progress=False, ask_ahead=True)
    assert not (tmp_path / "r").exists()


def test_random_search_asked_ahead_on_the_sil_records_every_episode_once_with_the_serial_actions(
    tmp_path,
):
    exp = _exp("random", RandomSearchConfig(reevaluate_every=0), episodes=20)
    serial = start_run(exp, rig="sil", seed=5, run_dir=tmp_path / "s", progress=False)
    ahead = start_run(
        exp, rig="sil", seed=5, run_dir=tmp_path / "a", progress=False, ask_ahead=True
    )
    a, b = _records(serial), _records(ahead)
    assert [r["episode"] for r in b] == list(range(20))
    assert [r["action"] for r in b] == [r["action"] for r in a]
    # asked ahead everywhere but before a checkpoint (episodes 10 and 20) and the last one;
    # more than one only past out-of-bounds actions, which then ask none in their own turn
    ahead = [r["next_asked_ahead"] for r in b]
    assert ahead[9] == ahead[19] == 0
    covered = set()  # episodes asked for by an earlier episode's run of asks past one
    for e, n in enumerate(ahead):
        if n:
            # every ask but the last was out of bounds (and asks none in its own turn); the
            # last is in bounds unless the depth limit or a checkpoint or the end stopped it
            assert all(b[e + k]["out_of_bounds"] and ahead[e + k] == 0 for k in range(1, n))
            last = e + n
            assert not b[last]["out_of_bounds"] or n == MAX_AHEAD or last + 1 in (10, 20)
            covered.update(range(e + 1, last))
        elif e not in (9, 19) and e not in covered:
            raise AssertionError(f"episode {e} asked nothing ahead")
    ran = [r for r in b if r["result"] is not None]
    ids = [(r["episode"] >= 10, r["result"]["device_episode_id"]) for r in ran]
    assert len(set(ids)) == len(ids), "a device episode id ran twice"
    assert any(r["chained"] for r in ran), "no episode was chained behind the one before"
    assert all(r["recovery"]["reruns"] == 0 for r in ran)


@pytest.mark.parametrize(
    "exp",
    [
        _exp("bo", BOConfig(n_init=4), episodes=12, checkpoint_every=6),
        # ratio_2's actions are often out of bounds: asked more than one ahead past them
        RATIO.replace(
            optimiser="random",
            optimiser_config=RandomSearchConfig(),
            episodes=16,
            checkpoint_every=8,
        ),
    ],
    ids=["bo", "random-ratio_2"],
)
def test_a_run_asking_ahead_killed_mid_segment_resumes_to_the_uninterrupted_run(
    tmp_path, monkeypatch, exp
):
    whole = start_run(
        exp, rig="sil", seed=3, run_dir=tmp_path / "whole", progress=False, ask_ahead=True
    )
    finish = RigEvaluator.finish
    calls = {"n": 0}

    def dying(self, prep):
        calls["n"] += 1
        if calls["n"] == 9:  # episode 8: its record is never written
            raise KeyboardInterrupt
        return finish(self, prep)

    monkeypatch.setattr(RigEvaluator, "finish", dying)
    killed = tmp_path / "killed"
    with pytest.raises(KeyboardInterrupt):
        start_run(exp, rig="sil", seed=3, run_dir=killed, progress=False, ask_ahead=True)
    monkeypatch.setattr(RigEvaluator, "finish", finish)
    assert len(_records(killed)) == 8
    resume_run(killed, progress=False, log=lambda m: None)
    keep = ("episode", "action", "reward", "next_asked_ahead", "chained")
    got = [{k: r.get(k) for k in keep} for r in _records(killed)]
    want = [{k: r.get(k) for k in keep} for r in _records(whole)]
    assert got == want
    if exp.optimiser == "random":
        assert any(r["next_asked_ahead"] >= 2 for r in want[:8]), "no ask past one to replay"
    shutil.rmtree(whole)


#: an action of ratio_2 that Bayesian optimisation chose (bench/rig.py, seed 1, episode 4): its
#: trajectory faults TRACKING_LIMIT in SETTLE with the wing swinging 1.8 rad out
AGGRESSIVE = [-0.596931, 0.216106, 0.074899, 0.780922, -0.886236, 0.872928, 0.981011, 0.533953]
AGGRESSIVE += [-0.377624, 0.452007, -0.721339, -0.576453, -0.272452, 0.686873, 0.090222]
AGGRESSIVE += [0.012383, 0.682634, 0.279442]


def test_a_faulted_episode_is_recorded_and_the_next_starts_from_its_soft_stop_on_the_sil():
    """The rig need not wait out a fault's soft stop: its faults are cleared at once (FAULT ->
    STOPPING), and the next episode's START begins its BLEND from the soft stop (SPEC 6.2)."""
    from flaplab import protocol as P  # noqa: PLC0415
    from flaplab.train import open_evaluator  # noqa: PLC0415

    assert RATIO.on_fault == "punish"
    ev = open_evaluator(RATIO, "sil://?seed=1&noise=1", keyed=False)
    try:
        link = ev.rig.link
        sent: list[tuple[str, float, str | None]] = []  # (command, device clock, state replied)
        request = link.request

        def spy(msg):
            reply = request(msg)
            sent.append((msg.NAME, link.clock(), str(getattr(reply, "state", None))))
            return reply

        link.request = spy
        faulted = ev(np.asarray(AGGRESSIVE))
        assert faulted.record["fault"] == ["TRACKING_LIMIT"]
        assert faulted.record["result"]["status"] == "FAULTED"
        assert faulted.reward == RATIO.punishment.fault_reward(
            faulted.record["fault_progress"], faulted.record["fault_degrees_past"]
        )
        t_fault = link.fault_seen_at
        assert sent[-1][0] == "GET_STATUS" and sent[-1][2] == "STOPPING"  # cleared, blending
        mild = np.zeros(len(AGGRESSIVE))
        after = ev(mild)
        assert after.record["result"]["status"] == "COMPLETE"
        starts = [t for name, t, _ in sent if name == "START"]
        assert len(starts) == 2
        blend_s = ev.rig.config.blend_s
        assert t_fault < starts[1] < t_fault + blend_s  # before the soft stop would have ended
        states = [s for name, _, s in sent if name == "GET_STATUS"]
        assert "IDLE" not in states[states.index("STOPPING") :]
        assert link.request(P.GetStatus()).faults == 0
    finally:
        ev.close()
