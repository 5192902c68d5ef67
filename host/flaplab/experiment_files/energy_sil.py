"""Report 5.3.2 / table 5.2 / figures 5.9-5.11: minimise the energy of one flapping period, on the
SIL (the simulated placeholder rig), with the table's simulation scalars.

Reward: -5 * integral |i| dt over the recorded period [A s] (i = effort u * 8.6 mA/count, see
flaplab.rewards). Out of bounds (whole-period |q1| > 180 deg or |q2| > 90 deg, the firmware's
rule): never run, reward -(70 + 4 * degrees out of bounds). Episode: blend in, half a period
unrecorded, one period recorded ("1.5 period to be executed per episode").

Choices where the report is silent:
  - frequency fixed at 0.5 Hz: the report gives none for this experiment; 0.5 Hz is inside the
    0.25-1 Hz band it allows in the ratio experiment (table 5.3) and slow enough for the
    controller to follow 90-deg flaps closely (about 0.08 rad at 0.5 Hz on the SIL), so the reward
    measures the motion rather than tracking faults.
  - noise: the table's 0.3 x output limits, uniform (see flaplab.optim.actor_critic).
  - controller: the device's own gains (the firmware defaults are tuned for this rig with its
    wing: flaplab_sim.rig.matched_gains, a 6 Hz loop; the stock Mechaduino gains would
    limit-cycle), its own gravity gain and limits, telemetry at 100 Hz (decimation 65 of 6.5 kHz).
  - tracking limit 3 rad (the device's default is 1 rad): a random action of table 5.2 with large
    high harmonics is in bounds but faster than the 6-Hz loop can follow; with a 1 rad limit
    nearly every such episode ends in a TRACKING_LIMIT fault and the optimiser sees a flat
    punishment instead of the energy the motion costs. The report scored every in-bounds action
    it ran, so the SIL lets them run (the position limit still applies). A board keeps its own
    limit (energy_board).
  - faults that still happen (the position limit after a large overshoot) end the episode; on
    the SIL it is recorded with the minimum punishment (-70, as an action that could not be
    executed) and the session clears that fault itself (on_fault="punish"); on a board a fault
    stops the run for a human to look.
"""

from flaplab.action import ActionSpace, AxisSpec
from flaplab.experiments import (
    Q1_LIMIT_DEG,
    Q2_LIMIT_DEG,
    ControllerSettings,
    EpisodeTiming,
    Experiment,
)
from flaplab.optim.actor_critic import ActorCriticConfig
from flaplab.rewards import Energy, Punishment

EXPERIMENT = Experiment(
    name="energy_sil",
    source="report 5.3.2, table 5.2 (simulation), figures 5.9-5.11",
    action=ActionSpace(
        q1=AxisSpec(
            harmonics=7, coeff_limit_deg=90.0, dc_limit_deg=0.0, position_limit_deg=Q1_LIMIT_DEG
        ),
        q2=AxisSpec(
            harmonics=7, coeff_limit_deg=20.0, dc_limit_deg=20.0, position_limit_deg=Q2_LIMIT_DEG
        ),
        frequency_hz=0.5,
    ),
    reward=Energy(reward_scalar=5.0),
    punishment=Punishment(constant=70.0, scalar_per_deg=4.0),
    optimiser="ac",
    optimiser_config=ActorCriticConfig(
        critic_layers=(400, 300, 300),
        critic_lr=1e-2,
        actor_lr=5e-3,
        batch_size=1000,
        buffer_size=5000,
        warmup_episodes=500,
        noise_scalar=0.3,
    ),
    episodes=1300,
    seed=0,
    rig="sil",
    sil_options="noise=1",
    controller=ControllerSettings(
        tracking_limit_rad=3.0,  # let fast in-bounds motions run and be scored (see the docstring)
        telemetry_decimation=65,
    ),
    episode_timing=EpisodeTiming(unrecorded_half_periods=1, recorded_periods=1),
    on_fault="punish",
    checkpoint_every=25,
)
