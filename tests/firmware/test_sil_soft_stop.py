"""The soft stop after a fault of the motion, on the SIL's rig plant (the real firmware core):
a healthy loop braking the wing's swing is not cut as a RUNAWAY (SPEC 6.4)."""

from __future__ import annotations

import numpy as np
from fwlib import RATE_HZ, SilDevice

from flaplab import protocol as P

TRACKING_LIMIT = 1 << int(P.FaultBit.TRACKING_LIMIT)
RUNAWAY = 1 << int(P.FaultBit.RUNAWAY)
WINDOW = round(0.1 * RATE_HZ)  # RUNAWAY's window (kRunawayWindowS)

#: an action ratio_2's Bayesian optimisation chose (bench/rig.py, seed 1, episode 4): 0.73 Hz,
#: four harmonics per axis; on the device's own gains with ratio_2's 3 rad tracking limit it
#: faults TRACKING_LIMIT in SETTLE with the wing 1.8 rad out, swinging
AGGRESSIVE_HZ = 0.72979
AGGRESSIVE_Q1 = [0.0, -0.41674, 0.15087, 0.05229, 0.54519, -0.61871, 0.60942, 0.68487, 0.37277]
AGGRESSIVE_Q2 = [-0.13182, 0.31556, -0.50359, -0.40244, -0.19021, 0.47953, 0.06299, 0.00864]
AGGRESSIVE_Q2 = AGGRESSIVE_Q2 + [0.47657]


def load(dev: SilDevice, episode_id: int, freq: float, q1: list[float], q2: list[float]):
    pad = [0.0] * (P.COEFFS_PER_AXIS - len(q1))
    return dev.request(
        P.LoadTrajectory(
            episode_id=episode_id,
            frequency_hz=freq,
            unrecorded_half_periods=1,
            recorded_periods=1,
            reserved=0,
            q1_coeffs_rad=q1 + pad,
            q2_coeffs_rad=q2 + pad,
        )
    )


def ratio_2_device() -> SilDevice:
    dev = SilDevice()
    dev.run(1)
    dev.take(P.Hello)
    base = dev.request(P.GetConfig())
    values = {f.name: getattr(base, f.name) for f in P.SetConfig.SPEC.fields}
    values.update(tracking_limit_rad=3.0, blend_s=1.0)
    assert isinstance(dev.request(P.SetConfig(**values)), P.Ack)
    return dev


def run_traced(dev: SilDevice, ticks: int) -> np.ndarray:
    """ticks ticks with a keepalive every 500: (q1, q1_ref, u, state, faults) per tick."""
    out = []
    for _ in range(0, ticks, 500):
        recs = dev.run(500, trace=True)
        out += [(r.q1_meas_rad, r.q1_ref_rad, r.u_counts, r.state, r.faults) for r in recs]
        dev.request(P.Ping(token=0))
    return np.array(out)


def fault_of_the_aggressive_action(dev: SilDevice) -> tuple[np.ndarray, int]:
    """The aggressive action's episode up to its fault and 1.5 s on: the trace, the fault's tick."""
    assert isinstance(load(dev, 1, AGGRESSIVE_HZ, AGGRESSIVE_Q1, AGGRESSIVE_Q2), P.Ack)
    assert isinstance(dev.request(P.Start()), P.Ack)
    trace = run_traced(dev, round(3.0 * RATE_HZ))
    faulted = np.flatnonzero(trace[:, 4] != 0)
    assert len(faulted), "the aggressive action no longer faults: the test needs another"
    return trace, int(faulted[0])


def test_a_loop_braking_the_swing_in_the_soft_stop_after_a_tracking_limit_is_not_cut():
    with ratio_2_device() as dev:
        trace, k = fault_of_the_aggressive_action(dev)
        q1, ref, u, state, faults = trace.T
        assert int(faults[k]) == TRACKING_LIMIT
        assert int(state[k]) == int(P.State.FAULT)
        # the loop stays on and brings the wing back to rest; only the tracking limit latched
        assert not np.any(trace[k:, 4].astype(int) & RUNAWAY)
        assert np.all(trace[k:, 4].astype(int) == TRACKING_LIMIT)
        assert np.all(np.abs(q1[-650:]) < 0.05)
        assert dev.status().faults == TRACKING_LIMIT
        soft = slice(k, k + round(1.0 * RATE_HZ))  # the soft stop: the reference blends to rest
        # what it is: the loop saturated while the wing swings (the reference fading out) ...
        assert np.mean(np.abs(u[soft]) >= 114.99) > 0.5
        assert np.ptp(q1[soft]) > 1.0
        # ... with a window where |e| grew by 0.1 rad and faster in its second half while q1 was
        # braked (the criterion on |e| that the firmware had cut this healthy loop here)
        e = np.abs(ref - q1)
        cut_by_the_error_growth = False
        for s in range(k, k + round(1.0 * RATE_HZ) - WINDOW):
            w = slice(s, s + WINDOW)
            if np.all(np.abs(u[w]) >= 114.99) and len(set(np.sign(u[w]))) == 1:
                m, end = s + WINDOW // 2, s + WINDOW - 1
                first, second = e[m] - e[s], e[end] - e[m]
                away = -np.sign(u[s]) * (q1[[s, m, end]] - q1[s])
                if first + second >= 0.1 and second > first and away[2] - away[1] < away[1]:
                    cut_by_the_error_growth = True
        assert cut_by_the_error_growth
