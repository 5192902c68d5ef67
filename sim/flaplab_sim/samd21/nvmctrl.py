"""NVMCTRL (datasheet ch. 22): flash wait states, the page buffer and the erase/write commands.

Flash: 64-byte pages, rows of 4 pages (256 bytes). Stores to flash addresses fill the page buffer
(while a write is under way, after PBC or ER until WP, the machine hands the CPU's stores to
`buffer_store` and undoes them in memory; a store to flash at any other time stops the emulation);
WP writes the buffer to the page at ADDR (a flash bit only goes 1 -> 0: write after erase), ER
erases the row at ADDR to 0xFF, PBC clears the buffer to 0xFF. ADDR counts 16-bit words. With
CTRLB.MANW = 0 a page is written when its last word is stored. The CPU stalls while a command runs
(it fetches from the flash): the machine's clock jumps by the command's time, tFPP = 2.5 ms for a
page write and tFRE = 6 ms for a row erase (the datasheet's maximum NVM timings), so the control
interrupt is late meanwhile, as on the chip. Unknown commands stop the emulation.
"""

from __future__ import annotations

from .regs import Peripheral

PAGE, ROW = 64, 256
CMD_ER, CMD_WP, CMD_PBC, CMD_INVALL = 0x02, 0x04, 0x44, 0x46
WRITE_CYCLES = 48_000_000 * 25 // 10_000  # 2.5 ms
ERASE_CYCLES = 48_000_000 * 6 // 1000  # 6 ms


class Nvmctrl(Peripheral):
    name = "NVMCTRL"

    def __init__(self, machine, base: int = 0x41004000) -> None:
        super().__init__(base)
        self.m = machine
        machine.flash_write = self.buffer_store
        self.buf = bytearray(b"\xff" * PAGE)
        self.buf_page: int | None = None
        self.addr = 0
        self.ctrlb = self.reg("CTRLB", 0x04, 4, value=0x00000080)
        r = self.reg
        r("CTRLA", 0x00, 2, on_read=lambda: 0, on_write=self._command)
        r("PARAM", 0x08, 4, value=(3 << 16) | 4096, mask=0)  # PSZ 64 B, 4096 pages
        r("INTENCLR", 0x0C, 1, strobe=True, on_write=lambda v: None, on_read=lambda: 0)
        r("INTENSET", 0x10, 1, strobe=True, on_write=self._no_irq, on_read=lambda: 0)
        r("INTFLAG", 0x14, 1, strobe=True, on_read=lambda: 1, on_write=lambda v: None)
        r("STATUS", 0x18, 2, strobe=True, on_read=lambda: 0, on_write=lambda v: None)
        r("ADDR", 0x1C, 4, on_read=lambda: self.addr, on_write=self._addr)
        r("LOCK", 0x20, 2, value=0xFFFF, mask=0)
        self.writes = 0
        self.erases = 0

    @property
    def wait_states(self) -> int:
        return (self.ctrlb.value >> 1) & 0xF

    def _no_irq(self, v: int) -> None:
        if v:
            raise NotImplementedError("NVMCTRL interrupts are not modelled")

    def _addr(self, v: int) -> None:
        self.addr = v & 0x3FFFFF

    def buffer_store(self, addr: int, size: int, value: int) -> None:
        page = addr & ~(PAGE - 1)
        if self.buf_page is not None and self.buf_page != page:
            pass  # the buffer has no address of its own: WP writes it wherever ADDR says
        self.buf_page = page
        off = addr - page
        self.buf[off : off + size] = value.to_bytes(size, "little")
        if not self.ctrlb.value & 0x80 and off + size == PAGE:  # MANW = 0: automatic write
            self._write_page(page)

    def _write_page(self, page: int) -> None:
        self.m.flash_restore()
        cur = bytes(self.m.uc.mem_read(page, PAGE))
        new = bytes(a & b for a, b in zip(cur, self.buf, strict=True))
        self.m.uc.mem_write(page, new)
        self.buf[:] = b"\xff" * PAGE
        self.writes += 1
        self.m.cycles.charge(WRITE_CYCLES)

    def _command(self, v: int) -> None:
        if (v >> 8) != 0xA5:
            raise NotImplementedError(f"NVMCTRL CTRLA write 0x{v:04x} without the CMDEX key")
        cmd = v & 0x7F
        byte_addr = self.addr * 2
        self.m.flash_restore()
        if cmd == CMD_ER:
            row = byte_addr & ~(ROW - 1)
            if row < 0x2000:
                raise NotImplementedError("NVMCTRL: erase of the bootloader's rows")
            self.m.uc.mem_write(row, b"\xff" * ROW)
            self.erases += 1
            self.m.arm_flash_writes(True)
            self.m.cycles.charge(ERASE_CYCLES)
        elif cmd == CMD_WP:
            page = byte_addr & ~(PAGE - 1)
            if page < 0x2000:
                raise NotImplementedError("NVMCTRL: write to the bootloader's pages")
            self._write_page(page)
            self.m.arm_flash_writes(False)
        elif cmd == CMD_PBC:
            self.buf[:] = b"\xff" * PAGE
            self.m.arm_flash_writes(True)
        elif cmd == CMD_INVALL:
            pass
        else:
            raise NotImplementedError(f"NVMCTRL command 0x{cmd:02x} is not modelled")
