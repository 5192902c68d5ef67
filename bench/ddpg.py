"""Chapter 4's DDPG speed and where its time goes (make bench): ddpg_steps_per_s and its limit.

    .venv/bin/python bench/ddpg.py [--steps 1000] [--repeats 2] [--out build/bench.json]

Keys: ddpg_steps_per_s, ddpg_limit_steps_per_s, ddpg_bench_detail. Every figure is CPU time of
this process (time.process_time: what one dedicated core gives when others load the machine),
one torch thread, the best of --repeats runs.

ddpg_steps_per_s: flaplab.rl's DDPG (table 4.1 settings, the pendulum env, the `end`
punishment; train_freq 1, gradient_steps 1: one update per environment step) learning for
--steps steps after its warm-up, per CPU second.

Where a learning step's time goes (ddpg_bench_detail.step_parts_us, measured inside the same
runs by timing the agent's own calls): env (the VecEnv step: FlapPendulumEnv, Monitor,
LeanDummyVecEnv), act (policy.predict: the actor's forward for the action and its conversions),
sample (the replay buffer's minibatch of 64), update (the rest of train(): target, critic and
actor passes, both Adam steps, the soft target updates, the learning-rate bookkeeping), other
(what is left: SB3's per-step work in collect_rollouts, the OU noise, storing the transition,
callbacks and logging).

ddpg_limit_steps_per_s = 1e6 / networks_us, the rate if nothing but the networks' own work of a
DDPG step cost anything: in plain torch with SB3's shapes and the agent's own optimiser
(ADAM_CLASS, ADAM_KWARGS: FusedAdam, torch's foreach Adam in one pass per tensor with the soft
target update folded in), the actor's forward for the action (batch 1), the target actor and
target critic forward on a batch of 64, the critic's forward, backward and Adam step with its
soft target update (tau 0.001), the actor's loss through the critic (only the gradient with
respect to the action flows back through it), backward and Adam step with its soft target
update; the layers called as the agent calls them (flaplab.rl.ddpg.run: F.linear, relu, tanh)
and the gradients cleared as zero_grad() does. Its parts are in
ddpg_bench_detail.networks_parts_us (critic_adam and actor_adam include the soft updates);
ddpg_bench_detail.adam says which Adam ran (FusedAdam.fused_status: "fused", or why it was
torch's foreach Adam).
Only this script's keys in bench.json are updated.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch as th
from torch import nn

from benchjson import merge_json
from flaplab.rl.ddpg import ADAM_CLASS, ADAM_KWARGS, DDPGConfig, make_agent, run
from flaplab.rl.env import FlapPendulumEnv

ROOT = Path(__file__).resolve().parents[1]


def bench_learn(steps: int, seed: int) -> tuple[float, dict[str, float], str]:
    """CPU seconds per learning step of the real agent (after a warm-up of one batch + 200), and
    the CPU seconds per step of its parts (see the module docstring)."""
    config = DDPGConfig(seed=seed, total_steps=steps)
    agent = make_agent(config, FlapPendulumEnv(config.env))
    warm = config.learning_starts + 200
    agent.learn(total_timesteps=warm, log_interval=10**9)
    spent = {"env": 0.0, "act": 0.0, "sample": 0.0, "train": 0.0}

    def timed(obj, name: str, part: str) -> None:
        fn = getattr(obj, name)

        def wrapper(*a, **k):
            t0 = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                spent[part] += time.process_time() - t0

        setattr(obj, name, wrapper)

    timed(agent.env, "step", "env")
    timed(agent.policy, "predict", "act")
    timed(agent.replay_buffer, "sample", "sample")
    timed(agent, "train", "train")
    t0 = time.process_time()
    agent.learn(total_timesteps=steps, reset_num_timesteps=False, log_interval=10**9)
    total = time.process_time() - t0
    parts = {
        "env": spent["env"],
        "act": spent["act"],
        "sample": spent["sample"],
        "update": spent["train"] - spent["sample"],
    }
    parts["other"] = total - sum(parts.values())
    status = {agent.actor.optimizer.fused_status(), agent.critic.optimizer.fused_status()}
    return total / steps, {k: v / steps for k, v in parts.items()}, " / ".join(sorted(status))


def bench_env(steps: int, seed: int) -> float:
    env = FlapPendulumEnv()
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    torques = rng.uniform(-20.0, 20.0, (steps, 1)).astype(np.float32)
    t0 = time.process_time()
    for a in torques:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return (time.process_time() - t0) / steps


def mlp(n_in: int, layers: tuple[int, ...], out_tanh: bool) -> nn.Sequential:
    mods: list[nn.Module] = []
    for n in layers:
        mods += [nn.Linear(n_in, n), nn.ReLU()]
        n_in = n
    mods.append(nn.Linear(n_in, 1))
    if out_tanh:
        mods.append(nn.Tanh())
    return nn.Sequential(*mods)


def bench_networks(steps: int, seed: int) -> tuple[float, dict[str, float], str]:
    """CPU seconds of the networks' own work of one DDPG step (see the module docstring), of its
    parts, and which Adam ran."""
    config = DDPGConfig()
    th.manual_seed(seed)
    obs_dim, batch, tau, gamma = 2, config.batch_size, config.tau, config.gamma
    actor, critic = (
        mlp(obs_dim, config.actor_layers, True),
        mlp(obs_dim + 1, config.critic_layers, False),
    )
    actor_t, critic_t = (
        mlp(obs_dim, config.actor_layers, True),
        mlp(obs_dim + 1, config.critic_layers, False),
    )
    actor_t.load_state_dict(actor.state_dict())
    critic_t.load_state_dict(critic.state_dict())
    opt_a = ADAM_CLASS(actor.parameters(), lr=config.actor_learning_rate, **ADAM_KWARGS)
    opt_c = ADAM_CLASS(critic.parameters(), lr=config.critic_learning_rate, **ADAM_KWARGS)
    critic_params, actor_params = list(critic.parameters()), list(actor.parameters())
    actor_targets, critic_targets = list(actor_t.parameters()), list(critic_t.parameters())
    obs1 = th.randn(1, obs_dim)
    o, a = th.randn(batch, obs_dim), th.rand(batch, 1) * 2 - 1
    r, o2, d = th.randn(batch, 1), th.randn(batch, obs_dim), th.zeros(batch, 1)
    names = ("act", "targets", "critic_pass", "critic_adam", "actor_pass", "actor_adam")
    spent = dict.fromkeys(names, 0.0)
    clock = time.process_time

    def step() -> None:
        t0 = clock()
        with th.no_grad():
            run(actor, obs1)
        t1 = clock()
        with th.no_grad():
            q_next = run(critic_t, th.cat([o2, run(actor_t, o2)], dim=1))
            target = r + (1 - d) * gamma * q_next
        t2 = clock()
        loss_c = nn.functional.mse_loss(run(critic, th.cat([o, a], dim=1)), target)
        for p in critic_params:  # zero_grad()
            p.grad = None
        loss_c.backward()
        t3 = clock()
        opt_c.step_and_update_targets(critic_targets, tau)
        t4 = clock()
        for p in critic_params:
            p.requires_grad_(False)
        loss_a = -run(critic, th.cat([o, run(actor, o)], dim=1)).mean()
        for p in actor_params:  # zero_grad()
            p.grad = None
        loss_a.backward()
        for p in critic_params:
            p.requires_grad_(True)
        t5 = clock()
        opt_a.step_and_update_targets(actor_targets, tau)
        t6 = clock()
        dts = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5)
        for name, dt in zip(names, dts, strict=True):
            spent[name] += dt

    for _ in range(50):
        step()
    for name in names:
        spent[name] = 0.0
    t0 = clock()
    for _ in range(steps):
        step()
    total = clock() - t0
    status = {opt_a.fused_status(), opt_c.fused_status()}
    return total / steps, {k: v / steps for k, v in spent.items()}, " / ".join(sorted(status))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=2, help="runs of each part; the best counts")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "bench.json")
    args = ap.parse_args(argv)
    th.set_num_threads(1)
    load0 = os.getloadavg()[0]
    learn_s, learn_parts, adam_agent = min(
        (bench_learn(args.steps, args.seed) for _ in range(args.repeats)), key=lambda x: x[0]
    )
    env_s = min(bench_env(5 * args.steps, args.seed) for _ in range(args.repeats))
    net_s, net_parts, adam = min(
        (bench_networks(args.steps, args.seed) for _ in range(args.repeats)), key=lambda x: x[0]
    )
    load1 = os.getloadavg()[0]
    us = lambda d: {k: round(v * 1e6, 1) for k, v in d.items()}  # noqa: E731
    out = {
        "ddpg_steps_per_s": round(1.0 / learn_s, 1),
        "ddpg_limit_steps_per_s": round(1.0 / net_s, 1),
        "ddpg_bench_detail": {
            "step_us": round(learn_s * 1e6, 1),
            "step_parts_us": us(learn_parts),
            "networks_us": round(net_s * 1e6, 1),
            "networks_parts_us": us(net_parts),
            "step_over_networks": round(learn_s / net_s, 3),
            "env_alone_us": round(env_s * 1e6, 1),
            "adam": adam,
            "adam_agent": adam_agent,
            "steps": args.steps,
            "repeats": args.repeats,
            "clock": "process_time (CPU)",
            "torch_threads": th.get_num_threads(),
            "load_average_1min": [round(load0, 2), round(load1, 2)],
            "cpus": os.cpu_count(),
        },
    }
    merge_json(args.out, out)
    d = out["ddpg_bench_detail"]
    parts = ", ".join(f"{k} {v}" for k, v in d["step_parts_us"].items())
    nparts = ", ".join(f"{k} {v}" for k, v in d["networks_parts_us"].items())
    print(
        f"ddpg_steps_per_s {out['ddpg_steps_per_s']}  (CPU, one thread: {d['step_us']} us a step "
        f"= {parts}; {d['step_over_networks']}x the networks alone; Adam: {adam_agent})"
    )
    print(
        f"ddpg_limit_steps_per_s {out['ddpg_limit_steps_per_s']}  (the table-4.1 networks' own "
        f"passes alone, {d['networks_us']} us = {nparts}; Adam: {adam}, with the soft target "
        f"updates; load average {load0:.2f} -> "
        f"{load1:.2f} on {os.cpu_count()} cores)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
