"""The SIL as a pyserial port: `serial.serial_for_url("sil://?seed=1&noise=1")`.

A SilPort is a pyserial-compatible serial port (a `serial.SerialBase`) with the SIL device
behind it instead of a USB cable. There is no wall clock in it (protocol/SPEC.md 8.1):

- the port's clock, `port.clock()` (seconds), advances only while the host waits for bytes:
  `read(n)` with timeout t runs up to t seconds of *simulated* time and returns as soon as n
  bytes have arrived (pyserial semantics); timeout 0 does not advance it. The link runs its
  timeouts and keepalives on it, so the watchdog sees a correct host however fast the SIL runs;
- `write` hands the bytes to the device at the current simulated time and the device's loop()
  runs at once (as the board's loop() runs many times between two ticks): a command is answered
  at the device time it arrives, without a tick passing;
- the device ticks only while it does something: it **stands still while it rests** (IDLE, HOLD
  with nothing queued, FAULT once its soft stop reached rest or its effort is cut; `rest=run`
  makes it tick on like a board). So the time a host spends waiting at rest (a retried
  command, a lost reply) changes nothing the device does: the same actions give the same
  results whatever the link did.
  The device's own clock (`port.ticks`, uptime_ms in PONG and STATUS) is then behind
  `port.clock()` by the time it rested.

`port.lossless` is true when no byte can be lost or altered on the way (the firmware core's SIL
with none of drop, corrupt, delay, silent_after, reset_at): flaplab.link then sends its keepalive
PINGs every watchdog_ms / 2 instead of / 8 (SPEC 6.4).

`port.advance(seconds)` runs the device without reading, at rest or not (its output is kept for
the next read). Bytes the device's 4 KiB receive buffer cannot take yet wait in the port (as USB
holds them back) and none is ever dropped.

URL options (all optional; sil:// alone is an ideal, fault-free rig):

    seed=INT          plant sensor noise and every fault draw (default 0); same seed, same run
    episode=INT       the run's episode this SIL starts at (default 0): with seed it keys every
                      random stream (sensor noise, fault draws), so the SIL a run opens for its
                      episode E is the same whenever, and however often, it is opened (a resumed
                      run's SIL is the uninterrupted run's); episode 0 is seed's own streams
    attempt=INT       keys the link's fault draws alone (default 0): the SIL a run reopens to
                      run episode E again after the link lost an attempt has E's plant and noise,
                      and other byte faults than the attempt the link lost
    noise=X           sensor: 0 ideal (default); X > 0 = AS5047 14-bit quantisation and X times
                      the default encoder noise (flaplab_sim.rig.ENCODER_NOISE_RAD, 0.01 deg rms)
    drop=P            probability that a byte is lost, per byte, each direction
    corrupt=P         probability that a byte is altered (XOR with a random nonzero value)
    delay=P           probability, per byte, that the stream stalls for delay_ms before that byte
                      (bytes keep their order, as on USB)
    delay_ms=MS       the stall length, simulated milliseconds (default 20)
    silent_after=S    from simulated time S on, bytes written by the host never reach the device
                      (an unplugged or hung host, for the watchdog)
    reset_at=S        the device is reset (power cycle: sil_reset) at simulated time S; bytes in
                      flight are lost, the plant keeps its motion
    q1=RAD            initial q1 of the plant (default 0, hanging at rest)
    rest=freeze|run   freeze (default): the device stands still while it rests; run: it ticks on
    deliver=first|batch  first (default): a read with a timeout returns as soon as the bytes it
                      asked for have arrived (pyserial's semantics: the host sees every frame the
                      tick it is sent). batch: a host that polls the port once per read timeout:
                      a read with a timeout that must wait for bytes runs the device to the end of
                      its timeout and returns what arrived, but at once when the device rests (or
                      comes to rest) with bytes for the host, and once 64 KiB wait. The link then
                      decodes many frames per read instead of one. A reply to a command is there
                      at once either way (the device answers without a tick). A host that answers
                      only at rest (flaplab.session: LOAD, START, wait for the result) drives the
                      device exactly as with first; one that answers a message while the device
                      moves does so up to one read timeout later in device time
    gravity_gain=C    the board's default gravity gain (default: the plant-matched m g r / k_t)
    rig=FILE          the plant's parameters from a rig.toml (flaplab_sim.rigfile; e.g. written
                      by `flaplab identify`); default: the placeholder rig of flaplab_sim.rig
    board=core|image  what runs on the far end: the firmware core built for the PC (default), or
                      the real Mechaduino image (build/firmware/firmware.elf) on the emulated
                      SAMD21 (flaplab_sim.samd21): same plant, the board's own default config
                      (gravity_gain= does not apply), its USB stack, timer and peripherals
    usb_attach=S      board=image: the host is plugged in at board time S (before that the USB
                      device is powered but never enumerated: "not configured at boot")
    encoder_fault=F   board=image: the AS5047 answers with F = parity | error | weak | strong
    coils=reversed    board=image: coils A and B swapped (the motor runs backwards)

Fault draws use one numpy PCG64 stream per direction and fault kind, one draw per byte, so a run
is the same for a seed whatever the chunking of reads and writes. `port.stats` counts what was
injected. Errors in the URL raise ValueError naming the option.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING
from urllib.parse import parse_qs, urlsplit

import numpy as np
import serial
from serial import SerialBase
from serial.serialutil import PortNotOpenError

from .. import rig
from ..rigfile import RigFileError, load_rig
from .native import SilDevice

if TYPE_CHECKING:
    from ..samd21.board import ImageDevice


@dataclass(frozen=True)
class SilOptions:
    """The options of a sil:// URL (see the module docstring)."""

    seed: int = 0
    episode: int = 0
    attempt: int = 0
    noise: float = 0.0
    drop: float = 0.0
    corrupt: float = 0.0
    delay: float = 0.0
    delay_ms: float = 20.0
    silent_after: float | None = None
    reset_at: float | None = None
    q1: float = 0.0
    gravity_gain: float | None = None
    rig: str | None = None
    board: str = "core"
    usb_attach: float = 0.0
    encoder_fault: str = "none"
    coils: str = "normal"
    rest: str = "freeze"
    deliver: str = "first"

    def __post_init__(self) -> None:
        choices = {
            "board": ("core", "image"),
            "encoder_fault": ("none", "parity", "error", "weak", "strong"),
            "coils": ("normal", "reversed"),
            "rest": ("freeze", "run"),
            "deliver": ("first", "batch"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"sil:// option {name}={getattr(self, name)!r}: one of {', '.join(allowed)}"
                )
        image_only = ("usb_attach", "encoder_fault", "coils")
        if self.board != "image":
            for name in image_only:
                if getattr(self, name) != getattr(SilOptions, name):
                    raise ValueError(f"sil:// option {name}= needs board=image")
        if self.episode < 0:
            raise ValueError(f"sil:// option episode={self.episode!r}: an episode number >= 0")
        if self.attempt < 0:
            raise ValueError(f"sil:// option attempt={self.attempt!r}: an attempt number >= 0")
        for name in ("drop", "corrupt", "delay"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"sil:// option {name}={v!r}: a probability in [0, 1] is required")
        for name in ("noise", "delay_ms", "silent_after", "reset_at", "usb_attach"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"sil:// option {name}={v!r}: a finite number >= 0 is required")
        for name in ("q1", "gravity_gain"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(v):
                raise ValueError(f"sil:// option {name}={v!r}: a finite number is required")

    @classmethod
    def from_url(cls, url: str) -> SilOptions:
        parts = urlsplit(url)
        if parts.scheme != "sil":
            raise ValueError(f"not a sil:// URL: {url!r}")
        types_ = {f.name: f.type for f in fields(cls)}
        values: dict = {}
        for key, vals in parse_qs(
            parts.query, keep_blank_values=True, strict_parsing=False
        ).items():
            if key not in types_:
                raise ValueError(
                    f"unknown sil:// option {key!r} in {url!r} (known: {', '.join(types_)})"
                )
            raw = vals[-1]
            if key == "rig" and not raw:
                raise ValueError("sil:// option rig= needs the path of a rig.toml")
            if key == "rig" or types_[key] in ("str", str):
                values[key] = raw
                continue
            try:
                values[key] = int(raw, 0) if key in ("seed", "episode", "attempt") else float(raw)
            except ValueError:
                raise ValueError(f"sil:// option {key}={raw!r} is not a number") from None
        return cls(**values)

    @property
    def stream_seed(self) -> int:
        """The seed of this SIL's random streams: `seed` itself at episode 0, else one drawn
        from (seed, episode) -- never from how long a process has run."""
        if self.episode == 0:
            return self.seed
        entropy = [self.seed & 0xFFFFFFFFFFFFFFFF, self.episode]
        return int(np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0])

    @property
    def faulty(self) -> bool:
        return self.drop > 0 or self.corrupt > 0 or self.delay > 0


_BATCH_BYTES = 1 << 16  # deliver=batch: a read returns once this much is waiting


def _fault_seeds(
    opts: SilOptions,
) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
    """The seeds of the two directions' fault draws: of (seed, episode) and the attempt."""
    extra = [opts.attempt] if opts.attempt else []
    ss = np.random.SeedSequence([int(opts.stream_seed) & 0xFFFFFFFF, 0x51F, *extra])
    to_dev, to_host = ss.spawn(2)
    return to_dev, to_host


class _Channel:
    """One direction of the wire with its injected faults. Bytes keep their order."""

    def __init__(
        self,
        seed_seq: np.random.SeedSequence,
        drop: float,
        corrupt: float,
        delay: float,
        delay_ticks: int,
    ) -> None:
        self.reseed(seed_seq)
        self.drop, self.corrupt, self.delay = drop, corrupt, delay
        self.delay_ticks = int(delay_ticks)
        self.active = drop > 0 or corrupt > 0 or delay > 0
        self._queue: deque = deque()  # (release ticks: int or int64 array, bytes)
        self._floor = 0
        self.dropped = self.corrupted = self.delayed = 0

    def reseed(self, seed_seq: np.random.SeedSequence) -> None:
        """Draw the faults of the bytes from now on from seed_seq (bytes on the wire stay)."""
        gens = [np.random.Generator(np.random.PCG64(s)) for s in seed_seq.spawn(4)]
        self._g_drop, self._g_corrupt, self._g_value, self._g_delay = gens

    def push(self, data: bytes, now: int) -> None:
        n = len(data)
        if n == 0:
            return
        if not self.active:
            self._queue.append((now, bytes(data)))
            return
        arr = np.frombuffer(bytes(data), dtype=np.uint8).copy()
        keep = None
        if self.drop > 0:
            keep = self._g_drop.random(n) >= self.drop
        if self.corrupt > 0:
            hit = self._g_corrupt.random(n) < self.corrupt
            flips = (1.0 + self._g_value.random(n) * 255.0).astype(
                np.uint8
            )  # 1..255, one draw per byte
            arr[hit] ^= flips[hit]
            self.corrupted += int(np.count_nonzero(hit if keep is None else hit & keep))
        if self.delay > 0:
            stall = self._g_delay.random(n) < self.delay
            rel = np.where(stall, now + self.delay_ticks, now).astype(np.int64)
            rel = np.maximum.accumulate(np.maximum(rel, self._floor))
            self.delayed += int(np.count_nonzero(stall if keep is None else stall & keep))
        else:
            rel = None
        if keep is not None:
            self.dropped += int(n - np.count_nonzero(keep))
            arr = arr[keep]
            if rel is not None:
                rel = rel[keep]
        if arr.size == 0:
            return
        if rel is None:
            release = max(now, self._floor)
            self._floor = release
            self._queue.append((release, arr.tobytes()))
        else:
            self._floor = int(rel[-1])
            self._queue.append((rel, arr.tobytes()))

    def pop_ready(self, now: int) -> bytes:
        out = bytearray()
        q = self._queue
        while q:
            rel, data = q[0]
            if isinstance(rel, int):
                if rel > now:
                    break
                out += data
                q.popleft()
                continue
            k = int(np.searchsorted(rel, now, side="right"))
            out += data[:k]
            if k < len(data):
                q[0] = (rel[k:], data[k:])
                break
            q.popleft()
        return bytes(out)

    def next_release(self) -> int | None:
        if not self._queue:
            return None
        rel = self._queue[0][0]
        return rel if isinstance(rel, int) else int(rel[0])

    def clear(self) -> int:
        lost = sum(len(d) for _, d in self._queue)
        self._queue.clear()
        return lost


class SilPort(SerialBase):
    """A pyserial port whose far end is the SIL device (see the module docstring)."""

    is_open: bool  # SerialBase's (pyserial has no type hints)
    #: the port loses no frame either way (the firmware core's SIL, no drop, corrupt, delay,
    #: silent_after or reset_at): flaplab.link then keeps the watchdog fed with fewer PINGs
    #: (SPEC 6.4)
    lossless: bool = False

    def open(self) -> None:
        if self._port is None:
            raise serial.SerialException("Port must be configured before it can be used.")
        if self.is_open:
            raise serial.SerialException("Port is already open.")
        try:
            opts = SilOptions.from_url(str(self._port))
        except ValueError as exc:
            raise serial.SerialException(str(exc)) from None
        self.options = opts
        try:
            params = rig.RigParams() if opts.rig is None else load_rig(opts.rig)
        except RigFileError as exc:
            raise serial.SerialException(str(exc)) from None
        seed = opts.stream_seed
        self.plant = rig.RigPlant(params.with_sensor(opts.noise), seed=seed, q1_rad=opts.q1)
        self.device: SilDevice | ImageDevice
        if opts.board == "image":
            from ..samd21.board import BoardOptions, ImageDevice  # noqa: PLC0415 (unicorn: only here)

            self.device = ImageDevice(
                self.plant,
                BoardOptions(
                    usb_attach_s=opts.usb_attach,
                    encoder_fault=opts.encoder_fault,
                    reversed_coils=opts.coils == "reversed",
                    seed=seed,
                ),
            )
        else:
            self.device = SilDevice(self.plant, opts.gravity_gain)
        self.rate_hz = self.device.loop_rate_hz
        to_dev_ss, to_host_ss = _fault_seeds(opts)
        delay_ticks = int(round(opts.delay_ms * 1e-3 * self.rate_hz))
        self._to_dev = _Channel(to_dev_ss, opts.drop, opts.corrupt, opts.delay, delay_ticks)
        self._to_host = _Channel(to_host_ss, opts.drop, opts.corrupt, opts.delay, delay_ticks)
        self._silent_tick = (
            None if opts.silent_after is None else int(round(opts.silent_after * self.rate_hz))
        )
        self._reset_tick = (
            None if opts.reset_at is None else int(round(opts.reset_at * self.rate_hz))
        )
        self._rx = bytearray()
        self._to_device = bytearray()  # bytes the device's receive buffer could not take yet
        self._now = 0  # the port's clock, ticks; the device's own ticks are <= it
        # the core's SIL can stand still at rest; the emulated image runs its own loop()
        self.follows_host = isinstance(self.device, SilDevice)
        self._freeze = opts.rest == "freeze" and self.follows_host
        self._batch = opts.deliver == "batch"
        self.lossless = (
            self.follows_host
            and not opts.faulty
            and opts.silent_after is None
            and opts.reset_at is None
        )
        self._silent_lost = 0
        self._overflow = 0
        self._resets = 0
        self._lost_in_reset = 0
        self._restarts = 0
        self.is_open = True

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            self.device.close()

    # ---- the simulated clock ----
    def clock(self) -> float:
        """The port's simulated time, seconds since the device was created."""
        return self._now / self.rate_hz

    @property
    def ticks(self) -> int:
        """The device's own clock (ticks it ran; behind clock() by the time it rested)."""
        return self.device.ticks

    def backlog_to_device(self) -> int:
        """Bytes written that the device's receive buffer has not taken yet (offered again
        now)."""
        if self._to_device:
            self._deliver_to_device(b"")
        return len(self._to_device)

    def resting(self) -> bool:
        """The device rests with nothing to do (its clock stands still, see the docstring)."""
        dev = self.device
        return isinstance(dev, SilDevice) and not self._to_device and dev.resting()

    def poll_device(self) -> None:
        """The device's loop() without a tick (a device that runs its own loop(): nothing)."""
        dev = self.device
        if isinstance(dev, SilDevice):
            dev.poll()
            self._take_restart()

    def _take_restart(self) -> None:
        """A SIL_RESTART the core accepted (SPEC 8.3): from here on the SIL is the one a
        `sil://...&episode=E&attempt=A` URL opens -- its plant at its start, sensor noise of
        (seed, E), the link's fault draws of (seed, E, A) -- with the core's config and memory."""
        if not self.follows_host:  # not a SilDevice
            return
        dev = self.device
        assert isinstance(dev, SilDevice)
        key = dev.take_restart()
        if key is None:
            return
        episode, attempt = key
        self.options = opts = replace(self.options, episode=episode, attempt=attempt)
        self.plant.seed = opts.stream_seed
        self.plant.reset(opts.q1)
        dev.restart_plant(self.plant.q1_meas_rad)
        to_dev_ss, to_host_ss = _fault_seeds(opts)
        self._to_dev.reseed(to_dev_ss)
        self._to_host.reseed(to_host_ss)
        self._restarts += 1

    def device_watchdog_ms(self) -> int:
        return self.device.watchdog_ms() if isinstance(self.device, SilDevice) else 500

    def advance(self, seconds: float, until_rest: bool = False) -> None:
        """Run the device for `seconds` of simulated time, keeping its output for later reads;
        until_rest: stop early once it rests (the port's clock still moves by `seconds`)."""
        if not self.is_open:
            raise PortNotOpenError()
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"advance: seconds must be finite and >= 0, got {seconds!r}")
        limit = self._now + int(round(seconds * self.rate_hz))
        self._advance(limit, stop_on_bytes=False, freeze=until_rest)

    def _events(self, now: int) -> None:
        if self._reset_tick is not None and now >= self._reset_tick:
            self._reset_tick = None
            self._pull(now)  # what the device had already sent is on the wire ...
            self._lost_in_reset += self._to_dev.clear() + self._to_host.clear()  # ... and lost
            self._lost_in_reset += len(self._to_device)
            self._to_device.clear()
            self.device.reset()
            self.poll_device()  # the boot HELLO
            self._resets += 1
        data = self._to_dev.pop_ready(now) if self._to_dev.active else b""
        if data or self._to_device:
            self._deliver_to_device(data)

    def _deliver_to_device(self, data: bytes) -> None:
        """Bytes reach the device's receive buffer as far as it has room (the rest wait, as USB
        holds them back), and its loop() runs: commands are answered at once."""
        dev = self.device
        if data and not self._to_device and self.follows_host:  # the common case: none held back
            assert isinstance(dev, SilDevice)  # follows_host
            k = dev.rx(data)
            dev.poll()
            if dev.restart_flag.value:
                self._take_restart()
            if k == len(data):
                return
            if k == 0:
                self._to_device += data
                return
            data = data[k:]
        self._to_device += data
        while self._to_device:
            k = dev.rx(bytes(self._to_device))  # takes what its buffer has room for
            del self._to_device[:k]
            self.poll_device()
            if k == 0:
                break

    def _pull(self, now: int) -> None:
        data = self.device.tx()
        channel = self._to_host
        if not channel.active:  # the common case: the bytes are there at once
            if data:
                self._rx += data
            return
        if data:
            channel.push(data, now)
        self._rx += channel.pop_ready(now)

    def _run(self, n: int, threshold: int, freeze: bool) -> int:
        """Tick the device up to n ticks (while it does not rest, if freeze): ticks run."""
        dev = self.device
        if not freeze or not isinstance(dev, SilDevice):  # freeze: only a SilDevice rests
            ran = dev.run(n, threshold)
            self._take_restart()  # a tick's poll may have accepted one (sil_run stops after it)
        else:
            ran = dev.run_active(n, threshold)  # 0 if it rests now
            if dev.restart_flag.value:
                self._take_restart()
        return ran

    def _advance(
        self, limit_tick: int, stop_on_bytes: bool, freeze: bool | None = None, batch: bool = False
    ) -> None:
        """Run the device up to limit_tick on the port's clock. stop_on_bytes: return after the
        tick that gave the host its first bytes. batch (deliver=batch): return once the device
        rests while bytes wait for the host, or once _BATCH_BYTES wait."""
        freeze = (self._freeze if freeze is None else freeze) and self.follows_host
        threshold = 1 if stop_on_bytes else _BATCH_BYTES if batch else 0
        had = len(self._rx)
        events = self._to_dev.active or self._to_host.active or self._reset_tick is not None
        while self._now < limit_tick:
            now = self._now
            target = limit_tick
            if events:
                for ev in (
                    self._to_dev.next_release(),
                    self._to_host.next_release(),
                    self._reset_tick,
                ):
                    if ev is not None and now < ev < target:
                        target = ev
            ran = self._run(target - now, threshold, freeze)
            if ran == 0 and freeze:  # resting: its loop() still runs, its clock stands still
                self.poll_device()
                self._pull(now)
                if stop_on_bytes and len(self._rx) > had or batch and self._rx:
                    return
                ran = target - now
            elif ran == 0:  # the device refused to run: do not spin
                break
            self._now = now + ran
            if events or self._to_device:
                self._events(self._now)
            self._pull(self._now)
            if stop_on_bytes and self._rx or batch and len(self._rx) >= _BATCH_BYTES:
                return

    # ---- pyserial interface ----
    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        self._pull(self._now)
        return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise PortNotOpenError()
        if size <= 0:
            return b""
        timeout = self._timeout
        self._pull(self._now)
        rx = self._rx
        if len(rx) >= size:  # there already: no wait (pyserial's semantics)
            out = bytes(rx[:size])
            del rx[:size]
            return out
        if timeout:  # the end of this read's wait, on the port's clock
            limit = self._now + max(1, int(math.ceil(timeout * self.rate_hz)))
            if self._batch and len(self._rx) < size:
                self._advance(limit, stop_on_bytes=False, batch=True)
        if len(self._rx) < size and timeout != 0:
            if timeout is None:
                while len(self._rx) < size:
                    before = (self._now, self.device.ticks)
                    self._advance(self._now + int(self.rate_hz), stop_on_bytes=True)
                    if self.resting() and not self._rx and before[1] == self.device.ticks:
                        break  # at rest with nothing to say: nothing will ever come
            else:
                while len(self._rx) < size and self._now < limit:
                    self._advance(limit, stop_on_bytes=True)
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    def read_some(self, timeout: float) -> bytes:
        """Every byte waiting once at least one has arrived, waiting up to `timeout` simulated
        seconds for the first (0: no wait): `read(1)` with that timeout followed by
        `read(in_waiting)`, in one call and without setting the port's timeout (flaplab.link
        reads this way when the port offers it)."""
        if not self.is_open:
            raise PortNotOpenError()
        self._pull(self._now)
        rx = self._rx
        if not rx and timeout:
            limit = self._now + max(1, int(math.ceil(timeout * self.rate_hz)))
            if self._batch:
                self._advance(limit, stop_on_bytes=False, batch=True)
            while not rx and self._now < limit:
                self._advance(limit, stop_on_bytes=True)
            # (a wait ends with what the device sent by then pulled: in_waiting would find no
            # more before the second read)
        if not rx:
            return b""
        out = bytes(rx)
        rx.clear()
        return out

    def write(self, data) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        data = bytes(data)
        if not data:
            return 0
        now = self._now
        if self._silent_tick is not None and now >= self._silent_tick:
            self._silent_lost += len(data)
            return len(data)
        if self._to_dev.active:
            self._to_dev.push(data, now)
            ready = self._to_dev.pop_ready(now)
            if ready:
                self._deliver_to_device(ready)
        else:
            self._deliver_to_device(data)
        return len(data)

    def flush(self) -> None:
        pass

    def reset_input_buffer(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
        self._pull(self._now)
        self._rx.clear()

    def reset_output_buffer(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()

    @property
    def stats(self) -> dict[str, int]:
        """What was injected or lost, by kind and direction."""
        d, h = self._to_dev, self._to_host
        return {
            "to_device_dropped": d.dropped,
            "to_device_corrupted": d.corrupted,
            "to_device_delayed": d.delayed,
            "to_host_dropped": h.dropped,
            "to_host_corrupted": h.corrupted,
            "to_host_delayed": h.delayed,
            "silent_lost": self._silent_lost,
            "device_rx_overflow": self._overflow,  # bytes lost at the device's rx: never
            "waiting_for_device_rx": len(self._to_device),
            "resets": self._resets,
            "lost_in_reset": self._lost_in_reset,
            "restarts": self._restarts,
        }

    # modem lines: a USB CDC device has none that matter here
    def _reconfigure_port(self, *args, **kwargs) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
