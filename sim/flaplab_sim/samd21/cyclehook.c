/* Cycle accounting of the SAMD21 emulator (flaplab_sim.samd21.cycles): unicorn hooks in C, so
 * the per-block cost runs without coming back to Python.
 *
 * cyc_block (UC_HOOK_BLOCK): adds the block's cost from a prefix sum over the flash's halfwords
 * (cost[i] = cycles of the instruction starting at halfword i, wait states included; built in
 * Python with capstone), one extra cycle when the previous block ended in a conditional branch
 * that was taken (the block does not follow it: 1 + the wait states), and stops the emulation once the count reaches
 * stop_at (the next peripheral event).
 * cyc_primask (UC_HOOK_CODE on each CPSID/CPSIE/MSR PRIMASK): measures every interrupts-off
 * section to the cycle, and stops the emulation at the next block when interrupts come back on
 * while one is pending (so Python delivers it at once).
 */
#include <stdint.h>
#include <unicorn/unicorn.h>

typedef struct {
  uint64_t cycles;        /* cycles before the current block started + its cost */
  uint64_t stop_at;       /* stop before the first block that starts at or after it */
  const uint64_t *prefix; /* prefix[i]: cost of halfwords [0, i); n_hw + 1 entries */
  const uint8_t *cond;    /* cond[i]: extra cycles if the conditional branch ending at halfword i is taken */
  const uint8_t *kind;    /* primask instruction at halfword i: 1 cpsid, 2 cpsie, 16+r msr rN */
  uint32_t n_hw;
  uint32_t ram_cost;      /* per halfword outside flash (RAM code: none expected) */
  uint64_t prev_end;
  uint32_t prev_cond;
  uint64_t block_cycles;  /* count at the start of the current block */
  uint64_t block_addr;
  uint64_t blocks;
  /* interrupts-off sections */
  uint32_t off;
  uint64_t off_since;
  uint64_t off_since_pc;
  uint64_t off_max;
  uint64_t off_max_pc;    /* where the longest section began */
  uint64_t off_count;
  uint64_t off_total;
  uint32_t irq_pending;   /* set by Python: an interrupt waits (for PRIMASK or a return) */
  uint32_t stopped_by;    /* 1 stop_at */
  /* exceptions (entry by cyc_try_enter, return by cyc_intr) */
  uint32_t entry_cycles;  /* charged on entry (latency + wait states) */
  uint32_t return_cycles;
  uint32_t vtor;
  int32_t depth;
  uint32_t active[8];       /* exception numbers, innermost last */
  uint32_t active_prio[8];
  uint64_t active_since[8]; /* cycle of entry */
  uint64_t isr_count[64];
  uint64_t isr_total[64];
  uint64_t isr_max[64];
  uint32_t returned[16];    /* exceptions returned from since Python last looked */
  uint32_t n_returned;
  uint32_t trace_exc;       /* record every duration of this exception ... */
  uint32_t *trace_buf;      /* ... here (trace_cap entries, ring) */
  uint32_t trace_cap;
  uint64_t trace_n;
  uint32_t fault_intno;     /* a CPU exception other than a return: the emulation stops */
  uint64_t fault_pc;
  uint64_t resume_pc;       /* where to resume after a stop at a block (or an entry) */
} cyc_state;

static inline uint64_t cost_between(const cyc_state *s, uint64_t a, uint64_t b) {
  uint64_t i0 = a >> 1, i1 = b >> 1;
  if (i1 <= s->n_hw) return s->prefix[i1] - s->prefix[i0];
  return (i1 - i0) * s->ram_cost;
}

void cyc_block(uc_engine *uc, uint64_t addr, uint32_t size, void *user) {
  cyc_state *s = (cyc_state *)user;
  uint64_t c = s->cycles;
  if (s->prev_cond && s->prev_end != addr) c += s->prev_cond;
  s->prev_cond = 0; /* charged once, even if this block is stopped and entered again */
  s->cycles = c;
  if (c >= s->stop_at) {
    /* A stop requested here comes before the block runs: the block is not charged, and the
       emulation resumes at its start. */
    s->stopped_by = 1;
    s->resume_pc = addr;
    uc_emu_stop(uc);
    return;
  }
  s->block_cycles = c;
  s->block_addr = addr;
  s->cycles = c + cost_between(s, addr, addr + size);
  s->prev_end = addr + size;
  uint64_t i1 = (addr + size) >> 1;
  s->prev_cond = i1 <= s->n_hw ? s->cond[i1] : 0;
  s->blocks++;
}

static void off_end(cyc_state *s, uint64_t now) {
  uint64_t d = now - s->off_since;
  s->off_total += d;
  s->off_count++;
  if (d > s->off_max) {
    s->off_max = d;
    s->off_max_pc = s->off_since_pc;
  }
  s->off = 0;
}

void cyc_primask(uc_engine *uc, uint64_t addr, uint32_t size, void *user) {
  (void)size;
  cyc_state *s = (cyc_state *)user;
  uint64_t now = s->block_cycles + cost_between(s, s->block_addr, addr);
  uint32_t k = (addr >> 1) < s->n_hw ? s->kind[addr >> 1] : 0;
  int disable;
  if (k == 1) {
    disable = 1;
  } else if (k == 2) {
    disable = 0;
  } else if (k >= 16) {
    uint32_t v = 0;
    uc_reg_read(uc, UC_ARM_REG_R0 + (int)(k - 16), &v);
    disable = v & 1u;
  } else {
    return;
  }
  if (disable) {
    if (!s->off) {
      s->off = 1;
      s->off_since = now;
      s->off_since_pc = addr;
    }
  } else {
    if (s->off) off_end(s, now);
    /* Stop at the next block (a stop requested here would come before this instruction runs,
       with interrupts still off): the pending interrupt is taken there. */
    if (s->irq_pending) s->stop_at = 0;
  }
}

static const int frame_regs[8] = {UC_ARM_REG_R0, UC_ARM_REG_R1, UC_ARM_REG_R2, UC_ARM_REG_R3,
                                  UC_ARM_REG_R12, UC_ARM_REG_LR, UC_ARM_REG_PC, UC_ARM_REG_XPSR};

/* Enter exception exc (priority prio) if it may preempt now: PRIMASK clear and prio above the
   execution priority. The ARMv6-M entry: the 8-word frame on the main stack (8-byte aligned,
   xPSR bit 9 telling), LR = EXC_RETURN, IPSR = exc, PC = the vector. Returns 1 if entered. */
int cyc_try_enter(uc_engine *uc, cyc_state *s, uint32_t exc, uint32_t prio) {
  uint32_t primask = 0;
  uc_reg_read(uc, UC_ARM_REG_PRIMASK, &primask);
  if (primask & 1) {
    s->irq_pending = 1;
    return 0;
  }
  uint32_t cur = s->depth > 0 ? s->active_prio[s->depth - 1] : 256;
  if (prio >= cur || s->depth >= 8) return 0;
  uint32_t v[8];
  for (int i = 0; i < 8; i++) uc_reg_read(uc, frame_regs[i], &v[i]);
  uint32_t sp = 0;
  uc_reg_read(uc, UC_ARM_REG_SP, &sp);
  uint32_t align = sp & 4;
  sp = (sp - 32) & ~7u;
  if (align) v[7] |= 1u << 9;
  v[6] &= ~1u;
  uc_mem_write(uc, sp, v, 32);
  uc_reg_write(uc, UC_ARM_REG_SP, &sp);
  uint32_t lr = s->depth > 0 ? 0xFFFFFFF1u : 0xFFFFFFF9u;
  uc_reg_write(uc, UC_ARM_REG_LR, &lr);
  uint32_t xpsr = (1u << 24) | exc;
  uc_reg_write(uc, UC_ARM_REG_XPSR, &xpsr);
  uint32_t handler = 0;
  uc_mem_read(uc, s->vtor + 4 * exc, &handler, 4);
  handler |= 1;
  uc_reg_write(uc, UC_ARM_REG_PC, &handler);
  s->resume_pc = handler & ~1u;
  s->active[s->depth] = exc;
  s->active_prio[s->depth] = prio;
  s->active_since[s->depth] = s->cycles;
  s->depth++;
  s->cycles += s->entry_cycles;
  s->prev_cond = 0;
  s->irq_pending = 0;
  return 1;
}

/* UC_HOOK_INTR: a branch to EXC_RETURN in handler mode (QEMU's exception exit, 8) is the
   exception return: pop the frame, resume. Anything else is a fault: stop. */
void cyc_intr(uc_engine *uc, uint32_t intno, void *user) {
  cyc_state *s = (cyc_state *)user;
  if (intno != 8 || s->depth <= 0) {
    uint32_t pc = 0;
    uc_reg_read(uc, UC_ARM_REG_PC, &pc);
    s->fault_intno = intno ? intno : 0xFFFF;
    s->fault_pc = pc;
    uc_emu_stop(uc);
    return;
  }
  uint32_t sp = 0, v[8];
  uc_reg_read(uc, UC_ARM_REG_SP, &sp);
  uc_mem_read(uc, sp, v, 32);
  sp += 32;
  if (v[7] & (1u << 9)) sp += 4;
  for (int i = 0; i < 6; i++) uc_reg_write(uc, frame_regs[i], &v[i]);
  uint32_t xpsr = v[7] & ~(1u << 9);
  uc_reg_write(uc, UC_ARM_REG_XPSR, &xpsr);
  uc_reg_write(uc, UC_ARM_REG_SP, &sp);
  uint32_t pc = v[6] | 1u;
  uc_reg_write(uc, UC_ARM_REG_PC, &pc);
  s->depth--;
  uint32_t exc = s->active[s->depth];
  s->cycles += s->return_cycles;
  s->prev_cond = 0;
  uint64_t d = s->cycles - s->active_since[s->depth];
  if (exc < 64) {
    s->isr_count[exc]++;
    s->isr_total[exc] += d;
    if (d > s->isr_max[exc]) s->isr_max[exc] = d;
  }
  if (exc == s->trace_exc && s->trace_buf && s->trace_cap) {
    s->trace_buf[s->trace_n % s->trace_cap] = (uint32_t)d;
    s->trace_n++;
  }
  if (s->n_returned < 16) s->returned[s->n_returned++] = exc;
  if (s->irq_pending || s->n_returned >= 16) s->stop_at = 0; /* tail-chain: Python takes it */
}

int cyc_install_intr(uc_engine *uc, cyc_state *s, uc_hook *hook) {
  return uc_hook_add(uc, hook, UC_HOOK_INTR, (void *)cyc_intr, s, (uint64_t)1, (uint64_t)0);
}

/* Python calls these through ctypes to install the hooks on its Uc handle. */
int cyc_install(uc_engine *uc, cyc_state *s, uc_hook *block_hook) {
  return uc_hook_add(uc, block_hook, UC_HOOK_BLOCK, (void *)cyc_block, s, (uint64_t)1, (uint64_t)0);
}

int cyc_install_primask(uc_engine *uc, cyc_state *s, uc_hook *hook, uint64_t addr) {
  return uc_hook_add(uc, hook, UC_HOOK_CODE, (void *)cyc_primask, s, addr, addr);
}
