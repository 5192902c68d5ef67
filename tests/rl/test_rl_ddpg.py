"""DDPG at table 4.1: separate learning rates, the noise in N·m, seeding, the config."""

import dataclasses
import json

import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback

from flaplab.rl.ddpg import (
    DDPGConfig,
    LeanDummyVecEnv,
    SplitRateDDPG,
    make_agent,
    ou_noise,
)
from flaplab.rl.env import FlapPendulumConfig, FlapPendulumEnv


def lr(optimizer):
    rates = {g["lr"] for g in optimizer.param_groups}
    assert len(rates) == 1
    return rates.pop()


def agent(config=DDPGConfig()):
    return make_agent(config, FlapPendulumEnv(config.env))


def test_actor_and_critic_have_their_own_learning_rates_before_during_and_after_training(tmp_path):
    config = dataclasses.replace(DDPGConfig(), learning_starts=10)
    model = agent(config)
    assert lr(model.actor.optimizer) == 1e-4 and lr(model.critic.optimizer) == 1e-3
    model.learn(40)  # 30 updates, each of which re-applies the rates
    assert model._n_updates > 0
    assert lr(model.actor.optimizer) == 1e-4 and lr(model.critic.optimizer) == 1e-3
    model.save(tmp_path / "m.zip")
    loaded = SplitRateDDPG.load(tmp_path / "m.zip", device="cpu")
    assert lr(loaded.actor.optimizer) == 1e-4 and lr(loaded.critic.optimizer) == 1e-3


def test_each_network_is_stepped_by_its_own_rate():
    # one update with Adam: the first step moves every parameter by about lr (Adam's first step
    # is lr * sign(grad)), so the largest change of each network is its learning rate
    config = dataclasses.replace(DDPGConfig(), learning_starts=64)
    model = agent(config)
    model.learn(64)
    actor0 = [p.detach().clone() for p in model.actor.parameters()]
    critic0 = [p.detach().clone() for p in model.critic.parameters()]
    model.train(gradient_steps=1, batch_size=64)
    da = max(
        (p - q).abs().max().item() for p, q in zip(model.actor.parameters(), actor0, strict=False)
    )
    dc = max(
        (p - q).abs().max().item() for p, q in zip(model.critic.parameters(), critic0, strict=False)
    )
    assert da == pytest.approx(1e-4, rel=1e-2)
    assert dc == pytest.approx(1e-3, rel=1e-2)


def test_the_networks_are_400_300():
    model = agent()
    sizes = lambda net: [m.out_features for m in net if hasattr(m, "out_features")]
    assert sizes(model.actor.mu) == [400, 300, 1]
    assert sizes(model.critic.qf0) == [400, 300, 1]
    assert model.gamma == 0.99 and model.batch_size == 64 and model.tau == 0.001


def reference_ou_nm(n, theta=0.15, sigma=0.2, scale=3.0, dt=1.0):
    """Table 4.1's noise written in N·m, drawing numpy's global normal stream as SB3 does."""
    x = 0.0
    out = []
    for _ in range(n):
        x = x + theta * (0.0 - x) * dt + sigma * np.sqrt(dt) * np.random.normal(size=1)[0]
        out.append(scale * x)
    return np.array(out)


def test_the_executed_torque_is_the_policy_torque_plus_the_table_noise_in_nm():
    model = agent()
    obs = np.zeros((1, 2), dtype=np.float32)
    model._last_obs = obs
    policy_nm = model.predict(obs, deterministic=True)[0][0, 0]
    np.random.seed(1234)
    executed = []
    for _ in range(300):
        action, _ = model._sample_action(
            learning_starts=0, action_noise=model.action_noise, n_envs=1
        )
        executed.append(action[0, 0])
    np.random.seed(1234)
    expected = reference_ou_nm(300)
    assert np.max(np.abs(expected)) < 15  # no clipping at the 20 N·m limit in this stretch
    assert np.allclose(np.array(executed) - policy_nm, expected, atol=2e-5)


def test_the_noise_in_the_normalised_space_is_the_nm_noise_over_20():
    noise = ou_noise(DDPGConfig())
    np.random.seed(5)
    normalised = np.array([noise()[0] for _ in range(200)])
    np.random.seed(5)
    assert np.allclose(normalised * 20.0, reference_ou_nm(200), atol=1e-5)
    # and it follows a different torque limit
    half = ou_noise(
        dataclasses.replace(
            DDPGConfig(),
            env=FlapPendulumConfig(
                pendulum=dataclasses.replace(FlapPendulumConfig().pendulum, torque_limit_nm=10.0)
            ),
        )
    )
    np.random.seed(5)
    normalised = np.array([half()[0] for _ in range(200)])
    np.random.seed(5)
    assert np.allclose(normalised * 10.0, reference_ou_nm(200), atol=1e-5)


class ActionLog(BaseCallback):
    def __init__(self):
        super().__init__()
        self.actions = []

    def _on_step(self):
        self.actions.append(np.array(self.locals["actions"]).copy())
        return True


def first_actions(seed, steps):
    config = dataclasses.replace(DDPGConfig(seed=seed, env=FlapPendulumConfig(punishment="step")))
    log = ActionLog()
    agent(config).learn(steps, callback=log)
    return np.concatenate(log.actions)


@pytest.mark.slow
def test_same_seed_gives_the_same_first_1000_actions_of_a_learning_agent():
    a = first_actions(21, 1000)
    b = first_actions(21, 1000)
    assert a.shape == (1000, 1)
    assert np.array_equal(a, b)
    assert not np.array_equal(a[:100], first_actions(22, 100))


@pytest.mark.parametrize(
    "field,value",
    [
        ("actor_learning_rate", 0.0),
        ("critic_learning_rate", float("nan")),
        ("batch_size", 0),
        ("total_steps", 0),
        ("tau", 0.0),
        ("gamma", 1.5),
        ("actor_layers", ()),
        ("seed", -1),
        ("noise_sigma", -0.2),
    ],
)
def test_invalid_ddpg_settings_are_refused(field, value):
    with pytest.raises(ValueError):
        DDPGConfig(**{field: value})


def test_a_run_is_named_by_its_punishment_and_seed():
    assert (
        DDPGConfig(seed=3, env=FlapPendulumConfig(punishment="step")).run_name == "ddpg-step-seed3"
    )
    assert DDPGConfig(run_name="mine").run_name == "mine"


def test_the_config_round_trips_through_json():

    from flaplab.rl.run import config_from_json, config_to_json  # noqa: PLC0415 (heavy; loaded only when used)

    config = DDPGConfig(seed=7, env=FlapPendulumConfig(punishment="step"))
    assert config_from_json(json.loads(json.dumps(config_to_json(config)))) == config


def _state(model) -> list:
    """Every learnt tensor of a DDPG agent: networks, targets and both optimisers' moments."""
    nets = (model.actor, model.critic, model.actor_target, model.critic_target)
    out = [p.detach().clone() for net in nets for p in net.parameters()]
    for opt in (model.actor.optimizer, model.critic.optimizer):
        for st in opt.state.values():
            out += [st["exp_avg"].clone(), st["exp_avg_sq"].clone()]
    return out


def test_the_fast_update_learns_exactly_what_sb3s_own_ddpg_learns():
    import types  # noqa: PLC0415

    import torch as th  # noqa: PLC0415
    from stable_baselines3.common.buffers import ReplayBuffer  # noqa: PLC0415
    from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: PLC0415
    from stable_baselines3.td3 import TD3  # noqa: PLC0415
    from stable_baselines3.td3.policies import TD3Policy  # noqa: PLC0415

    # short episodes: the comparison runs through episode ends (terminal observations, resets)
    short = FlapPendulumConfig(episode_min_s=0.2, episode_max_s=0.6)
    config = dataclasses.replace(DDPGConfig(seed=5, env=short), learning_starts=64)
    ours, ref = agent(config), agent(config)
    ref.train = types.MethodType(TD3.train, ref)  # SB3's update, as it ships
    ref.policy.set_training_mode = types.MethodType(TD3Policy.set_training_mode, ref.policy)
    ref.policy.predict = types.MethodType(TD3Policy.predict, ref.policy)
    ref.replay_buffer._get_samples = types.MethodType(ReplayBuffer._get_samples, ref.replay_buffer)
    ref.env.step_wait = types.MethodType(DummyVecEnv.step_wait, ref.env)
    for opt in (ref.actor.optimizer, ref.critic.optimizer):  # SB3's default: the for-loop Adam
        opt.param_groups[0]["foreach"] = None
    assert all(o.param_groups[0]["foreach"] for o in (ours.actor.optimizer, ours.critic.optimizer))
    assert ours.lean_update() and isinstance(ours.env, LeanDummyVecEnv)
    got = []
    for model in (ours, ref):
        np.random.seed(9)  # the OU noise draws from numpy's global stream
        model.learn(64 + 25)  # 25 updates
        assert model._n_updates == 25
        assert len(model.ep_info_buffer) >= 3
        got.append(_state(model))
    a, b = got
    assert len(a) == len(b) and all(th.equal(x, y) for x, y in zip(a, b, strict=True))
    assert all(p.requires_grad for p in ours.critic.parameters())
    ours.policy.set_training_mode(False)
    assert not any(m.training for m in [*ours.actor.modules(), *ours.critic.modules()])
    ours.policy.set_training_mode(True)
    assert all(m.training for m in [*ours.actor.modules(), *ours.critic.modules()])
