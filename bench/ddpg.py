"""Chapter 4's DDPG speed and where its time goes (make bench): ddpg_steps_per_s and its limit.

    .venv/bin/python bench/ddpg.py [--steps 1000] [--repeats 2] [--out build/bench.json]

Keys: ddpg_steps_per_s, ddpg_limit_steps_per_s, ddpg_bench_detail.

ddpg_steps_per_s: flaplab.rl's DDPG (table 4.1 settings, one torch thread, the pendulum env, the
`end` punishment) learning for --steps steps after its warm-up, per CPU second of this process
(what one dedicated core gives when others load the machine).

Where the time goes, per step, CPU time, each measured alone in a tight loop:
  env_us        FlapPendulumEnv.step with random torques (resets included)
  networks_us   the table-4.1 networks' own work of one DDPG step, in plain torch with SB3's
                shapes: the actor's forward for the action (batch 1), the target actor and target
                critic forward on a batch of 64, the critic's forward, backward and Adam step,
                the actor's loss through the critic, backward and Adam step, and the two soft
                target updates (tau 0.001)
  other_us      the rest of a learning step: SB3's per-step work (replay buffer, noise, action
                scaling, callbacks, logging) = 1e6 / ddpg_steps_per_s - env_us - networks_us
ddpg_limit_steps_per_s = 1e6 / networks_us: the rate if nothing but the networks cost anything.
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
from flaplab.rl.ddpg import DDPGConfig, make_agent
from flaplab.rl.env import FlapPendulumEnv

ROOT = Path(__file__).resolve().parents[1]


def bench_learn(steps: int, seed: int) -> float:
    """CPU seconds per learning step of the real agent (after a warm-up of one batch + 200)."""
    config = DDPGConfig(seed=seed, total_steps=steps)
    agent = make_agent(config, FlapPendulumEnv(config.env))
    warm = config.learning_starts + 200
    agent.learn(total_timesteps=warm, log_interval=10**9)
    t0 = time.process_time()
    agent.learn(total_timesteps=steps, reset_num_timesteps=False, log_interval=10**9)
    return (time.process_time() - t0) / steps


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


def bench_networks(steps: int, seed: int) -> float:
    """CPU seconds of the networks' own work of one DDPG step (see the module docstring)."""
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
    opt_a = th.optim.Adam(actor.parameters(), lr=config.actor_learning_rate)
    opt_c = th.optim.Adam(critic.parameters(), lr=config.critic_learning_rate)
    pairs = [(actor, actor_t), (critic, critic_t)]
    obs1 = th.randn(1, obs_dim)
    o, a = th.randn(batch, obs_dim), th.rand(batch, 1) * 2 - 1
    r, o2, d = th.randn(batch, 1), th.randn(batch, obs_dim), th.zeros(batch, 1)

    def step() -> None:
        with th.no_grad():
            actor(obs1)
            q_next = critic_t(th.cat([o2, actor_t(o2)], dim=1))
            target = r + (1 - d) * gamma * q_next
        loss_c = nn.functional.mse_loss(critic(th.cat([o, a], dim=1)), target)
        opt_c.zero_grad()
        loss_c.backward()
        opt_c.step()
        loss_a = -critic(th.cat([o, actor(o)], dim=1)).mean()
        opt_a.zero_grad()
        loss_a.backward()
        opt_a.step()
        with th.no_grad():
            for net, tgt in pairs:
                for p, pt in zip(net.parameters(), tgt.parameters(), strict=True):
                    pt.mul_(1 - tau).add_(p, alpha=tau)

    for _ in range(50):
        step()
    t0 = time.process_time()
    for _ in range(steps):
        step()
    return (time.process_time() - t0) / steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=2, help="runs of each part; the best counts")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "bench.json")
    args = ap.parse_args(argv)
    th.set_num_threads(1)
    load0 = os.getloadavg()[0]
    learn_s = min(bench_learn(args.steps, args.seed) for _ in range(args.repeats))
    env_s = min(bench_env(5 * args.steps, args.seed) for _ in range(args.repeats))
    net_s = min(bench_networks(args.steps, args.seed) for _ in range(args.repeats))
    load1 = os.getloadavg()[0]
    out = {
        "ddpg_steps_per_s": round(1.0 / learn_s, 1),
        "ddpg_limit_steps_per_s": round(1.0 / net_s, 1),
        "ddpg_bench_detail": {
            "step_us": round(learn_s * 1e6, 1),
            "env_us": round(env_s * 1e6, 1),
            "networks_us": round(net_s * 1e6, 1),
            "other_us": round((learn_s - env_s - net_s) * 1e6, 1),
            "steps": args.steps,
            "repeats": args.repeats,
            "torch_threads": th.get_num_threads(),
            "load_average_1min": [round(load0, 2), round(load1, 2)],
            "cpus": os.cpu_count(),
        },
    }
    merge_json(args.out, out)
    d = out["ddpg_bench_detail"]
    print(
        f"ddpg_steps_per_s {out['ddpg_steps_per_s']}  (CPU, one thread: {d['step_us']} us a step = "
        f"env {d['env_us']} + networks {d['networks_us']} + SB3 and the rest {d['other_us']})"
    )
    print(
        f"ddpg_limit_steps_per_s {out['ddpg_limit_steps_per_s']}  (the table-4.1 networks' own "
        f"passes alone; load average {load0:.2f} -> {load1:.2f} on {os.cpu_count()} cores)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
