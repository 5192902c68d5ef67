"""flaplab flash: upload the Mechaduino firmware, with PlatformIO when it is installed, else the
image `make firmware-image` built (build/firmware/firmware.bin) with bossac (flaplab.flashing:
the 1200-baud touch, the bootloader's port, the write at 0x2000 with verify and reset)."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from .. import flashing
from ..errors import FlaplabError
from ..paths import repo_root

HELP = (
    "upload the Mechaduino firmware (PlatformIO when installed, else bossac + make firmware-image)"
)

INSTALL_HINT = (
    "PlatformIO's `pio` command is not installed (or not on PATH); install PlatformIO Core "
    "(for example `pipx install platformio`, or `.venv/bin/pip install platformio`), then rerun. "
    "The first build downloads the SAMD platform and toolchain, so it needs the network."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", help="the board's port (default: found by its USB id)")
    p.add_argument(
        "--tool",
        choices=("auto", "pio", "bossac"),
        default="auto",
        help="auto (default): PlatformIO if installed, else bossac",
    )
    p.add_argument(
        "--env", default="mechaduino", help="PlatformIO environment of firmware/platformio.ini"
    )
    p.add_argument(
        "--image", type=Path, help="bossac: the image (default build/firmware/firmware.bin)"
    )
    p.add_argument(
        "--bootloader",
        action="store_true",
        help="bossac: PORT is already the bootloader's (after a double tap on reset): no touch",
    )
    p.add_argument("--build-only", action="store_true", help="build, do not upload")


def find_pio() -> str | None:
    for name in ("pio", "platformio"):
        found = shutil.which(name)
        if found:
            return found
    venv = Path(sys.executable).parent
    for name in ("pio", "platformio"):
        if (venv / name).exists():
            return str(venv / name)
    return None


def find_bossac() -> str | None:
    return shutil.which("bossac")


def run(args: argparse.Namespace) -> int:
    tool = args.tool
    if tool == "auto":
        tool = "pio" if find_pio() else "bossac"
    if tool == "pio":
        pio = find_pio()
        if pio is None:
            raise FlaplabError(INSTALL_HINT)
        return run_pio(pio, args)
    bossac = find_bossac()
    if bossac is None and not args.build_only:
        raise FlaplabError(
            f"neither PlatformIO's `pio` nor `bossac` is on PATH; {flashing.BOSSA_HINT}"
        )
    return run_bossac(bossac or "bossac", args)


def run_pio(pio: str, args: argparse.Namespace) -> int:
    project = repo_root() / "firmware"
    if not (project / "platformio.ini").is_file():
        raise FlaplabError(f"no PlatformIO project at {project} (platformio.ini is missing)")
    cmd = [pio, "run", "-d", str(project), "-e", args.env]
    if not args.build_only:
        cmd += ["-t", "upload"]
        if args.port:
            cmd += ["--upload-port", args.port]
    print("$ " + " ".join(cmd), flush=True)
    rc = subprocess.call(cmd)
    if rc != 0:
        raise FlaplabError(f"PlatformIO failed (exit {rc}); see its output above")
    if not args.build_only:
        print_uploaded()
    return 0


def run_bossac(bossac: str, args: argparse.Namespace) -> int:
    if args.build_only:
        cmd = ["make", "-C", str(repo_root()), "firmware-image"]
        print("$ " + " ".join(cmd), flush=True)
        rc = subprocess.call(cmd)
        if rc != 0:
            raise FlaplabError(f"make firmware-image failed (exit {rc}); see its output above")
        return 0
    image = args.image or repo_root() / "build" / "firmware" / "firmware.bin"
    flashing.check_image(image)
    port, in_bootloader = args.port, args.bootloader
    if port is None:
        app, boot = flashing.find_board_ports()
        if boot:
            port, in_bootloader = boot[0], True
        elif app:
            port = app[0]
        else:
            raise FlaplabError(
                "no Mechaduino found on USB (Arduino 2341:804D, or its bootloader 2341:004D); "
                "plug it in, or pass --port"
            )
    if not in_bootloader:
        before = flashing.list_serial_ports()
        print(f"1200-baud touch on {port}: resetting into the bootloader", flush=True)
        flashing.touch_1200(port)
        port = flashing.wait_for_bootloader_port(before, port)
        print(f"bootloader on {port}", flush=True)
    cmd = flashing.bossac_command(bossac, port, image)
    print("$ " + " ".join(cmd), flush=True)
    rc = subprocess.call(cmd)
    if rc != 0:
        raise FlaplabError(f"bossac failed (exit {rc}); see its output above")
    print_uploaded()
    return 0


def print_uploaded() -> None:
    print(
        "uploaded. The upload erased the calibration table: "
        "`flaplab calibrate PORT import mechaduino.flcb` (or `calibrate PORT run`)"
    )
