"""flaplab.protocol: the Python codec of the wire protocol (protocol/SPEC.md).

Built at import from protocol/messages.toml (found through flaplab.paths.repo_root()):

    from flaplab import protocol as P
    P.PROTOCOL_VERSION, P.SCHEMA_HASH, P.MAX_PAYLOAD, P.MAX_HARMONICS, ...   constants
    P.State, P.FaultBit, P.NackCode, P.DeviceKind, P.ResultStatus, P.CalibResult, P.LogLevel
    P.Hello, P.Ack, P.Nack, P.LoadTrajectory, ...   one frozen dataclass per message (codec.py)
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
SCHEMA_HASH is computed by flaplab.protocol.schema, the code protocol/gen_cpp.py uses for the
C++ header, so both codecs agree by construction (tests check the committed header too).
"""

from __future__ import annotations

from .codec import Message, build_enums, build_messages, is_finite_message, to_f32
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
)
from .framing import FrameDecoder as _FrameDecoder
from .schema import Schema, SchemaError, canonical_text, load_schema

SCHEMA: Schema = load_schema()
SCHEMA_HASH: int = SCHEMA.hash
PROTOCOL_VERSION: int = SCHEMA.version
MAX_PAYLOAD: int = SCHEMA.max_payload
FRAMER = Framer(MAX_PAYLOAD, PROTOCOL_VERSION)
MAX_WIRE_BYTES: int = FRAMER.max_wire_bytes
MAX_ENCODED_BYTES: int = FRAMER.max_encoded_bytes

ENUMS = build_enums(SCHEMA)
MESSAGES: dict[str, type[Message]] = build_messages(SCHEMA, ENUMS)
MESSAGE_TYPES: dict[int, type[Message]] = {c.TYPE: c for c in MESSAGES.values()}

globals().update(SCHEMA.constants)
globals().update({cls.__name__: cls for cls in ENUMS.values()})
globals().update({cls.__name__: cls for cls in MESSAGES.values()})
State = ENUMS["state"]
FaultBit = ENUMS["fault_bit"]
NackCode = ENUMS["nack_code"]
DeviceKind = ENUMS["device_kind"]
ResultStatus = ENUMS["result_status"]
CalibResult = ENUMS["calib_result"]
LogLevel = ENUMS["log_level"]
RE_SEQ_UNSOLICITED: int = SCHEMA.constants["RE_SEQ_UNSOLICITED"]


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
    "MAX_PAYLOAD",
    "MAX_WIRE_BYTES",
    "MESSAGES",
    "MESSAGE_TYPES",
    "Message",
    "MessageError",
    "PROTOCOL_VERSION",
    "ProtocolError",
    "RE_SEQ_UNSOLICITED",
    "SCHEMA",
    "SCHEMA_HASH",
    "Schema",
    "SchemaError",
    "canonical_text",
    "check_message",
    "cobs_decode",
    "cobs_encode",
    "crc32",
    "decode_frame",
    "decode_message",
    "encode",
    "encode_frame",
    "is_finite_message",
    "load_schema",
    "to_f32",
    "State",
    "FaultBit",
    "NackCode",
    "DeviceKind",
    "ResultStatus",
    "CalibResult",
    "LogLevel",
    *[c.__name__ for c in MESSAGES.values()],
]
