"""TC3/TC5 (datasheet ch. 30) in 16-bit mode: the control loop's timer (TC5, MFRQ, interrupt on
the CC0 match) and the servo's pulse timer (TC3, NPWM on WO[0] = PA18, overflow interrupt).

The counter is computed from the cycle counter (no event per count): `count(t)` from the cycle and
count of the last (re)start. Interrupt flags are brought up to date lazily (on a read and when a
scheduled match or overflow arrives); only enabled interrupts schedule events. STATUS.SYNCBUSY is
never set (writes take effect at once). WO[0] in NPWM is high from the frame's start until the
count reaches CC0: `pulses` records each finished frame's high time (cycles), with CC0 writes
during the frame applied as the hardware does (a CC0 below the running count misses this frame's
falling edge).
"""

from __future__ import annotations

from collections.abc import Callable

from .regs import Peripheral

PRESCALERS = [1, 2, 4, 8, 16, 64, 256, 1024]
OVF, MC0, MC1 = 1 << 0, 1 << 4, 1 << 5
NFRQ, MFRQ, NPWM, MPWM = 0, 1, 2, 3


class Tc(Peripheral):
    def __init__(self, machine, name: str, base: int, irq: int) -> None:
        super().__init__(base)
        self.name = name
        self.m = machine
        self.irq = irq
        self.ctrla = 0
        self.cc = [0, 0]
        self.inten = 0
        self.flags = 0
        self.t0 = 0
        self.c0 = 0
        self._synced = 0
        self._gen = 0
        self.frame_start: int | None = None
        self._fell: int | None = None  # count at which WO[0] fell this frame
        self.pulses: list[tuple[int, int]] = []  # (frame start cycle, high cycles)
        self.on_match: Callable[[int], None] | None = None  # called at each MC0 (cycle)
        self._config()
        r = self.reg
        r("CTRLA", 0x00, 2, on_read=lambda: self.ctrla, on_write=self._ctrla)
        r("READREQ", 0x02, 2, on_write=lambda v: None, on_read=lambda: 0)
        r("CTRLBCLR", 0x04, 1, strobe=True, on_write=lambda v: None, on_read=lambda: 0)
        r("CTRLBSET", 0x05, 1, strobe=True, on_write=lambda v: None, on_read=lambda: 0)
        r("CTRLC", 0x06, 1)
        r("DBGCTRL", 0x08, 1)
        r("EVCTRL", 0x0A, 2)
        r("INTENCLR", 0x0C, 1, strobe=True, on_read=lambda: self.inten, on_write=self._intenclr)
        r("INTENSET", 0x0D, 1, strobe=True, on_read=lambda: self.inten, on_write=self._intenset)
        r("INTFLAG", 0x0E, 1, strobe=True, on_read=self._flags_read, on_write=self._flags_clear)
        r("STATUS", 0x0F, 1, on_read=lambda: 0 if self.enabled else 0x08, mask=0)
        r("COUNT16_COUNT", 0x10, 2, on_read=lambda: self.count(self.m.now), on_write=self._count_w)
        r("COUNT16_CC0", 0x18, 2, on_read=lambda: self.cc[0], on_write=lambda v: self._cc_w(0, v))
        r("COUNT16_CC1", 0x1A, 2, on_read=lambda: self.cc[1], on_write=lambda v: self._cc_w(1, v))

    # ---- configuration ----
    @property
    def enabled(self) -> bool:
        return bool(self.ctrla & 2)

    @property
    def wavegen(self) -> int:
        return (self.ctrla >> 5) & 3

    @property
    def presc(self) -> int:
        return self._presc

    @property
    def top(self) -> int:
        return self._top

    def _config(self) -> None:
        self._presc = PRESCALERS[(self.ctrla >> 8) & 7]
        self._top = self.cc[0] if self.wavegen in (MFRQ, MPWM) else 0xFFFF
        self._next_event = -1  # recomputed by the next sync

    def period_cycles(self) -> int:
        return (self.top + 1) * self.presc

    def _ctrla(self, v: int) -> None:
        now = self.m.now
        if v & 1:  # SWRST
            Tc.__init__(self, self.m, self.name, self.base, self.irq)
            return
        if (v >> 2) & 3 != 0:
            raise NotImplementedError(f"{self.name}: only the 16-bit mode is modelled")
        was = self.enabled
        self._sync(now)
        self.ctrla = v & 0x3F6F
        self._config()
        if self.enabled and not was:
            self.t0, self.c0 = now, 0
            self._synced = now
            self.frame_start = now
            self._fell = None
        self._schedule()

    def _rebase(self, now: int) -> None:
        self._sync(now)
        self.c0 = self.count(now)
        self.t0 = now
        self._next_event = -1

    def _count_w(self, v: int) -> None:
        now = self.m.now
        self._sync(now)
        self.c0, self.t0 = v & 0xFFFF, now
        self._config()
        self._schedule()

    def _cc_w(self, i: int, v: int) -> None:
        now = self.m.now
        if self.enabled:
            self._rebase(now)
            if i == 0 and self.wavegen == NPWM and self._fell is None and self.c0 >= self.cc[0]:
                self._fell = self.cc[0]  # the old compare already passed: the edge happened
        self.cc[i] = v & 0xFFFF
        self._config()
        self._schedule()

    def _intenset(self, v: int) -> None:
        self.inten |= v & 0x3B
        self._schedule()
        self._line()

    def _intenclr(self, v: int) -> None:
        self.inten &= ~v
        self._schedule()

    def _flags_read(self) -> int:
        self._sync(self.m.now)
        return self.flags

    def _flags_clear(self, v: int) -> None:
        self._sync(self.m.now)
        self.flags &= ~v
        if not self.flags & self.inten:
            self.m.nvic.clear_irq(self.irq)

    def line(self) -> bool:
        self._sync(self.m.now)
        return bool(self.flags & self.inten)

    def _line(self) -> None:
        if self.flags & self.inten:
            self.m.nvic.raise_irq(self.irq)

    # ---- time ----
    def count(self, t: int) -> int:
        if not self.enabled:
            return self.c0
        return (self.c0 + (t - self.t0) // self.presc) % (self.top + 1)

    def _next_hit(self, v: int, after: int) -> int:
        """First cycle > after at which the count becomes v."""
        top = self._top
        if v > top:
            return 1 << 62
        presc = self._presc
        p = top + 1
        base = self.t0 + ((v - self.c0) % p) * presc
        if base > after:
            return base
        span = p * presc
        return base + ((after - base) // span + 1) * span

    def _sync(self, now: int) -> None:
        """Set the flags of every match and overflow in (last sync, now]; record NPWM frames."""
        if not self.enabled or now <= self._synced:
            return
        last = self._synced
        nxt = self._next_event
        if 0 <= nxt and now < nxt:  # nothing happened since the last sync
            self._synced = now
            return
        ovf = self._next_hit(0, last)
        while ovf <= now:  # frames end (few per sync: the servo frame is 21.8 ms)
            self.flags |= OVF
            if self.wavegen == NPWM and self.frame_start is not None:
                fell = self._fell
                if fell is None and self.cc[0] <= self.top:
                    fell = self.cc[0]
                high = (fell if fell is not None else self.top + 1) * self.presc
                self.pulses.append((self.frame_start, high))
                if len(self.pulses) > 4096:
                    del self.pulses[:2048]
            self.frame_start = ovf
            self._fell = None
            if self.period_cycles() > now - ovf:
                break
            ovf = self._next_hit(0, ovf)
        m0 = self._next_hit(self.cc[0], last)
        if m0 <= now:
            self.flags |= MC0
        m1 = self._next_hit(self.cc[1], last)
        if m1 <= now:
            self.flags |= MC1
        self._synced = now
        self._next_event = min(
            self._next_hit(0, now), self._next_hit(self.cc[0], now), self._next_hit(self.cc[1], now)
        )

    def _schedule(self, after: int | None = None) -> None:
        """Schedule the next enabled match/overflow after `after` (default now; a fired event
        passes its own cycle, so no match is skipped when the CPU was stalled past several)."""
        self._gen += 1
        if not self.enabled:
            return
        gen = self._gen
        now = self.m.now if after is None else after
        want = []
        if self.inten & MC0 or self.on_match:
            want.append(self._next_hit(self.cc[0], now))
        if self.inten & MC1:
            want.append(self._next_hit(self.cc[1], now))
        if self.inten & OVF:
            want.append(self._next_hit(0, now))
        if not want:
            return
        due = min(want)

        def fire():
            if gen != self._gen:
                return
            if self.on_match and self._next_hit(self.cc[0], due - 1) == due:
                self.on_match(due)
            self._sync(due)
            self._line()
            self._schedule(due)

        self.m.at(due, fire)
