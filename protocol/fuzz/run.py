#!/usr/bin/env python3
"""Protocol fuzzing: the C++ decoder (ASan + UBSan build), the Python decoder, and both
against each other on the same streams. Writes a JSON summary; exit 1 on any finding.

    run.py --seed 1 --frames-cpp 1000000 --frames-py 100000 --out build/fuzz.json

C++: `fuzz_decoder` runs in chunks (one process each, two at a time); a chunk that dies (a
sanitizer report, a signal) is a crash, with its first lines in `cpp_crash_log`. Python:
fuzz_py.run in process; an exception is a crash. Differential: `--frames-diff` iterations of
the Python mutator as one stream through `vector_driver raw` and the Python decoder; every
event must be the same. Keys: frames_cpp, crashes_cpp, corrupt_accepted_cpp, desyncs_cpp,
frames_py, crashes_py, corrupt_accepted_py, desyncs_py, diff_frames, diff_mismatches, ...
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "host"))

import fuzz_py  # noqa: E402

from flaplab import protocol as P  # noqa: E402

FUZZER = ROOT / "build/protocol/fuzz_decoder"
DRIVER = ROOT / "build/protocol/vector_driver"


def run_cpp(seed: int, frames: int, chunks: int, jobs: int) -> dict:
    per = [frames // chunks + (1 if i < frames % chunks else 0) for i in range(chunks)]

    def one(i: int) -> dict:
        r = subprocess.run(
            [str(FUZZER), "--seed", str(seed * 1000 + i), "--frames", str(per[i])],
            capture_output=True,
            text=True,
        )
        if r.returncode != 0 or not r.stdout.strip():
            return {"crashed": True, "log": (r.stderr or f"exit {r.returncode}")[:4000]}
        return json.loads(r.stdout)

    total = {
        "frames_cpp": 0,
        "crashes_cpp": 0,
        "corrupt_accepted_cpp": 0,
        "desyncs_cpp": 0,
        "mutated_accepted_cpp": 0,
        "accepted_cpp": 0,
        "bytes_cpp": 0,
        "cpp_crash_log": None,
        "counters_agree_cpp": True,
    }
    with cf.ThreadPoolExecutor(max_workers=jobs) as ex:
        for res in ex.map(one, range(chunks)):
            if res.get("crashed"):
                total["crashes_cpp"] += 1
                total["cpp_crash_log"] = total["cpp_crash_log"] or res["log"]
                continue
            total["frames_cpp"] += res["frames"]
            total["corrupt_accepted_cpp"] += res["corrupt_accepted"]
            total["desyncs_cpp"] += res["desyncs"]
            total["mutated_accepted_cpp"] += res["mutated_accepted"]
            total["accepted_cpp"] += res["accepted"]
            total["bytes_cpp"] += res["bytes"]
            total["counters_agree_cpp"] &= res["counters_agree"]
    return total


def run_py(seed: int, frames: int) -> dict:
    r = fuzz_py.run(seed, frames)
    return {
        "frames_py": r["frames"],
        "crashes_py": r["crashes"],
        "corrupt_accepted_py": r["corrupt_accepted"],
        "desyncs_py": r["desyncs"],
        "mutated_accepted_py": r["mutated_accepted"],
        "accepted_py": r["accepted"],
        "bytes_py": r["bytes"],
        "py_crash_log": r["first_crash"],
    }


def python_events(stream: bytes) -> list[str]:
    out = []
    for ev in P.FrameDecoder().feed(stream):
        if ev.status is P.FrameStatus.FRAME_READY:
            f = ev.frame
            out.append(f"F {f.version} {f.type} {f.seq} {f.payload.hex() or '-'}")
        else:
            out.append(ev.status.name)
    return out


def run_diff(seed: int, frames: int) -> dict:

    rng = random.Random(seed + 7919)
    stream = b"".join(fuzz_py.stream_for(rng, i, 2 * i)[1] for i in range(frames))
    r = subprocess.run([str(DRIVER), "raw"], input=stream, capture_output=True, check=True)
    cpp = r.stdout.decode().splitlines()
    assert cpp and cpp[-1].startswith("COUNTERS"), "vector_driver raw gave no counters"
    cpp = cpp[:-1]
    py = python_events(stream)
    mismatches = sum(a != b for a, b in zip(cpp, py, strict=False)) + abs(len(cpp) - len(py))
    first = next((i for i, (a, b) in enumerate(zip(cpp, py, strict=False)) if a != b), None)
    return {
        "diff_frames": frames,
        "diff_events": len(py),
        "diff_mismatches": mismatches,
        "diff_first_mismatch": None if first is None else {"cpp": cpp[first], "py": py[first]},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--frames-cpp", type=int, default=1_000_000)
    ap.add_argument("--frames-py", type=int, default=100_000)
    ap.add_argument("--frames-diff", type=int, default=None, help="default: frames_py / 5")
    ap.add_argument(
        "--chunks", type=int, default=None, help="C++ processes (default ~100k frames each)"
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    for tool in (FUZZER, DRIVER):
        if not tool.exists():
            print(f"{tool} missing: run `make protocol-tools`", file=sys.stderr)
            return 2
    chunks = args.chunks or max(1, min(20, args.frames_cpp // 100_000))
    t0 = time.monotonic()
    res = {"seed": args.seed}
    res.update(run_cpp(args.seed, args.frames_cpp, chunks, args.jobs))
    t1 = time.monotonic()
    res.update(run_py(args.seed, args.frames_py))
    t2 = time.monotonic()
    res.update(
        run_diff(
            args.seed,
            args.frames_diff if args.frames_diff is not None else max(1, args.frames_py // 5),
        )
    )
    res["seconds_cpp"] = round(t1 - t0, 2)
    res["seconds_py"] = round(t2 - t1, 2)
    res["seconds_diff"] = round(time.monotonic() - t2, 2)
    findings = (
        res["crashes_cpp"]
        + res["corrupt_accepted_cpp"]
        + res["desyncs_cpp"]
        + res["crashes_py"]
        + res["corrupt_accepted_py"]
        + res["desyncs_py"]
        + res["diff_mismatches"]
        + (0 if res["counters_agree_cpp"] else 1)
    )
    res["ok"] = findings == 0
    text = json.dumps(res, indent=1)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_name(f".{args.out.name}.{os.getpid()}.tmp")
        tmp.write_text(text + "\n")
        tmp.replace(args.out)
    summary = {
        k: res[k]
        for k in (
            "frames_cpp",
            "crashes_cpp",
            "corrupt_accepted_cpp",
            "desyncs_cpp",
            "frames_py",
            "crashes_py",
            "corrupt_accepted_py",
            "desyncs_py",
            "diff_frames",
            "diff_mismatches",
            "seconds_cpp",
            "seconds_py",
        )
    }
    print("protocol fuzz:", json.dumps(summary))
    return 0 if res["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
