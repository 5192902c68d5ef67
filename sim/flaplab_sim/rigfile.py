"""rig.toml: one rig's parameters in the names and units of `flaplab_sim.rig.RigParams`.

    [params]                       # every physical field of RigParams, SI units in the names
    servo_mass_kg = 0.1
    ...
    [identification]               # optional, written by `flaplab identify`: informational only
    ...

`load_rig(path)` returns the RigParams; `dump_rig(params, path, identification=...)` writes one
that `load_rig` reads back to the same RigParams. The sensor fields (encoder_quantise,
encoder_counts_per_rev, encoder_noise_rad) are optional in [params]: they describe the SIL's
simulated sensor, which the `noise=` option of sil:// sets, not the rig. Every other field is
required, and an unknown key, a value of the wrong type or out of range, or a file that is not
TOML is an error (RigFileError, one line naming the file and the key) -- a twin built on a
half-written file would silently be the placeholder rig.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any

from .rig import RigParams

#: Fields of RigParams that rig.toml may leave out (the simulated sensor, not the rig).
OPTIONAL_FIELDS = ("encoder_quantise", "encoder_counts_per_rev", "encoder_noise_rad")


class RigFileError(ValueError):
    """A rig.toml that cannot be used (missing, not TOML, a key missing, unknown or invalid)."""


def load_rig(path: str | Path) -> RigParams:
    """The RigParams of a rig.toml (see the module docstring)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RigFileError(f"rig file {path} does not exist") from None
    except OSError as exc:
        raise RigFileError(f"cannot read rig file {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise RigFileError(f"rig file {path} is not UTF-8 text") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RigFileError(f"rig file {path} is not valid TOML: {exc}") from None
    return params_from_dict(doc.get("params"), str(path))


def params_from_dict(table: Any, where: str = "rig file") -> RigParams:
    """RigParams from the [params] table of a rig.toml (already parsed)."""
    if not isinstance(table, dict):
        raise RigFileError(f"{where}: no [params] table (the RigParams fields, SI units)")
    known = {f.name: f for f in fields(RigParams)}
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise RigFileError(
            f"{where}: unknown parameter(s) {', '.join(unknown)} in [params] "
            f"(known: the fields of flaplab_sim.rig.RigParams)"
        )
    missing = [n for n in known if n not in table and n not in OPTIONAL_FIELDS]
    if missing:
        raise RigFileError(f"{where}: [params] lacks {', '.join(missing)}")
    values: dict[str, Any] = {}
    for name, value in table.items():
        if name == "encoder_quantise":
            if not isinstance(value, bool):
                raise RigFileError(f"{where}: {name} must be true or false, got {value!r}")
        elif name == "encoder_counts_per_rev":
            if isinstance(value, bool) or not isinstance(value, int):
                raise RigFileError(f"{where}: {name} must be an integer, got {value!r}")
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise RigFileError(f"{where}: {name} must be a number, got {value!r}")
        else:
            value = float(value)
        values[name] = value
    try:
        return RigParams(**values)
    except ValueError as exc:
        raise RigFileError(f"{where}: {exc}") from None


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(int(v))
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"rig.toml cannot hold a non-finite value {v!r}")
        return repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"rig.toml cannot hold {type(v).__name__} values")


def _table(name: str, d: dict[str, Any], out: list[str]) -> None:
    scalars = {k: v for k, v in d.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in d.items() if isinstance(v, dict)}
    out.append(f"[{name}]")
    out.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
    out.append("")
    for k, v in tables.items():
        _table(f"{name}.{k}", v, out)


def dumps_rig(
    params: RigParams, identification: dict[str, Any] | None = None, comment: str = ""
) -> str:
    """The text of a rig.toml for `params` (floats written exactly: repr round-trips)."""
    out = [f"# {line}" if line else "#" for line in comment.splitlines()]
    if out:
        out.append("")
    _table("params", params.as_dict(), out)
    if identification:
        _table("identification", identification, out)
    return "\n".join(out).rstrip("\n") + "\n"


def dump_rig(
    params: RigParams,
    path: str | Path,
    identification: dict[str, Any] | None = None,
    comment: str = "",
) -> None:
    """Write `params` (and the optional [identification] table) to path as rig.toml."""
    Path(path).write_text(dumps_rig(params, identification, comment), encoding="utf-8")
