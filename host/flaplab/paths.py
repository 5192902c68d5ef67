"""Where the repository's shared files are. flaplab runs from its source checkout (editable
install): the protocol schema, experiments and the native build live beside the package."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import FlaplabError


def repo_root() -> Path:
    """The checkout root: $FLAPLAB_ROOT if set, else the directory above host/flaplab."""
    env = os.environ.get("FLAPLAB_ROOT")
    root = Path(env) if env else Path(__file__).resolve().parents[2]
    if not (root / "protocol" / "messages.toml").is_file():
        raise FlaplabError(
            f"cannot find the flaplab checkout at {root} (no protocol/messages.toml); "
            "install flaplab editable from its repository (`make setup`) or set FLAPLAB_ROOT"
        )
    return root


def build_dir() -> Path:
    """The build output directory (native libraries, benchmarks, fuzz results)."""
    return repo_root() / "build"


def runs_dir() -> Path:
    """Where runs go by default: runs/ of the checkout, or ./runs for an installed flaplab."""
    try:
        return repo_root() / "runs"
    except FlaplabError:
        return Path.cwd() / "runs"
