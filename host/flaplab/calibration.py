"""The stepper's calibration table over the protocol (SPEC §7): run it, export it, import it.

    run_calibration(link)          CALIB_RUN, then wait for CALIB_DONE (about 26 s on a board)
    blob = export_table(link)      CALIB_READ chunk 0 .. chunks-1 -> the table blob, validated
    import_table(link, blob)       validated here first (nothing is sent if it is invalid), then
                                   CALIB_WRITE chunk 0 .. chunks-1; the device validates again and
                                   stores it in flash, or refuses with the failed rule

Uploading firmware erases the board's flash and with it the table: export it once after a
good calibration (`flaplab calibrate PORT export mechaduino.flcb`) and import it after every
upload. The blob layout and its rules are flaplab.protocol.calib's.
"""

from __future__ import annotations

from pathlib import Path

from . import protocol as P
from .errors import FlaplabError
from .link import LinkTimeout, NackError
from .protocol import calib as C
from .runs import atomic_write_bytes

CALIB_RULES = {
    0: "magic",
    1: "blob version",
    2: "steps per revolution / length",
    3: "direction",
    4: "CRC",
    5: "step size (monotonic, one turn)",
}


def _require_idle(link) -> None:
    status = link.request(P.GetStatus())
    if status.state not in (P.State.IDLE, P.State.FAULT):
        raise FlaplabError(
            f"the device on {link.name} is {status.state}; calibration needs it at rest (IDLE)"
        )


def run_calibration(link, timeout_s: float = 120.0):
    """Step the motor through every full step and store the new table. Returns CALIB_DONE."""

    _require_idle(link)
    try:
        link.request(P.CalibRun())
    except NackError as exc:
        code = exc.code
        hints: dict[int, str] = {  # NackCode -> what to do (a code with no name stays an int)
            P.NackCode.UNSUPPORTED: "this device cannot calibrate (the SIL has no stepper to step)",
            P.NackCode.FAULT_ACTIVE: (
                "clear the latched faults first (they are shown by `flaplab info PORT`)"
            ),
            P.NackCode.BUSY: "the device is moving; stop it first",
        }
        hint = hints.get(code, "")
        raise FlaplabError(
            f"the device on {link.name} refused CALIB_RUN: {code}" + (f"; {hint}" if hint else "")
        ) from None
    try:
        done = link.wait_for(P.CalibDone, timeout_s=timeout_s)
    except LinkTimeout:
        raise FlaplabError(f"no CALIB_DONE from {link.name} within {timeout_s:g} s") from None
    result = done.result
    if result is not P.CalibResult.OK:
        what = {
            P.CalibResult.DIRECTION: (
                "one step did not increase the reading: check the motor wiring / direction"
            ),
            P.CalibResult.INVALID: (
                "the measured table failed validation (steps of very unequal size)"
            ),
            P.CalibResult.ABORTED: "it was aborted",
        }.get(result, str(result))
        raise FlaplabError(
            f"calibration on {link.name} failed: {result} ({what}); worst step deviation "
            f"{done.detail_value:.4g} rad over {done.steps} steps"
        )
    return done


def export_table(link) -> bytes:
    """The device's calibration blob (validated on the host before it is returned)."""

    parts: list[bytes] = []
    chunks = None
    i = 0
    while chunks is None or i < chunks:
        try:
            data = link.request(P.CalibRead(chunk=i))
        except NackError as exc:
            raise FlaplabError(
                f"the device on {link.name} refused CALIB_READ({i}): {exc.code}"
            ) from None
        if data.chunk != i or (chunks is not None and data.chunks != chunks) or data.chunks == 0:
            raise FlaplabError(
                f"the device on {link.name} answered CALIB_READ({i}) with chunk {data.chunk} of "
                f"{data.chunks}"
            )
        chunks = data.chunks
        parts.append(bytes(data.data))
        i += 1
    blob = C.from_chunks(parts)
    try:
        C.unpack_blob(blob)
    except C.CalibError as exc:
        raise FlaplabError(f"the table read from {link.name} is invalid: {exc}") from None
    return blob


def import_table(link, blob: bytes, steps_per_rev: int | None = None) -> C.CalibTable:
    """Validate the blob here, then send it; the device validates and stores it."""

    try:
        table = C.unpack_blob(blob, steps_per_rev)
    except C.CalibError as exc:
        raise FlaplabError(f"not sending the calibration table: {exc}") from None
    _require_idle(link)
    parts = C.to_chunks(blob)
    for i, part in enumerate(parts):
        try:
            link.request(P.CalibWrite(chunk=i, chunks=len(parts), data=part))
        except NackError as exc:
            code = exc.code
            if code is P.NackCode.CALIB_INVALID:
                rule = CALIB_RULES.get(exc.detail_index, f"rule {exc.detail_index}")
                raise FlaplabError(
                    f"the device on {link.name} refused the table: it fails its {rule} check "
                    f"(rule {exc.detail_index}); nothing was stored"
                ) from None
            raise FlaplabError(
                f"the device on {link.name} refused CALIB_WRITE({i}/{len(parts)}): {code}; "
                "nothing was stored"
            ) from None
    return table


def read_blob_file(path: Path | str) -> bytes:
    p = Path(path)
    try:
        return p.read_bytes()
    except OSError as exc:
        raise FlaplabError(f"cannot read {p}: {exc.strerror}") from None


def write_blob_file(path: Path | str, blob: bytes) -> None:

    p = Path(path)
    if p.parent and not p.parent.exists():
        raise FlaplabError(f"cannot write {p}: {p.parent} does not exist")
    atomic_write_bytes(p, blob)
