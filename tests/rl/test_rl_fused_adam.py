"""FusedAdam: torch's foreach Adam and SB3's soft target update in one pass, bit for bit."""

import copy
import dataclasses

import pytest
import torch as th

from flaplab.rl.ddpg import DDPGConfig, make_agent
from flaplab.rl.env import FlapPendulumEnv
from flaplab.rl.fused_adam import FusedAdam, matches_torch

#: the table-4.1 networks' tensors: actor (obs 2) and critic (obs 2 + action 1), 400 -> 300 -> 1
ACTOR = (400 * 2, 400, 300 * 400, 300, 300, 1)
CRITIC = (400 * 3, 400, 300 * 400, 300, 300, 1)
#: tails of torch's 16-element vector loops and of the kernel's 512-element chunks
ODD = (1, 5, 15, 16, 17, 33, 511, 512, 513, 1025, 4099)


@pytest.mark.parametrize(
    "numels,lr,tau",
    [(ACTOR, 1e-4, 0.001), (CRITIC, 1e-3, 0.001), (ODD, 1e-3, 0.001), (ODD, 3e-2, 0.05)],
)
def test_the_kernel_is_torchs_foreach_adam_and_soft_update_bit_for_bit(numels, lr, tau):
    assert matches_torch(numels, lr, (0.9, 0.999), 1e-8, tau, steps=40, seed=11)


@pytest.mark.parametrize("start_step", [10.0, 999.0, 12_345.0, 99_999.0, 2.0**24])
def test_bit_for_bit_at_late_steps_too(start_step):
    # the bias corrections of step 1e5 (a full chapter-4 run) and beyond
    assert matches_torch(ODD + (300 * 400,), 1e-3, (0.9, 0.999), 1e-8, 0.001, 5, 3, start_step)


def test_other_betas_and_eps_too():
    assert matches_torch(ODD, 1e-3, (0.8, 0.99), 1e-6, 0.01, steps=20, seed=5)


def _pair(shapes, seed=0, **kwargs):
    gen = th.Generator().manual_seed(seed)
    init = [th.randn(s, generator=gen) for s in shapes]
    a = [p.clone().requires_grad_(True) for p in init]
    b = [p.clone().requires_grad_(True) for p in init]
    return a, b, th.optim.Adam(a, foreach=True, **kwargs), FusedAdam(b, **kwargs), gen


def _grads(a, b, gen):
    for x, y in zip(a, b, strict=True):
        g = th.randn(x.shape, generator=gen)
        x.grad, y.grad = g.clone(), g.clone()


def _same(xs, ys):
    return all(
        th.equal(x.detach().view(th.int32), y.detach().view(th.int32))
        for x, y in zip(xs, ys, strict=True)
    )


def test_the_agents_optimisers_run_the_kernel():
    config = dataclasses.replace(DDPGConfig(seed=3), learning_starts=64)
    agent = make_agent(config, FlapPendulumEnv(config.env))
    agent.learn(64 + 3)
    assert isinstance(agent.actor.optimizer, FusedAdam)
    assert agent.actor.optimizer.fused_status() == "fused"
    assert agent.critic.optimizer.fused_status() == "fused"


@pytest.mark.parametrize(
    "kwargs,why",
    [
        ({"amsgrad": True}, "setting"),
        ({"maximize": True}, "setting"),
        ({"weight_decay": 0.01}, "weight decay"),
        ({"betas": (0.4, 0.999)}, "beta1"),
    ],
)
def test_what_the_kernel_does_not_do_is_torchs_adam(kwargs, why):
    a, b, ref, ours, gen = _pair([(7, 3), (5,)], lr=1e-3, **kwargs)
    for _ in range(4):
        _grads(a, b, gen)
        ref.step()
        ours.step()
    assert why in ours.fused_status()
    assert _same(a, b)


def test_foreach_none_is_torchs_own_choice_not_the_kernel():
    a, b, ref, ours, gen = _pair([(7, 3)], lr=1e-3)
    ours.param_groups[0]["foreach"] = None
    _grads(a, b, gen)
    ours.step()
    assert "foreach" in ours.fused_status()


def test_a_parameter_without_a_gradient_is_left_to_torch():
    a, b, ref, ours, gen = _pair([(7, 3), (5,)], lr=1e-3)
    for k in range(4):
        _grads(a, b, gen)
        if k == 2:
            a[1].grad = b[1].grad = None
        ref.step()
        ours.step()
    assert _same(a, b) and _same(
        [ref.state[p]["exp_avg_sq"] for p in a], [ours.state[p]["exp_avg_sq"] for p in b]
    )


def test_a_loaded_state_is_stepped_from_where_it_was():
    a, b, ref, ours, gen = _pair([(300, 400), (300,)], lr=1e-3)
    for _ in range(3):
        _grads(a, b, gen)
        ref.step()
        ours.step()
    saved = copy.deepcopy(ref.state_dict())
    _grads(a, b, gen)
    ref.step()
    ours.step()  # moves on, then is put back to the saved state (new tensors)
    with th.no_grad():
        for x, y in zip(a, b, strict=True):
            y.copy_(x)
    ref2 = th.optim.Adam(a, lr=1e-3, foreach=True)
    ref2.load_state_dict(copy.deepcopy(saved))
    ours.load_state_dict(copy.deepcopy(saved))
    for _ in range(3):
        _grads(a, b, gen)
        ref2.step()
        ours.step()
    assert ours.fused_status() == "fused"
    assert _same(a, b) and _same(
        [ref2.state[p]["exp_avg"] for p in a], [ours.state[p]["exp_avg"] for p in b]
    )


def test_targets_must_match_the_parameters():
    a, b, ref, ours, gen = _pair([(7, 3), (5,)], lr=1e-3)
    _grads(a, b, gen)
    before = [p.detach().clone() for p in b]
    with pytest.raises(ValueError):
        ours.step_and_update_targets([th.zeros(7, 3)], 0.01)
    assert _same(before, b) and not ours.state
