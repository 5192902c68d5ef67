"""flaplab.link: the host end of the wire protocol (protocol/SPEC.md) over a serial port.

    from flaplab.link import Link
    with Link.open("/dev/ttyACM0") as link:          # or "sil://?seed=1", "loop://", a pty path
        link.info                                     # the device's HELLO (flaplab.protocol.Hello)
        link.request(P.SetConfig(...))                # -> the reply: Ack, or the data reply
        link.request(P.LoadTrajectory(...))           # NackError if refused, LinkTimeout if silent
        link.request(P.Start())
        result = link.wait_for(P.EpisodeResult, timeout_s=30,
                               where=lambda m: m.episode_id == 7)   # keepalive PINGs meanwhile
        link.drain()                                  # unsolicited messages received so far
        link.counters                                 # LinkCounters: crc_errors, dropped, ...

Open: `Link.open(url_or_path, options=LinkOptions(...), **pyserial_kwargs)` opens the port with
`serial.serial_for_url` (a device path is a URL too), sends a 0x00 (ends any partial frame at the
device) and GET_INFO every `hello_retry_s` until a HELLO arrives, for at most `hello_timeout_s`
(HelloTimeout naming the port). A HELLO, or any frame, of another protocol version or schema
hash raises DeviceMismatch naming both versions, both hashes and the port. It then asks GET_INFO
once more as a request (so the device's at-most-once cache holds this session's frame) and
GET_CONFIG, to learn `watchdog_ms` for the keepalive.

Requests: `request(msg, timeout_s=None, retries=None)` sends a host command and returns its
reply (the message class named by msg.REPLY). Each try waits `reply_timeout_s`; a retry resends
the identical frame (same seq), so the device executes it at most once and re-sends its cached
reply marked duplicate (SPEC §5: a query's too, so a retried GET_STATUS may return the first
try's STATUS; `is_duplicate_reply` tells). Nothing else is sent between a command and its
retries: the device's at-most-once memory covers only the previous command frame.
NACK -> NackError(.code, .detail_index, .detail_value); no reply after 1 + retries tries ->
LinkTimeout. Replies are matched by re_seq; a late reply to an earlier try
or request is discarded (counted as stale_replies).

Unsolicited messages (TELEMETRY, EPISODE_RESULT with re_seq 0xFFFF, FAULT, LOG, CALIB_DONE, a
reboot HELLO) are queued in arrival order (at most `max_queued`; beyond that the oldest are
dropped and counted). `wait_for(*types, timeout_s, where=None)` returns (and removes) the first
queued message of those types that `where` accepts, reading meanwhile; `drain()` returns and
clears the queue after reading what has arrived; `pump(duration_s)` just reads for that long.
While waiting, the link sends a PING at least every watchdog_ms / 8 so the device's watchdog
does not fire (SPEC §6.4) even when 7 frames in a row are lost; their PONGs are consumed. Over a
port that says it is `lossless` (the in-process SIL without injected faults: nothing can be
lost there) every watchdog_ms / 2; a request's try still waits at most watchdog_ms / 8. A
device whose clock runs faster than the link's (a SIL over a pty with --free or --speed N: the
uptime of its PONGs grows faster than the link's clock) gets the next PING as soon as the last
one is answered (SPEC §8.1), so it never waits long for the host.

Counters (`link.counters`, LinkCounters; `.as_dict()`): tx_frames, rx_frames, rx_bytes,
crc_errors, framing_errors (COBS/length/overflow), resyncs (good frame right after bad ones),
rejected (valid frames that are not valid device messages), dropped (device seq gaps),
duplicates, seq_resets, reboots, retries, timeouts, nacks, stale_replies, duplicate_replies,
keepalives, unsolicited_overflow. Errors (all FlaplabError): LinkError > LinkTimeout > HelloTimeout,
DeviceMismatch, NackError.

Integrity: only frames passing COBS, length and CRC checks and the message checks are
delivered; a frame repeating the device's last seq is a duplicate and never delivered twice;
gaps in the device's seq count as dropped frames. Nothing wrong is ever delivered; the counters
say what happened.

Clock: if the port has `clock()` (seconds; the SIL's simulated clock) every timeout and keepalive
runs on it and `port.timeout` is set in its seconds: such a port advances its clock while a read
blocks, by up to port.timeout; else `time.monotonic()`. `Link.from_port(port, name, options)`
does the same as open() over a port object made elsewhere (an in-process transport). A port with
`read_some(timeout)` (the SIL's: read(1) with that timeout, then read(in_waiting), in one call)
is read with it instead of those two reads. The link is not thread-safe: one thread owns it (the
caller owns the loop).
"""

from __future__ import annotations

import collections
import math
import operator
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import serial

import flaplab_sim  # noqa: F401  (registers the SIL's sil:// URL with pyserial; light)

from . import protocol as P
from .errors import FlaplabError
from .protocol.codec import _values_constructor
from .protocol.schema import CRC_BYTES, HEADER_BYTES


class LinkError(FlaplabError):
    """A problem with the link to a device."""


class LinkTimeout(LinkError):
    """No reply (or no awaited message) in time."""


class HelloTimeout(LinkTimeout):
    """The device did not say HELLO after the port was opened."""


class DeviceMismatch(LinkError):
    """The device speaks another protocol version or schema."""


class NackError(LinkError):
    """The device refused a command: .code (NackCode), .detail_index, .detail_value, .nack."""

    def __init__(self, request: P.Message, nack: P.Nack, port: str):
        self.request = request
        self.nack = nack
        self.code = nack.code
        self.detail_index = nack.detail_index
        self.detail_value = nack.detail_value
        super().__init__(
            f"{request.NAME} refused by the device on {port}: {nack.code} "
            f"(detail_index {nack.detail_index}, detail_value {nack.detail_value:g})"
        )


@dataclass
class LinkOptions:
    hello_timeout_s: float = 3.0  # SPEC §8
    hello_retry_s: float = 0.1  # GET_INFO period while waiting for HELLO
    reply_timeout_s: float = 0.25  # per try
    # tries after the first one: 16 tries span two watchdog periods (with the default 500 ms
    # watchdog, 1 s) and get a 60-byte reply through a link losing 2 % of its bytes (a try's
    # round trip then succeeds 1 time in 4) but for 1 request in 100
    retries: int = 15
    keepalive_s: float | None = None  # None: watchdog_ms / 8 from the device's CONFIG (/ 2
    # over a lossless port); also the longest wait of a request's try
    read_config: bool = True  # GET_CONFIG at open (for watchdog_ms)
    max_queued: int = 100_000  # unsolicited messages kept
    read_slice_s: float = 0.05  # longest single blocking read (not applied to a port with its
    # own clock: a read there waits no wall time, and reads up to the link's next deadline)
    min_read_s: float = 0.001  # shortest blocking read (a clock that moves in ticks
    # must still move: waits may overshoot by this much)


@dataclass
class LinkCounters:
    tx_frames: int = 0
    rx_frames: int = 0  # valid frames received (before duplicate/seq handling)
    rx_bytes: int = 0
    crc_errors: int = 0
    framing_errors: int = 0  # COBS, length and overflow errors
    resyncs: int = 0  # valid frames decoded right after one or more bad ones
    rejected: int = 0  # valid frames that are not valid messages (version/type/length)
    dropped: int = 0  # gaps in the device's seq
    duplicates: int = 0  # device frames repeating a seq already received
    seq_resets: int = 0  # large backward jumps of the device seq (taken as a restart)
    reboots: int = 0  # unsolicited HELLO after open
    retries: int = 0
    timeouts: int = 0
    nacks: int = 0
    stale_replies: int = 0  # replies to no outstanding request
    duplicate_replies: int = 0  # cached replies re-sent to a retry (their duplicate marker set)
    keepalives: int = 0  # PINGs sent by the link itself
    unsolicited_overflow: int = 0

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


_VERSION = P.PROTOCOL_VERSION
_UNSOLICITED = P.RE_SEQ_UNSOLICITED
_Hello = P.Hello
_Pong = P.Pong
_PING_TYPE = P.Ping.TYPE
_PING_PAYLOAD = P.Ping._struct.pack  # its one field, token
_encode_frame = P.FRAMER.encode_frame  # P.encode_frame's, without its wrapper
_Fault = P.Fault
_decode_message = P.decode_message
#: device messages of plain scalars by wire type: (frame bytes, unpack from the frame's bytes,
#: from_values, never a reply), the fast path of _feed (flaplab.protocol.decode_message decodes
#: the rest)
_PLAIN_DEVICE = {
    cls.TYPE: (
        HEADER_BYTES + cls._max_bytes + CRC_BYTES,
        cls._struct.unpack_from,
        cls._from_values,
        "re_seq" not in (cls._scalar_names or ()),  # always unsolicited: queued
    )
    for cls in P.MESSAGE_CLASSES
    if cls.SENDER == "device" and cls._from_values is not None and cls._min_bytes == cls._max_bytes
}

#: the same for the unsolicited ones (TELEMETRY), a read's worth at a time: wire type -> (frame
#: bytes, iter_unpack of whole frames giving (header seq, fields...), the object from those)
_PLAIN_UNSOLICITED = {
    cls.TYPE: (
        HEADER_BYTES + cls._max_bytes + CRC_BYTES,
        struct.Struct(f"<2xH{cls._struct.format.lstrip('<')}{CRC_BYTES}x").iter_unpack,
        _values_constructor(cls, skip=1),
    )
    for cls in P.MESSAGE_CLASSES
    if cls.TYPE in _PLAIN_DEVICE and _PLAIN_DEVICE[cls.TYPE][3]
}
_seq_of = operator.itemgetter(0)

#: keepalive PINGs per watchdog period: the watchdog fires only if this many frames in a row
#: (KEEPALIVES_PER_WATCHDOG - 1 lost, and the next late) never reach the device.
KEEPALIVES_PER_WATCHDOG = 8
#: the same over a transport that loses no frame (a port whose `lossless` is true: the in-process
#: SIL without injected faults, SPEC 6.4): nothing is lost there, so no margin for lost frames is
#: kept, and a PING every half watchdog period still reaches the device well within it
KEEPALIVES_PER_WATCHDOG_LOSSLESS = 2
_FAST_KEEPALIVE_S = 0.001  # shortest gap between PINGs to a device faster than the link's clock
_DUPLICATE_WINDOW = 64  # device seqs this far behind the last are late copies, not a restart


class Link:
    def __init__(self, port: Any, name: str, options: LinkOptions | None = None):
        self.port = port
        self.name = name
        self.options = options or LinkOptions()
        self.counters = LinkCounters()
        self.info: P.Message | None = None
        self._config: P.Config | None = None
        self._watchdog_keepalive_s: float | None = None  # keepalive_s from watchdog_ms (cached)
        clock = getattr(port, "clock", None)
        self.clock: Callable[[], float] = clock if callable(clock) else time.monotonic
        self._read_slice_s = math.inf if callable(clock) else self.options.read_slice_s
        self._flush: Callable[[], None] | None = getattr(port, "flush", None)
        # read(1) with a timeout, then read(in_waiting), as one call (the in-process SIL's port)
        read_some = getattr(port, "read_some", None)
        self._read_some: Callable[[float], bytes] | None = (
            read_some if callable(read_some) else None
        )
        # the port loses no frame (SPEC 6.4: fewer keepalives); a board's port never says so
        self.lossless = getattr(port, "lossless", False) is True
        self._decoder = P.FrameDecoder()
        self._queue: collections.deque = collections.deque()
        self._seq = 0
        self._last_rx_seq: int | None = None
        self._after_error = False
        self._pending: int | None = None  # seq of the outstanding request
        self._reply: P.Message | None = None
        self._keepalive_seqs: set[int] = set()
        self._ka_answered = True  # the last keepalive PING got its PONG
        self._ka_sample: tuple[float, int] | None = None  # (link clock, uptime_ms) of a PONG
        self.device_faster = False  # the device's clock runs faster than the link's
        #: the link's clock when the last FAULT report arrived that latched the first fault of a
        #: clear device (new_faults == faults): when its soft stop began (None: none seen)
        self.fault_seen_at: float | None = None
        self._last_tx = self.clock()
        self._foreign: tuple[int, int, bytes] | None = None  # (version, type, payload) seen
        self._handshaken = False
        self._watchdog_ms: int | None = None
        self._port_timeout: float | None = None
        self._seq_of_last = 0

    # ------------------------------------------------------------------ opening and closing
    @classmethod
    def open(cls, url: str, options: LinkOptions | None = None, **serial_kwargs) -> Link:
        serial_kwargs.setdefault("timeout", (options or LinkOptions()).read_slice_s)
        try:
            port = serial.serial_for_url(url, **serial_kwargs)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise LinkError(f"cannot open {url}: {exc}") from None
        return cls.from_port(port, url, options)

    @classmethod
    def from_port(
        cls, port: Any, name: str | None = None, options: LinkOptions | None = None
    ) -> Link:
        """A link over an already open pyserial-compatible port (write, read, in_waiting,
        timeout, close; optionally clock()), after the handshake. Closes the port on failure."""
        link = cls(port, name or getattr(port, "name", None) or repr(port), options)
        try:
            link.handshake()
        except BaseException:
            link.close()
            raise
        return link

    def handshake(self) -> P.Message:
        """Wait for HELLO (sending GET_INFO), check version and schema, read CONFIG."""
        opt = self.options
        self._write(b"\x00")
        get_info = self._next_frame(P.GetInfo())
        seq = self._seq_of_last
        self._pending, self._reply = seq, None
        start = self.clock()
        deadline = start + opt.hello_timeout_s
        next_try, tries = start, 0
        hello = None
        while hello is None:
            now = self.clock()
            if now >= deadline:
                c = self.counters
                raise HelloTimeout(
                    f"no HELLO from {self.name} within {opt.hello_timeout_s:g} s (GET_INFO sent "
                    f"{tries} times; {c.rx_bytes} bytes and {c.rx_frames} valid frames received). "
                    "Is a flaplab device on this port, and running?"
                )
            if now >= next_try:
                self._write(get_info)
                tries += 1
                next_try = now + opt.hello_retry_s
            self._read_once(min(next_try, deadline) - now)
            self._check_foreign()
            for i, m in enumerate(self._queue):
                if isinstance(m, P.Hello):
                    hello = m
                    del self._queue[i]
                    break
            if self._reply is not None and self._pending == seq:
                hello = self._reply
        self._pending, self._reply = None, None
        self._check_hello(hello)
        self._handshaken = True
        self.info = self.request(P.GetInfo())
        self._check_hello(self.info)
        if opt.read_config:
            config = self.request(P.GetConfig())
            assert isinstance(config, P.Config)  # request() checks the reply's type
            self.config = config
        return self.info

    def close(self) -> None:
        try:
            self.port.close()
        except Exception:  # noqa: BLE001 - closing a dead port must not mask the real error
            pass

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ requests
    def request(
        self, msg: P.Message, timeout_s: float | None = None, retries: int | None = None
    ) -> P.Message:
        if msg.SENDER != "host":
            raise LinkError(f"{msg.NAME} is not a host command")
        timeout = self.options.reply_timeout_s if timeout_s is None else timeout_s
        if self._handshaken:
            # Retries double as keepalives: a try never waits longer than the keepalive period,
            # so lost frames cannot leave the device without a valid frame past its watchdog.
            timeout = min(timeout, self.retry_s)
        tries = 1 + (self.options.retries if retries is None else retries)
        frame = self._next_frame(msg)
        seq = self._seq_of_last
        self._pending, self._reply = seq, None
        try:
            for attempt in range(tries):
                if attempt:
                    self.counters.retries += 1
                self._write(frame)
                deadline = self.clock() + timeout
                while self._reply is None:
                    now = self.clock()
                    if now >= deadline:
                        break
                    self._read_once(deadline - now)
                if self._reply is not None:
                    break
            reply = self._reply
        finally:
            self._pending, self._reply = None, None
        if reply is None:
            self.counters.timeouts += 1
            raise LinkTimeout(
                f"{msg.NAME} (seq {seq}) got no reply from {self.name} after "
                f"{tries} tries of {timeout:g} s"
            )
        if isinstance(reply, P.Nack):
            self.counters.nacks += 1
            raise NackError(msg, reply, self.name)
        if msg.REPLY is not None and not isinstance(reply, msg.REPLY):
            raise LinkError(
                f"{msg.NAME} was answered with {reply.NAME} by {self.name}, "
                f"expected {msg.REPLY.NAME}"
            )
        if isinstance(msg, P.SetConfig):
            self._watchdog_ms = msg.watchdog_ms
            self._watchdog_keepalive_s = None
        return reply

    # ------------------------------------------------------------------ unsolicited messages
    def wait_for(
        self,
        *types: type[P.Message],
        timeout_s: float,
        where: Callable[[P.Message], bool] | None = None,
    ) -> P.Message:
        """The first queued unsolicited message of `types` (any, if none given) accepted by
        `where`; reads (with keepalive) up to timeout_s for it, else LinkTimeout."""
        deadline = self.clock() + timeout_s
        queue = self._queue
        seen = 0  # messages already looked at: only what arrived since is looked at again
        dropped = self.counters.unsolicited_overflow
        while True:
            # an overflow drops the oldest (self._frame), shifting what was already looked at
            seen = max(0, seen - (self.counters.unsolicited_overflow - dropped))
            dropped = self.counters.unsolicited_overflow
            for i in range(seen, len(queue)):
                m = queue[i]
                if (not types or isinstance(m, types)) and (where is None or where(m)):
                    del queue[i]
                    return m
            seen = len(queue)
            now = self.clock()
            if now >= deadline:
                names = ", ".join(t.NAME for t in types) or "any message"
                self.counters.timeouts += 1
                raise LinkTimeout(f"no {names} from {self.name} within {timeout_s:g} s")
            pinged = self._keepalive()
            if pinged and self._read_available():
                # the PONG was there at once (an in-process port): the wait goes on from here,
                # after a look at anything else that came with it
                if len(queue) != seen or self.counters.unsolicited_overflow != dropped:
                    continue
                now = self.clock()
            self._read_once(min(deadline, self._keepalive_due()) - now, waiting_read=pinged)

    def pump(self, duration_s: float) -> None:
        """Read (with keepalive) for duration_s on the link's clock."""
        deadline = self.clock() + duration_s
        while (now := self.clock()) < deadline:
            pinged = self._keepalive()
            if pinged and self._read_available():  # its PONG, there at once
                now = self.clock()
            self._read_once(min(deadline, self._keepalive_due()) - now, waiting_read=pinged)

    def drain(self) -> list[P.Message]:
        """Read what has arrived, then return and clear the queued unsolicited messages."""
        self._read_available()
        out = list(self._queue)
        self._queue.clear()
        return out

    def send_ping(self) -> None:
        """A keepalive PING now (its PONG is consumed by the link)."""
        seq = self._seq
        self._keepalive_seqs.add(seq)
        if len(self._keepalive_seqs) > 256:
            self._keepalive_seqs.clear()
        self._ka_answered = False
        # the frame of P.Ping(token=...) without making the message (every keepalive does this)
        self._seq = (seq + 1) & 0xFFFF
        self._seq_of_last = seq
        token = self.counters.keepalives & 0xFFFFFFFF
        self._write(_encode_frame(_PING_TYPE, seq, _PING_PAYLOAD(token)))
        self.counters.keepalives += 1

    # ------------------------------------------------------------------ internals
    @property
    def config(self) -> P.Config | None:
        """The device's CONFIG as the link last learnt it (at open; a session sets it anew)."""
        return self._config

    @config.setter
    def config(self, value: P.Config | None) -> None:
        self._config = value
        self._watchdog_keepalive_s = None

    @property
    def keepalive_s(self) -> float:
        """The longest gap between two frames to the device while the link waits: watchdog_ms / 8
        (/ 2 over a lossless port), or LinkOptions.keepalive_s."""
        if self.options.keepalive_s is not None:
            return self.options.keepalive_s
        return self._watchdog_keepalive()

    def _watchdog_keepalive(self) -> float:
        ka = self._watchdog_keepalive_s
        if ka is None:  # worked out again after the watchdog_ms it comes from changed
            per = KEEPALIVES_PER_WATCHDOG_LOSSLESS if self.lossless else KEEPALIVES_PER_WATCHDOG
            ka = self._watchdog_keepalive_s = self._watchdog_s() / per
        return ka

    @property
    def retry_s(self) -> float:
        """The longest wait of one try of a request after the handshake: watchdog_ms / 8 (or
        LinkOptions.keepalive_s), so 16 tries span two watchdog periods, lossless port or not."""
        if self.options.keepalive_s is not None:
            return self.options.keepalive_s
        return self._watchdog_s() / KEEPALIVES_PER_WATCHDOG

    def _watchdog_s(self) -> float:
        wd = self._watchdog_ms
        if wd is None and self.config is not None:
            wd = self.config.watchdog_ms
        return (wd or 1000) / 1000.0

    def _keepalive_due(self) -> float:
        if self.device_faster and self._ka_answered:
            return self._last_tx + _FAST_KEEPALIVE_S
        ka = self.options.keepalive_s
        if ka is None:
            ka = self._watchdog_keepalive_s or self._watchdog_keepalive()
        return self._last_tx + ka

    def _pong(self, msg: P.Pong, duplicate: bool) -> None:
        """A keepalive's PONG: does the device's clock run faster than ours (SPEC §8.1)?"""
        self._ka_answered = True
        if duplicate:  # a re-sent PONG: its uptime is of the first try's time
            return
        now = self.clock()
        if self._ka_sample is not None:
            t0, up0 = self._ka_sample
            dev_s = ((int(msg.uptime_ms) - up0) & 0xFFFFFFFF) / 1000.0
            link_s = now - t0
            if dev_s + link_s >= 0.05:  # judged over at least 50 ms of either clock
                self.device_faster = dev_s > 1.5 * link_s + 0.005
                self._ka_sample = (now, int(msg.uptime_ms))
        else:
            self._ka_sample = (now, int(msg.uptime_ms))

    def _keepalive(self) -> bool:
        """A PING if one is due; whether it was sent."""
        if self._handshaken and self.clock() >= self._keepalive_due():
            self.send_ping()
            return True
        return False

    def _next_frame(self, msg: P.Message) -> bytes:
        seq = self._seq
        self._seq = (self._seq + 1) & 0xFFFF
        self._seq_of_last = seq
        return P.encode(msg, seq)

    def _write(self, data: bytes) -> None:
        try:
            self.port.write(data)
            if self._flush is not None:
                self._flush()
        except Exception as exc:  # noqa: BLE001 - any transport failure is a link error
            raise LinkError(f"write to {self.name} failed: {exc}") from None
        if data != b"\x00":
            self.counters.tx_frames += 1
        self._last_tx = self.clock()

    def _read_once(self, wait_s: float, waiting_read: bool = False) -> None:
        """What is waiting, or else one blocking read of at most wait_s (capped at
        read_slice_s) and then whatever else is waiting. waiting_read: what was waiting has just
        been read (a read returns at once anyway if more came since)."""
        if not waiting_read and self._read_available():  # a reply there: returned at once
            return
        port = self.port
        opt = self.options
        wait = 0.0 if wait_s <= 0 else max(opt.min_read_s, min(wait_s, self._read_slice_s))
        read_some = self._read_some
        if read_some is not None:
            try:
                data = read_some(wait)
            except Exception as exc:  # noqa: BLE001
                raise LinkError(f"read from {self.name} failed: {exc}") from None
            if data:
                self._feed(data)
            return
        try:
            if wait != self._port_timeout:  # pyserial reconfigures the tty on every set
                port.timeout = wait
                self._port_timeout = wait
            data = port.read(1)
            if data:
                n = getattr(port, "in_waiting", 0)
                if n:
                    data += port.read(n)
        except Exception as exc:  # noqa: BLE001
            raise LinkError(f"read from {self.name} failed: {exc}") from None
        if data:
            self._feed(data)

    def _read_available(self) -> bool:
        """Read (without waiting) what has arrived; whether there was anything."""
        try:
            if self._read_some is not None:
                data = self._read_some(0.0)
            else:
                n = getattr(self.port, "in_waiting", 0)
                data = self.port.read(n) if n else b""
        except Exception as exc:  # noqa: BLE001
            raise LinkError(f"read from {self.name} failed: {exc}") from None
        if data:
            self._feed(data)
            return True
        return False

    def _feed(self, data: bytes) -> None:
        c = self.counters
        c.rx_bytes += len(data)
        raws = self._decoder.raw_frames(data)
        if len(raws) > 1 and self._feed_unsolicited(raws):
            return
        plain_types = _PLAIN_DEVICE
        queue = self._queue
        room = self.options.max_queued
        for raw in raws:
            if not isinstance(raw, bytes):
                self._after_error = True
                if raw is P.FrameStatus.CRC_ERROR:
                    c.crc_errors += 1
                else:
                    c.framing_errors += 1
                continue
            c.rx_frames += 1
            if self._after_error:
                c.resyncs += 1
                self._after_error = False
            plain = plain_types.get(raw[1])
            if plain is not None and raw[0] == _VERSION and len(raw) == plain[0]:
                # a device message of plain scalars (TELEMETRY, PONG, ACK, CONFIG): decoded from
                # the frame's bytes; decode_message's checks are the three above (a type the
                # device sends, the version, the exact length)
                msg = plain[2](plain[1](raw, HEADER_BYTES))
                seq = raw[2] | raw[3] << 8
                last = self._last_rx_seq
                if (
                    plain[3]
                    and last is not None
                    and seq == (last + 1) & 0xFFFF
                    and len(queue) < room
                ):
                    # unsolicited (TELEMETRY) with the next seq: queued, as _message would
                    self._last_rx_seq = seq
                    queue.append(msg)
                else:
                    self._message(msg, seq, False)
            else:
                self._frame(P.frame_of(raw))

    def _feed_unsolicited(self, raws: list) -> bool:
        """A read's frames when they are all good frames of one unsolicited message of plain
        scalars (TELEMETRY) of this version, with the device seqs that follow the last one
        received and room for them all in the queue: decoded and queued together, exactly as
        _feed's loop does one by one (else nothing is done and False returned)."""
        first = raws[0]
        if type(first) is not bytes or first[0] != _VERSION:
            return False
        batch = _PLAIN_UNSOLICITED.get(first[1])
        last = self._last_rx_seq
        n = len(raws)
        queue = self._queue
        if batch is None or last is None or len(queue) + n > self.options.max_queued:
            return False
        size = batch[0]
        try:  # a refused frame among them is a FrameStatus: no len(), no join
            if set(map(len, raws)) != {size}:
                return False
            joined = b"".join(raws)
        except TypeError:
            return False
        # every frame's version and type byte, and the seqs in order from last + 1 (no wrap)
        if joined[0::size] != first[0:1] * n or joined[1::size] != first[1:2] * n:
            return False
        start = last + 1
        if start + n > 0x10000:
            return False
        values = list(batch[1](joined))
        if list(map(_seq_of, values)) != list(range(start, start + n)):
            return False
        c = self.counters
        c.rx_frames += n
        if self._after_error:
            c.resyncs += 1
            self._after_error = False
        self._last_rx_seq = start + n - 1
        queue.extend(map(batch[2], values))
        return True

    def _frame(self, frame: P.Frame) -> None:
        c = self.counters
        if frame.version != _VERSION:
            c.rejected += 1
            if self._foreign is None:
                self._foreign = (frame.version, frame.type, frame.payload)
            return
        try:
            msg = _decode_message(frame, "device")
        except P.MessageError:
            c.rejected += 1
            return
        self._message(msg, frame.seq, type(msg) is _Hello and msg.re_seq == _UNSOLICITED)

    def _message(self, msg: P.Message, seq: int, reboot: bool) -> None:
        """A valid device message with header seq: a reply, a keepalive's PONG, or queued."""
        c = self.counters
        last = self._last_rx_seq
        if not reboot and last is not None and seq == (last + 1) & 0xFFFF:  # the common case
            self._last_rx_seq = seq
        elif not self._accept_seq(seq, reboot):
            return
        re_seq = msg.__dict__.get("re_seq", _UNSOLICITED)
        if re_seq != _UNSOLICITED:
            duplicate = is_duplicate_reply(msg)
            if duplicate:
                c.duplicate_replies += 1
            if self._pending == re_seq and self._reply is None:
                self._reply = msg
            elif re_seq in self._keepalive_seqs and type(msg) is _Pong:
                self._keepalive_seqs.discard(re_seq)
                self._pong(msg, duplicate)
            else:
                c.stale_replies += 1
            return
        if reboot and self._handshaken:
            c.reboots += 1
            self._check_hello(msg)
        if type(msg) is _Fault and int(msg.new_faults) == int(msg.faults):
            self.fault_seen_at = self.clock()
        queue = self._queue
        if len(queue) >= self.options.max_queued:
            queue.popleft()
            c.unsolicited_overflow += 1
        queue.append(msg)

    def _accept_seq(self, seq: int, reboot: bool) -> bool:
        last = self._last_rx_seq
        if not reboot and last is not None and seq == (last + 1) & 0xFFFF:  # the common case
            self._last_rx_seq = seq
            return True
        if last is None or reboot:
            self._last_rx_seq = seq
            return True
        diff = (seq - last) & 0xFFFF
        if diff == 0 or diff >= 0x10000 - _DUPLICATE_WINDOW:
            self.counters.duplicates += 1
            return False
        if diff < 0x8000:
            self.counters.dropped += diff - 1
        else:
            self.counters.seq_resets += 1
        self._last_rx_seq = seq
        return True

    def _check_foreign(self) -> None:
        if self._foreign is None:
            return
        version, type_, payload = self._foreign
        theirs = f"protocol version {version}"
        # HELLO keeps its first 12 bytes in every version (SPEC §10): version and schema hash.
        if type_ == P.Hello.TYPE and len(payload) >= 12:
            theirs += f" with schema hash 0x{int.from_bytes(payload[8:12], 'little'):08x}"
        raise DeviceMismatch(
            f"the device on {self.name} speaks {theirs}; this host speaks protocol version "
            f"{P.PROTOCOL_VERSION} with schema hash 0x{P.SCHEMA_HASH:08x}. Flash matching "
            "firmware (make flash) or use the flaplab that matches it."
        )

    def _check_hello(self, hello: P.Message) -> None:
        if not isinstance(hello, P.Hello):
            raise LinkError(f"{self.name} answered the handshake with {hello.NAME}, not HELLO")
        if hello.protocol_version != P.PROTOCOL_VERSION or hello.schema_hash != P.SCHEMA_HASH:
            raise DeviceMismatch(
                f"the device on {self.name} speaks protocol version {hello.protocol_version} "
                f"with schema hash 0x{hello.schema_hash:08x}; this host speaks protocol version "
                f"{P.PROTOCOL_VERSION} with schema hash 0x{P.SCHEMA_HASH:08x}. Flash matching "
                "firmware (make flash) or use the flaplab that matches it."
            )


def is_duplicate_reply(msg: P.Message) -> bool:
    """The reply is the device's cached reply to an earlier try of the same frame, re-sent
    (SPEC 5: flags bit0; HELLO's bit1, DIAG's bit2): its values are of that first try."""
    bit = 0x02 if isinstance(msg, P.Hello) else 0x04 if isinstance(msg, P.Diag) else 0x01
    return bool(int(getattr(msg, "flags", 0)) & bit) and not isinstance(msg, P.Nack)


def open_link(url: str, **kw) -> Link:
    """Shorthand for Link.open(url, LinkOptions(**kw))."""
    return Link.open(url, LinkOptions(**kw))


__all__ = [
    "DeviceMismatch",
    "HelloTimeout",
    "Link",
    "LinkCounters",
    "LinkError",
    "LinkOptions",
    "LinkTimeout",
    "NackError",
    "is_duplicate_reply",
    "open_link",
]
