"""The real Mechaduino image on the emulated SAMD21: it boots through the Arduino core's init,
enumerates over the emulated USB, says HELLO, and `flaplab info` reads it like a board. An
access the emulator does not model stops it with the register's name."""

from __future__ import annotations

import argparse
import struct

import pytest
from samd21_image import image_path

from flaplab import cli
from flaplab import protocol as P
from flaplab.commands import sil
from flaplab.link import Link
from flaplab_sim import rig
from flaplab_sim.samd21 import regs
from flaplab_sim.samd21.analog import Adc
from flaplab_sim.samd21.board import Board
from flaplab_sim.samd21.cpu import Image, Machine
from flaplab_sim.samd21.scs import Scs
from flaplab_sim.sil.port import SilOptions


@pytest.fixture(scope="module")
def elf():
    return image_path()


def test_the_image_enumerates_as_the_arduino_zero_cdc_device_and_boots_the_loop_timer(elf):
    b = Board(rig.RigPlant(rig.RigParams()), image=elf)
    b.run_ticks(3250)  # half a second
    assert b.host.configured
    vid, pid = struct.unpack_from("<HH", b.host.descriptors["device"], 8)
    assert (vid, pid) == (0x2341, 0x804D)
    assert b.host.ep_in is not None and b.host.ep_out is not None
    assert b.sysctrl.cpu_clock_ok() and b.gclk.generator_is_48mhz(0)
    assert b.nvm.wait_states == 1  # what SystemInit sets for 48 MHz
    assert b.tc5.enabled and b.tc5.period_cycles() == 7385
    assert b.scs.priority(16 + 20) == 0  # TC5 alone at the top
    assert b.scs.priority(16 + 7) > 0  # USB below it
    # the control loop ran at its rate from setup() on: one plant step per TC5 period
    assert 3000 < b.plant_steps <= 3250


def test_hello_over_the_emulated_usb_names_a_board_at_the_images_loop_rate(elf):
    with Link.open("sil://?board=image") as link:
        assert link.info.device_kind == P.DeviceKind.BOARD
        assert abs(link.info.loop_rate_hz - 48e6 / 7385) < 0.01
        status = link.request(P.GetStatus())
        assert status.faults & (1 << P.FaultBit.NO_CALIBRATION)  # a fresh upload: no table


def test_flaplab_info_reads_the_emulated_image_like_a_board(elf, capsys):
    assert cli.main(["info", "sil://?board=image"]) == 0
    out = capsys.readouterr().out
    assert "device_kind              BOARD" in out
    assert "NO_CALIBRATION" in out
    assert "matches the device" in out


def _tiny_image(tmp_path, code: bytes) -> Image:
    """An image of a few instructions at the application offset (vectors: SP, reset)."""
    vec = struct.pack("<II", 0x20008000, 0x2009)
    return Image(tmp_path / "tiny.elf", [(0x2000, vec + code)], {}, [(0x2008, 0x2008 + len(code))])


@pytest.mark.parametrize(
    "addr, name",
    [
        (0x4200401A, "ADC_RESULT"),  # a register of a modelled peripheral that is not modelled
        (0x42003800, "TC6"),  # a peripheral that is not modelled at all
        (0x41002018, "DSU_DID"),
    ],
)
def test_a_read_of_an_unmodelled_register_stops_with_its_address_and_name(tmp_path, addr, name):
    # ldr r0, [pc, #4]; ldrh r1, [r0]; b . ; (pad) ; .word addr
    code = bytes.fromhex("0148") + bytes.fromhex("0188") + bytes.fromhex("fee7") + b"\0\0"
    code += struct.pack("<I", addr)
    m = Machine(_tiny_image(tmp_path, code))
    m.attach(0xE000E000, Scs(m))
    m.attach(0x42004000, Adc())
    m.reset()
    with pytest.raises(regs.Unmodelled) as e:
        m.run_until(1000)
    assert f"0x{addr:08x}" in str(e.value) and name in str(e.value)


def test_register_names_come_from_the_device_headers():
    assert regs.name_of(0x42003418) == "TC5_COUNT16_CC0"
    assert regs.name_of(0x42001828) == "SERCOM4_SPI_DATA"
    assert regs.name_of(0x41004418) == "PORT_OUTSET0"


def test_flaplab_sil_image_serves_the_image():
    parser = argparse.ArgumentParser()
    sil.add_arguments(parser)
    url = sil.url_of(parser.parse_args(["--image", "--seed", "2"]))
    assert "board=image" in url and "seed=2" in url
    with pytest.raises(ValueError, match="needs board=image"):
        SilOptions.from_url("sil://?encoder_fault=parity")
