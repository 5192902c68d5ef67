"""Report appendix A.3 / figure A.3: ratio experiment II with a noise scalar of 0.8 (as figure
5.14) and the batch size "reduced to 64 to match the original DDPG paper"."""

import dataclasses

from flaplab.experiments import load_experiment

BASE = load_experiment("ratio_2")

EXPERIMENT = BASE.replace(
    name="a3_high_noise_small_batch",
    source="report appendix A.3, figure A.3 (ratio II, noise scalar 0.8, batch 64)",
    optimiser_config=dataclasses.replace(BASE.optimiser_config, noise_scalar=0.8, batch_size=64),
)
