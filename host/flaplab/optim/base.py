"""The one ask/tell interface every optimiser implements (pycma style: the caller owns the loop).

Search space: every optimiser works on the normalised action z in the box [-1, 1]^dim. The
action space (flaplab.action) maps z to Fourier coefficients and frequency (report eq. 5.4-5.5);
the report's actor-critic reaches the box through its tanh output layer. Rewards: higher is
better, as the experiment defines them.

The run loop (flaplab.train) is the same for every optimiser:

    z = opt.ask()                      # one action to evaluate
    reward = evaluate(z)               # out-of-bounds actions get the punishment, never the rig
    <append the episode to episodes.jsonl, flushed>
    opt.tell(z, reward)
    <every so often: save opt.state_dict()>

Contracts:
  - Deterministic: same config and seed -> same sequence of asks for the same rewards.
  - ask() may be called again only after tell() for the previous ask (one outstanding action);
    population methods buffer their population internally.
  - Asking ahead (a real-time rig prepares the next episode while the current one runs): with
    an action outstanding and can_ask_ahead() True, ask_ahead() returns the action after the
    last one asked; tell() then reports the oldest outstanding action, and the first one asked
    ahead becomes the outstanding one. At most MAX_AHEAD actions are asked ahead of it (the
    run loop asks another only while the last one asked is out of bounds and never occupies
    the rig, so a run of out-of-bounds asks does not leave the rig holding).
    CMA-ES and random search answer can_ask_ahead() True only where the next action does not
    depend on the outstanding rewards (inside a generation; not before a re-evaluation), so
    their asks are the serial ones; BO always can, treating the outstanding points as pending
    (its asks then differ by design).
    Optimisers that cannot (the actor-critic) keep the defaults: False, NotImplementedError.
  - state_dict() returns plain data (numbers, lists, numpy arrays, bytes, nested dicts) that
    torch.save / pickle can store; load_state_dict(state) on a freshly constructed optimiser
    with the same config and dim restores it exactly, RNG state included, so a resumed run asks
    exactly what the uninterrupted run would have asked.
  - recommend() names the current best guess (CMA-ES: its mean; BO: best posterior mean; the
    actor-critic: the actor's parameters; random search: its best point), without evaluating.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

#: at most this many actions asked ahead of the oldest outstanding one. ratio_2 under BO asks
#: out of bounds more often than not (17 of 30 in bench/rig.py), and a run of them behind a
#: 2-deep limit left the rig holding while the host asked; an ask costs ~0.25 s against an
#: episode of ~3.6 s, so 8 fit in one running episode
MAX_AHEAD = 8


@dataclass(frozen=True)
class OptimiserConfig:
    """Base for every optimiser's typed settings. Subclasses add fields with defaults; `name` is
    the registry key (flaplab.optim.REGISTRY)."""

    name: ClassVar[str] = "base"


class Optimiser(abc.ABC):
    """Ask/tell optimiser over z in [-1, 1]^dim."""

    def __init__(self, config: OptimiserConfig, dim: int, seed: int, budget: int):
        """budget: the number of episodes the run plans (schedules such as the actor-critic's
        linearly decaying noise are defined against it)."""
        self.config = config
        self.dim = int(dim)
        self.seed = int(seed)
        self.budget = int(budget)

    @abc.abstractmethod
    def ask(self) -> np.ndarray:
        """The next action to evaluate: float64 array of shape (dim,), inside [-1, 1]."""

    @abc.abstractmethod
    def tell(self, z: np.ndarray, reward: float) -> None:
        """Report the reward of the action returned by the last ask()."""

    def can_ask_ahead(self) -> bool:
        """Whether ask_ahead() may be called now (see the contract above)."""
        return False

    def warm_up(self) -> None:
        """Load now what a later ask needs the first time it runs (heavy imports), changing no
        state and drawing no random number, so that cost is not paid by the ask itself. The run
        loop of a run that asks ahead calls it on a thread at the start, while the rig runs its
        first episodes; it may run at the same time as an ask. Default: nothing to load."""
        return None

    def ask_ahead(self) -> np.ndarray:
        """The action after the outstanding one, before its reward is known."""
        raise NotImplementedError(f"{type(self).__name__} does not ask ahead")

    @abc.abstractmethod
    def recommend(self) -> np.ndarray:
        """The optimiser's current best guess, shape (dim,), inside [-1, 1]."""

    @abc.abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly where this optimiser is."""

    @abc.abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a state_dict() on a freshly constructed optimiser of the same config/dim."""


class AskQueue:
    """The actions of a run that were asked and not told yet, oldest first (at most 1 +
    MAX_AHEAD): the one place the run loop and its replay ask, ask ahead and tell (see the
    contract above).

        q = AskQueue(opt)
        z = q.current()          # the oldest outstanding action (ask()s if there is none)
        z_next = q.ahead()       # the action after the last asked, or None where it cannot yet
        q.tell(z, reward)        # tells the oldest; z_next (if any) is the current one then
    """

    def __init__(self, optimiser: Optimiser):
        self.optimiser = optimiser
        self._asked: list[np.ndarray] = []

    def current(self) -> np.ndarray:
        if not self._asked:
            self._asked.append(self.optimiser.ask())
        return self._asked[0]

    def ahead(self) -> np.ndarray | None:
        if not self._asked or len(self._asked) > MAX_AHEAD or not self.optimiser.can_ask_ahead():
            return None
        z = self.optimiser.ask_ahead()
        self._asked.append(z)
        return z

    def depth(self) -> int:
        """How many actions are asked ahead of the current one."""
        return max(0, len(self._asked) - 1)

    def outstanding(self) -> list[np.ndarray]:
        """The actions asked and not told (copies), oldest (the current one) first."""
        return [z.copy() for z in self._asked]

    def tell(self, z: np.ndarray, reward: float) -> None:
        if not self._asked:
            raise RuntimeError("AskQueue.tell() with nothing asked")
        self._asked.pop(0)
        self.optimiser.tell(z, reward)
