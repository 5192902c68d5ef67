"""The A4954 dual H-bridge and the Nema 17 stepper behind it (Mechaduino v0.1/v0.2).

Driver (Allegro A4954 datasheet, "Control logic" table): per bridge, IN1/IN2 = 1/0 forward,
0/1 reverse, 0/0 coast, 1/1 brake; the bridge chops to hold the coil current at
VREF / (10 R_sense). On the Mechaduino VREF is the TCC PWM through an RC filter, and one PWM
count is `COUNT_AMPS` (8.6 mA, flaplab_sim.rig): coil current = sign x duty counts x 8.6 mA.
The current follows a change within the chopping period (microseconds): it is taken as
instantaneous, so "no current" means the bridge is coasting or braking, or VREF is 0.

Motor: a two-phase hybrid stepper with 50 rotor teeth (200 full steps), its rotor electrical
angle phi = 50 (q1 + rotor_offset). The stator field of currents (i_a, i_b) = I (sin psi, cos psi)
pulls the rotor with torque k_t I sin(psi - phi) = k_t (i_a cos phi - i_b sin phi), so a current
vector at psi settles the rotor at phi = psi (a full step every 90 electrical degrees) and one
90 degrees ahead gives the most torque. The torque goes to the one rig plant as the equivalent
driver effort (torque / the plant's N m per count), so the plant's own torque constant applies.
Detent torque and back-EMF are not modelled. `reversed_coils` swaps the two coils (a board wired
with A and B crossed: the motor runs backwards), for the bring-up doctor's tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..rig import COUNT_AMPS

POLE_PAIRS = 50


@dataclass
class Bridge:
    in_a: int  # PORT A bit of the "forward" input
    in_b: int  # PORT A bit of the "reverse" input

    def sign(self, pins: int) -> int:
        a, b = bool(pins & self.in_a), bool(pins & self.in_b)
        if a and not b:
            return 1
        if b and not a:
            return -1
        return 0  # coast or brake: the current decays to 0


class StepperDrive:
    """The two bridges, their VREF channels and the motor's torque."""

    def __init__(self, port_a, vref_a, vref_b, bits: tuple[int, int, int, int],
                 rotor_offset_rad: float = 0.0) -> None:  # fmt: skip
        self.port_a = port_a  # PORT group A
        self.vref_a = vref_a  # () -> duty counts of coil A's VREF
        self.vref_b = vref_b
        self.bridge_a = Bridge(bits[0], bits[1])
        self.bridge_b = Bridge(bits[2], bits[3])
        self.rotor_offset_rad = rotor_offset_rad
        self.reversed_coils = False

    def currents_a(self) -> tuple[float, float]:
        """(i_a, i_b) in amperes, as the coils carry them now."""
        pins = self.port_a.driven()
        ia = self.bridge_a.sign(pins) * self.vref_a() * COUNT_AMPS
        ib = self.bridge_b.sign(pins) * self.vref_b() * COUNT_AMPS
        if self.reversed_coils:
            ia, ib = ib, ia
        return ia, ib

    def effort_counts(self, q1_rad: float) -> float:
        """The motor's torque at shaft angle q1 as the plant's equivalent effort (counts)."""
        ia, ib = self.currents_a()
        if ia == 0.0 and ib == 0.0:
            return 0.0
        phi = POLE_PAIRS * (q1_rad + self.rotor_offset_rad)
        return (ia * math.cos(phi) - ib * math.sin(phi)) / COUNT_AMPS
