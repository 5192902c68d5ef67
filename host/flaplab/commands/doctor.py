"""flaplab doctor PORT: bring-up checks of a new board, in order, pass/fail and what to do
(flaplab.doctor)."""

from __future__ import annotations

import argparse

from ..doctor import diagnose
from ..link import Link

HELP = (
    "check a new board step by step: versions, loop rate, encoder, calibration, direction, "
    "gravity, servo"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("port", help="a serial port (e.g. /dev/ttyACM0), a pyserial URL, or sil://...")


def run(args: argparse.Namespace) -> int:
    with Link.open(args.port) as link:
        checks = diagnose(link)
    for c in checks:
        print(f"{'PASS' if c.ok else 'FAIL'}  {c.name:12s} {c.detail}")
        if c.advice and (not c.ok or c.name == "gravity" or c.name == "servo"):
            print(f"      {'':12s} -> {c.advice}")
    failed = [c for c in checks if not c.ok]
    if failed:
        print(f"doctor: {failed[0].name} failed; fix it and run `flaplab doctor {args.port}` again")
        return 1
    print("doctor: every check passed")
    return 0
