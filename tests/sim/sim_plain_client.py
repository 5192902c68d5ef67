"""A plain protocol client for the SIL tests: pyserial bytes in and out, flaplab.protocol frames,
nothing of flaplab.link (so the SIL is tested as "any serial tool" sees it)."""

from __future__ import annotations

import time

from flaplab import protocol as P
from flaplab_sim import rig


class PlainClient:
    """Talks to a SIL (or board) over any pyserial port. `clock` is the port's clock() when it has
    one (sil://), else the wall clock (a pty)."""

    def __init__(self, port, ping_every_s: float = 0.1) -> None:
        self.port = port
        self.clock = getattr(port, "clock", time.monotonic)
        self.dec = P.FrameDecoder()
        self.seq = 0
        self.inbox: list = []
        self.ping_every_s = ping_every_s
        self._last_sent = self.clock()

    def send(self, msg) -> int:
        self.seq = (self.seq + 1) & 0xFFFF
        self.port.write(P.encode(msg, self.seq))
        self._last_sent = self.clock()
        return self.seq

    def _pump(self, timeout_s: float) -> None:
        self.port.timeout = timeout_s
        data = self.port.read(1)
        n = self.port.in_waiting
        if n:
            data += self.port.read(n)
        for ev in self.dec.feed(data):
            if ev.status is P.FrameStatus.FRAME_READY:
                self.inbox.append(P.decode_message(ev.frame, sender="device"))

    def wait_for(self, pred, timeout_s: float, keepalive: bool = True):
        """The first received message with pred(msg) true (removed from the inbox), or None."""
        deadline = self.clock() + timeout_s
        while True:
            for i, m in enumerate(self.inbox):
                if pred(m):
                    return self.inbox.pop(i)
            now = self.clock()
            if now >= deadline:
                return None
            if keepalive and now - self._last_sent >= self.ping_every_s:
                self.send(P.Ping(token=self.seq))
            self._pump(min(self.ping_every_s / 2, deadline - now))

    def request(self, msg, timeout_s: float = 0.5):
        seq = self.send(msg)
        reply = self.wait_for(lambda m: getattr(m, "re_seq", None) == seq, timeout_s)
        if reply is None:
            raise TimeoutError(f"no reply to {type(msg).__name__}")
        return reply

    def configure(self, **fields):
        cfg = self.request(P.GetConfig())
        values = {k: getattr(cfg, k) for k in P.SetConfig.__dataclass_fields__}
        values.update(fields)
        reply = self.request(P.SetConfig(**values))
        assert isinstance(reply, P.Ack), reply
        return values


def matched_config(**extra) -> dict:
    g = rig.matched_gains()
    g.update(extra)
    return g


def trajectory(
    episode_id: int,
    frequency_hz: float = 1.0,
    q1_amp_rad: float = 0.6,
    q2_amp_rad: float = 0.3,
    unrecorded_half_periods: int = 1,
    recorded_periods: int = 1,
):
    q1 = [0.0] * 17
    q2 = [0.0] * 17
    q1[2] = q1_amp_rad  # b1: sin
    q1[3] = 0.1 * q1_amp_rad  # a2
    q2[1] = q2_amp_rad  # a1: cos
    return P.LoadTrajectory(
        episode_id=episode_id,
        frequency_hz=frequency_hz,
        unrecorded_half_periods=unrecorded_half_periods,
        recorded_periods=recorded_periods,
        reserved=0,
        q1_coeffs_rad=tuple(q1),
        q2_coeffs_rad=tuple(q2),
    )
