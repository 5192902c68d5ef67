"""Frames: COBS(header ‖ payload ‖ CRC-32) ‖ 0x00 (protocol/SPEC.md "Framing").

The same behaviour as the C++ FrameDecoder (firmware/lib/flaplab_core/src/protocol/frame.h),
proven on the shared vectors and by differential fuzzing: the same status for every delimited
frame, in the same order.
"""

from __future__ import annotations

import enum
import struct
import zlib
from dataclasses import dataclass
from typing import NamedTuple

from cobs import cobs as _cobs

from .errors import FrameError
from .schema import CRC_BYTES, HEADER_BYTES

_cobs_decode = _cobs.decode
_cobs_encode = _cobs.encode
_CobsDecodeError = _cobs.DecodeError
_crc32 = zlib.crc32

_HEADER = struct.Struct("<BBH")
_CRC = struct.Struct("<I")

CRC32_CHECK_VALUE = 0xCBF43926  # crc32(b"123456789")
CRC_RESIDUE = 0x2144DF1C  # crc32(data + crc32(data) as 4 little-endian bytes), for any data
MIN_FRAME_BYTES = HEADER_BYTES + CRC_BYTES


def crc32(data: bytes, crc: int = 0) -> int:
    """CRC-32/ISO-HDLC (zlib's crc32), continuing from crc."""
    return zlib.crc32(data, crc) & 0xFFFFFFFF


def cobs_encode(data: bytes) -> bytes:
    return _cobs.encode(bytes(data))


def cobs_decode(data: bytes) -> bytes:
    """Decode one COBS-encoded frame (no delimiter); raises FrameError(COBS_ERROR)."""
    try:
        return _cobs.decode(bytes(data))
    except _cobs.DecodeError as exc:
        raise FrameError(FrameStatus.COBS_ERROR, str(exc)) from None


class FrameStatus(enum.IntEnum):
    """Result of one delimited frame; the names and order of the C++ DecodeStatus."""

    NEED_MORE = 0
    FRAME_READY = 1
    COBS_ERROR = 2  # the last COBS block runs past the delimiter
    LENGTH_ERROR = 3  # decodes to fewer than 8 bytes (header + CRC)
    CRC_ERROR = 4
    OVERFLOW_ERROR = 5  # more than max_encoded_bytes before the delimiter


class Frame(NamedTuple):
    """One valid frame: header fields and payload (an immutable tuple, cheap to make)."""

    version: int
    type: int
    seq: int
    payload: bytes


class FrameEvent(NamedTuple):
    status: FrameStatus
    frame: Frame | None = None  # set for FRAME_READY


@dataclass
class DecoderCounters:
    frames: int = 0
    cobs_errors: int = 0
    length_errors: int = 0
    crc_errors: int = 0
    overflows: int = 0

    @property
    def framing_errors(self) -> int:
        return self.cobs_errors + self.length_errors + self.overflows


class Framer:
    """Frame limits for one max_payload: encode and decode single frames."""

    def __init__(self, max_payload: int, version: int):
        self.max_payload = max_payload
        self.version = version
        self.max_frame_bytes = HEADER_BYTES + max_payload + CRC_BYTES
        self.max_encoded_bytes = self.max_frame_bytes + self.max_frame_bytes // 254 + 1
        self.max_wire_bytes = self.max_encoded_bytes + 1

    def encode_frame(
        self, type_: int, seq: int, payload: bytes, version: int | None = None
    ) -> bytes:
        """Wire bytes of one frame, delimiter included."""
        if len(payload) > self.max_payload:
            raise ValueError(f"payload of {len(payload)} bytes > max_payload {self.max_payload}")
        v = self.version if version is None else version
        body = _HEADER.pack(v, type_, seq & 0xFFFF) + bytes(payload)
        return _cobs_encode(body + _CRC.pack(_crc32(body))) + b"\x00"  # crc32: unsigned

    def decode_frame(self, encoded: bytes) -> Frame:
        """Decode one frame's encoded bytes (between delimiters); raises FrameError."""
        got = self.decode_raw(encoded)
        if isinstance(got, Frame):
            return got
        raise FrameError(got, _ERROR_DETAIL[got])

    def decode_raw(self, encoded: bytes) -> Frame | FrameStatus:
        """The frame of one frame's encoded bytes (between delimiters), or the FrameStatus that
        refuses them (check_raw). It runs once per received frame, so it returns its verdict
        instead of raising."""
        raw = self.check_raw(encoded)
        return frame_of(raw) if isinstance(raw, bytes) else raw

    def check_raw(self, encoded: bytes) -> bytes | FrameStatus:
        """The decoded frame (header ‖ payload ‖ CRC) of one frame's encoded bytes (between
        delimiters), or the FrameStatus that refuses them, checked in this order: overflow, COBS,
        length, CRC. The one check of a frame (decode_frame, decode_raw and FrameDecoder use it).
        The CRC check runs over the whole frame: the CRC-32 of data followed by its own CRC
        (little-endian) is always CRC_RESIDUE, and of data followed by any other 4 bytes never."""
        if len(encoded) > self.max_encoded_bytes:
            return FrameStatus.OVERFLOW_ERROR
        try:
            raw = _cobs_decode(encoded)
        except _CobsDecodeError:
            return FrameStatus.COBS_ERROR
        if len(raw) < MIN_FRAME_BYTES:
            return FrameStatus.LENGTH_ERROR
        if _crc32(raw) != CRC_RESIDUE:
            return FrameStatus.CRC_ERROR
        return raw


def frame_of(raw: bytes) -> Frame:
    """The Frame of a checked decoded frame (Framer.check_raw's bytes)."""
    return Frame(raw[0], raw[1], raw[2] | raw[3] << 8, raw[HEADER_BYTES:-CRC_BYTES])


_ERROR_DETAIL = {
    FrameStatus.OVERFLOW_ERROR: "more encoded bytes than the largest frame",
    FrameStatus.COBS_ERROR: "the last COBS block runs past the delimiter",
    FrameStatus.LENGTH_ERROR: "fewer than 8 bytes after COBS",
    FrameStatus.CRC_ERROR: "CRC mismatch",
}


class FrameDecoder:
    """Streaming decoder: feed() any chunk of received bytes, get the events of every frame
    completed by a delimiter in it. Holds at most max_encoded_bytes of an unfinished frame; an
    empty frame (0x00 after 0x00) is ignored; after any error it is in sync at the next 0x00."""

    def __init__(self, framer: Framer):
        self._framer = framer
        self._partial = bytearray()
        self._overflow = False
        self.counters = DecoderCounters()

    def reset(self) -> None:
        """Drop a partially received frame (counters are kept)."""
        self._partial.clear()
        self._overflow = False

    @property
    def in_frame(self) -> bool:
        return bool(self._partial) or self._overflow

    def feed(self, data: bytes) -> list[FrameEvent]:
        """The event of every frame completed by a delimiter in data, in order."""
        return [
            _EVENTS[got] if isinstance(got, FrameStatus) else FrameEvent(_READY, frame_of(got))
            for got in self.raw_frames(data)
        ]

    def raw_frames(self, data: bytes) -> list[bytes | FrameStatus]:
        """feed() before the Frame is made: each delimited frame's checked decoded bytes
        (header ‖ payload ‖ CRC, Framer.check_raw), or the FrameStatus that refused it, in order
        (the receiver's hot path: flaplab.link decodes a message straight from these bytes)."""
        if not isinstance(data, (bytes, bytearray)):
            data = bytes(data)
        limit = self._framer.max_encoded_bytes
        chunks = data.split(b"\x00")  # one C call: every delimited chunk, then the unfinished tail
        tail = chunks.pop()
        out: list[bytes | FrameStatus] = []
        if chunks and (self._partial or self._overflow):
            first = chunks[0]
            if self._overflow or len(self._partial) + len(first) > limit:
                chunks[0] = b""
                self.counters.overflows += 1
                out.append(FrameStatus.OVERFLOW_ERROR)
            else:
                chunks[0] = bytes(self._partial) + first
            self.reset()
        if len(chunks) > 1 and not out and b"" not in chunks and max(map(len, chunks)) <= limit:
            # the common case, every frame good: check_raw's checks, each run over all frames at
            # once by a C loop; on any refusal the frames are checked one by one below instead
            try:
                raws = list(map(_cobs_decode, chunks))
            except _CobsDecodeError:
                raws = []
            if (
                raws
                and min(map(len, raws)) >= MIN_FRAME_BYTES
                and list(map(_crc32, raws)).count(CRC_RESIDUE) == len(raws)
            ):
                self.counters.frames += len(raws)
                out.extend(raws)
                chunks = []
        check = self._framer.check_raw
        good = 0
        for chunk in chunks:
            if chunk:
                got = check(chunk)
                if isinstance(got, bytes):
                    good += 1
                else:
                    self._refused(got)
                out.append(got)
        self.counters.frames += good
        if tail and not self._overflow:
            self._partial += tail
            if len(self._partial) > limit:
                self._overflow = True
                self._partial.clear()
        return out

    def _refused(self, status: FrameStatus) -> None:
        """Count a refused frame."""
        c = self.counters
        if status is FrameStatus.COBS_ERROR:
            c.cobs_errors += 1
        elif status is FrameStatus.LENGTH_ERROR:
            c.length_errors += 1
        elif status is FrameStatus.CRC_ERROR:
            c.crc_errors += 1
        else:
            c.overflows += 1


_READY = FrameStatus.FRAME_READY
_EVENTS: dict[FrameStatus, FrameEvent] = {
    s: FrameEvent(s) for s in FrameStatus if s is not FrameStatus.FRAME_READY
}
