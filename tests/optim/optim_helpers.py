"""Shared pieces of the optimiser tests: synthetic objectives, a driver, cheap configs."""

from __future__ import annotations

import io

import numpy as np
import torch

from flaplab.optim.bo import BOConfig
from flaplab.optim.cmaes import CMAESConfig

#: BO settings that keep a test episode well under 0.1 s (the method is the same, only smaller).
FAST_BO = BOConfig(
    n_init=6, num_restarts=2, raw_samples=32, acq_maxiter=10, fit_maxiter=15, mc_samples=16
)
FAST_CMAES = CMAESConfig()


def sphere(centre: np.ndarray):
    """Reward -|z - centre|^2 (maximum 0 at centre)."""
    centre = np.asarray(centre, dtype=float)

    def f(z: np.ndarray) -> float:
        return -float(np.sum((np.asarray(z) - centre) ** 2))

    return f


def noisy(f, sd: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    return lambda z: f(z) + sd * float(rng.standard_normal())


def drive(opt, f, n: int, record: list | None = None, every: int = 1):
    """n ask/tell rounds; returns the asked points (n, dim). With `record`, the recommendation
    after every `every`-th tell (and after the last) is appended to it."""
    asks = []
    for i in range(n):
        z = opt.ask()
        asks.append(z.copy())
        opt.tell(z, f(z))
        if record is not None and ((i + 1) % every == 0 or i == n - 1):
            record.append(opt.recommend().copy())
    return np.array(asks)


def through_torch_save(state):
    """The state as a run checkpoint stores it (torch.save / torch.load of plain data)."""
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=False)
