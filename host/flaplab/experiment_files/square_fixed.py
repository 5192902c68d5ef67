"""Report 5.3.1 / table 5.1 / figures 5.3-5.4: fit the action to a square wave, fixed frequency.

No rig: the reward is eq. 5.8, minus the exact integral of |S(t) - P(t)|^2 over one period of the
square wave, with P the q1 trajectory of the action at the square wave's own frequency. The
optimum is known exactly: the square wave's Fourier series truncated at 5 harmonics
(flaplab.rewards.SquareWave.optimum_reward(5) = -0.4613 rad^2 s).

Choices where the report is silent:
  - period 2 pi s: the report plots the square wave over 0 <= t <= 2 pi (figure 5.4).
  - amplitude 60 deg: the largest round value whose optimum lies inside the 85 deg coefficient
    limit of table 5.1 (b_1 = 4A/pi = 76.4 deg), so the exact optimum is reachable.
  - "number of coefficients 5" is read as 5 harmonics (a0 + 5 cosine/sine pairs = 11 parameters),
    the same reading as tables 5.2-5.3 where it must mean harmonics per axis.
  - one axis: the shape fit has no second axis (q2 stays at 0 and is not part of the action).
  - noise scalar 0.3: table 5.1 gives none; tables 5.2-5.3 use 0.3 for the same algorithm.
"""

from flaplab.action import ActionSpace, AxisSpec
from flaplab.experiments import SQUARE_PERIOD_S, Experiment
from flaplab.optim.actor_critic import ActorCriticConfig
from flaplab.rewards import SquareWave

EXPERIMENT = Experiment(
    name="square_fixed",
    source="report 5.3.1, table 5.1, figures 5.3-5.4",
    action=ActionSpace(
        q1=AxisSpec(harmonics=5, coeff_limit_deg=85.0, dc_limit_deg=85.0, position_limit_deg=None),
        frequency_hz=1.0 / SQUARE_PERIOD_S,
    ),
    reward=SquareWave(amplitude_deg=60.0, period_s=SQUARE_PERIOD_S, periods=1),
    optimiser="ac",
    optimiser_config=ActorCriticConfig(
        critic_layers=(300, 500, 300),
        critic_lr=1e-2,
        actor_lr=5e-3,
        batch_size=512,
        buffer_size=1500,
        warmup_episodes=500,
        noise_scalar=0.3,
    ),
    episodes=1500,
    seed=0,
    rig="shape",
    checkpoint_every=100,
)
