"""PORT (datasheet ch. 23): two groups (PA, PB) of 32 pins, on the APB bus (0x41004400) and the
single-cycle IOBUS (0x60000000, the same registers).

OUT drives the pins that DIR makes outputs; IN reads them back (inputs read the level the board
model drives with `set_input`, default low). Listeners (`on_change(group, fn)`) see every change
of a group's driven outputs: the A4954 model watches IN1-IN4, the encoder its chip select.
PMUX/PINCFG are stored (`function(group, pin)` tells which peripheral a pin is muxed to).
"""

from __future__ import annotations

from collections.abc import Callable

from .regs import Peripheral


class Group:
    def __init__(self, port: Port, n: int) -> None:
        self.port, self.n = port, n
        self.dir = 0
        self.out = 0
        self.inputs = 0
        self.pmux = [0] * 16
        self.pincfg = [0] * 32
        self.listeners: list[Callable[[int, int], None]] = []

    def driven(self) -> int:
        return self.out & self.dir

    def set_out(self, v: int) -> None:
        old = self.driven()
        self.out = v & 0xFFFFFFFF
        self._changed(old)

    def set_dir(self, v: int) -> None:
        old = self.driven()
        self.dir = v & 0xFFFFFFFF
        self._changed(old)

    def _changed(self, old: int) -> None:
        new = self.driven()
        if new != old:
            for fn in self.listeners:
                fn(old, new)


class Port(Peripheral):
    name = "PORT"

    def __init__(self, base: int = 0x41004400) -> None:
        super().__init__(base)
        self.groups = [Group(self, 0), Group(self, 1)]
        for g in self.groups:
            o = 0x80 * g.n
            r = self.reg
            p = "PA" if g.n == 0 else "PB"
            r(f"{p}_DIR", o + 0x00, 4, on_read=lambda g=g: g.dir, on_write=g.set_dir)
            r(f"{p}_DIRCLR", o + 0x04, 4, strobe=True, on_read=lambda g=g: g.dir,
              on_write=lambda v, g=g: g.set_dir(g.dir & ~v))  # fmt: skip
            r(f"{p}_DIRSET", o + 0x08, 4, strobe=True, on_read=lambda g=g: g.dir,
              on_write=lambda v, g=g: g.set_dir(g.dir | v))  # fmt: skip
            r(f"{p}_DIRTGL", o + 0x0C, 4, strobe=True, on_read=lambda g=g: g.dir,
              on_write=lambda v, g=g: g.set_dir(g.dir ^ v))  # fmt: skip
            r(f"{p}_OUT", o + 0x10, 4, on_read=lambda g=g: g.out, on_write=g.set_out)
            r(f"{p}_OUTCLR", o + 0x14, 4, strobe=True, on_read=lambda g=g: g.out,
              on_write=lambda v, g=g: g.set_out(g.out & ~v))  # fmt: skip
            r(f"{p}_OUTSET", o + 0x18, 4, strobe=True, on_read=lambda g=g: g.out,
              on_write=lambda v, g=g: g.set_out(g.out | v))  # fmt: skip
            r(f"{p}_OUTTGL", o + 0x1C, 4, strobe=True, on_read=lambda g=g: g.out,
              on_write=lambda v, g=g: g.set_out(g.out ^ v))  # fmt: skip
            r(f"{p}_IN", o + 0x20, 4, on_read=lambda g=g: (g.out & g.dir) | (g.inputs & ~g.dir),
              mask=0)  # fmt: skip
            r(f"{p}_CTRL", o + 0x24, 4)
            r(f"{p}_WRCONFIG", o + 0x28, 4, strobe=True,
              on_write=lambda v, g=g: self._wrconfig(g, v))  # fmt: skip
            for i in range(16):
                r(f"{p}_PMUX{i}", o + 0x30 + i, 1, on_read=lambda g=g, i=i: g.pmux[i],
                  on_write=lambda v, g=g, i=i: g.pmux.__setitem__(i, v & 0xFF))  # fmt: skip
            for i in range(32):
                r(f"{p}_PINCFG{i}", o + 0x40 + i, 1, on_read=lambda g=g, i=i: g.pincfg[i],
                  on_write=lambda v, g=g, i=i: g.pincfg.__setitem__(i, v & 0x47))  # fmt: skip

    def _wrconfig(self, g: Group, v: int) -> None:
        pins = v & 0xFFFF
        if v & (1 << 31):  # HWSEL: the upper half
            pins <<= 16
        for pin in range(32):
            if not pins >> pin & 1:
                continue
            if v & (1 << 30):  # WRPINCFG
                g.pincfg[pin] = (v >> 16) & 0x47
            if v & (1 << 28):  # WRPMUX
                pm = (v >> 24) & 0xF
                sh = 4 * (pin & 1)
                g.pmux[pin >> 1] = (g.pmux[pin >> 1] & ~(0xF << sh)) | (pm << sh)

    def function(self, group: int, pin: int) -> int | None:
        """The peripheral function (0 = A ... 7 = H) pin is muxed to, None if it is a GPIO."""
        g = self.groups[group]
        if not g.pincfg[pin] & 1:
            return None
        return (g.pmux[pin >> 1] >> (4 * (pin & 1))) & 0xF

    def on_change(self, group: int, fn: Callable[[int, int], None]) -> None:
        self.groups[group].listeners.append(fn)


class IoBusPort(Peripheral):
    """The IOBUS view of the same port (0x60000000)."""

    name = "PORT (IOBUS)"

    def __init__(self, port: Port, base: int = 0x60000000) -> None:
        super().__init__(base)
        self.regs = port.regs
        self._byte_owner = port._byte_owner
