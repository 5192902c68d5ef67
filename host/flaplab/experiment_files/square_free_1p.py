"""Report 5.3.1 / table 5.1 / figures 5.5-5.6: square-wave fit with the frequency in the action,
reward over one period of the square wave (0 <= t <= 2 pi).

As square_fixed, except:
  - the fundamental frequency is an action parameter (12 parameters);
  - 6,000 episodes: "Simulation time was increased [to] 6000 to get the reasonable performance".

Choice where the report is silent: frequency bounds of one octave either side of the square
wave's 1/(2 pi) Hz, [0.5, 2] / (2 pi) Hz, wide enough that the optimiser must find the frequency.
With a free frequency over one period, a frequency other than the square wave's can fit the
window better than the truncated series (the report's figure 5.6), so SquareWave.optimum_reward is
a reference value here, not an upper bound.
"""

import dataclasses

from flaplab.experiments import SQUARE_PERIOD_S, load_experiment

F0_HZ = 1.0 / SQUARE_PERIOD_S
BASE = load_experiment("square_fixed")

EXPERIMENT = BASE.replace(
    name="square_free_1p",
    source="report 5.3.1, table 5.1, figures 5.5-5.6",
    action=dataclasses.replace(
        BASE.action, frequency_hz=None, frequency_bounds_hz=(0.5 * F0_HZ, 2.0 * F0_HZ)
    ),
    episodes=6000,
)
