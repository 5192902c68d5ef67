"""flaplab.protocol.schema for the generators, imported without running flaplab/__init__.py and
flaplab/protocol/__init__.py: that package binds the generated messages.py at import and refuses
a stale one, and the generators are what makes it current. schema.py needs only the standard
library, flaplab.errors and flaplab.paths.

    from schema_module import schema        # (protocol/ on sys.path: the scripts' own folder)
    s = schema.load_schema(path)
"""

from __future__ import annotations

import importlib
import sys
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _package_stub(name: str, path: Path) -> None:
    if name not in sys.modules:
        mod = types.ModuleType(name)
        mod.__path__ = [str(path)]
        sys.modules[name] = mod


_package_stub("flaplab", ROOT / "host" / "flaplab")
_package_stub("flaplab.protocol", ROOT / "host" / "flaplab" / "protocol")
schema = importlib.import_module("flaplab.protocol.schema")
