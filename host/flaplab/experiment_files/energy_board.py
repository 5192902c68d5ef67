"""Report 5.3.2 / table 5.2 / figures 5.9-5.11: minimise the energy of one flapping period on a
real Mechaduino rig, with the table's real-setup scalars (reward scalar 1, punishment scalar 10).

Everything else as energy_sil (same action space, network, learning rates, episodes, frequency
choice and its reason). Run it with `flaplab train energy_board --rig /dev/ttyACM0`: the report
needed 4-5 supervised hours for the 1,300 episodes; `flaplab resume RUN` continues after any stop.
A faulted episode (tracking or position limit, watchdog) stops the run: inspect the rig, then
`flaplab resume RUN --clear-faults`.
"""

from flaplab.experiments import ControllerSettings, load_experiment
from flaplab.rewards import Energy, Punishment

BASE = load_experiment("energy_sil")

EXPERIMENT = BASE.replace(
    name="energy_board",
    source="report 5.3.2, table 5.2 (real setup), figures 5.9-5.11",
    reward=Energy(reward_scalar=1.0),
    punishment=Punishment(constant=70.0, scalar_per_deg=10.0),
    rig="board",
    sil_options="",
    controller=ControllerSettings(telemetry_decimation=65),  # the board's own gains and limits
    on_fault="stop",
    checkpoint_every=10,
)
