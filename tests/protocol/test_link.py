"""flaplab.link against a fake device (protocol_fakes.py), in process on a simulated clock and
over a pseudo-terminal on real time."""

from __future__ import annotations

import pytest
from protocol_fakes import FakeDevice, FakePort, Impair, PtyDevice

from flaplab import protocol as P
from flaplab.errors import FlaplabError
from flaplab.link import DeviceMismatch, HelloTimeout, Link, LinkOptions, LinkTimeout, NackError


def link_to(device: FakeDevice, options: LinkOptions | None = None, **port_kw) -> Link:
    return Link.from_port(FakePort(device, **port_kw), "fake://device", options)


def trajectory(episode_id: int, recorded_periods: int = 1) -> P.Message:
    return P.LoadTrajectory(
        episode_id=episode_id,
        frequency_hz=1.0,
        unrecorded_half_periods=1,
        recorded_periods=recorded_periods,
        q1_coeffs_rad=[0.0, 0.5] + [0.0] * 15,
    )


# ------------------------------------------------------------------ in process
def test_open_checks_hello_reads_config_and_requests_get_their_replies():
    dev = FakeDevice(watchdog_ms=600)
    link = link_to(dev)
    assert link.info.schema_hash == P.SCHEMA_HASH and link.info.device_kind == P.DeviceKind.SIL
    assert link.config.watchdog_ms == 600 and link.keepalive_s == pytest.approx(0.6 / 8)
    pong = link.request(P.Ping(token=0xC0FFEE))
    assert isinstance(pong, P.Pong) and pong.token == 0xC0FFEE
    assert isinstance(link.request(trajectory(1)), P.Ack)
    assert isinstance(link.request(P.GetStatus()), P.Status)
    c = link.counters
    assert (c.crc_errors, c.framing_errors, c.dropped, c.duplicates, c.retries, c.timeouts) == (
        0,
    ) * 6


def test_a_device_that_boots_later_is_found_through_get_info():
    dev = FakeDevice(boot_hello=False)
    link = link_to(dev)
    assert link.info.re_seq != P.RE_SEQ_UNSOLICITED
    assert dev.executed["GET_INFO"] >= 1


def test_a_device_that_never_says_hello_times_out_with_an_error_naming_the_port():
    dev = FakeDevice(mute=True)
    port = FakePort(dev)
    with pytest.raises(HelloTimeout, match=r"no HELLO from fake://device within 3 s") as exc:
        Link.from_port(port, "fake://device")
    assert isinstance(exc.value, FlaplabError)
    assert port.closed
    assert dev.now == pytest.approx(3.0, abs=0.06)  # on the port's clock: no real waiting


def test_a_device_of_another_protocol_version_is_refused_naming_both_versions_and_hashes():
    other = P.PROTOCOL_VERSION + 1
    dev = FakeDevice(protocol_version=other, header_version=other, schema_hash=0x12345678)
    with pytest.raises(DeviceMismatch) as exc:
        link_to(dev)
    text = str(exc.value)
    assert "fake://device" in text and f"protocol version {other}" in text
    assert "0x12345678" in text
    assert f"protocol version {P.PROTOCOL_VERSION}" in text and f"0x{P.SCHEMA_HASH:08x}" in text


def test_a_device_with_another_schema_is_refused_naming_both_hashes():
    dev = FakeDevice(schema_hash=P.SCHEMA_HASH ^ 1)
    with pytest.raises(DeviceMismatch, match=f"0x{P.SCHEMA_HASH ^ 1:08x}.*0x{P.SCHEMA_HASH:08x}"):
        link_to(dev)


def test_a_refused_command_raises_nack_error_with_code_and_detail():
    link = link_to(FakeDevice())
    with pytest.raises(NackError) as exc:
        link.request(trajectory(1, recorded_periods=0))
    assert exc.value.code == P.NackCode.BAD_PERIODS and exc.value.detail_index == 1
    assert "LOAD_TRAJECTORY refused" in str(exc.value) and "BAD_PERIODS" in str(exc.value)
    assert link.counters.nacks == 1
    with pytest.raises(NackError, match="NOTHING_LOADED"):
        link.request(P.Start())


def test_a_lost_reply_is_retried_as_the_same_frame_and_answered_from_the_cache():
    dev = FakeDevice(lose_replies_to={"LOAD_TRAJECTORY": 1})
    link = link_to(dev)
    reply = link.request(trajectory(7))
    assert isinstance(reply, P.Ack) and reply.flags & 1  # the duplicate flag of the cached ACK
    assert dev.executed["LOAD_TRAJECTORY"] == 1 and dev.queued == [7]
    assert link.counters.retries == 1
    assert link.counters.dropped == 1  # the lost reply left a gap in the device's seq


def test_a_device_that_stops_answering_gives_link_timeout_after_bounded_retries():
    dev = FakeDevice()
    link = link_to(dev)
    dev.mute = True
    before = len(dev.rx_times)
    t0 = dev.now
    with pytest.raises(
        LinkTimeout, match=r"PING \(seq \d+\) got no reply from fake://device after 16 tries"
    ):
        link.request(P.Ping(token=1))
    assert link.counters.retries == 15 and link.counters.timeouts == 1
    assert dev.now - t0 == pytest.approx(16 * min(0.25, link.keepalive_s), abs=0.05)
    assert len(dev.rx_times) == before  # mute device counts nothing; the frames were sent:
    assert link.counters.tx_frames >= 16


def test_retries_of_an_unanswered_command_come_often_enough_to_feed_the_watchdog():
    dev = FakeDevice(watchdog_ms=300)
    link = link_to(dev)
    dev.mute = True
    sent: list[float] = []
    port_write = link.port.write
    link.port.write = lambda data: (sent.append(link.clock()), port_write(data))[1]
    with pytest.raises(LinkTimeout):
        link.request(P.Ping(token=1))
    assert len(sent) == 1 + link.options.retries
    assert (
        max(b - a for a, b in zip(sent, sent[1:], strict=False)) < 0.15
    )  # each try waits <= watchdog / 3


def test_waiting_for_an_episode_keeps_the_device_watchdog_fed_on_the_port_clock():
    dev = FakeDevice(watchdog_ms=300, telemetry_period_s=0.2, episode_samples=40)
    link = link_to(dev)
    link.request(trajectory(3))
    link.request(P.Start())
    start = dev.now
    result = link.wait_for(P.EpisodeResult, timeout_s=20.0)
    assert result.episode_id == 3 and dev.now - start >= 8.0
    gaps = [b - a for a, b in zip(dev.rx_times, dev.rx_times[1:], strict=False) if a >= start]
    assert max(gaps) < 0.3  # never watchdog_ms without a frame
    assert link.counters.keepalives >= 8.0 / 0.1 - 2
    telemetry = [m for m in link.drain() if isinstance(m, P.Telemetry)]
    assert [m.sample_index for m in telemetry] == [10 * i for i in range(40)]


def test_wait_for_filters_and_leaves_other_messages_queued_in_order():
    dev = FakeDevice(episode_samples=5)
    link = link_to(dev)
    link.request(trajectory(1))
    link.request(P.Start())
    t = link.wait_for(P.Telemetry, timeout_s=1.0, where=lambda m: m.sample_index == 30)
    assert t.sample_index == 30
    link.wait_for(P.EpisodeResult, timeout_s=1.0)
    assert [m.sample_index for m in link.drain()] == [0, 10, 20, 40]
    with pytest.raises(LinkTimeout, match="no EPISODE_RESULT from fake://device within 0.5 s"):
        link.wait_for(P.EpisodeResult, timeout_s=0.5)


def test_wait_for_finds_its_message_while_older_ones_overflow_the_queue():
    dev = FakeDevice(episode_samples=50)
    link = link_to(dev, LinkOptions(max_queued=4))
    link.request(trajectory(1))
    link.request(P.Start())
    result = link.wait_for(P.EpisodeResult, timeout_s=5.0)
    assert result.episode_id == 1
    assert link.counters.unsolicited_overflow > 0
    rest = [m.sample_index for m in link.drain()]
    assert rest == sorted(rest) and len(rest) == 3


def _telemetry_frames(first_seq: int, n: int, version: int = P.PROTOCOL_VERSION) -> list[bytes]:
    return [
        P.encode(
            P.Telemetry(episode_id=3, sample_index=k, q1_rad=0.01 * k, u_counts=-k), seq, version
        )
        for k, seq in enumerate(range(first_seq, first_seq + n))
    ]


def test_a_read_of_many_frames_is_decoded_as_frame_by_frame_whatever_is_among_them():
    """A read's TELEMETRY frames are decoded together (the receive path's shortcut): the same
    queue and counters as the frames one read at a time, with seq gaps, repeats, damaged,
    foreign and other frames among them and a queue that overflows."""
    links = [link_to(FakeDevice(), LinkOptions(max_queued=60)) for _ in range(2)]
    s = links[0]._last_rx_seq + 1
    assert links[1]._last_rx_seq + 1 == s
    pong = P.encode(P.Pong(re_seq=7, token=1, uptime_ms=5), s + 20)
    bad = bytearray(_telemetry_frames(s + 27, 1)[0])
    bad[5] ^= 0x40
    reads = [
        _telemetry_frames(s, 20),  # in order
        [pong, *_telemetry_frames(s + 21, 5)],  # with a reply among them
        [bytes(bad), *_telemetry_frames(s + 28, 4)],  # after a damaged frame
        _telemetry_frames(s + 40, 6),  # after a gap
        _telemetry_frames(s + 43, 6),  # repeats some
        _telemetry_frames(s + 49, 70),  # more than the queue holds
        [bytes(bad)],  # a damaged frame alone, then good ones in the next read
        _telemetry_frames(s + 119, 3),
        _telemetry_frames(s + 122, 3, version=P.PROTOCOL_VERSION + 1),  # another version
        _telemetry_frames(s + 125, 1) + [b"\x00"],  # one, and an empty frame
        _telemetry_frames(0xFFFE, 4),  # a jump back, then the seq wraps
    ]
    one, two = [], []
    for chunk in reads:
        links[0]._feed(b"".join(chunk))
        for frame in chunk:
            links[1]._feed(frame)
        one += [repr(m) for m in links[0].drain()]
        two += [repr(m) for m in links[1].drain()]
        assert links[0].counters.as_dict() == links[1].counters.as_dict()
    assert one == two and len(one) == 20 + 5 + 4 + 6 + 3 + 60 + 3 + 1 + 4
    c = links[0].counters
    assert c.dropped and c.duplicates and c.crc_errors and c.rejected and c.seq_resets and c.resyncs
    assert c.unsolicited_overflow and c.stale_replies


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_garbage_dropped_and_flipped_bytes_never_deliver_a_wrong_message(seed):
    dev = FakeDevice(episode_samples=200, telemetry_period_s=0.005)
    impair = Impair(seed, flip=0.002, drop=0.002, garbage=0.002, repeat=0.02)
    link = link_to(dev, LinkOptions(retries=6), impair=impair)
    answered = timeouts = 0
    for token in range(300):
        try:
            pong = link.request(P.Ping(token=token))
        except LinkTimeout:
            timeouts += 1
            continue
        assert isinstance(pong, P.Pong) and pong.token == token
        answered += 1
    link.request(trajectory(5))
    link.request(P.Start())
    try:
        link.wait_for(P.EpisodeResult, timeout_s=5.0)
    except LinkTimeout:
        pass  # the result itself may be lost on this link; what arrived must be right
    sent = {m.sample_index: m for m in dev.sent if isinstance(m, P.Telemetry)}
    got = [m for m in link.drain() if isinstance(m, P.Telemetry)]
    assert got and all(sent[m.sample_index] == m for m in got)
    idx = [m.sample_index for m in got]
    assert idx == sorted(set(idx))  # in order, none twice
    c = link.counters
    assert answered > 250 and impair.damaged > 0
    assert c.crc_errors + c.framing_errors > 0 and c.dropped > 0 and c.duplicates > 0
    assert c.resyncs > 0 and c.retries > 0
    # host -> device is clean here, so every PING arrived; retries were never executed again
    assert dev.executed["PING"] - c.keepalives == 300


def test_an_unsolicited_hello_after_open_is_a_counted_reboot():
    dev = FakeDevice()
    link = link_to(dev)
    dev.seq = 0
    dev.send(dev.hello(P.RE_SEQ_UNSOLICITED))
    assert isinstance(link.wait_for(P.Hello, timeout_s=0.1), P.Hello)
    assert link.counters.reboots == 1 and link.counters.duplicates == 0
    assert isinstance(link.request(P.Ping(token=9)), P.Pong)


def test_a_reply_from_a_device_that_reboots_into_another_schema_is_refused():
    dev = FakeDevice()
    link = link_to(dev)
    dev.schema_hash ^= 0xFF
    dev.send(dev.hello(P.RE_SEQ_UNSOLICITED))
    with pytest.raises(DeviceMismatch):
        link.wait_for(P.Hello, timeout_s=0.1)


def test_only_host_commands_can_be_requested():
    link = link_to(FakeDevice())
    with pytest.raises(FlaplabError, match="not a host command"):
        link.request(P.Ack())


# ------------------------------------------------------------------ over a pseudo-terminal
def test_over_a_pseudo_terminal_open_by_path_request_and_read_telemetry():
    with PtyDevice(lambda: FakeDevice(episode_samples=20, telemetry_period_s=0.002)) as pty:
        with Link.open(pty.path) as link:
            assert link.name == pty.path and link.info.schema_hash == P.SCHEMA_HASH
            assert link.request(P.Ping(token=77)).token == 77
            link.request(trajectory(4))
            link.request(P.Start())
            result = link.wait_for(P.EpisodeResult, timeout_s=5.0)
            assert result.episode_id == 4
            tele = [m.sample_index for m in link.drain() if isinstance(m, P.Telemetry)]
            assert tele == [10 * i for i in range(20)]


def test_over_a_pseudo_terminal_a_silent_device_times_out_naming_the_path():
    with PtyDevice(lambda: FakeDevice(mute=True)) as pty:
        with pytest.raises(HelloTimeout, match=f"no HELLO from {pty.path} within 0.3 s"):
            Link.open(pty.path, LinkOptions(hello_timeout_s=0.3))


def test_over_a_pseudo_terminal_a_wrong_protocol_version_is_refused():
    with PtyDevice(lambda: FakeDevice(protocol_version=3, header_version=3)) as pty:
        with pytest.raises(DeviceMismatch, match=f"{pty.path} speaks protocol version 3"):
            Link.open(pty.path)


def test_over_a_pseudo_terminal_a_noisy_stream_delivers_only_right_messages():
    impair = Impair(11, flip=0.003, drop=0.003, garbage=0.003)
    with PtyDevice(lambda: FakeDevice(), impair=impair) as pty:
        with Link.open(pty.path, LinkOptions(retries=8, reply_timeout_s=0.05)) as link:
            for token in range(60):
                try:
                    assert link.request(P.Ping(token=token)).token == token
                except LinkTimeout:
                    pass
            c = link.counters
            assert c.crc_errors + c.framing_errors > 0 and impair.damaged > 0


def test_opening_a_port_that_does_not_exist_names_it():
    with pytest.raises(FlaplabError, match="cannot open /dev/does-not-exist"):
        Link.open("/dev/does-not-exist")
