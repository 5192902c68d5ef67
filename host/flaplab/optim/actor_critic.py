"""The report's actor-critic for Fourier coefficients (chapter 5.2.2, Algorithm 1), in torch.

    critic  Q(a | theta_Q): an MLP from the action to the reward (no state: one action is one
            whole episode), hidden layers `critic_layers` with ReLU, trained by Adam on the MSE
            between its prediction and the observed rewards of a random batch from the replay
            buffer -- the reward is the target itself, no Bellman backup.
    actor   mu(s | theta_mu): "a single layer neural network with a constant input" s = 1,
            followed by a tanh output layer: mu = tanh(W * 1 + b) in [-1, 1]^dim. flaplab.action
            multiplies by the coefficient limits (eq. 5.5). Trained by Adam along
            grad_a Q(a)|_{a = mu} * grad_theta mu (eq. 5.7).
    loop    episode e < warmup_episodes: a uniformly random action (the report's "number of
            random policies"). After: a = clip(mu + N, -1, 1), with N uniform in
            [-sigma_e, sigma_e]^dim, sigma_e = noise_scalar * (output limit = 1 in z units) *
            (1 - (e - warmup) / (budget - 1 - warmup)): decaying linearly to 0 at the last
            episode. Every tell stores (a, r) in a FIFO replay buffer of `buffer_size` and makes
            `updates_per_episode` critic and actor steps (Algorithm 1: one each), during the
            warm-up too (it exists to train the critic).

Choices where the report is silent (documented, configurable):
  - noise distribution: uniform, because the report speaks of "maximum noise values of 0.8 times
    the maximum parameter values"; `noise_distribution="gaussian"` uses it as the std instead.
  - the critic sees the normalised action z (= a / limits), a fixed rescaling of a that keeps
    every input in [-1, 1]; the final critic layer is initialised U(-3e-3, 3e-3) as in DDPG [22],
    the hidden layers with torch's default (fan-in uniform).
  - a batch is drawn without replacement; with fewer stored episodes than the batch size, the
    whole buffer is the batch.
  - torch runs with `threads` intra-op threads (1 by default: bit-exact replay on resume, and
    a 2-core machine shared with the rig loop).

Seeded: torch initialisation from a private torch.Generator, sampling from a numpy Generator;
state_dict holds networks, both Adam states, the buffer and both RNG states, so a restored
optimiser asks exactly what the uninterrupted one would have.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from ..errors import FlaplabError
from .base import Optimiser, OptimiserConfig


@dataclass(frozen=True)
class ActorCriticConfig(OptimiserConfig):
    """Defaults are table 5.2's (energy minimisation); experiments set their table's values."""

    name: ClassVar[str] = "ac"
    critic_layers: tuple[int, ...] = (400, 300, 300)
    critic_lr: float = 1e-2
    actor_lr: float = 5e-3
    batch_size: int = 1000
    buffer_size: int = 5000
    warmup_episodes: int = 500
    noise_scalar: float = 0.3
    noise_distribution: str = "uniform"  # or "gaussian" (noise_scalar is then the std)
    updates_per_episode: int = 1
    threads: int = 1

    def __post_init__(self):
        if self.noise_distribution not in ("uniform", "gaussian"):
            raise FlaplabError(
                f"noise_distribution must be uniform or gaussian, got {self.noise_distribution!r}"
            )
        if self.batch_size < 1 or self.buffer_size < 1 or self.warmup_episodes < 0:
            raise FlaplabError("batch_size and buffer_size must be >= 1, warmup_episodes >= 0")
        if not all(int(n) > 0 for n in self.critic_layers):
            raise FlaplabError("critic layer sizes must be > 0")


class _Critic(nn.Module):
    def __init__(self, dim: int, layers: tuple[int, ...], gen: torch.Generator):
        super().__init__()
        sizes = [dim, *layers]
        mods: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:], strict=False):
            lin = nn.Linear(a, b, dtype=torch.float32)
            bound = 1.0 / np.sqrt(a)
            with torch.no_grad():
                lin.weight.uniform_(-bound, bound, generator=gen)
                lin.bias.uniform_(-bound, bound, generator=gen)
            mods += [lin, nn.ReLU()]
        out = nn.Linear(sizes[-1], 1, dtype=torch.float32)
        with torch.no_grad():
            out.weight.uniform_(-3e-3, 3e-3, generator=gen)
            out.bias.uniform_(-3e-3, 3e-3, generator=gen)
        mods.append(out)
        self.net = nn.Sequential(*mods)

    def forward(self, a: torch.Tensor) -> torch.Tensor:
        return self.net(a).squeeze(-1)


class _Actor(nn.Module):
    """One linear layer on the constant input 1, then tanh: mu = tanh(W + b)."""

    def __init__(self, dim: int, gen: torch.Generator):
        super().__init__()
        self.lin = nn.Linear(1, dim, dtype=torch.float32)
        with torch.no_grad():
            self.lin.weight.uniform_(-1.0, 1.0, generator=gen)
            self.lin.bias.uniform_(-1.0, 1.0, generator=gen)
        self.register_buffer("one", torch.ones(1, dtype=torch.float32))

    def forward(self) -> torch.Tensor:
        return torch.tanh(self.lin(self.one))


class ActorCritic(Optimiser):
    def __init__(self, config: ActorCriticConfig, dim: int, seed: int, budget: int):
        super().__init__(config, dim, seed, budget)
        self.cfg = config
        if config.threads > 0:
            torch.set_num_threads(config.threads)
        gen = torch.Generator().manual_seed(self.seed)
        self.critic = _Critic(self.dim, tuple(int(n) for n in config.critic_layers), gen)
        self.actor = _Actor(self.dim, gen)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=config.critic_lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr)
        self._rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0xAC]))
        self._buf_a = np.zeros((config.buffer_size, self.dim), dtype=np.float32)
        self._buf_r = np.zeros(config.buffer_size, dtype=np.float32)
        self._stored = 0  # total ever stored; slot = stored % buffer_size
        self.episode = 0  # tells so far
        self._pending: np.ndarray | None = None
        self.last_critic_loss = float("nan")
        self.last_actor_q = float("nan")

    # ---- schedule
    def noise_level(self, episode: int | None = None) -> float:
        """sigma_e in z units: noise_scalar decaying linearly to 0 at the last episode."""
        e = self.episode if episode is None else episode
        span = self.budget - 1 - self.cfg.warmup_episodes
        if e < self.cfg.warmup_episodes:
            return float("nan")
        if span <= 0:
            return 0.0
        return self.cfg.noise_scalar * max(0.0, 1.0 - (e - self.cfg.warmup_episodes) / span)

    def in_warmup(self) -> bool:
        return self.episode < self.cfg.warmup_episodes

    # ---- ask / tell
    def mu(self) -> np.ndarray:
        with torch.no_grad():
            return self.actor().double().numpy().copy()

    def ask(self) -> np.ndarray:
        if self._pending is None:
            if self.in_warmup():
                z = self._rng.uniform(-1.0, 1.0, size=self.dim)
            else:
                sigma = self.noise_level()
                if self.cfg.noise_distribution == "uniform":
                    noise = (
                        self._rng.uniform(-sigma, sigma, size=self.dim)
                        if sigma > 0
                        else np.zeros(self.dim)
                    )
                else:
                    noise = (
                        self._rng.normal(0.0, sigma, size=self.dim)
                        if sigma > 0
                        else np.zeros(self.dim)
                    )
                z = np.clip(self.mu() + noise, -1.0, 1.0)
            self._pending = z
        return self._pending.copy()

    def tell(self, z: np.ndarray, reward: float) -> None:
        z = np.asarray(z, dtype=np.float64)
        if z.shape != (self.dim,) or not np.isfinite(reward):
            raise FlaplabError(f"tell needs an action of shape ({self.dim},) and a finite reward")
        slot = self._stored % self.cfg.buffer_size
        self._buf_a[slot] = z
        self._buf_r[slot] = reward
        self._stored += 1
        for _ in range(self.cfg.updates_per_episode):
            self._update()
        self.episode += 1
        self._pending = None

    def _update(self) -> None:
        n = min(self._stored, self.cfg.buffer_size)
        if n <= self.cfg.batch_size:
            idx = np.arange(n)
        else:
            idx = np.sort(self._rng.choice(n, size=self.cfg.batch_size, replace=False))
        a = torch.from_numpy(self._buf_a[idx])
        r = torch.from_numpy(self._buf_r[idx])
        # critic: the observed reward is the target (no bootstrapping)
        self.critic_opt.zero_grad(set_to_none=True)
        loss = torch.mean((self.critic(a) - r) ** 2)
        loss.backward()
        self.critic_opt.step()
        # actor: ascend Q at a = mu (eq. 5.7); only the actor's parameters step
        self.actor_opt.zero_grad(set_to_none=True)
        q = self.critic(self.actor().unsqueeze(0))[0]
        (-q).backward()
        self.actor_opt.step()
        self.critic.zero_grad(set_to_none=True)
        self.last_critic_loss = float(loss.detach())
        self.last_actor_q = float(q.detach())

    def recommend(self) -> np.ndarray:
        """The actor's parameters: mu = tanh(W + b)."""
        return self.mu()

    def predict(self, z: np.ndarray) -> np.ndarray:
        """The critic's reward estimate for actions z (shape (dim,) or (n, dim))."""
        with torch.no_grad():
            t = torch.as_tensor(np.atleast_2d(z), dtype=torch.float32)
            return self.critic(t).double().numpy()

    # ---- state
    def state_dict(self) -> dict[str, Any]:
        n = min(self._stored, self.cfg.buffer_size)
        return {
            "critic": {k: v.clone() for k, v in self.critic.state_dict().items()},
            "actor": {k: v.clone() for k, v in self.actor.state_dict().items()},
            "critic_opt": _clone(self.critic_opt.state_dict()),
            "actor_opt": _clone(self.actor_opt.state_dict()),
            "rng": self._rng.bit_generator.state,
            "buf_a": self._buf_a[:n].copy(),
            "buf_r": self._buf_r[:n].copy(),
            "stored": self._stored,
            "episode": self.episode,
            "pending": None if self._pending is None else self._pending.copy(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.critic.load_state_dict(state["critic"])
        self.actor.load_state_dict(state["actor"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self._rng.bit_generator.state = state["rng"]
        n = len(state["buf_r"])
        self._buf_a[:] = 0
        self._buf_r[:] = 0
        self._buf_a[:n] = state["buf_a"]
        self._buf_r[:n] = state["buf_r"]
        self._stored = int(state["stored"])
        self.episode = int(state["episode"])
        self._pending = (
            None if state["pending"] is None else np.asarray(state["pending"], dtype=np.float64)
        )


def _clone(obj):
    if isinstance(obj, torch.Tensor):
        return obj.detach().clone()
    if isinstance(obj, dict):
        return {k: _clone(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_clone(v) for v in obj]
    return obj
