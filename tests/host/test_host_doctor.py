"""flaplab.doctor on the SIL (the whole run that passes, cheaply) and its pieces: the AS5047's
DIAAGC read as the doctor names it, and the noise of q1 at rest with the wing's slow motion
taken out. The injected board faults are tests/sim/test_samd21_doctor.py (the emulated image)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flaplab import protocol as P
from flaplab.doctor import describe_diaagc, diagnose, rest_noise_rad
from flaplab.link import Link


def test_the_doctor_passes_the_sil_in_order_and_restores_its_config():
    with Link.open("sil://?rest=run") as link:
        fields = P.SetConfig.__dataclass_fields__
        before = link.request(P.GetConfig())
        checks = diagnose(link)
        after = link.request(P.GetConfig())
        state = link.request(P.GetStatus()).state
    assert [c.name for c in checks] == [
        "hello", "loop", "encoder", "calibration", "direction", "gravity", "servo", "overruns"
    ]  # fmt: skip
    assert all(c.ok for c in checks), [c for c in checks if not c.ok]
    assert "measured 6500.0 Hz" in checks[1].detail
    assert "moved q1 +" in checks[4].detail
    assert {k: getattr(after, k) for k in fields} == {k: getattr(before, k) for k in fields}
    assert state == P.State.IDLE


def test_the_doctor_fails_a_gravity_gain_far_from_the_one_it_measures_and_says_which():
    with Link.open("sil://?rest=run") as link:
        cfg = link.request(P.GetConfig())
        values = {k: getattr(cfg, k) for k in P.SetConfig.__dataclass_fields__}
        link.request(P.SetConfig(**{**values, "gravity_gain_counts": 0.0}))
        checks = {c.name: c for c in diagnose(link)}
        after = link.request(P.GetConfig())
    gravity = checks["gravity"]
    assert not gravity.ok
    assert "configured 0.0" in gravity.detail
    assert "set gravity_gain_counts=5" in gravity.advice  # ~55.9 on the SIL's rig
    assert after.gravity_gain_counts == 0.0  # the doctor restores what it found


@pytest.mark.parametrize(
    "diag, fine, says",
    [
        (0x0180, True, "AGC 128/255"),
        (0x0100 | 0x0800 | 0xFF, False, "MagL: magnet too weak"),
        (0x0100 | 0x0400, False, "MagH: magnet too strong"),
        (0x0100 | 0x0200 | 0x40, False, "COF: CORDIC overflow"),
        (0x0080, False, "LF clear"),
    ],
)
def test_diaagc_is_named_flag_by_flag(diag, fine, says):
    ok, text = describe_diaagc(diag)
    assert ok is fine and says in text


def test_rest_noise_ignores_a_slow_swing_but_not_encoder_noise():
    ticks = np.arange(40) * 13.0  # ~2 ms apart at 6.5 kHz
    t = ticks / 6500.0
    swing = 0.8 * np.sin(2 * math.pi * 1.2 * t + 0.3)  # a wing still swinging after a runaway
    assert rest_noise_rad(ticks, swing) < math.radians(0.01)
    noise = np.random.default_rng(1).normal(0.0, math.radians(0.5), len(t))
    assert rest_noise_rad(ticks, swing + noise) > math.radians(0.3)
