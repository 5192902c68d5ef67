"""Test witness: a wire-configured scratch SIL device's LOAD_TRAJECTORY verdict
(sil_validate_trajectory), against which the host's flaplab.core_validator is proven.

    from device_verdict import validate_trajectory
    check = validate_trajectory(1.0, q1_coeffs, q2_coeffs)            # default config limits
    check = validate_trajectory(1.0, q1, q2, config={"q1_limit_rad": 1.5})
    check.ok, check.code (NackCode or None), check.detail_index, check.detail_value

This runs the compiled firmware core's LOAD_TRAJECTORY rules (SPEC rule 8, in its order, in
float32 as on the board) on a scratch SIL device, so the host can prove that its own
out-of-bounds decision agrees with the firmware's. Coefficients are per axis, rad: a0, a1, b1,
..., up to 17 values (both axes the same length). `config` holds SET_CONFIG fields (any subset;
the others keep the core's defaults); it is applied to the scratch device as the host would
(a SET_CONFIG frame), and a config the device refuses raises ValueError naming the field.
The episode-id rules (duplicate, stale, queue) are not part of this check. The host itself
decides with flaplab.core_validator; this lives with the tests.
"""

from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass

import numpy as np

from flaplab import protocol as P
from flaplab_sim import rig
from flaplab_sim.sil.native import SilDevice

_lock = threading.Lock()
_devices: dict[tuple, SilDevice] = {}


@dataclass(frozen=True)
class TrajectoryCheck:
    code: P.NackCode | None  # None when valid
    detail_index: int
    detail_value: float

    @property
    def ok(self) -> bool:
        return self.code is None


def _device(config: dict | None) -> SilDevice:
    key = tuple(sorted((config or {}).items()))
    dev = _devices.get(key)
    if dev is not None:
        return dev
    dev = SilDevice(rig.RigPlant(rig.RigParams()))
    dev.run(1)
    dev.tx()
    if config:
        dec = P.FrameDecoder()
        dev.rx(P.encode(P.GetConfig(), seq=1))
        dev.run(2)
        cfg = _reply(dev, dec)
        values = {k: getattr(cfg, k) for k in P.SetConfig.__dataclass_fields__}
        unknown = set(config) - set(values)
        if unknown:
            raise ValueError(f"unknown config fields {sorted(unknown)}")
        values.update(config)
        dev.rx(P.encode(P.SetConfig(**values), seq=2))
        dev.run(2)
        reply = _reply(dev, dec)
        if not isinstance(reply, P.Ack):
            names = list(P.SetConfig.__dataclass_fields__)
            field = names[reply.detail_index] if 0 <= reply.detail_index < len(names) else "?"
            raise ValueError(
                f"the firmware refuses this config: {reply.code.name} at field {field}"
            )
    _devices[key] = dev
    return dev


def _reply(dev: SilDevice, dec):
    for ev in dec.feed(dev.tx()):
        if ev.status is P.FrameStatus.FRAME_READY:
            msg = P.decode_message(ev.frame, sender="device")
            if getattr(msg, "re_seq", 0xFFFF) != 0xFFFF:
                return msg
    raise RuntimeError("the scratch SIL device did not answer")


def validate_trajectory(
    frequency_hz: float, q1_coeffs, q2_coeffs, *, config: dict | None = None
) -> TrajectoryCheck:
    """The firmware's verdict on a trajectory (see the module docstring)."""
    q1 = np.ascontiguousarray(q1_coeffs, dtype=np.float32).reshape(-1)
    q2 = np.ascontiguousarray(q2_coeffs, dtype=np.float32).reshape(-1)
    if q1.size != q2.size or not 1 <= q1.size <= 17:
        raise ValueError(
            f"need 1..17 coefficients per axis, the same on both (got {q1.size}, {q2.size})"
        )
    with _lock:
        dev = _device(config)
        idx = ctypes.c_int16(-1)
        val = ctypes.c_float(0.0)
        fp = ctypes.POINTER(ctypes.c_float)
        code = dev.lib.sil_validate_trajectory(
            dev.handle,
            ctypes.c_float(frequency_hz),
            q1.ctypes.data_as(fp),
            q2.ctypes.data_as(fp),
            q1.size,
            ctypes.byref(idx),
            ctypes.byref(val),
        )
    return TrajectoryCheck(
        None if code == 0 else P.NackCode(code), int(idx.value), float(val.value)
    )
