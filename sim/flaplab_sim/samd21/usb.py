"""The SAMD21 USB peripheral in device mode (datasheet ch. 32), at register level, so the Arduino
core's own USB stack (USBCore.cpp, CDC.cpp) runs unchanged.

Registers: CTRLA, SYNCBUSY, QOSCTRL, CTRLB (DETACH), DADD, STATUS, FNUM, INTEN/INTFLAG (SOF,
EORST, ...), EPINTSMRY, DESCADD, PADCAL, and per endpoint EPCFG, EPSTATUS (+SET/CLR: BK0RDY,
BK1RDY, STALLRQ), EPINTFLAG (TRCPT0/1, TRFAIL0/1, RXSTP, STALL0/1), EPINTEN (+SET/CLR). The
endpoint descriptors live in the device's RAM at DESCADD (per endpoint two banks of 16 bytes:
ADDR, PCKSIZE = BYTE_COUNT | MULTI_PACKET_SIZE << 14 | SIZE << 28 | AUTO_ZLP << 31).

The bus side is what a host controller does, one transaction at a time (`usbhost.UsbHost` calls
it): `bus_reset`, `start_of_frame`, `setup` (always accepted, RXSTP; clears BK1RDY), `out`
(accepted when BK0RDY is 0: data to bank 0's buffer, BYTE_COUNT, BK0RDY, TRCPT0; else NAK),
`in_` (when BK1RDY is 1: BYTE_COUNT bytes from bank 1's buffer, several packets if larger than
the endpoint, BK1RDY cleared, TRCPT1; else NAK), STALL when STALLRQ is set. The interrupt line
(IRQ 7) is high while any INTFLAG & INTEN or EPINTFLAG & EPINTEN bit is.
"""

from __future__ import annotations

import struct

from .regs import Peripheral

USB_IRQ = 7
SOF, EORST = 1 << 2, 1 << 3
TRCPT0, TRCPT1, TRFAIL0, TRFAIL1, RXSTP, STALL0, STALL1 = (1 << i for i in range(7))
STALLRQ0, STALLRQ1, BK0RDY, BK1RDY = 1 << 4, 1 << 5, 1 << 6, 1 << 7
N_EP = 8


class UsbDevice(Peripheral):
    name = "USB"

    def __init__(self, machine, base: int = 0x41005000) -> None:
        super().__init__(base)
        self.m = machine
        self.ctrla = 0
        self.ctrlb = 1  # DETACH at reset
        self.dadd = 0
        self.fnum = 0
        self.inten = 0
        self.intflag = 0
        self.descadd = 0
        self.epcfg = [0] * N_EP
        self.epstatus = [0] * N_EP
        self.epintflag = [0] * N_EP
        self.epinten = [0] * N_EP
        r = self.reg
        r("CTRLA", 0x00, 1, on_read=lambda: self.ctrla, on_write=self._ctrla)
        r("SYNCBUSY", 0x02, 1, mask=0)
        r("QOSCTRL", 0x03, 1, value=0x0F)
        r("CTRLB", 0x08, 2, on_read=lambda: self.ctrlb, on_write=self._ctrlb)
        r("DADD", 0x0A, 1, on_read=lambda: self.dadd, on_write=self._dadd)
        r("STATUS", 0x0C, 1, on_read=lambda: 0x44 if self.attached else 0, mask=0)  # FS, J
        r("FSMSTATUS", 0x0D, 1, on_read=lambda: 0x01, mask=0)
        r("FNUM", 0x10, 2, on_read=lambda: (self.fnum & 0x7FF) << 3, mask=0)
        r("INTENCLR", 0x14, 2, strobe=True, on_read=lambda: self.inten, on_write=self._intenclr)
        r("INTENSET", 0x18, 2, strobe=True, on_read=lambda: self.inten, on_write=self._intenset)
        r("INTFLAG", 0x1C, 2, strobe=True, on_read=lambda: self.intflag, on_write=self._ack)
        r("EPINTSMRY", 0x20, 2, on_read=self._smry, mask=0)
        r("DESCADD", 0x24, 4, on_read=lambda: self.descadd, on_write=self._descadd)
        r("PADCAL", 0x28, 2)
        for n in range(N_EP):
            o = 0x100 + 0x20 * n
            r(f"EPCFG{n}", o + 0x0, 1, on_read=lambda n=n: self.epcfg[n],
              on_write=lambda v, n=n: self.epcfg.__setitem__(n, v & 0x77))  # fmt: skip
            r(f"EPSTATUSCLR{n}", o + 0x4, 1, strobe=True, on_read=lambda: 0,
              on_write=lambda v, n=n: self._epstatus(n, self.epstatus[n] & ~v))  # fmt: skip
            r(f"EPSTATUSSET{n}", o + 0x5, 1, strobe=True, on_read=lambda: 0,
              on_write=lambda v, n=n: self._epstatus(n, self.epstatus[n] | v))  # fmt: skip
            r(f"EPSTATUS{n}", o + 0x6, 1, on_read=lambda n=n: self.epstatus[n], mask=0)
            r(f"EPINTFLAG{n}", o + 0x7, 1, strobe=True, on_read=lambda n=n: self.epintflag[n],
              on_write=lambda v, n=n: self._epack(n, v))  # fmt: skip
            r(f"EPINTENCLR{n}", o + 0x8, 1, strobe=True, on_read=lambda n=n: self.epinten[n],
              on_write=lambda v, n=n: self._epinten(n, self.epinten[n] & ~v))  # fmt: skip
            r(f"EPINTENSET{n}", o + 0x9, 1, strobe=True, on_read=lambda n=n: self.epinten[n],
              on_write=lambda v, n=n: self._epinten(n, self.epinten[n] | v))  # fmt: skip

    # ---- registers ----
    def _ctrla(self, v: int) -> None:
        if v & 1:  # SWRST
            UsbDevice.__init__(self, self.m, self.base)
            return
        if v & 2 and v & 0x80:
            raise NotImplementedError("USB host mode is not modelled")
        self.ctrla = v & 0x87

    def _ctrlb(self, v: int) -> None:
        self.ctrlb = v & 0x0FFF

    def _dadd(self, v: int) -> None:
        self.dadd = v & 0xFF

    def _descadd(self, v: int) -> None:
        self.descadd = v

    def _intenset(self, v: int) -> None:
        self.inten |= v & 0x3FF
        self.update_line()

    def _intenclr(self, v: int) -> None:
        self.inten &= ~v
        self.update_line()

    def _ack(self, v: int) -> None:
        self.intflag &= ~v
        self.update_line()

    def _epstatus(self, n: int, v: int) -> None:
        self.epstatus[n] = v & 0xF7

    def _epack(self, n: int, v: int) -> None:
        self.epintflag[n] &= ~v
        self.update_line()

    def _epinten(self, n: int, v: int) -> None:
        self.epinten[n] = v & 0x7F
        self.update_line()

    def _smry(self) -> int:
        return sum(1 << n for n in range(N_EP) if self.epintflag[n] & self.epinten[n])

    def line(self) -> bool:
        return bool(self.intflag & self.inten) or any(
            self.epintflag[n] & self.epinten[n] for n in range(N_EP)
        )

    def update_line(self) -> None:
        if self.line():
            self.m.nvic.raise_irq(USB_IRQ)
        else:
            self.m.nvic.clear_irq(USB_IRQ)

    # ---- endpoint descriptors in RAM ----
    def _desc(self, n: int, bank: int) -> tuple[int, int, int]:
        a = self.descadd + 32 * n + 16 * bank
        addr, pck = struct.unpack("<II", self.m.uc.mem_read(a, 8))
        return a, addr, pck

    def _set_pcksize(self, desc: int, pck: int) -> None:
        self.m.uc.mem_write(desc + 4, struct.pack("<I", pck))

    @staticmethod
    def _packet_size(pck: int) -> int:
        return [8, 16, 32, 64, 128, 256, 512, 1023][(pck >> 28) & 7]

    # ---- the bus (the host controller's side) ----
    @property
    def attached(self) -> bool:
        return bool(self.ctrla & 2) and not self.ctrlb & 1

    def addressed(self, address: int) -> bool:
        mine = self.dadd & 0x7F if self.dadd & 0x80 else 0
        return self.attached and address == mine

    def bus_reset(self) -> None:
        self.dadd = 0
        for n in range(N_EP):
            self.epstatus[n] = 0
            self.epintflag[n] = 0
        self.intflag |= EORST
        self.update_line()

    def start_of_frame(self) -> None:
        self.fnum = (self.fnum + 1) & 0x7FF
        self.intflag |= SOF
        self.update_line()

    def setup(self, address: int, packet: bytes) -> str:
        if not self.addressed(address) or (self.epcfg[0] & 7) != 1:
            return "TIMEOUT"
        desc, addr, pck = self._desc(0, 0)
        self.m.uc.mem_write(addr, bytes(packet))
        self._set_pcksize(desc, (pck & ~0x3FFF) | len(packet))
        self.epstatus[0] |= BK0RDY
        # a SETUP clears a stall and drops what bank 1 held (datasheet 31.6.2.6: BK1RDY and
        # STALLRQ0/1 are cleared on receiving it): a stale status ZLP is never sent as data
        self.epstatus[0] &= ~(STALLRQ0 | STALLRQ1 | BK1RDY)
        self.epintflag[0] |= RXSTP
        self.update_line()
        return "ACK"

    def out(self, address: int, ep: int, data: bytes) -> str:
        if not self.addressed(address) or not self.epcfg[ep] & 7:
            return "TIMEOUT"
        if self.epstatus[ep] & STALLRQ0:
            self.epintflag[ep] |= STALL0
            self.update_line()
            return "STALL"
        if self.epstatus[ep] & BK0RDY:
            return "NAK"
        desc, addr, pck = self._desc(ep, 0)
        if len(data) > self._packet_size(pck):
            raise ValueError("USB host model: an OUT packet larger than the endpoint")
        if data:
            self.m.uc.mem_write(addr, bytes(data))
        self._set_pcksize(desc, (pck & ~0x3FFF) | len(data))
        self.epstatus[ep] |= BK0RDY
        self.epintflag[ep] |= TRCPT0
        self.update_line()
        return "ACK"

    def in_(self, address: int, ep: int) -> tuple[str, bytes]:
        if not self.addressed(address) or not (self.epcfg[ep] >> 4) & 7:
            return "TIMEOUT", b""
        if self.epstatus[ep] & STALLRQ1:
            self.epintflag[ep] |= STALL1
            self.update_line()
            return "STALL", b""
        if not self.epstatus[ep] & BK1RDY:
            return "NAK", b""
        desc, addr, pck = self._desc(ep, 1)
        n = pck & 0x3FFF
        data = bytes(self.m.uc.mem_read(addr, n)) if n else b""
        self._set_pcksize(desc, (pck & ~(0x3FFF << 14)) | (n << 14))  # MULTI_PACKET_SIZE = sent
        self.epstatus[ep] &= ~BK1RDY
        self.epintflag[ep] |= TRCPT1
        self.update_line()
        return "ACK", data
