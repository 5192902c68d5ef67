"""The host's optimisers against the ask/tell contract of flaplab.optim.base."""

import math
import pickle

import numpy as np
import pytest

from flaplab.action import ActionSpace, AxisSpec
from flaplab.optim import REGISTRY
from flaplab.rewards import SquareWave

SW = SquareWave()
SPACE = ActionSpace(q1=AxisSpec(5, 85.0, 85.0), frequency_hz=1 / SW.period_s)


def objective(z):
    return SW.reward(SPACE.to_trajectory(z))


def small_ac(**kw):
    cfg_cls, _ = REGISTRY["ac"]
    base = dict(critic_layers=(32, 32), batch_size=16, buffer_size=40, warmup_episodes=10)
    base.update(kw)
    return cfg_cls(**base)


def make(name, config=None, seed=0, budget=60, dim=SPACE.dim):
    cfg_cls, opt_cls = REGISTRY[name]
    return opt_cls(config if config is not None else cfg_cls(), dim=dim, seed=seed, budget=budget)


def drive(opt, n):
    asks = []
    for _ in range(n):
        z = opt.ask()
        asks.append(z)
        opt.tell(z, objective(z))
    return np.array(asks)


def test_registry_names_the_host_optimisers_with_their_typed_configs():
    assert {"random", "ac"} <= set(REGISTRY)
    for name in ("random", "ac"):
        cfg_cls, opt_cls = REGISTRY[name]
        assert cfg_cls.name == name and callable(opt_cls)


@pytest.mark.slow
@pytest.mark.parametrize("name, config", [("random", None), ("ac", small_ac())])
def test_asks_are_inside_the_box_and_deterministic_for_a_seed(name, config):
    a = drive(make(name, config, seed=4), 30)
    b = drive(make(name, config, seed=4), 30)
    c = drive(make(name, config, seed=5), 30)
    assert np.all(np.abs(a) <= 1.0)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize(
    "name, config, split", [("random", None, 7), ("ac", small_ac(), 5), ("ac", small_ac(), 23)]
)
def test_state_dict_round_trip_continues_exactly(name, config, split):

    whole = make(name, config, seed=1)
    ref = drive(whole, 40)
    first = make(name, config, seed=1)
    drive(first, split)
    first.ask()  # an outstanding ask survives the checkpoint too
    state = pickle.loads(pickle.dumps(first.state_dict()))
    second = make(name, config, seed=1)
    second.load_state_dict(state)
    rest = drive(second, 40 - split)
    assert np.array_equal(rest, ref[split:])
    assert np.array_equal(second.recommend(), whole.recommend())


def test_plain_random_search_recommends_its_best_draw():
    cfg_cls, _ = REGISTRY["random"]
    opt = make("random", cfg_cls(reevaluate_every=0))
    asks = drive(opt, 25)
    rewards = [objective(z) for z in asks]
    assert len({tuple(z) for z in asks}) == 25  # every action a new point
    assert np.array_equal(opt.recommend(), asks[int(np.argmax(rewards))])


def test_random_search_reevaluates_its_incumbent_and_a_lucky_draw_loses_the_recommendation():
    opt = make("random")  # every 10th action re-runs the incumbent
    true: dict[
        tuple, float
    ] = {}  # each point's worth; point 3 is lucky once (+30 on its first run)
    asks = []
    for k in range(30):
        z = opt.ask()
        asks.append(z)
        key = tuple(z)
        first = key not in true
        if first:
            true[key] = -20.0 if k == 3 else -1.0 - 0.01 * k
        opt.tell(z, true[key] + (30.0 if first and k == 3 else 0.0))
    lucky, best_fresh = asks[3], asks[0]
    assert np.array_equal(asks[9], lucky)  # re-run: its mean falls to -5
    assert np.array_equal(asks[19], best_fresh)  # the next incumbent is re-run in turn
    assert np.array_equal(opt.recommend(), best_fresh)  # best mean over >= 2 runs
    assert len(true) == 27  # 30 actions: 27 new points, 3 re-evaluations


def test_actor_critic_noise_decays_linearly_to_zero_at_the_last_episode():
    opt = make("ac", small_ac(warmup_episodes=10, noise_scalar=0.3), budget=61)
    assert math.isnan(opt.noise_level(9))  # warm-up: uniform random actions, no noise schedule
    assert opt.noise_level(10) == pytest.approx(0.3)
    assert opt.noise_level(35) == pytest.approx(0.15)
    assert opt.noise_level(60) == 0.0


def test_actor_critic_after_warm_up_asks_the_actor_plus_bounded_noise():
    opt = make("ac", small_ac(warmup_episodes=10, noise_scalar=0.3), budget=50)
    drive(opt, 10)
    mu = opt.recommend()
    z = opt.ask()
    sigma = opt.noise_level()
    assert np.all(np.abs(z - np.clip(mu, -1, 1)) <= sigma + 1e-12)


def test_actor_output_is_tanh_bounded_and_moves_up_the_critic():
    opt = make("ac", small_ac(warmup_episodes=0, batch_size=64, buffer_size=200), budget=200)
    start = objective(opt.recommend())
    drive(opt, 150)
    assert np.all(np.abs(opt.recommend()) < 1.0)
    assert objective(opt.recommend()) > start


@pytest.mark.slow
def test_actor_critic_on_the_square_wave_improves_on_its_own_random_warm_up():
    # the report's table 5.1 settings (networks, rates, batch, buffer, noise), shortened: 60 random
    # episodes, then 120 of the actor-critic
    cfg_cls, _ = REGISTRY["ac"]
    cfg = cfg_cls(
        critic_layers=(300, 500, 300),
        critic_lr=1e-2,
        actor_lr=5e-3,
        batch_size=512,
        buffer_size=1500,
        warmup_episodes=60,
        noise_scalar=0.3,
    )
    opt = make("ac", cfg, seed=0, budget=180)
    rewards = np.array([objective(z) for z in drive(opt, 180)])
    best_warm = rewards[:60].max()
    assert objective(opt.recommend()) > best_warm
    assert np.median(rewards[-50:]) > best_warm
    assert objective(opt.recommend()) > 3 * SW.optimum_reward(
        5
    )  # error energy within 3x the optimum's
