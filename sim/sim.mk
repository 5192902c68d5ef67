# sim rules for the top-level Makefile (see its header for the shared variables).
#
#   make bench   (BENCH_TARGETS) sim-bench: bench/sil.py -> build/bench.json keys
#                sil_realtime_factor, peer_scipy_realtime_factor (and their details);
#                image-bench: bench/image.py -> image_tick_cycles_mean/_max,
#                image_irq_off_cycles_max, image_emulation_realtime_factor
# The sim tests (tests/sim) build the SIL library themselves through `make sil-lib`.

BENCH_TARGETS += sim-bench

.PHONY: sim-bench

sim-bench: setup sil-lib
	nice -n 10 $(PY) bench/sil.py --out $(BUILD)/bench.json

# ---- the SAMD21 emulator's cycle hook (flaplab_sim.samd21.cycles loads it) -------------------
#   make samd21-hook  build/samd21/libcyclehook.so, against the unicorn wheel's own library
SAMD21_HOOK := $(BUILD)/samd21/libcyclehook.so
SAMD21_UC_DIR = $(shell $(PY) -c 'import os, unicorn; print(os.path.dirname(unicorn.__file__))')
.PHONY: samd21-hook
samd21-hook: $(SAMD21_HOOK)
$(SAMD21_HOOK): sim/flaplab_sim/samd21/cyclehook.c
	@mkdir -p $(dir $@)
	@set -e; uc=$(SAMD21_UC_DIR); tmp=$@.tmp.$$$$; \
	$(CC) -std=c11 -O2 -Wall -Wextra -Werror -fPIC -shared -I$$uc/include $< \
	  -L$$uc/lib -l:libunicorn.so.2 -Wl,-rpath,$$uc/lib -o $$tmp; mv -f $$tmp $@

# ---- the real image on the emulated SAMD21: TC5_Handler cycles per tick ----------------------
BENCH_TARGETS += image-bench
.PHONY: image-bench
image-bench: setup firmware-image samd21-hook sil-lib
	nice -n 10 $(PY) bench/image.py --out $(BUILD)/bench.json
