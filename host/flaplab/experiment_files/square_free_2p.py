"""Report 5.3.1 / table 5.1 / figures 5.7-5.8: square-wave fit with the frequency in the action,
reward over two periods of the square wave (-2 pi <= t <= 2 pi) "to encourage correct periodicity".

As square_free_1p, except the reward window covers two periods. This forces a frequency close to
the square wave's own (the one-period fit of figure 5.6 drifts far from it), but the window is
still finite: a frequency about 1.5 % lower fits these two periods slightly better than the
truncated series at 1/(2 pi) Hz (measured: -0.836 at 0.1568 Hz against
SquareWave(periods=2).optimum_reward(5) = -0.9225 rad^2 s), so here too the series is a reference
value, not an upper bound.
"""

import dataclasses

from flaplab.experiments import load_experiment

BASE = load_experiment("square_free_1p")

EXPERIMENT = BASE.replace(
    name="square_free_2p",
    source="report 5.3.1, table 5.1, figures 5.7-5.8",
    reward=dataclasses.replace(BASE.reward, periods=2),
)
