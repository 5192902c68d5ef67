"""Where the SIL's native sources and build live: the checkout that holds firmware/ (the firmware
core and the SIL board layer) and its build/ directory. An installed flaplab (`pip install .`)
has no checkout: the package build put the SIL library into the package (`packaged_library`)."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import SimError

#: The SIL library an installed package carries (the package build copies it here).
PACKAGED_SIL_LIBRARY = Path(__file__).resolve().parent / "sil" / "libflaplab_sil.so"


def has_checkout() -> bool:
    """True when the firmware sources are there to build from ($FLAPLAB_ROOT or the checkout
    this package lies in)."""
    env = os.environ.get("FLAPLAB_ROOT")
    root = Path(env) if env else Path(__file__).resolve().parents[2]
    return (root / "firmware" / "sil" / "sil_api.h").is_file()


def source_root() -> Path:
    """The checkout root: $FLAPLAB_ROOT if set, else the directory above sim/flaplab_sim."""
    env = os.environ.get("FLAPLAB_ROOT")
    root = Path(env) if env else Path(__file__).resolve().parents[2]
    if not (root / "firmware" / "sil" / "sil_api.h").is_file():
        raise SimError(
            f"cannot find the flaplab sources at {root} (no firmware/sil/sil_api.h); "
            "run from the repository (`make setup`), or install the package (`pip install .`)"
        )
    return root


def build_dir() -> Path:
    """The native build output directory (the SIL library)."""
    return source_root() / "build"
