"""flaplab flash: PlatformIO when installed, else bossac with the image `make firmware-image`
built. Tested up to the device: the 1200-baud touch and the bootloader-port wait against a pty,
the exact bossac command line, and one clear line for a missing tool, image or port."""

from __future__ import annotations

import os
import re
import termios
import threading
from pathlib import Path

import pytest

from flaplab import flashing
from flaplab.cli import main
from flaplab.commands import flash
from flaplab.errors import FlaplabError


@pytest.fixture
def pty_port():
    master, slave = os.openpty()
    name = os.ttyname(slave)
    os.close(slave)
    yield master, name
    os.close(master)


@pytest.fixture
def image(tmp_path) -> Path:
    path = tmp_path / "firmware.bin"
    path.write_bytes(b"\x00" * 4096)
    return path


@pytest.fixture
def no_pio(monkeypatch):
    monkeypatch.setattr(flash, "find_pio", lambda: None)


@pytest.fixture
def calls(monkeypatch):
    """Commands the flash command runs (none of them really run)."""
    seen: list[list[str]] = []

    def call(cmd):
        seen.append(list(cmd))
        return 0

    monkeypatch.setattr(flash.subprocess, "call", call)
    return seen


def test_the_touch_opens_the_port_at_1200_baud_and_closes_it(pty_port):
    master, name = pty_port
    before = termios.tcgetattr(master)
    assert before[4] != termios.B1200
    flashing.touch_1200(name, settle_s=0.0)
    after = termios.tcgetattr(master)
    assert after[4] == termios.B1200 and after[5] == termios.B1200
    os.close(os.open(name, os.O_RDWR | os.O_NOCTTY))  # closed again: it opens


def test_the_touch_on_a_port_that_does_not_exist_is_one_clear_error(tmp_path):
    with pytest.raises(FlaplabError, match="cannot open .* for the 1200-baud touch"):
        flashing.touch_1200(str(tmp_path / "ttyACM9"), settle_s=0.0)


def test_the_wait_returns_the_port_that_appears_after_the_touch(pty_port):
    _, name = pty_port
    appeared = threading.Event()
    threading.Timer(0.3, appeared.set).start()

    def lister():
        return ["/dev/ttyS0", name] if appeared.is_set() else ["/dev/ttyS0"]

    port = flashing.wait_for_bootloader_port(
        ["/dev/ttyS0", "/dev/ttyACM0"], "/dev/ttyACM0", lister, timeout_s=5.0, poll_s=0.05
    )
    assert port == name


@pytest.mark.parametrize(
    "polls,expected",
    [
        # the board leaves and comes back under the same name
        ([["/dev/ttyACM0"], [], [], ["/dev/ttyACM0"]], "/dev/ttyACM0"),
        # it comes back under another name
        ([["/dev/ttyACM0"], [], ["/dev/ttyACM1"]], "/dev/ttyACM1"),
        # it never left (no re-enumeration seen): the old port at the end
        ([["/dev/ttyACM0"]] * 3, "/dev/ttyACM0"),
    ],
)
def test_the_wait_follows_the_board_through_its_re_enumeration(polls, expected):
    seq = iter(polls)
    last = polls[-1]

    def lister():
        return next(seq, last)

    port = flashing.wait_for_bootloader_port(
        ["/dev/ttyACM0"], "/dev/ttyACM0", lister, timeout_s=0.3, poll_s=0.01
    )
    assert port == expected


def test_no_bootloader_port_is_one_clear_error_saying_what_to_do():
    with pytest.raises(FlaplabError, match="no bootloader port appeared.*double-tap") as info:
        flashing.wait_for_bootloader_port(
            ["/dev/ttyACM0"], "/dev/ttyACM0", lambda: [], timeout_s=0.1, poll_s=0.01
        )
    assert "\n" not in str(info.value)


def test_the_bossac_command_writes_at_the_application_offset_with_verify_and_reset(image):
    assert flashing.bossac_command("/usr/bin/bossac", "/dev/ttyACM0", image) == [
        "/usr/bin/bossac",
        "--port=/dev/ttyACM0",
        "--usb-port=1",
        "--offset=0x2000",
        "--erase",
        "--write",
        "--verify",
        "--reset",
        str(image),
    ]


def test_without_platformio_flash_touches_waits_and_runs_bossac(
    monkeypatch, pty_port, image, no_pio, calls, capsys
):
    master, name = pty_port
    monkeypatch.setattr(flash, "find_bossac", lambda: "/usr/bin/bossac")
    monkeypatch.setattr(flashing, "list_serial_ports", lambda: [name])
    monkeypatch.setattr(
        flashing, "wait_for_bootloader_port", lambda before, prev, **kw: "/dev/ttyACM7"
    )
    assert main(["flash", "--port", name, "--image", str(image)]) == 0
    assert termios.tcgetattr(master)[4] == termios.B1200  # the touch reached the port
    assert calls == [flashing.bossac_command("/usr/bin/bossac", "/dev/ttyACM7", image)]
    assert "calibrate" in capsys.readouterr().out  # the reminder that the table is gone


def test_a_port_already_in_the_bootloader_gets_no_touch(monkeypatch, image, no_pio, calls):
    monkeypatch.setattr(flash, "find_bossac", lambda: "bossac")
    monkeypatch.setattr(flashing, "touch_1200", lambda port: pytest.fail("touched"))
    assert main(["flash", "--port", "/dev/ttyACM3", "--bootloader", "--image", str(image)]) == 0
    assert calls == [flashing.bossac_command("bossac", "/dev/ttyACM3", image)]


@pytest.mark.parametrize(
    "have_bossac,image_name,match",
    [
        (False, "firmware.bin", "neither PlatformIO's `pio` nor `bossac`.*bossa-cli"),
        (True, "missing.bin", "no firmware image at .*make firmware-image"),
    ],
)
def test_a_missing_tool_or_image_is_one_clear_line_and_touches_nothing(
    monkeypatch, capsys, image, no_pio, calls, have_bossac, image_name, match
):
    monkeypatch.setattr(flash, "find_bossac", lambda: "bossac" if have_bossac else None)
    monkeypatch.setattr(flashing, "touch_1200", lambda port: pytest.fail("touched"))
    path = image.parent / image_name
    assert main(["flash", "--port", "/dev/ttyACM0", "--image", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert re.search(match, err)
    assert calls == []


def test_no_board_on_usb_and_no_port_is_one_clear_line(monkeypatch, capsys, image, no_pio, calls):
    monkeypatch.setattr(flash, "find_bossac", lambda: "bossac")
    monkeypatch.setattr(flashing, "find_board_ports", lambda: ([], []))
    assert main(["flash", "--image", str(image)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no Mechaduino found" in err and "--port" in err
    assert calls == []


def test_with_platformio_installed_flash_runs_its_upload(monkeypatch, calls):
    monkeypatch.setattr(flash, "find_pio", lambda: "/opt/pio")
    assert main(["flash", "--port", "/dev/ttyACM0"]) == 0
    assert calls[0][:2] == ["/opt/pio", "run"]
    assert calls[0][-4:] == ["-t", "upload", "--upload-port", "/dev/ttyACM0"]


def test_asking_for_platformio_without_it_says_how_to_get_it_in_one_line(no_pio, capsys):
    assert main(["flash", "--tool", "pio"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "PlatformIO" in err and "pio" in err
