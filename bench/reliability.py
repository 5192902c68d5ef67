"""Runs over a faulty link against the same run without faults (make reliability).

    .venv/bin/python bench/reliability.py [--episodes 150] [--out build/reliability.json]

Each run is an ordinary `flaplab train` run (flaplab.train.start_run) of the energy experiment on
the in-process SIL with sensor noise, with random search (cheap to ask: the link is under test,
not the optimiser) and action limits small enough that most actions run on the device. The
reference run has a perfect link; every other run injects byte faults in both directions
(`sil://?drop=P` and/or `corrupt=P`): drop and corrupt at 1e-4, 1e-3 and 1e-2 each, and both at
once. For each run, build/reliability.json holds:

    drop, corrupt         the injected probabilities, per byte and direction
    episodes              the budget
    completed             the run reached its budget (else `error`: the one line it stopped with)
    identical_results     episodes whose record equals the reference run's, outcome for outcome
                          (flaplab.runs.outcome_fields: action, reward, integrals, the device's
                          result; not timing, recovery or how much telemetry survived the link)
    retries, reruns       frames the link resent; attempts lost to the link and run again
    recorded, executed    episodes recorded; of them, run on the device (not out of bounds)
    wall_s

Every attempt at an episode runs on the SIL restarted for (seed, episode, attempt)
(SIL_RESTART, SPEC 8.3), so a result the link did not change is the fault-free run's.

and `pipelined_pings`: 100 PINGs written to the in-process SIL in one write, and how many PONGs
came back (SPEC §5: every command gets exactly one reply), also for 5,000, with what the
device's STATUS then counts (rx_bytes_dropped, replies_dropped: 0; rx_held_polls: reads it
deferred while replies drained).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import serial

from flaplab import protocol as P
from flaplab.action import ActionSpace, AxisSpec
from flaplab.errors import FlaplabError
from flaplab.experiments import load_experiment
from flaplab.optim.random_search import RandomSearchConfig
from flaplab.runs import atomic_write_json, outcome_fields, read_episodes
from flaplab.train import start_run

PROBABILITIES = (1e-4, 1e-3, 1e-2)
SEED = 1


def experiment(episodes: int):
    return load_experiment("energy_sil").replace(
        name="reliability",
        action=ActionSpace(
            q1=AxisSpec(3, 40.0, 0.0, 180.0), q2=AxisSpec(2, 20.0, 20.0, 90.0), frequency_hz=1.0
        ),
        episodes=episodes,
        optimiser="random",
        optimiser_config=RandomSearchConfig(),
    )


def fault_cases() -> list[tuple[float, float]]:
    return (
        [(p, 0.0) for p in PROBABILITIES]
        + [(0.0, p) for p in PROBABILITIES]
        + [(p, p) for p in PROBABILITIES]
    )


def one_run(root: Path, episodes: int, drop: float, corrupt: float) -> dict:
    exp = experiment(episodes)
    faults = "".join(f"&{k}={v:g}" for k, v in (("drop", drop), ("corrupt", corrupt)) if v > 0)
    exp = exp.replace(sil_options=f"{exp.sil_options}{faults}")
    run_dir = root / f"drop{drop:g}-corrupt{corrupt:g}"
    t0 = time.perf_counter()
    error = None
    try:
        start_run(exp, rig="sil", seed=SEED, run_dir=run_dir, progress=False)
    except FlaplabError as exc:
        error = str(exc)
    wall = time.perf_counter() - t0
    records = read_episodes(run_dir / "episodes.jsonl").records if run_dir.exists() else []
    return {
        "drop": drop,
        "corrupt": corrupt,
        "episodes": episodes,
        "completed": error is None and len(records) == episodes,
        **({"error": error} if error else {}),
        "recorded": len(records),
        "records": records,
        "retries": sum(r.get("recovery", {}).get("retries", 0) for r in records),
        "reruns": sum(r.get("recovery", {}).get("reruns", 0) for r in records),
        "executed": sum(r.get("result") is not None for r in records),
        "wall_s": round(wall, 2),
    }


def pipelined_pings(n: int) -> dict:
    """n PINGs in one write to a fresh in-process SIL; PONGs counted after 1 s of device time."""
    port = serial.serial_for_url(f"sil://?seed={SEED}", timeout=0.01)
    try:
        frames = b"".join(P.encode(P.Ping(token=i), i) for i in range(n))
        port.write(b"\x00" + frames)
        dec = P.FrameDecoder()
        tokens: set[int] = set()
        dev_seqs: list[int] = []
        t_end = port.clock() + 1.0
        while port.clock() < t_end:
            for ev in dec.feed(port.read(65536)):
                if ev.status is not P.FrameStatus.FRAME_READY:
                    continue
                msg = P.decode_message(ev.frame, sender="device")
                if isinstance(msg, P.Pong):
                    tokens.add(int(msg.token))
                    dev_seqs.append(ev.frame.seq)
        gaps = sum((b - a - 1) & 0xFFFF for a, b in zip(dev_seqs, dev_seqs[1:], strict=False))
        port.write(P.encode(P.GetStatus(), n))  # what the device counted dropped or deferred
        status = None
        t_end = port.clock() + 0.1
        while status is None and port.clock() < t_end:
            for ev in dec.feed(port.read(65536)):
                if ev.status is P.FrameStatus.FRAME_READY:
                    msg = P.decode_message(ev.frame, sender="device")
                    if isinstance(msg, P.Status):
                        status = msg
        counted = {
            k: int(getattr(status, k)) if status is not None else None
            for k in ("rx_bytes_dropped", "replies_dropped", "rx_held_polls")
        }
        return {"sent": n, "answered": len(tokens), "device_seq_gaps": gaps, **counted}
    finally:
        port.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=150)
    ap.add_argument("--out", type=Path, default=Path("build/reliability.json"))
    ap.add_argument("--keep", type=Path, default=None, help="keep the run directories here")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="reliability-") as tmp:
        root = args.keep or Path(tmp)
        ref = one_run(root, args.episodes, 0.0, 0.0)
        if not ref["completed"]:
            print(f"reliability: the fault-free run failed: {ref.get('error')}", file=sys.stderr)
            return 1
        want = [outcome_fields(r) for r in ref.pop("records")]
        runs = []
        for drop, corrupt in fault_cases():
            r = one_run(root, args.episodes, drop, corrupt)
            got = [outcome_fields(x) for x in r.pop("records")]
            r["identical_results"] = sum(a == b for a, b in zip(got, want, strict=False))
            runs.append(r)
            print(
                f"drop {drop:g} corrupt {corrupt:g}: completed {r['completed']}, identical "
                f"{r['identical_results']}/{args.episodes}, retries {r['retries']}, reruns "
                f"{r['reruns']} ({r['wall_s']} s){'; ' + r['error'] if 'error' in r else ''}",
                flush=True,
            )
    out = {
        "reference": {k: ref[k] for k in ("episodes", "completed", "executed", "wall_s")},
        "runs": runs,
        "pipelined_pings": pipelined_pings(100),
        "pipelined_pings_5000": pipelined_pings(5000),
        "command": "make reliability",
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out, out)
    print(json.dumps({"pipelined_pings": out["pipelined_pings"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
