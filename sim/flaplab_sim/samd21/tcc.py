"""TCC0/TCC1 (datasheet ch. 31) as the A4954's VREF PWM: single-slope PWM (NPWM) at
PER + 1 cycles per period; CC written through the buffer CCB takes effect at the next period's
start (UPDATE), as on the chip. `duty(ch)` is the compare value in force now (counts of PER + 1).
SYNCBUSY is never set.
"""

from __future__ import annotations

from .regs import Peripheral


class Tcc(Peripheral):
    def __init__(self, machine, name: str, base: int) -> None:
        super().__init__(base)
        self.name = name
        self.m = machine
        self.ctrla = 0
        self.per = 0xFFFFFF
        self.t0 = 0
        self.cc = [0, 0, 0, 0]
        self.ccb: list[tuple[int, int] | None] = [None] * 4  # (value, cycle it applies at)
        r = self.reg
        r("CTRLA", 0x00, 4, on_read=lambda: self.ctrla, on_write=self._ctrla)
        r("CTRLBCLR", 0x04, 1, strobe=True, on_write=lambda v: None, on_read=lambda: 0)
        r("CTRLBSET", 0x05, 1, strobe=True, on_write=lambda v: None, on_read=lambda: 0)
        r("SYNCBUSY", 0x08, 4, mask=0)
        r("FCTRLA", 0x0C, 4)
        r("FCTRLB", 0x10, 4)
        r("WEXCTRL", 0x14, 4)
        r("DRVCTRL", 0x18, 4)
        r("DBGCTRL", 0x1E, 1)
        r("EVCTRL", 0x20, 4)
        r("INTENCLR", 0x24, 4, strobe=True, on_write=lambda v: None, on_read=lambda: 0)
        r("INTENSET", 0x28, 4, strobe=True, on_write=self._no_irq, on_read=lambda: 0)
        r("INTFLAG", 0x2C, 4, strobe=True, on_write=lambda v: None, on_read=lambda: 0)
        r("STATUS", 0x30, 4, mask=0)
        r("WAVE", 0x3C, 4)
        r("PER", 0x40, 4, on_read=lambda: self.per, on_write=self._per)
        for i in range(4):
            r(f"CC{i}", 0x44 + 4 * i, 4, on_read=lambda i=i: self._cc(i),
              on_write=lambda v, i=i: self._cc_w(i, v))  # fmt: skip
            r(f"CCB{i}", 0x70 + 4 * i, 4, on_read=lambda i=i: self._cc(i),
              on_write=lambda v, i=i: self._ccb_w(i, v))  # fmt: skip

    def _no_irq(self, v: int) -> None:
        if v:
            raise NotImplementedError(f"{self.name}: interrupts are not modelled")

    def _ctrla(self, v: int) -> None:
        if v & 1:
            Tcc.__init__(self, self.m, self.name, self.base)
            return
        if v & 2 and not self.ctrla & 2:
            self.t0 = self.m.now
        self.ctrla = v

    def _per(self, v: int) -> None:
        self.per = v & 0xFFFFFF

    def _period(self) -> int:
        presc = [1, 2, 4, 8, 16, 64, 256, 1024][(self.ctrla >> 8) & 7]
        return (self.per + 1) * presc

    def _cc(self, i: int) -> int:
        b = self.ccb[i]
        if b is not None and self.m.now >= b[1]:
            self.cc[i] = b[0]
            self.ccb[i] = None
        return self.cc[i]

    def _cc_w(self, i: int, v: int) -> None:
        self.cc[i] = v & 0xFFFFFF
        self.ccb[i] = None

    def _ccb_w(self, i: int, v: int) -> None:
        self._cc(i)
        now = self.m.now
        if self.ctrla & 2:
            p = self._period()
            at = self.t0 + ((now - self.t0) // p + 1) * p
        else:
            at = now
        self.ccb[i] = (v & 0xFFFFFF, at)

    def duty(self, ch: int) -> float:
        """The channel's duty cycle in force now, 0..1."""
        if not self.ctrla & 2:
            return 0.0
        return min(self._cc(ch), self.per + 1) / (self.per + 1)
