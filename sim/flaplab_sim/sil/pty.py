"""The SIL on a pseudo-terminal, for any serial tool (`flaplab sil`).

    server = PtyServer("sil://?seed=1&noise=1", speed=1.0)   # speed 0: free-running
    print(server.path)                                        # e.g. /dev/pts/7
    server.serve(duration_s=None)                             # until stop() or Ctrl-C

The server owns a pty pair in raw mode (no echo, no line discipline: binary frames pass as they
are) and a SilPort. Bytes the tool writes to the slave are handed to the device at the current
simulated time; the device's output is written back as it appears. Paced (speed > 0), simulated
time follows the wall clock times `speed` (1.0 = real time, what a timing-sensitive tool
expects: the watchdog is 500 ms of simulated time); free-running (speed 0), the device runs as
fast as it can and only pauses to move bytes. If the tool stops reading, device output beyond
64 KiB is dropped (and counted), as the board drops telemetry rather than block.
"""

from __future__ import annotations

import errno
import os
import select
import time
import tty

import serial

from .port import SilPort

_MAX_BACKLOG = 64 * 1024
_FREE_CHUNK_S = 0.002  # simulated time per step when free-running
_PACED_SLICE_S = 0.001  # wall time per step when paced


class PtyServer:
    def __init__(self, url: str = "sil://", speed: float = 1.0) -> None:
        if not (speed >= 0.0):
            raise ValueError(f"speed must be >= 0 (0: free-running), got {speed!r}")
        self.speed = float(speed)
        self.port: SilPort = serial.serial_for_url(url, timeout=0)
        self.url = url
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._backlog = bytearray()
        self.dropped_to_host = 0
        self.bytes_from_host = 0
        self.bytes_to_host = 0
        self._stop = False

    def stop(self) -> None:
        self._stop = True

    def close(self) -> None:
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self.port.close()

    def _from_host(self, wait_s: float) -> None:
        r, _, _ = select.select([self._master], [], [], max(0.0, wait_s))
        if not r:
            return
        try:
            data = os.read(self._master, 65536)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EIO):
                return
            raise
        if data:
            self.bytes_from_host += len(data)
            self.port.write(data)

    def _to_host(self) -> None:
        n = self.port.in_waiting
        if n:
            self._backlog += self.port.read(n)
        if len(self._backlog) > _MAX_BACKLOG:
            extra = len(self._backlog) - _MAX_BACKLOG
            del self._backlog[:extra]
            self.dropped_to_host += extra
        if self._backlog:
            try:
                k = os.write(self._master, self._backlog)
            except OSError as exc:
                if exc.errno != errno.EAGAIN:
                    raise
                k = 0
            self.bytes_to_host += k
            del self._backlog[:k]

    def serve(self, duration_s: float | None = None) -> None:
        """Run until stop(), or for duration_s of wall time."""
        wall0 = time.monotonic()
        sim0 = self.port.clock()
        while not self._stop:
            now = time.monotonic()
            if duration_s is not None and now - wall0 >= duration_s:
                return
            if self.speed == 0.0:
                self._from_host(0.0)
                self.port.advance(_FREE_CHUNK_S)
            else:
                behind = sim0 + (now - wall0) * self.speed - self.port.clock()
                if behind > 0:
                    self.port.advance(min(behind, 0.05 * self.speed))
                    self._from_host(0.0)
                else:
                    self._from_host(min(_PACED_SLICE_S, -behind / self.speed))
            self._to_host()
