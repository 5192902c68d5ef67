"""flaplab info PORT: what the device says about itself (HELLO), its config and its status."""

from __future__ import annotations

import argparse
import math

from .. import protocol as P
from ..link import Link
from ..session import fault_names

HELP = "show a device's HELLO (versions, limits), its controller config and its status"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("port", help="a serial port (e.g. /dev/ttyACM0), a pyserial URL, or sil://...")


def _fields(msg) -> list[tuple[str, object]]:
    return [(f.name, getattr(msg, f.name)) for f in msg.SPEC.fields if f.name != "re_seq"]


def _fmt(name: str, value) -> str:
    if isinstance(value, P.WireEnum):
        return str(value)
    if name == "schema_hash":
        return f"0x{value:08X}"
    if name.endswith("_rad") and "_per_" not in name and isinstance(value, float):
        return f"{value:.6g} ({math.degrees(value):.4g} deg)"
    if name in ("faults", "fault_bits"):
        return f"0x{value:08X} ({', '.join(fault_names(value)) or 'none'})"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def run(args: argparse.Namespace) -> int:

    with Link.open(args.port) as link:
        status = link.request(P.GetStatus())
        config = link.request(P.GetConfig())
        for title, msg in (("HELLO", link.info), ("CONFIG", config), ("STATUS", status)):
            print(f"{title}")
            for name, value in _fields(msg):
                print(f"  {name:24s} {_fmt(name, value)}")
        print(
            f"host protocol {P.PROTOCOL_VERSION}, schema 0x{P.SCHEMA_HASH:08X} (matches the device)"
        )
    return 0
