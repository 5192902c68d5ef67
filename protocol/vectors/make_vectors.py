#!/usr/bin/env python3
"""Write protocol/vectors/vectors.json, the golden frames both codecs must pass.

    make_vectors.py            (re)write vectors.json
    make_vectors.py --check    exit 1 if vectors.json differs from what this script makes

Independent of both codecs: payloads are packed here with `struct` from the schema layout, CRCs
come from zlib, COBS from the `cobs` package, and the expected events from `reference_events`,
the decoding rules of SPEC.md written as plainly as possible. Hand-made invalid vectors assert
that they hit the rule they are named after.

Format (JSON): {"protocol_version", "schema_hash", "crc_check", "vectors": [vector...]}; a vector
is {"name", "doc", "sender" (who is expected to have sent the stream: "host" | "device"),
"wire" (hex of the byte stream), "events": [event...]}; an event is {"status"} for an error, or
{"status": "FRAME_READY", "version", "type", "seq", "payload" (hex), "check" (OK |
BAD_VERSION | UNKNOWN_TYPE | BAD_LENGTH)} plus, when check is OK, "message" (NAME) and
"fields" {name: value}: integers; f32 as a JSON number when finite, else "0x" + its 8 hex
bit digits; arrays as lists; bytes as hex strings. Empty frames (0x00 after 0x00) give no event.
"calibration" holds calibration table blobs (SPEC §7): "valid" (blob, steps_per_rev, direction,
points, chunks) and "invalid" ones with the validation rule they fail.
"""

from __future__ import annotations

import json
import math
import random
import struct
import sys
import zlib
from pathlib import Path

from cobs import cobs

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT / "protocol"))
from schema_module import schema  # noqa: E402  (the loader without the package's binding)

load_schema = schema.load_schema

OUT = HERE / "vectors.json"
SCHEMA = load_schema(ROOT / "protocol" / "messages.toml")
FMT = {"u8": "B", "i8": "b", "u16": "H", "i16": "h", "u32": "I", "i32": "i", "i64": "q", "f32": "f"}
MAX_ENCODED = (4 + SCHEMA.max_payload + 4) + (4 + SCHEMA.max_payload + 4) // 254 + 1


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def pack_payload(name: str, fields: dict) -> bytes:
    spec = SCHEMA.messages_by_name[name]
    out = b""
    for f in spec.fields:
        v = fields[f.name]
        if f.is_bytes:
            out += bytes.fromhex(v)
        elif f.is_array:
            out += struct.pack(f"<{f.count}f", *[_num(x) for x in v])
        else:
            out += struct.pack("<" + FMT[f.scalar], _num(v) if f.scalar == "f32" else v)
    return out


def _num(v):
    if isinstance(v, str):  # non-finite f32 bits
        return struct.unpack("<f", struct.pack("<I", int(v, 16)))[0]
    return v


def json_f32(x: float):
    if math.isfinite(x):
        return x
    return "0x{:08x}".format(struct.unpack("<I", struct.pack("<f", x))[0])


def unpack_fields(name: str, payload: bytes) -> dict:
    spec = SCHEMA.messages_by_name[name]
    out, off = {}, 0
    for f in spec.fields:
        if f.is_bytes:
            out[f.name] = payload[off:].hex()
            continue
        if f.is_array:
            vals = struct.unpack_from(f"<{f.count}f", payload, off)
            out[f.name] = [json_f32(x) for x in vals]
        else:
            (v,) = struct.unpack_from("<" + FMT[f.scalar], payload, off)
            out[f.name] = json_f32(v) if f.scalar == "f32" else v
        off += f.fixed_bytes
    return out


def raw_frame(
    type_: int, seq: int, payload: bytes, version: int = SCHEMA.version, crc_xor: int = 0
) -> bytes:
    body = struct.pack("<BBH", version, type_, seq) + payload
    return body + struct.pack("<I", (zlib.crc32(body) ^ crc_xor) & 0xFFFFFFFF)


def wire(type_: int, seq: int, payload: bytes, **kw) -> bytes:
    return cobs.encode(raw_frame(type_, seq, payload, **kw)) + b"\x00"


def msg_wire(name: str, seq: int, fields: dict, **kw) -> bytes:
    return wire(SCHEMA.messages_by_name[name].id, seq, pack_payload(name, fields), **kw)


def check(version: int, type_: int, payload: bytes, sender: str) -> str:
    if version != SCHEMA.version:
        return "BAD_VERSION"
    m = SCHEMA.messages_by_id.get(type_)
    if m is None or m.sender != sender:
        return "UNKNOWN_TYPE"
    if not m.length_ok(len(payload)):
        return "BAD_LENGTH"
    return "OK"


def reference_events(stream: bytes, sender: str) -> list[dict]:
    """SPEC.md's receive rules: split at 0x00; per non-empty frame, in order: more than
    MAX_ENCODED bytes -> OVERFLOW_ERROR; COBS invalid -> COBS_ERROR; fewer than 8 bytes ->
    LENGTH_ERROR; CRC -> CRC_ERROR; else FRAME_READY. Bytes after the last 0x00 are pending."""
    events = []
    for chunk in stream.split(b"\x00")[:-1]:
        if not chunk:
            continue
        if len(chunk) > MAX_ENCODED:
            events.append({"status": "OVERFLOW_ERROR"})
            continue
        try:
            raw = cobs.decode(chunk)
        except cobs.DecodeError:
            events.append({"status": "COBS_ERROR"})
            continue
        if len(raw) < 8:
            events.append({"status": "LENGTH_ERROR"})
            continue
        if zlib.crc32(raw[:-4]) != struct.unpack("<I", raw[-4:])[0]:
            events.append({"status": "CRC_ERROR"})
            continue
        version, type_, seq = struct.unpack_from("<BBH", raw)
        payload = raw[4:-4]
        ev = {
            "status": "FRAME_READY",
            "version": version,
            "type": type_,
            "seq": seq,
            "payload": payload.hex(),
            "check": check(version, type_, payload, sender),
        }
        if ev["check"] == "OK":
            name = SCHEMA.messages_by_id[type_].name
            ev["message"] = name
            ev["fields"] = unpack_fields(name, payload)
        events.append(ev)
    return events


def sample_fields(name: str, k: int) -> dict:
    """Distinct nonzero values in every field (k varies them between vectors)."""
    spec = SCHEMA.messages_by_name[name]
    out = {}
    for i, f in enumerate(spec.fields):
        j = i + k
        if f.is_bytes:
            out[f.name] = bytes((0x41 + (j + n) % 26) for n in range(min(3 + j, f.count))).hex()
        elif f.is_array:
            out[f.name] = [f32(0.0625 * (n + 1) * (-1) ** n) for n in range(f.count)]
        elif f.scalar == "f32":
            out[f.name] = f32(1.25 * j + 0.1)
        elif f.scalar.startswith("i"):
            out[f.name] = -(j * 1000 + 7) if f.scalar != "i8" else -j
        else:
            bits = {"u8": 8, "u16": 16, "u32": 32}[f.scalar]
            out[f.name] = (0x5A5A5A5A5A5A5A5A ^ (j * 0x01010101)) & ((1 << bits) - 1) or 1
    return out


REALISTIC = {
    "HELLO": dict(
        protocol_version=SCHEMA.version,
        device_kind=1,
        re_seq=0xFFFF,
        fw_major=0,
        fw_minor=1,
        fw_patch=0,
        harmonics_per_axis=8,
        schema_hash=SCHEMA.hash,
        loop_rate_hz=6500.0,
        freq_min_hz=f32(0.1),
        freq_max_hz=5.0,
        q1_hard_limit_rad=f32(math.pi),
        q2_hard_limit_rad=f32(math.pi / 2),
        effort_max_counts=115.0,
        max_payload=SCHEMA.max_payload,
        queue_capacity=2,
        flags=1,
    ),
    "LOAD_TRAJECTORY": dict(
        episode_id=17,
        frequency_hz=1.5,
        unrecorded_half_periods=1,
        recorded_periods=1,
        reserved=0,
        q1_coeffs_rad=[0.0, f32(0.7), 0.0, 0.0, f32(-0.1)] + [0.0] * 12,
        q2_coeffs_rad=[0.0, 0.0, f32(0.8)] + [0.0] * 14,
    ),
    "NACK": dict(re_seq=41, re_type=0x14, code=9, detail_index=-1, detail_value=f32(3.3)),
    "ACK": dict(re_seq=41, re_type=0x14, flags=1),
    "LOG": dict(level=2, text=b"watchdog: no frame for 500 ms".hex()),
}


def _flip(data: bytes, index: int, mask: int) -> bytes:
    b = bytearray(data)
    b[index] ^= mask
    return bytes(b)


def vectors() -> list[dict]:
    out: list[dict] = []

    def add(name, doc, stream, sender, expect_statuses=None):
        events = reference_events(stream, sender)
        if expect_statuses is not None:
            got = [
                e["status"] if e["status"] != "FRAME_READY" else "FRAME_READY:" + e["check"]
                for e in events
            ]
            assert got == expect_statuses, (name, got)
        out.append(
            {"name": name, "doc": doc, "sender": sender, "wire": stream.hex(), "events": events}
        )

    # --- one valid frame per message, sample values (and realistic ones where they help)
    for i, m in enumerate(SCHEMA.messages):
        fields = sample_fields(m.name, i)
        add(
            f"valid_{m.name.lower()}",
            f"{m.name} with a distinct value in every field",
            msg_wire(m.name, 0x0100 + i, fields),
            m.sender,
            ["FRAME_READY:OK"],
        )
    for name, fields in REALISTIC.items():
        m = SCHEMA.messages_by_name[name]
        add(
            f"valid_{name.lower()}_typical",
            f"{name} as a device/host would send it",
            msg_wire(name, 41, fields),
            m.sender,
            ["FRAME_READY:OK"],
        )
    traj0 = dict(
        REALISTIC["LOAD_TRAJECTORY"],
        q1_coeffs_rad=[0.0] * 17,
        q2_coeffs_rad=[0.0] * 17,
        frequency_hz=0.0,
        episode_id=0,
        unrecorded_half_periods=0,
        recorded_periods=0,
    )
    add(
        "valid_all_zero_payload",
        "148 zero payload bytes: COBS of many empty blocks",
        msg_wire("LOAD_TRAJECTORY", 0, traj0),
        "host",
        ["FRAME_READY:OK"],
    )
    nan_traj = dict(
        REALISTIC["LOAD_TRAJECTORY"],
        q1_coeffs_rad=["0x7fc00000"] + [0.0] * 16,
        frequency_hz="0x7f800000",
    )
    add(
        "valid_frame_non_finite_floats",
        "A well-formed frame carrying NaN and +inf: the "
        "codec delivers it, the device then refuses it with NACK(NOT_FINITE)",
        msg_wire("LOAD_TRAJECTORY", 5, nan_traj),
        "host",
        ["FRAME_READY:OK"],
    )
    add(
        "valid_negative_zero",
        "-0.0 is carried bit-exactly",
        msg_wire("NACK", 1, dict(REALISTIC["NACK"], detail_value=-0.0)),
        "device",
        ["FRAME_READY:OK"],
    )
    add(
        "valid_seq_wraps",
        "seq 0xFFFF then 0x0000",
        msg_wire("PING", 0xFFFF, {"token": 1}) + msg_wire("PING", 0, {"token": 2}),
        "host",
        ["FRAME_READY:OK", "FRAME_READY:OK"],
    )
    add(
        "valid_log_empty_text",
        "bytes tail of length 0",
        msg_wire("LOG", 3, {"level": 0, "text": ""}),
        "device",
        ["FRAME_READY:OK"],
    )
    add(
        "valid_log_max_text",
        "bytes tail of max_len",
        msg_wire("LOG", 4, {"level": 3, "text": (b"x" * 96).hex()}),
        "device",
        ["FRAME_READY:OK"],
    )
    add(
        "valid_calib_write_full_chunk",
        "a full 32-byte calibration chunk with zeros inside",
        msg_wire(
            "CALIB_WRITE",
            9,
            {"chunk": 0, "chunks": 13, "data": (b"FLCB\x01\x00\xc8\x00" + bytes(range(24))).hex()},
        ),
        "host",
        ["FRAME_READY:OK"],
    )
    add(
        "valid_max_payload_frame",
        "a 200-byte payload (the frame limit; 209 encoded bytes) of "
        "an unassigned type: the frame is fine, the message is UNKNOWN_TYPE",
        wire(0x7F, 2, bytes((i % 255) + 1 for i in range(200))),
        "host",
        ["FRAME_READY:UNKNOWN_TYPE"],
    )
    add(
        "valid_leading_delimiters",
        "0x00 0x00 before a frame: empty frames are ignored",
        b"\x00\x00" + msg_wire("GET_STATUS", 7, {}),
        "host",
        ["FRAME_READY:OK"],
    )
    add(
        "valid_back_to_back",
        "three frames in one read",
        msg_wire("START", 1, {}) + msg_wire("STOP", 2, {}) + msg_wire("ESTOP", 3, {}),
        "host",
        ["FRAME_READY:OK"] * 3,
    )

    # --- invalid frames
    ping = msg_wire("PING", 10, {"token": 0x11223344})
    add(
        "bad_crc_payload_bit",
        "a payload bit flipped before COBS: COBS fine, CRC not",
        cobs.encode(_flip(raw_frame(0x11, 10, b"\x44\x33\x22\x11"), 4, 0x01)) + b"\x00",
        "host",
        ["CRC_ERROR"],
    )
    add(
        "bad_crc_wrong_check",
        "the CRC field off by one bit",
        wire(0x11, 10, b"\x44\x33\x22\x11", crc_xor=0x80000000),
        "host",
        ["CRC_ERROR"],
    )
    add(
        "bad_crc_then_good",
        "a CRC error does not disturb the next frame",
        wire(0x11, 10, b"\x44\x33\x22\x11", crc_xor=1) + ping,
        "host",
        ["CRC_ERROR", "FRAME_READY:OK"],
    )
    add(
        "bad_cobs_block_past_delimiter",
        "a code byte promising more bytes than come",
        bytes([0x09, 1, 2, 3, 0x00]),
        "host",
        ["COBS_ERROR"],
    )
    body = ping[:-1]
    add(
        "truncated_frame",
        "the first half of a frame, then the delimiter",
        body[:3] + b"\x00" + ping,
        "host",
        ["COBS_ERROR", "FRAME_READY:OK"],
    )
    add(
        "truncated_tail",
        "a frame missing its last two bytes (CRC)",
        cobs.encode(raw_frame(0x11, 10, b"\x44\x33\x22\x11")[:-2]) + b"\x00",
        "host",
        ["CRC_ERROR"],
    )
    add("zero_length_frame", "a lone delimiter: nothing happens", b"\x00", "host", [])
    add(
        "empty_cobs_frame",
        "COBS of nothing (0x01): decodes to 0 bytes",
        b"\x01\x00",
        "host",
        ["LENGTH_ERROR"],
    )
    add(
        "short_frame",
        "7 bytes after COBS: less than header + CRC",
        cobs.encode(b"\x01\x11\x00\x00\xaa\xbb\xcc") + b"\x00",
        "host",
        ["LENGTH_ERROR"],
    )
    add(
        "oversize_garbage",
        "210 nonzero bytes without a delimiter, then a valid frame",
        bytes([0x55] * 210) + b"\x00" + ping,
        "host",
        ["OVERFLOW_ERROR", "FRAME_READY:OK"],
    )
    add(
        "oversize_payload",
        "a well-formed frame with a 201-byte payload (210 encoded bytes)",
        wire(0x7F, 2, bytes((i % 255) + 1 for i in range(201))),
        "host",
        ["OVERFLOW_ERROR"],
    )
    add(
        "oversize_very_long",
        "1000 garbage bytes: one overflow, the decoder holds none of it",
        bytes((i % 250) + 1 for i in range(1000)) + b"\x00" + ping,
        "host",
        ["OVERFLOW_ERROR", "FRAME_READY:OK"],
    )
    add(
        "wrong_version",
        "a well-formed frame of the next protocol version: NACK(BAD_VERSION)",
        msg_wire("PING", 11, {"token": 1}, version=SCHEMA.version + 1),
        "host",
        ["FRAME_READY:BAD_VERSION"],
    )
    add(
        "wrong_version_zero",
        "version 0",
        msg_wire("GET_INFO", 12, {}, version=0),
        "host",
        ["FRAME_READY:BAD_VERSION"],
    )
    add(
        "wrong_payload_length_short",
        "PING with 3 payload bytes",
        wire(0x11, 13, b"\x01\x02\x03"),
        "host",
        ["FRAME_READY:BAD_LENGTH"],
    )
    add(
        "wrong_payload_length_long",
        "LOAD_TRAJECTORY with 149 payload bytes",
        wire(0x14, 14, bytes(149)),
        "host",
        ["FRAME_READY:BAD_LENGTH"],
    )
    add(
        "wrong_payload_length_empty_command",
        "START with a payload byte",
        wire(0x15, 15, b"\x00"),
        "host",
        ["FRAME_READY:BAD_LENGTH"],
    )
    add(
        "wrong_payload_length_tail",
        "CALIB_WRITE with a 33-byte data tail",
        wire(0x22, 16, bytes(4 + 33)),
        "host",
        ["FRAME_READY:BAD_LENGTH"],
    )
    add(
        "wrong_payload_length_tail_missing",
        "LOG without its fixed part",
        wire(0x0A, 16, b""),
        "device",
        ["FRAME_READY:BAD_LENGTH"],
    )
    add(
        "unknown_type",
        "type 0x7F is not assigned",
        wire(0x7F, 17, b""),
        "host",
        ["FRAME_READY:UNKNOWN_TYPE"],
    )
    add(
        "unknown_type_zero",
        "type 0x00 is not assigned",
        wire(0x00, 17, b""),
        "host",
        ["FRAME_READY:UNKNOWN_TYPE"],
    )
    add(
        "device_message_sent_to_device",
        "a HELLO arriving at the device",
        msg_wire("HELLO", 18, REALISTIC["HELLO"]),
        "host",
        ["FRAME_READY:UNKNOWN_TYPE"],
    )
    add(
        "host_message_sent_to_host",
        "a PING arriving at the host",
        ping,
        "device",
        ["FRAME_READY:UNKNOWN_TYPE"],
    )
    add(
        "version_checked_before_type",
        "bad version and unknown type: BAD_VERSION",
        wire(0x7F, 19, b"", version=9),
        "host",
        ["FRAME_READY:BAD_VERSION"],
    )
    add(
        "garbage_between_frames",
        "a frame, 17 garbage bytes and a delimiter, a frame",
        ping
        + bytes(
            [
                0x31,
                0x7E,
                0xFF,
                0x02,
                0x10,
                0x80,
                0x05,
                0x44,
                0x44,
                0x01,
                0x01,
                0x22,
                0x33,
                0x90,
                0x91,
                0x92,
                0x93,
            ]
        )
        + b"\x00"
        + ping,
        "host",
        ["FRAME_READY:OK", "COBS_ERROR", "FRAME_READY:OK"],
    )
    add(
        "garbage_glued_to_a_frame",
        "garbage without a delimiter spoils the frame after it, not the one after that",
        b"\x07\x07" + ping + ping,
        "host",
        ["COBS_ERROR", "FRAME_READY:OK"],
    )
    flipped = bytearray(ping)
    flipped[0] ^= 0x01  # the first COBS code byte
    add(
        "flipped_code_byte",
        "a flipped COBS code byte",
        bytes(flipped) + ping,
        "host",
        ["COBS_ERROR", "FRAME_READY:OK"],
    )
    dropped = ping[:4] + ping[5:]
    add(
        "dropped_byte",
        "one byte lost inside a frame",
        dropped + ping,
        "host",
        ["COBS_ERROR", "FRAME_READY:OK"],
    )
    add(
        "pending_without_delimiter",
        "a frame whose delimiter has not arrived: no event yet",
        ping[:-1],
        "host",
        [],
    )
    rng = random.Random(2)
    noise = bytes(rng.randrange(256) for _ in range(300))
    add(
        "random_noise_then_frame",
        "300 random bytes (seed 2), a delimiter, a frame",
        noise + b"\x00" + ping,
        "host",
    )
    assert out[-1]["events"][-1].get("check") == "OK"
    return out


def calibration_vectors() -> dict:
    """Calibration blobs (SPEC §7): a valid one with its chunks, and broken ones with the number of
    the validation rule they fail (NACK(CALIB_INVALID) detail_index)."""
    n = 200
    points = [(5000 + i * 65536 // n + (9 if i % 3 else -7)) % 65536 for i in range(n)]

    def blob(
        magic=SCHEMA.constants["CALIB_MAGIC"],
        version=1,
        steps=n,
        direction=1,
        pts=points,
        crc_xor=0,
        cut=0,
    ):
        head = struct.pack("<IHHb3x", magic, version, steps, direction)
        body = struct.pack(f"<{len(pts)}H", *pts)
        crc = (zlib.crc32(body, zlib.crc32(head)) ^ crc_xor) & 0xFFFFFFFF
        b = head + struct.pack("<I", crc) + body
        return b[: len(b) - cut]

    good = blob()
    chunk = SCHEMA.constants["CALIB_CHUNK_BYTES"]
    swapped = list(points)
    swapped[50], swapped[51] = swapped[51], swapped[50]
    return {
        "valid": {
            "blob": good.hex(),
            "steps_per_rev": n,
            "direction": 1,
            "points": points,
            "chunks": [good[i : i + chunk].hex() for i in range(0, len(good), chunk)],
        },
        "invalid": [
            {"name": "bad_magic", "blob": blob(magic=0x12345678).hex(), "rule": 0},
            {"name": "bad_blob_version", "blob": blob(version=2).hex(), "rule": 1},
            {"name": "truncated", "blob": blob(cut=2).hex(), "rule": 2},
            {"name": "wrong_direction_value", "blob": blob(direction=0).hex(), "rule": 3},
            {"name": "bad_crc", "blob": blob(crc_xor=1).hex(), "rule": 4},
            {"name": "not_monotonic", "blob": blob(pts=swapped).hex(), "rule": 5},
            {"name": "reversed_direction", "blob": blob(direction=-1).hex(), "rule": 5},
        ],
    }


def build() -> dict:
    return {
        "comment": (
            "Generated by protocol/vectors/make_vectors.py; see its docstring for the format."
        ),
        "protocol_version": SCHEMA.version,
        "schema_hash": f"0x{SCHEMA.hash:08x}",
        "crc_check": {
            "input_ascii": "123456789",
            "crc32": "0x{:08x}".format(zlib.crc32(b"123456789")),
        },
        "vectors": vectors(),
        "calibration": calibration_vectors(),
    }


def render() -> str:
    return json.dumps(build(), indent=1) + "\n"


def main(argv: list[str]) -> int:
    text = render()
    if "--check" in argv:
        if not OUT.exists() or OUT.read_text() != text:
            print(
                "protocol/vectors/vectors.json is stale: run protocol/vectors/make_vectors.py",
                file=sys.stderr,
            )
            return 1
        return 0
    tmp = OUT.with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(OUT)
    print(f"wrote {OUT.relative_to(ROOT)}: {len(build()['vectors'])} vectors")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
