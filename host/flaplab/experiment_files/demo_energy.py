"""`make demo`: a short energy-minimisation run on the SIL (report 5.3.2, shortened to minutes).

energy_sil with a budget a demo can afford: 600 episodes (about half a minute of SIL time on two
busy cores), of which the first 200 are the random warm-up (the report: 500 of 1,300), so the
noise still decays linearly to 0 at the last episode and the reward curve shows the learning
phase after the warm-up, as the report's figure 5.9 does. Every other setting is
energy_sil's (action space, reward and punishment scalars, network, learning rates, frequency).
"""

import dataclasses

from flaplab.experiments import load_experiment

BASE = load_experiment("energy_sil")

EXPERIMENT = BASE.replace(
    name="demo_energy",
    source="report 5.3.2, table 5.2 (simulation), shortened for the demo",
    optimiser_config=dataclasses.replace(BASE.optimiser_config, warmup_episodes=200),
    episodes=600,
    checkpoint_every=25,
)
