"""Report 5.4.3 / figure 5.14: ratio experiment II with "maximum noise values of 0.8 times the
maximum parameter values; the rest of the hyperparameters are the same as in the runs from
Figure 5.13". The report's best actor-critic variant on the ratio (and still worse than its own
random warm-up)."""

import dataclasses

from flaplab.experiments import load_experiment

BASE = load_experiment("ratio_2")

EXPERIMENT = BASE.replace(
    name="ratio_2_high_noise",
    source="report 5.4.3, figure 5.14 (ratio II, noise scalar 0.8)",
    optimiser_config=dataclasses.replace(BASE.optimiser_config, noise_scalar=0.8),
)
