"""Register files of the emulated SAMD21 peripherals, and the names of every register.

Names and addresses come from the device headers of CMSIS-Atmel (`samd21/include/instance/*.h`:
`#define REG_TC5_COUNT16_CC0 (*(RwReg16*)0x42003418U)`), read from the pinned framework
directory (`framework_dir()`: $ARDUINO_SAMD_PKGS, else `../shared/vendor/arduino-samd` beside the
checkout), so an error names the register as the datasheet does.

A peripheral declares the registers it models (`Reg`: offset, size, reset value, writable mask,
optional read and write behaviour). Any access to an offset it does not declare, or with a width
that does not fit the register, raises `Unmodelled` naming the register: the emulation stops
there instead of answering 0.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from ..errors import SimError
from ..paths import source_root


class Unmodelled(SimError):
    """An access the emulator does not model (the emulation stops)."""


def framework_dir() -> Path:
    """The Arduino SAMD packages directory (PlatformIO layout), as firmware/image.mk finds it."""
    env = os.environ.get("ARDUINO_SAMD_PKGS")
    if env:
        return Path(env)
    root = source_root()
    git = root / ".git"
    if git.is_file():  # a worktree: beside the main checkout
        text = git.read_text().strip()
        if text.startswith("gitdir:"):
            common = Path(text.split(":", 1)[1].strip()).resolve().parents[1]
            return common.parent.parent / "shared" / "vendor" / "arduino-samd"
    return root.parent / "shared" / "vendor" / "arduino-samd"


_REG = re.compile(r"#define\s+REG_(\w+)\s+\(\*\((?:Rw|Ro|Wo)Reg(8|16)?\s*\*\)0x([0-9A-Fa-f]+)U?\)")


@lru_cache(maxsize=1)
def register_names() -> dict[int, tuple[str, int]]:
    """{address: (name, size in bytes)} of every SAMD21G18A register in CMSIS-Atmel."""
    inst = (
        framework_dir()
        / "framework-cmsis-atmel"
        / "CMSIS"
        / "Device"
        / "ATMEL"
        / "samd21"
        / "include"
        / "instance"
    )
    if not inst.is_dir():
        raise SimError(
            f"cannot find the CMSIS-Atmel SAMD21 headers at {inst}; set ARDUINO_SAMD_PKGS to the "
            "directory holding framework-cmsis-atmel/"
        )
    out: dict[int, tuple[str, int]] = {}
    for h in sorted(inst.glob("*.h")):
        for m in _REG.finditer(h.read_text(errors="replace")):
            size = {None: 4, "8": 1, "16": 2}[m.group(2)]
            addr, name = int(m.group(3), 16), m.group(1)
            # a SERCOM's registers have a name per mode: the SPI one is the one in use here
            if addr not in out or ("_SPI_" in name and "_SPI_" not in out[addr][0]):
                out[addr] = (name, size)
    return out


def name_of(addr: int) -> str:
    """The register at (or containing) addr, e.g. 'TC5_COUNT16_CC0', or 'no register'."""
    names = register_names()
    for a in range(addr, addr - 4, -1):
        hit = names.get(a)
        if hit and a + hit[1] > addr:
            return hit[0] if a == addr else f"{hit[0]}+{addr - a}"
    return "no register known at this address"


ReadFn = Callable[[], int]
WriteFn = Callable[[int], None]


@dataclass
class Reg:
    """One register: value, writable bits, optional behaviour on read and write.

    on_write(value) replaces the plain store (it sees the whole new register value); on_read()
    replaces the plain load."""

    name: str
    offset: int
    size: int
    value: int = 0
    mask: int | None = None  # writable bits (None: all)
    on_read: ReadFn | None = None
    on_write: WriteFn | None = None
    strobe: bool = False  # write-1-to-act (INTFLAG, *SET, *CLR): a partial write sets no other bit

    def read(self) -> int:
        return self.on_read() if self.on_read else self.value

    def write(self, v: int) -> None:
        if self.on_write:
            self.on_write(v)
            return
        m = self.mask if self.mask is not None else (1 << (8 * self.size)) - 1
        self.value = (self.value & ~m) | (v & m)


class Peripheral:
    """A peripheral at `base` with its declared registers (see the module docstring)."""

    name = "peripheral"
    span = 0x400

    def __init__(self, base: int) -> None:
        self.base = base
        self.regs: dict[int, Reg] = {}
        self._byte_owner: dict[int, Reg] = {}

    def reg(self, name: str, offset: int, size: int, value: int = 0, **kw) -> Reg:
        r = Reg(name, offset, size, value, **kw)
        self.regs[offset] = r
        for b in range(offset, offset + size):
            self._byte_owner[b] = r
        return r

    def _unmodelled(self, off: int, size: int, what: str, missing: int | None = None) -> Unmodelled:
        addr = self.base + (off if missing is None else missing)
        return Unmodelled(
            f"unmodelled {what} of {size} byte(s) at 0x{addr:08x} ({name_of(addr)}) in {self.name}"
        )

    def fast_reader(self, off: int, size: int):
        """A callable reading the register at off if the access is exactly it, else None."""
        r = self.regs.get(off)
        if r is None or r.size != size:
            return None
        if r.on_read is not None:
            return r.on_read
        return lambda: r.value

    def fast_writer(self, off: int, size: int):
        r = self.regs.get(off)
        if r is None or r.size != size:
            return None
        return r.on_write if r.on_write is not None else r.write

    def read(self, off: int, size: int) -> int:
        r = self.regs.get(off)
        if r is not None and r.size == size:
            return r.read() & ((1 << (8 * size)) - 1)
        # a narrower or wider access: assemble it byte lane by byte lane from whole registers
        out = 0
        b = off
        while b < off + size:
            r = self._byte_owner.get(b)
            if r is None:
                raise self._unmodelled(off, size, "read", b)
            v = r.read()
            take = min(r.offset + r.size, off + size) - b
            part = (v >> (8 * (b - r.offset))) & ((1 << (8 * take)) - 1)
            out |= part << (8 * (b - off))
            b += take
        return out

    def write(self, off: int, size: int, value: int) -> None:
        r = self.regs.get(off)
        if r is not None and r.size == size:
            r.write(value)
            return
        b = off
        while b < off + size:
            r = self._byte_owner.get(b)
            if r is None:
                raise self._unmodelled(off, size, "write", b)
            take = min(r.offset + r.size, off + size) - b
            lane = (value >> (8 * (b - off))) & ((1 << (8 * take)) - 1)
            if take == r.size:
                r.write(lane)
            else:
                # part of a register: a read-modify-write of the bytes written (the bus does the
                # same with byte enables)
                shift = 8 * (b - r.offset)
                m = ((1 << (8 * take)) - 1) << shift
                r.write(lane << shift if r.strobe else (r.read() & ~m) | (lane << shift))
            b += take

    def tick(self, now: int) -> None:  # noqa: B027 (optional hook)
        """Advance to cycle `now` (peripherals with time override it)."""
