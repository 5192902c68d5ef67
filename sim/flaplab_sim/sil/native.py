"""ctypes binding of the SIL library (build/sil/libflaplab_sil.so, firmware/sil/sil_api.h).

    dev = SilDevice(RigPlant(RigParams().with_sensor(1.0), seed=1))
    dev.rx(frame_bytes); dev.run(6500, tx_threshold=1); reply = dev.tx()

`SilDevice` owns one sil_device and keeps its plant (the numba cfunc's context array) alive. The
per-tick path is C++: sil_run ticks the firmware core and calls the plant's cfunc once per tick,
without coming back to Python. From a checkout, `load_library()` runs `make -s -C <root> sil-lib`
once per process (make decides whether the library is stale) and loads it; an installed package
loads the library its build put into the package.
"""

from __future__ import annotations

import ctypes
import subprocess
import threading
from pathlib import Path

from .. import rig
from ..errors import SimError
from ..paths import PACKAGED_SIL_LIBRARY, build_dir, has_checkout, source_root

PLANT_FN = ctypes.CFUNCTYPE(
    None,
    ctypes.POINTER(ctypes.c_double),
    ctypes.c_double,
    ctypes.c_double,
    ctypes.c_double,
    ctypes.POINTER(ctypes.c_double),
)


class TickRecord(ctypes.Structure):
    """sil_tick_record: what one tick did (SI units)."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("q1_meas_rad", ctypes.c_double),
        ("q1_ref_rad", ctypes.c_double),
        ("q2_cmd_rad", ctypes.c_double),
        ("u_counts", ctypes.c_double),
        ("state", ctypes.c_uint32),
        ("faults", ctypes.c_uint32),
    ]


_lock = threading.Lock()
_lib: ctypes.CDLL | None = None


def library_path() -> Path:
    if not has_checkout():
        return PACKAGED_SIL_LIBRARY
    return build_dir() / "sil" / "libflaplab_sil.so"


def load_library(build: bool = True) -> ctypes.CDLL:
    """The SIL library, built through make first (once per process) unless build is False."""
    global _lib
    with _lock:
        if _lib is not None:
            return _lib
        if build and has_checkout():
            root = source_root()
            proc = subprocess.run(
                ["make", "-s", "-C", str(root), "sil-lib"], capture_output=True, text=True
            )
            if proc.returncode != 0:
                raise SimError(
                    f"cannot build the SIL library (make -C {root} sil-lib failed):\n"
                    + (proc.stderr or proc.stdout).strip()[-2000:]
                )
        path = library_path()
        if not path.is_file():
            raise SimError(f"the SIL library {path} does not exist (run `make sil-lib`)")
        lib = ctypes.CDLL(str(path))
        dev_p = ctypes.c_void_p
        sigs = {
            "sil_create": (
                dev_p,
                [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_double, ctypes.c_float],
            ),
            "sil_destroy": (None, [dev_p]),
            "sil_reset": (None, [dev_p, ctypes.c_double]),
            "sil_loop_rate_hz": (ctypes.c_double, [dev_p]),
            "sil_ticks": (ctypes.c_uint64, [dev_p]),
            "sil_rx": (ctypes.c_size_t, [dev_p, ctypes.c_char_p, ctypes.c_size_t]),
            "sil_tx_pending": (ctypes.c_size_t, [dev_p]),
            "sil_tx": (ctypes.c_size_t, [dev_p, ctypes.c_char_p, ctypes.c_size_t]),
            "sil_run": (
                ctypes.c_uint64,
                [
                    dev_p,
                    ctypes.c_uint64,
                    ctypes.c_size_t,
                    ctypes.POINTER(TickRecord),
                    ctypes.c_size_t,
                ],
            ),
            "sil_last": (None, [dev_p, ctypes.POINTER(TickRecord)]),
            "sil_poll": (None, [dev_p]),
            "sil_resting": (ctypes.c_int, [dev_p]),
            "sil_watchdog_ms": (ctypes.c_uint32, [dev_p]),
            "sil_run_active": (ctypes.c_uint64, [dev_p, ctypes.c_uint64, ctypes.c_size_t]),
            "sil_rx_room": (ctypes.c_size_t, [dev_p]),
            "sil_take_restart": (
                ctypes.c_int,
                [dev_p, ctypes.POINTER(ctypes.c_uint32), ctypes.POINTER(ctypes.c_uint32)],
            ),
            "sil_restart_plant": (None, [dev_p, ctypes.c_double]),
            "sil_restart_flag": (ctypes.c_void_p, [dev_p]),
            "sil_validate_trajectory": (
                ctypes.c_int,
                [
                    dev_p,
                    ctypes.c_float,
                    ctypes.POINTER(ctypes.c_float),
                    ctypes.POINTER(ctypes.c_float),
                    ctypes.c_size_t,
                    ctypes.POINTER(ctypes.c_int16),
                    ctypes.POINTER(ctypes.c_float),
                ],
            ),
        }
        for name, (res, args) in sigs.items():
            fn = getattr(lib, name)
            fn.restype = res
            fn.argtypes = args
        _lib = lib
        return lib


class SilDevice:
    """One SIL device: the firmware core + SIL board layer, in lockstep with `plant`.

    The device boots as the board does (HELLO queued). Its clock is `ticks` at `loop_rate_hz`; it
    moves only in `run`. Close it (or use it as a context manager) to free the native device.
    """

    def __init__(
        self,
        plant: rig.RigPlant,
        gravity_gain_counts: float | None = None,
        *,
        step_fn_address: int | None = None,
        step_ctx: ctypes.Array | None = None,
    ) -> None:
        """`plant` is the rig the device drives. Benchmarks that time the firmware core alone pass
        `step_fn_address` (a sil_plant_step_fn, e.g. a replay of recorded measurements) and its
        context `step_ctx` instead of the rig model's step; `plant` then gives only the first
        measurement and the default gravity gain."""
        self.lib = load_library()
        self.plant = plant
        gain = (
            plant.params.gravity_gain_counts if gravity_gain_counts is None else gravity_gain_counts
        )
        self.gravity_gain_counts = float(gain)
        if step_fn_address is None:
            self._fn_addr = ctypes.c_void_p(rig.plant_step_cfunc.address)
            self._ctx = plant.ctx_pointer
        else:
            if step_ctx is None:
                raise SimError("step_fn_address needs its step_ctx")
            self._fn_addr = ctypes.c_void_p(step_fn_address)
            self._ctx = ctypes.cast(step_ctx, ctypes.POINTER(ctypes.c_double))
            self._ctx_keep = step_ctx
        self._dev = self.lib.sil_create(
            self._fn_addr, self._ctx, plant.q1_meas_rad, ctypes.c_float(self.gravity_gain_counts)
        )
        if not self._dev:
            raise SimError("sil_create failed (out of memory?)")
        self.loop_rate_hz = float(self.lib.sil_loop_rate_hz(self._dev))
        self._buf = ctypes.create_string_buffer(1 << 16)
        self._run = self.lib.sil_run
        self._run_active = self.lib.sil_run_active
        self._pending = self.lib.sil_tx_pending
        self._tx = self.lib.sil_tx
        self._rx = self.lib.sil_rx
        self._poll = self.lib.sil_poll
        self._take_restart = self.lib.sil_take_restart
        self._restart_key = (ctypes.c_uint32(), ctypes.c_uint32())
        self._restart_refs = tuple(ctypes.byref(v) for v in self._restart_key)
        #: the device's "SIL_RESTART waiting" byte, read in place (no native call per poll):
        #: nonzero while one waits for take_restart
        self.restart_flag = ctypes.c_uint8.from_address(self.lib.sil_restart_flag(self._dev))
        self._ticks = int(self.lib.sil_ticks(self._dev))  # mirrored: no ctypes call per query
        # Device bytes appear only in a tick, a poll, a boot or a reset: until one of those ran
        # since the last tx() emptied the device, tx() answers b"" without a native call.
        self._tx_maybe = True

    def close(self) -> None:
        if self._dev:
            self.lib.sil_destroy(self._dev)
            self._dev = None

    def __enter__(self) -> SilDevice:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    @property
    def handle(self):
        if not self._dev:
            raise SimError("the SIL device is closed")
        return self._dev

    @property
    def ticks(self) -> int:
        """The simulated clock, in ticks of loop_rate_hz."""
        return self._ticks

    @property
    def time_s(self) -> float:
        return self.ticks / self.loop_rate_hz

    def reset(self) -> None:
        """Power-cycle the board: the core restarts, the plant keeps its physical state."""
        self.lib.sil_reset(self.handle, self.plant.q1_meas_rad)
        self._ticks = int(self.lib.sil_ticks(self._dev))
        self._tx_maybe = True

    def rx(self, data: bytes) -> int:
        """Host -> device bytes; returns how many the device accepted."""
        if not data:
            return 0
        h = self._dev
        if not h:
            raise SimError("the SIL device is closed")
        return self._rx(h, bytes(data), len(data))

    def tx_pending(self) -> int:
        if not self._tx_maybe:
            return 0
        return int(self._pending(self.handle))

    def tx(self) -> bytes:
        """All device -> host bytes waiting (b"" if none). One native call when they fit the
        buffer (the common case), so the per-frame host path stays short."""
        h = self._dev
        if not h:
            raise SimError("the SIL device is closed")
        if not self._tx_maybe:
            return b""
        buf = self._buf
        got = self._tx(h, buf, len(buf))
        if got < len(buf):
            self._tx_maybe = False
            # typeshed types a slice of a ctypes array as a list; of a c_char array it is bytes
            return buf[:got] if got else b""  # type: ignore[return-value]
        out = bytearray(buf.raw)
        while got == len(buf):
            got = self._tx(h, buf, len(buf))
            out += buf[:got]  # type: ignore[arg-type]  # bytes (see above)
        self._tx_maybe = False
        return bytes(out)

    def run(self, max_ticks: int, tx_threshold: int = 0, trace: ctypes.Array | None = None) -> int:
        """Run up to max_ticks ticks, stopping after a tick that leaves >= tx_threshold bytes
        pending (0: never early). Returns the ticks run."""
        if max_ticks <= 0:
            return 0
        h = self._dev
        if not h:
            raise SimError("the SIL device is closed")
        if trace is None:
            ran = self._run(h, max_ticks, tx_threshold, None, 0)
        else:
            ran = self._run(h, max_ticks, tx_threshold, trace, len(trace))
        self._ticks += ran
        self._tx_maybe = True
        return ran

    def run_active(self, max_ticks: int, tx_threshold: int = 0) -> int:
        """run(), but only while the device is not resting (sil_resting): 0 if it rests now."""
        if max_ticks <= 0:
            return 0
        h = self._dev
        if not h:
            raise SimError("the SIL device is closed")
        ran = self._run_active(h, max_ticks, tx_threshold)
        self._ticks += ran
        self._tx_maybe = True
        return ran

    def poll(self) -> None:
        """The firmware's loop() work without a tick: commands answered, events queued."""
        h = self._dev
        if not h:
            raise SimError("the SIL device is closed")
        self._poll(h)
        self._tx_maybe = True

    def resting(self) -> bool:
        """IDLE, HOLD with nothing queued, or FAULT at rest or with its effort cut (sil_api.h
        sil_resting)."""
        return bool(self.lib.sil_resting(self.handle))

    def watchdog_ms(self) -> int:
        return int(self.lib.sil_watchdog_ms(self.handle))

    def rx_room(self) -> int:
        """Bytes the device's receive buffer takes now."""
        return int(self.lib.sil_rx_room(self.handle))

    def take_restart(self) -> tuple[int, int] | None:
        """(episode, attempt) of a SIL_RESTART the core accepted since the last call, once; the
        caller starts the plant of that key and calls restart_plant before the next tick."""
        h = self._dev
        if not h:
            raise SimError("the SIL device is closed")
        if not self.restart_flag.value:  # the common case: none waits
            return None
        if not self._take_restart(h, *self._restart_refs):
            return None
        episode, attempt = self._restart_key
        return int(episode.value), int(attempt.value)

    def restart_plant(self, q1_meas_rad: float) -> None:
        """The restarted plant's first measurement (see take_restart)."""
        self.lib.sil_restart_plant(self.handle, float(q1_meas_rad))

    def last(self) -> TickRecord:
        rec = TickRecord()
        self.lib.sil_last(self.handle, ctypes.byref(rec))
        return rec
