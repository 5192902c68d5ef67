"""The emulated Mechaduino: the SAMD21 running the real image, its peripherals wired as on the
board, the A4954 + stepper and the AS5047 closing the loop through the one rig plant
(flaplab_sim.rig), the q2 servo fed by the servo pin's pulse width, and a USB host on the port.

    board = Board(plant)                   # build/firmware/firmware.elf by default
    board.run_ticks(6500)                  # one second of the control loop's clock
    board.host.write(frame); board.host.read()

Wiring (firmware/src/pins.h, shared hardware notes): IN1..IN4 = PA06, PA21, PA15, PA20; VREF A =
PA07 (TCC1/WO[1]), VREF B = PA08 (TCC0/WO[0]); AS5047 on SERCOM4 with CSn = PB09; the servo on
D10 = PA18 (TC3/WO[0] when muxed to function E, else the pin's GPIO level); LED PA17.

The plant steps once per control period, at each TC5 compare match (the instant the control
interrupt is raised), with the coil current in force then; between steps the encoder reads the
plant's state of the last step, as in the SIL. Before TC5 runs the plant is at rest.

`ImageDevice` wraps a Board behind the interface of flaplab_sim.sil.native.SilDevice, so the
sil:// port (sil://?board=image) drives the image exactly as it drives the core.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from .. import rig
from ..paths import build_dir
from . import cpu as cpu_mod
from .a4954 import POLE_PAIRS, StepperDrive
from .analog import Adc, Dac
from .as5047 import As5047
from .cpu import Image, Machine
from .gclk import Gclk
from .nvmctrl import Nvmctrl
from .pm import Pm
from .port import IoBusPort, Port
from .scs import Scs
from .sercom_spi import SercomSpi
from .sysctrl import Sysctrl
from .tc import Tc
from .tcc import Tcc
from .usb import USB_IRQ, UsbDevice
from .usbhost import UsbHost

CPU_HZ = 48_000_000
LOOP_PERIOD_CYCLES = 7385
TC3_IRQ, TC4_IRQ, TC5_IRQ = 18, 19, 20
BIT_IN = (1 << 6, 1 << 21, 1 << 15, 1 << 20)
PIN_SERVO = 18  # PA18
BIT_CS = 1 << 9  # PB09
SERVO_US_PER_RAD = 2000.0 / math.radians(270.0)  # DSS-M15S: 2000 us over 270 degrees
SERVO_CENTER_US = 1500.0


def default_image() -> Path:
    return build_dir() / "firmware" / "firmware.elf"


@dataclass
class BoardOptions:
    """How the emulated board differs from an ideal one (all off by default)."""

    magnet_offset_rad: float = 1.0  # the magnet's angle on the shaft at q1 = 0
    rotor_offset_rad: float = 0.0123  # where full step 0 sits, from q1 = 0
    usb_attach_s: float = 0.0  # when a host is plugged in (seconds of board time)
    reversed_coils: bool = False
    encoder_fault: str = "none"  # flaplab_sim.samd21.as5047.FAULTS
    seed: int = 0


def ideal_calibration_points(options: BoardOptions | None = None) -> tuple[int, ...]:
    """What a perfect calibration run measures on this board: the encoder's reading (u16 turns,
    14-bit x 4) at each of the 200 full steps k, where the rotor's electrical angle is k x 90
    degrees (SPEC §7's table points; flaplab.protocol.calib packs them into a blob)."""
    o = options or BoardOptions()
    points = []
    for k in range(200):
        q1 = k * (math.pi / 2) / POLE_PAIRS - o.rotor_offset_rad
        turns = (q1 + o.magnet_offset_rad) / (2 * math.pi)
        points.append((round(turns * 16384) % 16384) * 4)
    return tuple(points)


class Board:
    def __init__(
        self,
        plant: rig.RigPlant,
        image: Path | None = None,
        options: BoardOptions | None = None,
        flash: bytes | None = None,
    ) -> None:
        self.plant = plant
        self.options = options or BoardOptions()
        self.image = Image.load(image or default_image())
        m = Machine(self.image)
        self.m = m
        if flash is not None:
            m.uc.mem_write(0, flash)
        self.scs = Scs(m)
        m.attach(0xE000E000, self.scs)
        self.pm = Pm()
        self.sysctrl = Sysctrl()
        self.gclk = Gclk()
        self.nvm = Nvmctrl(m)
        self.port = Port()
        self.usb = UsbDevice(m)
        self.sercom4 = SercomSpi(m, "SERCOM4", 0x42001800)
        self.tcc0 = Tcc(m, "TCC0", 0x42002000)
        self.tcc1 = Tcc(m, "TCC1", 0x42002400)
        self.tc3 = Tc(m, "TC3", 0x42002C00, TC3_IRQ)
        self.tc4 = Tc(m, "TC4", 0x42003000, TC4_IRQ)
        self.tc5 = Tc(m, "TC5", 0x42003400, TC5_IRQ)
        for base, p in [
            (0x40000400, self.pm),
            (0x40000800, self.sysctrl),
            (0x40000C00, self.gclk),
            (0x41004000, self.nvm),
            (0x41004400, self.port),
            (0x41005000, self.usb),
            (0x42001800, self.sercom4),
            (0x42002000, self.tcc0),
            (0x42002400, self.tcc1),
            (0x42002C00, self.tc3),
            (0x42003000, self.tc4),
            (0x42003400, self.tc5),
            (0x42004000, Adc()),
            (0x42004800, Dac()),
        ]:
            m.attach(base, p)
        m.attach(0x60000000, IoBusPort(self.port))
        self.m.irq_lines = {
            USB_IRQ: self.usb.line,
            TC3_IRQ: self.tc3.line,
            TC4_IRQ: self.tc4.line,
            TC5_IRQ: self.tc5.line,
        }
        # the NVM calibration and serial-number rows: factory-erased calibration (the core uses
        # its defaults), a fixed serial number
        m.uc.mem_write(cpu_mod.NVM_ROWS_BASE, b"\xff" * cpu_mod.NVM_ROWS_BYTES)
        for addr, word in [(0x0080A00C, 0x464C4150), (0x0080A040, 0x4C414220),
                           (0x0080A044, 0x454D5521), (0x0080A048, 0x00000001)]:  # fmt: skip
            m.uc.mem_write(addr, word.to_bytes(4, "little"))
        # the encoder and its chip select
        self.encoder = As5047(self._encoder_angle, seed=self.options.seed)
        self.encoder.set_fault(self.options.encoder_fault)
        self.sercom4.slave = self.encoder
        self.port.on_change(1, self._port_b)
        # the driver and motor
        self.drive = StepperDrive(
            self.port.groups[0],
            lambda: self.tcc1.duty(1) * (self.tcc1.per + 1),
            lambda: self.tcc0.duty(0) * (self.tcc0.per + 1),
            BIT_IN,
            self.options.rotor_offset_rad,
        )
        self.drive.reversed_coils = self.options.reversed_coils
        # the servo pin as GPIO (a software pulse, e.g. the Arduino Servo library)
        self.gpio_pulses: list[tuple[int, int]] = []
        self._servo_rise: int | None = None
        self.port.on_change(0, self._port_a)
        # the plant steps at each TC5 match
        self.tc5.on_match = self._plant_step
        self._last_step: int | None = None
        self.q2_cmd_rad = 0.0
        self.plant_steps = 0
        # the host
        attach = int(round(self.options.usb_attach_s * CPU_HZ))
        self.host = UsbHost(m, self.usb, attach_at=attach)
        m.reset()

    # ---- wiring ----
    def _encoder_angle(self) -> float:
        return self.plant.q1_meas_rad + self.options.magnet_offset_rad

    def _port_b(self, old: int, new: int) -> None:
        if (old ^ new) & BIT_CS:
            self.encoder.select(not new & BIT_CS)

    def _port_a(self, old: int, new: int) -> None:
        bit = 1 << PIN_SERVO
        if (old ^ new) & bit and self.port.function(0, PIN_SERVO) is None:
            now = self.m.now
            if new & bit:
                self._servo_rise = now
            elif self._servo_rise is not None:
                self.gpio_pulses.append((self._servo_rise, now - self._servo_rise))
                self._servo_rise = None
                if len(self.gpio_pulses) > 4096:
                    del self.gpio_pulses[:2048]
                self._servo_update()

    def servo_pulses(self) -> list[tuple[int, int]]:
        """(start cycle, high cycles) of every servo frame seen: TC3's WO[0] when PA18 is muxed to
        the timer (function E), else the pin's GPIO level."""
        if self.port.function(0, PIN_SERVO) == 4:
            self.tc3._sync(self.m.now)
            return list(self.tc3.pulses)
        return list(self.gpio_pulses)

    def _servo_update(self) -> None:
        p = self.servo_pulses()
        if p:
            us = p[-1][1] / (CPU_HZ / 1e6)
            if 400.0 <= us <= 2600.0:  # a servo ignores what is not a servo pulse
                self.q2_cmd_rad = (us - SERVO_CENTER_US) / SERVO_US_PER_RAD

    def _plant_step(self, cycle: int) -> None:
        if self._last_step is None:
            self._last_step = cycle - LOOP_PERIOD_CYCLES
        dt = (cycle - self._last_step) / CPU_HZ
        self._last_step = cycle
        if self.port.function(0, PIN_SERVO) == 4:
            self._servo_update()
        u = self.drive.effort_counts(self.plant.state[0])
        self.plant.step(u, self.q2_cmd_rad, dt)
        self.plant_steps += 1

    # ---- running ----
    @property
    def cycles(self) -> int:
        return self.m.now

    def run_cycles(self, n: int) -> None:
        self.m.run_until(self.m.now + n)

    def run_ticks(self, n: int) -> None:
        self.m.run_until(self.m.now + n * LOOP_PERIOD_CYCLES)

    def flash_bytes(self) -> bytes:
        return bytes(self.m.uc.mem_read(0, cpu_mod.FLASH_BYTES))

    def symbol(self, name: str) -> tuple[int, int]:
        return self.image.symbols[name]


class ImageDevice:
    """A Board behind SilDevice's interface (ticks, run, rx, tx, reset, close), for SilPort.

    Its clock counts control periods (7,385 cycles); `run` stops after a period in which the host
    received at least tx_threshold bytes. rx() hands bytes to the host's serial driver (which
    sends them as bulk OUT packets as the device takes them), tx() returns what the host read.
    """

    def __init__(self, plant: rig.RigPlant, options: BoardOptions | None = None,
                 image: Path | None = None) -> None:  # fmt: skip
        self.plant = plant
        self.options = options or BoardOptions()
        self.image_path = image
        self.board = Board(plant, image, self.options)
        self.loop_rate_hz = CPU_HZ / LOOP_PERIOD_CYCLES
        self._tick0 = 0

    @property
    def ticks(self) -> int:
        return self._tick0 + self.board.cycles // LOOP_PERIOD_CYCLES

    @property
    def time_s(self) -> float:
        return self.ticks / self.loop_rate_hz

    def run(self, max_ticks: int, tx_threshold: int = 0, trace=None) -> int:
        if max_ticks <= 0:
            return 0
        start = self.ticks
        end = start + max_ticks
        host = self.board.host
        while self.ticks < end:
            target = (self.ticks + 1 - self._tick0) * LOOP_PERIOD_CYCLES
            self.board.m.run_until(target)
            if tx_threshold and len(host.rx) >= tx_threshold:
                break
        return self.ticks - start

    def rx(self, data: bytes) -> int:
        return self.board.host.write(bytes(data))

    def tx_pending(self) -> int:
        return len(self.board.host.rx)

    def tx(self) -> bytes:
        return self.board.host.read()

    def reset(self) -> None:
        """Power-cycle: the image restarts from its flash (the calibration area kept), the plant
        keeps its motion, the host enumerates the device again."""
        ticks = self.ticks
        flash = self.board.flash_bytes()
        self.board = Board(self.plant, self.image_path, self.options, flash=flash)
        self._tick0 = ticks

    def upload(self) -> None:
        """A new upload of the image (bossac's write: the whole application area rewritten from
        the ELF, the calibration area with it), then the board restarts. The plant keeps its
        motion."""
        ticks = self.ticks
        self.board = Board(self.plant, self.image_path, self.options)
        self._tick0 = ticks

    def close(self) -> None:
        pass
