"""Report 5.3.3 / table 5.3 (I) / figure 5.12: maximise the ratio of eq. 5.9, integral(u dt) /
integral(u^2 dt), with the large coefficient limits (q1 90 deg, q2 20 deg), on the SIL.

Reward: 3 * integral(i dt) / integral(i^2 dt) over the recorded period [1/A]
(i = u * 8.6 mA/count). Out of bounds: never run, reward -(1 + 0.0025 * degrees out).
Four harmonics per axis, q1 DC fixed at 0, q2 DC within 20 deg, frequency in the action between
0.25 and 1 Hz. The report ran it in simulation only.

"Hyperparameter values are largely the same as in the energy minimisation experiment": this file
is energy_sil with what table 5.3 changes (reward and punishment, policy learning rate, buffer,
episodes, harmonics, the frequency in the action); its other choices are energy_sil's (noise
distribution, the device's own gains, the 3 rad tracking limit, telemetry at 100 Hz). The ratio
is scale-degenerate (u -> c u divides it by c).
"""

import dataclasses

from flaplab.action import ActionSpace, AxisSpec
from flaplab.experiments import Q1_LIMIT_DEG, Q2_LIMIT_DEG, load_experiment
from flaplab.rewards import Punishment, Ratio

BASE = load_experiment("energy_sil")

EXPERIMENT = BASE.replace(
    name="ratio_1",
    source="report 5.3.3, table 5.3 (I), figure 5.12",
    action=ActionSpace(
        q1=AxisSpec(
            harmonics=4, coeff_limit_deg=90.0, dc_limit_deg=0.0, position_limit_deg=Q1_LIMIT_DEG
        ),
        q2=AxisSpec(
            harmonics=4, coeff_limit_deg=20.0, dc_limit_deg=20.0, position_limit_deg=Q2_LIMIT_DEG
        ),
        frequency_bounds_hz=(0.25, 1.0),
    ),
    reward=Ratio(reward_scalar=3.0),
    punishment=Punishment(constant=1.0, scalar_per_deg=0.0025),
    optimiser_config=dataclasses.replace(BASE.optimiser_config, actor_lr=1.5e-1, buffer_size=6000),
    episodes=6000,
    checkpoint_every=50,
)
