"""A USB host (a PC's host controller and its CDC-ACM driver) for the emulated USB device.

It enumerates the device as an operating system does, one transaction at a time on the emulator's
clock: bus reset, GET_DESCRIPTOR(device, 64), SET_ADDRESS, GET_DESCRIPTOR(device),
GET_DESCRIPTOR(configuration, 9) then the whole configuration, the language and product strings,
SET_CONFIGURATION(1), and the CDC class requests SET_LINE_CODING (115200 8N1) and
SET_CONTROL_LINE_STATE (DTR | RTS) on the communication interface it found in the configuration
(a control OUT's data stage one frame after its SETUP: see _control).
Each stage is retried while the device NAKs (its interrupt handler prepares the answer); a STALL or
a malformed descriptor stops the emulation with what went wrong.

Then it moves bytes: `write(data)` queues host-to-device bytes sent as bulk OUT packets of 64 bytes
(retried every 40 us while the device's bank is full); bulk IN is polled, again at once after a
packet and in the next frame after a NAK, and what arrives is `read()`. A start of frame every 1
ms. Test knobs: `attach_at` (the cycle at which a host is plugged in: until then the device is
powered but never reset nor configured) and `reading` (False: the host stops reading, as when no
program has the port open or it hangs).
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Iterator

from ..errors import SimError
from .usb import UsbDevice

CPU_HZ = 48_000_000
FRAME = CPU_HZ // 1000  # 1 ms
TRANSACTION = 48 * 20  # 20 us between transactions of one transfer
POLL_NAK = FRAME  # a NAKed bulk IN is polled again in the next frame (as a host's 1 ms URBs)
BULK_GAP = 48 * 45  # one 64-byte full-speed packet on the bus


class UsbError(SimError):
    """The device answered the host in a way a host would give up on."""


class UsbHost:
    def __init__(self, machine, dev: UsbDevice, attach_at: int = 0) -> None:
        self.m = machine
        self.dev = dev
        self.attach_at = attach_at
        self.address = 0
        self.state = "detached"  # detached, enumerating, configured
        self.reading = True
        self.rx = bytearray()
        self.tx: deque[bytes] = deque()
        self.ep_in: int | None = None
        self.ep_out: int | None = None
        self.comm_if: int | None = None
        self.descriptors: dict[str, bytes] = {}
        self.line_coding = struct.pack("<IBBB", 115200, 0, 0, 8)
        self.naks = 0
        self.in_packets = 0
        self.out_packets = 0
        self._script: Iterator[int] | None = None  # the enumeration's transaction delays
        self._out_idle = False
        self.m.at(max(attach_at, 0), self._frame)

    # ---- the frame clock ----
    def _frame(self) -> None:
        now = self.m.now
        if self.state == "detached":
            if now >= self.attach_at and self.dev.attached:
                self.state = "enumerating"
                self.dev.bus_reset()
                self._script = self._enumerate()
                self.m.at(now + 10 * TRANSACTION, self._step)
        else:
            self.dev.start_of_frame()
        self.m.at(now + FRAME, self._frame)

    # ---- control transfers as a generator of transactions ----
    def _step(self) -> None:
        try:
            assert self._script is not None  # _frame starts it before scheduling _step
            delay = next(self._script)
        except StopIteration:
            self.state = "configured"
            self.m.at(self.m.now + TRANSACTION, self._bulk_in)
            self._out_idle = True
            self._wake_out()
            return
        self.m.at(self.m.now + delay, self._step)

    def _control(self, bm, req, value, index, length, data_out: bytes = b"", result=None):
        """Yields waits; result (a list) receives the IN data."""
        pkt = struct.pack("<BBHHH", bm, req, value, index, length)
        while self.dev.setup(self.address, pkt) != "ACK":
            yield TRANSACTION
        yield TRANSACTION
        got = bytearray()
        if bm & 0x80:  # data IN, then status OUT
            while len(got) < length:
                st, data = self.dev.in_(self.address, 0)
                if st == "NAK":
                    self.naks += 1
                    yield TRANSACTION
                    continue
                if st != "ACK":
                    raise UsbError(f"USB: {st} in the data stage of request 0x{req:02x}")
                got += data
                yield TRANSACTION
                if len(data) % 64 or not data:
                    break
            while (st := self.dev.out(self.address, 0, b"")) == "NAK":
                yield TRANSACTION
        else:
            if length:
                # The data stage one frame after the SETUP: the Arduino core (1.8.13) re-arms EP0
                # in recvControl after its ISR already freed the bank, and drops data that came
                # in between (ArduinoCore-samd issue #482: the ISR then waits for ever, until the
                # host's next SETUP). A host sending it at once meets that window whenever TC5
                # preempts the USB interrupt there; the emulator's timing must not decide it.
                yield FRAME
                while (st := self.dev.out(self.address, 0, data_out)) == "NAK":
                    yield TRANSACTION
                if st != "ACK":
                    raise UsbError(f"USB: {st} in the data stage of request 0x{req:02x}")
                yield TRANSACTION
            while True:  # status IN: a zero-length packet
                st, data = self.dev.in_(self.address, 0)
                if st == "ACK":
                    break
                if st != "NAK":
                    raise UsbError(f"USB: {st} in the status stage of request 0x{req:02x}")
                yield TRANSACTION
        if result is not None:
            result.append(bytes(got[:length]))
        yield TRANSACTION

    def _get(self, dtype, index, length, lang=0):
        out: list[bytes] = []
        yield from self._control(0x80, 6, (dtype << 8) | index, lang, length, result=out)
        return out[0]

    def _enumerate(self):
        dev = yield from self._get(1, 0, 64)
        if len(dev) < 8 or dev[1] != 1:
            raise UsbError(f"USB: bad device descriptor {dev.hex()}")
        yield from self._control(0x00, 5, 1, 0, 0)  # SET_ADDRESS 1
        self.address = 1
        yield 2 * TRANSACTION
        self.descriptors["device"] = yield from self._get(1, 0, 18)
        head = yield from self._get(2, 0, 9)
        total = struct.unpack_from("<H", head, 2)[0]
        cfg = yield from self._get(2, 0, total)
        self.descriptors["configuration"] = cfg
        self._parse_configuration(cfg)
        self.descriptors["languages"] = yield from self._get(3, 0, 255)
        iproduct = self.descriptors["device"][15]
        if iproduct:
            self.descriptors["product"] = yield from self._get(3, iproduct, 255, 0x0409)
        yield from self._control(0x00, 9, 1, 0, 0)  # SET_CONFIGURATION 1
        yield from self._control(0x21, 0x20, 0, self.comm_if, 7, data_out=self.line_coding)
        yield from self._control(0x21, 0x22, 3, self.comm_if, 0)  # DTR | RTS

    def _parse_configuration(self, cfg: bytes) -> None:
        i = 0
        cur_if = None
        while i + 2 <= len(cfg):
            ln, kind = cfg[i], cfg[i + 1]
            if ln == 0:
                raise UsbError("USB: a zero-length descriptor in the configuration")
            if kind == 4:  # interface
                cur_if = (cfg[i + 2], cfg[i + 5])  # number, class
                if cfg[i + 5] == 2 and self.comm_if is None:
                    self.comm_if = cfg[i + 2]
            elif kind == 5 and cur_if is not None and cur_if[1] == 0x0A:  # bulk, data class
                ep, attrs = cfg[i + 2], cfg[i + 3]
                if attrs & 3 == 2:
                    if ep & 0x80:
                        self.ep_in = ep & 0x0F
                    else:
                        self.ep_out = ep & 0x0F
            i += ln
        if self.comm_if is None or self.ep_in is None or self.ep_out is None:
            raise UsbError(f"USB: no CDC-ACM interface in the configuration {cfg.hex()}")

    # ---- bulk data ----
    def _bulk_in(self) -> None:
        now = self.m.now
        if not self.reading:
            self.m.at(now + FRAME, self._bulk_in)
            return
        assert self.ep_in is not None  # configured: _enumerate found the bulk endpoints
        st, data = self.dev.in_(self.address, self.ep_in)
        if st == "ACK":
            self.rx += data
            self.in_packets += 1
            self.m.at(now + BULK_GAP * max(1, (len(data) + 63) // 64), self._bulk_in)
        else:
            self.m.at(now + POLL_NAK, self._bulk_in)

    def _wake_out(self) -> None:
        if self._out_idle and self.tx and self.state == "configured":
            self._out_idle = False
            self.m.at(self.m.now + TRANSACTION, self._bulk_out)

    def _bulk_out(self) -> None:
        now = self.m.now
        if not self.tx:
            self._out_idle = True  # woken by write()
            return
        pkt = self.tx[0][:64]
        assert self.ep_out is not None  # configured: _enumerate found the bulk endpoints
        st = self.dev.out(self.address, self.ep_out, pkt)
        if st == "ACK":
            rest = self.tx[0][64:]
            if rest:
                self.tx[0] = rest
            else:
                self.tx.popleft()
            self.out_packets += 1
            self.m.at(now + BULK_GAP, self._bulk_out)
        else:
            self.m.at(now + 2 * TRANSACTION, self._bulk_out)  # the device's bank is still full

    # ---- the application's side (the serial port) ----
    @property
    def configured(self) -> bool:
        return self.state == "configured"

    def write(self, data: bytes) -> int:
        if data:
            self.tx.append(bytes(data))
            self._wake_out()
        return len(data)

    def read(self) -> bytes:
        out = bytes(self.rx)
        self.rx.clear()
        return out

    def pending_out(self) -> int:
        return sum(len(b) for b in self.tx)
