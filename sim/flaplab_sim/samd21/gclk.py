"""GCLK (datasheet ch. 15): generic clock generators and the peripheral channels.

GENCTRL, GENDIV and CLKCTRL are indirect: a write selects its ID and stores the rest; a read
returns the entry last selected by an 8-bit write of the ID. SYNCBUSY is never set (writes take
effect at once). `channel(id)` tells a peripheral which generator clocks it (None: no clock).
"""

from __future__ import annotations

from .regs import Peripheral

GEN_DFLL48M_SRC = 0x07


class Gclk(Peripheral):
    name = "GCLK"

    def __init__(self, base: int = 0x40000C00) -> None:
        super().__init__(base)
        self.genctrl: dict[int, int] = {}
        self.gendiv: dict[int, int] = {}
        self.clkctrl: dict[int, int] = {}
        self._sel_gen = 0
        self._sel_div = 0
        self._sel_ch = 0
        r = self.reg
        r("CTRL", 0x0, 1, on_write=self._ctrl, on_read=lambda: 0)
        r("STATUS", 0x1, 1, mask=0)
        r("CLKCTRL", 0x2, 2, on_read=self._clkctrl_read, on_write=self._clkctrl_write)
        r("GENCTRL", 0x4, 4, on_read=self._genctrl_read, on_write=self._genctrl_write)
        r("GENDIV", 0x8, 4, on_read=self._gendiv_read, on_write=self._gendiv_write)

    def _ctrl(self, v: int) -> None:
        if v & 1:  # SWRST
            self.genctrl.clear()
            self.gendiv.clear()
            self.clkctrl.clear()

    def _clkctrl_write(self, v: int) -> None:
        self._sel_ch = v & 0x3F
        if v & ~0x3F:
            self.clkctrl[self._sel_ch] = v
        else:
            self._sel_ch = v & 0x3F  # an ID-only (8-bit) write selects for a read

    def _clkctrl_read(self) -> int:
        return self.clkctrl.get(self._sel_ch, self._sel_ch)

    def _genctrl_write(self, v: int) -> None:
        self._sel_gen = v & 0xF
        if v & ~0xF:
            self.genctrl[self._sel_gen] = v

    def _genctrl_read(self) -> int:
        return self.genctrl.get(self._sel_gen, self._sel_gen)

    def _gendiv_write(self, v: int) -> None:
        self._sel_div = v & 0xF
        self.gendiv[self._sel_div] = v

    def _gendiv_read(self) -> int:
        return self.gendiv.get(self._sel_div, self._sel_div)

    def channel(self, ch_id: int) -> int | None:
        """The generator clocking channel ch_id, if the channel is enabled."""
        v = self.clkctrl.get(ch_id)
        if v is None or not v & (1 << 14):
            return None
        return (v >> 8) & 0xF

    def generator_is_48mhz(self, gen: int) -> bool:
        v = self.genctrl.get(gen, 0)
        div = (self.gendiv.get(gen, 0) >> 8) & 0xFFFF
        return bool(v & (1 << 16)) and ((v >> 8) & 0x1F) == GEN_DFLL48M_SRC and div <= 1
