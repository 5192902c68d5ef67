"""Random search: uniform actions in [-1, 1]^dim, and a recommendation that has been re-evaluated.

The baseline every optimiser must beat (the report's actor-critic did not, on the ratio reward).

On a noisy rig the best of N single draws is biased upward: the luckiest draw wins. So every
`reevaluate_every`-th action is not a new random point but the incumbent again (the kept point
with the best mean reward), and the recommendation is the kept point with the best mean over at
least two evaluations (before any re-evaluation: the best single draw). A lucky draw is thus
re-run, its mean falls back, and another point takes over. `reevaluate_every = 0` is plain
random search (the recommendation is then the best single draw).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .base import MAX_AHEAD, Optimiser, OptimiserConfig


@dataclass(frozen=True)
class RandomSearchConfig(OptimiserConfig):
    name: ClassVar[str] = "random"
    reevaluate_every: int = 10  # every N-th action re-runs the incumbent (0: never)
    keep_best: int = 8  # points kept with their reward statistics (the candidates)


class RandomSearch(Optimiser):
    def __init__(self, config: RandomSearchConfig, dim: int, seed: int, budget: int):
        super().__init__(config, dim, seed, budget)
        self.config: RandomSearchConfig = config
        if config.reevaluate_every < 0 or config.keep_best < 1:
            raise ValueError("random search: reevaluate_every >= 0 and keep_best >= 1")
        self._rng = np.random.default_rng(self.seed)
        # candidates: (z, sum of rewards, evaluations), at most keep_best of them
        self._cands: list[tuple[np.ndarray, float, int]] = []
        self._best_reward = -np.inf  # best single reward seen (progress display)
        self._asked = 0
        self._told = 0
        self._pending: np.ndarray | None = None
        self._pending_cand: int | None = None  # index in _cands when the ask re-evaluates
        self._ahead: list[np.ndarray] = []  # asked ahead of _pending (always new points)

    @staticmethod
    def _mean(c: tuple[np.ndarray, float, int]) -> float:
        return c[1] / c[2]

    def _incumbent(self) -> int:
        return max(range(len(self._cands)), key=lambda i: self._mean(self._cands[i]))

    def ask(self) -> np.ndarray:
        if self._pending is None:
            self._asked += 1
            if self._reevaluates(self._asked) and self._cands:
                self._pending_cand = self._incumbent()
                self._pending = self._cands[self._pending_cand][0].copy()
            else:
                self._pending_cand = None
                self._pending = self._rng.uniform(-1.0, 1.0, size=self.dim)
        return self._pending.copy()

    def _reevaluates(self, ask_number: int) -> bool:
        every = self.config.reevaluate_every
        return bool(every and ask_number % every == 0)

    def can_ask_ahead(self) -> bool:
        """Unless the next ask re-evaluates the incumbent (which the pending reward may change)."""
        return (
            self._pending is not None
            and len(self._ahead) < MAX_AHEAD
            and not self._reevaluates(self._asked + 1)
        )

    def ask_ahead(self) -> np.ndarray:
        if not self.can_ask_ahead():
            raise RuntimeError("ask_ahead(): needs one pending action and a new point next")
        self._asked += 1
        self._ahead.append(self._rng.uniform(-1.0, 1.0, size=self.dim))
        return self._ahead[-1].copy()

    def tell(self, z: np.ndarray, reward: float) -> None:
        z = np.asarray(z, dtype=np.float64)
        reward = float(reward)
        self._best_reward = max(self._best_reward, reward)
        i = self._pending_cand
        if i is not None and np.array_equal(z, self._cands[i][0]):
            cz, total, n = self._cands[i]
            self._cands[i] = (cz, total + reward, n + 1)
        else:
            self._cands.append((z.copy(), reward, 1))
        # keep the best keep_best by mean (stable: among equals the older point stays)
        order = sorted(range(len(self._cands)), key=lambda k: -self._mean(self._cands[k]))
        self._cands = [self._cands[k] for k in sorted(order[: self.config.keep_best])]
        self._pending = self._ahead.pop(0) if self._ahead else None
        self._pending_cand = None
        self._told += 1

    def recommend(self) -> np.ndarray:
        if not self._cands:
            return np.zeros(self.dim)
        repeated = [c for c in self._cands if c[2] >= 2]
        pool = repeated or self._cands
        return max(pool, key=self._mean)[0].copy()

    @property
    def best_reward(self) -> float:
        return self._best_reward

    def state_dict(self) -> dict[str, Any]:
        return {
            "rng": self._rng.bit_generator.state,
            "cands": [(z.copy(), total, n) for z, total, n in self._cands],
            "best_reward": self._best_reward,
            "asked": self._asked,
            "told": self._told,
            "pending": None if self._pending is None else self._pending.copy(),
            "pending_cand": self._pending_cand,
            "ahead": [z.copy() for z in self._ahead],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._rng.bit_generator.state = state["rng"]
        self._cands = [
            (np.asarray(z, dtype=np.float64), float(total), int(n))
            for z, total, n in state["cands"]
        ]
        self._best_reward = float(state["best_reward"])
        self._asked = int(state["asked"])
        self._told = int(state["told"])
        self._pending = (
            None if state["pending"] is None else np.asarray(state["pending"], dtype=np.float64)
        )
        self._pending_cand = state["pending_cand"]
        # absent in checkpoints from before asking ahead
        self._ahead = [np.asarray(z, dtype=np.float64) for z in state.get("ahead") or []]
