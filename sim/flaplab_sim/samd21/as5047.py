"""The AS5047D magnetic encoder on SPI (ams datasheet: SPI mode 1, 16-bit frames).

A frame sent while CSn is low is a command: bit 15 parity (even over the 16 bits), bit 14 R/W
(1 = read), bits 13..0 the address. The answer comes in the next frame: bit 15 parity, bit 14 EF
(the previous command had an error: framing, invalid command, parity), bits 13..0 the register.
Registers: NOP 0x0000, ERRFL 0x0001 (FRERR, INVCOMM, PARERR; cleared by reading it), DIAAGC
0x3FFC (MAGL bit 11: magnet too weak, MAGH bit 10: too strong, COF 9, LF 8, AGC 7..0),
ANGLEUNC 0x3FFE and ANGLECOM 0x3FFF (14-bit angle).

The register a read command names is sampled when the answer's frame starts (CSn falling), so
an ANGLECOM answer is the angle of that moment: `angle_rad()` of the board (the shaft through the
plant, plus the magnet's mounting offset), quantised to 14 bits. Faults for tests (`fault`):
"parity" (answers with a wrong parity bit), "error" (EF set in every answer), "weak" / "strong"
(DIAAGC reports the magnet too weak or too strong; a weak magnet also makes the angle noisy,
`weak_noise_rad` rms).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

ERRFL, DIAAGC, ANGLEUNC, ANGLECOM = 0x0001, 0x3FFC, 0x3FFE, 0x3FFF
MAGL, MAGH, LF = 1 << 11, 1 << 10, 1 << 8
FAULTS = ("none", "parity", "error", "weak", "strong")


def parity_bit(v15: int) -> int:
    return bin(v15 & 0x7FFF).count("1") & 1


class As5047:
    def __init__(self, angle_rad: Callable[[], float], seed: int = 0) -> None:
        self.angle_rad = angle_rad
        self.fault = "none"
        self.weak_noise_rad = math.radians(2.0)
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self.selected = False
        self._in = 0
        self._nbits = 0
        self._out = 0
        self._next_addr: int | None = None  # None: answer 0 (NOP, or after an error)
        self.errfl = 0
        self.frames = 0

    def set_fault(self, fault: str) -> None:
        if fault not in FAULTS:
            raise ValueError(f"AS5047 fault {fault!r}: one of {', '.join(FAULTS)}")
        self.fault = fault

    # ---- chip select (PORT listener) ----
    def select(self, low: bool) -> None:
        if low and not self.selected:
            self.selected = True
            self._in, self._nbits = 0, 0
            a = self._next_addr
            self._out = self._frame(0 if a is None else self.read_register(a))
        elif not low and self.selected:
            self.selected = False
            if self._nbits == 16:
                self._command(self._in)
            elif self._nbits:
                self.errfl |= 1  # FRERR: not a whole frame

    def exchange(self, byte: int) -> int:
        if not self.selected:
            return 0xFF  # MISO floats high (pull-up)
        shift = 8 if self._nbits == 0 else 0
        out = (self._out >> shift) & 0xFF
        self._in = ((self._in << 8) | byte) & 0xFFFF
        self._nbits += 8
        return out

    # ---- registers ----
    def _frame(self, data14: int) -> int:
        v = data14 & 0x3FFF
        if self.errfl or self.fault == "error":
            v |= 0x4000
        p = parity_bit(v)
        if self.fault == "parity":
            p ^= 1
        return v | (p << 15)

    def _command(self, cmd: int) -> None:
        self.frames += 1
        if parity_bit(cmd) != (cmd >> 15):
            self.errfl |= 4  # PARERR
            self._next_addr = None
            return
        addr = cmd & 0x3FFF
        if not cmd & 0x4000:  # a write: not used by the firmware
            self.errfl |= 2
            self._next_addr = None
            return
        self._next_addr = addr

    def read_register(self, addr: int) -> int:
        if addr in (ANGLECOM, ANGLEUNC):
            return self.counts()
        if addr == DIAAGC:
            if self.fault == "weak":
                return MAGL | LF | 0xFF
            if self.fault == "strong":
                return MAGH | LF | 0x00
            return LF | 0x80
        if addr == ERRFL:
            v, self.errfl = self.errfl, 0
            return v
        if addr == 0:
            return 0
        self.errfl |= 2  # INVCOMM
        return 0

    def counts(self) -> int:
        a = self.angle_rad()
        if self.fault == "weak":
            a += self.weak_noise_rad * float(self._rng.standard_normal())
        return int(math.floor(a / (2 * math.pi) * 16384.0 + 0.5)) % 16384
