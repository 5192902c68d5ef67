"""DDPG for chapter 4: Stable-Baselines3's DDPG at the settings of table 4.1.

Two gaps between SB3 and the report are closed here, not papered over:

Learning rates
    SB3's DDPG takes one ``learning_rate`` for actor and critic (it re-applies it to both Adam
    optimisers before every update). `SplitRateDDPG` adds ``actor_learning_rate``: the critic
    keeps ``learning_rate`` (1e-3), the actor gets ``actor_learning_rate`` (1e-4), at setup and at
    every update. Both are saved with the model and survive ``SplitRateDDPG.load``.
Exploration noise
    The report's noise (table 4.1: theta 0.15, sigma 0.2, scale 3) is an Ornstein-Uhlenbeck
    process per control step, scaled, in the torque's unit:
        x[k+1] = x[k] + theta * (0 - x[k]) * dt + sigma * sqrt(dt) * N(0, 1),   x[0] = 0
        noise_nm[k] = scale * x[k]          (dt = 1 step; reset at the start of every episode)
    i.e. stationary std scale * sigma / sqrt(2 theta - theta^2) = 1.14 N·m, correlation time
    1/theta = 6.7 steps = 0.13 s. SB3 adds its noise to the action *after* rescaling it to
    [-1, 1] (the policy works in the normalised space, torque = 20 N·m * a) and then clips to
    [-1, 1]. The OU process is linear in sigma, so SB3's process with
        sigma_sb3 = scale * sigma / half_range,  half_range = 20 N·m,  same theta and dt
    is exactly noise_nm / 20 in normalised units: sigma_sb3 = 3 * 0.2 / 20 = 0.03
    (`ou_noise`; tests/rl/test_ddpg.py checks the executed torques against a reference process
    written in N·m). Clipping to [-1, 1] is the 20 N·m torque limit.

Networks are SB3's: actor obs -> 400 -> 300 -> tanh action, critic (obs, action) -> 400 -> 300 -> Q,
ReLU. (The DDPG paper feeds the action into the critic's second layer and uses an L2 weight decay
and small uniform final-layer initialisation; table 4.1 does not list those, and SB3 does neither.)
SB3 acts uniformly at random for ``learning_starts`` steps before its first update; we set that
to one minibatch (64), the shortest warm-up that fills a batch (the DDPG paper names none).

Speed (bench/ddpg.py): `SplitRateDDPG.train` is SB3's TD3/DDPG update (policy_delay 1, the
target noise clipped to 0) with the same arithmetic on the same tensors in the same order, without
the work whose results SB3 throws away or that leaves a value as it is: the critic's weight
gradients of the actor's loss (the critic's optimiser clears them before it next steps), the
target noise (drawn, clipped to 0 and added), the min over one critic's Q, SB3's preprocessing
of a float Box observation (``obs.float()``, a flatten: the same tensor) around the actor's and
critic's layers. Adam is torch's foreach implementation (the for-loop one's kernels, in the
same order) as `FusedAdam` runs it (`ADAM_CLASS`, flaplab.rl.fused_adam): each step in one pass
per tensor, bit for bit, with the network's soft target update folded into the same pass (the
critic's right after its step: nothing changes the critic or reads its target before the next
update). The MLPs are called as the torch functions their layers' forwards call (`run`:
F.linear, relu, tanh, without nn.Module's per-call machinery unless a hook is set), gradients
are cleared as zero_grad() clears them, and what an update steps with (parameter lists, steps,
clearing) is kept from one update to the next while the networks and optimisers are the same
(`SplitRateDDPG._plan`). `DDPGPolicy.predict` runs the actor's layers on the VecEnv's float32
batch and SB3's unscale_action; `LeanReplayBuffer` and `LeanDummyVecEnv` are SB3's without
copies of fresh arrays and dicts. `DDPGPolicy` switches train/eval mode by setting the flags
(its networks hold no layer whose behaviour depends on the mode). A seed's run is the same, bit
for bit, as SB3's own DDPG gives (tests/rl/test_rl_ddpg.py compares weights, targets and Adam's
moments against SB3's update, predict, buffer, VecEnv and for-loop Adam; the README has the
figures).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DDPG
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.utils import FloatSchedule, update_learning_rate
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn
from stable_baselines3.td3.policies import TD3Policy
from torch import nn
from torch.nn import functional as F
from torch.nn.modules import module as _module

from .env import FlapPendulumConfig
from .fused_adam import FusedAdam


@dataclass(frozen=True)
class DDPGConfig:
    """Every setting of a chapter 4 run (defaults: table 4.1). One config, one seeded, named run."""

    run_name: str = ""  # "" -> "ddpg-<punishment>-seed<seed>"
    seed: int = 0
    env: FlapPendulumConfig = field(default_factory=FlapPendulumConfig)
    total_steps: int = 100_000
    actor_layers: tuple[int, ...] = (400, 300)
    critic_layers: tuple[int, ...] = (400, 300)
    actor_learning_rate: float = 1e-4
    critic_learning_rate: float = 1e-3
    gamma: float = 0.99
    batch_size: int = 64
    tau: float = 0.001  # target network update rate
    noise_theta: float = 0.15
    noise_sigma: float = 0.2
    noise_scale_nm: float = 3.0  # N·m per unit of the OU process (table 4.1 "scale noise")
    noise_dt_steps: float = 1.0  # OU time step, in control steps
    buffer_size: int = 1_000_000
    learning_starts: int = 64
    checkpoint_every_steps: int = 10_000
    torch_threads: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.env, dict):  # from config.json
            object.__setattr__(self, "env", FlapPendulumConfig(**self.env))
        for name in ("actor_layers", "critic_layers"):
            layers = tuple(getattr(self, name))
            if not layers or any(not isinstance(n, int) or n < 1 for n in layers):
                raise ValueError(f"DDPGConfig.{name} must be positive layer sizes, got {layers!r}")
            object.__setattr__(self, name, layers)
        for name in (
            "total_steps",
            "batch_size",
            "buffer_size",
            "checkpoint_every_steps",
            "torch_threads",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"DDPGConfig.{name} must be an int >= 1, got {value!r}")
        if not (isinstance(self.learning_starts, int) and self.learning_starts >= 0):
            raise ValueError(
                f"DDPGConfig.learning_starts must be an int >= 0, got {self.learning_starts!r}"
            )
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**32):
            raise ValueError(f"DDPGConfig.seed must be an int in [0, 2**32), got {self.seed!r}")
        for name in (
            "actor_learning_rate",
            "critic_learning_rate",
            "noise_theta",
            "noise_dt_steps",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"DDPGConfig.{name} must be finite and > 0, got {value!r}")
        for name in ("noise_sigma", "noise_scale_nm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"DDPGConfig.{name} must be finite and >= 0, got {value!r}")
        if not (0 <= self.gamma <= 1 and 0 < self.tau <= 1):
            raise ValueError(
                f"DDPGConfig needs 0 <= gamma <= 1 and 0 < tau <= 1, got {self.gamma}, {self.tau}"
            )
        if not self.run_name:
            object.__setattr__(self, "run_name", f"ddpg-{self.env.punishment}-seed{self.seed}")


#: the agent's Adam, and the one bench/ddpg.py's limit steps: torch's multi-tensor ("foreach")
#: Adam, each step in one pass per tensor with the soft target update folded in (`FusedAdam`,
#: flaplab.rl.fused_adam: the same bits as torch's foreach Adam, which on the CPU runs the same
#: per-tensor kernels as the default for-loop Adam in the same order; tests/rl/test_rl_ddpg.py).
#: (fused=True is faster too but rounds its step differently, by an ulp, and that is not float
#: noise here: a seed's run learns differently within ~2,000 steps.)
ADAM_CLASS = FusedAdam
ADAM_KWARGS: dict[str, Any] = {"foreach": True}

#: layers whose forward does not depend on train/eval mode (SB3's MLP actor and critic)
_MODE_FREE = (nn.Linear, nn.ReLU, nn.Tanh, nn.Flatten, nn.Identity, nn.Sequential, nn.ModuleList)

#: nn.Module's global hooks (any of them makes `direct` call the modules)
_GLOBAL_HOOKS = (
    _module._global_forward_hooks,
    _module._global_forward_pre_hooks,
    _module._global_backward_hooks,
    _module._global_backward_pre_hooks,
)


#: per agent: what its lean update steps with (SplitRateDDPG._plan) and the objects it was made for
_PLANS: weakref.WeakKeyDictionary[Any, tuple[tuple, tuple, tuple]] = weakref.WeakKeyDictionary()

#: per MLP: its layers when last seen, whether `run` may call them directly, their hook dicts
_DIRECT: weakref.WeakKeyDictionary[nn.Module, tuple[tuple, bool, list]] = (
    weakref.WeakKeyDictionary()
)


def run(seq: nn.Module, x: th.Tensor) -> th.Tensor:
    """``seq(x)`` for an MLP of SB3's (Linear, ReLU and Tanh layers) as the torch functions its
    layers' forwards call, in order (F.linear, torch.relu, torch.tanh: the same kernels and
    autograd graph), without nn.Module's per-call machinery; ``seq(x)`` itself for other layers
    and whenever it or a layer has a hook, or a global module hook is set."""
    mods: tuple[Any, ...] = tuple(seq._modules.values())
    entry = _DIRECT.get(seq)
    if entry is None or entry[0] != mods:
        ok = (
            type(seq) is nn.Sequential
            and all(type(m) in (nn.Linear, nn.ReLU, nn.Tanh) for m in mods)
            and not any(type(m) is nn.ReLU and m.inplace for m in mods)
        )
        hooks = [
            d
            for m in (seq, *mods)
            for d in (
                m._forward_hooks,
                m._forward_pre_hooks,
                m._backward_hooks,
                m._backward_pre_hooks,
            )
        ]
        entry = _DIRECT[seq] = (mods, ok, hooks)
    if not entry[1] or any(entry[2]) or any(_GLOBAL_HOOKS):
        return seq(x)
    for m in mods:
        kind = type(m)
        if kind is nn.Linear:
            x = F.linear(x, m.weight, m.bias)
        elif kind is nn.ReLU:
            x = th.relu(x)
        else:
            x = th.tanh(x)
    return x


class DDPGPolicy(TD3Policy):
    """SB3's DDPG policy (TD3Policy, the "MlpPolicy" of DDPG) whose set_training_mode sets the
    mode flags of the actor's and critic's modules directly instead of walking the module tree
    three times a step (nn.Module.train), when no module's behaviour depends on the mode (no
    dropout, no batch norm: only the layers of _MODE_FREE and SB3's own containers); else it is
    TD3Policy's."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        mods = [*self.actor.modules(), *self.critic.modules()]
        containers = (type(self.actor), type(self.critic), type(self.actor.features_extractor))
        free = all(isinstance(m, _MODE_FREE) or type(m) in containers for m in mods)
        self._mode_modules = mods if free else None

    def set_training_mode(self, mode: bool) -> None:
        mods = self._mode_modules
        if mods is None:
            super().set_training_mode(mode)
            return
        for m in mods:
            m.__dict__["training"] = mode  # what nn.Module.train(mode) sets on each module
        self.training = mode

    def flat(self) -> bool:
        """Whether SB3's actor is exactly ``actor.mu(obs)`` and its critic
        ``critic.q_networks[0](th.cat([obs, action], 1))`` on a batch of observations: a flat
        float Box observation (no image scaling: SB3's preprocessing is ``obs.float()``) through
        SB3's FlattenExtractor (a view of a batch), one critic, on the CPU."""
        flat = self.__dict__.get("_flat")
        if flat is None:  # once per policy (also for one pickled before this existed)
            space = self.observation_space
            nets = (self.actor, self.actor_target, self.critic, self.critic_target)
            flat = (
                isinstance(space, spaces.Box)
                and len(space.shape) == 1
                and space.dtype == np.float32
                and not is_image_space(space)
                and all(type(n.features_extractor) is FlattenExtractor for n in nets)
                and self.critic.n_critics == 1
                and self.critic_target.n_critics == 1
                and self.device.type == "cpu"
            )
            self.__dict__["_flat"] = flat
        return flat

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        """TD3Policy.predict; for a batch of float32 observations (what the VecEnv gives a
        policy that is `flat`) the same actions without SB3's general conversions: the actor's
        layers on the batch, then SB3's unscale_action."""
        if (
            type(observation) is np.ndarray
            and observation.dtype == np.float32
            and observation.ndim == 2
            and observation.shape[1:] == self.observation_space.shape
            and self.flat()
        ):
            self.set_training_mode(False)
            with th.no_grad():
                actions = run(self.actor.mu, th.from_numpy(observation)).numpy()
            return self.unscale_action(actions), state
        return super().predict(observation, state, episode_start, deterministic)


class LeanReplayBuffer(ReplayBuffer):
    """SB3's ReplayBuffer whose minibatch, from one environment on the CPU without VecNormalize,
    is taken with one np.take per array (SB3 indexes with the transition and the environment
    index arrays) and handed over as the new arrays themselves (th.from_numpy; SB3 copies each
    again with th.tensor). The same transitions, values and generator draws as SB3's."""

    def _get_samples(
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> ReplayBufferSamples:
        if self.n_envs != 1 or self.optimize_memory_usage or env is not None:
            return super()._get_samples(batch_inds, env)
        if self.device.type != "cpu":
            return super()._get_samples(batch_inds, env)
        # SB3 draws the environment of each sample; of one environment too (kept: numpy's
        # global stream is the run's)
        np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))

        def take(a: np.ndarray) -> np.ndarray:
            return np.take(a[:, 0], batch_inds, axis=0)

        t = th.from_numpy
        return ReplayBufferSamples(
            t(take(self.observations)),
            t(take(self.actions)),
            t(take(self.next_observations)),
            t((take(self.dones) * (1 - take(self.timeouts))).reshape(-1, 1)),
            t(take(self.rewards).reshape(-1, 1)),
        )


class LeanDummyVecEnv(DummyVecEnv):
    """SB3's DummyVecEnv whose step, for one environment with an array observation, returns a
    copy of the observation (SB3 deep-copies the dict that holds it) and the step's own info
    dict (SB3 deep-copies it; the env makes a new one every step, which nothing else keeps).
    The same observations, rewards, dones, infos and resets as SB3's."""

    def step_wait(self) -> VecEnvStepReturn:
        if self.num_envs != 1 or self.keys != [None]:
            return super().step_wait()
        env = self.envs[0]
        obs, reward, terminated, truncated, info = env.step(self.actions[0])
        done = terminated or truncated
        info["TimeLimit.truncated"] = truncated and not terminated
        if done:
            info["terminal_observation"] = obs
            obs, self.reset_infos[0] = env.reset()
        self.buf_rews[0] = reward
        self.buf_dones[0] = done
        self.buf_infos[0] = info
        buf = self.buf_obs[None]  # type: ignore[index]  # SB3 keys an array observation by None
        buf[0] = obs
        return buf.copy(), self.buf_rews.copy(), self.buf_dones.copy(), [info]


class SplitRateDDPG(DDPG):
    """SB3 DDPG with its own learning rate for the actor.

    ``learning_rate`` is the critic's; ``actor_learning_rate`` (float or schedule) the actor's.
    Everything else is SB3's DDPG.
    """

    def __init__(self, *args: Any, actor_learning_rate: float | Any = 1e-4, **kwargs: Any) -> None:
        self.actor_learning_rate = actor_learning_rate
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        self.actor_lr_schedule = FloatSchedule(self.actor_learning_rate)
        update_learning_rate(self.actor.optimizer, self.actor_lr_schedule(1.0))
        update_learning_rate(self.critic.optimizer, self.lr_schedule(1.0))

    def _update_learning_rate(
        self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer
    ) -> None:
        progress = self._current_progress_remaining
        for optimizer in optimizers if isinstance(optimizers, list) else [optimizers]:
            if optimizer is self.actor.optimizer:
                rate = self.actor_lr_schedule(progress)
            elif optimizer is self.critic.optimizer:
                rate = self.lr_schedule(progress)
            else:
                raise ValueError("SplitRateDDPG updates only its actor's and critic's optimisers")
            update_learning_rate(optimizer, rate)
        self.logger.record("train/learning_rate", self.lr_schedule(progress))
        self.logger.record("train/actor_learning_rate", self.actor_lr_schedule(progress))

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "actor_lr_schedule"]

    def lean_update(self) -> bool:
        """Whether `train` is the lean one: the policy is the flat one `DDPGPolicy.flat`
        describes and the algorithm is DDPG's (no delayed policy; no target smoothing: DDPG's
        noise of 0.1 is clipped to 0)."""
        policy = self.policy
        return (
            isinstance(policy, DDPGPolicy)
            and policy.flat()
            and self.policy_delay == 1
            and (self.target_policy_noise == 0 or self.target_noise_clip == 0)
        )

    def _plan(self) -> tuple:
        """What the lean update steps with: the critic's parameters, each network's optimiser
        step and gradient clearing, and the soft updates not folded into a step. A FusedAdam over
        exactly a network's parameters folds that network's soft target update into its step
        (after the critic's step nothing changes the critic or reads its target until the next
        update: the same values as the update after the actor's step). Made again whenever a
        network, target, optimiser, its parameter list or tau is another object or value than
        the last time (the lists of parameters are kept: walking four module trees cost ~50 us
        an update; like an optimiser, which holds its parameters, it does not look for
        parameters registered in place of others)."""
        nets = (self.critic, self.actor, self.critic_target, self.actor_target)
        opts = (self.critic.optimizer, self.actor.optimizer)
        groups = [o.param_groups for o in opts]
        objects = (*nets, *opts, *(g[0]["params"] for g in groups))
        values = (self.tau, *(len(g) for g in groups), *(len(g[0]["params"]) for g in groups))
        plan = _PLANS.get(self)
        if plan is not None and plan[1] == values:
            if all(a is b for a, b in zip(plan[0], objects, strict=True)):
                return plan[2]
        critic, actor, critic_target, actor_target = nets
        critic_params: list[th.Tensor] = list(critic.parameters())
        pairs: tuple[tuple[list[th.Tensor], list[th.Tensor]], ...] = (
            (critic_params, [*critic_target.parameters()]),
            ([*actor.parameters()], [*actor_target.parameters()]),
            (self.critic_batch_norm_stats, self.critic_batch_norm_stats_target),
            (self.actor_batch_norm_stats, self.actor_batch_norm_stats_target),
        )
        steppers: list[Callable[[], Any]] = []
        zeroers: list[Callable[[], Any]] = []
        unfolded = []  # SB3's order: the networks', then the batch norm statistics (tau 1)
        for opt, (params, targets) in zip(opts, pairs, strict=False):
            group_params = opt.param_groups[0]["params"] if len(opt.param_groups) == 1 else []
            if (
                isinstance(opt, FusedAdam)
                and len(group_params) == len(params)
                and all(a is b for a, b in zip(group_params, params, strict=True))
            ):
                steppers.append(partial(opt.step_and_update_targets, targets, self.tau))
                zeroers.append(partial(_clear_grads, params))  # zero_grad(): set to None
            else:
                zeroers.append(opt.zero_grad)
                steppers.append(opt.step)
                unfolded.append(((params, targets), self.tau))
        unfolded += [(pair, 1.0) for pair in pairs[2:] if pair[0]]
        made = (critic_params, *steppers, *zeroers, unfolded)
        _PLANS[self] = (objects, values, made)
        return made

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's TD3.train for DDPG, step for step (see the module docstring, "Speed"); SB3's own
        unless `lean_update`."""
        if not self.lean_update():
            super().train(gradient_steps, batch_size)
            return
        policy = self.policy
        policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor, critic = self.actor, self.critic
        mu, mu_target = actor.mu, self.actor_target.mu
        qf, qf_target = critic.q_networks[0], self.critic_target.q_networks[0]
        critic_params, critic_step, actor_step, critic_zero, actor_zero, unfolded = self._plan()
        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = data.discounts if data.discounts is not None else self.gamma
            obs, next_obs = data.observations, data.next_observations
            with th.no_grad():
                # TD3's target smoothing noise is 0 in DDPG: SB3 draws N(0, 0), clips it to
                # [-0, 0] and adds it, which leaves the target action as it is; not drawn here
                # (torch's stream serves nothing else once the networks are initialised)
                next_actions = run(mu_target, next_obs).clamp(-1, 1)
                # one critic: SB3's min over th.cat of one Q is that Q
                next_q = run(qf_target, th.cat([next_obs, next_actions], dim=1))
                target_q = data.rewards + (1 - data.dones) * discounts * next_q
            critic_loss = F.mse_loss(run(qf, th.cat([obs, data.actions], dim=1)), target_q)
            critic_losses.append(critic_loss.item())
            critic_zero()
            critic_loss.backward()
            critic_step()
            # the actor's loss through a critic whose weights need no gradient: only the
            # gradient with respect to the action flows back (SB3 computes the critic's too;
            # its optimiser clears them before its next step)
            for p in critic_params:
                p.requires_grad_(False)
            try:
                actor_loss = -run(qf, th.cat([obs, run(mu, obs)], dim=1)).mean()
                actor_losses.append(actor_loss.item())
                actor_zero()
                actor_loss.backward()
            finally:
                for p in critic_params:
                    p.requires_grad_(True)
            actor_step()
            with th.no_grad():
                for (params, targets), tau in unfolded:  # polyak_update's mul_, add(alpha=tau)
                    th._foreach_mul_(targets, 1 - tau)
                    th._foreach_add_(targets, params, alpha=tau)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if len(actor_losses) > 0:
            self.logger.record("train/actor_loss", _mean(actor_losses))
        self.logger.record("train/critic_loss", _mean(critic_losses))


def _mean(values: list[float]) -> Any:
    """np.mean(values); of one value, that value as np.float64 (what np.mean gives) directly."""
    return np.float64(values[0]) if len(values) == 1 else np.mean(values)


def _clear_grads(params: list[th.Tensor]) -> None:
    """What Optimizer.zero_grad() does to its parameters (set_to_none), without its profiler
    record and loops over the parameter groups."""
    for p in params:
        p.grad = None


def ou_noise(config: DDPGConfig) -> OrnsteinUhlenbeckActionNoise:
    """The table 4.1 OU noise expressed in SB3's normalised action space (see the module doc)."""
    half_range_nm = config.env.pendulum.torque_limit_nm  # actions span [-limit, limit]
    sigma = config.noise_scale_nm * config.noise_sigma / half_range_nm
    return OrnsteinUhlenbeckActionNoise(
        mean=np.zeros(1),
        sigma=np.full(1, sigma),
        theta=config.noise_theta,
        dt=config.noise_dt_steps,
    )


def make_agent(config: DDPGConfig, env, verbose: int = 0) -> SplitRateDDPG:
    """The DDPG agent of `config` on `env` (a FlapPendulumEnv, or a VecEnv of one), seeded."""
    th.set_num_threads(config.torch_threads)
    if not isinstance(env, VecEnv):  # what SB3 does with a gym env, on LeanDummyVecEnv
        monitored = env if is_wrapped(env, Monitor) else Monitor(env)
        env = LeanDummyVecEnv([lambda: monitored])
    return SplitRateDDPG(
        DDPGPolicy,
        env,
        learning_rate=config.critic_learning_rate,
        actor_learning_rate=config.actor_learning_rate,
        buffer_size=config.buffer_size,
        learning_starts=config.learning_starts,
        batch_size=config.batch_size,
        tau=config.tau,
        gamma=config.gamma,
        train_freq=1,
        gradient_steps=1,
        action_noise=ou_noise(config),
        replay_buffer_class=LeanReplayBuffer,
        policy_kwargs={
            "net_arch": {"pi": list(config.actor_layers), "qf": list(config.critic_layers)},
            "optimizer_class": ADAM_CLASS,
            "optimizer_kwargs": dict(ADAM_KWARGS),
        },
        seed=config.seed,
        device="cpu",
        verbose=verbose,
    )
