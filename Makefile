# flaplab — the entry points. `make demo` and `make test` set themselves up on a fresh machine.
#
#   make setup        venv in .venv with the pinned CPU torch and the project (editable), plus the
#                     system toolchains (arm-none-eabi) when they are missing and we may install them;
#                     every other library at the version requirements.lock pins
#   make lock         rewrite requirements.lock from the current .venv (after changing a dependency)
#   make test         lint, typecheck, native C++ tests, cross-compile checks, then all of pytest
#   make lint         ruff (lint + format check) on every Python file
#   make typecheck    mypy on host/ and sim/ (settings in pyproject.toml)
#   make test-quick   the inner loop: pytest without the tests marked slow (make test runs all)
#   make demo         a short energy-minimisation run on the SIL emulator, with progress and plots
#   make fuzz         the long protocol fuzz run -> build/fuzz.json
#   make bench        firmware tick cost, SIL speed, BO ask cost, rig utilisation -> build/bench.json
#   make bench-optim  optimiser comparison over seeds -> build/optim.json
#   make bench-sweep  a 24-trial SIL sweep, serial vs Ray on 2 cores -> build/sweep.json
#   make firmware     native core + SIL library + Cortex-M0+ cross build of the core
#   make flash        upload the Mechaduino firmware (PlatformIO, else bossac: make firmware-image)
#
# Each area adds its own rules in its fragment (protocol/, firmware/, sim/, host/): they append to
# NATIVE_TEST_TARGETS, FIRMWARE_TARGETS, FUZZ_TARGETS and BENCH_TARGETS.
SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV ?= $(CURDIR)/.venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
BUILD := $(CURDIR)/build
JOBS ?= 2
export FLAPLAB_ROOT := $(CURDIR)
export NUMBA_CACHE_DIR := $(BUILD)/numba-cache
export MPLBACKEND := Agg

NATIVE_TEST_TARGETS :=
FIRMWARE_TARGETS :=
FUZZ_TARGETS :=
BENCH_TARGETS :=

.PHONY: help setup setup-system lock lint typecheck test test-quick native-test pytest fuzz bench bench-optim bench-sweep demo firmware flash clean

help:
	@sed -n '/^[^#]/q;p' Makefile | sed 's/^# \{0,1\}//'

setup: setup-system $(VENV)/.installed

setup-system:
	@scripts/setup-system.sh

# requirements.lock: the versions the project's results were made with (torch, pip and setuptools
# are pinned elsewhere: constraints.txt and the lines above). A run directory holds the lock of
# the environment that made it.
lock: $(VENV)/.installed
	$(PY) -c "from flaplab.runs import environment_lock; print(environment_lock(), end='')" \
	  | grep -v -i -E '^(torch|pip|setuptools|wheel)==' > requirements.lock.tmp
	mv -f requirements.lock.tmp requirements.lock

$(VENV)/.installed: pyproject.toml constraints.txt requirements.lock
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q -c constraints.txt -c requirements.lock -e '.[dev]'
	@touch $@

include protocol/protocol.mk
include firmware/firmware.mk
include sim/sim.mk
include host/host.mk

native-test: setup $(NATIVE_TEST_TARGETS)

pytest: setup
	$(PY) -m pytest -q -n $(JOBS) tests

# ruff's rules and format are in pyproject.toml; `ruff format .` fixes the format.
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

typecheck: setup
	$(VENV)/bin/mypy

test: lint typecheck native-test pytest

test-quick: setup
	$(PY) -m pytest -q -n $(JOBS) -m "not slow" tests

fuzz: setup $(FUZZ_TARGETS)

bench: setup $(BENCH_TARGETS)
	@echo "--- $(BUILD)/bench.json"; cat $(BUILD)/bench.json; echo

firmware: setup $(FIRMWARE_TARGETS)

clean:
	rm -rf $(BUILD)
