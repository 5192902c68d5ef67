"""`flaplab/FlapPendulum-v0`: the Gymnasium contract, its spec, seeding and bad input."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flaplab.rl
from flaplab.rl.env import FlapPendulumConfig, FlapPendulumEnv
from flaplab_sim.pendulum import PendulumParams, simulate


def test_the_env_is_registered_on_import_of_flaplab_rl():
    env = gym.make(flaplab.rl.ENV_ID, punishment="step")
    assert isinstance(env.unwrapped, FlapPendulumEnv)
    assert env.unwrapped.config.punishment == "step"


@pytest.mark.parametrize("punishment", ["end", "step"])
def test_the_env_passes_gymnasiums_env_checker(punishment):
    with warnings.catch_warnings():
        # the action is a torque in N·m by spec; SB3 normalises it to [-1, 1] itself
        warnings.filterwarnings("ignore", message=".*symmetric and normalized space.*")
        check_env(FlapPendulumEnv(punishment=punishment), skip_render_check=True)


def test_spaces_are_angle_and_velocity_in_and_torque_within_the_motor_limit_out():
    env = FlapPendulumEnv()
    assert env.observation_space.shape == (2,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (1,) and env.action_space.dtype == np.float32
    assert env.action_space.low[0] == -20.0 and env.action_space.high[0] == 20.0


def run(env, actions, seed):
    """Step through `actions`, resetting (unseeded) at the end of each episode."""
    obs, _ = env.reset(seed=seed)
    out = []
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array([a], dtype=np.float32))
        out.append((obs.copy(), r, term, trunc))
        if trunc:
            obs, _ = env.reset()
    return out


def test_same_seed_gives_the_same_first_1000_steps():
    actions = np.random.default_rng(3).uniform(-20, 20, 1000)
    a = run(FlapPendulumEnv(punishment="step"), actions, seed=11)
    b = run(FlapPendulumEnv(punishment="step"), actions, seed=11)
    assert sum(t for *_, t in a) >= 2  # several episodes inside the 1000 steps
    for (oa, ra, ta, ua), (ob, rb, tb, ub) in zip(a, b, strict=False):
        assert np.array_equal(oa, ob) and ra == rb and ta == tb and ua == ub


def test_episode_lengths_are_drawn_from_1_to_10_s_by_the_seed():
    env = FlapPendulumEnv()
    lengths = [env.reset(seed=s)[1]["episode_steps"] for s in range(400)]
    assert min(lengths) >= 50 and max(lengths) <= 500
    assert min(lengths) < 70 and max(lengths) > 480  # spans the range
    assert len(set(lengths)) > 200
    again = [env.reset(seed=s)[1]["episode_steps"] for s in range(400)]
    assert lengths == again


def test_an_episode_is_truncated_at_its_drawn_length_and_never_terminated():
    env = FlapPendulumEnv()
    _, info = env.reset(seed=5)
    for i in range(info["episode_steps"]):
        _, _, terminated, truncated, step_info = env.step(np.array([20.0], dtype=np.float32))
        assert not terminated
        assert truncated == (i == info["episode_steps"] - 1)
    assert step_info["flap_episode"]["length"] == info["episode_steps"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([0.0], dtype=np.float32))


def test_the_env_follows_the_pendulum_model():
    env = FlapPendulumEnv()
    env.reset(seed=0)
    torques = np.random.default_rng(1).uniform(-20, 20, 40)
    expected = simulate(PendulumParams(), 0.0, 0.0, torques, 0.02, 20)
    for k, tau in enumerate(torques):
        obs, *_ = env.step(np.array([tau], dtype=np.float32))
        assert np.allclose(obs, expected[k + 1].astype(np.float32), rtol=1e-6, atol=1e-6)


def test_actions_beyond_the_limit_are_saturated_at_20_nm():
    env = FlapPendulumEnv()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([35.0]))
    assert info["torque_nm"] == 20.0
    other = FlapPendulumEnv()
    other.reset(seed=0)
    assert np.array_equal(env._obs(), other.step(np.array([20.0]))[0])


@pytest.mark.parametrize("bad", [np.array([np.nan]), np.array([np.inf]), np.array([1.0, 2.0])])
def test_a_bad_action_is_refused_and_changes_nothing(bad):
    env, ref = FlapPendulumEnv(), FlapPendulumEnv()
    for e in (env, ref):
        e.reset(seed=0)
        e.step(np.array([5.0]))
    with pytest.raises(ValueError):
        env.step(bad)
    a = env.step(np.array([5.0]))
    b = ref.step(np.array([5.0]))
    assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]


def test_at_rest_the_end_punishment_is_the_missed_distance_at_the_last_step_only():
    env = FlapPendulumEnv(punishment="end")
    _, info = env.reset(seed=2)
    rewards = [env.step(np.zeros(1, np.float32))[1] for _ in range(info["episode_steps"])]
    assert rewards[:-1] == [0.0] * (len(rewards) - 1)
    assert rewards[-1] == pytest.approx(-0.2)


def test_at_rest_the_step_punishment_is_paid_every_step():
    env = FlapPendulumEnv(punishment="step")
    _, info = env.reset(seed=2)
    rewards = [env.step(np.zeros(1, np.float32))[1] for _ in range(info["episode_steps"])]
    assert rewards == pytest.approx([-0.01 * 0.2] * info["episode_steps"])


def test_spinning_over_the_top_costs_ten_per_step_beyond_half_a_rotation():
    env = FlapPendulumEnv(punishment="end")
    _, info = env.reset(seed=9)
    n = info["episode_steps"]
    qs, rewards, flags = [], [], []
    for _ in range(n):
        obs, r, _, _, step_info = env.step(np.array([20.0], np.float32))
        qs.append(float(obs[0]))
        rewards.append(r)
        flags.append(step_info["out_of_bounds"])
    beyond = [abs(q) > math.pi for q in qs]
    assert any(beyond) and flags == beyond
    # full torque spins it one way: no flap, so out of bounds is all there is (the end punishment
    # is -(0.1 - min q) = -0.1 at the last step: -0.1 was never reached)
    for r, out in zip(rewards[:-1], beyond[:-1], strict=False):
        assert r == (-10.0 if out else 0.0)
    assert rewards[-1] == pytest.approx(-10.0 - 0.1)


def test_the_episode_summary_adds_up_the_step_rewards():
    env = FlapPendulumEnv(punishment="step")
    _, info = env.reset(seed=4)
    t = np.arange(info["episode_steps"]) * 0.02
    total = 0.0
    for x in t:  # pump at the natural frequency: swings grow, flaps complete
        _, r, _, trunc, step_info = env.step(np.array([4.0 * math.cos(3.13 * x)], np.float32))
        total += r
    summary = step_info["flap_episode"]
    assert trunc and summary["reward"] == pytest.approx(total)
    assert summary["flaps"] > 0 and summary["flap_reward"] != 0.0
    assert summary["reward"] == pytest.approx(
        summary["flap_reward"] + summary["guiding"] - 10.0 * summary["out_of_bounds_steps"]
    )


@pytest.mark.parametrize(
    "field,value",
    [
        ("punishment", "sometimes"),
        ("control_hz", 0.0),
        ("substeps", 0),
        ("episode_min_s", 20.0),
        ("amplitude_threshold_rad", -0.1),
        ("energy_floor_j", 0.0),
    ],
)
def test_invalid_env_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field.split("_")[0]):
        FlapPendulumConfig(**{field: value})
