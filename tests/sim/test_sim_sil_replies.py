"""No reply silently lost (SPEC §5): every command gets exactly one reply however many arrive at
once; the boot HELLO is the device's frame 0; a retried command, a query too, is not run again
and its cached reply comes back marked duplicate; every drop is counted in STATUS; and the SIL
keeps a calibration table that exports and imports like a board's."""

from __future__ import annotations

import pytest
import serial

import flaplab  # noqa: F401  (registers sil://)
from flaplab import protocol as P
from flaplab.calibration import export_table, import_table
from flaplab.errors import FlaplabError
from flaplab.link import Link
from flaplab.protocol import calib as C


def frames(port, seconds: float = 0.5) -> list[tuple[int, P.Message]]:
    """(device seq, message) of every frame read over `seconds` of the port's clock."""
    dec = P.FrameDecoder()
    out = []
    t_end = port.clock() + seconds
    while port.clock() < t_end:
        for ev in dec.feed(port.read(65536)):
            assert ev.status is P.FrameStatus.FRAME_READY
            out.append((ev.frame.seq, P.decode_message(ev.frame, sender="device")))
    return out


@pytest.mark.parametrize("n", [100, 5000])
def test_pipelined_pings_in_one_write_all_get_their_pong_in_order_with_no_seq_gap(n):
    port = serial.serial_for_url("sil://?seed=1", timeout=0.01)
    port.write(b"\x00" + b"".join(P.encode(P.Ping(token=i), i) for i in range(n)))
    got = frames(port, 1.0)
    pongs = [(seq, m) for seq, m in got if isinstance(m, P.Pong)]
    assert [m.token for _, m in pongs] == list(range(n))  # 5,000: 70 KB, past the 4 KiB rx
    seqs = [seq for seq, _ in got]
    assert seqs == list(range(len(got)))  # every device frame, no gap: nothing dropped
    assert port.stats["device_rx_overflow"] == 0


def test_the_boot_hello_is_frame_0_even_when_a_get_info_arrives_before_the_first_poll():
    port = serial.serial_for_url("sil://", timeout=0.01)
    port.write(P.encode(P.GetInfo(), 7))  # at once: the device has not run its loop() yet
    (s0, m0), (s1, m1) = frames(port)[:2]
    assert (s0, type(m0), m0.re_seq) == (0, P.Hello, P.RE_SEQ_UNSOLICITED)
    assert (s1, type(m1), m1.re_seq) == (1, P.Hello, 7)


@pytest.mark.parametrize(
    ("query", "reply"),
    [(P.GetStatus(), P.Status), (P.Ping(token=9), P.Pong), (P.GetConfig(), P.Config)],
)
def test_a_retried_query_gets_its_first_reply_again_marked_duplicate(query, reply):
    port = serial.serial_for_url("sil://?rest=run", timeout=0.01)
    frames(port, 0.05)  # the boot HELLO
    frame = P.encode(query, 3)
    port.write(frame)
    ((_, first),) = frames(port, 0.1)
    port.write(frame)  # the identical frame again: a retry, 0.1 s later
    ((_, again),) = frames(port, 0.1)
    assert isinstance(again, reply) and again.re_seq == 3
    assert (first.flags, again.flags) == (0, 1)  # "duplicate: the first try's values"
    assert {**vars(again), "flags": 0} == vars(first)  # uptime_ms too: of the first try
    port.write(P.encode(query, 4))  # a new frame is a new query
    ((_, fresh),) = frames(port, 0.1)
    assert fresh.flags == 0


def test_a_retried_command_is_not_run_again():
    port = serial.serial_for_url("sil://?rest=run", timeout=0.01)
    frames(port, 0.05)  # the boot HELLO
    stop = P.encode(P.Stop(), 4)
    port.write(stop)
    ((_, ack),) = frames(port, 0.05)
    port.write(stop)
    ((_, dup),) = frames(port, 0.05)
    assert (ack.flags, dup.flags) == (0, 1)  # ACK, then "duplicate: not executed again"


def test_the_sil_takes_host_bytes_as_far_as_it_has_room_and_drops_none_nor_any_reply():
    from flaplab_sim.rig import RigPlant  # noqa: PLC0415
    from flaplab_sim.sil.native import SilDevice  # noqa: PLC0415

    with SilDevice(RigPlant()) as dev:
        dev.poll()
        pings = b"".join(P.encode(P.Ping(token=i), i) for i in range(500))  # 8 KB at once
        taken = dev.rx(pings)  # straight into the 4 KiB buffer: it takes what fits ...
        assert taken < len(pings)  # ... and the caller keeps the rest (the port offers it again)
        for _ in range(100):
            dev.poll()
        dev.rx(b"\x00" + P.encode(P.GetStatus(), 999))  # after the cut-off frame
        dev.poll()
        dec = P.FrameDecoder()
        msgs = [P.decode_message(e.frame, sender="device") for e in dec.feed(dev.tx())]
        (status,) = [m for m in msgs if isinstance(m, P.Status)]
        assert status.rx_bytes_dropped == 0 and status.replies_dropped == 0
        whole = taken // len(P.encode(P.Ping(token=0), 0))  # the frames that arrived whole
        assert sum(isinstance(m, P.Pong) for m in msgs) == whole  # each one answered


def test_the_sils_calibration_table_exports_and_imports_like_a_boards():
    link = Link.open("sil://?seed=1")
    assert link.info.flags & 1  # HELLO: calibration valid
    blob = export_table(link)
    table = C.unpack_blob(blob)
    assert table.steps_per_rev == 200 and table.direction == 1
    shifted = C.CalibTable(200, 1, tuple((p + 40) % 65536 for p in table.points))
    import_table(link, C.pack_blob(shifted))
    assert export_table(link) == C.pack_blob(shifted)  # stored, and read back
    bad = bytearray(C.pack_blob(shifted))
    bad[4] = 9  # blob_version: the host refuses it before anything is sent
    with pytest.raises(FlaplabError, match="not sending"):
        import_table(link, bytes(bad))
    with pytest.raises(Exception, match="UNSUPPORTED"):  # a SIL cannot run a calibration
        link.request(P.CalibRun())
    link.close()
