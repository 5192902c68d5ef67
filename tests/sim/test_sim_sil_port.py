"""The SIL over its in-process pyserial port (sil://): episodes, determinism, the watchdog,
resets and injected byte faults."""

from __future__ import annotations

import math

import numpy as np
import pytest
import serial
from sim_plain_client import PlainClient, matched_config, trajectory

import flaplab_sim  # noqa: F401  (registers sil://)
from flaplab import protocol as P
from flaplab_sim import peer, rig
from flaplab_sim.sil.port import SilOptions, _Channel


def open_client(url: str, **cfg) -> PlainClient:
    port = serial.serial_for_url(url)
    c = PlainClient(port)
    hello = c.wait_for(lambda m: isinstance(m, P.Hello), 1.0)
    assert hello is not None and hello.device_kind == P.DeviceKind.SIL
    c.configure(**matched_config(**cfg))
    return c


def run_episode(c: PlainClient, episode_id: int = 1, start: bool = True, **traj):
    """Load (and START from IDLE; in HOLD a load starts by itself) and wait for the result."""
    t = trajectory(episode_id, **traj)
    assert isinstance(c.request(t), P.Ack)
    if start:
        assert isinstance(c.request(P.Start()), P.Ack)
    res = c.wait_for(lambda m: isinstance(m, P.EpisodeResult) and m.episode_id == episode_id, 20.0)
    tel = [m for m in c.inbox if isinstance(m, P.Telemetry) and m.episode_id == episode_id]
    return t, res, tel


def test_hello_says_sil_and_arrives_at_boot_without_advancing_time_when_not_read():
    port = serial.serial_for_url("sil://", timeout=0)
    assert port.clock() == 0.0
    assert port.read(100) == b""  # timeout 0: the clock does not move
    assert port.clock() == 0.0
    port.timeout = 0.1
    data = port.read(1)
    assert data and port.clock() < 0.01  # returned as soon as bytes were ready
    port.close()


def test_a_whole_episode_runs_with_telemetry_and_matches_the_scipy_peer():
    c = open_client("sil://?seed=3")
    t, res, tel = run_episode(c, frequency_hz=1.0)
    assert res.status == P.ResultStatus.COMPLETE and res.fault_bits == 0
    assert res.sample_count == 6500
    assert res.episode_ticks == 6500 + 3250 + 6500
    assert len(tel) == res.telemetry_sent == 100
    assert [m.sample_index for m in tel] == list(range(0, 6500, 65))
    assert max(abs(m.q1_rad - m.q1_ref_rad) for m in tel) < 0.1
    pe = peer.run_episode_scipy(
        t.q1_coeffs_rad, t.q2_coeffs_rad, 1.0, gains=peer.PidfGains.matched()
    )
    assert res.sum_abs_u_q8 / 256 / 6500 == pytest.approx(pe.integral_abs_u, rel=0.1)
    assert res.sum_u2_q16 / 65536 / 6500 == pytest.approx(pe.integral_u2, rel=0.2)
    assert c.port.clock() == pytest.approx(res.episode_ticks / 6500, abs=0.2)


def _results(url: str):
    c = open_client(url)
    out = []
    for eid in (1, 2):
        _, res, tel = run_episode(c, eid, eid == 1, frequency_hz=0.8 + 0.4 * eid, q1_amp_rad=0.5)
        out.append((res, [(m.sample_index, m.q1_rad, m.u_counts) for m in tel]))
    return out


def test_two_runs_with_the_same_seed_give_identical_episode_results():
    a = _results("sil://?seed=11&noise=1")
    b = _results("sil://?seed=11&noise=1")
    c = _results("sil://?seed=12&noise=1")
    assert a == b
    assert [r for r, _ in a] != [r for r, _ in c]  # the seed does reach the sensor noise


def test_a_port_that_delivers_in_batches_gives_the_same_episodes_as_one_that_delivers_at_once():
    assert _results("sil://?seed=11&noise=1&deliver=batch") == _results("sil://?seed=11&noise=1")


def test_a_batch_read_runs_a_moving_device_to_its_timeout_and_returns_at_once_at_rest():
    c = open_client("sil://?seed=2&deliver=batch", watchdog_ms=10000)  # no keepalive here
    assert isinstance(c.request(trajectory(1, frequency_hz=1.0)), P.Ack)  # at rest: at once
    assert isinstance(c.request(P.Start()), P.Ack)
    port = c.port
    port.reset_input_buffer()
    port.timeout = 0.1
    t0 = port.clock()
    assert port.read(1) == b""  # the blend sends nothing: the read ends at its timeout, not later
    assert port.clock() - t0 == pytest.approx(0.1, abs=1e-3)
    port.advance(1.6)  # 1 s blend, half a period, then the recorded one: telemetry every 10 ms
    port.reset_input_buffer()
    port.timeout = 0.2
    t0 = port.clock()
    data = port.read(1) + port.read(port.in_waiting)
    assert port.clock() - t0 == pytest.approx(0.2, abs=1e-3)  # not at the first frame
    tel = [
        P.decode_message(e.frame)
        for e in P.FrameDecoder().feed(data)
        if e.status is P.FrameStatus.FRAME_READY
    ]
    assert len(tel) >= 19 and all(isinstance(m, P.Telemetry) for m in tel)
    port.advance(3.0)  # the episode ends: HOLD with nothing queued, at rest
    port.reset_input_buffer()
    t1 = port.clock()
    c.send(P.GetStatus())
    assert port.read(1) and port.clock() == t1  # the reply is there, the device rests: at once


@pytest.mark.parametrize(
    "url",
    ["sil://?seed=2&noise=1", "sil://?seed=2&noise=1&deliver=batch", "sil://?seed=2&delay=0.01"],
)
def test_read_some_is_a_read_of_one_byte_then_of_what_waits(url):
    """port.read_some(t) (what flaplab.link reads with) returns the bytes, at the clock, that
    read(1) with timeout t followed by read(in_waiting) return, through an episode."""
    ports = [serial.serial_for_url(url), serial.serial_for_url(url)]
    got: list[list] = [[], []]
    for k, timeout in enumerate([0.0, 0.01, 0.0, 0.2, 0.05, 0.1] * 20):
        if k % 3 == 0:  # a command (its reply waits at once), then reads that wait
            msg = P.Ping(k) if k else trajectory(1, frequency_hz=2.0)
            for port in ports:
                port.write(P.encode(msg, k + 1) + (P.encode(P.Start(), 999) if k == 0 else b""))
        for port, out in zip(ports, got, strict=True):
            if port is ports[0]:
                port.timeout = timeout
                data = port.read(1)
                if data:
                    data += port.read(port.in_waiting)
            else:
                data = port.read_some(timeout)
            out.append((data, port.clock(), port.ticks))
    assert got[0] == got[1]
    events = P.FrameDecoder().feed(b"".join(d for d, _c, _t in got[1]))
    telemetry = [e for e in events if e.frame is not None and e.frame.type == P.Telemetry.TYPE]
    assert len(telemetry) >= 20  # the episode ran and sent telemetry
    assert any(not d for d, _c, _t in got[1])  # and some reads found nothing in their wait
    for port in ports:
        port.close()


@pytest.mark.parametrize("deliver", ["first", "batch"])
def test_the_link_feeds_the_watchdog_every_keepalive_period_whatever_the_delivery(deliver):
    from flaplab.link import Link  # noqa: PLC0415

    link = Link.open(f"sil://?seed=3&deliver={deliver}")
    port, sent = link.port, []
    write = port.write
    port.write = lambda data: (sent.append(port.clock()), write(data))[1]
    link.request(trajectory(1, frequency_hz=1.0))
    link.request(P.Start())
    res = link.wait_for(P.EpisodeResult, timeout_s=10.0)
    assert res.status == P.ResultStatus.COMPLETE and port.clock() > 2.4
    gaps = [b - a for a, b in zip(sent, sent[1:], strict=False)]
    # watchdog_ms / 8, overshot by at most the link's shortest read and a tick
    assert max(gaps) <= link.keepalive_s + link.options.min_read_s + 1 / 6500
    assert link.counters.keepalives >= 2.4 / link.keepalive_s - 2
    link.close()


@pytest.mark.parametrize(
    ("url", "lossless"),
    [
        ("sil://?seed=3&deliver=batch", True),
        ("sil://?seed=3", True),
        ("sil://?seed=3&drop=0.0001", False),
        ("sil://?seed=3&silent_after=100", False),
        ("sil://?seed=3&reset_at=100", False),
    ],
)
def test_only_a_port_that_cannot_lose_a_frame_gets_a_keepalive_every_half_watchdog(url, lossless):
    from flaplab.link import Link  # noqa: PLC0415

    link = Link.open(url)
    assert link.port.lossless is lossless and link.lossless is lossless
    assert link.keepalive_s == pytest.approx(0.5 / (2 if lossless else 8))
    assert link.retry_s == pytest.approx(0.5 / 8)  # a request's try: the same either way
    link.close()


def test_the_keepalive_period_follows_the_watchdog_the_link_last_learnt():
    import dataclasses  # noqa: PLC0415

    from flaplab.link import Link  # noqa: PLC0415

    link = Link.open("sil://?seed=3&deliver=batch")
    assert link.keepalive_s == pytest.approx(0.25)  # watchdog_ms 500 / 2 (lossless)
    link.config = dataclasses.replace(link.config, watchdog_ms=1000)  # as a session sets it
    assert link.keepalive_s == pytest.approx(0.5)
    values = {k: getattr(link.config, k) for k in P.SetConfig.__dataclass_fields__}
    link.request(P.SetConfig(**dict(values, watchdog_ms=800)))
    assert link.keepalive_s == pytest.approx(0.4)
    sent: list[float] = []
    write = link.port.write
    link.port.write = lambda data: (sent.append(link.port.clock()), write(data))[1]
    link.pump(2.0)
    gaps = [b - a for a, b in zip(sent, sent[1:], strict=False)]
    assert len(gaps) >= 3 and all(0.4 <= g <= 0.4 + 2 / 6500 for g in gaps)
    link.close()


def test_over_a_lossless_port_the_watchdog_still_fires_when_the_host_stops_talking():
    from flaplab.link import Link  # noqa: PLC0415

    link = Link.open("sil://?seed=4&deliver=batch")
    assert link.lossless
    link.request(trajectory(1, frequency_hz=0.5, recorded_periods=8))
    link.request(P.Start())
    link.pump(2.0)  # the link talks: keepalives every 250 ms keep it moving
    assert P.State(link.request(P.GetStatus()).state) in P.MOVING_STATES
    t0 = link.port.clock()
    link.port.advance(0.6)  # the host says nothing for longer than watchdog_ms (500)
    fault = link.wait_for(P.Fault, timeout_s=0.1)
    assert fault.new_faults & (1 << P.FaultBit.WATCHDOG)
    status = link.request(P.GetStatus())
    assert status.faults & (1 << P.FaultBit.WATCHDOG) and link.port.clock() - t0 < 0.7
    link.close()


def test_the_watchdog_stops_the_trajectory_when_the_host_goes_silent():
    c = open_client("sil://?seed=1&silent_after=3.0")
    c.port.advance(0)
    assert isinstance(c.request(trajectory(1, frequency_hz=0.5, recorded_periods=8)), P.Ack)
    assert isinstance(c.request(P.Start()), P.Ack)
    fault = c.wait_for(lambda m: isinstance(m, P.Fault), 10.0)  # keeps pinging: lost after 3 s
    assert fault is not None and fault.new_faults & (1 << P.FaultBit.WATCHDOG)
    t_fault = c.port.clock()
    assert 3.0 < t_fault <= 3.0 + 0.5 + 0.02  # within watchdog_ms (500) of the last frame
    res = c.wait_for(lambda m: isinstance(m, P.EpisodeResult), 1.0, keepalive=False)
    assert res.status == P.ResultStatus.FAULTED
    assert c.port.stats["silent_lost"] > 0
    c.port.advance(2.0)  # soft stop to rest
    assert abs(c.port.device.last().q1_ref_rad) < 1e-3
    assert abs(c.port.plant.state[0]) < 0.1


def test_a_device_reset_at_a_given_time_reboots_with_hello():
    port = serial.serial_for_url("sil://?reset_at=1.0")
    c = PlainClient(port)
    assert c.wait_for(lambda m: isinstance(m, P.Hello), 0.5) is not None
    hello = c.wait_for(lambda m: isinstance(m, P.Hello), 2.0)
    assert hello is not None and port.clock() == pytest.approx(1.0, abs=0.01)
    assert port.stats["resets"] == 1


@pytest.mark.parametrize(
    "url",
    [
        "sil://?drop=0.002&seed=5",
        "sil://?corrupt=0.002&seed=6",
        "sil://?drop=0.001&corrupt=0.001&delay=0.001&seed=7",
    ],
)
def test_byte_faults_are_detected_and_never_turn_into_a_wrong_result(url):
    clean = open_client("sil://?seed=5")
    _, ref, ref_tel = run_episode(clean, 1, recorded_periods=4)
    c = PlainClient(serial.serial_for_url(url))
    c.wait_for(lambda m: isinstance(m, P.Hello), 1.0)
    for _ in range(20):  # retry until the config lands
        try:
            c.configure(**matched_config())
            break
        except (TimeoutError, AssertionError):
            continue
    t = trajectory(1, recorded_periods=4)
    for cmd in (t, P.Start()):
        for _ in range(20):
            try:
                if isinstance(c.request(cmd), P.Ack):
                    break
            except TimeoutError:
                continue
    res = None
    for _ in range(20):
        res = c.wait_for(lambda m: isinstance(m, P.EpisodeResult) and m.episode_id == 1, 2.0)
        if res is not None:
            break
        try:
            res = c.request(P.GetResult(episode_id=1))
            if isinstance(res, P.EpisodeResult):
                break
        except TimeoutError:
            continue
    s = c.port.stats
    assert sum(v for k, v in s.items() if k.startswith("to_")) > 0
    d = c.dec.counters
    if s["to_host_dropped"] + s["to_host_corrupted"] > 0:
        assert (
            d.crc_errors + d.cobs_errors + d.length_errors > 0
        )  # the damage was seen, not passed on
    assert isinstance(res, P.EpisodeResult)
    # the plant starts from the same rest, so what got through intact is exactly the clean run
    assert res.status == ref.status and res.sample_count == ref.sample_count
    assert (res.sum_abs_u_q8, res.sum_u_q8, res.sum_u2_q16, res.max_tracking_error_rad) == (
        ref.sum_abs_u_q8,
        ref.sum_u_q8,
        ref.sum_u2_q16,
        ref.max_tracking_error_rad,
    )
    clean_samples = {m.sample_index: m for m in ref_tel}
    got = [m for m in c.inbox if isinstance(m, P.Telemetry) and m.episode_id == 1]
    assert got and all(m == clean_samples[m.sample_index] for m in got)


def test_url_options_are_checked():
    assert SilOptions.from_url(
        "sil://?seed=3&noise=1&drop=0.1&delay_ms=5&silent_after=2"
    ) == SilOptions(seed=3, noise=1.0, drop=0.1, delay_ms=5.0, silent_after=2.0)
    for bad in (
        "sil://?dropp=0.1",
        "sil://?drop=2",
        "sil://?seed=x",
        "sil://?noise=-1",
        "sil://?q1=nan",
        "sil://?deliver=later",
    ):
        with pytest.raises(serial.SerialException):
            serial.serial_for_url(bad)


def test_fault_channel_is_chunking_invariant_and_keeps_byte_order():
    data = bytes(range(256)) * 40

    def through(chunks):
        ch = _Channel(np.random.SeedSequence(9), 0.05, 0.05, 0.01, 30)
        out = bytearray()
        now = 0
        for chunk in chunks:
            ch.push(chunk, now)
            now += 7
            out += ch.pop_ready(now)
        out += ch.pop_ready(10**9)
        return bytes(out), (ch.dropped, ch.corrupted, ch.delayed)

    whole = through([data])
    pieces = through([data[i : i + 37] for i in range(0, len(data), 37)])
    assert whole[0] == pieces[0] and whole[1] == pieces[1]
    assert 0 < whole[1][0] < 0.1 * len(data) and whole[1][1] > 0
    clean = _Channel(np.random.SeedSequence(9), 0.0, 0.0, 0.3, 30)
    for i in range(0, len(data), 100):
        clean.push(data[i : i + 100], i)
    assert clean.pop_ready(10**9) == data  # delays never reorder


@pytest.mark.parametrize("q1_0", [math.pi / 2, -math.pi / 2, 1.0, -2.5])
def test_the_firmwares_gravity_compensation_alone_holds_the_rig_with_zero_pid_gains(q1_0):
    # rest=run: it ticks at rest; it boots at rest hanging: no error, the integral stays 0
    port = serial.serial_for_url("sil://?rest=run")
    c = PlainClient(port)
    c.wait_for(lambda m: isinstance(m, P.Hello), 0.5)
    # the plant's reset teleports the wing: no runaway velocity limit is that fast
    c.configure(
        kp_counts_per_rad=0.0,
        ki_counts_per_rad_s=0.0,
        kd_counts_s_per_rad=0.0,
        runaway_velocity_rad_s=1000.0,
    )
    port.plant.reset(q1_0)  # then the wing is put at q1_0, at rest
    c.wait_for(lambda m: False, 1.0)  # IDLE for 1 s (pinging): only the gravity term acts
    # the firmware's fixed-point sine is good to ~1 %; without it the wing would fall ~1 rad
    assert abs(port.plant.state[0] - q1_0) < 0.05
    u = port.device.last().u_counts
    assert u == pytest.approx(
        rig.RigParams().gravity_gain_counts * math.sin(port.plant.state[0]), abs=1.0
    )
