"""A fake device written with the Python codec, and transports to reach it: an in-process
pyserial-like port with a simulated clock, and a pseudo-terminal served by a thread. Only
for the link tests; the real device is the firmware core (SIL) from another area."""

from __future__ import annotations

import collections
import os
import random
import select
import threading
import time
import tty

from flaplab import protocol as P


class FakeDevice:
    """Answers host commands the way SPEC.md says (the parts the link relies on):
    HELLO on boot and to GET_INFO, PONG, CONFIG, STATUS, ACK for LOAD_TRAJECTORY/START, NACK
    for bad frames, at-most-once execution by (seq, CRC) with a cached reply, and an episode
    that streams TELEMETRY then EPISODE_RESULT after START."""

    def __init__(
        self,
        *,
        boot_hello=True,
        mute=False,
        protocol_version=P.PROTOCOL_VERSION,
        schema_hash=P.SCHEMA_HASH,
        header_version=P.PROTOCOL_VERSION,
        watchdog_ms=1000,
        lose_replies_to=(),
        telemetry_period_s=0.01,
        episode_samples=50,
    ):
        self.mute = mute
        self.protocol_version = protocol_version
        self.schema_hash = schema_hash
        self.header_version = header_version
        self.watchdog_ms = watchdog_ms
        self.lose_replies_to = collections.Counter(lose_replies_to)  # NAME -> replies to lose
        self.telemetry_period_s = telemetry_period_s
        self.episode_samples = episode_samples
        self.decoder = P.FrameDecoder()
        self.out = bytearray()
        self.seq = 0
        self.cache: tuple[int, int, P.Message] | None = None
        self.executed: collections.Counter = collections.Counter()
        self.received: list[P.Message] = []
        self.rx_times: list[float] = []
        self.sent: list[P.Message] = []
        self.queued: list[int] = []
        self.episode: dict | None = None
        self.now = 0.0
        if boot_hello and not mute:
            self.send(self.hello(P.RE_SEQ_UNSOLICITED))

    def hello(self, re_seq: int) -> P.Message:
        return P.Hello(
            protocol_version=self.protocol_version,
            device_kind=P.DeviceKind.SIL,
            re_seq=re_seq,
            fw_minor=1,
            harmonics_per_axis=8,
            schema_hash=self.schema_hash,
            loop_rate_hz=6500.0,
            freq_min_hz=0.1,
            freq_max_hz=5.0,
            q1_hard_limit_rad=3.14,
            q2_hard_limit_rad=1.57,
            effort_max_counts=115.0,
            max_payload=P.MAX_PAYLOAD,
            queue_capacity=2,
        )

    def send(self, msg: P.Message) -> None:
        self.out += P.encode(msg, self.seq, version=self.header_version)
        self.seq = (self.seq + 1) & 0xFFFF
        self.sent.append(msg)

    def take_output(self) -> bytes:
        data = bytes(self.out)
        self.out.clear()
        return data

    def receive(self, data: bytes) -> None:
        for ev in self.decoder.feed(data):
            if ev.status is not P.FrameStatus.FRAME_READY or self.mute:
                continue
            f = ev.frame
            self.rx_times.append(self.now)
            code = P.check_message(f, "host")
            if code is not None:
                self.send(P.Nack(re_seq=f.seq, re_type=f.type, code=code, detail_index=-1))
                continue
            crc = P.crc32(bytes([f.version, f.type, f.seq & 0xFF, f.seq >> 8]) + f.payload)
            if self.cache and self.cache[:2] == (f.seq, crc):
                reply = self.cache[2]
                if isinstance(reply, P.Ack):
                    reply = P.Ack(re_seq=reply.re_seq, re_type=reply.re_type, flags=1)
                self.send(reply)
                continue
            msg = P.decode_message(f, "host")
            self.received.append(msg)
            reply = self.execute(msg, f.seq)
            self.cache = (f.seq, crc, reply)
            if self.lose_replies_to[msg.NAME] > 0:
                self.lose_replies_to[msg.NAME] -= 1
                self.seq = (self.seq + 1) & 0xFFFF  # the frame was sent, and lost on the way
                continue
            self.send(reply)

    def execute(self, msg: P.Message, seq: int) -> P.Message:
        self.executed[msg.NAME] += 1
        ack = P.Ack(re_seq=seq, re_type=msg.TYPE)
        if isinstance(msg, P.GetInfo):
            return self.hello(seq)
        if isinstance(msg, P.Ping):
            return P.Pong(re_seq=seq, token=msg.token, uptime_ms=int(self.now * 1000))
        if isinstance(msg, P.GetConfig):
            return P.Config(re_seq=seq, watchdog_ms=self.watchdog_ms, blend_s=0.5)
        if isinstance(msg, P.GetStatus):
            return P.Status(re_seq=seq, state=P.State.IDLE, queued=len(self.queued))
        if isinstance(msg, P.LoadTrajectory):
            if not P.RECORDED_PERIODS_MIN <= msg.recorded_periods <= P.RECORDED_PERIODS_MAX:
                return P.Nack(
                    re_seq=seq,
                    re_type=msg.TYPE,
                    code=P.NackCode.BAD_PERIODS,
                    detail_index=1,
                    detail_value=float(msg.recorded_periods),
                )
            self.queued.append(msg.episode_id)
            return ack
        if isinstance(msg, P.Start):
            if not self.queued:
                return P.Nack(
                    re_seq=seq, re_type=msg.TYPE, code=P.NackCode.NOTHING_LOADED, detail_index=-1
                )
            self.episode = {"id": self.queued.pop(0), "n": 0, "next": self.now}
            return ack
        return ack

    def advance(self, dt: float) -> None:
        self.now += dt
        ep = self.episode
        while ep is not None and self.now >= ep["next"]:
            if ep["n"] < self.episode_samples:
                i = ep["n"]
                self.send(
                    P.Telemetry(
                        episode_id=ep["id"],
                        sample_index=i * 10,
                        q1_rad=0.01 * i,
                        q1_ref_rad=0.01 * i,
                        q2_cmd_rad=-0.01 * i,
                        u_counts=i,
                    )
                )
                ep["n"] += 1
                ep["next"] += self.telemetry_period_s
            else:
                self.send(
                    P.EpisodeResult(
                        re_seq=P.RE_SEQ_UNSOLICITED,
                        episode_id=ep["id"],
                        sample_count=ep["n"] * 10,
                        sum_u_q8=12345,
                    )
                )
                self.episode = ep = None


class Impair:
    """Seeded damage to a byte stream: per byte, probabilities of a flipped bit, a dropped
    byte, inserted garbage; per chunk, of a whole chunk repeated."""

    def __init__(self, seed: int, flip=0.0, drop=0.0, garbage=0.0, repeat=0.0):
        self.rng = random.Random(seed)
        self.flip, self.drop, self.garbage, self.repeat = flip, drop, garbage, repeat
        self.damaged = 0

    def __call__(self, data: bytes) -> bytes:
        rng, out = self.rng, bytearray()
        for b in data:
            r = rng.random()
            if r < self.drop:
                self.damaged += 1
                continue
            if r < self.drop + self.flip:
                b ^= 1 << rng.randrange(8)
                self.damaged += 1
            out.append(b)
            if rng.random() < self.garbage:
                out += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 6)))
                self.damaged += 1
        if data and rng.random() < self.repeat:
            out.extend(bytes(out))
        return bytes(out)


class FakePort:
    """In-process pyserial-like port to a FakeDevice, with a simulated clock that moves only
    while a read blocks (like the SIL): read(n) advances it in steps of `step_s` until the
    device has output, or by port.timeout."""

    def __init__(self, device: FakeDevice, impair=None, impair_up=None, step_s=0.001):
        self.device = device
        self.impair = impair
        self.impair_up = impair_up
        self.step_s = step_s
        self.timeout = 0.0
        self.name = "fake://device"
        self.buf = bytearray()
        self.closed = False

    def clock(self) -> float:
        return self.device.now

    def write(self, data: bytes) -> int:
        data = bytes(data)
        self.device.receive(self.impair_up(data) if self.impair_up else data)
        self._pull()
        return len(data)

    def _pull(self) -> None:
        data = self.device.take_output()
        if data:
            self.buf += self.impair(data) if self.impair else data

    @property
    def in_waiting(self) -> int:
        return len(self.buf)

    def read(self, n: int = 1) -> bytes:
        end = self.device.now + (self.timeout or 0.0)
        while not self.buf and self.device.now < end:
            self.device.advance(min(self.step_s, end - self.device.now))
            self._pull()
        out = bytes(self.buf[:n])
        del self.buf[:n]
        return out

    def close(self) -> None:
        self.closed = True


class PtyDevice:
    """Serves a FakeDevice on a pseudo-terminal from a thread; `path` is the device path the
    link opens. The device runs on real time here."""

    def __init__(self, device_factory, impair=None):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.impair = impair
        self.device = device_factory()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2)
        os.close(self.master)
        os.close(self.slave)

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.002)
            if r:
                try:
                    self.device.receive(os.read(self.master, 4096))
                except OSError:
                    return
            now = time.monotonic()
            self.device.advance(now - last)
            last = now
            out = self.device.take_output()
            if out:
                os.write(self.master, self.impair(out) if self.impair else out)
