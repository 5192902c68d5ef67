"""The emulated image when things go wrong: USB not configured at boot, a host that stops
reading, encoder faults. The control interrupt and loop() must not care about the host, and a
bad encoder must cut the current."""

from __future__ import annotations

import numpy as np
import pytest
import serial
from samd21_image import image_path
from sim_plain_client import trajectory
from test_samd21_loop import calibrated_image
from unicorn import UC_HOOK_CODE

import flaplab_sim  # noqa: F401  (registers sil://)
from flaplab import protocol as P
from flaplab.link import Link

pytestmark = pytest.mark.slow
TC5_EXC = 16 + 20
RAM, RAM_BYTES = 0x20000000, 0x8000
STACK_FLOOR = 0x20007800  # the top 2 KB: the stack (the image's SP stays above it)


@pytest.fixture(scope="module", autouse=True)
def elf():
    return image_path()


class LoopCounter:
    """Counts entries into the image's loop()."""

    def __init__(self, board) -> None:
        self.n = 0
        addr = board.image.sym("loop") & ~1
        board.m.uc.hook_add(UC_HOOK_CODE, self._hit, begin=addr, end=addr)
        board.m.uc.ctl_flush_tb()

    def _hit(self, *_a) -> None:
        self.n += 1


def ram(board) -> np.ndarray:
    return np.frombuffer(bytes(board.m.uc.mem_read(RAM, RAM_BYTES)), dtype=np.uint8)


def changed_objects(board, before: np.ndarray, after: np.ndarray) -> dict[str, int]:
    """Changed bytes below the stack, by the symbol that holds them."""
    syms = [(a, s, n) for n, (a, s) in board.image.symbols.items() if RAM <= a < RAM + RAM_BYTES]
    out: dict[str, int] = {}
    for i in np.nonzero(before != after)[0]:
        a = RAM + int(i)
        if a >= STACK_FLOOR:
            continue
        name = next((n for s0, sz, n in syms if s0 <= a < s0 + max(sz, 1)), f"0x{a:08x}")
        out[name] = out.get(name, 0) + 1
    return out


def test_usb_not_configured_at_boot_leaves_loop_and_control_interrupt_running_and_memory_alone():
    port = serial.serial_for_url("sil://?board=image&usb_attach=1.0", timeout=0)
    board = port.device.board
    loops = LoopCounter(board)
    port.advance(0.5)
    tc5_0, loops_0, before = board.m.cycles.state.isr_count[TC5_EXC], loops.n, ram(board)
    port.advance(0.4)  # no host yet: every write the firmware tries is refused
    assert not board.host.configured
    ticks = board.m.cycles.state.isr_count[TC5_EXC] - tc5_0
    assert abs(ticks - 0.4 * 48e6 / 7385) <= 1  # the control interrupt kept its rate
    assert loops.n - loops_0 > 1000  # loop() kept running
    assert board.m.reg(__import__("unicorn").arm_const.UC_ARM_REG_SP) > STACK_FLOOR
    changed = changed_objects(board, before, ram(board))
    # only the clocks move: millis() and the core's tick counters; nothing else in RAM
    assert set(changed) <= {"_ulTickCount", "_ZN12_GLOBAL__N_16g_coreE"}, changed
    assert changed.get("_ZN12_GLOBAL__N_16g_coreE", 0) <= 8, changed
    # the host plugs in at 1 s: the link comes up as on a board
    link = Link.from_port(port, "sil://?board=image&usb_attach=1.0")
    assert link.info.device_kind == P.DeviceKind.BOARD
    assert link.request(P.GetStatus()).loop_overruns == 0
    link.close()


def test_a_host_that_stops_reading_blocks_neither_the_loop_nor_the_control_interrupt():
    with calibrated_image(blend_s=0.2) as link:
        board = link.port.device.board
        loops = LoopCounter(board)
        link.request(trajectory(1, frequency_hz=1.0))
        link.request(P.Start())  # telemetry streams from the record on (0.7 s)
        link.pump(0.8)
        st = board.m.cycles.state
        tc5_0, loops_0 = st.isr_count[TC5_EXC], loops.n
        board.host.reading = False  # nothing is read for 0.6 s (the link still sends keepalives)
        link.pump(0.6)
        ticks = st.isr_count[TC5_EXC] - tc5_0
        assert abs(ticks - 0.6 * 48e6 / 7385) <= 1
        assert loops.n - loops_0 > 1000
        board.host.reading = True  # the host comes back: the link recovers
        res = link.wait_for(P.EpisodeResult, timeout_s=5.0)
        assert res.status == P.ResultStatus.COMPLETE
        assert res.telemetry_sent + res.telemetry_dropped == 100  # each one sent or counted
        status = link.request(P.GetStatus())
        assert status.loop_overruns == 0 and status.faults == 0


def coil_current_a(board) -> float:
    ia, ib = board.drive.currents_a()
    return abs(ia) + abs(ib)


@pytest.mark.parametrize(
    "fault",
    ["parity", "error", "weak", "strong"],
)
def test_an_encoder_fault_latches_encoder_and_cuts_the_coil_current(fault):
    """The coils carry no current from the first tick with a bad frame (the core holds the
    effort at zero on it); ENCODER latches on the third in a row (kEncoderFaultTicks)."""
    with calibrated_image(blend_s=0.2) as link:
        board = link.port.device.board
        link.request(trajectory(1, frequency_hz=1.0))
        link.request(P.Start())
        link.pump(0.1)  # blending: the coils carry the effort
        assert coil_current_a(board) > 0
        # The fault arrives between two ticks (just after a handler returned); the handler that
        # runs next is the first to read a bad frame and must cut the current before it returns.
        board.m.cycles.trace(TC5_EXC, capacity=64)
        step = 7385 // 100  # cycles: the board alone, finer than the end of a handler
        while int(board.m.cycles.state.trace_n) == 0:
            board.m.run_until(board.m.now + step)
        board.encoder.set_fault(fault)
        cut_while = None  # how many handlers had returned since the fault when the cut came
        for _ in range(300):
            board.m.run_until(board.m.now + step)
            if coil_current_a(board) == 0.0:
                cut_while = int(board.m.cycles.state.trace_n) - 1
                break
        assert cut_while == 0, cut_while
        link.port.advance(3 / 6499.66)  # the third bad frame latches
        status = link.request(P.GetStatus())
        assert status.faults & (1 << P.FaultBit.ENCODER)
        link.port.advance(0.05)
        assert coil_current_a(board) == 0.0  # and it stays cut
