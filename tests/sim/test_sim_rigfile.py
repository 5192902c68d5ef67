"""rig.toml: round trips, clear errors for missing or malformed files, and sil://?rig=FILE."""

from __future__ import annotations

import tomllib
from urllib.parse import quote

import pytest
import serial

import flaplab_sim  # noqa: F401  (registers sil://)
from flaplab_sim.identify import perturbed_rig
from flaplab_sim.rig import RigParams
from flaplab_sim.rigfile import RigFileError, dump_rig, dumps_rig, load_rig, params_from_dict


@pytest.mark.parametrize("params", [RigParams(), perturbed_rig(1), perturbed_rig(2)])
def test_a_rig_file_reads_back_to_the_same_parameters(tmp_path, params):
    path = tmp_path / "rig.toml"
    dump_rig(params, path, identification={"episodes": 3, "estimates": {"a": {"value": 1.5}}})
    assert load_rig(path) == params


def test_the_placeholder_rig_has_no_coulomb_friction_and_no_added_inertia():
    p = RigParams()
    assert p.q1_coulomb_friction_nm == 0.0 and p.q1_added_inertia_kg_m2 == 0.0


def _with(text: str, key: str, value: str | None) -> str:
    lines = []
    for line in text.splitlines():
        if line.startswith(f"{key} ="):
            if value is None:
                continue
            line = f"{key} = {value}"
        lines.append(line)
    return "\n".join(lines) + "\n"


GOOD = dumps_rig(RigParams())


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "no [params] table"),
        ("[params\nx = 1\n", "not valid TOML"),
        (_with(GOOD, "wing_mass_kg", None), "lacks wing_mass_kg"),
        (
            GOOD.replace("[params]", "[params]\nwing_colour = 1.0"),
            "unknown parameter(s) wing_colour",
        ),
        (_with(GOOD, "wing_mass_kg", '"heavy"'), "wing_mass_kg must be a number"),
        (_with(GOOD, "wing_mass_kg", "-0.1"), "wing_mass_kg must be >= 0"),
        (_with(GOOD, "drag_coefficient", "-1.0"), "drag_coefficient must be >= 0"),
        (_with(GOOD, "encoder_quantise", "1"), "encoder_quantise must be true or false"),
        (_with(GOOD, "wing_span_m", "nan"), "wing_span_m must be a finite number"),
    ],
)
def test_a_missing_or_malformed_rig_file_is_a_clear_error(tmp_path, text, message):
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(RigFileError) as err:
        load_rig(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_a_rig_file_that_does_not_exist_is_a_clear_error(tmp_path):
    with pytest.raises(RigFileError, match="does not exist"):
        load_rig(tmp_path / "nope.toml")


def test_the_sensor_fields_may_be_left_out():
    text = GOOD
    for key in ("encoder_quantise", "encoder_counts_per_rev", "encoder_noise_rad"):
        text = _with(text, key, None)

    assert params_from_dict(tomllib.loads(text)["params"]) == RigParams()


def test_sil_with_a_rig_file_simulates_that_rig_and_without_one_the_placeholder(tmp_path):
    truth = perturbed_rig(3)
    path = tmp_path / "my rig.toml"
    dump_rig(truth, path)

    port = serial.serial_for_url(f"sil://?seed=1&noise=1&rig={quote(str(path))}")
    try:
        assert port.plant.params == truth.with_sensor(1.0)
        assert port.device.gravity_gain_counts == pytest.approx(truth.gravity_gain_counts, rel=1e-6)
    finally:
        port.close()
    port = serial.serial_for_url("sil://?seed=1")
    try:
        assert port.plant.params == RigParams().with_sensor(0.0)
    finally:
        port.close()


@pytest.mark.parametrize(
    "query, message", [("rig=", "needs the path"), ("rig=/no/such.toml", "does not exist")]
)
def test_sil_with_a_bad_rig_file_fails_to_open_with_the_reason(query, message):
    with pytest.raises(serial.SerialException, match=message):
        serial.serial_for_url(f"sil://?{query}")
