"""Fuzzing of the Python frame decoder (flaplab.protocol.FrameDecoder): the same design as
fuzz_decoder.cpp. Each iteration: a valid frame, damaged by one of the mutation kinds, fed with a
delimiter and a fresh valid sentinel frame. Every accepted frame is verified independently (its
canonical encoding, with a CRC from the table of the bitwise definition and COBS by the textbook
loop, both here and independent of zlib and the cobs package, must occur delimited in the bytes
fed); the sentinel must be the last event. Exceptions count as crashes. Deterministic for a seed.
"""

from __future__ import annotations

import random
import struct
import traceback

from flaplab import protocol as P


def _table() -> list[int]:
    out = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ (0xEDB88320 if c & 1 else 0)
        out.append(c)
    return out


_T = _table()


def ref_crc32(data: bytes) -> int:
    c = 0xFFFFFFFF
    for b in data:
        c = _T[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def ref_cobs(data: bytes) -> bytes:
    out = bytearray([0])
    code_at, code = 0, 1
    for b in data:
        if b == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
        else:
            out.append(b)
            code += 1
            if code == 0xFF:
                out[code_at] = code
                code_at, code = len(out), 1
                out.append(0)
    out[code_at] = code
    return bytes(out)


def ref_encoded(frame: P.Frame) -> bytes:
    raw = struct.pack("<BBH", frame.version, frame.type, frame.seq) + frame.payload
    return ref_cobs(raw + struct.pack("<I", ref_crc32(raw)))


def ref_decode_cobs(enc: bytes) -> bytes:
    raw, i, end = bytearray(), 0, len(enc)
    while i < end:
        code = enc[i]
        i += 1
        raw += enc[i : i + code - 1]
        i += code - 1
        if code < 0xFF and i < end:
            raw.append(0)
    return bytes(raw)


_TYPES = [m.TYPE for m in P.MESSAGES.values()]


def make_frame(rng: random.Random, seq: int) -> bytes:
    cls = P.MESSAGE_TYPES[rng.choice(_TYPES)]
    type_ = cls.TYPE if rng.random() < 0.9 else rng.randrange(256)
    version = P.PROTOCOL_VERSION if rng.random() < 0.95 else rng.randrange(256)
    n = cls.SPEC.fixed_bytes if rng.random() < 0.6 else rng.randrange(P.MAX_PAYLOAD + 1)
    if rng.random() < 0.3:
        payload = bytes(0 if rng.random() < 0.6 else rng.randrange(256) for _ in range(n))
    else:
        payload = rng.randbytes(n)
    return P.encode_frame(type_, seq & 0xFFFF, payload, version)


def mutate(rng: random.Random, s: bytes) -> bytes:
    b = bytearray(s)
    kind = rng.randrange(11)
    if kind == 0:
        return rng.randbytes(rng.randrange(300))
    if kind == 1:
        for _ in range(1 + rng.randrange(8)):
            if b:
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
    elif kind == 2:
        for _ in range(1 + rng.randrange(4)):
            if b:
                b[rng.randrange(len(b))] = rng.randrange(256)
    elif kind == 3:
        del b[rng.randrange(len(b) + 1) :]
    elif kind == 4:
        for _ in range(1 + rng.randrange(4)):
            at = rng.randrange(len(b) + 1)
            if rng.random() < 0.5 and at < len(b):
                del b[at]
            else:
                b.insert(at, rng.randrange(256))
    elif kind == 5:
        return bytes(rng.randrange(1, 256) for _ in range(200 + rng.randrange(600)))
    elif kind == 6:
        if b:
            b.pop()
        b += rng.randbytes(rng.randrange(20))
    elif kind == 7:

        def g():
            return bytes(
                0 if rng.random() < 0.1 else rng.randrange(256)  # noqa: E731
                for _ in range(rng.randrange(40))
            )

        b = bytearray(g()) + b + g()
    elif kind == 8:
        pass
    elif kind == 9:
        raw = bytearray(ref_decode_cobs(bytes(b[:-1])))
        if raw:
            raw[rng.randrange(len(raw))] ^= 1 << rng.randrange(8)
            b = bytearray(ref_cobs(bytes(raw)) + b"\x00")
    else:
        b = bytearray(ref_cobs(rng.randbytes(rng.randrange(8))) + b"\x00")
    return bytes(b)


def stream_for(rng: random.Random, it: int, seq: int) -> tuple[bytes, bytes, P.Frame]:
    """(original frame, bytes to feed, sentinel frame) of one iteration."""
    original = make_frame(rng, seq)
    stream = mutate(rng, original) + b"\x00"
    sentinel = P.Frame(
        P.PROTOCOL_VERSION, P.Ping.TYPE, (seq + 1) & 0xFFFF, struct.pack("<I", it & 0xFFFFFFFF)
    )
    fed = stream + P.encode_frame(sentinel.type, sentinel.seq, sentinel.payload)
    return original, fed, sentinel


def run(seed: int, frames: int) -> dict:
    rng = random.Random(seed)
    dec = P.FrameDecoder()
    res = dict(
        seed=seed,
        frames=0,
        bytes=0,
        accepted=0,
        corrupt_accepted=0,
        desyncs=0,
        mutated_accepted=0,
        crashes=0,
        first_crash=None,
    )
    seq = 0
    for it in range(frames):
        original, fed, sentinel = stream_for(rng, it, seq)
        seq += 2
        res["bytes"] += len(fed)
        try:
            events = dec.feed(fed)
        except Exception:  # noqa: BLE001 - any exception is a crash of the decoder
            res["crashes"] += 1
            res["first_crash"] = res["first_crash"] or traceback.format_exc()
            dec = P.FrameDecoder()
            continue
        res["frames"] += 1
        padded = b"\x00" + fed
        last_sentinel = False
        for ev in events:
            last_sentinel = False
            if ev.status is not P.FrameStatus.FRAME_READY:
                continue
            res["accepted"] += 1
            enc = ref_encoded(ev.frame)
            if padded.find(b"\x00" + enc + b"\x00") < 0:
                res["corrupt_accepted"] += 1
                continue
            if ev.frame == sentinel:
                last_sentinel = True
            elif enc + b"\x00" != original:
                res["mutated_accepted"] += 1
        if not last_sentinel:
            res["desyncs"] += 1
    res.update({f"decoder_{k}": v for k, v in dec.counters.__dict__.items()})
    return res
