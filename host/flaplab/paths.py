"""Where flaplab's files are. From a checkout (`make setup`, an editable install) the protocol
schema and the native build live beside the package; an installed flaplab (`pip install .`)
carries what it needs as package data (the experiments, the protocol schema, the SIL library)
and needs no checkout and no FLAPLAB_ROOT."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import FlaplabError

#: The package directory (host/flaplab in a checkout, site-packages/flaplab when installed).
PACKAGE_DIR = Path(__file__).resolve().parent


def checkout_root() -> Path | None:
    """The checkout root ($FLAPLAB_ROOT if set, else the directory above host/flaplab), or None
    for an installed flaplab without its checkout."""
    env = os.environ.get("FLAPLAB_ROOT")
    root = Path(env) if env else PACKAGE_DIR.parents[1]
    return root if (root / "protocol" / "messages.toml").is_file() else None


def repo_root() -> Path:
    """The checkout root, for what only a checkout has (the firmware project, benchmarks)."""
    root = checkout_root()
    if root is None:
        raise FlaplabError(
            "this needs the flaplab source checkout (an installed flaplab has no firmware "
            "project): run it from a clone of the repository (`make setup`)"
        )
    return root


def build_dir() -> Path:
    """The build output directory of the checkout (native libraries, benchmarks, fuzz results)."""
    return repo_root() / "build"


def runs_dir() -> Path:
    """Where runs go by default: runs/ of the checkout, or ./runs for an installed flaplab."""
    root = checkout_root()
    return (root if root is not None else Path.cwd()) / "runs"
