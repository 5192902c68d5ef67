"""PM (datasheet ch. 16): clock dividers and the bus clock masks (plain storage: the emulator
does not gate clocks; `apbc_enabled(bit)` lets a peripheral check its own)."""

from __future__ import annotations

from .regs import Peripheral


class Pm(Peripheral):
    name = "PM"

    def __init__(self, base: int = 0x40000400) -> None:
        super().__init__(base)
        r = self.reg
        r("CTRL", 0x00, 1)
        r("SLEEP", 0x01, 1)
        r("CPUSEL", 0x08, 1)
        r("APBASEL", 0x09, 1)
        r("APBBSEL", 0x0A, 1)
        r("APBCSEL", 0x0B, 1)
        r("AHBMASK", 0x14, 4, value=0x7F)
        r("APBAMASK", 0x18, 4, value=0x7F)
        r("APBBMASK", 0x1C, 4, value=0x7F)
        self.apbcmask = r("APBCMASK", 0x20, 4, value=0x00010000)
        r("INTENCLR", 0x34, 1, strobe=True, on_write=lambda v: None)
        r("INTENSET", 0x35, 1, strobe=True, on_write=lambda v: None)
        r("INTFLAG", 0x36, 1, strobe=True, on_write=lambda v: None)
        r("RCAUSE", 0x38, 1, value=0x01, mask=0)  # power-on reset

    def apbc_enabled(self, bit: int) -> bool:
        return bool(self.apbcmask.value >> bit & 1)
