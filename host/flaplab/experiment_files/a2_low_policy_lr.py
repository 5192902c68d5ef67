"""Report appendix A.2 / figure A.2: ratio experiment II with the policy learning rate "decreased
from 0.15 to 0.001".

Choice where the report is ambiguous: A.2 says the rate of "Section A.1" is lowered; A.1 differs
from ratio II only by its noise, and A.2 does not mention the noise, so this variant keeps ratio
II's noise scalar of 0.3 and changes only the policy learning rate."""

import dataclasses

from flaplab.experiments import load_experiment

BASE = load_experiment("ratio_2")

EXPERIMENT = BASE.replace(
    name="a2_low_policy_lr",
    source="report appendix A.2, figure A.2 (ratio II, policy learning rate 0.001)",
    optimiser_config=dataclasses.replace(BASE.optimiser_config, actor_lr=1e-3),
)
