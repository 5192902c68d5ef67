"""`flaplab sil`: serve the SIL emulator on a pseudo-terminal for any serial tool.

    flaplab sil                         # real time, ideal sensor, no faults
    flaplab sil --noise 1 --seed 3      # AS5047-like sensor noise, seeded
    flaplab sil --rig rig.toml          # the plant of an identified rig (flaplab identify)
    flaplab sil --free                  # free-running: as fast as the machine goes
    flaplab sil --image                 # the real Mechaduino image on the emulated SAMD21
    flaplab sil --drop 0.001 --corrupt 0.001 --silent-after 30 --reset-at 60

It prints the device path (e.g. /dev/pts/7) on the first line of stdout, then serves until
Ctrl-C (or --duration seconds). Any tool that opens that path talks to the real firmware core in
lockstep with the rig model, exactly as to a board (HELLO says device_kind SIL). In-process code
can skip the pty: `serial.serial_for_url("sil://?seed=3&noise=1")` (see flaplab_sim.sil.port).
"""

from __future__ import annotations

import argparse
import os
import sys
from urllib.parse import quote

from flaplab_sim.rigfile import RigFileError, load_rig
from flaplab_sim.sil.pty import PtyServer

from ..errors import FlaplabError
from .argtypes import nonnegative_float, probability, seed, speed

HELP = "serve the SIL emulator on a pseudo-terminal and print its path"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=seed, default=0, help="seed of sensor noise and faults")
    parser.add_argument(
        "--noise",
        type=nonnegative_float,
        default=0.0,
        help="sensor: 0 ideal, X > 0 14-bit quantisation + X x default noise",
    )
    parser.add_argument(
        "--rig",
        metavar="FILE",
        default=None,
        help="the plant's parameters from a rig.toml (default: the placeholder rig)",
    )
    parser.add_argument(
        "--image",
        action="store_true",
        help="run the real Mechaduino image (make firmware-image) on the emulated SAMD21 "
        "instead of the core built for the PC (HELLO says BOARD; slower than real time)",
    )
    parser.add_argument("--drop", type=probability, default=0.0, help="probability a byte is lost")
    parser.add_argument(
        "--corrupt", type=probability, default=0.0, help="probability a byte is altered"
    )
    parser.add_argument(
        "--delay",
        type=probability,
        default=0.0,
        help="probability per byte that the stream stalls for --delay-ms",
    )
    parser.add_argument("--delay-ms", type=float, default=20.0, help="stall length (simulated ms)")
    parser.add_argument(
        "--silent-after",
        type=float,
        default=None,
        metavar="S",
        help="host bytes stop reaching the device after S simulated seconds",
    )
    parser.add_argument(
        "--reset-at",
        type=float,
        default=None,
        metavar="S",
        help="reset the device at S simulated seconds",
    )
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument(
        "--speed",
        type=speed,
        default=1.0,
        help="simulated seconds per wall second, > 0 (default 1: real time; --free: no pacing)",
    )
    pace.add_argument("--free", action="store_true", help="free-running (as fast as possible)")
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S wall seconds (default: until Ctrl-C)",
    )
    parser.add_argument(
        "--timeline",
        default=None,
        metavar="FILE",
        help="write one JSON line per change of the device's state or faults (wall clock, "
        "device time, q1) to FILE",
    )
    parser.add_argument(
        "--symlink",
        default=None,
        metavar="PATH",
        help="also make PATH a symlink to the device (removed on exit)",
    )


def url_of(args: argparse.Namespace) -> str:
    opts = [f"seed={args.seed}", f"noise={args.noise}"]
    if args.image:
        opts.append("board=image")
    if args.rig is not None:
        opts.append("rig=" + quote(os.path.abspath(args.rig), safe="/"))
    for name in ("drop", "corrupt", "delay"):
        if getattr(args, name):
            opts.append(f"{name}={getattr(args, name)}")
    if args.delay:
        opts.append(f"delay_ms={args.delay_ms}")
    if args.silent_after is not None:
        opts.append(f"silent_after={args.silent_after}")
    if args.reset_at is not None:
        opts.append(f"reset_at={args.reset_at}")
    return "sil://?" + "&".join(opts)


def run(args: argparse.Namespace) -> int:

    pacing = 0.0 if args.free else args.speed
    url = url_of(args)
    link = args.symlink
    if link:  # a clear error before any pty exists
        if os.path.lexists(link):
            raise FlaplabError(f"--symlink {link} already exists")
        where = os.path.dirname(os.path.abspath(link))
        if not os.path.isdir(where):
            raise FlaplabError(f"--symlink {link}: the directory {where} does not exist")
        if not os.access(where, os.W_OK):
            raise FlaplabError(f"--symlink {link}: the directory {where} is not writable")
    if args.rig is not None:
        try:
            load_rig(args.rig)  # a clear error before any pty exists
        except RigFileError as exc:
            raise FlaplabError(str(exc)) from None
    timeline = None
    if args.timeline is not None:
        try:
            timeline = open(args.timeline, "w", encoding="utf-8")  # noqa: SIM115 (closed below)
        except OSError as exc:
            raise FlaplabError(f"--timeline {args.timeline}: {exc.strerror}") from None
    try:
        server = PtyServer(url, speed=pacing, timeline=timeline)
    except (ValueError, OSError) as exc:
        if timeline is not None:
            timeline.close()
        raise FlaplabError(f"cannot start the SIL ({url}): {exc}") from None
    made_link = False
    try:
        if link:
            try:
                os.symlink(server.path, link)
            except OSError as exc:
                raise FlaplabError(f"--symlink {link}: {exc.strerror}") from None
            made_link = True
        print(server.path, flush=True)
        pace = "free-running" if pacing == 0 else f"{pacing:g}x real time"
        print(
            f"flaplab sil: {url} on {server.path} ({pace}); Ctrl-C to stop",
            file=sys.stderr,
            flush=True,
        )
        server.serve(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        if made_link and os.path.islink(link):
            os.unlink(link)
        server.close()
        if timeline is not None:
            timeline.close()
    return 0
