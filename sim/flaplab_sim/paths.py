"""Where the SIL's native sources and build live: the checkout that holds firmware/ (the firmware
core and the SIL board layer) and its build/ directory."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import SimError


def source_root() -> Path:
    """The checkout root: $FLAPLAB_ROOT if set, else the directory above sim/flaplab_sim."""
    env = os.environ.get("FLAPLAB_ROOT")
    root = Path(env) if env else Path(__file__).resolve().parents[2]
    if not (root / "firmware" / "sil" / "sil_api.h").is_file():
        raise SimError(
            f"cannot find the flaplab sources at {root} (no firmware/sil/sil_api.h); "
            "install flaplab editable from its repository (`make setup`) or set FLAPLAB_ROOT"
        )
    return root


def build_dir() -> Path:
    """The native build output directory (the SIL library)."""
    return source_root() / "build"
