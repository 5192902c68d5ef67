"""Bayesian optimisation over the normalised action box with BoTorch, behind the ask/tell contract
of flaplab.optim.base. Built for 10-30 box-bounded dimensions, noisy rewards and budgets of a few
hundred episodes on a 2-core machine.

The method, step by step (every step is BoTorch/GPyTorch except the trust-region bookkeeping):
  1. Start: `n_init` points of a scrambled Sobol sequence (space-filling, seeded), not uniform
     random draws.
  2. Model: an exact GP (`SingleTaskGP`, float64) on the unit cube u = (z + 1) / 2 with an ARD
     Matérn-5/2 kernel (one lengthscale per coordinate; the dimension-scaled log-normal
     lengthscale prior of Hvarfner et al. 2024, as BoTorch's default uses for its RBF), a
     Gaussian likelihood whose noise level is learnt (so noisy rewards are smoothed, and a
     noise-free objective drives the noise to `noise_floor`), and standardised outcomes.
     Hyperparameters are fitted by maximum a posteriori (L-BFGS, at most `fit_maxiter`
     iterations, one attempt), warm-started from the previous fit; every `fresh_fit_every`-th
     fit a second fit from the prior's mode competes with it (the higher marginal
     likelihood wins), so a bad local optimum of the hyperparameters does not persist. Below
     `refit_all_below` observations they are refitted every episode; from there on every
     `refit_every` episodes, and in between the GP is conditioned on the new data with the last
     fitted hyperparameters (with hundreds of points one more point barely moves them, and the
     fit is most of an ask's compute: this makes the typical ask several times cheaper).
  3. Acquisition: qLogNoisyExpectedImprovement (q = 1): expected improvement over the unknown
     noise-free incumbent, integrated over the joint posterior of the observed points, in log
     space so it does not vanish numerically. Optimised by `optimize_acqf` with `raw_samples`
     Sobol candidates, `num_restarts` L-BFGS-B starts and at most `acq_maxiter` iterations
     (BoTorch's own candidate generation, told "no fixed features" as None: the empty dict
     optimize_acqf passes makes every evaluation rebuild the candidates column by column, about
     an eighth of an ask, for the same points; the raw samples are scored `_RAW_BATCH` at a
     time, the same values without page-faulting fresh memory).
  4. Trust region (`trust_region=True`, the default; TuRBO-1, Eriksson et al. 2019): the
     acquisition is maximised only inside a box around the incumbent (the observed point with the
     best posterior mean), with side `length` scaled per coordinate by the GP's lengthscales
     (geometric mean 1). After `tr_success_tol` consecutive successes the box doubles (up to
     `tr_length_max`); after `tr_failure_tol` consecutive failures it halves; below
     `tr_length_min` it restarts at `tr_length_init` (the data are kept). Success is judged on
     the model, not on a single noisy draw: the episode succeeded when, after it was added, its
     point has the best posterior mean of all observed points. Plain BO over a 10-30 dimensional
     box spends its budget on the box's corners and edges; the trust region keeps it local
     enough to converge within a few hundred episodes (set `trust_region=False` for plain BO).
  5. Bounded compute per episode: the GP sees at most `max_train_points` observations (the ones
     nearest the trust-region centre in the lengthscale metric, so the model is local where it
     is used); fitting and acquisition iterations are capped as above. Per-episode time is then
     independent of the episode count.

Out-of-bounds actions (of the rig, not of the box, which the optimiser never leaves) reach the
optimiser as the experiment's punishment, like for every other optimiser; the GP is fitted to the
rewards as they are (`outcome_warp="none"`, the default). The alternatives `"power"` (a fitted
Yeo-Johnson transform, which compresses a long tail of punishments smoothly) and `"copula"`
(ranks through the normal quantile function) were measured on the square wave and the energy
experiment: the copula loses the square wave's fine structure near its optimum, the power
transform did best there but not on the energy experiment, whose difficulty is elsewhere (a flat
plateau of faulted episodes, see the comparison notes).

recommend(): the observed point with the best posterior mean (noise-aware: not the luckiest
noisy draw), from the model of the current data.

Determinism: every random step (Sobol scramble, MC samples, acquisition starts, fit retries) is
seeded from (seed, episode count), so the asks are a pure function of the seed, the rewards and
the stored warm-start hyperparameters; state_dict() carries the data, the trust-region state and
those hyperparameters, and a restored optimiser asks exactly what the original would have.
Threads: every ask and recommendation runs torch on one thread, whatever the caller set (the
matrices are small: a second thread only adds synchronisation, ten times the CPU on a loaded
2-core machine, and thread counts would change the float results). Memory: from the first
model-based ask on, glibc's malloc keeps freed heap memory (up to 64 MB) instead of handing it
back to the kernel at nearly every free (_keep_freed_heap): otherwise an ask page-faults ~10,000
fresh zero-filled pages, ~10 % of its CPU time. The process then holds up to that much more
memory than it uses; the numbers are the same.

Asking ahead (flaplab.optim.base): the outstanding point is passed to qLogNEI as a pending point
(X_pending: the candidate's improvement is judged jointly with it), so the next point is chosen
knowing that the running one will be evaluated; its own reward is not known yet, so the run
differs from the serial one by design.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import math
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch

from ..errors import FlaplabError
from .base import MAX_AHEAD, Optimiser, OptimiserConfig

if TYPE_CHECKING:
    from botorch.acquisition import AcquisitionFunction

#: the modules the model-based ask imports where it runs (_fit, the acquisition): warm_up
#: imports them ahead
_MODEL_MODULES = (
    "botorch.acquisition.logei",
    "botorch.fit",
    "botorch.models",
    "botorch.models.transforms.outcome",
    "botorch.models.utils.gpytorch_modules",
    "botorch.optim",
    "botorch.sampling",
    "gpytorch.constraints",
    "gpytorch.likelihoods",
    "gpytorch.mlls",
    "gpytorch.priors",
    "scipy.stats",
)

_WARPS = ("none", "power", "copula")

#: the raw samples' acquisition values are computed this many candidates at a time (BoTorch's
#: init_batch_limit): each value depends on its candidate alone, so the values are the same as
#: all at once, but all 256 at once build tensors of ~12 MB (the training points expanded per
#: candidate) that the allocator maps fresh and the kernel zero-fills on every pass (8,000
#: page faults, ~20 ms of system time an ask); 64 at a time stay in reused heap memory
_RAW_BATCH = 64


@dataclass(frozen=True)
class BOConfig(OptimiserConfig):
    """Settings of Bayesian optimisation on z in [-1, 1]^dim (see the module docstring).

    n_init            Sobol points before the first model; None: min(2*dim, max(dim + 1, budget //
                      5))
    trust_region      TuRBO-style local box (True) or plain BO over the whole box (False)
    max_train_points  cap on the GP's training set
    fit_maxiter       cap on L-BFGS iterations of the hyperparameter fit (one attempt, no retries)
    fresh_fit_every   one fit in this many also starts from the prior's mode (every this many
                      episodes below refit_all_below, every fresh_fit_every * refit_every above)
    refit_every       from refit_all_below observations on, hyperparameters are refitted every
                      this many episodes (1: every episode); in between the last ones are kept
    refit_all_below   below this many observations, every episode refits
    num_restarts, raw_samples, acq_maxiter   acquisition optimisation budget
    mc_samples        quasi-MC samples of qLogNEI
    baseline_points   qLogNEI's baseline: this many observed points with the best posterior means
    noise_floor       lower bound of the learnt noise variance (standardised units)
    outcome_warp      "none" (the rewards as they are) | "power" (Yeo-Johnson, fitted) | "copula"
                      (rank-based Gaussian copula)
    tr_*              trust-region lengths (unit-cube units) and success/failure counts;
                      tr_failure_tol None: max(4, ceil(dim / 2))
    """

    name: ClassVar[str] = "bo"
    n_init: int | None = None
    trust_region: bool = True
    max_train_points: int = 200
    fit_maxiter: int = 60
    fresh_fit_every: int = 5
    refit_every: int = 5
    refit_all_below: int = 100
    num_restarts: int = 3
    raw_samples: int = 256
    acq_maxiter: int = 20
    mc_samples: int = 64
    baseline_points: int = 32
    noise_floor: float = 1e-8
    outcome_warp: str = "none"
    tr_length_init: float = 0.8
    tr_length_min: float = 2.0**-7
    tr_length_max: float = 1.6
    tr_success_tol: int = 3
    tr_failure_tol: int | None = None

    def __post_init__(self) -> None:
        if self.n_init is not None and self.n_init < 2:
            raise FlaplabError(f"n_init must be >= 2 or None, got {self.n_init!r}")
        if self.max_train_points < 4:
            raise FlaplabError(f"max_train_points must be >= 4, got {self.max_train_points!r}")
        for field in (
            "fit_maxiter",
            "fresh_fit_every",
            "refit_every",
            "num_restarts",
            "raw_samples",
            "acq_maxiter",
            "mc_samples",
            "baseline_points",
            "tr_success_tol",
        ):
            if getattr(self, field) < 1:
                raise FlaplabError(f"{field} must be >= 1, got {getattr(self, field)!r}")
        if self.outcome_warp not in _WARPS:
            raise FlaplabError(f"outcome_warp must be one of {_WARPS}, got {self.outcome_warp!r}")
        if not (0.0 < self.tr_length_min <= self.tr_length_init <= self.tr_length_max):
            raise FlaplabError(
                "trust-region lengths must satisfy 0 < tr_length_min <= tr_length_init <= "
                "tr_length_max"
            )
        if not (0.0 < self.noise_floor < 1.0):
            raise FlaplabError(f"noise_floor must be in (0, 1), got {self.noise_floor!r}")
        if self.tr_failure_tol is not None and self.tr_failure_tol < 1:
            raise FlaplabError(f"tr_failure_tol must be >= 1 or None, got {self.tr_failure_tol!r}")


#: glibc's mallopt parameters (malloc.h) and the values _keep_freed_heap sets
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_TRIM_THRESHOLD, _MMAP_THRESHOLD = 64 << 20, 16 << 20
_heap_kept = False


def _keep_freed_heap() -> None:
    """Once per process: glibc's malloc keeps up to _TRIM_THRESHOLD of freed memory at the top
    of its heap and serves allocations up to _MMAP_THRESHOLD from the heap. By default it hands
    the heap's free top back to the kernel at nearly every free and maps blocks above ~128 kB
    (a dynamic threshold of a few MB after the first frees) afresh, so an ask, whose tensors of
    a few MB are allocated and freed hundreds of times, page-faults ~10,000 times (zero-filled
    pages: ~30 ms of system time of a ~250 ms ask). Allocations above _MMAP_THRESHOLD are still
    mapped and returned when freed. Only where the process's C library has mallopt (glibc;
    elsewhere nothing changes); the numbers computed are the same."""
    global _heap_kept  # noqa: PLW0603 - one setting per process
    if _heap_kept:
        return
    _heap_kept = True
    try:
        glibc = os.confstr("CS_GNU_LIBC_VERSION")  # absent elsewhere (musl, macOS, Windows)
        mallopt = ctypes.CDLL(None).mallopt if glibc else None
    except (AttributeError, OSError, ValueError):
        mallopt = None
    if mallopt is None:
        return
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD)
    mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)


@contextlib.contextmanager
def _one_torch_thread() -> Iterator[None]:
    """torch on one thread inside the block, the caller's count restored after (and the heap
    kept, _keep_freed_heap: every model computation runs inside this block)."""
    _keep_freed_heap()
    before = torch.get_num_threads()
    if before != 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if before != 1:
            torch.set_num_threads(before)


def _gen_candidates(
    initial_conditions: torch.Tensor,
    acquisition_function: AcquisitionFunction,
    *args: Any,
    **kwargs: Any,
) -> tuple[torch.Tensor, torch.Tensor]:
    """BoTorch's gen_candidates_scipy, told that no feature is fixed. optimize_acqf hands it an
    empty dict for "none fixed", and for a dict, empty or not, every objective evaluation of
    the L-BFGS-B rebuilds the candidates column by column (fix_features: 29 slice copies and as
    many autograd nodes in the backward pass). None skips that; the values and gradients are
    the same copies, so the asked points are too."""
    from botorch.generation.gen import gen_candidates_scipy  # noqa: PLC0415 (heavy; loaded only when used)

    kwargs["fixed_features"] = kwargs.get("fixed_features") or None
    return gen_candidates_scipy(initial_conditions, acquisition_function, *args, **kwargs)


class BayesOpt(Optimiser):
    """GP (ARD Matérn-5/2) + qLogNoisyExpectedImprovement, Sobol start, optional trust region."""

    def __init__(self, config: BOConfig, dim: int, seed: int, budget: int):
        super().__init__(config, dim, seed, budget)
        if self.dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        self.config: BOConfig = config
        self.n_init = int(config.n_init or min(2 * self.dim, max(self.dim + 1, self.budget // 5)))
        self.n_init = max(2, self.n_init)
        self.failure_tol = int(config.tr_failure_tol or max(4, math.ceil(self.dim / 2)))
        from torch.quasirandom import SobolEngine  # noqa: PLC0415 (heavy; loaded only when used)

        sobol = SobolEngine(self.dim, scramble=True, seed=self._seed_for(0, "sobol"))
        # MAX_AHEAD points more than n_init: asks ahead with fewer than two observations (n_init
        # 2) take them, there being no model yet (a Sobol draw's prefix does not depend on its
        # length: the first n_init are the same whatever MAX_AHEAD is)
        self._init_u = sobol.draw(self.n_init + MAX_AHEAD, dtype=torch.float64).numpy()
        self._U = np.zeros((0, self.dim))  # observed points, unit cube
        self._Y = np.zeros(0)  # observed rewards
        self._outstanding: np.ndarray | None = None  # unit-cube point of the last ask
        self._ahead: list[np.ndarray] = []  # unit-cube points asked ahead of _outstanding
        self._judged_n: int | None = None  # the episode count the trust region last judged
        self._hyper_init: dict[str, np.ndarray] | None = None  # warm start for the next fit
        self._tr = {"length": config.tr_length_init, "succ": 0, "fail": 0, "restarts": 0}
        self._centre: np.ndarray | None = None  # unit-cube trust-region centre
        self._cache: tuple[int, Any] | None = None  # (n, fitted model state), not checkpointed

    # ---- seeding ------------------------------------------------------------------------------
    def _seed_for(self, n: int, purpose: str) -> int:
        tag = sum(ord(c) * 131**i for i, c in enumerate(purpose)) % 2**31
        return int(np.random.SeedSequence([self.seed, n, tag]).generate_state(1)[0] % 2**31)

    # ---- model --------------------------------------------------------------------------------
    def _train_indices(self) -> np.ndarray:
        n = len(self._Y)
        cap = self.config.max_train_points
        if n <= cap:
            return np.arange(n)
        centre = self._centre if self._centre is not None else self._U[int(np.argmax(self._Y))]
        weights = np.ones(self.dim)
        if self._hyper_init is not None:
            weights = 1.0 / np.asarray(self._hyper_init["lengthscale"]).reshape(-1)
        d2 = (((self._U - centre) * weights) ** 2).sum(axis=1)
        return np.sort(np.argsort(d2, kind="stable")[:cap])

    def _warp(self, y: np.ndarray) -> np.ndarray:
        if self.config.outcome_warp == "none":
            return y.copy()
        if self.config.outcome_warp == "power":
            from scipy.stats import yeojohnson  # noqa: PLC0415 (heavy; loaded only when used)

            scale = np.std(y)
            if not scale > 0.0:
                return y.copy()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                out, _ = yeojohnson((y - np.mean(y)) / scale)
            return out if np.all(np.isfinite(out)) else y.copy()
        from scipy.stats import norm, rankdata  # noqa: PLC0415 (heavy; loaded only when used)

        ranks = rankdata(y, method="average")
        return norm.ppf((ranks - 0.5) / len(y))

    def _fit(self) -> dict[str, Any]:
        """The GP on the current data (cached per episode count)."""
        n = len(self._Y)
        if self._cache is not None and self._cache[0] == n:
            return self._cache[1]
        from botorch.fit import fit_gpytorch_mll  # noqa: PLC0415 (heavy; loaded only when used)
        from botorch.models import SingleTaskGP  # noqa: PLC0415 (heavy; loaded only when used)
        from botorch.models.transforms.outcome import Standardize  # noqa: PLC0415 (heavy; loaded only when used)
        from botorch.models.utils.gpytorch_modules import get_covar_module_with_dim_scaled_prior  # noqa: PLC0415 (heavy; loaded only when used)
        from gpytorch.constraints import GreaterThan  # noqa: PLC0415 (heavy; loaded only when used)
        from gpytorch.likelihoods import GaussianLikelihood  # noqa: PLC0415 (heavy; loaded only when used)
        from gpytorch.mlls import ExactMarginalLogLikelihood  # noqa: PLC0415 (heavy; loaded only when used)
        from gpytorch.priors import LogNormalPrior  # noqa: PLC0415 (heavy; loaded only when used)

        idx = self._train_indices()
        X = torch.tensor(self._U[idx], dtype=torch.float64)
        Y = torch.tensor(self._warp(self._Y[idx]), dtype=torch.float64).unsqueeze(-1)
        # warm start from the last fit; every `fresh_fit_every` episodes (and when there is no
        # warm start) also from the prior's mode, keeping the better posterior: one bad local
        # optimum of the hyperparameters cannot persist for long
        cfg = self.config
        refit = self._hyper_init is None or n < cfg.refit_all_below or n % cfg.refit_every == 0
        candidates: list[dict[str, np.ndarray] | None]
        if self._hyper_init is None:
            candidates = [None]
        elif (
            refit
            and n % (cfg.fresh_fit_every * (1 if n < cfg.refit_all_below else cfg.refit_every)) == 0
        ):
            candidates = [None, self._hyper_init]
        else:
            candidates = [self._hyper_init]
        best_model, best_value = None, -math.inf
        for k, init in enumerate(candidates):
            noise_prior = LogNormalPrior(loc=-4.0, scale=1.0)
            likelihood = GaussianLikelihood(
                noise_prior=noise_prior,
                noise_constraint=GreaterThan(
                    self.config.noise_floor, transform=None, initial_value=noise_prior.mode
                ),
            )
            covar = get_covar_module_with_dim_scaled_prior(
                ard_num_dims=self.dim, use_rbf_kernel=False
            )
            model = SingleTaskGP(
                X, Y, likelihood=likelihood, covar_module=covar, outcome_transform=Standardize(m=1)
            )
            if init is not None:
                with torch.no_grad():
                    model.covar_module.lengthscale = torch.tensor(
                        init["lengthscale"], dtype=torch.float64
                    )
                    model.likelihood.noise = torch.tensor(init["noise"], dtype=torch.float64)
                    model.mean_module.constant.copy_(
                        torch.tensor(init["mean"], dtype=torch.float64)
                    )
            mll = ExactMarginalLogLikelihood(model.likelihood, model)
            with torch.random.fork_rng(devices=[]), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                torch.manual_seed(self._seed_for(n, f"fit{k}"))
                if refit:
                    try:
                        fit_gpytorch_mll(
                            mll,
                            optimizer_kwargs={"options": {"maxiter": self.config.fit_maxiter}},
                            max_attempts=1,
                        )
                    except Exception:  # noqa: BLE001 - a failed fit keeps its initial values
                        pass
                model.train()
                if len(candidates) > 1:
                    with torch.no_grad():
                        value = float(mll(model(*model.train_inputs), model.train_targets).sum())
                else:
                    value = 0.0  # the only candidate: no need to score it
            if best_model is None or (math.isfinite(value) and value > best_value):
                best_model, best_value = model, value
        assert best_model is not None  # candidates is never empty
        model = best_model
        model.eval()
        with torch.no_grad():
            mean = model.posterior(X).mean.squeeze(-1).numpy()
        fitted = {
            "n": n,
            "idx": idx,
            "model": model,
            "X": X,
            "post_mean": mean,
            "best": int(idx[int(np.argmax(mean))]),
            "hyper": {
                "lengthscale": model.covar_module.lengthscale.detach().numpy().copy(),
                "noise": model.likelihood.noise.detach().numpy().copy(),
                "mean": model.mean_module.constant.detach().numpy().copy(),
            },
        }
        self._cache = (n, fitted)
        return fitted

    # ---- ask / tell ---------------------------------------------------------------------------
    def ask(self) -> np.ndarray:
        if self._outstanding is not None:
            raise RuntimeError(
                "ask() called twice without tell(): one outstanding action at a time"
            )
        n = len(self._Y)
        if n < self.n_init:
            u = self._init_u[n].copy()
        else:
            with _one_torch_thread():
                u = self._next_model_point(n, pending=None)
        self._outstanding = np.clip(u, 0.0, 1.0)
        return np.clip(2.0 * self._outstanding - 1.0, -1.0, 1.0)

    def can_ask_ahead(self) -> bool:
        return self._outstanding is not None and len(self._ahead) < MAX_AHEAD

    def ask_ahead(self) -> np.ndarray:
        if not self.can_ask_ahead():
            raise RuntimeError(
                f"ask_ahead() needs an outstanding action, at most {MAX_AHEAD} ahead"
            )
        assert self._outstanding is not None
        n = len(self._Y)
        k = n + 1 + len(self._ahead)  # the episode this ask is for
        if k < self.n_init or n < 2:  # the Sobol start (no model from fewer than 2 points)
            u = self._init_u[k].copy()
        else:
            pending = np.stack([self._outstanding, *self._ahead])
            with _one_torch_thread():
                u = self._next_model_point(n, pending=pending)
        self._ahead.append(np.clip(u, 0.0, 1.0))
        return np.clip(2.0 * self._ahead[-1] - 1.0, -1.0, 1.0)

    def warm_up(self) -> None:
        """The model's and the acquisition's imports (botorch, gpytorch, scipy.stats: seconds on
        a loaded machine), which the first model-based ask would otherwise pay after the Sobol
        start, while a real-time rig may wait for it."""
        for name in _MODEL_MODULES:
            importlib.import_module(name)

    def _prepare_model_step(self, n: int) -> dict[str, Any]:
        """The state changes of a model-based ask: fit, trust-region update, new centre."""
        fitted = self._fit()
        if self.config.trust_region and self._judged_n != n:  # asks ahead share n: judge once
            self._update_trust_region(n, fitted)
            self._judged_n = n
        self._centre = self._U[fitted["best"]].copy()
        return fitted

    def _next_model_point(self, n: int, pending: np.ndarray | None) -> np.ndarray:
        from botorch.acquisition.logei import qLogNoisyExpectedImprovement  # noqa: PLC0415 (heavy; loaded only when used)
        from botorch.optim import optimize_acqf  # noqa: PLC0415 (heavy; loaded only when used)
        from botorch.sampling import SobolQMCNormalSampler  # noqa: PLC0415 (heavy; loaded only when used)

        fitted = self._prepare_model_step(n)
        bounds = self._bounds(fitted)
        with torch.random.fork_rng(devices=[]), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.manual_seed(self._seed_for(n, "acq"))
            sampler = SobolQMCNormalSampler(
                sample_shape=torch.Size([self.config.mc_samples]), seed=self._seed_for(n, "mc")
            )
            # the baseline: the observed points with the best posterior means (the others have
            # no chance of being the incumbent), then BoTorch's own pruning among those
            top = np.argsort(-fitted["post_mean"], kind="stable")[: self.config.baseline_points]
            acq = qLogNoisyExpectedImprovement(
                fitted["model"],
                X_baseline=fitted["X"][np.sort(top)],
                sampler=sampler,
                prune_baseline=True,
                X_pending=None
                if pending is None
                else torch.tensor(pending.reshape(-1, self.dim), dtype=torch.float64),
            )
            cand, _ = optimize_acqf(
                acq,
                bounds=torch.tensor(bounds, dtype=torch.float64),
                q=1,
                num_restarts=self.config.num_restarts,
                raw_samples=self.config.raw_samples,
                options={
                    "maxiter": self.config.acq_maxiter,
                    "seed": self._seed_for(n, "ic"),
                    "init_batch_limit": _RAW_BATCH,
                },
                retry_on_optimization_warning=False,
                gen_candidates=_gen_candidates,
            )
        u = cand.detach().numpy().reshape(-1).astype(np.float64)
        if not np.all(np.isfinite(u)):  # never hand out a non-finite action
            assert self._centre is not None  # set by _prepare_model_step
            u = self._centre.copy()
        return np.clip(u, bounds[0], bounds[1])

    def _bounds(self, fitted: dict[str, Any]) -> np.ndarray:
        if not self.config.trust_region:
            return np.stack([np.zeros(self.dim), np.ones(self.dim)])
        ls = np.asarray(fitted["hyper"]["lengthscale"], dtype=float).reshape(-1)
        w = ls / np.exp(np.mean(np.log(ls)))
        half = 0.5 * self._tr["length"] * w
        lo = np.clip(self._centre - half, 0.0, 1.0)
        hi = np.clip(self._centre + half, 0.0, 1.0)
        hi = np.maximum(hi, lo + 1e-9)
        return np.stack([lo, np.minimum(hi, 1.0)])

    def _update_trust_region(self, n: int, fitted: dict[str, Any]) -> None:
        """Judge the last episode (if it was a model-based one) and resize the box."""
        if n <= self.n_init:
            return
        tr = self._tr
        if fitted["best"] == n - 1:
            tr["succ"], tr["fail"] = tr["succ"] + 1, 0
        else:
            tr["succ"], tr["fail"] = 0, tr["fail"] + 1
        if tr["succ"] >= self.config.tr_success_tol:
            tr["length"] = min(2.0 * tr["length"], self.config.tr_length_max)
            tr["succ"] = 0
        elif tr["fail"] >= self.failure_tol:
            tr["length"] = tr["length"] / 2.0
            tr["fail"] = 0
        if tr["length"] < self.config.tr_length_min:
            tr["length"] = self.config.tr_length_init
            tr["succ"] = tr["fail"] = 0
            tr["restarts"] += 1

    def tell(self, z: np.ndarray, reward: float) -> None:
        if self._outstanding is None:
            raise RuntimeError("tell() without a preceding ask()")
        z = np.asarray(z, dtype=float)
        if z.shape != (self.dim,):
            raise ValueError(f"tell(): z has shape {z.shape}, expected ({self.dim},)")
        if not np.all(np.isfinite(z)) or np.any(np.abs(z) > 1.0):
            raise ValueError("tell(): z must be finite and inside [-1, 1]")
        if not np.array_equal(z, np.clip(2.0 * self._outstanding - 1.0, -1.0, 1.0)):
            # the action evaluated was not the one asked (a run resumed with --force): the model
            # learns from what was evaluated
            self._outstanding = (z + 1.0) / 2.0
        reward = float(reward)
        if not math.isfinite(reward):
            raise ValueError(f"tell(): reward must be finite, got {reward!r}")
        n = len(self._Y)
        if self._cache is not None and self._cache[0] == n and n >= self.n_init:
            self._hyper_init = self._cache[1]["hyper"]
        self._U = np.vstack([self._U, self._outstanding[None, :]])
        self._Y = np.append(self._Y, reward)
        self._outstanding = self._ahead.pop(0) if self._ahead else None
        self._cache = None

    def recommend(self) -> np.ndarray:
        n = len(self._Y)
        if n == 0:
            return np.zeros(self.dim)
        if n < 2:
            return np.clip(2.0 * self._U[0] - 1.0, -1.0, 1.0)
        with _one_torch_thread():
            best = self._fit()["best"]
        return np.clip(2.0 * self._U[best] - 1.0, -1.0, 1.0)

    # ---- checkpoint ---------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "kind": "bo",
            "dim": self.dim,
            "seed": self.seed,
            "n_init": self.n_init,
            "U": self._U.copy(),
            "Y": self._Y.copy(),
            "outstanding": None if self._outstanding is None else self._outstanding.copy(),
            "ahead": [u.copy() for u in self._ahead],
            "judged_n": self._judged_n,
            "hyper_init": None
            if self._hyper_init is None
            else {k: v.copy() for k, v in self._hyper_init.items()},
            "tr": dict(self._tr),
            "centre": None if self._centre is None else self._centre.copy(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("kind") != "bo" or int(state.get("dim", -1)) != self.dim:
            raise ValueError(
                f"not a BO state for dim {self.dim} (kind={state.get('kind')!r}, "
                f"dim={state.get('dim')!r})"
            )
        if int(state["n_init"]) != self.n_init:
            raise ValueError(f"BO state has n_init {state['n_init']}, this optimiser {self.n_init}")
        self._U = np.asarray(state["U"], dtype=float).reshape(-1, self.dim).copy()
        self._Y = np.asarray(state["Y"], dtype=float).reshape(-1).copy()
        out = state["outstanding"]
        self._outstanding = None if out is None else np.asarray(out, dtype=float).copy()
        # absent in checkpoints from before asking ahead
        self._ahead = [np.asarray(u, dtype=float).copy() for u in state.get("ahead") or []]
        judged = state.get("judged_n")
        self._judged_n = None if judged is None else int(judged)
        hyper = state["hyper_init"]
        self._hyper_init = (
            None
            if hyper is None
            else {k: np.asarray(v, dtype=float).copy() for k, v in hyper.items()}
        )
        self._tr = dict(state["tr"])
        centre = state["centre"]
        self._centre = None if centre is None else np.asarray(centre, dtype=float).copy()
        self._cache = None
