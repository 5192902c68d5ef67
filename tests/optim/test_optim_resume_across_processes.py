"""A checkpoint restored in another process asks exactly what the uninterrupted run asks.

A resumed run is always another process than the one that saved the checkpoint, and Python
salts the hash of str and bytes per process (PYTHONHASHSEED). cma keys its archive of handed-out
solutions by such a hash, so a CMA-ES state unpickled elsewhere used to take another step at
the next generation ("replaying episode N: the optimiser asks a different action"). Here every
optimiser whose state is Python objects (CMA-ES, random search) is stopped in one process (hash
seed 1) and continued in another (hash seed 2); both halves together must ask what one
uninterrupted run asks. (The torch-based ones, ac and bo, cross processes in the run-level
SIGKILL test of tests/host.)
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys

import numpy as np

from flaplab.optim import REGISTRY

DIM, SEED, BUDGET = 5, 4, 80
#: (steps before the stop, steps after): CMA-ES crosses generations after the stop
STEPS = {"random": (13, 9), "cmaes": (23, 20)}
#: the optimum lies outside the box in most coordinates, so CMA-ES's boundary mapping matters
CENTRE = np.array([1.7, -2.0, 0.99, 1.0, -1.3])

HALF = r"""
import json, pickle, sys
import numpy as np
sys.path.insert(0, {tests!r})
from test_optim_resume_across_processes import drive_half
mode, path = sys.argv[1], sys.argv[2]
drive_half(mode, path)
"""


def objective(k: int, z: np.ndarray) -> float:
    """Reward of the k-th episode: a sphere plus noise fixed by k (the same in every process)."""
    noise = np.random.default_rng(1000 + k).standard_normal()
    return -float(np.sum((z - CENTRE) ** 2)) + 0.05 * float(noise)


def make(name: str):
    config_cls, cls = REGISTRY[name]
    return cls(config_cls(), dim=DIM, seed=SEED, budget=BUDGET)


def drive(opt, start: int, n: int) -> list[list[float]]:
    asks = []
    for k in range(start, start + n):
        z = opt.ask()
        asks.append([float(v) for v in z])
        opt.tell(z, objective(k, z))
    return asks


def drive_half(mode: str, path: str) -> None:
    """In a subprocess: 'first' runs each optimiser to its stop and pickles its state as a run
    checkpoint does; 'second' restores those states and records the asks that follow."""
    if mode == "first":
        states = {}
        for name, (before, _) in STEPS.items():
            opt = make(name)
            drive(opt, 0, before)
            states[name] = opt.state_dict()
        with open(path, "wb") as f:
            pickle.dump(states, f, protocol=pickle.HIGHEST_PROTOCOL)
        return
    with open(path, "rb") as f:
        states = pickle.load(f)
    out = {}
    for name, (before, after) in STEPS.items():
        opt = make(name)
        opt.load_state_dict(states[name])
        out[name] = drive(opt, before, after)
    with open(path + ".json", "w") as f:
        json.dump(out, f)


def test_every_optimiser_continues_in_another_process_exactly_as_it_would_have(tmp_path):
    here = os.path.dirname(os.path.abspath(__file__))
    script = HALF.format(tests=here)
    state = str(tmp_path / "states.pkl")
    for mode, hash_seed in (("first", "1"), ("second", "2")):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        res = subprocess.run(
            [sys.executable, "-c", script, mode, state],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert res.returncode == 0, res.stderr[-2000:]
    with open(state + ".json") as f:
        continued = json.load(f)
    for name, (before, after) in STEPS.items():
        reference = drive(make(name), 0, before + after)[before:]
        np.testing.assert_array_equal(
            np.array(continued[name]), np.array(reference), err_msg=f"optimiser {name}"
        )
