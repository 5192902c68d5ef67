"""SYSCTRL (datasheet ch. 17): the oscillators as the Arduino core's SystemInit starts them.

The XOSC32K crystal, the DFLL48M in closed loop on it, OSC8M. An oscillator is ready
(PCLKSR) as soon as it is enabled, and the DFLL locks at once (coarse and fine): the emulator's
CPU clock is 48 MHz from the first instruction, so start-up times are not modelled.
"""

from __future__ import annotations

from .regs import Peripheral

PCLKSR_XOSC32KRDY = 1 << 1
PCLKSR_OSC32KRDY = 1 << 2
PCLKSR_OSC8MRDY = 1 << 3
PCLKSR_DFLLRDY = 1 << 4
PCLKSR_DFLLLCKF = 1 << 6
PCLKSR_DFLLLCKC = 1 << 7
PCLKSR_BOD33RDY = 1 << 9


class Sysctrl(Peripheral):
    name = "SYSCTRL"

    def __init__(self, base: int = 0x40000800) -> None:
        super().__init__(base)
        r = self.reg
        r("INTENCLR", 0x00, 4, strobe=True, on_write=lambda v: None)
        r("INTENSET", 0x04, 4, strobe=True, on_write=lambda v: None)
        r("INTFLAG", 0x08, 4, strobe=True, on_write=lambda v: None)
        r("PCLKSR", 0x0C, 4, on_read=self._pclksr, mask=0)
        r("XOSC", 0x10, 2, value=0x0080)
        self.xosc32k = r("XOSC32K", 0x14, 2, value=0x0080)
        self.osc32k = r("OSC32K", 0x18, 4, value=0x003F0080)
        r("OSCULP32K", 0x1C, 1, value=0x1F)
        r("OSC8M", 0x20, 4, value=0x87070382)
        self.dfllctrl = r("DFLLCTRL", 0x24, 2, value=0x0080)
        r("DFLLVAL", 0x28, 4)
        r("DFLLMUL", 0x2C, 4)
        r("DFLLSYNC", 0x30, 1, strobe=True, on_write=lambda v: None)
        r("BOD33", 0x34, 4)
        r("VREG", 0x3C, 2, value=0x0002)
        r("VREF", 0x40, 4)

    def _pclksr(self) -> int:
        v = PCLKSR_OSC8MRDY | PCLKSR_DFLLRDY | PCLKSR_BOD33RDY
        if self.xosc32k.value & 0x2:
            v |= PCLKSR_XOSC32KRDY
        if self.osc32k.value & 0x2:
            v |= PCLKSR_OSC32KRDY
        if self.dfllctrl.value & 0x2:
            v |= PCLKSR_DFLLLCKF | PCLKSR_DFLLLCKC
        return v

    def cpu_clock_ok(self) -> bool:
        """The DFLL runs in closed loop (MODE) on the crystal: the 48 MHz the emulator assumes."""
        return bool(self.dfllctrl.value & 0x2 and self.dfllctrl.value & 0x4)
