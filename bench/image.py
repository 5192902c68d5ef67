#!/usr/bin/env python3
"""The real Mechaduino image on the emulated SAMD21: what the control interrupt costs per tick.

Boots build/firmware/firmware.elf in flaplab_sim.samd21 (sil://?board=image), imports the ideal
calibration table, sets the matched gains, then runs over the protocol an episode recording one
whole period with 7 harmonics on both axes, and a second trajectory chained onto it (loaded in
HOLD: a chained blend, then its own record). Every TC5_Handler run of both episodes is timed in
cycles from exception entry to return (Cortex-M0+ timings, 1 flash wait state: the
flaplab_sim.samd21.cycles model, entry and return included).

Writes into build/bench.json (merged with the other keys):
  image_tick_cycles_mean, image_tick_cycles_max   the whole TC5_Handler per tick, over both
                                                  episodes (goal: max <= 50 % of 7,385)
  image_tick_budget_fraction_max                  max / 7,385
  image_irq_off_cycles_max                        the longest interrupts-off section in those
                                                  episodes and the two below (goal: <= 240
                                                  cycles = 5 us)
  image_irq_off_stop_cycles, _estop_cycles        the longest one while a STOP, an ESTOP ends
                                                  an episode in its record (a third and a
                                                  fourth episode)
  image_emulation_realtime_factor                 emulated seconds per wall second
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TICK_BUDGET = 7385


def trajectory(episode_id: int, frequency_hz: float, scale: float):
    from flaplab import protocol as P  # noqa: PLC0415 (loaded when run)

    q1 = [0.0] * 17
    q2 = [0.0] * 17
    for k in range(1, 8):  # 7 harmonics, a_k and b_k, on both axes
        q1[2 * k - 1] = 0.04 * scale / k
        q1[2 * k] = 0.05 * scale / k
        q2[2 * k - 1] = 0.03 * scale / k
        q2[2 * k] = 0.02 * scale / k
    return P.LoadTrajectory(
        episode_id=episode_id,
        frequency_hz=frequency_hz,
        unrecorded_half_periods=1,
        recorded_periods=1,
        reserved=0,
        q1_coeffs_rad=tuple(q1),
        q2_coeffs_rad=tuple(q2),
    )


def measure(frequency_hz: float) -> dict:
    from flaplab import protocol as P  # noqa: PLC0415
    from flaplab.calibration import import_table  # noqa: PLC0415
    from flaplab.link import Link  # noqa: PLC0415
    from flaplab.protocol import calib as C  # noqa: PLC0415
    from flaplab_sim import rig  # noqa: PLC0415
    from flaplab_sim.samd21.board import ideal_calibration_points  # noqa: PLC0415

    wall0 = time.perf_counter()
    link = Link.open("sil://?board=image")
    blob = C.pack_blob(C.CalibTable(200, 1, ideal_calibration_points()))
    import_table(link, blob)
    cfg = link.request(P.GetConfig())
    values = {k: getattr(cfg, k) for k in P.SetConfig.__dataclass_fields__}
    values.update(rig.matched_gains())
    link.request(P.SetConfig(**values))
    board = link.port.device.board
    st = board.m.cycles.state
    st.off_max = 0
    board.m.cycles.trace(16 + 20, capacity=1 << 17)  # every TC5_Handler run from here on
    link.request(trajectory(1, frequency_hz, 1.0))
    link.request(P.Start())
    r1 = link.wait_for(P.EpisodeResult, timeout_s=30.0)
    link.request(trajectory(2, frequency_hz, 0.6))  # in HOLD: chains, blending from the first
    r2 = link.wait_for(P.EpisodeResult, timeout_s=30.0)
    for r in (r1, r2):
        if r.status != P.ResultStatus.COMPLETE:
            raise SystemExit(f"bench/image.py: episode {r.episode_id} ended {r.status.name}")
    ticks = board.m.cycles.traced()
    off_max = int(st.off_max)
    off_where = board.m.symbolize(int(st.off_max_pc))
    ended = {}
    for episode_id, command in ((3, P.Stop()), (4, P.Estop())):
        link.request(trajectory(episode_id, frequency_hz, 0.6))  # chains (HOLD), or from IDLE
        if link.request(P.GetStatus()).state == P.State.IDLE:
            link.request(P.Start())
        while link.request(P.GetStatus()).state != P.State.RECORD:
            link.pump(0.05)
        st.off_max = 0
        link.request(command)
        ended[type(command).__name__] = (int(st.off_max), board.m.symbolize(int(st.off_max_pc)))
        r = link.wait_for(P.EpisodeResult, timeout_s=30.0)
        if r.status != P.ResultStatus.ABORTED:
            raise SystemExit(f"bench/image.py: episode {episode_id} ended {r.status.name}")
        while link.request(P.GetStatus()).state not in (P.State.IDLE, P.State.FAULT):
            link.pump(0.05)
        link.request(P.ClearFaults(mask=0xFFFFFFFF))
    for cycles, where in ended.values():
        if cycles > off_max:
            off_max, off_where = cycles, where
    emulated_s = link.clock()
    wall_s = time.perf_counter() - wall0
    link.close()
    return {
        "image_tick_cycles_mean": round(float(ticks.mean()), 1),
        "image_tick_cycles_max": int(ticks.max()),
        "image_tick_budget_fraction_max": round(int(ticks.max()) / TICK_BUDGET, 3),
        "image_tick_count": int(len(ticks)),
        "image_irq_off_cycles_max": off_max,
        "image_irq_off_max_at": off_where,
        "image_irq_off_stop_cycles": ended["Stop"][0],
        "image_irq_off_estop_cycles": ended["Estop"][0],
        "image_emulation_realtime_factor": round(emulated_s / wall_s, 3),
        "image_bench_emulated_s": round(emulated_s, 2),
    }


def main(argv=None) -> int:
    sys.path.insert(0, str(ROOT / "bench"))
    from benchjson import merge_json  # noqa: PLC0415 (bench/ helper)

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--freq", type=float, default=1.0, help="trajectory frequency, Hz")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "bench.json")
    args = ap.parse_args(argv)
    r = measure(args.freq)
    print(
        f"image (emulated SAMD21, 7 harmonics both axes + a chained blend, {r['image_tick_count']} "
        f"ticks): TC5_Handler mean {r['image_tick_cycles_mean']} cycles, max "
        f"{r['image_tick_cycles_max']} ({100 * r['image_tick_budget_fraction_max']:.1f} % of "
        f"{TICK_BUDGET}; goal <= 50 %); interrupts off at most {r['image_irq_off_cycles_max']} "
        f"cycles (at {r['image_irq_off_max_at']}; goal <= 240; STOP "
        f"{r['image_irq_off_stop_cycles']}, ESTOP {r['image_irq_off_estop_cycles']}); emulation "
        f"{r['image_emulation_realtime_factor']}x real time"
    )
    merge_json(args.out, r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
