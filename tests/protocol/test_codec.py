"""The Python codec: CRC pinned, schema hash shared with the C++ header, every message round
trips, receivers reject what the rules say, with the NackCode the device answers."""

from __future__ import annotations

import math
import re
import subprocess
import sys

import pytest

from flaplab import protocol as P
from flaplab.paths import repo_root
from flaplab.protocol import messages
from flaplab.protocol.codec import bind_messages
from flaplab.protocol.schema import SchemaError, parse_schema

V = P.PROTOCOL_VERSION  # frames of this version, and V + 1: another one

ROOT = repo_root()
HEADER = ROOT / "firmware/lib/flaplab_core/src/protocol/protocol_schema.h"


def sample(cls, k: int = 1):
    """A message with every field set to a distinct nonzero value."""
    values = {}
    for i, f in enumerate(cls.SPEC.fields):
        j = i + k
        if f.is_bytes:
            values[f.name] = bytes((j + n) % 255 + 1 for n in range(min(5 + j, f.count)))
        elif f.is_array:
            values[f.name] = [0.125 * (j + n) - 1.0 for n in range(f.count)]
        elif f.scalar == "f32":
            values[f.name] = -1.5 * j
        elif f.scalar.startswith("i"):
            values[f.name] = -j
        else:
            values[f.name] = j
    return cls(**values)


def test_crc_is_crc32_iso_hdlc_with_its_check_value():
    assert P.crc32(b"123456789") == P.CRC32_CHECK_VALUE == 0xCBF43926


def test_the_generated_header_is_current_with_messages_toml():
    r = subprocess.run(
        [sys.executable, str(ROOT / "protocol/gen_cpp.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr


def test_the_header_carries_the_same_schema_hash_and_version():
    text = HEADER.read_text()
    assert f"SCHEMA_HASH = 0x{P.SCHEMA_HASH:08X}u" in text
    assert f"PROTOCOL_VERSION = {P.PROTOCOL_VERSION};" in text


def test_schema_hash_ignores_comments_and_docs_but_not_the_wire():
    text = (ROOT / "protocol/messages.toml").read_text()
    base = parse_schema(text).hash
    assert base == P.SCHEMA_HASH
    assert (
        parse_schema(
            "# a comment\n" + text.replace('doc = "bit0: calibration valid"', 'doc = "x"')
        ).hash
        == base
    )
    changed = text.replace('{ name = "token", type = "u32" }', '{ name = "token", type = "i32" }')
    assert parse_schema(changed).hash != base
    renamed = text.replace("QUEUE_FULL = 11", "QUEUE_IS_FULL = 11")
    assert parse_schema(renamed).hash != base


@pytest.mark.parametrize("name", list(P.MESSAGES))
def test_every_message_round_trips_through_a_frame(name):
    cls = P.MESSAGES[name]
    msg = sample(cls)
    wire = P.encode(msg, seq=0xFFFE)
    assert wire.endswith(b"\x00") and b"\x00" not in wire[:-1]
    events = P.FrameDecoder().feed(wire)
    assert [e.status for e in events] == [P.FrameStatus.FRAME_READY]
    frame = events[0].frame
    assert (frame.version, frame.type, frame.seq) == (P.PROTOCOL_VERSION, cls.TYPE, 0xFFFE)
    assert P.decode_message(frame, sender=cls.SENDER) == msg
    assert len(msg.payload()) == (
        cls.SPEC.fixed_bytes + len(msg.to_dict().get(cls.SPEC.tail.name, b""))
        if cls.SPEC.tail
        else cls.SPEC.fixed_bytes
    )


def test_a_message_holds_exactly_what_goes_on_the_wire():
    t = P.LoadTrajectory(episode_id=3, frequency_hz=1.1, q1_coeffs_rad=[0.1] * 17)
    assert t.frequency_hz == P.to_f32(1.1) != 1.1
    assert P.LoadTrajectory.from_payload(t.payload()) == t


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: P.Ack(re_seq=0x10000), "re_seq: 65536 outside u16"),
        (lambda: P.Nack(detail_index=-40000), "outside i16"),
        (lambda: P.Ping(token=1.5), "expected an integer"),
        (lambda: P.LoadTrajectory(q1_coeffs_rad=[0.0] * 16), "expected 17 values"),
        (lambda: P.LoadTrajectory(frequency_hz=1e39), "does not fit a float32"),
        (lambda: P.Log(text=b"x" * 97), "97 bytes > max_len 96"),
        (lambda: P.SetConfig(kp_counts_per_rad="a"), "expected a number"),
    ],
)
def test_a_field_value_that_cannot_be_encoded_is_refused_when_the_message_is_made(make, message):
    with pytest.raises(P.EncodeError, match=re.escape(message)):
        make()


def test_non_finite_floats_are_carried_so_the_device_can_refuse_them():
    t = P.LoadTrajectory(frequency_hz=math.nan, q1_coeffs_rad=[math.inf] + [0.0] * 16)
    back = P.LoadTrajectory.from_payload(t.payload())
    assert math.isnan(back.frequency_hz) and back.q1_coeffs_rad[0] == math.inf
    assert not P.is_finite_message(back) and P.is_finite_message(P.LoadTrajectory())


def test_enum_fields_decode_to_their_names_and_unknown_values_stay_ints():
    assert P.Nack(code=9).code is P.NackCode.Q1_LIMIT
    assert P.Status(state=200).state == 200
    assert P.FaultBit.WATCHDOG == 1 and P.State.RECORD == 3


@pytest.mark.parametrize(
    "frame, sender, code",
    [
        (P.Frame(V + 1, P.Ping.TYPE, 1, b"\0" * 4), "host", P.NackCode.BAD_VERSION),
        (P.Frame(V, 0xEE, 1, b""), "host", P.NackCode.UNKNOWN_TYPE),
        (P.Frame(V, P.Hello.TYPE, 1, b"\0" * 40), "host", P.NackCode.UNKNOWN_TYPE),
        (P.Frame(V, P.Ping.TYPE, 1, b"\0" * 3), "host", P.NackCode.BAD_LENGTH),
        (P.Frame(V, P.Log.TYPE, 1, b""), "device", P.NackCode.BAD_LENGTH),
        (P.Frame(V, P.Log.TYPE, 1, b"\0" * 98), "device", P.NackCode.BAD_LENGTH),
        (P.Frame(V + 1, 0xEE, 1, b""), "device", P.NackCode.BAD_VERSION),
    ],
)
def test_message_checks_give_the_nack_code_in_rule_order(frame, sender, code):
    assert P.check_message(frame, sender) == code
    with pytest.raises(P.MessageError) as exc:
        P.decode_message(frame, sender)
    assert exc.value.code == code


def test_a_bytes_tail_may_be_anywhere_from_empty_to_max_len():
    for n in (0, 1, 96):
        f = P.Frame(V, P.Log.TYPE, 0, b"\x01" + b"a" * n)
        assert P.decode_message(f).text == b"a" * n


def test_the_generated_part_of_spec_md_is_current_with_messages_toml():
    r = subprocess.run(
        [sys.executable, str(ROOT / "protocol/gen_spec.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr


def test_the_config_ranges_and_defaults_are_not_in_the_hash_but_its_fields_are():
    text = (ROOT / "protocol/messages.toml").read_text()
    base = parse_schema(text).hash
    wider = text.replace('range = "[0, 20000]"', 'range = "[0, 30000]"')
    assert wider != text and parse_schema(wider).hash == base
    retyped = text.replace(
        'name = "watchdog_ms"\ntype = "u16"', 'name = "watchdog_ms"\ntype = "u32"'
    )
    assert retyped != text and parse_schema(retyped).hash != base


@pytest.mark.parametrize(
    ("old", "new", "says"),
    [
        ('range = "[0, 20000]"', 'range = "0..20000"', "is not like"),
        ('range = "[0, 20000]"', 'range = "[0, kp_max]"', "not a number or a HELLO f32 field"),
        ('range = "[0, 20000]"', 'ranges = "[0, 20000]"', "unknown keys"),
        ("default = 3015.9307603", 'default = "high"', "numeric default"),
        ("default = 500", "default = 500.5", "integer default"),
        ('per = "tick" }', 'per = "minute" }', "fixed.per"),
        ('then = "config"   #', 'then = "settings"   #', "then must be 'config'"),
    ],
)
def test_a_malformed_config_declaration_is_refused_naming_the_problem(old, new, says):
    text = (ROOT / "protocol/messages.toml").read_text()
    assert old in text
    with pytest.raises(SchemaError, match=says):
        parse_schema(text.replace(old, new, 1))


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ('{ name = "token", type = "u32" }', '{ name = "cookie", type = "u32" }'),
        ('{ name = "token", type = "u32" }', '{ name = "token", type = "u16" }'),
        ('name = "CALIB_DONE"\nid = 0x0C', 'name = "CALIB_DONE"\nid = 0x0E'),
    ],
)
def test_the_generated_messages_are_refused_when_the_schema_no_longer_matches(old, new):
    text = (ROOT / "protocol/messages.toml").read_text()
    assert old in text
    with pytest.raises(SchemaError, match="run `make protocol-gen`"):
        bind_messages(parse_schema(text.replace(old, new, 1)), messages)


def test_enum_fields_hold_members_named_by_str_and_unnamed_values_stay_ints():
    status = P.Status.from_payload(P.Status(state=P.State.RECORD).payload())
    assert status.state is P.State.RECORD and status.state in P.MOVING_STATES
    assert str(status.state) == "RECORD" and f"{status.state:>8}" == "  RECORD"
    odd = P.Status.from_payload(P.Status(state=200).payload())
    assert odd.state == 200 and not isinstance(odd.state, P.WireEnum)


def test_the_crc_check_over_the_whole_frame_accepts_exactly_the_frames_own_crc():
    for n in range(0, 40):
        data = bytes((7 * i + n) & 0xFF for i in range(n))
        crc = P.crc32(data)
        assert P.crc32(data + crc.to_bytes(4, "little")) == P.framing.CRC_RESIDUE
        for bad in (crc ^ 1, crc ^ 0x80000000, (crc + 1) & 0xFFFFFFFF):
            assert P.crc32(data + bad.to_bytes(4, "little")) != P.framing.CRC_RESIDUE


@pytest.mark.parametrize("name", [c.NAME for c in P.MESSAGE_CLASSES if c.SENDER == "device"])
def test_the_link_decodes_every_device_message_as_decode_message_does(name):
    from flaplab.link import Link  # noqa: PLC0415

    cls = P.MESSAGES[name]
    msg = sample(cls, 3)
    frame = P.encode(msg, 41)
    link = Link(object(), "test")
    re_seq = getattr(msg, "re_seq", P.RE_SEQ_UNSOLICITED)
    link._pending = re_seq if re_seq != P.RE_SEQ_UNSOLICITED else None
    link._feed(frame)
    got = link._reply if link._pending is not None else link._queue.popleft()
    want = P.decode_message(P.decode_frame(frame[:-1]))
    assert type(got) is cls and got == want and got.to_dict() == want.to_dict()
    assert link.counters.rx_frames == 1 and link._last_rx_seq == 41


def test_a_batch_of_frames_decodes_as_the_same_frames_fed_one_by_one():
    good = [P.encode(sample(P.Telemetry, k), k) for k in range(6)]
    bad_crc = bytearray(good[3])
    bad_crc[5] ^= 0x40
    cases = [
        b"".join(good),  # all good: decoded in one pass
        b"".join(good[:3]) + bytes(bad_crc) + b"".join(good[4:]),  # one refused among them
        b"".join(good[:2]) + b"\x00" + b"".join(good[2:]),  # an empty frame between
        b"".join(good[:2]) + b"\x03\x01\x00" + b"".join(good[2:]),  # a COBS error
        b"\x02\x01\x00" + b"".join(good),  # too short
        bytes(300) + b"\x01" * 400 + b"\x00" + b"".join(good),  # an overflow
        b"".join(good)[:-7],  # an unfinished frame at the end
    ]
    for data in cases:
        batch, single = P.FrameDecoder(), P.FrameDecoder()
        one_by_one = [ev for b in data for ev in single.feed(bytes([b]))]
        assert batch.feed(data) == one_by_one
        assert batch.counters == single.counters
