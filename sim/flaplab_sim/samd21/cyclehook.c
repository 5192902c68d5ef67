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
  uint32_t irq_pending;   /* set by Python: stop when interrupts are enabled again */
  uint32_t stopped_by;    /* 1 stop_at, 2 irq enabled */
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

/* Python calls these through ctypes to install the hooks on its Uc handle. */
int cyc_install(uc_engine *uc, cyc_state *s, uc_hook *block_hook) {
  return uc_hook_add(uc, block_hook, UC_HOOK_BLOCK, (void *)cyc_block, s, (uint64_t)1, (uint64_t)0);
}

int cyc_install_primask(uc_engine *uc, cyc_state *s, uc_hook *hook, uint64_t addr) {
  return uc_hook_add(uc, hook, UC_HOOK_CODE, (void *)cyc_primask, s, addr, addr);
}
