"""The SIL reached the other ways: `flaplab sil` on a pty with a plain pyserial client,
in process through flaplab.link (with faults), and the firmware's validator from Python."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import serial
from sim_plain_client import PlainClient, matched_config, trajectory

import flaplab_sim  # noqa: F401  (registers sil://)
from device_verdict import validate_trajectory
from flaplab import protocol as P
from flaplab.link import Link

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def sil_pty():
    env = dict(os.environ, FLAPLAB_ROOT=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "flaplab.cli", "sil", "--seed", "2", "--speed", "4"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        path = proc.stdout.readline().strip()
        if not path:
            raise AssertionError(f"flaplab sil printed no path: {proc.stderr.read()}")
        yield path
    finally:
        proc.terminate()
        proc.wait(10)


def test_flaplab_sil_serves_a_whole_episode_to_a_plain_pyserial_client_on_a_pty(sil_pty):
    assert sil_pty.startswith("/dev/")
    with serial.Serial(sil_pty, timeout=0.1) as s:
        c = PlainClient(s, ping_every_s=0.03)  # 4x real time: the 500 ms watchdog is 125 ms here
        hello = c.request(P.GetInfo(), 2.0)
        assert isinstance(hello, P.Hello) and hello.device_kind == P.DeviceKind.SIL
        c.configure(**matched_config())
        assert isinstance(c.request(trajectory(1)), P.Ack)
        assert isinstance(c.request(P.Start()), P.Ack)
        res = c.wait_for(lambda m: isinstance(m, P.EpisodeResult), 5.0)
        assert res is not None and res.status == P.ResultStatus.COMPLETE
        assert res.sample_count == 6500 and res.fault_bits == 0
        assert sum(isinstance(m, P.Telemetry) for m in c.inbox) == res.telemetry_sent == 100


def test_flaplab_sil_timeline_records_the_devices_states_as_an_episode_runs(tmp_path):
    timeline = tmp_path / "timeline.jsonl"
    env = dict(os.environ, FLAPLAB_ROOT=str(ROOT))
    cmd = [sys.executable, "-m", "flaplab.cli", "sil", "--seed", "2", "--speed", "4"]
    proc = subprocess.Popen(
        [*cmd, "--timeline", str(timeline)], stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        with serial.Serial(proc.stdout.readline().strip(), timeout=0.1) as s:
            c = PlainClient(s, ping_every_s=0.03)
            c.configure(**matched_config())
            assert isinstance(c.request(trajectory(1)), P.Ack)
            assert isinstance(c.request(P.Start()), P.Ack)
            res = c.wait_for(lambda m: isinstance(m, P.EpisodeResult), 5.0)
            assert res is not None and res.status == P.ResultStatus.COMPLETE
            c.request(P.Stop())
            c.wait_for(lambda m: False, 0.5)  # STOPPING blends to rest (0.25 s at 4x)
    finally:
        proc.terminate()
        proc.wait(10)
    lines = [json.loads(line) for line in timeline.read_text().splitlines()]
    states = [P.State(line["state"]).name for line in lines]
    # faster than real time the SIL stands still in IDLE until START: its first tick is BLEND's
    assert states == ["BLEND", "SETTLE", "RECORD", "HOLD", "STOPPING", "IDLE"]
    assert all(line["faults"] == 0 for line in lines)
    # BLEND to the end of RECORD: the episode's ticks on the device's clock; the wall's in order
    ticks = res.episode_ticks / 6500.0
    assert lines[3]["device_s"] - lines[0]["device_s"] == pytest.approx(ticks, abs=0.01)
    assert [line["wall"] for line in lines] == sorted(line["wall"] for line in lines)


def test_flaplab_sil_refuses_a_timeline_it_cannot_write(tmp_path):
    env = dict(os.environ, FLAPLAB_ROOT=str(ROOT))
    out = subprocess.run(
        [sys.executable, "-m", "flaplab.cli", "sil", "--timeline", str(tmp_path / "no" / "t")],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert out.returncode != 0 and "--timeline" in out.stderr and not out.stdout


def _link(url):

    return Link.open(url)


def _episode_over_link(link, eid=1, start=True, **traj):
    values = {k: getattr(link.request(P.GetConfig()), k) for k in P.SetConfig.__dataclass_fields__}
    values.update(matched_config())
    link.request(P.SetConfig(**values))
    link.request(trajectory(eid, **traj))
    if start:
        link.request(P.Start())
    res = link.wait_for(P.EpisodeResult, timeout_s=20.0, where=lambda m: m.episode_id == eid)
    tel = [m for m in link.drain() if isinstance(m, P.Telemetry) and m.episode_id == eid]
    return res, tel


def test_a_whole_episode_over_the_in_process_port_with_flaplab_link():
    link = _link("sil://?seed=4&noise=1")
    assert link.info.device_kind == P.DeviceKind.SIL
    res, tel = _episode_over_link(link, recorded_periods=2)
    assert res.status == P.ResultStatus.COMPLETE and res.sample_count == 2 * 6500
    assert len(tel) == 200 and res.max_tracking_error_rad < 0.1
    assert link.counters.crc_errors == 0 and link.counters.dropped == 0
    assert link.port.clock() >= res.episode_ticks / 6500


def test_link_reports_byte_faults_and_delivers_only_what_the_device_sent():
    clean = _link("sil://?seed=8")
    ref, ref_tel = _episode_over_link(clean, recorded_periods=4)
    link = _link("sil://?seed=8&drop=0.0005&corrupt=0.0005&delay=0.0005")
    res, tel = _episode_over_link(link, recorded_periods=4)
    c = link.counters
    stats = link.port.stats
    assert stats["to_host_dropped"] + stats["to_host_corrupted"] > 0
    assert c.crc_errors + c.framing_errors + c.dropped > 0
    assert (res.status, res.sample_count, res.sum_abs_u_q8, res.sum_u_q8, res.sum_u2_q16) == (
        ref.status,
        ref.sample_count,
        ref.sum_abs_u_q8,
        ref.sum_u_q8,
        ref.sum_u2_q16,
    )
    by_index = {m.sample_index: m for m in ref_tel}
    assert tel and all(m == by_index[m.sample_index] for m in tel)
    assert len(tel) < len(ref_tel)  # some telemetry was lost, none was invented


@pytest.mark.parametrize(
    "case, expect",
    [
        ("ok", None),
        ("coeff", P.NackCode.COEFF_BOUND),
        ("freq", P.NackCode.FREQ_RANGE),
        ("nan", P.NackCode.NOT_FINITE),
        ("peak", P.NackCode.Q1_LIMIT),
        ("q2", P.NackCode.Q2_LIMIT),
    ],
)
def test_the_firmwares_validator_is_callable_from_python(case, expect):
    q1 = [0.0] * 17
    q2 = [0.0] * 17
    f = 1.0
    q1[2] = 1.0
    if case == "coeff":
        q1[2] = 3.5
    elif case == "freq":
        f = 9.0
    elif case == "nan":
        q2[3] = math.nan
    elif case == "peak":
        q1[1], q1[2] = 2.5, 2.5  # each within bounds, together a 3.5 rad peak
    elif case == "q2":
        q2[0], q2[1] = 1.0, 1.0
    check = validate_trajectory(f, q1, q2)
    assert check.code is expect
    if expect is P.NackCode.Q1_LIMIT:
        assert check.detail_value == pytest.approx(math.hypot(2.5, 2.5), abs=0.01)


def test_the_validator_uses_a_given_config_and_refuses_a_bad_one():
    q1 = [0.0] * 17
    q1[2] = 1.0
    z = [0.0] * 17
    assert validate_trajectory(1.0, q1, z).ok
    assert not validate_trajectory(1.0, q1, z, config={"q1_limit_rad": 0.9}).ok
    with pytest.raises(ValueError, match="q1_limit_rad"):
        validate_trajectory(1.0, q1, z, config={"q1_limit_rad": -1.0})
    with pytest.raises(ValueError):
        validate_trajectory(1.0, q1[:5], z)
