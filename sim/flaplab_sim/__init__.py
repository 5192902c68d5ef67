"""flaplab_sim: the digital rig.

  flaplab_sim.rig       the 2-DoF placeholder rig of the report's appendix B (one implementation)
  flaplab_sim.pendulum  the 1-DoF pendulum of chapter 4 (one implementation)
  flaplab_sim.peer      the report's way: an episode with scipy's integrator on the rig model
  flaplab_sim.sil       the SIL emulator: the real firmware core in lockstep with a plant,
                        reachable as a pyserial URL (sil://...) or on a pseudo-terminal

flaplab_sim sits below the host package `flaplab` and imports nothing from it. Importing
flaplab_sim (flaplab.link does when it opens a URL) registers the sil:// URL handler with
pyserial; it imports nothing heavy (numba is loaded only when a model is used).
"""

import serial as _serial

_HANDLERS = "flaplab_sim.sil.urlhandler"
if _HANDLERS not in _serial.protocol_handler_packages:
    _serial.protocol_handler_packages.append(_HANDLERS)
