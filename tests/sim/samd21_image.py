"""The real Mechaduino image for the emulator tests: `make firmware-image` once per test session
(make decides whether it is stale; a file lock keeps parallel workers from building at once)."""

from __future__ import annotations

import fcntl
import subprocess
from pathlib import Path

from flaplab.protocol import calib as C
from flaplab_sim.paths import build_dir, source_root
from flaplab_sim.samd21.board import ideal_calibration_points

_built: Path | None = None


def image_path() -> Path:
    global _built
    if _built is None:
        root = source_root()
        lock = build_dir() / ".firmware-image.lock"
        lock.parent.mkdir(parents=True, exist_ok=True)
        with open(lock, "w") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            proc = subprocess.run(
                ["make", "-s", "-C", str(root), "firmware-image", "samd21-hook"],
                capture_output=True,
                text=True,
            )
        if proc.returncode != 0:
            raise RuntimeError(f"make firmware-image failed:\n{proc.stderr or proc.stdout}")
        _built = build_dir() / "firmware" / "firmware.elf"
    return _built


def ideal_calibration_blob(options=None) -> bytes:
    """The blob of a perfect calibration run on the emulated board (see
    flaplab_sim.samd21.board.ideal_calibration_points)."""
    points = ideal_calibration_points(options)
    return C.pack_blob(C.CalibTable(steps_per_rev=200, direction=1, points=points))
