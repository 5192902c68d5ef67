"""The lean calls of flaplab.rl.ddpg: SB3's MLPs called as their layers' functions."""

import pytest
import torch as th
from torch import nn

from flaplab.rl.ddpg import run
from flaplab.rl.fused_adam import FusedAdam


def mlp():
    th.manual_seed(0)
    return nn.Sequential(
        nn.Linear(3, 40), nn.ReLU(), nn.Linear(40, 30), nn.ReLU(), nn.Linear(30, 1), nn.Tanh()
    )


def test_run_is_the_modules_forward_and_backward_bit_for_bit():
    net, x = mlp(), th.randn(64, 3)
    a = net(x)
    ga = th.autograd.grad(a.sum(), list(net.parameters()))
    b = run(net, x)
    gb = th.autograd.grad(b.sum(), list(net.parameters()))
    assert th.equal(a, b) and all(th.equal(u, v) for u, v in zip(ga, gb, strict=True))


def test_run_honours_hooks_and_changed_layers():
    net, x = mlp(), th.randn(8, 3)
    run(net, x)
    seen = []
    handle = net[2].register_forward_hook(lambda m, i, o: seen.append(o.shape))
    run(net, x)
    assert seen == [th.Size([8, 30])]
    handle.remove()
    net[5] = nn.Sigmoid()  # not a layer run knows: the module's own call
    assert th.equal(run(net, x), net(x)) and (run(net, x) > 0).all()


def test_run_leaves_other_modules_to_themselves():
    class Doubling(nn.Module):
        def forward(self, x):
            return 2 * x

    net = nn.Sequential(nn.Linear(3, 2), Doubling())
    x = th.randn(4, 3)
    assert th.equal(run(net, x), net(x))


def test_the_step_hooks_run_when_the_kernel_could_have_stepped():
    th.optim.Adam([nn.Parameter(th.zeros(1))])  # torch now wraps Adam.step with the hooks too
    p = nn.Parameter(th.randn(40))
    target = [p.detach().clone()]
    opt = FusedAdam([p], lr=1e-3)
    calls = []
    opt.register_step_post_hook(lambda o, a, k: calls.append(1))
    for _ in range(3):
        p.grad = th.randn(40)
        opt.step_and_update_targets(target, 0.5)
    assert calls == [1, 1, 1]
    assert not th.equal(target[0], p.detach()) and target[0].ne(0).any()


@pytest.mark.parametrize("bad", [[], [th.zeros(3), th.zeros(3)]])
def test_step_and_update_needs_one_target_per_parameter(bad):
    p = nn.Parameter(th.randn(3))
    p.grad = th.randn(3)
    with pytest.raises(ValueError):
        FusedAdam([p], lr=1e-3).step_and_update_targets(bad, 0.1)


def test_the_update_plan_follows_a_replaced_optimiser():
    import dataclasses  # noqa: PLC0415

    from flaplab.rl.ddpg import DDPGConfig, make_agent  # noqa: PLC0415
    from flaplab.rl.env import FlapPendulumEnv  # noqa: PLC0415

    config = dataclasses.replace(DDPGConfig(seed=1), learning_starts=64)
    agent = make_agent(config, FlapPendulumEnv(config.env))
    agent.learn(64 + 2)
    _, critic_step, _, _, _, unfolded = agent._plan()
    assert critic_step.func == agent.critic.optimizer.step_and_update_targets and not unfolded
    plain = th.optim.Adam(agent.critic.parameters(), lr=1e-3)
    plain.load_state_dict(agent.critic.optimizer.state_dict())
    agent.critic.optimizer = plain
    _, critic_step, _, _, _, unfolded = agent._plan()
    assert critic_step == plain.step and len(unfolded) == 1  # the critic's soft update, apart
    target = [p.detach().clone() for p in agent.critic_target.parameters()]
    agent.learn(2, reset_num_timesteps=False)
    assert not all(
        th.equal(a, b) for a, b in zip(target, agent.critic_target.parameters(), strict=True)
    )
