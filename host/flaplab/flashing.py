"""Flashing the Mechaduino without PlatformIO: the SAMD21's SAM-BA bootloader through bossac.

The board runs our image (USB CDC, Arduino's VID 0x2341 / PID 0x804D). Opening its port at
1200 baud and dropping DTR makes the Arduino SAMD core reset into the bootloader (the "1200-baud
touch"); the bootloader enumerates as a new serial port (PID 0x004D, on Linux usually the same
/dev/ttyACM name after a disconnect). bossac then writes the image at the application offset
0x2000 (the first 8 KB hold the bootloader), verifies it and resets into it. A double tap on
the reset button also enters the bootloader, when the image on the board does not answer.

Each step is a function so it can be tested up to the device: `touch_1200` against a pty,
`wait_for_bootloader_port` with a port lister, `bossac_command` as the exact argument list.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import serial
from serial.tools import list_ports as serial_list_ports

from .errors import FlaplabError

APP_OFFSET = 0x2000
ARDUINO_VID = 0x2341
BOOTLOADER_PIDS = (0x004D,)  # SAM-BA bootloader of the Arduino Zero / Mechaduino
APP_PIDS = (0x804D, 0x824D)  # our image (native USB)
BOSSA_HINT = "install bossac (Debian/Ubuntu: apt-get install bossa-cli) or PlatformIO Core"


def list_serial_ports() -> list[str]:
    """The serial ports the OS shows now (device paths)."""
    return sorted(p.device for p in serial_list_ports.comports())


def find_board_ports() -> tuple[list[str], list[str]]:
    """(ports of our image, ports of the bootloader), by the Arduino VID/PIDs."""
    app, boot = [], []
    for p in serial_list_ports.comports():
        if p.vid != ARDUINO_VID:
            continue
        if p.pid in BOOTLOADER_PIDS:
            boot.append(p.device)
        elif p.pid in APP_PIDS:
            app.append(p.device)
    return sorted(app), sorted(boot)


def touch_1200(port: str, settle_s: float = 0.4) -> None:
    """Open PORT at 1200 baud, drop DTR and close it: the Arduino SAMD core then resets into its
    bootloader. A port that cannot carry DTR (a pty) still gets the baud rate and the close."""
    try:
        s = serial.Serial(port, 1200)
    except (OSError, serial.SerialException) as e:
        raise FlaplabError(f"cannot open {port} for the 1200-baud touch: {e}") from None
    try:
        s.dtr = False
    except (OSError, serial.SerialException):
        pass  # closing drops DTR anyway (HUPCL)
    finally:
        s.close()
    time.sleep(settle_s)


def wait_for_bootloader_port(
    before: Sequence[str],
    previous_port: str,
    list_ports: Callable[[], list[str]] = list_serial_ports,
    timeout_s: float = 10.0,
    poll_s: float = 0.25,
) -> str:
    """The port the bootloader came up on: a port that was not there at the previous poll (a
    board re-enumerating shows as leaving and coming back), else PREVIOUS_PORT if it is there at
    the end. Raises FlaplabError when none appears within TIMEOUT_S."""
    seen = set(before)
    deadline = time.monotonic() + timeout_s
    now: list[str] = list(before)
    while time.monotonic() < deadline:
        now = list_ports()
        fresh = [p for p in now if p not in seen]
        if fresh:
            return fresh[0]
        seen = set(now)
        time.sleep(poll_s)
    if previous_port in now:
        return previous_port
    raise FlaplabError(
        f"no bootloader port appeared within {timeout_s:g} s after the 1200-baud touch on "
        f"{previous_port}; double-tap the board's reset button and pass the port it shows "
        "(--port), or check the cable"
    )


def bossac_command(bossac: str, port: str, image: Path) -> list[str]:
    """bossac's arguments: erase from the application offset, write, verify, reset."""
    return [
        bossac,
        f"--port={port}",
        "--usb-port=1",
        f"--offset={APP_OFFSET:#x}",
        "--erase",
        "--write",
        "--verify",
        "--reset",
        str(image),
    ]


def check_image(image: Path) -> None:
    """A readable, non-empty image that fits the flash after the bootloader."""
    if not image.is_file():
        raise FlaplabError(
            f"no firmware image at {image}; build it with `make firmware-image` (or pass --image)"
        )
    size = image.stat().st_size
    if size == 0 or size > 256 * 1024 - APP_OFFSET:
        raise FlaplabError(
            f"{image} is {size} bytes; an image for the SAMD21G18A is 1..{256 * 1024 - APP_OFFSET}"
        )
