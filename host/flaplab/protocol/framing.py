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

_HEADER = struct.Struct("<BBH")
_CRC = struct.Struct("<I")

CRC32_CHECK_VALUE = 0xCBF43926  # crc32(b"123456789")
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


@dataclass(frozen=True)
class Frame:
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
        return _cobs.encode(body + _CRC.pack(crc32(body))) + b"\x00"

    def decode_frame(self, encoded: bytes) -> Frame:
        """Decode one frame's encoded bytes (between delimiters); raises FrameError."""
        if len(encoded) > self.max_encoded_bytes:
            raise FrameError(FrameStatus.OVERFLOW_ERROR, f"{len(encoded)} encoded bytes")
        raw = cobs_decode(encoded)
        if len(raw) < MIN_FRAME_BYTES:
            raise FrameError(FrameStatus.LENGTH_ERROR, f"{len(raw)} bytes after COBS")
        body = raw[:-CRC_BYTES]
        if crc32(body) != _CRC.unpack_from(raw, len(body))[0]:
            raise FrameError(FrameStatus.CRC_ERROR, "CRC mismatch")
        version, type_, seq = _HEADER.unpack_from(body)
        return Frame(version, type_, seq, body[HEADER_BYTES:])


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
        if not isinstance(data, (bytes, bytearray)):
            data = bytes(data)
        events: list[FrameEvent] = []
        limit = self._framer.max_encoded_bytes
        start, n = 0, len(data)
        while start <= n:
            end = data.find(b"\x00", start)
            if end < 0:
                if not self._overflow:
                    self._partial += data[start:]
                    if len(self._partial) > limit:
                        self._overflow = True
                        self._partial.clear()
                break
            if self._partial or self._overflow:
                self._partial += data[start:end]
                chunk = bytes(self._partial)
                overflow = self._overflow or len(chunk) > limit
                self.reset()
            else:
                chunk = data[start:end]
                overflow = len(chunk) > limit
            start = end + 1
            if overflow:
                self.counters.overflows += 1
                events.append(FrameEvent(FrameStatus.OVERFLOW_ERROR))
            elif chunk:
                events.append(self._one(chunk))
        return events

    def _one(self, chunk: bytes) -> FrameEvent:
        try:
            frame = self._framer.decode_frame(chunk)
        except FrameError as exc:
            c = self.counters
            if exc.status is FrameStatus.COBS_ERROR:
                c.cobs_errors += 1
            elif exc.status is FrameStatus.LENGTH_ERROR:
                c.length_errors += 1
            else:
                c.crc_errors += 1
            return FrameEvent(exc.status)
        self.counters.frames += 1
        return FrameEvent(FrameStatus.FRAME_READY, frame)
