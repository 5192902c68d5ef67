"""Shared pytest setup. Tests live in one folder per area (protocol, firmware, sim, host, optim,
rl)."""

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("FLAPLAB_ROOT", str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / "build" / "numba-cache"))
os.environ.setdefault("MPLBACKEND", "Agg")
