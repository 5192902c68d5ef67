"""CMA-ES over the normalised action box, through the `cma` package, behind the ask/tell contract
of flaplab.optim.base.

What the library does, and what this module adds around it:
  - `cma.CMAEvolutionStrategy` does the search: sampling, rank-based update of mean, step size and
    covariance, and the box bounds (its `BoundTransform`, so every asked point lies in
    [-1, 1]^dim; the boundary is reached smoothly, with no penalty term). Rewards are negated
    into cma's costs (cma minimises).
  - Restarts (this module): when cma's own termination criteria fire (tolfun, tolx, stagnation,
    conditioning, flat fitness, ...), a new strategy starts from a fresh uniform point of the box.
    `restarts="ipop"` multiplies the population by `incpopsize` at each restart (IPOP-CMA-ES);
    `"bipop"` interleaves those large-population runs with small-population, small-step local
    runs whenever the small runs have used fewer episodes than the large ones (BIPOP-CMA-ES, the
    same rules as `cma.fmin(..., bipop=True)`, which we cannot call because the caller owns the
    loop here). Restarts respect the planned budget: a new population is capped so that at least
    `min_generations_left` generations fit into the episodes left (never below cma's default).
  - Noisy rewards (`noise_handling="uh"`, the default): uncertainty handling of UH-CMA-ES with
    cma's own `NoiseHandler` measure. After a generation a few of its points (2 + popsize/20,
    cma's rule, the first and the best ones) are evaluated once more; the rank changes between
    the two evaluations give the noise measure `noiseS`. While noise dominates the ranking
    (noiseS > 0) the step size is increased, the number of episodes averaged (median) per
    candidate grows, up to `noise_max_evals`, and the measurement is repeated every generation;
    while the ranking is clean the averaging shrinks back and the measurements are spaced out
    (every 2, 4, ... up to `noise_max_gap` generations), so on a noise-free or mildly noisy
    objective they cost about one episode in 50. The re-evaluations are ordinary asks, so every
    one of them is an episode the run loop records (`noise_handling="none"` switches them off).
    The recommendation is the distribution mean, which averages over the whole population and is
    much less sensitive to noise than the best single draw.
  - recommend(): the distribution mean (cma's `xfavorite`, mapped into the box) of the current
    strategy, or of an earlier restart if that one ended with a better generation: each strategy
    is scored by the median reward of its last complete generation.

Randomness: cma's Gaussian samples come from this optimiser's own generator (cma's `randn`
option); whatever else cma draws from numpy's global generator runs with this optimiser's own
state swapped into it (and the caller's restored after). So two optimisers in one process do not
disturb each other or anybody else, a seed gives one sequence of asks, and state_dict() carries
both generators (pickled together with the strategy, which keeps them shared) for an exact
resume.
"""

from __future__ import annotations

import contextlib
import math
import pickle
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, ClassVar

import cma
import numpy as np
from cma.utilities.utils import SolutionDict

from ..errors import FlaplabError
from .base import MAX_AHEAD, Optimiser, OptimiserConfig

_NOISE_MODES = ("uh", "none")
_RESTART_MODES = ("none", "ipop", "bipop")
_X0_MODES = ("random", "centre")


@dataclass(frozen=True)
class CMAESConfig(OptimiserConfig):
    """Settings of CMA-ES on z in [-1, 1]^dim (the box is 2 wide in every coordinate).

    sigma0               initial step size in z units (cma's rule of thumb: 1/4..1/6 of the range)
    x0                   "random": a seeded uniform point of the box; "centre": z = 0. Random is
                         the default: the energy optimum (no motion) sits at the centre, and
                         starting there would make the comparison meaningless.
    popsize              None: cma's default 4 + floor(3 ln dim)
    restarts             "none" | "ipop" | "bipop" (see the module docstring)
    incpopsize           population multiplier per large restart
    max_restarts         at most this many restarts (after that the last strategy keeps going)
    min_generations_left a restart's population is capped so this many generations fit into the
                         planned budget's remaining episodes
    noise_handling       "uh" (uncertainty handling, see the module docstring) | "none"
    noise_max_evals      cap on the episodes averaged per candidate under uncertainty handling
    noise_max_gap        at most this many generations between two noise measurements
    tolfun, tolx         cma termination thresholds (they trigger the restarts)
    """

    name: ClassVar[str] = "cmaes"
    sigma0: float = 0.3
    x0: str = "random"
    popsize: int | None = None
    restarts: str = "bipop"
    incpopsize: float = 2.0
    max_restarts: int = 9
    min_generations_left: int = 10
    noise_handling: str = "uh"
    noise_max_evals: int = 4
    noise_max_gap: int = 8
    tolfun: float = 1e-11
    tolx: float = 1e-11

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma0) and 0.0 < self.sigma0 <= 2.0):
            raise FlaplabError(f"sigma0 must be in (0, 2] (z units), got {self.sigma0!r}")
        if self.x0 not in _X0_MODES:
            raise FlaplabError(f"x0 must be one of {_X0_MODES}, got {self.x0!r}")
        if self.popsize is not None and self.popsize < 2:
            raise FlaplabError(f"popsize must be >= 2 or None, got {self.popsize!r}")
        if self.restarts not in _RESTART_MODES:
            raise FlaplabError(f"restarts must be one of {_RESTART_MODES}, got {self.restarts!r}")
        if self.incpopsize < 1.0:
            raise FlaplabError(f"incpopsize must be >= 1, got {self.incpopsize!r}")
        if self.noise_handling not in _NOISE_MODES:
            raise FlaplabError(
                f"noise_handling must be one of {_NOISE_MODES}, got {self.noise_handling!r}"
            )
        if self.noise_max_evals < 1:
            raise FlaplabError(f"noise_max_evals must be >= 1, got {self.noise_max_evals!r}")
        if self.noise_max_gap < 1:
            raise FlaplabError(f"noise_max_gap must be >= 1, got {self.noise_max_gap!r}")


class CMAES(Optimiser):
    """CMA-ES with box bounds, BIPOP/IPOP restarts and uncertainty handling (ask/tell)."""

    def __init__(self, config: CMAESConfig, dim: int, seed: int, budget: int):
        super().__init__(config, dim, seed, budget)
        if self.dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        self.config: CMAESConfig = config
        self._rng_state = _fresh_global_state(np.random.SeedSequence([self.seed, 0xC3A]))
        # cma's Gaussian samples come from this generator (its `randn` option); everything else
        # cma draws comes from numpy's global generator, swapped for self._rng_state (_own_rng)
        self._randn_source = np.random.RandomState(
            np.random.SeedSequence([self.seed, 0x5A]).generate_state(1)[0]
        )
        self._default_popsize = int(config.popsize or 4 + math.floor(3 * math.log(self.dim)))
        self._evals = 0  # episodes told so far
        self._restart = 0  # index of the current strategy (0 = the first run)
        self._evals_small = 0  # BIPOP bookkeeping: episodes used by small / large regimes
        self._evals_large = 0
        self._regime = "first"
        self._runs_with_small = 0
        self._best_prev: tuple[float, np.ndarray] | None = None  # (score, mean) of ended runs
        self._score = -math.inf  # median reward of the current run's last generation
        self._outstanding: np.ndarray | None = None
        self._ahead: list[np.ndarray] = []  # asked ahead of _outstanding, same generation
        self._uh_gap = 1  # generations between two noise measurements
        self._uh_wait = 1  # generations until the next one
        self._noise = cma.NoiseHandler(
            self.dim, maxevals=[1, 1, config.noise_max_evals], reevals=None, epsilon=0.0
        )
        with self._own_rng():
            x0 = self._draw_x0(first=True)
        self._start_strategy(x0, self.config.sigma0, self._default_popsize, maxiter=None)

    # ---- randomness ---------------------------------------------------------------------------
    @contextlib.contextmanager
    def _own_rng(self) -> Iterator[None]:
        saved = np.random.get_state()
        np.random.set_state(self._rng_state)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # cma's chatter (flat fitness, ...) is not an error
                yield
        finally:
            # numpy's stubs type get_state() as the dict; legacy=True (the default) is the tuple
            self._rng_state = np.random.get_state()  # type: ignore[assignment]
            np.random.set_state(saved)

    def _draw_x0(self, first: bool) -> np.ndarray:
        if first and self.config.x0 == "centre":
            return np.zeros(self.dim)
        return np.random.uniform(-1.0, 1.0, self.dim)

    # ---- strategies and restarts --------------------------------------------------------------
    def _start_strategy(
        self, x0: np.ndarray, sigma: float, popsize: int, maxiter: float | None
    ) -> None:
        opts: dict[str, Any] = {
            "bounds": [-1.0, 1.0],
            "popsize": int(popsize),
            "randn": self._randn_source.randn,
            "verbose": -9,
            "tolfun": self.config.tolfun,
            "tolx": self.config.tolx,
            "verb_disp": 0,
            "verb_log": 0,
            "CMA_stds": None,
        }
        if maxiter is not None:
            opts["maxiter"] = max(1, int(maxiter))
        with self._own_rng():
            self._es = cma.CMAEvolutionStrategy(np.clip(x0, -1.0, 1.0), float(sigma), opts)
        self._score = -math.inf
        self._run_evals = 0  # episodes used by the current strategy, re-evaluations included
        self._new_generation()

    def _new_generation(self) -> None:
        with self._own_rng():
            self._X = [np.asarray(x, dtype=float) for x in self._es.ask()]
        self._k = max(1, int(self._noise.evaluations)) if self.config.noise_handling == "uh" else 1
        self._rewards: list[list[float]] = [[] for _ in self._X]  # one list per candidate
        self._phase = "population"
        self._queue = [i for i in range(len(self._X)) for _ in range(self._k)]  # candidate order
        self._reeval_idx: list[int] = []
        self._reeval_rewards: list[list[float]] = []
        self._reeval_queue: list[int] = []

    def _maybe_restart(self) -> None:
        stop = {k: v for k, v in self._es.stop().items() if k not in ("callback",)}
        if not stop or self.config.restarts == "none" or self._restart >= self.config.max_restarts:
            return
        ended_score, ended_mean = self._score, self._mean()
        if self._best_prev is None or ended_score > self._best_prev[0]:
            self._best_prev = (ended_score, ended_mean)
        self._restart += 1
        used = self._run_evals
        if self._regime in ("first", "small"):
            self._evals_small += used
        else:
            self._evals_large += used
        sigma, maxiter = self.config.sigma0, None
        left = max(0, self.budget - self._evals)
        cap = max(self._default_popsize, left // max(1, self.config.min_generations_left))
        with self._own_rng():
            if self.config.restarts == "bipop" and self._evals_small < self._evals_large:
                self._regime = "small"
                self._runs_with_small += 1
                mult = self.config.incpopsize ** (self._restart - self._runs_with_small)
                u = np.random.uniform()
                sigma = self.config.sigma0 * 0.01 ** np.random.uniform()
                popsize = int(self._default_popsize * mult ** (u**2))
                maxiter = 0.5 * self._evals_large / max(1, popsize)
            else:
                self._regime = "large"
                mult = self.config.incpopsize ** (self._restart - self._runs_with_small)
                popsize = int(round(self._default_popsize * mult))
            x0 = self._draw_x0(first=False)
        popsize = max(2, min(popsize, cap))
        self._start_strategy(x0, sigma, popsize, maxiter)

    def _mean(self) -> np.ndarray:
        return np.clip(np.asarray(self._es.result.xfavorite, dtype=float), -1.0, 1.0)

    # ---- ask / tell ---------------------------------------------------------------------------
    def _current(self) -> np.ndarray:
        if self._phase == "population":
            return self._X[self._queue[0]]
        return self._X[self._reeval_idx[self._reeval_queue[0]]]

    def ask(self) -> np.ndarray:
        if self._outstanding is not None:
            raise RuntimeError(
                "ask() called twice without tell(): one outstanding action at a time"
            )
        z = np.clip(self._current(), -1.0, 1.0).astype(np.float64, copy=True)
        self._outstanding = z
        return z.copy()

    def _open_queue(self) -> list[int]:
        return self._queue if self._phase == "population" else self._reeval_queue

    def can_ask_ahead(self) -> bool:
        """Inside a generation (or a re-evaluation round): the next action is already drawn."""
        return (
            self._outstanding is not None
            and len(self._asked_ahead()) < MAX_AHEAD
            and len(self._open_queue()) >= 2 + len(self._asked_ahead())
        )

    def ask_ahead(self) -> np.ndarray:
        if not self.can_ask_ahead():
            raise RuntimeError("ask_ahead(): not inside a generation with one action outstanding")
        j = 1 + len(self._asked_ahead())
        if self._phase == "population":
            x = self._X[self._queue[j]]
        else:
            x = self._X[self._reeval_idx[self._reeval_queue[j]]]
        self._ahead = [*self._asked_ahead(), np.clip(x, -1.0, 1.0).astype(np.float64, copy=True)]
        return self._ahead[-1].copy()

    def _asked_ahead(self) -> list[np.ndarray]:
        # a state from before asking ahead existed has no _ahead
        return list(getattr(self, "_ahead", None) or [])

    def tell(self, z: np.ndarray, reward: float) -> None:
        if self._outstanding is None:
            raise RuntimeError("tell() without a preceding ask()")
        z = _checked_action(z, self.dim)
        reward = float(reward)
        if not math.isfinite(reward):
            raise ValueError(f"tell(): reward must be finite, got {reward!r}")
        substituted = not np.array_equal(z, self._outstanding)
        # the first action asked ahead (if any) is the outstanding one now
        ahead = self._asked_ahead()
        self._outstanding = ahead.pop(0) if ahead else None
        self._ahead = ahead
        self._evals += 1
        self._run_evals += 1
        if self._phase == "population":
            i = self._queue.pop(0)
            if substituted:
                # the action evaluated was not the one asked (a run resumed with --force): the
                # strategy learns from what was evaluated (cma maps it back into its own space)
                self._X[i] = z.copy()
            self._rewards[i].append(reward)
            if not self._queue:
                self._end_population()
        else:
            self._reeval_rewards[self._reeval_queue.pop(0)].append(reward)
            if not self._reeval_queue:
                self._end_reevaluation()

    def _end_population(self) -> None:
        fit = [float(np.median(r)) for r in self._rewards]  # rewards, aggregated per candidate
        self._fit_reward = fit
        with self._own_rng():
            self._es.tell(self._X, [-f for f in fit])
        self._score = float(np.median(fit))
        measure = False
        if self.config.noise_handling == "uh":
            self._uh_wait -= 1
            measure = self._uh_wait <= 0
        if measure:
            with self._own_rng():
                idx = [int(i) for i in self._noise.indices([-f for f in fit])]
            if idx:
                self._phase = "reeval"
                self._reeval_idx = idx
                self._reeval_rewards = [[] for _ in idx]
                self._reeval_queue = [j for j in range(len(idx)) for _ in range(self._k)]
                return
        self._maybe_restart_or_continue()

    def _end_reevaluation(self) -> None:
        nh = self._noise
        cost = [-f for f in self._fit_reward]
        nh.fit = list(cost)
        nh.fitre = list(cost)
        for j, i in enumerate(self._reeval_idx):
            nh.fitre[i] = -float(np.median(self._reeval_rewards[j]))
        nh.idx = np.asarray(self._reeval_idx)
        with self._own_rng():
            nh.update_measure()
            self._es.sigma *= nh.treat()
        # measure every generation while noise disturbs the ranking; while it does not, space
        # the measurements out (1, 2, 4, ... up to `noise_max_gap` generations apart)
        self._uh_gap = 1 if nh.noiseS > 0 else min(2 * self._uh_gap, self.config.noise_max_gap)
        self._uh_wait = self._uh_gap
        self._maybe_restart_or_continue()

    def _maybe_restart_or_continue(self) -> None:
        restarts_before = self._restart
        self._maybe_restart()
        if self._restart == restarts_before:
            self._new_generation()

    def recommend(self) -> np.ndarray:
        mean = self._mean()
        if self._best_prev is not None and self._best_prev[0] > self._score:
            return self._best_prev[1].copy()
        return mean

    # ---- checkpoint ---------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        internal = {
            k: v for k, v in self.__dict__.items() if k not in ("config", "dim", "seed", "budget")
        }
        return {
            "kind": "cmaes",
            "dim": self.dim,
            "seed": self.seed,
            "evals": self._evals,
            "restart": self._restart,
            "sigma": float(self._es.sigma),
            "mean": self._mean(),
            "noise_evaluations": float(self._noise.evaluations),
            "internal": pickle.dumps(internal, protocol=pickle.HIGHEST_PROTOCOL),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("kind") != "cmaes" or int(state.get("dim", -1)) != self.dim:
            raise ValueError(
                f"not a CMA-ES state for dim {self.dim} (kind={state.get('kind')!r}, "
                f"dim={state.get('dim')!r})"
            )
        internal = pickle.loads(state["internal"])
        _rekey_solution_dicts(internal, set())
        self.__dict__.update(internal)


def _rekey_solution_dicts(obj: Any, seen: set[int]) -> None:
    """Re-key every cma SolutionDict reachable from obj for this process.

    cma archives the solutions it hands out (`sent_solutions`, `archive`, ...) in SolutionDicts
    keyed by `hash(x.tobytes())`, and Python salts the hash of bytes per process
    (PYTHONHASHSEED). Unpickled in another process, those keys no longer match the same
    solutions: cma's tell() then misses them, maps the population back into its own space by the
    boundary transform's inverse instead of using the stored genotypes, and the strategy takes
    another step than the uninterrupted run (the "replaying episode N: the optimiser asks a
    different action" of a resumed CMA-ES run). The stored unhashed keys give the new ones; the
    entries keep their order (cma's truncation relies on it).
    """
    if id(obj) in seen or isinstance(obj, (np.ndarray, str, bytes, int, float, type(None))):
        return
    seen.add(id(obj))
    if isinstance(obj, SolutionDict):
        unhashed = obj._unhashed_keys

        def new(k):
            x = unhashed.get(k) if isinstance(k, int) else None
            return obj.key(x) if isinstance(x, np.ndarray) else k

        obj.data = {new(k): v for k, v in obj.data.items()}
        obj.data_with_same_key = {new(k): v for k, v in obj.data_with_same_key.items()}
        obj._unhashed_keys = {new(k): v for k, v in unhashed.items()}
    if isinstance(obj, dict):
        children = list(obj.values())
    elif isinstance(obj, (list, tuple, set)):
        children = list(obj)
    else:
        children = list(getattr(obj, "__dict__", {}).values())
    for child in children:
        _rekey_solution_dicts(child, seen)


def _checked_action(z: np.ndarray, dim: int) -> np.ndarray:
    """z as float64 (dim,), finite and inside the box, else ValueError."""
    z = np.asarray(z, dtype=float)
    if z.shape != (dim,):
        raise ValueError(f"tell(): z has shape {z.shape}, expected ({dim},)")
    if not np.all(np.isfinite(z)) or np.any(np.abs(z) > 1.0):
        raise ValueError("tell(): z must be finite and inside [-1, 1]")
    return z


def _fresh_global_state(seq: np.random.SeedSequence) -> tuple:
    """A numpy legacy (MT19937) state seeded from seq, in get_state() form."""
    # numpy's stubs type get_state() as the dict; legacy=True (the default) is the tuple
    return np.random.RandomState(seq.generate_state(1)[0]).get_state()  # type: ignore[return-value]
