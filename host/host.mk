# host rules for the top-level Makefile (see its header for the shared variables).
#
#   make demo    set up (venv, SIL library), then a short energy-minimisation run on the SIL
#                (flaplab/experiment_files/demo_energy.py: 600 episodes of the report's
#                actor-critic) with a progress bar, then its plots; prints where the run and the plots are
#   make flash   upload the Mechaduino firmware (`flaplab flash`: PlatformIO, else bossac)

ifndef DEMO_RUN
DEMO_RUN := $(CURDIR)/runs/demo-$(shell date +%Y%m%d-%H%M%S)
endif

demo: setup
	@echo "flaplab demo: energy minimisation on the SIL emulator -> $(DEMO_RUN)"
	@start=$$(date +%s); \
	$(PY) -m flaplab.cli train demo_energy --rig sil --run "$(DEMO_RUN)" && \
	$(PY) -m flaplab.cli plot "$(DEMO_RUN)" >/dev/null && \
	echo "flaplab demo: done in $$(( $$(date +%s) - start )) s" && \
	echo "  run:   $(DEMO_RUN)   (config.json, versions.json, episodes.jsonl, telemetry/, checkpoint.pt)" && \
	echo "  plots: $(DEMO_RUN)/plots/rewards.png, trajectories.png, amplitude.png" && \
	echo "  again: .venv/bin/flaplab plot $(DEMO_RUN)"

flash: setup firmware-image
	$(PY) -m flaplab.cli flash $(if $(PORT),--port $(PORT))

# [optim] make bench-optim: CMA-ES, BO, random search and the report's actor-critic over 5 seeds on
# the square wave, energy and small-limit ratio experiments -> build/optim.json (long: hours on 2
# shared cores; runs niced, continues where it stopped; runs in build/bench-optim/)
bench-optim: setup
	nice -n 10 $(PY) bench/optim.py --jobs $(JOBS) --out $(BUILD)/bench-optim --result $(BUILD)/optim.json
	@echo "--- $(BUILD)/optim.json"; cat $(BUILD)/optim.json; echo

# [twin] make bench-twin: identification and twin-assisted training on 3 perturbed rigs x 3 seeds
# (energy and ratio_2; twin vs BO alone vs the report's actor-critic) -> build/twin.json (long:
# JOBS runs at a time, niced, continues where it stopped; runs in build/bench-twin/). Not part of
# make test.
bench-twin: setup sil-lib
	nice -n 10 $(PY) bench/twin.py --jobs $(JOBS) --out $(BUILD)/bench-twin --result $(BUILD)/twin.json

# [twin] make bench-twin-refit: --refit-every from a poor first twin (the placeholder rig) against
# no refit, ratio_2, 3 rigs x 1 seed -> build/twin-refit.json (same run directory as bench-twin:
# the references are shared; it needs no identification)
bench-twin-refit: setup sil-lib
	nice -n 10 $(PY) bench/twin.py --jobs $(JOBS) --refit --seeds 1 --only-experiment ratio_2 \
	  --only-method refit --out $(BUILD)/bench-twin --result $(BUILD)/twin-refit.json

# [twin] make bench-twin-identify: only the identification half of bench-twin (9 identifications
# of 8-16 episodes and their validations, ~10 min) -> build/twin-identify.json (same run directory: reused by
# bench-twin)
bench-twin-identify: setup sil-lib
	nice -n 10 $(PY) bench/twin.py --identify-only --out $(BUILD)/bench-twin \
	  --result $(BUILD)/twin-identify.json

# [sweep] make bench-sweep: a fixed 24-trial SIL sweep (ratio_2 at 20-degree limits x random, cmaes
# x 12 seeds, 150 episodes each), serial and on an embedded Ray instance with 2 CPUs -> build/sweep.json
# (trials, serial_s, ray_s, speedup, overhead_s_per_trial); several minutes on 2 cores
bench-sweep: setup sil-lib
	$(PY) bench/sweep.py --out $(BUILD)/sweep.json

# [link] make reliability: 150-episode SIL runs with byte drop and corruption (1e-4, 1e-3, 1e-2,
# each and both) against the same run on a perfect link, and pipelined PINGs ->
# build/reliability.json (bench/reliability.py; a few minutes)
.PHONY: reliability
reliability: setup sil-lib
	nice -n 10 $(PY) bench/reliability.py --out $(BUILD)/reliability.json
	@echo "--- $(BUILD)/reliability.json"; cat $(BUILD)/reliability.json; echo

# [bo] make bench (BENCH_TARGETS) bo-bench: bench/bo.py -> build/bench.json bo_ask_s_median_at_300
# (the CPU cost of a BO ask at 300 observations in 29 dimensions, one core; ~1 min)
BENCH_TARGETS += bo-bench

.PHONY: bo-bench

bo-bench: setup
	nice -n 10 $(PY) bench/bo.py --out $(BUILD)/bench.json

# [rl] make bench (BENCH_TARGETS) ddpg-bench: bench/ddpg.py -> build/bench.json ddpg_steps_per_s,
# ddpg_limit_steps_per_s (chapter 4's DDPG per CPU second, and its networks' own passes alone)
BENCH_TARGETS += ddpg-bench

.PHONY: ddpg-bench

ddpg-bench: setup adam-lib
	nice -n 10 $(PY) bench/ddpg.py --out $(BUILD)/bench.json

# [rig] make bench (BENCH_TARGETS) rig-bench: bench/rig.py -> build/bench.json rig_utilisation
# (a rig that never waits: 30 episodes of ratio_2 with BO asking ahead over `flaplab sil --speed 1`,
# the time in episodes over the wall time; real time, ~2.5 min; not niced: the SIL keeps real time)
BENCH_TARGETS += rig-bench

.PHONY: rig-bench

rig-bench: setup sil-lib
	$(PY) bench/rig.py --out $(BUILD)/bench.json

# [rl] make adam-lib: build/host/libflaplab_adam.so, torch's foreach Adam step and the soft
# target update in one pass per tensor (host/flaplab/rl/fused_adam.c; flaplab.rl.fused_adam
# builds it through make when a process first needs it and checks it against torch). No
# contraction of multiply-adds but the kernel's own fmaf: its roundings are torch's.
ADAM_LIB := $(BUILD)/host/libflaplab_adam.so
.PHONY: adam-lib
adam-lib: $(ADAM_LIB)
$(ADAM_LIB): host/flaplab/rl/fused_adam.c
	@mkdir -p $(dir $@)
	@set -e; tmp=$@.tmp.$$$$; \
	$(CC) -std=c11 -O3 -ffp-contract=off -fno-math-errno -Wall -Wextra -Werror -fPIC -shared \
	  -fvisibility=hidden $< -lm -o $$tmp; mv -f $$tmp $@
