"""How the twin optimiser chooses its rig episodes, on toy objectives (no SIL): the twin is a
callable, the rig is the twin plus a known residual."""

from __future__ import annotations

import numpy as np
import pytest

from flaplab.errors import FlaplabError
from flaplab.twin import TwinAssisted, TwinConfig

DIM = 3
OPTIMUM = np.array([0.3, -0.2, 0.1])


def twin_reward(z: np.ndarray) -> float:
    return float(10.0 - 20.0 * np.sum((z - OPTIMUM) ** 2))


class ToyTwin:
    """Stands in for TwinRunner: records every call (index, z, purpose)."""

    def __init__(self):
        self.calls: list[tuple[int, np.ndarray, str]] = []

    def __call__(self, index: int, z: np.ndarray, purpose: str) -> float:
        assert index == len(self.calls)  # asked in order, as TwinRunner needs
        self.calls.append((index, np.array(z), purpose))
        return twin_reward(np.asarray(z))

    def sync(self) -> None:
        """TwinRunner makes its records durable here; nothing to do for a toy."""


def run(rig, episodes: int, seed: int = 0, **config):
    cfg = TwinConfig(
        twin_init_episodes=config.pop("twin_init_episodes", 150),
        twin_round_episodes=config.pop("twin_round_episodes", 12),
        max_rounds=config.pop("max_rounds", 1),
        **config,
    )
    opt = TwinAssisted(cfg, dim=DIM, seed=seed, budget=episodes)
    twin = ToyTwin()
    opt.attach(twin)
    asked, rewards = [], []
    for _ in range(episodes):
        z = opt.ask()
        r = rig(z)
        opt.tell(z, r)
        asked.append(z)
        rewards.append(r)
    return opt, twin, np.array(asked), np.array(rewards)


@pytest.fixture(scope="module")
def five():
    """Five rig episodes on a rig that is the twin minus a tilt (the residual GP fits twice)."""
    return run(lambda z: twin_reward(z) - 2.0 * z[0], episodes=5, seed=5)


def test_the_rig_never_runs_the_same_action_twice(five):
    _, _, asked, _ = five
    for i in range(len(asked)):
        for j in range(i):
            assert np.abs(asked[i] - asked[j]).max() > 0.0


def test_every_rig_action_is_a_twin_evaluated_point(five):
    _, twin, asked, _ = five
    points = np.array([c[1] for c in twin.calls])
    for z in asked:
        assert np.min(np.abs(points - z).max(axis=1)) == 0.0


def test_with_an_exact_twin_the_first_rig_episode_is_the_twin_optimum():
    opt, twin, asked, rewards = run(twin_reward, episodes=1)
    twin_best = max(twin_reward(c[1]) for c in twin.calls)
    assert rewards[0] == pytest.approx(twin_best)
    assert rewards[0] > 9.9  # the twin's search found the toy optimum (10)


def test_a_constant_offset_between_twin_and_rig_leaves_the_choice_unchanged():
    _, _, a, _ = run(twin_reward, episodes=2)
    _, _, b, _ = run(lambda z: twin_reward(z) - 3.0, episodes=2)
    assert np.array_equal(a, b)


def test_a_seed_gives_one_sequence_of_rig_actions(five):
    _, _, a, _ = five
    _, _, b, _ = run(lambda z: twin_reward(z) - 2.0 * z[0], episodes=5, seed=5)
    assert np.array_equal(a, b)


def test_the_first_twin_search_ends_once_it_stops_improving():
    """The energy's case: the best is the centre itself, which the search looks at first."""

    class CentreTwin(ToyTwin):
        def __call__(self, index, z, purpose):
            super().__call__(index, z, purpose)
            return float(-np.sum(np.asarray(z) ** 2))

    # patience 60: 3 starts to their first stall, then the best one's restart: about 4 x 60
    for patience, most in [(60, 300), (0, 2000)]:
        cfg = TwinConfig(twin_init_episodes=2000, twin_patience=patience, max_rounds=1)
        opt = TwinAssisted(cfg, dim=DIM, seed=1, budget=1)
        twin = CentreTwin()
        opt.attach(twin)
        z = opt.ask()
        assert np.array_equal(z, np.zeros(DIM))
        assert len(twin.calls) <= most and (patience or len(twin.calls) == 2000)


def test_a_stall_restarts_the_first_search_once_and_a_fruitless_restart_ends_it():
    """twin_stall_restarts: a stall (patience episodes without a better value) restarts the
    search with the full step; the search ends at a stall no restart got past."""

    class CentreTwin(ToyTwin):
        def __call__(self, index, z, purpose):
            super().__call__(index, z, purpose)
            return float(-np.sum(np.asarray(z) ** 2))

    counts = {}
    for restarts in (0, 1, 2):
        cfg = TwinConfig(
            twin_init_episodes=2000, twin_patience=60, twin_stall_restarts=restarts, max_rounds=1
        )
        opt = TwinAssisted(cfg, dim=DIM, seed=1, budget=1)
        twin = CentreTwin()
        opt.attach(twin)
        assert np.array_equal(opt.ask(), np.zeros(DIM))  # the centre: nothing beats it
        counts[restarts] = len(twin.calls)
    # every restart on top is one more patience window (and at most a generation more)
    for restarts in (1, 2):
        assert 60 <= counts[restarts] - counts[restarts - 1] <= 60 + 12


def test_a_restored_optimiser_asks_what_the_original_asks():
    """Its state carries the residual GP's warm start, so a run resumed from a checkpoint (no
    replay before it) goes on exactly as the uninterrupted run."""

    class Indexed(ToyTwin):  # a restored optimiser continues the twin's numbering
        def __init__(self, first: int = 0):
            super().__init__()
            self.first = first

        def __call__(self, index, z, purpose):
            assert index == self.first + len(self.calls)
            self.calls.append((index, np.array(z), purpose))
            return twin_reward(np.asarray(z))

    def rig(z):
        return twin_reward(z) - 2.0 * z[0]

    cfg = TwinConfig(twin_init_episodes=150, twin_round_episodes=12, max_rounds=1)
    whole = TwinAssisted(cfg, dim=DIM, seed=2, budget=6)
    whole.attach(Indexed())
    asked = []
    for e in range(6):
        z = whole.ask()
        whole.tell(z, rig(z))
        asked.append(z)
        if e == 3:
            state = whole.state_dict()
    assert state["hyper"] is not None  # the GP was fitted (from the third rig episode on)
    restored = TwinAssisted(cfg, dim=DIM, seed=2, budget=6)
    restored.load_state_dict(state)
    restored.attach(Indexed(first=state["twin_calls"]))
    for e in range(4, 6):
        z = restored.ask()
        assert np.array_equal(z, asked[e])
        restored.tell(z, rig(z))


@pytest.mark.parametrize(
    "field, value",
    [
        ("candidates", 0),
        ("twin_init_episodes", 0),
        ("twin_patience", -1),
        ("twin_noise", -1.0),
        ("refit_every", -1),
        ("twin_stall_restarts", -1),
        ("gp_fit_maxiter", 0),
        ("gp_fresh_fit_every", -1),
    ],
)
def test_a_bad_twin_setting_is_one_clear_error(field, value):
    with pytest.raises(FlaplabError, match=field):
        TwinConfig(**{field: value})
