"""SIL speed against the report's way (make bench): simulated seconds per wall second.

    .venv/bin/python bench/sil.py [--episodes 40] [--out build/bench.json]

sil_realtime_factor: recording episodes on the SIL (2-DoF rig with sensor noise, the firmware
core at its loop rate, lockstep in C++ calling the numba plant step), driven through the sil://
port and flaplab.link exactly as an experiment drives a board: SET_CONFIG, LOAD_TRAJECTORY
(two queued, so episodes chain), START, telemetry at the firmware's default decimation
(100 Hz) read and decoded by the link into its messages, the link's keepalive PINGs (every
watchdog_ms / 2 of the default 500 ms: the in-process port cannot lose a frame, SPEC 6.4; over a
board's port every watchdog_ms / 8) and their PONGs, EPISODE_RESULT per episode, the next
LOAD_TRAJECTORY answered as each result arrives. Simulated time over wall time for the whole
run, one process, one core. The port delivers in batches (sil://?deliver=batch, as `flaplab
train --rig sil` opens it): a read that waits returns at its timeout (the link's next keepalive)
with everything that arrived, so the link decodes several frames per read instead of one;
sil_realtime_factor_cpu_first is the same run over the default port (every read returns at the
tick of its first byte), for comparison; sil_realtime_factor_cpu_watchdog_10s the same run with
the floor's config (watchdog_ms 10000: the link's keepalive PINGs every 5 s instead of every
250 ms of the default 500 ms watchdog; the floor replays none).

peer_scipy_realtime_factor: the report's way in the same run: one episode of the same kind with
scipy's ODE integrator (solve_ivp RK45, rtol 1e-6) and the continuous PIDF + gravity
compensation inside the right-hand side, built on the same rig model (flaplab_sim.peer).

sil_floor_realtime_factor: what the SIL could reach with a free host: the firmware core's tick
alone (the same host frames at the same ticks, the recorded measurements replayed by a trivial
cfunc instead of the plant) plus the plant step alone (the same inputs through the compiled model
in a numba loop), each in a tight native loop, real time over the sum of their CPU times.
sil_native_realtime_factor: the C++ lockstep (core + the plant's cfunc) on the same episodes,
without the link. sil_cpu_over_floor: how much the link-driven run costs over the floor.
sil_bench_detail.host_us_per_frame: the link-driven run's CPU time less the native lockstep's
for the same ticks, per frame received or sent (the host's cost: reading, decoding, keepalives).

sil_batch_realtime_factor: --batch-rigs independent SIL devices (one seed each) through the same
episodes, stepped together segment by segment, rigs x simulated seconds per CPU second of one
core; sil_batch_realtime_factor_2_cores: the same rigs split over two threads (sil_run releases
the GIL), the sum of each thread's rate per its own CPU second (what two dedicated cores give).

Also written: sil_realtime_factor_cpu (the link-driven run per CPU second of this process: what
one dedicated core gives when others load the machine), sil_over_peer_scipy (the SIL's wall
factor over the peer's), the idle lockstep tick cost (no host traffic), the machine's load
average at the start and end (wall-clock figures are noisy when the machine is shared). Every
figure is the best of --repeats runs. Only this script's keys in bench.json are updated (read,
merge, write to a temp file, rename).
"""

from __future__ import annotations

import argparse
import ctypes
import math
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("FLAPLAB_ROOT", str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / "build" / "numba-cache"))

import numpy as np  # noqa: E402
from numba import cfunc  # noqa: E402

import flaplab_sim  # noqa: E402,F401  (registers sil://)
from flaplab import protocol as P  # noqa: E402
from flaplab.link import Link  # noqa: E402
from flaplab_sim import peer, rig  # noqa: E402
from flaplab_sim.sil.native import SilDevice, TickRecord  # noqa: E402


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


def bench_sil(
    episodes: int,
    frequency_hz: float,
    seed: int,
    deliver: str = "batch",
    watchdog_ms: int | None = None,
) -> dict:
    link = Link.open(f"sil://?seed={seed}&noise=1&deliver={deliver}")
    port = link.port
    cfg = link.request(P.GetConfig())
    values = {k: getattr(cfg, k) for k in P.SetConfig.__dataclass_fields__}
    values.update(rig.matched_gains())
    if watchdog_ms is not None:
        values["watchdog_ms"] = watchdog_ms
    link.request(P.SetConfig(**values))
    trajs = list(trajectories(episodes, seed, frequency_hz))
    sim0, wall0, cpu0 = port.clock(), time.perf_counter(), time.process_time()
    link.request(trajs[0])
    link.request(trajs[1])
    link.request(P.Start())
    nxt = 2
    telemetry = 0
    results = []
    held: dict[int, P.Message] = {}  # results that came in the same read as an earlier one
    for k in range(episodes):
        res = held.pop(k + 1, None) or link.wait_for(
            P.EpisodeResult, timeout_s=30.0, where=lambda m, e=k + 1: m.episode_id == e
        )
        results.append(res)
        if nxt < episodes:
            link.request(trajs[nxt])
            nxt += 1
        for m in link.drain():
            if isinstance(m, P.Telemetry):
                telemetry += 1
            elif isinstance(m, P.EpisodeResult):
                held[m.episode_id] = m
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
        "link_rx_frames": counters["rx_frames"],
        "link_tx_frames": counters["tx_frames"],
        "link_keepalives": counters["keepalives"],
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


# ---- the floor and batches: the same episodes driven natively (no link, no Python per frame) --
_REPLAY = None


def replay_cfunc():
    """A sil_plant_step_fn that replays recorded measurements (ctx: [next index, values...]): the
    firmware core sees exactly the measurements of a real run while no plant is computed."""
    global _REPLAY
    if _REPLAY is None:

        @cfunc(rig._PLANT_SIG, nopython=True)
        def replay(ctx_ptr, u_counts, q2_cmd_rad, dt_s, q1_meas_ptr):
            i = int(ctx_ptr[0])
            q1_meas_ptr[0] = ctx_ptr[1 + i]
            ctx_ptr[0] = i + 1

        _REPLAY = replay
    return _REPLAY


@dataclass
class Schedule:
    """Host bytes to hand to the device at given ticks, and the run's length in ticks."""

    sends: list  # [(tick, bytes)]
    total_ticks: int


def record_schedule(config: dict, trajs: list, seed: int, chunk: int = 650):
    """Drive one SIL device natively through the episodes (SET_CONFIG, two LOAD_TRAJECTORY,
    START, then one LOAD per EPISODE_RESULT, as bench_sil does through the link) and record when
    each host frame went in, the per-tick inputs the core gave the plant and the measurements it
    saw, and every byte the device sent."""
    seq = iter(range(1, 1 << 16))
    values = dict(config, watchdog_ms=10000)
    sends = [
        (0, P.encode(P.SetConfig(**values), next(seq))),
        (650, P.encode(trajs[0], next(seq)) + P.encode(trajs[1], next(seq))),
        (1300, P.encode(P.Start(), next(seq))),
    ]
    plant = rig.RigPlant(rig.RigParams().with_sensor(1.0), seed=seed)
    dev = SilDevice(plant)
    dec = P.FrameDecoder()
    trace = (TickRecord * chunk)()
    u, q2, seen, tx = [], [], [], bytearray()
    pending = list(sends)
    nxt, done = 2, 0
    while done < len(trajs):
        while pending and pending[0][0] <= dev.ticks:
            dev.rx(pending.pop(0)[1])
        ran = dev.run(chunk, 0, trace)
        rec = np.ctypeslib.as_array(trace)[:ran]
        u.append(rec["u_counts"].copy())
        q2.append(rec["q2_cmd_rad"].copy())
        seen.append(rec["q1_meas_rad"].copy())
        data = dev.tx()
        tx += data
        for ev in dec.feed(data):
            if ev.status is not P.FrameStatus.FRAME_READY:
                continue
            msg = P.decode_message(ev.frame, sender="device")
            if isinstance(msg, P.EpisodeResult) and msg.re_seq == P.RE_SEQ_UNSOLICITED:
                if msg.status != P.ResultStatus.COMPLETE:
                    raise SystemExit(f"bench/sil.py: native episode {msg.episode_id} incomplete")
                done += 1
                if nxt < len(trajs):
                    t = dev.ticks
                    sends.append((t, P.encode(trajs[nxt], next(seq))))
                    pending.append(sends[-1])
                    nxt += 1
    total = dev.ticks
    seen.append(np.array([plant.q1_meas_rad]))  # the plant's output after the last tick
    dev.close()
    meas = np.concatenate(seen)
    return (
        Schedule(sends, total),
        np.concatenate(u),
        np.concatenate(q2),
        meas,
        bytes(tx),
        plant,
    )


def drive(dev: SilDevice, sched: Schedule) -> tuple[float, bytes]:
    """Hand `sched`'s bytes to dev at their ticks and run it to the end; (CPU s in sil_run, tx)."""
    cpu = 0.0
    out = bytearray()
    for k, (_tick, data) in enumerate(sched.sends):
        dev.rx(data)
        until = sched.sends[k + 1][0] if k + 1 < len(sched.sends) else sched.total_ticks
        while dev.ticks < until:
            t0 = time.process_time()
            dev.run(min(until - dev.ticks, 65000))
            cpu += time.process_time() - t0
            out += dev.tx()
    return cpu, bytes(out)


def bench_floor(config: dict, trajs: list, seed: int, repeats: int) -> dict:
    """The floor: the firmware core alone (the same host frames at the same ticks, the recorded
    measurements replayed) and the plant step alone (the same inputs, the compiled model in a
    numba loop), each in a tight native loop; best CPU time of `repeats`."""
    sched, u, q2, meas, tx_ref, _ = record_schedule(config, trajs, seed)
    ticks = sched.total_ticks
    dt = 1.0 / 6500.0
    # the core alone
    core_s = math.inf
    replay = replay_cfunc()
    for _ in range(repeats):
        ctx = (ctypes.c_double * (ticks + 1))()
        np.ctypeslib.as_array(ctx)[1:] = meas[1 : ticks + 1]
        dev = SilDevice(
            rig.RigPlant(rig.RigParams().with_sensor(1.0), seed=seed),
            step_fn_address=replay.address,
            step_ctx=ctx,
        )
        cpu, tx = drive(dev, sched)
        dev.close()
        if tx != tx_ref:
            raise SystemExit("bench/sil.py: the replayed core did not send what the real run sent")
        core_s = min(core_s, cpu)
    # the plant alone
    plant_s = math.inf
    out = np.empty(ticks)
    for _ in range(repeats):
        plant = rig.RigPlant(rig.RigParams().with_sensor(1.0), seed=seed)
        t0 = time.process_time()
        rig.run_open_loop(plant.ctx, u, q2, dt, out)
        plant_s = min(plant_s, time.process_time() - t0)
    if not np.array_equal(out, meas[1 : ticks + 1]):
        raise SystemExit("bench/sil.py: the plant alone did not reproduce the SIL's measurements")
    # the whole native lockstep (core + plant through its cfunc), no link
    native_s = math.inf
    for _ in range(repeats):
        dev = SilDevice(rig.RigPlant(rig.RigParams().with_sensor(1.0), seed=seed))
        cpu, tx = drive(dev, sched)
        dev.close()
        native_s = min(native_s, cpu)
    sim_s = ticks * dt
    return {
        "ticks": ticks,
        "core_ns_per_tick": core_s / ticks * 1e9,
        "plant_ns_per_step": plant_s / ticks * 1e9,
        "native_ns_per_tick": native_s / ticks * 1e9,
        "floor_realtime_factor": sim_s / (core_s + plant_s),
        "native_realtime_factor": sim_s / native_s,
        "schedule": sched,
    }


def bench_batch(sched: Schedule, rigs: int, threads: int, seed: int) -> dict:
    """`rigs` independent SIL devices (seeds seed..seed+rigs-1) through the same episodes,
    stepped together segment by segment, split over `threads` threads (sil_run releases the GIL)."""
    devs = [
        SilDevice(rig.RigPlant(rig.RigParams().with_sensor(1.0), seed=seed + k))
        for k in range(rigs)
    ]
    groups = [devs[k::threads] for k in range(threads)]

    def run_group(group):
        t0 = time.thread_time()
        for k, (_tick, data) in enumerate(sched.sends):
            until = sched.sends[k + 1][0] if k + 1 < len(sched.sends) else sched.total_ticks
            for d in group:
                d.rx(data)
            for d in group:
                while d.ticks < until:
                    d.run(min(until - d.ticks, 65000))
                    d.tx()
        return time.thread_time() - t0

    wall0, cpu0 = time.perf_counter(), time.process_time()
    if threads == 1:
        thread_cpu = [run_group(groups[0])]
    else:
        with ThreadPoolExecutor(threads) as pool:
            thread_cpu = list(pool.map(run_group, groups))
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    for d in devs:
        d.close()
    sim_s = rigs * sched.total_ticks / 6500.0
    return {
        "rigs": rigs,
        "threads": threads,
        "sim_s": sim_s,
        "wall_s": wall,
        "cpu_s": cpu,
        "realtime_factor_wall": sim_s / wall,
        # per core: each thread's simulated seconds over its own CPU time, summed over threads
        "realtime_factor_cpu": sum(
            len(g) * sched.total_ticks / 6500.0 / c for g, c in zip(groups, thread_cpu, strict=True)
        ),
    }


def link_config(seed: int) -> dict:
    """The SET_CONFIG values bench_sil sends (the device's defaults with the matched gains)."""
    link = Link.open(f"sil://?seed={seed}&noise=1")
    cfg = link.request(P.GetConfig())
    link.close()
    values = {k: getattr(cfg, k) for k in P.SetConfig.__dataclass_fields__}
    values.update(rig.matched_gains())
    return values


def main(argv=None) -> int:
    from benchjson import merge_json  # bench/ helper (this script's directory is on sys.path)  # noqa: PLC0415 (heavy; loaded only when used)

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--frequency-hz", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=5, help="runs of each figure; the best counts")
    ap.add_argument("--batch-rigs", type=int, default=8)
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "bench.json")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    bench_sil(2, args.frequency_hz, args.seed)  # warm-up: library, numba cache, imports
    runs = [bench_sil(args.episodes, args.frequency_hz, args.seed) for _ in range(args.repeats)]
    sil = min(runs, key=lambda r: r["cpu_s"])
    first = min(
        (
            bench_sil(args.episodes, args.frequency_hz, args.seed, deliver="first")
            for _ in range(args.repeats)
        ),
        key=lambda r: r["cpu_s"],
    )
    quiet = min(
        (
            bench_sil(args.episodes, args.frequency_hz, args.seed, watchdog_ms=10000)
            for _ in range(args.repeats)
        ),
        key=lambda r: r["cpu_s"],
    )
    best_wall = min(r["wall_s"] for r in runs)
    ns_tick = bench_idle_ticks(10.0)
    config = link_config(args.seed)
    trajs = list(trajectories(args.episodes, args.seed, args.frequency_hz))
    floor = bench_floor(config, trajs, args.seed, args.repeats)
    sched = floor.pop("schedule")
    batch1 = max(
        (bench_batch(sched, args.batch_rigs, 1, args.seed) for _ in range(args.repeats)),
        key=lambda b: b["realtime_factor_cpu"],
    )
    batch2 = max(
        (bench_batch(sched, args.batch_rigs, 2, args.seed) for _ in range(args.repeats)),
        key=lambda b: b["realtime_factor_cpu"],
    )
    pe = bench_peer(args.frequency_hz, args.seed)
    load1 = os.getloadavg()[0]
    sil_cpu = sil["sim_s"] / sil["cpu_s"]
    sil_wall = sil["sim_s"] / best_wall
    out = {
        # through the link, as an experiment drives a board: best wall time of the repeats
        "sil_realtime_factor": round(sil_wall, 1),
        # the same run per second of this process's CPU time (best of the repeats): what one
        # dedicated core gives when the machine is shared (the wall figure above is then lower)
        "sil_realtime_factor_cpu": round(sil_cpu, 1),
        # the same over the port that returns every read at its first byte (deliver=first)
        "sil_realtime_factor_cpu_first": round(first["sim_s"] / first["cpu_s"], 1),
        # the same with the floor's config, watchdog_ms 10000: keepalives every 5 s instead of
        # every 250 ms (the floor replays no keepalive; this is what they cost the link)
        "sil_realtime_factor_cpu_watchdog_10s": round(quiet["sim_s"] / quiet["cpu_s"], 1),
        # the core's tick alone + the plant step alone, each in a tight native loop, CPU time
        "sil_floor_realtime_factor": round(floor["floor_realtime_factor"], 1),
        # the C++ lockstep (core + plant cfunc) on the same episodes without the link, CPU time
        "sil_native_realtime_factor": round(floor["native_realtime_factor"], 1),
        "sil_cpu_over_floor": round(floor["floor_realtime_factor"] / sil_cpu, 3),
        # rigs x simulated seconds per CPU second of one core (one thread steps all rigs)
        "sil_batch_realtime_factor": round(batch1["realtime_factor_cpu"], 1),
        # the same rigs split over two threads: the sum of each thread's rate per own CPU second
        "sil_batch_realtime_factor_2_cores": round(batch2["realtime_factor_cpu"], 1),
        "peer_scipy_realtime_factor": round(pe.realtime_factor, 2),
        "sil_over_peer_scipy": round(sil_wall / pe.realtime_factor, 2),
        "sil_idle_ns_per_tick": round(ns_tick, 1),
        "sil_bench_detail": {
            **{k: (round(v, 3) if isinstance(v, float) else v) for k, v in sil.items()},
            "repeats": args.repeats,
            "best_wall_s": round(best_wall, 3),
            "frequency_hz": args.frequency_hz,
            "telemetry_hz": 100,
            "core_ns_per_tick": round(floor["core_ns_per_tick"], 1),
            "plant_ns_per_step": round(floor["plant_ns_per_step"], 1),
            "native_ns_per_tick": round(floor["native_ns_per_tick"], 1),
            "link_ns_per_tick": round(sil["cpu_s"] / floor["ticks"] * 1e9, 1),
            # the host's share: the run's CPU time less the native lockstep's for its ticks, per
            # frame the link received (telemetry, PONGs, ACKs, results) and per frame it sent
            "host_us_per_frame": round(
                (sil["cpu_s"] - floor["native_ns_per_tick"] * floor["ticks"] * 1e-9)
                / (sil["link_rx_frames"] + sil["link_tx_frames"])
                * 1e6,
                2,
            ),
            "batch_rigs": args.batch_rigs,
            "batch_1_thread_wall_realtime_factor": round(batch1["realtime_factor_wall"], 1),
            "batch_2_threads_wall_realtime_factor": round(batch2["realtime_factor_wall"], 1),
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
    d = out["sil_bench_detail"]
    print(
        f"sil_realtime_factor {out['sil_realtime_factor']} wall, {out['sil_realtime_factor_cpu']} "
        f"per CPU second  ({sil['episodes']} episodes through the link, {sil['sim_s']:.1f} s "
        f"simulated, {sil['telemetry']} telemetry frames; best of {args.repeats})"
    )
    print(
        f"sil_realtime_factor_cpu_first {out['sil_realtime_factor_cpu_first']}  (the same over "
        "sil://?deliver=first: every read returns at its first byte)"
    )
    print(
        f"sil_realtime_factor_cpu_watchdog_10s {out['sil_realtime_factor_cpu_watchdog_10s']}  "
        f"(the same with watchdog_ms 10000, the floor's: {quiet['link_keepalives']} keepalives "
        f"instead of {sil['link_keepalives']})"
    )
    print(
        f"sil_floor_realtime_factor {out['sil_floor_realtime_factor']}  (core tick "
        f"{d['core_ns_per_tick']} ns + plant step {d['plant_ns_per_step']} ns; the link-driven "
        f"run costs {d['link_ns_per_tick']} ns per tick, {out['sil_cpu_over_floor']}x the floor)"
    )
    print(
        f"sil_native_realtime_factor {out['sil_native_realtime_factor']}  (C++ lockstep, "
        f"{d['native_ns_per_tick']} ns per tick, no link)"
    )
    print(
        f"sil_batch_realtime_factor {out['sil_batch_realtime_factor']} on one core, "
        f"{out['sil_batch_realtime_factor_2_cores']} on two  ({args.batch_rigs} rigs; wall "
        f"{d['batch_1_thread_wall_realtime_factor']} / {d['batch_2_threads_wall_realtime_factor']})"
    )
    print(
        f"peer_scipy_realtime_factor {out['peer_scipy_realtime_factor']}  "
        f"({pe.episode_s:.1f} s in {pe.wall_s:.2f} s, {pe.rhs_evaluations} rhs evaluations; "
        f"the SIL is {out['sil_over_peer_scipy']}x faster)"
    )
    print(
        f"sil_idle_ns_per_tick {out['sil_idle_ns_per_tick']}  (load average {load0:.2f} -> "
        f"{load1:.2f} on {os.cpu_count()} cores)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
