"""A small fake of a flaplab device behind the flaplab.link.Link interface, for the rig's logic.

It speaks in flaplab.protocol message objects (no bytes: the codec and link have their own tests)
and simulates the device rules the rig relies on (SPEC §5-§6.4): episode ids (duplicate
ACK, EPISODE_STALE), a 2-slot queue, START only at rest, chaining and HOLD, the episode timeline
on a simulated clock that moves only while the host waits, the last 4 results for GET_RESULT,
latched faults and CLEAR_FAULTS, a level-1 fault's soft stop (blend_s: CLEAR_FAULTS before
its end leaves STOPPING, where LOAD queues and START begins the next episode; started_in records
the state each START came in), SET_CONFIG only at rest. Its effort is a simple law
u = K * q1_ref(t) so integrals are known in closed form by the tests.

Injections: drop_result_of (ids whose unsolicited result is lost), fault_in (id -> fault bit, the
episode ends FAULTED), lose_reply_of_load (ids whose LOAD is executed but whose ACK the link
"gives up" on: LinkTimeout after execution), nack_load (id -> NackCode name),
watchdog_in_hold_after (ids after whose result the device, holding, latches WATCHDOG: a host
busy too long between episodes), dead (every request times out: a link too bad to use),
swing_until (the wing swings until this time after its current was cut: GET_DIAG's q1 moves,
and a CLEAR_FAULTS before then latches RUNAWAY again, as RUNAWAY's velocity check does in IDLE),
latch_before_start (fault bits that latch just before the next START: a soft stop's tracking
error again after its faults were cleared).
fault_seen_at is the clock at the last fault report of a clear device, as flaplab.link keeps it;
clear_times the clock at each CLEAR_FAULTS.
"""

from __future__ import annotations

import math

import numpy as np

from flaplab import protocol as P
from flaplab.action import Trajectory
from flaplab.core_validator import DeviceLimits, validate
from flaplab.link import LinkCounters, LinkTimeout, NackError
from flaplab.protocol import calib as C

K_COUNTS_PER_RAD = 40.0
F32 = lambda x: float(np.float32(x))  # noqa: E731


class FakeLink:
    def __init__(self, name="fake://", faults=0, state="IDLE", highest=0, rate=6500.0):
        self.name = name
        self.rate = rate
        self.info = P.Hello(
            protocol_version=P.PROTOCOL_VERSION,
            # a board: the session's rules for any device (recovery, clearing faults) are
            # under test here; a SIL's SIL_RESTART is the real SIL's (tests/sim)
            device_kind=P.DeviceKind.BOARD,
            re_seq=0,
            fw_major=0,
            fw_minor=1,
            fw_patch=0,
            harmonics_per_axis=8,
            schema_hash=P.SCHEMA_HASH,
            loop_rate_hz=rate,
            freq_min_hz=0.1,
            freq_max_hz=5.0,
            q1_hard_limit_rad=F32(math.pi),
            q2_hard_limit_rad=F32(math.pi / 2),
            effort_max_counts=P.EFFORT_MAX_COUNTS,
            max_payload=200,
            queue_capacity=2,
            flags=1,
        )
        self.cfg = dict(
            kp_counts_per_rad=859.4,
            ki_counts_per_rad_s=74500.0,
            kd_counts_s_per_rad=2.2,
            d_cutoff_hz=30.0,
            integral_limit_counts=115.0,
            gravity_gain_counts=50.0,
            effort_limit_counts=115.0,
            q1_limit_rad=F32(math.pi),
            q2_limit_rad=F32(math.pi / 2),
            tracking_limit_rad=1.0,
            q2_rate_limit_rad_s=60.0,
            blend_s=0.5,
            watchdog_ms=500,
            telemetry_decimation=650,
        )
        self.config = self._config_msg()
        self.t = 0.0
        self.state = state
        self.faults = faults
        self.queue: list[tuple[int, Trajectory, int, int]] = []
        self.running = None  # (id, traj, end_time)
        self.highest = highest
        self.any_accepted = highest > 0
        self.kept: list = []
        self.last_result_id = 0
        self.out: list = []
        self.executed: list[int] = []
        self.commands: list[str] = []
        self.drop_result_of: set[int] = set()
        self.fault_in: dict[int, int] = {}
        self.lose_reply_of_load: set[int] = set()
        self.nack_load: dict[int, str] = {}
        self.watchdog_in_hold_after: set[int] = set()
        self.swing_until: float | None = None
        self.fault_seen_at: float | None = None
        self.clear_times: list[float] = []
        self.soft_stop_until: float | None = None  # the soft stop of a level-1 fault blends
        self.started_in: list[str] = []
        self.latch_before_start = 0  # fault bits that latch just before the next START
        self.dead = False
        self.counters = LinkCounters()
        self.closed = False

    # ---- link interface
    def clock(self):
        return self.t

    def close(self):
        self.closed = True

    def pump(self, duration_s):
        self._advance(self.t + duration_s)

    def drain(self):
        out, self.out = self.out, []
        return out

    def wait_for(self, *types, timeout_s, where=None):
        end = self.t + timeout_s
        while True:
            for i, m in enumerate(self.out):
                if (not types or isinstance(m, types)) and (where is None or where(m)):
                    return self.out.pop(i)
            if self.t >= end:
                raise LinkTimeout(f"no message within {timeout_s:g} s")
            nxt = self.running[2] if self.running else end
            self._advance(min(max(nxt, self.t + 1e-6), end))

    def request(self, msg):
        self.commands.append(msg.NAME)
        if self.dead:
            self.counters.retries += 3
            raise LinkTimeout(f"{msg.NAME} got no reply (injected: dead link)")
        handler = getattr(self, "_" + msg.NAME.lower())
        return handler(msg)

    # ---- commands
    def _ack(self, msg, dup=False):
        return P.Ack(re_seq=0, re_type=msg.TYPE, flags=1 if dup else 0)

    def _nack(self, msg, code, index=-1, value=0.0):
        raise NackError(
            msg,
            P.Nack(
                re_seq=0,
                re_type=msg.TYPE,
                code=getattr(P.NackCode, code),
                detail_index=index,
                detail_value=value,
            ),
            self.name,
        )

    def _ping(self, msg):
        return P.Pong(re_seq=0, token=msg.token, uptime_ms=int(self.t * 1000))

    def _get_status(self, msg):
        return P.Status(
            re_seq=0,
            state=getattr(P.State, self.state),
            queued=len(self.queue),
            faults=self.faults,
            active_episode_id=self.running[0] if self.running else 0,
            last_result_episode_id=self.last_result_id,
            uptime_ms=int(self.t * 1000),
            rx_frames=0,
            rx_crc_errors=0,
            rx_framing_errors=0,
            tx_frames=0,
            telemetry_dropped=0,
            loop_overruns=0,
            encoder_errors=0,
        )

    def _config_msg(self):
        return P.Config(re_seq=0, **self.cfg)

    def _get_config(self, msg):
        return self._config_msg()

    def _set_config(self, msg):
        if self.state not in ("IDLE", "FAULT"):
            self._nack(msg, "BUSY")
        names = [f.name for f in P.SetConfig.SPEC.fields]
        if msg.blend_s < 0:
            self._nack(msg, "BAD_VALUE", names.index("blend_s"))
        self.cfg = {n: getattr(msg, n) for n in names}
        return self._ack(msg)

    def _clear_faults(self, msg):
        self.clear_times.append(self.t)
        self.faults &= ~msg.mask
        if not self.faults and self.state == "FAULT":
            soft = self.soft_stop_until is not None and self.t < self.soft_stop_until
            self.state = "STOPPING" if soft else "IDLE"
            if self.swing_until is not None and self.t < self.swing_until:
                self._latch(1 << P.FaultBit.RUNAWAY)  # the swing, with the current back
        return self._ack(msg)

    def _latch(self, bits: int) -> None:
        if not self.faults:
            self.fault_seen_at = self.t
        if bits & (1 << P.FaultBit.RUNAWAY):
            self.soft_stop_until = None  # level 2: the effort is cut, no soft stop
        self.faults |= bits
        self.out.append(
            P.Fault(new_faults=bits, faults=self.faults, state=P.State.FAULT, detail_value=1.0)
        )
        self.state = "FAULT"

    def _get_diag(self, msg):
        swinging = self.swing_until is not None and self.t < self.swing_until
        return P.Diag(
            re_seq=0,
            flags=0,
            step_status=P.ResultStatus.COMPLETE,
            tick_count=int(self.t * self.rate),
            clock_us=int(self.t * 1e6),
            encoder_diag=0,
            reserved=0,
            q1_rad=F32(0.8 * math.sin(2 * math.pi * self.t)) if swinging else 0.0,
            step_ticks=0,
            step_q1_start_rad=0.0,
            step_q1_end_rad=0.0,
        )

    def _stop(self, msg):
        self.queue.clear()
        if self.running:
            self._post_result(self.running[0], "ABORTED", self.running[1])
            self.running = None
        if getattr(P.State, self.state) in P.MOVING_STATES:
            self.state = "IDLE"
        return self._ack(msg)

    def _load_trajectory(self, msg):
        eid = msg.episode_id
        if self.state == "FAULT":
            self._nack(msg, "FAULT_ACTIVE")
        if eid in self.nack_load:
            self._nack(msg, self.nack_load[eid], 0, 3.3)
        traj = Trajectory(
            msg.frequency_hz, np.array(msg.q1_coeffs_rad), np.array(msg.q2_coeffs_rad)
        )
        b = float(
            validate(DeviceLimits(), traj.frequency_hz, traj.q1_coeffs_rad, [0.0]).q1_bound_rad[0]
        )
        if b > self.cfg["q1_limit_rad"]:
            self._nack(msg, "Q1_LIMIT", -1, b)
        dup = (
            any(q[0] == eid for q in self.queue)
            or (self.running and self.running[0] == eid)
            or any(r.episode_id == eid for r in self.kept)
        )
        if dup:
            return self._ack(msg, dup=True)
        if self.any_accepted and eid < self.highest:
            self._nack(msg, "EPISODE_STALE", -1, float(self.highest))
        if len(self.queue) >= 2:
            self._nack(msg, "QUEUE_FULL")
        self.queue.append((eid, traj, msg.unrecorded_half_periods, msg.recorded_periods))
        self.highest, self.any_accepted = eid, True
        if self.state == "HOLD":
            self._start_next()
        if eid in self.lose_reply_of_load:
            self.lose_reply_of_load.discard(eid)
            raise LinkTimeout("LOAD_TRAJECTORY got no reply (injected)")
        return self._ack(msg)

    def _start(self, msg):
        if self.latch_before_start:  # (between the LOAD and the START: the queue is cleared)
            self._latch(self.latch_before_start)
            self.latch_before_start = 0
            self.queue.clear()
        if self.faults:
            self._nack(msg, "FAULT_ACTIVE")
        if self.state not in ("IDLE", "STOPPING"):
            self._nack(msg, "BUSY")
        if not self.queue:
            self._nack(msg, "NOTHING_LOADED")
        self.started_in.append(self.state)
        self.soft_stop_until = None  # a START in STOPPING ends the soft stop's blend
        self._start_next()
        return self._ack(msg)

    def _get_result(self, msg):
        for r in self.kept:
            if r.episode_id == msg.episode_id:
                return r
        self._nack(msg, "UNKNOWN_EPISODE")

    # ---- simulation
    def _start_next(self):
        eid, traj, uh, rp = self.queue.pop(0)
        T = 1.0 / traj.frequency_hz
        end = self.t + self.cfg["blend_s"] + uh * T / 2 + rp * T
        self.running = (eid, traj, end, rp)
        self.state = "RECORD"
        self.executed.append(eid)

    def _advance(self, t_end):
        if self.state == "STOPPING" and self.soft_stop_until is not None:
            if self.soft_stop_until <= t_end:
                self.state, self.soft_stop_until = "IDLE", None
        while self.running and self.running[2] <= t_end:
            eid, traj, end, rp = self.running
            self.t = end
            self.running = None
            if eid in self.fault_in:
                self.soft_stop_until = end + self.cfg["blend_s"]
                self._latch(1 << self.fault_in[eid])
                self._post_result(eid, "FAULTED", traj)
                self.queue.clear()
                self.state = "FAULT"
                continue
            self._post_result(eid, "COMPLETE", traj, rp)
            if self.queue:
                self._start_next()
            elif eid in self.watchdog_in_hold_after:
                self.faults |= 1 << P.FaultBit.WATCHDOG
                self.out.append(
                    P.Fault(
                        new_faults=1 << P.FaultBit.WATCHDOG,
                        faults=self.faults,
                        state=P.State.FAULT,
                        detail_value=0.0,
                    )
                )
                self.state = "FAULT"
            else:
                self.state = "HOLD"
        self.t = max(self.t, t_end)

    def _post_result(self, eid, status, traj, rp=1):
        n = int(round(rp * self.rate / traj.frequency_hz)) if status == "COMPLETE" else 0
        t = np.arange(n) / self.rate
        u = K_COUNTS_PER_RAD * traj.evaluate(t)[0] if n else np.zeros(0)
        dec = self.cfg["telemetry_decimation"]
        for k in range(0, n, dec) if dec else ():
            self.out.append(
                P.Telemetry(
                    episode_id=eid,
                    sample_index=k,
                    q1_rad=float(traj.evaluate([t[k]])[0, 0]),
                    q1_ref_rad=float(traj.evaluate([t[k]])[0, 0]),
                    q2_cmd_rad=0.0,
                    u_counts=float(u[k]),
                )
            )
        r = P.EpisodeResult(
            re_seq=0xFFFF,
            status=getattr(P.ResultStatus, status),
            flags=0,
            episode_id=eid,
            sample_count=n,
            sum_abs_u_q8=int(round(np.abs(u).sum() * 256)),
            sum_u_q8=int(round(u.sum() * 256)),
            sum_u2_q16=int(round((u * u).sum() * 65536)),
            max_tracking_error_rad=0.01,
            saturated_ticks=0,
            fault_bits=self.faults,
            episode_ticks=n + 100,
            telemetry_sent=len(range(0, n, dec)) if dec else 0,
            telemetry_dropped=0,
        )
        self.kept = (self.kept + [r])[-4:]
        self.last_result_id = eid
        if eid not in self.drop_result_of:
            self.out.append(r)


class FakeCalibLink(FakeLink):
    """FakeLink with a board's calibration commands (SPEC §7): a stored blob, CALIB_RUN that
    ends with CALIB_DONE after `calib_s`, CALIB_READ/CALIB_WRITE in chunks, validated."""

    def __init__(self, blob: bytes | None, calib_s=26.0, calib_result="OK", **kw):
        super().__init__(**kw)
        self.blob = blob
        self.calib_s = calib_s
        self.calib_result = calib_result
        self.upload: list[bytes] = []
        self.calib_end = None

    def _calib_run(self, msg):
        if self.state != "IDLE":
            self._nack(msg, "BUSY")
        self.state = "CALIBRATING"
        self.calib_end = self.t + self.calib_s
        return self._ack(msg)

    def _advance(self, t_end):
        if self.calib_end is not None and self.calib_end <= t_end:
            self.t = self.calib_end
            self.calib_end = None
            self.state = "IDLE"
            self.out.append(
                P.CalibDone(
                    result=getattr(P.CalibResult, self.calib_result), steps=200, detail_value=0.002
                )
            )
        super()._advance(t_end)

    def wait_for(self, *types, timeout_s, where=None):
        end = self.t + timeout_s
        while (
            self.calib_end is not None
            and self.calib_end <= end
            and not any(isinstance(m, types) for m in self.out)
        ):
            self._advance(self.calib_end)
        return super().wait_for(*types, timeout_s=max(0.0, end - self.t), where=where)

    def _calib_read(self, msg):

        parts = C.to_chunks(self.blob)
        if not 0 <= msg.chunk < len(parts):
            self._nack(msg, "CALIB_SEQUENCE")
        return P.CalibData(re_seq=0, chunk=msg.chunk, chunks=len(parts), data=parts[msg.chunk])

    def _calib_write(self, msg):

        if msg.chunk == 0:
            self.upload = []
        elif msg.chunk != len(self.upload):
            self._nack(msg, "CALIB_SEQUENCE")
        self.upload.append(bytes(msg.data))
        if msg.chunk == msg.chunks - 1:
            try:
                C.unpack_blob(b"".join(self.upload), 200)
            except C.CalibError as exc:
                self._nack(msg, "CALIB_INVALID", exc.rule)
            self.blob = b"".join(self.upload)
        return self._ack(msg)
