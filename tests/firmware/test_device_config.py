"""The device config declared once (messages.toml [[config]]) is what the firmware does: the
SIL boots with the declared defaults, accepts every range's edge and refuses just beyond it
with BAD_VALUE naming that field, and the host's fields are the wire's."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from fwlib import SilDevice

from flaplab import protocol as P
from flaplab.experiments import ControllerSettings
from flaplab.protocol.device_config import CONFIG_FIELD_NAMES, CONFIG_FIELDS

SPEC = {c.name: c for c in P.SCHEMA.config}


def f32_next(x: float, toward: float) -> float:
    return float(np.nextafter(np.float32(x), np.float32(toward)))


def bound_value(dev_info, bound) -> float:
    if bound.ref is None:
        return bound.number
    return float(np.float32(getattr(dev_info, bound.ref)) * np.float32(bound.factor))


def edge_cases():
    """(field, bound, the direction out of the range) for each end of each declared range."""
    for c in P.SCHEMA.config:
        for bound, outward in ((c.lo, -math.inf), (c.hi, math.inf)):
            if bound is None:
                continue
            yield c.name, bound, outward


def test_set_config_and_config_carry_exactly_the_declared_fields_in_order():
    assert [f.name for f in P.SetConfig.SPEC.fields] == list(CONFIG_FIELD_NAMES)
    assert [f.name for f in P.Config.SPEC.fields] == ["re_seq", "flags", *CONFIG_FIELD_NAMES]
    assert [c.index for c in CONFIG_FIELDS] == list(range(len(CONFIG_FIELDS)))


def test_the_experiment_settings_are_the_config_fields_the_action_space_does_not_set():
    names = [f.name for f in dataclasses.fields(ControllerSettings)]
    assert names == [c.name for c in CONFIG_FIELDS if c.host != "action"]
    assert {c.name for c in CONFIG_FIELDS if c.host == "action"} == {"q1_limit_rad", "q2_limit_rad"}


def test_the_device_boots_with_the_declared_defaults():
    with SilDevice(gravity_gain=0.0) as dev:
        dev.run(1)
        got = dev.request(P.GetConfig())
    for c in CONFIG_FIELDS:
        want = float(np.float32(c.default)) if c.type == "f32" else c.default
        assert getattr(got, c.name) == want, c.name


@pytest.mark.parametrize(("name", "bound", "outward"), list(edge_cases()))
def test_a_range_edge_is_accepted_when_closed_and_the_value_beyond_is_bad_value(
    name, bound, outward
):
    c = SPEC[name]
    with SilDevice() as dev:
        dev.run(1)
        info = dev.take(P.Hello)[0]
        base = dev.request(P.GetConfig())
        values = {k: getattr(base, k) for k in CONFIG_FIELD_NAMES}
        edge = bound_value(info, bound)
        if c.type == "f32":
            beyond = f32_next(edge, outward)
        else:
            beyond = int(edge) + (1 if outward > 0 else -1)
            edge = int(edge)
        if c.rate_product_max is not None and outward > 0:  # the product bound is the tighter
            edge = min(edge, f32_next(c.rate_product_max / info.loop_rate_hz, 0.0))
        at_edge = dev.request(P.SetConfig(**{**values, name: edge}))
        if bound.open:
            assert isinstance(at_edge, P.Nack) and at_edge.detail_index == c.index
        else:
            assert isinstance(at_edge, P.Ack), (name, edge, at_edge)
        if c.type != "f32" and not 0 <= beyond <= 0xFFFF:
            return  # the wire type cannot say it
        past = dev.request(P.SetConfig(**{**values, name: beyond}))
        assert isinstance(past, P.Nack), (name, beyond)
        assert past.code == P.NackCode.BAD_VALUE and past.detail_index == c.index


@pytest.mark.parametrize("name", [c.name for c in CONFIG_FIELDS if c.type == "f32"])
def test_a_non_finite_float_is_bad_value_naming_its_field(name):
    with SilDevice() as dev:
        dev.run(1)
        base = dev.request(P.GetConfig())
        values = {k: getattr(base, k) for k in CONFIG_FIELD_NAMES}
        got = dev.request(P.SetConfig(**{**values, name: math.nan}))
    assert isinstance(got, P.Nack) and got.code == P.NackCode.BAD_VALUE
    assert got.detail_index == SPEC[name].index
