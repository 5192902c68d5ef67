"""The calibration table blob of protocol/SPEC.md §7: pack, unpack + validate, and chunking.

    table = CalibTable(steps_per_rev=200, direction=1, points=(...200 u16...))
    blob = pack_blob(table)                       # 16-byte header + 2 bytes per point
    parts = to_chunks(blob)                       # CALIB_CHUNK_BYTES each, the last shorter
    table = unpack_blob(from_chunks(parts), steps_per_rev=200)   # CalibError(rule) if invalid

Validation rules, numbered as the device's NACK(CALIB_INVALID) detail_index: 0 magic,
1 blob_version, 2 steps_per_rev (the motor's, and the blob length 16 + 2·steps_per_rev),
3 direction ±1, 4 crc, 5 every step within ±20 % of one full step (so the table is monotonic in
`direction` and exactly one turn).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from .errors import ProtocolError
from .framing import crc32
from .messages import CALIB_CHUNK_BYTES, CALIB_MAGIC

BLOB_VERSION = 1
HEADER = struct.Struct("<IHHb3xI")  # magic, blob_version, steps_per_rev, direction, reserved, crc
CHUNK_BYTES = CALIB_CHUNK_BYTES
STEP_TOLERANCE = 0.20
TURN = 65536


class CalibError(ProtocolError):
    """A calibration blob failed validation rule `rule` (SPEC §7)."""

    def __init__(self, rule: int, message: str):
        self.rule = rule
        super().__init__(f"calibration table invalid (rule {rule}): {message}")


@dataclass(frozen=True)
class CalibTable:
    steps_per_rev: int
    direction: int  # +1: a positive full step increases the encoder reading
    points: tuple[int, ...]  # encoder angle at each full step, 65536 = one turn


def _crc(header_wo_crc: bytes, body: bytes) -> int:
    return crc32(body, crc32(header_wo_crc))


def pack_blob(table: CalibTable) -> bytes:
    if len(table.points) != table.steps_per_rev:
        raise CalibError(2, f"{len(table.points)} points for {table.steps_per_rev} steps")
    body = struct.pack(f"<{len(table.points)}H", *table.points)
    head = HEADER.pack(CALIB_MAGIC, BLOB_VERSION, table.steps_per_rev, table.direction, 0)[:12]
    return head + struct.pack("<I", _crc(head, body)) + body


def validate(table: CalibTable, tolerance: float = STEP_TOLERANCE) -> float:
    """Rule 5; returns the worst step-size deviation as a fraction of one step."""
    n = table.steps_per_rev
    nominal = TURN / n
    worst = 0.0
    for i in range(n):
        d = (table.direction * (table.points[(i + 1) % n] - table.points[i])) % TURN
        dev = abs(d - nominal) / nominal
        worst = max(worst, dev)
        if dev > tolerance:
            raise CalibError(
                5, f"step {i} spans {d} counts, nominal {nominal:.1f} ± {tolerance:.0%}"
            )
    return worst


def unpack_blob(blob: bytes, steps_per_rev: int | None = None) -> CalibTable:
    """Parse and validate (rules 0-5 in order); steps_per_rev: the motor's, if known."""
    if len(blob) < HEADER.size:
        raise CalibError(0, f"{len(blob)} bytes, shorter than the header")
    magic, version, steps, direction, crc = HEADER.unpack_from(blob)
    if magic != CALIB_MAGIC:
        raise CalibError(0, f"magic 0x{magic:08x}, expected 0x{CALIB_MAGIC:08x}")
    if version != BLOB_VERSION:
        raise CalibError(1, f"blob version {version}, expected {BLOB_VERSION}")
    if (
        (steps_per_rev is not None and steps != steps_per_rev)
        or steps == 0
        or len(blob) != HEADER.size + 2 * steps
    ):
        raise CalibError(
            2,
            f"{steps} steps per rev in a {len(blob)}-byte blob"
            + (f" (motor: {steps_per_rev})" if steps_per_rev else ""),
        )
    if direction not in (1, -1):
        raise CalibError(3, f"direction {direction}")
    body = blob[HEADER.size :]
    if _crc(blob[:12], body) != crc:
        raise CalibError(4, "CRC mismatch")
    table = CalibTable(steps, direction, struct.unpack(f"<{steps}H", body))
    validate(table)
    return table


def to_chunks(blob: bytes) -> list[bytes]:
    return [blob[i : i + CHUNK_BYTES] for i in range(0, len(blob), CHUNK_BYTES)]


def from_chunks(chunks: list[bytes]) -> bytes:
    for i, c in enumerate(chunks[:-1]):
        if len(c) != CHUNK_BYTES:
            raise CalibError(
                2, f"chunk {i} has {len(c)} bytes, every chunk but the last has {CHUNK_BYTES}"
            )
    return b"".join(chunks)
