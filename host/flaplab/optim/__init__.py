"""Ask/tell optimisers over the normalised action z in [-1, 1]^dim (see base.py for the contract).

REGISTRY maps an optimiser's name to (ConfigClass, OptimiserClass); experiments name their
optimiser and give its typed config, and flaplab.train builds it with

    config_cls, opt_cls = REGISTRY[name]
    opt = opt_cls(config, dim=space.dim, seed=seed, budget=episodes)

  "random"  random search (random_search.py)              [host]
  "ac"      the report's actor-critic, Algorithm 1 (actor_critic.py)   [host]
  "cmaes", "bo"  CMA-ES and Bayesian optimisation (cmaes.py, bo.py)    [optim]
  "twin"    twin-assisted: the identified twin and the rig together (flaplab.twin)  [twin]

Modules are imported when first looked up, so `import flaplab.optim` does not pull in torch.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping

from .base import AskQueue, Optimiser, OptimiserConfig

# name -> (module, config class name, optimiser class name). Add a row for a new optimiser.
_ENTRIES: dict[str, tuple[str, str, str]] = {
    "random": ("flaplab.optim.random_search", "RandomSearchConfig", "RandomSearch"),
    "ac": ("flaplab.optim.actor_critic", "ActorCriticConfig", "ActorCritic"),
    "cmaes": ("flaplab.optim.cmaes", "CMAESConfig", "CMAES"),
    "bo": ("flaplab.optim.bo", "BOConfig", "BayesOpt"),
    "twin": ("flaplab.twin", "TwinConfig", "TwinAssisted"),
}


class _Registry(Mapping):
    """dict-like: REGISTRY[name] -> (ConfigClass, OptimiserClass), imported on first access."""

    def __getitem__(self, name: str) -> tuple[type[OptimiserConfig], type[Optimiser]]:
        if name not in _ENTRIES:
            raise KeyError(name)
        module, cfg, opt = _ENTRIES[name]
        mod = importlib.import_module(module)
        return getattr(mod, cfg), getattr(mod, opt)

    def __iter__(self) -> Iterator[str]:
        return iter(_ENTRIES)

    def __len__(self) -> int:
        return len(_ENTRIES)


REGISTRY: Mapping[str, tuple[type[OptimiserConfig], type[Optimiser]]] = _Registry()

__all__ = ["AskQueue", "Optimiser", "OptimiserConfig", "REGISTRY"]
