"""SERCOM in SPI master mode (datasheet ch. 26), as the encoder's bus (SERCOM4 on the Mechaduino).

A byte written to DATA is shifted out to the attached slave (if its chip select is low) and the
slave's byte shifted in; RXC (and TXC) set 8 SCK periods later (SCK = 48 MHz / (2 (BAUD + 1)),
so the core's polling loop takes as long as on the chip: the first poll before that charges
the rest of the wait to the cycle counter and answers RXC, instead of running each iteration).
DRE is set whenever DATA can take a byte. SWRST and ENABLE synchronise at once. Only the master
mode with 8-bit characters is modelled; anything else stops the emulation.
"""

from __future__ import annotations

from typing import Protocol

from .regs import Peripheral


class SpiSlave(Protocol):
    """What the SPI master shifts bytes through while the slave's chip select is low."""

    def exchange(self, byte: int) -> int: ...


DRE, TXC, RXC = 1 << 0, 1 << 1, 1 << 2


class SercomSpi(Peripheral):
    def __init__(self, machine, name: str, base: int) -> None:
        super().__init__(base)
        self.name = name
        self.m = machine
        self.slave: SpiSlave | None = None  # .exchange(byte) -> byte while selected
        self.ctrla = 0
        self.ctrlb = 0
        self.baud = 0
        self.rx = 0
        self.rx_at = 0  # cycle when the last byte has been shifted in
        self.rx_valid = False
        r = self.reg
        r("CTRLA", 0x00, 4, on_read=lambda: self.ctrla, on_write=self._ctrla)
        r("CTRLB", 0x04, 4, on_read=lambda: self.ctrlb, on_write=self._ctrlb)
        r("BAUD", 0x0C, 1, on_read=lambda: self.baud, on_write=self._baud)
        r("INTENCLR", 0x14, 1, strobe=True, on_write=self._no_irq_clr, on_read=lambda: 0)
        r("INTENSET", 0x16, 1, strobe=True, on_write=self._no_irq, on_read=lambda: 0)
        r("INTFLAG", 0x18, 1, strobe=True, on_read=self._flags, on_write=lambda v: None)
        r("STATUS", 0x1A, 2, strobe=True, on_write=lambda v: None, on_read=lambda: 0)
        r("SYNCBUSY", 0x1C, 4, mask=0)
        r("DATA", 0x28, 4, on_read=self._data_r, on_write=self._data_w)
        r("DBGCTRL", 0x30, 1)

    def _no_irq(self, v: int) -> None:
        if v:
            raise NotImplementedError(f"{self.name}: SPI interrupts are not modelled")

    def _no_irq_clr(self, v: int) -> None:
        pass

    def _ctrla(self, v: int) -> None:
        if v & 1:  # SWRST: every register to its reset value, done at once
            self.ctrla = self.ctrlb = self.baud = 0
            self.rx_valid = False
            return
        mode = (v >> 2) & 7
        if v & 2 and mode != 3:
            raise NotImplementedError(f"{self.name}: only SPI master (MODE 3) is modelled")
        self.ctrla = v

    def _ctrlb(self, v: int) -> None:
        if v & 7:
            raise NotImplementedError(f"{self.name}: only 8-bit characters are modelled")
        self.ctrlb = v

    def _baud(self, v: int) -> None:
        self.baud = v & 0xFF

    def byte_cycles(self) -> int:
        return 8 * 2 * (self.baud + 1)

    def _flags(self) -> int:
        f = DRE
        if self.rx_valid:
            now = self.m.now
            if now < self.rx_at:
                # The core polls RXC until the byte is in: the CPU spins until rx_at. Skip the
                # spin, charging its cycles (one MMIO callback instead of one per iteration).
                self.m.cycles.charge(self.rx_at - now)
            f |= RXC | TXC
        return f

    def _data_w(self, v: int) -> None:
        if not self.ctrla & 2:
            raise NotImplementedError(f"{self.name}: DATA written while the SPI is disabled")
        out = v & 0xFF
        if self.ctrla & (1 << 30):  # DORD: LSB first
            raise NotImplementedError(f"{self.name}: LSB-first frames are not modelled")
        self.rx = self.slave.exchange(out) if self.slave is not None else 0xFF
        self.rx_at = self.m.now + self.byte_cycles()
        self.rx_valid = True

    def _data_r(self) -> int:
        self.rx_valid = False
        return self.rx
