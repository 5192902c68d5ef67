#!/usr/bin/env python3
"""Firmware tick cost on Cortex-M0+: instructions per tick of the cross-compiled core, emulated.

Loads build/arm/flaplab_core.elf (the core + firmware/test/arm/harness.cpp, built by
`make firmware-arm`) into unicorn as a Cortex-M0+ (Thumb, M-class), runs its static
constructors, then `bench_setup(freq)`: boot, LOAD_TRAJECTORY with 7 harmonics on both axes and
START through the real protocol path. It then calls `bench_tick` once per tick (the ISR's work:
Core::tick plus a one-line plant) through blend and settle, and counts the instructions of every
tick of the recorded window — one whole period. Counting is exact: per basic block, the number
of Thumb instructions in it (16- and 32-bit encodings told apart by their first halfword).

Writes tick_instructions_mean and tick_instructions_max (and the period and tick count) into
build/bench.json, merged with the keys others wrote there (temp file + rename).
Goal (issue 3): mean <= 1,500 and max <= 2,000 — a quarter of the 7,385 cycles of a 6.5 kHz tick.
"""

from __future__ import annotations

import argparse
import struct
import sys
from pathlib import Path

from elftools.elf.elffile import ELFFile
from unicorn import UC_ARCH_ARM, UC_HOOK_BLOCK, UC_HOOK_CODE, UC_MODE_MCLASS, UC_MODE_THUMB, Uc
from unicorn.arm_const import UC_ARM_REG_LR, UC_ARM_REG_R0, UC_ARM_REG_SP, UC_CPU_ARM_CORTEX_M0

ROOT = Path(__file__).resolve().parents[1]
ELF = ROOT / "build" / "arm" / "flaplab_core.elf"
STACK_TOP = 0x2000_8000  # 32 KB of RAM like the SAMD21, for the stack
STACK_SIZE = 0x8000
RETURN_ADDR = 0x0000_1000  # a halt address the calls return to
STATE_RECORD = 3


class Machine:
    def __init__(self, elf_path: Path):
        self.uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
        self.uc.ctl_set_cpu_model(UC_CPU_ARM_CORTEX_M0)  # ARMv6-M: an M0+ instruction set
        with open(elf_path, "rb") as f:
            elf = ELFFile(f)
            for seg in elf.iter_segments():
                if seg["p_type"] != "PT_LOAD":
                    continue
                base = seg["p_vaddr"] & ~0xFFF
                end = (seg["p_vaddr"] + seg["p_memsz"] + 0xFFF) & ~0xFFF
                self.uc.mem_map(base, end - base)
                data = seg.data()
                self.uc.mem_write(seg["p_vaddr"], data + b"\0" * (seg["p_memsz"] - len(data)))
            symtab = elf.get_section_by_name(".symtab")
            self.sym = {s.name: s["st_value"] for s in symtab.iter_symbols() if s.name}
            self.sym_size = {s.name: s["st_size"] for s in symtab.iter_symbols() if s.name}
        self.uc.mem_map(STACK_TOP - STACK_SIZE, STACK_SIZE)
        self.uc.mem_map(RETURN_ADDR & ~0xFFF, 0x1000)
        self.uc.mem_write(RETURN_ADDR, b"\x00\xbf" * 8)  # nop
        self._block_cache: dict[tuple[int, int], int] = {}
        self.count = 0
        self._hook = None

    @property
    def counting(self) -> bool:
        return self._hook is not None

    @counting.setter
    def counting(self, on: bool) -> None:
        # The hook is only installed while counting: a Python callback per block is slow.
        if on and self._hook is None:
            self._hook = self.uc.hook_add(UC_HOOK_BLOCK, self._on_block)
            self.uc.ctl_flush_tb()  # translated blocks carry no hook: retranslate them
        elif not on and self._hook is not None:
            self.uc.hook_del(self._hook)
            self._hook = None
            self.uc.ctl_flush_tb()

    def _on_block(self, uc, address, size, _user):
        key = (address, size)
        n = self._block_cache.get(key)
        if n is None:
            code = bytes(uc.mem_read(address, size))
            n, i = 0, 0
            while i < size:
                hw = code[i] | (code[i + 1] << 8)
                i += 4 if (hw >> 11) in (0b11101, 0b11110, 0b11111) else 2
                n += 1
            self._block_cache[key] = n
        self.count += n

    def watch_routines(self, names: list[str]) -> dict[str, int]:
        """Counts entries into the named routines (address-range hooks: no cost elsewhere)."""
        hits = {n: 0 for n in names if n in self.sym}

        def make(name):
            def on_entry(_uc, _addr, _size, _user):
                hits[name] += 1

            return on_entry

        for n in hits:
            start = self.sym[n] & ~1
            self.uc.hook_add(UC_HOOK_CODE, make(n), begin=start, end=start + 1)
        self.uc.ctl_flush_tb()
        return hits

    def call(self, name: str, r0: int = 0) -> int:
        addr = self.sym[name]
        self.uc.reg_write(UC_ARM_REG_SP, STACK_TOP)
        self.uc.reg_write(UC_ARM_REG_R0, r0)
        self.uc.reg_write(UC_ARM_REG_LR, RETURN_ADDR | 1)
        self.uc.emu_start(addr | 1, RETURN_ADDR, count=50_000_000)
        return self.uc.reg_read(UC_ARM_REG_R0)

    def read_u32(self, name: str) -> int:
        return struct.unpack("<I", self.uc.mem_read(self.sym[name], 4))[0]


# Soft-float, double and division helpers of libgcc: none may run in a tick (the tick has no
# float and no division; validation and config conversion run in loop context).
TICK_FORBIDDEN = [
    "__aeabi_fadd",
    "__aeabi_fsub",
    "__aeabi_fmul",
    "__aeabi_fdiv",
    "__aeabi_f2iz",
    "__aeabi_i2f",
    "__aeabi_ui2f",
    "__aeabi_f2uiz",
    "__aeabi_fcmplt",
    "__aeabi_fcmpgt",
    "__aeabi_fcmpeq",
    "__aeabi_dadd",
    "__aeabi_dmul",
    "__aeabi_ddiv",
    "__aeabi_idiv",
    "__aeabi_uidiv",
    "__aeabi_idivmod",
    "__aeabi_uidivmod",
    "__aeabi_ldivmod",
    "__aeabi_uldivmod",
    "malloc",
]


def measure(freq_hz: float) -> dict:
    m = Machine(ELF)
    m.call("__libc_init_array")
    m.call("bench_setup", struct.unpack("<I", struct.pack("<f", freq_hz))[0])
    forbidden = m.watch_routines(TICK_FORBIDDEN)  # counted over every tick from here on
    counts: list[int] = []
    state = m.read_u32("bench_state")
    checked = False
    guard = 0
    while True:
        m.counting = state == STATE_RECORD
        m.count = 0
        exact = [0]
        code_hook = None
        if state == STATE_RECORD and not checked:
            # The first recorded tick is also counted instruction by instruction: the two counts
            # must agree exactly (this checks the per-block decoding).
            code_hook = m.uc.hook_add(
                UC_HOOK_CODE, lambda *_, exact=exact: exact.__setitem__(0, exact[0] + 1)
            )
            m.uc.ctl_flush_tb()
        m.call("bench_tick")
        if m.counting:
            m.count -= 1  # the halt instruction at the return address is a block of its own
        if code_hook is not None:
            m.uc.hook_del(code_hook)
            m.uc.ctl_flush_tb()
            checked = True
            if exact[0] - 1 != m.count:
                raise SystemExit(f"bench/tick.py: block count {m.count} != exact {exact[0] - 1}")
        new_state = m.read_u32("bench_state")
        if state == STATE_RECORD:
            # The call's own overhead (bl + return to the halt address) is not the ISR's: the
            # count is of bench_tick's body, which is Core::tick plus the harness plant.
            counts.append(m.count)
            if new_state != STATE_RECORD:
                break
        state = new_state
        guard += 1
        if guard > 200_000:
            raise SystemExit("bench/tick.py: the episode never finished recording")
    return {
        "tick_instructions_mean": round(sum(counts) / len(counts), 1),
        "tick_instructions_max": max(counts),
        "tick_instructions_min": min(counts),
        "tick_bench_record_ticks": len(counts),
        "tick_bench_frequency_hz": freq_hz,
        "tick_bench_harmonics": 7,
        "tick_forbidden_calls": dict(sorted((k, v) for k, v in forbidden.items() if v)),
    }


def main() -> int:
    from benchjson import merge_json  # bench/ helper (this script's directory is on sys.path)  # noqa: PLC0415 (heavy; loaded only when used)

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--freq", type=float, default=2.0, help="trajectory frequency, Hz")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "bench.json")
    args = ap.parse_args()
    if not ELF.exists():
        print(f"bench/tick.py: {ELF} is missing; run `make firmware-arm`", file=sys.stderr)
        return 1
    r = measure(args.freq)
    bad = r.pop("tick_forbidden_calls")
    if bad:
        print(f"bench/tick.py: the tick called float/division routines: {bad}", file=sys.stderr)
        return 1
    print(
        f"tick (Cortex-M0+, emulated, 7 harmonics on both axes, {r['tick_bench_record_ticks']} "
        f"recorded ticks): mean {r['tick_instructions_mean']} instructions, max "
        f"{r['tick_instructions_max']}, min {r['tick_instructions_min']} "
        f"(goal mean <= 1500, max <= 2000)"
    )
    merge_json(args.out, r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
