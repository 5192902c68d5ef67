"""The firmware core's own trajectory validator, called from the host (ctypes, one batch call).

    from flaplab.core_validator import DeviceLimits, validate
    v = validate(DeviceLimits(q1_limit_rad=math.pi, q2_limit_rad=math.pi / 2), freq, q1, q2)
    v.code[i] (0 = accepted, else the NACK code), v.detail_index, v.detail_value,
    v.q1_bound_rad, v.q2_bound_rad (rule 12's whole-period bounds, float32)

This is not a copy of the firmware's rule: it *is* the firmware's rule. `validate` runs
firmware/lib/flaplab_core/src/validate.cpp (LOAD_TRAJECTORY's checks, SPEC rule 8 in its order,
float32 as on the board), built natively as build/host/libflaplab_validator.so by
`make validator-lib` (firmware/host/validator_api.h). In a checkout the library is built through
make the first time a process needs it (make decides whether it is stale), so a changed core is
what the host asks; an installed flaplab carries it in its package (setup.py).

Arrays: frequency_hz shape (n,); q1 and q2 coefficients shape (n, 17) in the wire layout
(a0, a1, b1, ..., a8, b8; shorter rows are zero-padded), radians. Everything is rounded to
float32 on the way in, exactly as the wire rounds it.
"""

from __future__ import annotations

import ctypes
import math
import subprocess
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import FlaplabError
from .paths import PACKAGE_DIR, checkout_root

#: Coefficients per axis on the wire (a0 + 8 harmonic pairs).
COEFFS_PER_AXIS = 17

_lock = threading.Lock()
_lib: ctypes.CDLL | None = None


class _Limits(ctypes.Structure):
    _fields_ = [
        ("q1_limit_rad", ctypes.c_float),
        ("q2_limit_rad", ctypes.c_float),
        ("freq_min_hz", ctypes.c_float),
        ("freq_max_hz", ctypes.c_float),
        ("harmonics_capacity", ctypes.c_int32),
    ]


@dataclass(frozen=True)
class DeviceLimits:
    """What the device judges a trajectory against. None switches a rule off (an axis without a
    position limit, or no known frequency range): it becomes +inf / [-inf, inf] for the core."""

    q1_limit_rad: float | None = None
    q2_limit_rad: float | None = None
    freq_range_hz: tuple[float, float] | None = None
    harmonics_capacity: int = 8

    def _struct(self) -> _Limits:
        inf = math.inf
        lo, hi = self.freq_range_hz if self.freq_range_hz is not None else (-inf, inf)
        return _Limits(
            inf if self.q1_limit_rad is None else self.q1_limit_rad,
            inf if self.q2_limit_rad is None else self.q2_limit_rad,
            lo,
            hi,
            int(self.harmonics_capacity),
        )


@dataclass(frozen=True)
class Verdicts:
    """The core's verdict on each trajectory of a batch (arrays of length n)."""

    code: np.ndarray  # uint8: 0 = accepted, else the NACK code of the first rule broken
    detail_index: np.ndarray  # int16
    detail_value: np.ndarray  # float32
    q1_bound_rad: np.ndarray  # float32
    q2_bound_rad: np.ndarray  # float32


#: Where a wheel of flaplab carries the library (setup.py builds and copies it there).
PACKAGED_LIBRARY = PACKAGE_DIR / "libflaplab_validator.so"


def library_path() -> Path:
    """build/host/ of the checkout, or the packaged copy of an installed flaplab."""
    root = checkout_root()
    return PACKAGED_LIBRARY if root is None else root / "build" / "host" / PACKAGED_LIBRARY.name


def load_library() -> ctypes.CDLL:
    """The validator library, built through make first (once per process) in a checkout."""
    global _lib
    with _lock:
        if _lib is not None:
            return _lib
        root = checkout_root()
        if root is not None:
            try:
                proc = subprocess.run(
                    ["make", "-s", "-C", str(root), "validator-lib"],
                    capture_output=True,
                    text=True,
                )
            except OSError as exc:
                raise FlaplabError(
                    f"cannot build the firmware's trajectory validator (make: {exc}); "
                    "run `make validator-lib` in the checkout"
                ) from None
            if proc.returncode != 0:
                raise FlaplabError(
                    f"cannot build the firmware's trajectory validator (make -C {root} "
                    "validator-lib failed): "
                    + (proc.stderr or proc.stdout).strip().splitlines()[-1][-300:]
                )
        path = library_path()
        if not path.is_file():
            raise FlaplabError(f"{path} does not exist (run `make validator-lib`)")
        lib = ctypes.CDLL(str(path))
        if lib.flv_coeffs_per_axis() != COEFFS_PER_AXIS:
            raise FlaplabError(f"{path} does not use {COEFFS_PER_AXIS} coefficients per axis")
        lib.flv_validate_batch.restype = None
        lib.flv_validate_batch.argtypes = [
            ctypes.POINTER(_Limits),
            ctypes.c_uint8,
            ctypes.c_uint8,
            ctypes.c_size_t,
            *([ctypes.c_void_p] * 8),
        ]
        _lib = lib
        return lib


def _wire_rows(coeffs, n: int, what: str) -> np.ndarray:
    c = np.asarray(coeffs, dtype=np.float32)
    if c.ndim == 1:
        c = c[None, :]
    if c.ndim != 2 or c.shape[0] != n or c.shape[1] > COEFFS_PER_AXIS:
        raise ValueError(f"{what}: need shape ({n}, <= {COEFFS_PER_AXIS}), got {c.shape}")
    out = np.zeros((n, COEFFS_PER_AXIS), dtype=np.float32)
    out[:, : c.shape[1]] = c
    return out


def validate(
    limits: DeviceLimits,
    frequency_hz,
    q1_coeffs_rad,
    q2_coeffs_rad,
    *,
    unrecorded_half_periods: int = 1,
    recorded_periods: int = 1,
) -> Verdicts:
    """The core's verdict on n trajectories in one call (see the module docstring)."""
    f = np.ascontiguousarray(np.atleast_1d(frequency_hz), dtype=np.float32)
    n = f.shape[0]
    q1 = _wire_rows(q1_coeffs_rad, n, "q1 coefficients")
    q2 = _wire_rows(q2_coeffs_rad, n, "q2 coefficients")
    out = Verdicts(
        np.zeros(n, np.uint8),
        np.zeros(n, np.int16),
        np.zeros(n, np.float32),
        np.zeros(n, np.float32),
        np.zeros(n, np.float32),
    )
    lib = load_library()
    lim = limits._struct()
    lib.flv_validate_batch(
        ctypes.byref(lim),
        int(unrecorded_half_periods),
        int(recorded_periods),
        n,
        *(a.ctypes.data for a in (f, q1, q2)),
        *(a.ctypes.data for a in (out.code, out.detail_index, out.detail_value)),
        out.q1_bound_rad.ctypes.data,
        out.q2_bound_rad.ctypes.data,
    )
    return out
