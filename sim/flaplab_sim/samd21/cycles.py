"""Cortex-M0+ cycle accounting for the SAMD21 emulator: a cost per instruction of the image, summed
per executed basic block by a C hook (cyclehook.c, built by `make samd21-hook`).

Costs (ARM Cortex-M0+ Technical Reference Manual, table "Cortex-M0+ instruction summary"; the
SAMD21 has the single-cycle multiplier): data processing 1, MULS 1, LDR/STR 2, LDM/STM/PUSH/POP
1 + N registers, POP with PC 3 + N, B 2, B<cond> 1 (2 taken), BL 3, BX/BLX 2, ADD/MOV to PC 2,
MRS/MSR 3 (MSR 3 stated as 3 ... 4 here: 3), ISB/DSB/DMB 3, CPSID/CPSIE/NOP 1.

Flash wait states (NVMCTRL CTRLB.RWS, which the Arduino core's SystemInit sets to 1 for 48 MHz):
the core fetches 32 bits per access, two 16-bit instructions, so straight-line code hides one wait
state; every change of flow (taken branch, call, return, exception entry and return) and every
PC-relative load from a literal pool in flash pays it. Loads from other constant data in flash
(tables) are not charged (they would need a hook on every load): the figures are a small
underestimate for table-heavy code and exact for code without flash data. The NVM cache is
assumed off (its hits would only make the real board faster).

Exception entry costs 15 cycles and return 13 (the M0+ interrupt latency with zero wait states),
plus the wait states of the vector fetch and the refetch; `Cycles.charge` adds them.
"""

from __future__ import annotations

import ctypes
import subprocess
import threading
from dataclasses import dataclass
from pathlib import Path

import capstone
import numpy as np
from capstone import arm_const as cs

from ..errors import SimError
from ..paths import build_dir, source_root

EXCEPTION_ENTRY_CYCLES = 15
EXCEPTION_RETURN_CYCLES = 13
KIND_CPSID, KIND_CPSIE, KIND_MSR_R0 = 1, 2, 16


class CycState(ctypes.Structure):
    """cyc_state of cyclehook.c (same field order)."""

    _fields_ = [
        ("cycles", ctypes.c_uint64),
        ("stop_at", ctypes.c_uint64),
        ("prefix", ctypes.c_void_p),
        ("cond", ctypes.c_void_p),
        ("kind", ctypes.c_void_p),
        ("n_hw", ctypes.c_uint32),
        ("ram_cost", ctypes.c_uint32),
        ("prev_end", ctypes.c_uint64),
        ("prev_cond", ctypes.c_uint32),
        ("block_cycles", ctypes.c_uint64),
        ("block_addr", ctypes.c_uint64),
        ("blocks", ctypes.c_uint64),
        ("off", ctypes.c_uint32),
        ("off_since", ctypes.c_uint64),
        ("off_since_pc", ctypes.c_uint64),
        ("off_max", ctypes.c_uint64),
        ("off_max_pc", ctypes.c_uint64),
        ("off_count", ctypes.c_uint64),
        ("off_total", ctypes.c_uint64),
        ("irq_pending", ctypes.c_uint32),
        ("stopped_by", ctypes.c_uint32),
        ("entry_cycles", ctypes.c_uint32),
        ("return_cycles", ctypes.c_uint32),
        ("vtor", ctypes.c_uint32),
        ("depth", ctypes.c_int32),
        ("active", ctypes.c_uint32 * 8),
        ("active_prio", ctypes.c_uint32 * 8),
        ("active_since", ctypes.c_uint64 * 8),
        ("isr_count", ctypes.c_uint64 * 64),
        ("isr_total", ctypes.c_uint64 * 64),
        ("isr_max", ctypes.c_uint64 * 64),
        ("returned", ctypes.c_uint32 * 16),
        ("n_returned", ctypes.c_uint32),
        ("trace_exc", ctypes.c_uint32),
        ("trace_buf", ctypes.c_void_p),
        ("trace_cap", ctypes.c_uint32),
        ("trace_n", ctypes.c_uint64),
        ("fault_intno", ctypes.c_uint32),
        ("fault_pc", ctypes.c_uint64),
        ("resume_pc", ctypes.c_uint64),
    ]


_lock = threading.Lock()
_lib: ctypes.CDLL | None = None


def hook_library() -> ctypes.CDLL:
    """build/samd21/libcyclehook.so, built through make once per process."""
    global _lib
    with _lock:
        if _lib is None:
            root = source_root()
            proc = subprocess.run(
                ["make", "-s", "-C", str(root), "samd21-hook"], capture_output=True, text=True
            )
            if proc.returncode != 0:
                raise SimError(
                    "cannot build the emulator's cycle hook (make samd21-hook failed):\n"
                    + (proc.stderr or proc.stdout).strip()[-2000:]
                )
            _lib = ctypes.CDLL(str(build_dir() / "samd21" / "libcyclehook.so"))
            for name in ("cyc_install", "cyc_install_primask", "cyc_install_intr", "cyc_try_enter"):
                getattr(_lib, name).restype = ctypes.c_int
        return _lib


def _base_cost(insn, ws: int) -> tuple[int, int]:
    """(cycles if it falls through, extra cycles if a conditional branch is taken)."""
    m = insn.mnemonic.split(".")[0]
    ops = insn.operands
    if m == "b" or m.startswith("b") and insn.cc not in (cs.ARM_CC_AL, cs.ARM_CC_INVALID):
        if insn.cc not in (cs.ARM_CC_AL, cs.ARM_CC_INVALID):
            return 1, 1 + ws
        return 2 + ws, 0
    if m == "bl":
        return 3 + ws, 0
    if m in ("bx", "blx"):
        return 2 + ws, 0
    if m in ("push", "stm", "stmia", "stmdb", "ldm", "ldmia"):
        n = len(ops) - (0 if m == "push" else 1)
        return 1 + n, 0
    if m == "pop":
        n = len(ops)
        pc = any(o.type == cs.ARM_OP_REG and o.reg == cs.ARM_REG_PC for o in ops)
        return (3 + n + ws if pc else 1 + n), 0
    if m.startswith("ldr") or m.startswith("str"):
        lit = any(o.type == cs.ARM_OP_MEM and o.mem.base == cs.ARM_REG_PC for o in ops)
        return 2 + (ws if lit else 0), 0
    if m in ("mrs", "msr", "isb", "dsb", "dmb"):
        return 3, 0
    if m in ("add", "mov") and ops and ops[0].type == cs.ARM_OP_REG and ops[0].reg == cs.ARM_REG_PC:
        return 2 + ws, 0
    if m in ("svc", "udf", "bkpt"):
        return 1, 0
    return 1, 0


@dataclass
class CostTable:
    """Per-halfword costs of the code in flash [0, flash_bytes)."""

    prefix: np.ndarray  # uint64, n_hw + 1
    cond: np.ndarray  # uint8, n_hw + 1: extra if the conditional branch ending there is taken
    kind: np.ndarray  # uint8, n_hw: primask instructions
    primask_sites: list[int]


def build_costs(flash: bytes, code_ranges: list[tuple[int, int]], ws: int) -> CostTable:
    """Linear-sweep disassembly of each Thumb code range (from the ELF's $t/$d mapping symbols)."""
    md = capstone.Cs(capstone.CS_ARCH_ARM, capstone.CS_MODE_THUMB | capstone.CS_MODE_MCLASS)
    md.detail = True
    n_hw = len(flash) // 2
    cost = np.zeros(n_hw, dtype=np.uint64)
    cond = np.zeros(n_hw + 1, dtype=np.uint8)
    kind = np.zeros(n_hw, dtype=np.uint8)
    sites: list[int] = []
    for lo, hi in code_ranges:
        addr = lo
        while addr < hi:
            got = False
            for insn in md.disasm(flash[addr:hi], addr):
                got = True
                c, extra = _base_cost(insn, ws)
                cost[insn.address >> 1] = c
                end = insn.address + insn.size
                cond[end >> 1] = extra
                m = insn.mnemonic
                if m == "cpsid":
                    kind[insn.address >> 1] = KIND_CPSID
                    sites.append(insn.address)
                elif m == "cpsie":
                    kind[insn.address >> 1] = KIND_CPSIE
                    sites.append(insn.address)
                elif m == "msr" and "primask" in insn.op_str:
                    reg = insn.operands[-1].reg
                    kind[insn.address >> 1] = KIND_MSR_R0 + (reg - cs.ARM_REG_R0)
                    sites.append(insn.address)
                addr = end
            if addr < hi:  # undecodable halfword (data in code): skip it
                cost[addr >> 1] = 1
                addr += 2
            elif not got:
                break
    prefix = np.zeros(n_hw + 1, dtype=np.uint64)
    np.cumsum(cost, out=prefix[1:])
    return CostTable(prefix, cond, kind, sites)


class Cycles:
    """The cycle counter of one emulated CPU: the C hook's state plus its tables."""

    def __init__(self, uc, table: CostTable, ws: int) -> None:
        self.lib = hook_library()
        self.table = table
        self.ws = ws
        self.state = CycState()
        s = self.state
        s.prefix = table.prefix.ctypes.data
        s.cond = table.cond.ctypes.data
        s.kind = table.kind.ctypes.data
        s.n_hw = len(table.kind)
        s.ram_cost = 1
        s.stop_at = 2**63
        s.entry_cycles = EXCEPTION_ENTRY_CYCLES + 2 * ws  # vector fetch + refill
        s.return_cycles = EXCEPTION_RETURN_CYCLES + ws
        s.trace_exc = 0xFFFFFFFF
        self._hooks = []
        uch = uc._uch
        self._uch = uch
        h = ctypes.c_size_t()
        if self.lib.cyc_install(uch, ctypes.byref(s), ctypes.byref(h)) != 0:
            raise RuntimeError("uc_hook_add (block) failed")
        self._hooks.append(h)
        h = ctypes.c_size_t()
        if self.lib.cyc_install_intr(uch, ctypes.byref(s), ctypes.byref(h)) != 0:
            raise RuntimeError("uc_hook_add (intr) failed")
        self._hooks.append(h)
        for addr in table.primask_sites:
            h = ctypes.c_size_t()
            if self.lib.cyc_install_primask(uch, ctypes.byref(s), ctypes.byref(h), addr) != 0:
                raise RuntimeError("uc_hook_add (primask) failed")
            self._hooks.append(h)

    @property
    def now(self) -> int:
        return int(self.state.cycles)

    def charge(self, cycles: int) -> None:
        self.state.cycles += cycles

    def try_enter(self, exc: int, prio: int) -> bool:
        """Enter exception exc if PRIMASK and the execution priority let it (cyclehook.c)."""
        return bool(self.lib.cyc_try_enter(self._uch, ctypes.byref(self.state), exc, prio))

    def trace(self, exc: int, capacity: int = 1 << 16) -> np.ndarray:
        """Record the duration (cycles, entry to return) of every run of exception exc into a
        ring of `capacity`; returns the buffer (valid entries: state.trace_n, the last ones)."""
        buf = np.zeros(capacity, dtype=np.uint32)
        self._trace_buf = buf
        self.state.trace_buf = buf.ctypes.data
        self.state.trace_cap = capacity
        self.state.trace_n = 0
        self.state.trace_exc = exc
        return buf

    def traced(self) -> np.ndarray:
        """The recorded durations, oldest first."""
        n = int(self.state.trace_n)
        cap = int(self.state.trace_cap)
        buf = self._trace_buf
        if n <= cap:
            return buf[:n].copy()
        k = n % cap
        return np.concatenate([buf[k:], buf[:k]])


def hook_source() -> Path:
    return Path(__file__).with_name("cyclehook.c")


__all__ = ["CostTable", "Cycles", "build_costs", "hook_library", "hook_source"]
