"""Shared helpers of the host tests: small experiments written as files, like a user's."""

import textwrap

import pytest

SMALL_SQUARE = """
import dataclasses
from flaplab.experiments import load_experiment

BASE = load_experiment("square_fixed")
EXPERIMENT = BASE.replace(
    name="{name}",
    episodes={episodes},
    checkpoint_every={checkpoint_every},
    optimiser_config=dataclasses.replace(
        BASE.optimiser_config, critic_layers=(32, 32), batch_size=32, buffer_size=200,
        warmup_episodes={warmup}
    ),
)
"""


@pytest.fixture
def small_square(tmp_path):
    """Write a shortened square_fixed experiment file; returns its path."""

    def make(name="small_square", episodes=120, checkpoint_every=9, warmup=30):
        p = tmp_path / f"{name}.py"
        p.write_text(
            textwrap.dedent(
                SMALL_SQUARE.format(
                    name=name, episodes=episodes, checkpoint_every=checkpoint_every, warmup=warmup
                )
            )
        )
        return p

    return make
