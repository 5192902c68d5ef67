"""flaplab flash: build and upload the Mechaduino firmware (firmware/) with PlatformIO."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from ..errors import FlaplabError
from ..paths import repo_root

HELP = "build and upload the Mechaduino firmware with PlatformIO (pio run -t upload)"

INSTALL_HINT = (
    "PlatformIO's `pio` command is not installed (or not on PATH); install PlatformIO Core "
    "(for example `pipx install platformio`, or `.venv/bin/pip install platformio`), then rerun. "
    "The first build downloads the SAMD platform and toolchain, so it needs the network."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", help="upload port (default: PlatformIO finds the board)")
    p.add_argument(
        "--env", default="mechaduino", help="PlatformIO environment of firmware/platformio.ini"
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


def run(args: argparse.Namespace) -> int:

    pio = find_pio()
    if pio is None:
        raise FlaplabError(INSTALL_HINT)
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
        print(
            "uploaded. The upload erased the calibration table: "
            "`flaplab calibrate PORT import mechaduino.flcb` (or `calibrate PORT run`)"
        )
    return 0
