"""Instructions of bench/sil.py's link-driven run, counted by callgrind (a figure that does not
depend on how loaded the machine is; the CPU-time figures of bench/sil.py do).

    .venv/bin/python bench/sil_instructions.py [--deliver batch|first] [--watchdog-ms N]

Runs itself under `valgrind --tool=callgrind` with instrumentation off, warms up (imports, the
numba cache, two short runs), switches instrumentation on (`callgrind_control -i on`) for one
40-episode bench_sil run and off after it, then prints the run's instructions: all of them, the
native SIL's (everything under ctypes' ffi_call: the lockstep, the device's answers) and the
host's (the rest: the link, the port, the bench loop). A few minutes; needs valgrind.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def inner(deliver: str, watchdog_ms: int | None) -> None:
    sys.path.insert(0, str(ROOT / "bench"))
    import sil  # noqa: PLC0415 (bench/sil.py, after the path is set)

    kw = {"deliver": deliver, "watchdog_ms": watchdog_ms}
    sil.bench_sil(2, 1.0, 1, **kw)
    sil.bench_sil(3, 1.0, 1, **kw)
    pid = str(os.getpid())
    subprocess.run(["callgrind_control", "-i", "on", pid], check=True, capture_output=True)
    r = sil.bench_sil(40, 1.0, 1, **kw)
    subprocess.run(["callgrind_control", "-i", "off", pid], check=True, capture_output=True)
    print(f"{r['episodes']} episodes, {r['sim_s']:.1f} s simulated, {r['link_keepalives']} PINGs")


def _ir(annotate: str, pattern: str) -> int:
    m = re.search(r"^\s*([\d,]+)\s+\([^)]*\)\s+" + pattern, annotate, re.MULTILINE)
    if m is None:
        raise SystemExit(f"bench/sil_instructions.py: no {pattern!r} in callgrind's output")
    return int(m.group(1).replace(",", ""))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--deliver", choices=["batch", "first"], default="batch")
    ap.add_argument("--watchdog-ms", type=int, default=None)
    ap.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.inner:
        inner(args.deliver, args.watchdog_ms)
        return 0
    for tool in ("valgrind", "callgrind_control", "callgrind_annotate"):
        if shutil.which(tool) is None:
            raise SystemExit(
                f"bench/sil_instructions.py: {tool} is missing (apt-get install valgrind)"
            )
    out = ROOT / "build" / f"sil-callgrind-{args.deliver}-{args.watchdog_ms or 'default'}.out"
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = ["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}"]
    cmd += [sys.executable, __file__, "--inner", "--deliver", args.deliver]
    if args.watchdog_ms is not None:
        cmd += ["--watchdog-ms", str(args.watchdog_ms)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"bench/sil_instructions.py: the run failed:\n{proc.stderr[-2000:]}")
    report = subprocess.run(
        ["callgrind_annotate", "--inclusive=yes", str(out)], capture_output=True, text=True
    ).stdout
    total = _ir(report, "PROGRAM TOTALS")
    native = _ir(report, r"\?\?\?:ffi_call ")
    print(proc.stdout.strip())
    print(
        f"sil_instructions {total / 1e6:,.1f} M  (native SIL {native / 1e6:,.1f} M, host "
        f"{(total - native) / 1e6:,.1f} M; deliver={args.deliver}, watchdog_ms "
        f"{args.watchdog_ms or 'default'}; callgrind output {out.relative_to(ROOT)})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
