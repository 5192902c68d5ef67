"""The SIL library's C ABI (firmware/sil/sil_api.h) as the sim side uses it."""

from __future__ import annotations

from fwlib import RATE_HZ, SilDevice

from flaplab import protocol as P
from flaplab_sim.rig import matched_gains


def load(dev: SilDevice, episode_id: int, freq=2.0, uhp=1, rp=1):
    q1 = [0.0] * 17
    q2 = [0.0] * 17
    q1[0], q1[1], q1[4] = 0.1, 0.4, 0.1
    q2[2] = 0.5
    return dev.request(
        P.LoadTrajectory(
            episode_id=episode_id,
            frequency_hz=freq,
            unrecorded_half_periods=uhp,
            recorded_periods=rp,
            reserved=0,
            q1_coeffs_rad=q1,
            q2_coeffs_rad=q2,
        )
    )


def episode(seed_q1: float = 0.0):
    with SilDevice(q1_initial=seed_q1) as dev:
        dev.run(1)
        assert isinstance(dev.take(P.Hello)[0], P.Hello)
        assert isinstance(load(dev, 1), P.Ack)
        assert isinstance(dev.request(P.Start()), P.Ack)
        trace = []
        for _ in range(30):
            recs = dev.run(500, trace=True)
            trace.extend((r.tick, r.q1_meas_rad, r.q1_ref_rad, r.u_counts, r.state) for r in recs)
            dev.request(P.Ping(token=0))
        return dev.take(P.EpisodeResult), trace, dev


def test_a_whole_episode_runs_and_tracks_on_the_rig_plant():
    results, trace, _ = episode()
    assert len(results) == 1
    r = results[0]
    assert r.status == P.ResultStatus.COMPLETE
    assert r.sample_count == round(RATE_HZ / 2.0)
    # a 0.4 rad, 2 Hz flap under the default 6 Hz loop (no feedforward): lags, but follows
    assert r.max_tracking_error_rad < 0.2
    assert r.sum_abs_u_q8 > 0


def test_two_runs_are_identical_bit_for_bit():
    r1, t1, _ = episode()
    r2, t2, _ = episode()
    assert r1 == r2
    assert t1 == t2


def test_the_trace_has_one_record_per_tick_and_the_clock_moves_only_in_sil_run():
    with SilDevice() as dev:
        assert dev.lib.sil_ticks(dev.dev) == 0
        assert dev.lib.sil_loop_rate_hz(dev.dev) == RATE_HZ
        recs = dev.run(10, trace=True)
        assert [r.tick for r in recs] == list(range(1, 11))
        assert dev.lib.sil_ticks(dev.dev) == 10
        last = dev.last()
        assert last.tick == 10


def test_run_stops_early_once_enough_bytes_are_pending():
    with SilDevice() as dev:
        dev.send(P.GetStatus())
        done = dev.lib.sil_run(dev.dev, 1000, 1, None, 0)
        assert done == 1  # the HELLO of boot is pending after the first tick
        assert dev.lib.sil_tx_pending(dev.dev) > 0


def test_the_receive_buffer_is_bounded_like_the_board():
    with SilDevice() as dev:
        data = b"\x01" * 10000
        assert dev.lib.sil_rx(dev.dev, data, len(data)) == 4096


def test_reset_reboots_the_core_and_says_hello_again():
    with SilDevice() as dev:
        dev.run(2)
        dev.take()
        assert isinstance(load(dev, 5), P.Ack)
        dev.lib.sil_reset(dev.dev, 0.0)
        dev.run(2)
        assert len(dev.take(P.Hello)) == 1
        st = dev.status()
        assert st.queued == 0 and st.state == P.State.IDLE


def test_the_sil_default_gravity_gain_is_the_one_given_at_create():
    with SilDevice(gravity_gain=12.5) as dev:
        dev.run(1)
        cfg = dev.request(P.GetConfig())
        assert cfg.gravity_gain_counts == 12.5
        assert cfg.effort_limit_counts == 115.0


def test_the_firmware_default_gains_are_the_placeholder_rigs_matched_gains():

    with SilDevice() as dev:
        dev.run(1)
        cfg = dev.request(P.GetConfig())
    for name, value in matched_gains().items():
        if name != "gravity_gain_counts":  # the board's own default, given at sil_create
            assert getattr(cfg, name) == P.to_f32(value), name  # the same float32
