"""A rig that never waits (make bench): rig_utilisation over a real-time SIL.

    .venv/bin/python bench/rig.py [--episodes 30] [--seed 1] [--serial] [--out FILE]
    .venv/bin/python bench/rig.py --efficiency [--seeds 3] [--episodes 100]

`flaplab sil --speed 1` serves the SIL on a pseudo-terminal at real time (it stands in for a
board: its clock is the wall's, its watchdog fires on a host that stops talking). The report's
ratio_2 experiment with Bayesian optimisation (flaplab.optim.bo, default settings) runs
--episodes episodes on it through `flaplab.train.start_run(..., ask_ahead=True)`: while an
episode runs, the next action is asked with the running one pending, loaded into the device's
queue and chained, so the rig goes from one motion to the next (flaplab.train._loop).

rig_utilisation = the time the rig spends in episodes (BLEND + SETTLE + RECORD: the device's
episode_ticks / loop_rate_hz, summed over the executed episodes) / the wall time from the first
episode's preparation to the last episode's end. HOLD between episodes (the rig waiting for the
host), out-of-bounds actions (which never reach the rig) and the clearing of faults count as
idle. ratio_2's exploration faults often (POSITION_LIMIT, RUNAWAY); a run that a lasting fault
stops is resumed with clear_faults, as an operator would (counted: resumed_after_a_fault); a run
that stops anyway (the link too bad: the watchdog again and again on a loaded machine) is
measured over what it ran, with `stopped` saying why.
--serial also runs the same experiment without asking ahead (the host asks, records and loads
between episodes while the rig holds) and writes its figure as rig_utilisation_serial. It takes
real time: about 4-5 s per episode (each mode). On a loaded machine the SIL server and this
bench run at a higher priority where allowed (see _board_priority). Only this script's keys in
bench.json are updated.

--efficiency: BO's sample efficiency asking ahead against serially, at equal episode counts
(asking ahead, BO chooses each point without the running episode's reward: the runs differ by
design). ratio_2 with BO on the in-process SIL (deterministic, as fast as it goes), --seeds
seeds x both modes, --episodes each; each run's final recommendation (BO's best posterior mean)
judged on the noise-free SIL as flaplab compare judges (flaplab.compare.runner). Written as
rig_ask_ahead_efficiency: the per-seed noise-free rewards and their medians.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from benchjson import merge_json

ROOT = Path(__file__).resolve().parents[1]
#: resumes (with --clear-faults) of a run that a lasting fault stopped, before the bench gives up
MAX_RESUMES = 5
#: how much higher the priority of the SIL server and of this bench are (os.nice; needs root)
BOARD_NICE = 10


def utilisation(records: list[dict]) -> dict:
    """rig_utilisation and its parts from a run's episode records (see the module docstring)."""
    if not records:
        return {"utilisation": None, "episodes": 0}
    moving = sum(
        r["result"]["episode_ticks"] / r["result"]["loop_rate_hz"]
        for r in records
        if r.get("result") is not None
    )
    start = records[0]["timing"]["started_unix"]
    end = max(r["timing"]["started_unix"] + r["timing"]["wall_s"] for r in records)
    wall = end - start
    return {
        "utilisation": moving / wall if wall > 0 else None,
        "episode_s": round(moving, 3),
        "wall_s": round(wall, 3),
        "episodes": len(records),
        "executed": sum(r.get("result") is not None for r in records),
        "out_of_bounds": sum(bool(r.get("out_of_bounds")) for r in records),
        "chained": sum(bool(r.get("chained")) for r in records),
        "reruns": sum((r.get("recovery") or {}).get("reruns", 0) for r in records),
    }


def _board_priority() -> None:
    """Real time on a shared machine: the SIL stands in for a board, which has a CPU of its own,
    and the host of a real rig is not a machine loaded 10-fold, so both processes get a higher
    priority (where allowed: root) than the other work, or a 0.5 s scheduling stall of either
    fires the device's watchdog (500 ms) and the figure measures the machine's load."""
    try:
        os.nice(-BOARD_NICE)
    except OSError:
        pass


def run_on_pty(episodes: int, seed: int, ask_ahead: bool, run_dir: Path) -> dict:
    os.environ.setdefault("FLAPLAB_ROOT", str(ROOT))
    from flaplab.errors import FlaplabError  # noqa: PLC0415 (heavy; loaded only when used)
    from flaplab.experiments import load_experiment  # noqa: PLC0415 (heavy; loaded only when used)
    from flaplab.optim.bo import BOConfig  # noqa: PLC0415 (heavy; loaded only when used)
    from flaplab.runs import RunDir  # noqa: PLC0415 (heavy; loaded only when used)
    from flaplab.session import RigError  # noqa: PLC0415 (heavy; loaded only when used)
    from flaplab.train import resume_run, start_run  # noqa: PLC0415 (heavy; loaded only when used)

    exp = load_experiment("ratio_2").replace(optimiser="bo", optimiser_config=BOConfig())
    env = dict(os.environ, FLAPLAB_ROOT=str(ROOT))
    cmd = [sys.executable, "-m", "flaplab.cli", "sil", "--speed", "1", "--seed", str(seed)]
    cmd += ["--noise", "1"]
    server = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    try:
        assert server.stdout is not None
        path = server.stdout.readline().strip()
        if not path.startswith("/dev/"):
            raise SystemExit(f"bench/rig.py: `flaplab sil` did not give a pty ({path!r})")
        shutil.rmtree(run_dir, ignore_errors=True)
        t0 = time.process_time()
        resumes, stopped = 0, None
        try:
            start_run(
                exp,
                rig=path,
                episodes=episodes,
                seed=seed,
                run_dir=run_dir,
                progress=False,
                ask_ahead=ask_ahead,
            )
        except RigError as exc:
            # a fault whose cause outlasted the clearing (a runaway's free swing): as an
            # operator would, resume with --clear-faults; the time it took counts as idle
            stopped = str(exc)
            while stopped is not None and resumes < MAX_RESUMES:
                resumes += 1
                try:
                    resume_run(run_dir, progress=False, clear_faults=True, log=lambda m: None)
                    stopped = None
                except FlaplabError as again:
                    stopped = str(again)
        except FlaplabError as exc:  # e.g. the link too bad to use (the watchdog, again and again)
            stopped = str(exc)
        cpu = time.process_time() - t0
    finally:
        server.terminate()
        server.wait(10)
    run, _ = RunDir.open(run_dir)
    out = utilisation(run.episodes)
    run.close()
    out["host_cpu_s"] = round(cpu, 2)
    out["resumed_after_a_fault"] = resumes
    out["stopped"] = stopped  # None: all episodes ran; else why the run stopped (over what ran)
    return out


def efficiency(seeds: int, episodes: int, runs: Path) -> dict:
    os.environ.setdefault("FLAPLAB_ROOT", str(ROOT))
    import numpy as np  # noqa: PLC0415 (heavy; loaded only when used)

    from flaplab.compare.runner import NoiseFreeEvaluator  # noqa: PLC0415 (heavy; loaded only when used)
    from flaplab.experiments import load_experiment  # noqa: PLC0415 (heavy; loaded only when used)
    from flaplab.optim.bo import BOConfig  # noqa: PLC0415 (heavy; loaded only when used)
    from flaplab.runs import RunDir  # noqa: PLC0415 (heavy; loaded only when used)
    from flaplab.train import build_optimiser, start_run  # noqa: PLC0415 (heavy; loaded only when used)

    exp = load_experiment("ratio_2").replace(optimiser="bo", optimiser_config=BOConfig())
    out: dict = {"experiment": "ratio_2", "optimiser": "bo", "episodes": episodes}
    for mode, ahead in (("serial", False), ("ask_ahead", True)):
        values = []
        for seed in range(seeds):
            d = runs / f"efficiency-{mode}-s{seed}"
            shutil.rmtree(d, ignore_errors=True)
            start_run(
                exp,
                rig="sil",
                episodes=episodes,
                seed=seed,
                run_dir=d,
                progress=False,
                ask_ahead=ahead,
            )
            run, _ = RunDir.open(d)
            _, state = run.load_checkpoint()
            run.close()
            opt = build_optimiser(exp, seed, episodes)
            opt.load_state_dict(state)
            ev = NoiseFreeEvaluator(exp, "sil", seed, 1)
            try:
                values.append(round(float(ev(np.asarray(opt.recommend()))), 5))
            finally:
                ev.close()
        out[mode] = values
        out[f"{mode}_median"] = float(np.median(values))
    return out


def _rounded(x: float | None) -> float | None:
    return None if x is None else round(x, 4)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=None, help="30 (--efficiency: 100)")
    ap.add_argument("--efficiency", action="store_true", help="BO asking ahead vs serially")
    ap.add_argument("--seeds", type=int, default=3, help="--efficiency: seeds per mode")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--serial", action="store_true", help="also the serial run, for comparison")
    ap.add_argument("--runs", type=Path, default=ROOT / "build" / "bench-rig")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "bench.json")
    args = ap.parse_args(argv)
    if args.episodes is None:
        args.episodes = 100 if args.efficiency else 30
    if args.episodes < 2 or args.seeds < 1:
        ap.error("--episodes must be >= 2 and --seeds >= 1")
    if args.efficiency:
        eff = efficiency(args.seeds, args.episodes, args.runs)
        merge_json(args.out, {"rig_ask_ahead_efficiency": eff})
        print(
            f"rig_ask_ahead_efficiency: ratio_2, BO, {args.episodes} episodes, noise-free reward "
            f"of the recommendation, median over {args.seeds} seeds: serial "
            f"{eff['serial_median']:.4g}, asking ahead {eff['ask_ahead_median']:.4g}"
        )
        return 0
    _board_priority()  # the host's (the server's is set in its own process)
    load0 = os.getloadavg()[0]
    ahead = run_on_pty(args.episodes, args.seed, True, args.runs / "ask-ahead")
    out: dict = {
        "rig_utilisation": _rounded(ahead.pop("utilisation")),
        "rig_utilisation_detail": {
            "experiment": "ratio_2",
            "optimiser": "bo",
            "sil": "flaplab sil --speed 1 (pty)",
            "seed": args.seed,
            **ahead,
        },
    }
    if args.serial:
        serial = run_on_pty(args.episodes, args.seed, False, args.runs / "serial")
        out["rig_utilisation_serial"] = _rounded(serial.pop("utilisation"))
        out["rig_utilisation_detail"]["serial"] = serial
    out["rig_utilisation_detail"]["load_average_1min"] = [
        round(load0, 2),
        round(os.getloadavg()[0], 2),
    ]
    merge_json(args.out, out)
    d = out["rig_utilisation_detail"]
    line = (
        f"rig_utilisation {out['rig_utilisation']}  ({d['episodes']} episodes of ratio_2 with BO "
        f"at real time: {d.get('episode_s')} s in episodes of {d.get('wall_s')} s wall; "
        f"{d.get('chained')} chained, {d.get('out_of_bounds')} out of bounds, {d.get('reruns')} "
        "reruns)"
    )
    if d["stopped"]:
        line += f"; the run stopped after {d['episodes']} episodes: {d['stopped']}"
    if args.serial:
        line += f"; serial {out['rig_utilisation_serial']}"
    print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
