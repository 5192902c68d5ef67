"""The SIL emulator: the real firmware core (build/sil/libflaplab_sil.so) in lockstep with the
rig model, on a simulated clock.

  flaplab_sim.sil.port      SilPort: the pyserial port behind sil:// URLs (options, faults, clock)
  flaplab_sim.sil.pty       PtyServer: the same on a pseudo-terminal (`flaplab sil`)
  flaplab_sim.sil.native    SilDevice: the ctypes binding of sil_api.h

Submodules load the native library and numba only when used.
"""
