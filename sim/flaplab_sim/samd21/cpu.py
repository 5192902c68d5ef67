"""The emulated SAMD21G18A core: a Cortex-M0+ in unicorn running the image, its memory map, the
peripheral bus, exceptions (NVIC priorities, entry and return done here: unicorn has no NVIC),
the cycle counter and the event queue that drives the peripherals' time.

Memory: flash 256 KB at 0 (read/execute; stores go to NVMCTRL's page buffer), the NVM
calibration and serial-number rows at 0x00800000 (read only, the values in `nvm_rows`), SRAM 32 KB
at 0x20000000, the APBA/APBB/APBC peripheral bridges and the IOBUS port, and the Cortex-M0+
system control space (SysTick, NVIC, SCB). Any other address stops the emulation with its name.

Time is the cycle counter of `cycles.Cycles` (Cortex-M0+ timings, the flash wait states that
NVMCTRL.CTRLB.RWS holds when the image starts). The CPU runs until the next scheduled event
(`Machine.at(cycle, fn)`): a timer's overflow, a USB host transaction, the plant's step. Events
run between basic blocks; interrupts are taken there, and at once when interrupts come back on.
"""

from __future__ import annotations

import heapq
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import capstone
from elftools.elf.elffile import ELFFile
from elftools.elf.sections import SymbolTableSection
from unicorn import (
    UC_ARCH_ARM,
    UC_HOOK_MEM_INVALID,
    UC_HOOK_MEM_WRITE,
    UC_MEM_FETCH_PROT,
    UC_MEM_FETCH_UNMAPPED,
    UC_MEM_READ_PROT,
    UC_MEM_READ_UNMAPPED,
    UC_MEM_WRITE_PROT,
    UC_MEM_WRITE_UNMAPPED,
    UC_MODE_MCLASS,
    UC_MODE_THUMB,
    UC_PROT_EXEC,
    UC_PROT_READ,
    UC_PROT_WRITE,
    Uc,
    UcError,
)
from unicorn import arm_const as A

from ..errors import SimError
from . import cycles as cyc
from .regs import Peripheral, Unmodelled, name_of

if TYPE_CHECKING:
    from .scs import Scs

FLASH_BYTES = 0x40000
RAM_BASE, RAM_BYTES = 0x20000000, 0x8000
NVM_ROWS_BASE, NVM_ROWS_BYTES = 0x00800000, 0x10000
APP_BASE = 0x2000  # the bootloader's 8 KB
BRIDGES = [(0x40000000, 0x2000), (0x41000000, 0x8000), (0x42000000, 0x6000)]
IOBUS_PORT = 0x60000000
SCS_BASE = 0xE000E000


class EmulationError(SimError):
    """The image did something the emulator stops on (an unmodelled access, a fault)."""


@dataclass
class Image:
    """An ELF image: its loadable bytes by address and its symbols."""

    path: Path
    segments: list[tuple[int, bytes]]
    symbols: dict[str, tuple[int, int]]  # name -> (address, size)
    code_ranges: list[tuple[int, int]]  # Thumb code in flash ($t..$d mapping symbols)

    @classmethod
    def load(cls, path: Path) -> Image:
        if not path.is_file():
            raise SimError(f"no firmware image at {path} (run `make firmware-image`)")
        with open(path, "rb") as f:
            elf = ELFFile(f)
            segs = []
            for seg in elf.iter_segments():
                if seg["p_type"] == "PT_LOAD" and seg["p_filesz"]:
                    segs.append((seg["p_paddr"], seg.data()))
            syms: dict[str, tuple[int, int]] = {}
            maps: list[tuple[int, str]] = []
            symtab = elf.get_section_by_name(".symtab")
            text = elf.get_section_by_name(".text")
            if not isinstance(symtab, SymbolTableSection) or text is None:
                raise SimError(f"{path} has no symbol table or no .text: not a firmware image")
            for s in symtab.iter_symbols():
                if s.name in ("$t", "$d") or s.name.startswith(("$t.", "$d.")):
                    maps.append((s["st_value"], s.name[1]))
                elif s.name:
                    syms.setdefault(s.name, (s["st_value"], s["st_size"]))
            t_lo, t_hi = text["sh_addr"], text["sh_addr"] + text["sh_size"]
        maps.sort()
        ranges = []
        for i, (a, k) in enumerate(maps):
            if k != "t" or not (t_lo <= a < t_hi):
                continue
            end = next((b for b, _ in maps[i + 1 :] if b > a), t_hi)
            ranges.append((a, min(end, t_hi)))
        return cls(path, segs, syms, ranges)

    def sym(self, name: str) -> int:
        return self.symbols[name][0]


class Machine:
    """The CPU, memory and bus. Peripherals attach with `attach(base, peripheral)`."""

    def __init__(self, image: Image, flash_wait_states: int = 1) -> None:
        self.image = image
        uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
        uc.ctl_set_cpu_model(A.UC_CPU_ARM_CORTEX_M0)
        self.uc = uc
        uc.mem_map(0, FLASH_BYTES, UC_PROT_READ | UC_PROT_EXEC)
        uc.mem_map(RAM_BASE, RAM_BYTES)
        uc.mem_map(NVM_ROWS_BASE, NVM_ROWS_BYTES, UC_PROT_READ)
        self.flash_image = bytearray(b"\xff" * FLASH_BYTES)
        for addr, data in image.segments:
            if addr < FLASH_BYTES:
                self.flash_image[addr : addr + len(data)] = data
        uc.mem_write(0, bytes(self.flash_image))
        self._slots: dict[int, Peripheral] = {}
        self._fast_r: dict[tuple[int, int], Callable[[], int]] = {}
        self._fast_w: dict[tuple[int, int], Callable[[int], None]] = {}
        for base, size in BRIDGES + [(IOBUS_PORT, 0x400), (SCS_BASE, 0x1000)]:
            uc.mmio_map(base, size, self._mmio_read, base, self._mmio_write, base)
        uc.hook_add(UC_HOOK_MEM_INVALID, self._on_invalid)
        # Stores to flash go to NVMCTRL's page buffer. The flash is read-only (a store faults)
        # except while NVMCTRL has a page write under way (`arm_flash_writes`, after PBC or ER
        # until WP): then a write hook hands each store to the page buffer and keeps the flash's
        # old bytes, which `flash_restore` puts back (the chip's store does not reach the array).
        self._flash_shadow: dict[int, bytes] = {}
        self._flash_hook = None
        self._flash_arm: bool | None = None  # a change requested from a callback
        self.cycles = cyc.Cycles(
            uc, cyc.build_costs(bytes(self.flash_image), image.code_ranges, flash_wait_states),
            flash_wait_states,
        )  # fmt: skip
        self._events: list[tuple[int, int, Callable[[], None]]] = []
        self._seq = 0
        self.flash_write: Callable[[int, int, int], None] | None = None  # NVMCTRL's page buffer
        self._pending_error: BaseException | None = None
        self._md = capstone.Cs(
            capstone.CS_ARCH_ARM, capstone.CS_MODE_THUMB | capstone.CS_MODE_MCLASS
        )
        self.nvic: Scs  # set by scs.Scs, which the board builds right after the CPU
        self.irq_lines: dict[int, Callable[[], bool]] = {}  # IRQ n -> level of its line

    # ---- bus ----
    def attach(self, base: int, p: Peripheral) -> None:
        for a in range(base, base + p.span, 0x400):
            self._slots[a] = p

    def peripheral_at(self, addr: int) -> Peripheral:
        p = self._slots.get(addr & ~0x3FF)
        if p is None:
            raise Unmodelled(f"access to 0x{addr:08x} ({name_of(addr)}): peripheral not modelled")
        return p

    def _mmio_read(self, uc, offset, size, base):
        addr = base + offset
        f = self._fast_r.get((addr, size))
        if f is not None:
            try:
                return f()
            except BaseException as e:
                self._fail(e)
                return 0
        try:
            p = self._slots.get(addr & ~0x3FF)
            if p is not None:
                f = p.fast_reader(addr - p.base, size)
                if f is not None:
                    self._fast_r[(addr, size)] = f
                    return f()
            p = self._slots.get(addr & ~0x3FF)
            if p is None:
                raise Unmodelled(f"read of 0x{addr:08x} ({name_of(addr)}): peripheral not modelled")
            return p.read(addr - p.base, size)
        except BaseException as e:
            self._fail(e)
            return 0

    def _mmio_write(self, uc, offset, size, value, base):
        addr = base + offset
        f = self._fast_w.get((addr, size))
        if f is not None:
            try:
                f(value)
            except BaseException as e:
                self._fail(e)
            return
        try:
            p = self._slots.get(addr & ~0x3FF)
            if p is not None:
                f = p.fast_writer(addr - p.base, size)
                if f is not None:
                    self._fast_w[(addr, size)] = f
                    f(value)
                    return
            p = self._slots.get(addr & ~0x3FF)
            if p is None:
                raise Unmodelled(
                    f"write of 0x{value:x} to 0x{addr:08x} ({name_of(addr)}): "
                    "peripheral not modelled"
                )
            p.write(addr - p.base, size, value)
        except BaseException as e:
            self._fail(e)

    def _fail(self, e: BaseException) -> None:
        if self._pending_error is None:
            self._pending_error = e
        self.uc.emu_stop()

    def _on_flash_store(self, uc, access, address, size, value, _ud):
        try:
            if self.flash_write is None:
                raise EmulationError(f"store to flash at 0x{address:08x} without NVMCTRL")
            for a in range(address, address + size):
                if a not in self._flash_shadow:
                    self._flash_shadow[a] = bytes(uc.mem_read(a, 1))
            self.flash_write(address, size, value)
        except BaseException as e:
            self._fail(e)

    def arm_flash_writes(self, on: bool) -> None:
        """Request (from a peripheral callback) that stores to flash go to the page buffer."""
        if on != (self._flash_hook is not None):
            self._flash_arm = on
            self.uc.emu_stop()  # hooks and protections change between runs, not inside one

    def _apply_flash_arm(self) -> None:
        on, self._flash_arm = self._flash_arm, None
        uc = self.uc
        if on and self._flash_hook is None:
            uc.mem_protect(0, FLASH_BYTES, UC_PROT_READ | UC_PROT_WRITE | UC_PROT_EXEC)
            self._flash_hook = uc.hook_add(
                UC_HOOK_MEM_WRITE, self._on_flash_store, begin=0, end=FLASH_BYTES - 1
            )
            # unicorn's package: mypy takes its py2 Uc (a `version_info.major` test it cannot
            # read), which lacks ctl_flush_tb; the py3 Uc that runs has it
            uc.ctl_flush_tb()  # type: ignore[attr-defined]
        elif not on and self._flash_hook is not None:
            uc.hook_del(self._flash_hook)
            self._flash_hook = None
            self.flash_restore()
            uc.mem_protect(0, FLASH_BYTES, UC_PROT_READ | UC_PROT_EXEC)
            uc.ctl_flush_tb()

    def flash_restore(self) -> None:
        """Undo the CPU's own stores to flash (they went to the page buffer)."""
        for a, b in self._flash_shadow.items():
            self.uc.mem_write(a, b)
        self._flash_shadow.clear()

    def _on_invalid(self, uc, access, address, size, value, _ud):
        kind = {
            UC_MEM_READ_UNMAPPED: "read",
            UC_MEM_WRITE_UNMAPPED: "write",
            UC_MEM_FETCH_UNMAPPED: "fetch",
            UC_MEM_WRITE_PROT: "write (read-only memory)",
            UC_MEM_READ_PROT: "read (protected)",
            UC_MEM_FETCH_PROT: "fetch (not executable)",
        }.get(access, f"access {access}")
        pc = uc.reg_read(A.UC_ARM_REG_PC)
        self._fail(
            EmulationError(
                f"invalid {kind} of {size} byte(s) at 0x{address:08x} ({name_of(address)}) "
                f"at pc 0x{pc:08x} ({self.symbolize(pc)})"
            )
        )
        return False

    # ---- events ----
    def at(self, cycle: int, fn: Callable[[], None]) -> None:
        self._seq += 1
        heapq.heappush(self._events, (int(cycle), self._seq, fn))

    @property
    def now(self) -> int:
        return self.cycles.now

    # ---- registers, memory ----
    def reg(self, r: int) -> int:
        return self.uc.reg_read(r)

    def read_u32(self, addr: int) -> int:
        return struct.unpack("<I", self.uc.mem_read(addr, 4))[0]

    def symbolize(self, pc: int) -> str:
        pc &= ~1
        best = None
        for name, (a, size) in self.image.symbols.items():
            a &= ~1
            if a <= pc < a + max(size, 1) and (best is None or a > best[1]):
                best = (name, a)
        return f"{best[0]}+0x{pc - best[1]:x}" if best else "?"

    # ---- exceptions (entry and return in cyclehook.c) ----
    @property
    def active(self) -> list[int]:
        """Active exceptions, innermost last."""
        st = self.cycles.state
        return [st.active[i] for i in range(st.depth)]

    def maybe_take_exception(self) -> bool:
        """Enter the highest-priority pending exception if it may preempt now."""
        nv = self.nvic
        st = self.cycles.state
        if not (nv.pending & nv.enabled or nv.sys_pending):
            st.irq_pending = 0
            return False
        best = nv.best_pending()
        assert best is not None  # something enabled is pending (tested above)
        exc, prio = best
        if self.cycles.try_enter(exc, prio):
            nv.activate(exc)
            return True
        st.irq_pending = 1  # masked or not above the running handler: retried when that ends
        return False

    def _after_returns(self) -> None:
        """Level-sensitive lines: an interrupt whose line is still high is pending again."""
        st = self.cycles.state
        for i in range(st.n_returned):
            line = self.irq_lines.get(st.returned[i] - 16)
            if line is not None and line():
                self.nvic.raise_irq(st.returned[i] - 16)
        st.n_returned = 0

    # ---- running ----
    def reset(self) -> None:
        """The bootloader's hand-off: VTOR at the application, MSP and PC from its vectors."""
        self.nvic.vtor = APP_BASE
        self.cycles.state.vtor = APP_BASE
        self.uc.reg_write(A.UC_ARM_REG_SP, self.read_u32(APP_BASE))
        self.uc.reg_write(A.UC_ARM_REG_PC, self.read_u32(APP_BASE + 4) | 1)

    def run_until(self, cycle: int) -> None:
        """Run the CPU and the events up to cycle `cycle`."""
        uc = self.uc
        st = self.cycles.state
        ev = self._events
        nv = self.nvic
        pc = uc.reg_read(A.UC_ARM_REG_PC)
        while True:
            while ev and ev[0][0] <= st.cycles:
                _, _, fn = heapq.heappop(ev)
                fn()
            if st.cycles >= cycle:
                return
            if nv.pending & nv.enabled or nv.sys_pending:
                if self.maybe_take_exception():
                    pc = st.resume_pc
            else:
                st.irq_pending = 0
            st.stop_at = min(cycle, ev[0][0]) if ev else cycle
            st.stopped_by = 0
            try:
                uc.emu_start(pc | 1, 0xFFFFFFFF)
                if st.n_returned:
                    self._after_returns()
                if self._flash_arm is not None:
                    self._apply_flash_arm()
                # where to go on: the block the hook stopped before, else (a stop from a
                # callback, an exception return) the CPU's PC
                pc = st.resume_pc if st.stopped_by == 1 else uc.reg_read(A.UC_ARM_REG_PC)
                if st.fault_intno:
                    intno, st.fault_intno = st.fault_intno, 0
                    raise EmulationError(
                        f"CPU exception {intno} at pc 0x{st.fault_pc:08x} "
                        f"({self.symbolize(st.fault_pc)}): a fault in the image (a HardFault on "
                        "a board)"
                    )
            except UcError as e:
                if self._pending_error is not None:
                    err, self._pending_error = self._pending_error, None
                    raise err from None
                pc = uc.reg_read(A.UC_ARM_REG_PC)
                raise EmulationError(
                    f"unicorn stopped: {e} at pc 0x{pc:08x} ({self.symbolize(pc)})"
                ) from None
            if self._pending_error is not None:
                err, self._pending_error = self._pending_error, None
                if isinstance(err, SimError):
                    pc = uc.reg_read(A.UC_ARM_REG_PC)
                    raise type(err)(f"{err} (pc near 0x{pc:08x}, {self.symbolize(pc)})") from None
                raise err
