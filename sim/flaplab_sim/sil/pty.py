"""The SIL on a pseudo-terminal, for any serial tool (`flaplab sil`).

    server = PtyServer("sil://?seed=1&noise=1", speed=1.0)   # speed 0: free-running
    print(server.path)                                        # e.g. /dev/pts/7
    server.serve(duration_s=None)                             # until stop() or Ctrl-C

The server owns a pty pair in raw mode (no echo, no line discipline: binary frames pass as they
are) and a SilPort. Bytes the tool writes to the slave are handed to the device at the current
simulated time (the device answers at once, as the in-process port does); the device's output
is written back as it appears. How simulated time follows the wall (protocol/SPEC.md 8.1):

- **real time** (speed 1, the default) and slower (0 < speed < 1): simulated time is the wall
  clock times `speed`, always, as on a board (the watchdog fires on a host that thinks too long);
- **faster than real time** (`speed` > 1, at most that fast; or 0, `--free`: as fast as it
  goes) the device's clock follows the host, so that the same commands give the same results as
  over the in-process `sil://` port, whatever the host's and the machine's speed:
  1. it **stands still while the device rests** (IDLE, HOLD with nothing queued, FAULT at rest
     or with the effort cut) and runs again when a command gives it something to do;
  2. it never runs more than **half of watchdog_ms** of simulated time past the last bytes from
     the host (it waits for the host's next frame, e.g. a keepalive PING), unless the host has
     been silent for watchdog_ms of *wall* time: then it runs on and the watchdog fires, as for a
     host that is really gone.

Bytes the device cannot take yet (its 4 KiB receive buffer is full) are not read from the pty,
so the tool's writes block as on USB: nothing is dropped. If the tool stops reading, device
output beyond 64 KiB is dropped (and counted), as the board drops telemetry rather than block.

`timeline` (a writable text file; `flaplab sil --timeline FILE`): one JSON line per change of
the device's state or latched faults, as the device's last tick left them, with the wall clock
(`time.time()`, so a host's own events line up with it), the device's time and q1:
`{"wall": ..., "device_s": ..., "state": 4, "faults": 0, "q1_rad": ...}` (state and faults as
on the wire, protocol/SPEC.md enum state and fault_bit), from the first tick on (faster than real
time the SIL stands still in IDLE until a command gives it something to do). A change is seen
after the step that made it (at real time ~1 ms later on an idle machine, at most 50 ms).
"""

from __future__ import annotations

import errno
import json
import os
import select
import time
import tty

import serial

from .native import SilDevice
from .port import SilPort

_MAX_BACKLOG = 64 * 1024
_STEP_S = 0.002  # simulated time per step when faster than real time
_PACED_SLICE_S = 0.001  # wall time per step when paced
_IDLE_WAIT_S = 0.05  # longest wall wait for host bytes while the device stands still
_MAX_FROM_HOST = 4096  # bytes read from the pty at once (no more than the device can take)


class PtyServer:
    def __init__(self, url: str = "sil://", speed: float = 1.0, timeline=None) -> None:
        if not (speed >= 0.0):
            raise ValueError(f"speed must be >= 0 (0: free-running), got {speed!r}")
        self.speed = float(speed)
        self.port: SilPort = serial.serial_for_url(url, timeout=0)
        self.follows_host = (self.speed == 0.0 or self.speed > 1.0) and self.port.follows_host
        self.url = url
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._backlog = bytearray()
        self.dropped_to_host = 0
        self.bytes_from_host = 0
        self.bytes_to_host = 0
        self.waits_for_host = 0  # times the device waited for the host (rule 2)
        self._stop = False
        self._host_tick = 0  # device tick of the last bytes from the host
        self._host_wall = time.monotonic()
        self.timeline = timeline
        self._last_state: tuple[int, int] | None = None

    def _trace(self) -> None:
        """A timeline line if the device's state or faults changed (see the module docstring)."""
        dev = self.port.device
        if self.timeline is None or not isinstance(dev, SilDevice):
            return
        rec = dev.last()
        key = (int(rec.state), int(rec.faults))
        if key == self._last_state:
            return
        self._last_state = key
        line = {
            "wall": time.time(),
            "device_s": dev.time_s,
            "state": key[0],
            "faults": key[1],
            "q1_rad": round(float(rec.q1_meas_rad), 5),
        }
        self.timeline.write(json.dumps(line) + "\n")
        self.timeline.flush()

    def stop(self) -> None:
        self._stop = True

    def close(self) -> None:
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self.port.close()

    def _from_host(self, wait_s: float) -> bool:
        """Move bytes from the tool to the device (only as many as it can take); True if any."""
        if self.port.backlog_to_device():  # the device has not taken the last ones yet
            return False
        r, _, _ = select.select([self._master], [], [], max(0.0, wait_s))
        if not r:
            return False
        try:
            dev = self.port.device
            room = dev.rx_room() if isinstance(dev, SilDevice) else _MAX_FROM_HOST
            data = os.read(self._master, min(_MAX_FROM_HOST, room or 1))
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EIO):
                return False
            raise
        if not data:
            return False
        self.bytes_from_host += len(data)
        self.port.write(data)
        self._host_tick = self.port.ticks
        self._host_wall = time.monotonic()
        return True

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
        self.port.poll_device()  # the boot HELLO, before anything the host sends
        if self.follows_host:
            self._serve_following(wall0, duration_s)
        else:
            self._serve_paced(wall0, duration_s)

    def _serve_paced(self, wall0: float, duration_s: float | None) -> None:
        sim0 = self.port.clock()
        while not self._stop:
            now = time.monotonic()
            if duration_s is not None and now - wall0 >= duration_s:
                return
            behind = sim0 + (now - wall0) * self.speed - self.port.clock()
            if behind > 0:
                self.port.advance(min(behind, 0.05 * self.speed))
                self._trace()
                self._from_host(0.0)
            else:
                self._from_host(min(_PACED_SLICE_S, -behind / self.speed))
            self._to_host()

    def _serve_following(self, wall0: float, duration_s: float | None) -> None:
        port = self.port
        rate = port.rate_hz
        credit_s = 0.0  # simulated time allowed by the speed limit (speed > 1)
        last = time.monotonic()
        while not self._stop:
            now = time.monotonic()
            if duration_s is not None and now - wall0 >= duration_s:
                return
            if self.speed > 0:
                credit_s = min(credit_s + (now - last) * self.speed, 0.05 * self.speed)
            last = now
            self._from_host(0.0)
            self._to_host()
            if port.resting():  # 1: the clock stands still; wait for the host
                self._from_host(_IDLE_WAIT_S)
                continue
            watchdog_s = port.device_watchdog_ms() / 1000.0
            lease_ticks = int(watchdog_s / 2 * rate)
            ahead = port.ticks - self._host_tick
            step_s = _STEP_S
            if ahead >= lease_ticks and now - self._host_wall < watchdog_s:  # 2: wait for it
                self.waits_for_host += 1
                self._from_host(min(_IDLE_WAIT_S, watchdog_s - (now - self._host_wall)))
                continue
            if ahead < lease_ticks:
                step_s = min(step_s, (lease_ticks - ahead) / rate)
            if self.speed > 0:
                # whole ticks only: the port runs whole ticks, so a credit worth less than one
                # is kept, not spent (an idle machine loops faster than a tick of credit grows)
                ticks = int(min(step_s, credit_s) * rate)
                if ticks <= 0:
                    self._from_host(_PACED_SLICE_S)
                    continue
                step_s = ticks / rate
                credit_s -= step_s
            port.advance(step_s, until_rest=True)
            self._trace()
            self._to_host()
