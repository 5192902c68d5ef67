"""ctypes access to the firmware's native builds, for the tests of tests/firmware/.

    lib = core_lib()        build/firmware/libflaplab_core_test.so (core parts)
    dev = SilDevice()       build/sil/libflaplab_sil.so on the project's one rig plant
                            (flaplab_sim.rig: noise-free sensor, plant-matched gravity gain)
    dev.request(P.Ping(token=1)) -> the reply message; dev.run(ticks); dev.messages()

Both libraries are built through make first (make decides whether they are stale).
"""

from __future__ import annotations

import ctypes as C
import subprocess
from functools import cache
from pathlib import Path

import numpy as np

from flaplab import protocol as P
from flaplab_sim import rig
from flaplab_sim.sil import native
from flaplab_sim.sil.native import TickRecord  # noqa: F401  (re-exported for the tests)

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "build"
RATE_HZ = 6500.0


def _make(target: str) -> None:
    subprocess.run(["make", "-s", "-C", str(ROOT), target], check=True)


F32P = np.ctypeslib.ndpointer(np.float32, flags="C_CONTIGUOUS")
I32P = np.ctypeslib.ndpointer(np.int32, flags="C_CONTIGUOUS")
U32P = np.ctypeslib.ndpointer(np.uint32, flags="C_CONTIGUOUS")
U8P = np.ctypeslib.ndpointer(np.uint8, flags="C_CONTIGUOUS")


@cache
def core_lib() -> C.CDLL:
    _make("firmware-core-testlib")
    lib = C.CDLL(str(BUILD / "firmware" / "libflaplab_core_test.so"))
    lib.fl_eval_axis.argtypes = [F32P, U32P, C.c_int, I32P]
    lib.fl_eval_timeline.argtypes = [
        C.c_float,
        C.c_float,
        F32P,
        F32P,
        C.c_int,
        I32P,
        I32P,
        C.POINTER(C.c_uint32),
    ]
    lib.fl_eval_timeline.restype = C.c_uint32
    lib.fl_sin_q15.argtypes = [C.c_uint32]
    lib.fl_sin_q15.restype = C.c_int32
    lib.fl_smoothstep5_q16.argtypes = [C.c_uint32]
    lib.fl_smoothstep5_q16.restype = C.c_int32
    lib.fl_control_fx.argtypes = [F32P, C.c_float, I32P]
    lib.fl_pidf_run.argtypes = [F32P, C.c_float, I32P, I32P, C.c_int, I32P, U8P]
    lib.fl_validate.argtypes = [
        C.c_uint32,
        C.c_float,
        C.c_uint8,
        C.c_uint8,
        F32P,
        F32P,
        C.c_float,
        C.c_float,
        C.c_int,
        C.POINTER(C.c_int16),
        C.POINTER(C.c_float),
    ]
    lib.fl_validate.restype = C.c_int
    lib.fl_whole_period_bound.argtypes = [F32P]
    lib.fl_whole_period_bound.restype = C.c_float
    return lib


def sil_lib() -> C.CDLL:
    """The SIL library with the one ctypes binding of sil_api.h (flaplab_sim.sil.native)."""
    return native.load_library()


class SilDevice:
    """One SIL device on the rig plant of flaplab_sim.rig, with a host-side codec."""

    def __init__(self, q1_initial: float = 0.0, gravity_gain: float | None = None):
        self.lib = sil_lib()
        self.plant = rig.RigPlant(q1_rad=q1_initial)  # kept alive with the device
        if gravity_gain is None:
            gravity_gain = self.plant.params.gravity_gain_counts
        plant_fn = C.cast(rig.plant_step_cfunc.address, C.c_void_p)
        self.dev = self.lib.sil_create(
            plant_fn, self.plant.ctx_pointer, self.plant.q1_meas_rad, gravity_gain
        )
        assert self.dev, "sil_create failed"
        self.seq = 0
        self.decoder = P.FrameDecoder()
        self.inbox: list = []

    def close(self) -> None:
        if self.dev:
            self.lib.sil_destroy(self.dev)
            self.dev = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- bytes --
    def send_bytes(self, data: bytes) -> int:
        return self.lib.sil_rx(self.dev, data, len(data))

    def send(self, msg, seq: int | None = None) -> int:
        if seq is None:
            seq = self.seq
            self.seq = (self.seq + 1) & 0xFFFF
        self.send_bytes(P.encode(msg, seq=seq))
        return seq

    def drain(self) -> None:
        n = self.lib.sil_tx_pending(self.dev)
        if n:
            buf = C.create_string_buffer(n)
            got = self.lib.sil_tx(self.dev, buf, n)
            for ev in self.decoder.feed(buf.raw[:got]):
                if ev.status is P.FrameStatus.FRAME_READY:
                    self.inbox.append(
                        (
                            ev.frame.header.seq if hasattr(ev.frame, "header") else None,
                            P.decode_message(ev.frame, sender="device"),
                        )
                    )

    def run(self, ticks: int, trace: bool = False):
        recs = (TickRecord * ticks)() if trace else None
        done = self.lib.sil_run(self.dev, ticks, 0, recs, ticks if trace else 0)
        self.drain()
        return recs if trace else done

    def messages(self, cls=None) -> list:
        self.drain()
        out = [m for _, m in self.inbox if cls is None or isinstance(m, cls)]
        return out

    def take(self, cls=None) -> list:
        got = self.messages(cls)
        self.inbox = [(s, m) for s, m in self.inbox if not (cls is None or isinstance(m, cls))]
        return got

    def request(self, msg, seq: int | None = None, ticks: int = 2):
        """Send a command, run a couple of ticks, return the reply (the message answering it)."""
        s = self.send(msg, seq)
        self.run(ticks)
        for i, (_, m) in enumerate(self.inbox):
            if getattr(m, "re_seq", None) == s and not isinstance(m, (P.Telemetry, P.Fault)):
                del self.inbox[i]
                return m
        raise AssertionError(f"no reply to {msg!r}")

    def last(self) -> TickRecord:
        r = TickRecord()
        self.lib.sil_last(self.dev, C.byref(r))
        return r

    def status(self):
        return self.request(P.GetStatus())
