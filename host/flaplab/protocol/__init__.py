"""flaplab.protocol: the Python codec of the wire protocol (protocol/SPEC.md).

The names come from the generated flaplab.protocol.messages (protocol/gen_py.py), bound at
import to protocol/messages.toml (flaplab.protocol.schema.default_path()):

    from flaplab import protocol as P
    P.PROTOCOL_VERSION, P.SCHEMA_HASH, P.MAX_PAYLOAD, P.MAX_HARMONICS, ...   constants
    P.RECORDED_PERIODS_MAX, ...                    the [limits] the device enforces
    P.State, P.FaultBit, P.NackCode, P.DeviceKind, P.ResultStatus, P.CalibResult, P.LogLevel
                                                   WireEnum: compare members, str() is the name
    P.MOVING_STATES                                frozenset of State members
    P.Hello, P.Ack, P.Nack, P.LoadTrajectory, ...   one frozen dataclass per message
    P.MESSAGES["HELLO"], P.MESSAGE_TYPES[0x01]     the classes by name and by wire id

    wire = P.encode(P.Ping(token=7), seq=3)        one frame: COBS(header‖payload‖crc) ‖ 0x00
    dec = P.FrameDecoder()
    for ev in dec.feed(received_bytes):            ev.status: FrameStatus; ev.frame: Frame
        if ev.status is P.FrameStatus.FRAME_READY:
            msg = P.decode_message(ev.frame, sender="device")   # MessageError(code) if invalid
    dec.counters                                   frames, cobs_errors, length_errors, crc_errors,
                                                   overflows

Errors (all FlaplabError): ProtocolError > EncodeError (bad field value), FrameError (.status),
MessageError (.code: NackCode BAD_VERSION / UNKNOWN_TYPE / BAD_LENGTH, .frame).
SCHEMA_HASH is computed by flaplab.protocol.schema, the code protocol/gen_cpp.py and gen_py.py use
for the C++ header and messages.py, so both codecs agree by construction (make test checks that
the committed files are current; importing refuses a messages.py that does not match).
"""

from __future__ import annotations

from . import messages as _messages
from .codec import Message, WireEnum, bind_messages, is_finite_message, to_f32
from .errors import EncodeError, FrameError, MessageError, ProtocolError
from .framing import (
    CRC32_CHECK_VALUE,
    DecoderCounters,
    Frame,
    FrameEvent,
    Framer,
    FrameStatus,
    cobs_decode,
    cobs_encode,
    crc32,
    frame_of,
)
from .framing import FrameDecoder as _FrameDecoder
from .messages import *  # noqa: F403  (the generated constants, enums and message classes)
from .messages import MESSAGE_CLASSES, PROTOCOL_VERSION, NackCode
from .schema import Schema, SchemaError, canonical_text, load_schema

SCHEMA: Schema = load_schema()
bind_messages(SCHEMA, _messages)  # SchemaError if messages.py is stale
FRAMER = Framer(SCHEMA.max_payload, PROTOCOL_VERSION)
MAX_WIRE_BYTES: int = FRAMER.max_wire_bytes
MAX_ENCODED_BYTES: int = FRAMER.max_encoded_bytes

MESSAGES: dict[str, type[Message]] = {c.NAME: c for c in MESSAGE_CLASSES}
MESSAGE_TYPES: dict[int, type[Message]] = {c.TYPE: c for c in MESSAGE_CLASSES}


class FrameDecoder(_FrameDecoder):
    __doc__ = _FrameDecoder.__doc__

    def __init__(self) -> None:
        super().__init__(FRAMER)


def encode_frame(type_: int, seq: int, payload: bytes, version: int = PROTOCOL_VERSION) -> bytes:
    """Wire bytes of one frame (delimiter included)."""
    return FRAMER.encode_frame(type_, seq, payload, version)


def encode(msg: Message, seq: int, version: int = PROTOCOL_VERSION) -> bytes:
    """Wire bytes of msg as one frame with header seq (delimiter included)."""
    return FRAMER.encode_frame(msg.TYPE, seq, msg.payload(), version)


def decode_frame(encoded: bytes) -> Frame:
    """One frame from its encoded bytes (without the 0x00 delimiter); raises FrameError."""
    return FRAMER.decode_frame(encoded)


def check_message(frame: Frame, sender: str) -> NackCode | None:
    """The NackCode a receiver answers frame with (None: valid), checked in this order:
    version, type known and sent by `sender` ("device" or "host"), payload length."""
    if frame.version != PROTOCOL_VERSION:
        return NackCode.BAD_VERSION
    cls = MESSAGE_TYPES.get(frame.type)
    if cls is None or cls.SENDER != sender:
        return NackCode.UNKNOWN_TYPE
    if not cls.SPEC.length_ok(len(frame.payload)):
        return NackCode.BAD_LENGTH
    return None


def decode_message(frame: Frame, sender: str = "device") -> Message:
    """The message of a valid frame sent by `sender`; raises MessageError with the NackCode."""
    cls = MESSAGE_TYPES.get(frame.type)
    if (
        cls is not None
        and frame.version == PROTOCOL_VERSION
        and cls.SENDER == sender
        and cls._min_bytes <= len(frame.payload) <= cls._max_bytes
    ):  # check_message's checks, passed: the common case, without building its answer
        return cls.from_payload(frame.payload)
    code = check_message(frame, sender)
    if code is not None:
        cls = MESSAGE_TYPES.get(frame.type)
        what = cls.NAME if cls else f"type 0x{frame.type:02X}"
        detail = {
            NackCode.BAD_VERSION: f"protocol version {frame.version}, expected {PROTOCOL_VERSION}",
            NackCode.UNKNOWN_TYPE: f"{what} is not a message the {sender} sends",
            NackCode.BAD_LENGTH: f"{what} with a {len(frame.payload)}-byte payload",
        }[code]
        raise MessageError(code, frame, detail)
    return MESSAGE_TYPES[frame.type].from_payload(frame.payload)


__all__ = [
    "CRC32_CHECK_VALUE",
    "DecoderCounters",
    "EncodeError",
    "Frame",
    "FrameDecoder",
    "FrameError",
    "FrameEvent",
    "FrameStatus",
    "Framer",
    "MAX_ENCODED_BYTES",
    "MAX_WIRE_BYTES",
    "MESSAGES",
    "MESSAGE_TYPES",
    "Message",
    "MessageError",
    "ProtocolError",
    "SCHEMA",
    "Schema",
    "SchemaError",
    "WireEnum",
    "canonical_text",
    "check_message",
    "cobs_decode",
    "cobs_encode",
    "crc32",
    "decode_frame",
    "decode_message",
    "encode",
    "encode_frame",
    "frame_of",
    "is_finite_message",
    "load_schema",
    "to_f32",
    *_messages.__all__,
]
