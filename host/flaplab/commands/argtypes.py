"""argparse types of the commands' numbers: a bad value is one clear line before anything runs.

p.add_argument("--seed", type=seed)            # an integer in [0, 2**32)
p.add_argument("--episodes", type=positive_int)
p.add_argument("--speed", type=positive_float)
"""

from __future__ import annotations

import argparse
import math


def _int(text: str) -> int:
    try:
        return int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"an integer is required, got {text!r}") from None


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a number is required, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"a finite number is required, got {text!r}")
    return value


def seed(text: str) -> int:
    """A seed: an integer in [0, 2**32) (numpy's and torch's seeds, the SIL's, the runs')."""
    value = _int(text)
    if not 0 <= value < 2**32:
        raise argparse.ArgumentTypeError(f"a seed is an integer in [0, 2**32), got {value}")
    return value


def positive_int(text: str) -> int:
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def nonnegative_float(text: str) -> float:
    value = _float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def positive_float(text: str) -> float:
    value = _float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def probability(text: str) -> float:
    value = _float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"a probability in [0, 1] is required, got {text}")
    return value


def speed(text: str) -> float:
    """A pacing factor (simulated seconds per wall second): > 0; no pacing is its own flag."""
    value = _float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0 (--free runs without pacing), got {text}")
    return value
