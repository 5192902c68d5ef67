"""SIL speed against the report's way (make bench): simulated seconds per wall second.

    .venv/bin/python bench/sil.py [--episodes 40] [--out build/bench.json]

sil_realtime_factor: recording episodes on the SIL (2-DoF rig with sensor noise, the firmware
core at its loop rate, lockstep in C++ calling the numba plant step), driven through the sil://
port and flaplab.link exactly as an experiment drives a board: SET_CONFIG, LOAD_TRAJECTORY
(two queued, so episodes chain), START, telemetry at the firmware's default decimation
(100 Hz) read and decoded by the link, EPISODE_RESULT per episode. Simulated time over wall time
for the whole run, one process, one core.

peer_scipy_realtime_factor: the report's way in the same run: one episode of the same kind with
scipy's ODE integrator (solve_ivp RK45, rtol 1e-6) and the continuous PIDF + gravity
compensation inside the right-hand side, built on the same rig model (flaplab_sim.peer).

Also written: sil_realtime_factor_cpu (the same run per CPU second of this process: what one
dedicated core gives when others load the machine), the idle lockstep tick cost (no host
traffic), the machine's load average at the start and end (wall-clock figures are noisy when
the machine is shared). Only this script's keys
in bench.json are updated (read, merge, write to a temp file, rename).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("FLAPLAB_ROOT", str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / "build" / "numba-cache"))

import numpy as np  # noqa: E402

import flaplab_sim  # noqa: E402,F401  (registers sil://)
from flaplab import protocol as P  # noqa: E402
from flaplab.link import Link  # noqa: E402
from flaplab_sim import peer, rig  # noqa: E402
from flaplab_sim.sil.native import SilDevice  # noqa: E402


def trajectories(n: int, seed: int, frequency_hz: float):
    """n valid episodes: q1 a 0.6 rad flap plus small random harmonics 2..7, q2 0.3 rad."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        q1 = np.zeros(17)
        q2 = np.zeros(17)
        q1[2] = 0.6
        q1[3:15] = rng.uniform(-0.03, 0.03, 12)
        q2[0] = rng.uniform(-0.1, 0.1)
        q2[1] = 0.3
        yield P.LoadTrajectory(
            episode_id=k + 1,
            frequency_hz=frequency_hz,
            unrecorded_half_periods=1,
            recorded_periods=1,
            reserved=0,
            q1_coeffs_rad=tuple(float(v) for v in q1),
            q2_coeffs_rad=tuple(float(v) for v in q2),
        )


def bench_sil(episodes: int, frequency_hz: float, seed: int) -> dict:
    link = Link.open(f"sil://?seed={seed}&noise=1")
    port = link.port
    cfg = link.request(P.GetConfig())
    values = {k: getattr(cfg, k) for k in P.SetConfig.__dataclass_fields__}
    values.update(rig.matched_gains())
    link.request(P.SetConfig(**values))
    trajs = list(trajectories(episodes, seed, frequency_hz))
    sim0, wall0, cpu0 = port.clock(), time.perf_counter(), time.process_time()
    link.request(trajs[0])
    link.request(trajs[1])
    link.request(P.Start())
    nxt = 2
    telemetry = 0
    results = []
    for k in range(episodes):
        res = link.wait_for(
            P.EpisodeResult, timeout_s=30.0, where=lambda m, e=k + 1: m.episode_id == e
        )
        results.append(res)
        if nxt < episodes:
            link.request(trajs[nxt])
            nxt += 1
        telemetry += sum(isinstance(m, P.Telemetry) for m in link.drain())
    sim_s = port.clock() - sim0
    wall_s = time.perf_counter() - wall0
    cpu_s = time.process_time() - cpu0
    counters = link.counters.as_dict()
    link.close()
    bad = [r for r in results if r.status != P.ResultStatus.COMPLETE]
    return {
        "sim_s": sim_s,
        "wall_s": wall_s,
        "cpu_s": cpu_s,
        "episodes": episodes,
        "telemetry": telemetry,
        "incomplete": len(bad),
        "link_crc_errors": counters["crc_errors"],
        "link_dropped": counters["dropped"],
    }


def bench_idle_ticks(seconds: float) -> float:
    dev = SilDevice(rig.RigPlant(rig.RigParams().with_sensor(1.0), seed=1))
    dev.run(650)
    ticks = int(seconds * dev.loop_rate_hz)
    t0 = time.perf_counter()
    dev.run(ticks)
    wall = time.perf_counter() - t0
    dev.close()
    return wall / ticks * 1e9


def bench_peer(frequency_hz: float, seed: int) -> peer.PeerEpisode:
    t = next(trajectories(1, seed, frequency_hz))
    gains = peer.PidfGains.matched()
    peer.run_episode_scipy(
        t.q1_coeffs_rad, t.q2_coeffs_rad, 5.0, gains=gains, blend_s=0.01
    )  # compile
    return peer.run_episode_scipy(t.q1_coeffs_rad, t.q2_coeffs_rad, frequency_hz, gains=gains)


def main(argv=None) -> int:
    from benchjson import merge_json  # bench/ helper (this script's directory is on sys.path)  # noqa: PLC0415 (heavy; loaded only when used)

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--frequency-hz", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "bench.json")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    bench_sil(2, args.frequency_hz, args.seed)  # warm-up: library, numba cache, imports
    sil = bench_sil(args.episodes, args.frequency_hz, args.seed)
    ns_tick = bench_idle_ticks(10.0)
    pe = bench_peer(args.frequency_hz, args.seed)
    load1 = os.getloadavg()[0]
    out = {
        "sil_realtime_factor": round(sil["sim_s"] / sil["wall_s"], 1),
        "peer_scipy_realtime_factor": round(pe.realtime_factor, 2),
        "sil_idle_ns_per_tick": round(ns_tick, 1),
        # the same run per second of this process's CPU time: what one dedicated core gives
        # when the machine is shared (the wall figure above is then lower)
        "sil_realtime_factor_cpu": round(sil["sim_s"] / sil["cpu_s"], 1),
        "sil_bench_detail": {
            **{k: (round(v, 3) if isinstance(v, float) else v) for k, v in sil.items()},
            "frequency_hz": args.frequency_hz,
            "telemetry_hz": 100,
            "peer_episode_s": pe.episode_s,
            "peer_wall_s": round(pe.wall_s, 3),
            "peer_rhs_evaluations": pe.rhs_evaluations,
            "load_average_1min": [round(load0, 2), round(load1, 2)],
            "cpus": os.cpu_count(),
        },
    }
    if sil["incomplete"]:
        print(f"bench/sil.py: {sil['incomplete']} episodes did not complete", file=sys.stderr)
        return 1
    merge_json(args.out, out)
    print(
        f"sil_realtime_factor {out['sil_realtime_factor']}  ({sil['episodes']} episodes, "
        f"{sil['sim_s']:.1f} s simulated in {sil['wall_s']:.2f} s, {sil['telemetry']} telemetry "
        "frames)"
    )
    print(
        f"peer_scipy_realtime_factor {out['peer_scipy_realtime_factor']}  "
        f"({pe.episode_s:.1f} s in {pe.wall_s:.2f} s, {pe.rhs_evaluations} rhs evaluations)"
    )
    print(
        f"sil_realtime_factor_cpu {out['sil_realtime_factor_cpu']}  (per CPU second of this "
        "process)"
    )
    print(
        f"sil_idle_ns_per_tick {out['sil_idle_ns_per_tick']}  (load average {load0:.2f} -> "
        f"{load1:.2f} "
        f"on {os.cpu_count()} cores)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
