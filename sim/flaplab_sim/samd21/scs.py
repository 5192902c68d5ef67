"""The Cortex-M0+ system control space at 0xE000E000: SysTick, the NVIC and the SCB (ARMv6-M
Architecture Reference Manual, B3). The M0+ implements 2 priority bits (values 0, 64, 128, 192).

Exceptions are numbered as the vector table: 11 SVCall, 14 PendSV, 15 SysTick, 16 + n IRQ n
(SAMD21: 15 TC5, 7 USB, 18 TC3, 13 SERCOM4 ...). `Scs.raise_irq(n)` sets IRQ n pending (a
peripheral's interrupt line); the machine takes it when its priority allows.
"""

from __future__ import annotations

from .regs import Peripheral

SYSTICK_EXC = 15


class Scs(Peripheral):
    name = "SCS (SysTick/NVIC/SCB)"
    span = 0x1000

    def __init__(self, machine) -> None:
        super().__init__(0xE000E000)
        self.m = machine
        machine.nvic = self
        self.vtor = 0
        self.enabled = 0  # IRQ bits
        self.pending = 0  # IRQ bits
        self.sys_pending: set[int] = set()
        self.ipr = [0] * 8
        self.shpr2 = 0
        self.shpr3 = 0
        # SysTick
        self.st_ctrl = 0
        self.st_load = 0
        self.st_start = 0  # cycle when the counter was (re)loaded
        self._st_gen = 0
        r = self.reg
        r("SysTick_CTRL", 0x010, 4, on_read=self._st_ctrl_read, on_write=self._st_ctrl_write)
        r("SysTick_LOAD", 0x014, 4, on_read=lambda: self.st_load, on_write=self._st_load_write)
        r("SysTick_VAL", 0x018, 4, on_read=self._st_val, on_write=self._st_val_write)
        r("SysTick_CALIB", 0x01C, 4, value=0x40000000 | 47999, mask=0)
        r("NVIC_ISER", 0x100, 4, on_read=lambda: self.enabled, on_write=self._iser)
        r("NVIC_ICER", 0x180, 4, on_read=lambda: self.enabled, on_write=self._icer)
        r("NVIC_ISPR", 0x200, 4, on_read=lambda: self.pending, on_write=self._ispr)
        r("NVIC_ICPR", 0x280, 4, on_read=lambda: self.pending, on_write=self._icpr)
        for i in range(8):
            r(f"NVIC_IPR{i}", 0x400 + 4 * i, 4, on_read=lambda i=i: self.ipr[i],
              on_write=lambda v, i=i: self._ipr(i, v))  # fmt: skip
        r("SCB_CPUID", 0xD00, 4, value=0x410CC601, mask=0)
        r("SCB_ICSR", 0xD04, 4, on_read=self._icsr_read, on_write=self._icsr_write)
        r("SCB_VTOR", 0xD08, 4, on_read=lambda: self.vtor, on_write=self._vtor)
        r("SCB_AIRCR", 0xD0C, 4, value=0xFA050000, on_write=self._aircr)
        r("SCB_SCR", 0xD10, 4, mask=0x16)
        r("SCB_CCR", 0xD14, 4, value=0x208, mask=0)
        r("SCB_SHPR2", 0xD1C, 4, on_read=lambda: self.shpr2, on_write=self._shpr2)
        r("SCB_SHPR3", 0xD20, 4, on_read=lambda: self.shpr3, on_write=self._shpr3)
        self.reset_requested = False

    # ---- NVIC ----
    def _iser(self, v):
        self.enabled |= v

    def _icer(self, v):
        self.enabled &= ~v

    def _ispr(self, v):
        self.pending |= v

    def _icpr(self, v):
        self.pending &= ~v

    def _ipr(self, i, v):
        self.ipr[i] = v & 0xC0C0C0C0

    def _shpr2(self, v):
        self.shpr2 = v & 0xC0000000

    def _shpr3(self, v):
        self.shpr3 = v & 0xC0C00000

    def _vtor(self, v):
        self.vtor = v & 0xFFFFFF80
        self.m.cycles.state.vtor = self.vtor

    def _aircr(self, v):
        if (v >> 16) == 0x05FA and v & 4:
            self.reset_requested = True  # SYSRESETREQ (the 1200-baud touch): the board resets
            self.m.uc.emu_stop()

    def raise_irq(self, n: int) -> None:
        self.pending |= 1 << n

    def clear_irq(self, n: int) -> None:
        self.pending &= ~(1 << n)

    def priority(self, exc: int) -> int:
        if exc >= 16:
            n = exc - 16
            return (self.ipr[n >> 2] >> (8 * (n & 3))) & 0xFF
        if exc == 11:
            return (self.shpr2 >> 24) & 0xFF
        if exc in (14, 15):
            return (self.shpr3 >> (16 if exc == 14 else 24)) & 0xFF
        return -1

    def best_pending(self) -> tuple[int, int] | None:
        best = None
        ready = self.pending & self.enabled
        cands = [16 + n for n in range(32) if ready >> n & 1] + sorted(self.sys_pending)
        for exc in cands:
            p = self.priority(exc)
            if best is None or p < best[1] or (p == best[1] and exc < best[0]):
                best = (exc, p)
        return best

    def activate(self, exc: int) -> None:
        if exc >= 16:
            self.pending &= ~(1 << (exc - 16))
        else:
            self.sys_pending.discard(exc)

    def deactivate(self, exc: int) -> None:
        pass

    def _icsr_read(self) -> int:
        v = 0
        if SYSTICK_EXC in self.sys_pending:
            v |= 1 << 26
        if self.m.active:
            v |= self.m.active[-1]
        return v

    def _icsr_write(self, v):
        if v & (1 << 26):
            self.sys_pending.add(SYSTICK_EXC)
        if v & (1 << 25):
            self.sys_pending.discard(SYSTICK_EXC)
        if v & (1 << 28):
            self.sys_pending.add(14)
        if v & (1 << 27):
            self.sys_pending.discard(14)

    # ---- SysTick (clocked by the CPU clock: CTRL.CLKSOURCE = 1) ----
    def _period(self) -> int:
        return self.st_load + 1

    def _st_ctrl_read(self) -> int:
        v = self.st_ctrl & 0x7
        if self.st_ctrl & 0x10000:
            v |= 0x10000
            self.st_ctrl &= ~0x10000  # COUNTFLAG clears on read
        return v

    def _st_ctrl_write(self, v):
        was = self.st_ctrl & 1
        self.st_ctrl = (self.st_ctrl & 0x10000) | (v & 0x7)
        if v & 1 and not was:
            self.st_start = self.m.now
            self._schedule()
        elif not v & 1:
            self._st_gen += 1

    def _st_load_write(self, v):
        self.st_load = v & 0xFFFFFF

    def _st_val(self) -> int:
        if not self.st_ctrl & 1:
            return 0
        p = self._period()
        elapsed = (self.m.now - self.st_start) % p
        return (self.st_load - elapsed) % p

    def _st_val_write(self, _v):
        self.st_start = self.m.now
        self.st_ctrl &= ~0x10000
        if self.st_ctrl & 1:
            self._schedule()

    def _schedule(self) -> None:
        self._st_gen += 1
        gen = self._st_gen
        p = self._period()
        n = (self.m.now - self.st_start) // p + 1
        due = self.st_start + n * p

        def wrap():
            if gen != self._st_gen:
                return
            self.st_ctrl |= 0x10000
            if self.st_ctrl & 2:
                self.sys_pending.add(SYSTICK_EXC)
            self._schedule()

        self.m.at(due, wrap)
