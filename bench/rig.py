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
episode_ticks / loop_rate_hz, summed over the executed episodes, faulted ones up to their fault)
/ the wall time of the window. The window starts when the host turns episode 0's action into
its trajectory and checks it (its record's timing.started_unix: after the session's setup, the
run directory and the first ask) and ends when the outcome of the episode that ends last is
known (max of timing.started_unix + timing.wall_s: its result collected). HOLD between
episodes (the rig waiting for the host), out-of-bounds actions (which never reach the rig), the
soft stop after a fault (until the next START, which may come in it: SPEC 6.2) and the clearing
of faults all count as idle. What comes before the window (the link's HELLO, the session's
setup, the run directory) is not in the figure and is reported beside it:
`timeline.before_window` (from the bench's call of start_run to the window and to the first
motion). ratio_2's exploration faults often (TRACKING_LIMIT: the host clears it at once and
starts the next episode from the soft stop); a run that a lasting fault stops is resumed with
clear_faults, as an operator would (counted: resumed_after_a_fault); a run that stops anyway
(the link too bad: the watchdog again and again on a loaded machine) is measured over what it
ran, with `stopped` saying why.

Where the idle goes: the SIL writes its timeline (`flaplab sil --timeline`: every change of the
device's state or faults, on the wall clock) and the bench records the host's events (HostTrace:
asks, tells, loads, waits for results, clearing of faults, records), both next to the run
(build/bench-rig/ask-ahead-{device,host}-timeline.jsonl). `timeline` in bench.json and the
lines printed after the figure give the device's time per state over the window and every
stretch outside an episode (a gap) with the device's states and the host's events in it.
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
import json
import os
import shutil
import subprocess
import sys
import threading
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


class HostTrace:
    """The host's events of a run, on the wall clock (time.time(), as the SIL's timeline): the
    session's setup, each ask (and ask ahead) and tell, each LOAD (+ START), each wait for a
    result, each clearing of faults and recovery, each record written. The methods are wrapped
    for the run only (install() / remove()); nothing else changes."""

    #: (module, class, method, label); a label None: the method's own choice (see _label)
    WRAPPED = (
        ("flaplab.link", "Link", "open", "link_open"),
        ("flaplab.session", "RigSession", "setup", "setup"),
        ("flaplab.session", "RigSession", "submit", None),
        ("flaplab.session", "RigSession", "collect", "await_result"),
        ("flaplab.session", "RigSession", "clear_faults", "clear_faults"),
        ("flaplab.session", "RigSession", "recover", "recover"),
        ("flaplab.optim.base", "AskQueue", "current", None),
        ("flaplab.optim.base", "AskQueue", "ahead", "ask_ahead"),
        ("flaplab.optim.base", "AskQueue", "tell", "tell"),
        ("flaplab.runs", "RunDir", "append_episode", "record"),
        ("flaplab.runs", "RunDir", "create", "run_dir_create"),
        ("flaplab.runs", "RunDir", "add_session", "run_dir_session"),
        ("flaplab.train", "RigEvaluator", "begin", "begin"),
        ("flaplab.train", "RigEvaluator", "while_running", "while_running"),
        ("flaplab.train", "RigEvaluator", "finish", "finish"),
    )

    def __init__(self) -> None:
        self.events: list[dict] = []
        self._undo: list[tuple[type, str, object]] = []

    @staticmethod
    def _label(method: str, args: tuple, kwargs: dict) -> str | None:
        if method == "submit":
            return "load_behind" if kwargs.get("behind") else "load_start"
        if method == "current":  # asks only when nothing is outstanding
            return None if args[0]._asked else "ask"
        return method

    def install(self) -> None:
        import importlib  # noqa: PLC0415

        for module, cls_name, method, label in self.WRAPPED:
            cls = getattr(importlib.import_module(module), cls_name)
            orig = cls.__dict__[method]
            func = orig.__func__ if isinstance(orig, classmethod) else orig

            def wrapper(*args, _f=func, _label=label, _m=method, **kwargs):
                what = _label or self._label(_m, args, kwargs)
                t0 = time.time()
                try:
                    return _f(*args, **kwargs)
                finally:
                    if what is not None:
                        self.events.append(
                            {
                                "what": what,
                                "t0": t0,
                                "t1": time.time(),
                                "thread": threading.current_thread().name,
                            }
                        )

            setattr(cls, method, classmethod(wrapper) if isinstance(orig, classmethod) else wrapper)
            self._undo.append((cls, method, orig))

    def remove(self) -> None:
        for cls, method, orig in reversed(self._undo):
            setattr(cls, method, orig)
        self._undo = []


def read_timeline(path: Path) -> list[dict]:
    """The SIL's timeline (`flaplab sil --timeline`): one dict per state/fault change."""
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def breakdown(device: list[dict], host: list[dict], records: list[dict], t_begin: float) -> dict:
    """Where the wall time of a run goes: the device's states (from the SIL's timeline) over the
    utilisation's window and before it, and every stretch of it outside an episode (a gap) with
    the device's states and the host's events in it. t_begin: when the bench called start_run."""
    from flaplab import protocol as P  # noqa: PLC0415 (heavy; loaded only when used)

    def state_name(v: int) -> str:
        try:
            return P.State(v).name
        except ValueError:
            return str(v)

    w0 = records[0]["timing"]["started_unix"]
    w1 = max(r["timing"]["started_unix"] + r["timing"]["wall_s"] for r in records)
    # the device's states as intervals [t, next t)
    spans = []
    for a, b in zip(device, [*device[1:], None], strict=True):
        end = b["wall"] if b is not None else w1
        spans.append((a["wall"], end, state_name(a["state"]), a["faults"]))
    in_episode = {"BLEND", "SETTLE", "RECORD"}

    def clip(t0: float, t1: float, lo: float, hi: float) -> float:
        return max(0.0, min(t1, hi) - max(t0, lo))

    states: dict[str, float] = {}
    for t0, t1, name, _ in spans:
        d = clip(t0, t1, w0, w1)
        if d > 0:
            states[name] = states.get(name, 0.0) + d
    first_motion = next((t0 for t0, _, name, _ in spans if name in in_episode), None)
    before = {
        "start_run_to_window_s": round(w0 - t_begin, 3),
        "start_run_to_first_motion_s": (
            round(first_motion - t_begin, 3) if first_motion is not None else None
        ),
        "window_to_first_motion_s": (
            round(first_motion - w0, 3) if first_motion is not None else None
        ),
        "host": {},
    }
    for ev in host:
        d = clip(ev["t0"], ev["t1"], t_begin, first_motion or w0)
        if d > 0 and ev["thread"] == "MainThread":
            before["host"][ev["what"]] = round(before["host"].get(ev["what"], 0.0) + d, 3)
    # gaps: maximal stretches inside the window where the device is in no episode state
    gaps = []
    cur: dict | None = None
    for t0, t1, name, faults in spans:
        lo, hi = max(t0, w0), min(t1, w1)
        if hi <= lo:
            continue
        if name in in_episode:
            cur = None
            continue
        if cur is None:
            cur = {"t0": lo, "t1": hi, "device": []}
            gaps.append(cur)
        cur["t1"] = hi
        label = name if not faults else f"{name}[{','.join(fault_names(faults))}]"
        cur["device"].append((label, hi - lo))
    if gaps and gaps[0]["t0"] <= w0 and first_motion is not None and first_motion > w0:
        gaps[0]["first"] = True
    out_gaps = []
    for g in gaps:
        host_in: dict[str, float] = {}
        for ev in host:
            d = clip(ev["t0"], ev["t1"], g["t0"], g["t1"])
            if d > 0:
                key = ev["what"] if ev["thread"] == "MainThread" else f"{ev['what']} (thread)"
                host_in[key] = host_in.get(key, 0.0) + d
        dev: dict[str, float] = {}
        for label, d in g["device"]:
            dev[label] = dev.get(label, 0.0) + d
        out_gaps.append(
            {
                "at_s": round(g["t0"] - w0, 3),
                "idle_s": round(g["t1"] - g["t0"], 3),
                "device": {k: round(v, 3) for k, v in dev.items()},
                "host": {k: round(v, 3) for k, v in sorted(host_in.items(), key=lambda kv: -kv[1])},
            }
        )
    total_idle = sum(g["idle_s"] for g in out_gaps)
    return {
        "window_s": round(w1 - w0, 3),
        "device_states_s": {k: round(v, 3) for k, v in sorted(states.items())},
        "idle_s": round(total_idle, 3),
        "before_window": before,
        "gaps": out_gaps,
    }


def fault_names(bits: int) -> list[str]:
    from flaplab.session import fault_names as names  # noqa: PLC0415 (heavy; loaded only when used)

    return names(bits)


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
    shutil.rmtree(run_dir, ignore_errors=True)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    device_timeline = run_dir.parent / f"{run_dir.name}-device-timeline.jsonl"
    cmd += ["--timeline", str(device_timeline)]
    trace = HostTrace()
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
        t0 = time.process_time()
        resumes, stopped = 0, None
        trace.install()
        t_begin = time.time()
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
        finally:
            trace.remove()
        cpu = time.process_time() - t0
    finally:
        server.terminate()
        server.wait(10)
    run, _ = RunDir.open(run_dir)
    records = list(run.episodes)
    out = utilisation(records)
    run.close()
    host_timeline = run_dir.parent / f"{run_dir.name}-host-timeline.jsonl"
    host_timeline.write_text("".join(json.dumps(ev) + "\n" for ev in trace.events))
    if records:
        out["timeline"] = breakdown(read_timeline(device_timeline), trace.events, records, t_begin)
        out["timeline"]["files"] = [str(device_timeline), str(host_timeline)]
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
    print_timeline(d.get("timeline"))
    return 0


def print_timeline(tl: dict | None) -> None:
    """The breakdown (see breakdown()) as a few lines."""
    if not tl:
        return
    b = tl["before_window"]
    host = ", ".join(f"{k} {v:.3g} s" for k, v in b["host"].items())
    print(
        f"  before the window: {b['start_run_to_window_s']:.3g} s from start_run to the first "
        f"episode's preparation, {b['start_run_to_first_motion_s']} s to the first motion "
        f"(host: {host})"
    )
    states = ", ".join(f"{k} {v:.3g}" for k, v in tl["device_states_s"].items())
    print(f"  window {tl['window_s']} s, device states (s): {states}; idle {tl['idle_s']} s in:")
    for g in tl["gaps"]:
        dev = ", ".join(f"{k} {v:.3g}" for k, v in g["device"].items())
        host = ", ".join(f"{k} {v:.3g}" for k, v in list(g["host"].items())[:6])
        print(f"    at {g['at_s']:7.2f} s  {g['idle_s']:.3f} s  device: {dev}  host: {host}")


if __name__ == "__main__":
    sys.exit(main())
