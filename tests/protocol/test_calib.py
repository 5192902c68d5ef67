"""The calibration blob of SPEC §7: round trip, chunking, and each validation rule by number."""

from __future__ import annotations

import struct

import pytest

from flaplab import protocol as P
from flaplab.protocol import calib as C


def table(n=200, direction=1, offset=1234, wobble=20):
    pts = tuple(
        (offset + direction * (i * 65536 // n + (wobble if i % 2 else 0))) % 65536 for i in range(n)
    )
    return C.CalibTable(n, direction, pts)


def test_the_blob_constants_match_the_schema():
    assert C.CALIB_MAGIC == P.CALIB_MAGIC and C.CHUNK_BYTES == P.CALIB_CHUNK_BYTES
    assert P.CalibWrite.SPEC.tail.count == C.CHUNK_BYTES


@pytest.mark.parametrize("n, direction", [(200, 1), (200, -1), (400, 1)])
def test_a_table_round_trips_through_blob_and_chunks(n, direction):
    t = table(n, direction)
    blob = C.pack_blob(t)
    assert len(blob) == 16 + 2 * n and blob[:4] == b"FLCB"
    parts = C.to_chunks(blob)
    assert len(parts) == -(-len(blob) // 32) and all(len(p) == 32 for p in parts[:-1])
    assert C.unpack_blob(C.from_chunks(parts), steps_per_rev=n) == t
    assert len(C.to_chunks(C.pack_blob(table(200)))) == 13


def _damage(blob: bytes, offset: int, value: bytes) -> bytes:
    return blob[:offset] + value + blob[offset + len(value) :]


@pytest.mark.parametrize(
    "make, rule",
    [
        (lambda b: _damage(b, 0, b"XXXX"), 0),
        (lambda b: _damage(b, 4, struct.pack("<H", 2)), 1),
        (lambda b: b[:-2], 2),
        (lambda b: _damage(b, 8, b"\x02"), 3),
        (lambda b: _damage(b, 20, b"\x00\x00"), 4),
    ],
)
def test_each_broken_header_fails_its_rule(make, rule):
    with pytest.raises(C.CalibError) as exc:
        C.unpack_blob(make(C.pack_blob(table())))
    assert exc.value.rule == rule


def test_a_table_for_another_motor_fails_rule_2():
    with pytest.raises(C.CalibError) as exc:
        C.unpack_blob(C.pack_blob(table(200)), steps_per_rev=400)
    assert exc.value.rule == 2


def test_a_non_monotonic_or_uneven_table_fails_rule_5_even_with_a_good_crc():
    t = table()
    pts = list(t.points)
    pts[10], pts[11] = pts[11], pts[10]
    with pytest.raises(C.CalibError) as exc:
        C.unpack_blob(C.pack_blob(C.CalibTable(200, 1, tuple(pts))))
    assert exc.value.rule == 5
    with pytest.raises(C.CalibError):
        C.validate(table(wobble=90))  # 90/327.68 = 27 % > 20 %
    assert C.validate(table(wobble=30)) == pytest.approx(30 / 327.68, abs=1 / 327.68)


def test_the_golden_calibration_blobs_of_the_vectors(vectors):
    cal = vectors["calibration"]
    good = bytes.fromhex(cal["valid"]["blob"])
    t = C.unpack_blob(good, steps_per_rev=cal["valid"]["steps_per_rev"])
    assert list(t.points) == cal["valid"]["points"] and t.direction == cal["valid"]["direction"]
    assert [c.hex() for c in C.to_chunks(good)] == cal["valid"]["chunks"]
    assert C.pack_blob(t) == good
    for case in cal["invalid"]:
        with pytest.raises(C.CalibError) as exc:
            C.unpack_blob(bytes.fromhex(case["blob"]), steps_per_rev=200)
        assert exc.value.rule == case["rule"], case["name"]
