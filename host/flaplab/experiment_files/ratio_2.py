"""Report 5.3.3 / table 5.3 (II) / figure 5.13: the ratio of eq. 5.9 with the small coefficient
limits (q1 40 deg, q2 40 deg), "to evaluate the learning performance without running out of
bounds", on the SIL.

As ratio_1 except the coefficient limits of both axes are 40 deg (q2's DC limit stays 20 deg).
The appendix-A variants (a1_low_noise, a2_low_policy_lr, a3_high_noise_small_batch) and
figure 5.14 (ratio_2_high_noise) start from this experiment.
"""

import dataclasses

from flaplab.experiments import load_experiment

BASE = load_experiment("ratio_1")

EXPERIMENT = BASE.replace(
    name="ratio_2",
    source="report 5.3.3, table 5.3 (II), figure 5.13",
    action=dataclasses.replace(
        BASE.action,
        q1=dataclasses.replace(BASE.action.q1, coeff_limit_deg=40.0),
        q2=dataclasses.replace(BASE.action.q2, coeff_limit_deg=40.0),
    ),
)
