# firmware rules for the top-level Makefile (see its header for the shared variables).
#
#   make sil-lib          build/sil/libflaplab_sil.so: the core + SIL board layer (sil_api.h)
#   make validator-lib    build/host/libflaplab_validator.so: the core's trajectory validator for the
#                         host's out-of-bounds decision (firmware/host/validator_api.h)
#   make firmware-test    native tests of the core, the board layer against the Arduino API
#                         stub, and the Cortex-M0+ link check (part of `make test`)
#   make firmware-arm     build/arm/flaplab_core.elf: the core cross-compiled and linked for
#                         Cortex-M0+; fails if malloc/free/new or any double routine is linked
#   make firmware-bench   bench/tick.py: emulated tick cost on Cortex-M0+ -> build/bench.json
#   make firmware-image   build/firmware/firmware.elf + .bin: the image `pio run -e mechaduino`
#                         builds, against the Arduino SAMD framework at ARDUINO_SAMD_PKGS
#                         (firmware/image.mk; part of `make test`); prints flash/RAM use
#
# Every output is written to a temporary name in its directory and renamed (parallel builds).

FW_CORE := firmware/lib/flaplab_core/src
FW_CORE_SRC := $(wildcard $(FW_CORE)/*.cpp) $(wildcard $(FW_CORE)/protocol/*.cpp)
FW_CORE_HDR := $(wildcard $(FW_CORE)/*.h) $(wildcard $(FW_CORE)/protocol/*.h)
FW_WARN := -std=c++17 -Wall -Wextra -Werror -Wdouble-promotion -Wshadow
FW_NOEXC := -fno-exceptions -fno-rtti
FW_CXX ?= g++
FW_ARM_CXX ?= arm-none-eabi-g++
FW_ARM_FLAGS := -mcpu=cortex-m0plus -mthumb -Os -ffunction-sections -fdata-sections $(FW_NOEXC)
FW_OUT := $(BUILD)/firmware
fw_comma := ,
FW_ARM_OUT := $(BUILD)/arm
SIL_OUT := $(BUILD)/sil

# $(1): output, $(2): command writing to $$tmp
define fw_atomic
	@mkdir -p $(dir $(1))
	@set -e; tmp=$(1).tmp.$$$$; $(2); mv -f $$tmp $(1)
endef

NATIVE_TEST_TARGETS += firmware-test firmware-image
FIRMWARE_TARGETS += sil-lib validator-lib firmware-arm firmware-test firmware-image
BENCH_TARGETS += firmware-bench

.PHONY: sil-lib validator-lib firmware-test firmware-arm firmware-bench firmware-core-testlib \
  firmware-stub-build firmware-image

# ---- the Mechaduino image (firmware/image.mk, its own sub-make so it runs -j$(JOBS)) ---------
# ARDUINO_SAMD_PKGS (and ARDUINO_SAMD_SERVO) pass through the environment when set.
firmware-image:
	@$(MAKE) --no-print-directory -j$(JOBS) -f firmware/image.mk BUILD=$(BUILD) image

# ---- SIL library --------------------------------------------------------------------------
SIL_SRC := firmware/sil/sil_board.cpp
SIL_LDFLAGS := -Wl,--version-script=firmware/sil/libflaplab_sil.map
# -O3 and link-time optimisation across the core's files and the board layer (its calls into the
# controller and the board inlined): ~3% off the lockstep tick, the same results (no fast-math,
# no -march: the same IEEE operations; bench/sil.py checks the outputs against the plant alone)
SIL_OPT := -O3 -flto
$(SIL_OUT)/libflaplab_sil.so: $(FW_CORE_SRC) $(FW_CORE_HDR) $(SIL_SRC) firmware/sil/sil_board.h firmware/sil/sil_api.h firmware/sil/libflaplab_sil.map firmware/firmware.mk
	$(call fw_atomic,$@,$(FW_CXX) $(FW_WARN) $(SIL_OPT) -fPIC -shared -fvisibility=hidden \
	  $(SIL_LDFLAGS) -I$(FW_CORE) -Ifirmware/sil \
	  $(SIL_SRC) $(FW_CORE_SRC) -o $$tmp)

sil-lib: $(SIL_OUT)/libflaplab_sil.so

# ---- the core's trajectory validator for the host (flaplab.action decides with it) ----------
VALIDATOR_OUT := $(BUILD)/host
VALIDATOR_SRC := firmware/host/validator_api.cpp $(FW_CORE)/validate.cpp $(FW_CORE)/tables.cpp
$(VALIDATOR_OUT)/libflaplab_validator.so: $(VALIDATOR_SRC) firmware/host/validator_api.h $(FW_CORE_HDR)
	$(call fw_atomic,$@,$(FW_CXX) $(FW_WARN) $(FW_NOEXC) -O2 -fPIC -shared -fvisibility=hidden \
	  -I$(FW_CORE) -Ifirmware/host $(VALIDATOR_SRC) -o $$tmp)

validator-lib: $(VALIDATOR_OUT)/libflaplab_validator.so

# ---- core parts as a C library for pytest + ctypes ------------------------------------------
FW_TESTLIB_SRC := firmware/test/core_capi.cpp
$(FW_OUT)/libflaplab_core_test.so: $(FW_CORE_SRC) $(FW_CORE_HDR) $(FW_TESTLIB_SRC)
	$(call fw_atomic,$@,$(FW_CXX) $(FW_WARN) $(FW_NOEXC) -O2 -fPIC -shared -fvisibility=hidden \
	  -I$(FW_CORE) -Ifirmware/test $(FW_TESTLIB_SRC) $(FW_CORE_SRC) -o $$tmp)

firmware-core-testlib: $(FW_OUT)/libflaplab_core_test.so

# ---- Cortex-M0+ cross build and link check --------------------------------------------------
# The core + a harness main linked with newlib-nano/nosys. The link fails the build if the heap
# (malloc/free/new/delete) or any double-precision routine got in; flash and RAM are printed.
FW_ARM_HARNESS := firmware/test/arm/harness.cpp
FW_ARM_CHECK := firmware/tools/check_arm_symbols.sh
$(FW_ARM_OUT)/flaplab_core.elf: $(FW_CORE_SRC) $(FW_CORE_HDR) $(FW_ARM_HARNESS) $(FW_ARM_CHECK)
	@mkdir -p $(FW_ARM_OUT)
	@set -e; tmp=$@.tmp.$$$$; \
	$(FW_ARM_CXX) $(FW_WARN) $(FW_ARM_FLAGS) -fno-threadsafe-statics -I$(FW_CORE) \
	  $(FW_ARM_HARNESS) $(FW_CORE_SRC) --specs=nano.specs --specs=nosys.specs \
	  -Wl,--gc-sections -Wl,-Map=$$tmp.map -o $$tmp; \
	$(FW_ARM_CHECK) $$tmp || { rm -f $$tmp $$tmp.map; exit 1; }; \
	mv -f $$tmp.map $@.map; mv -f $$tmp $@

firmware-arm: $(FW_ARM_OUT)/flaplab_core.elf
	@arm-none-eabi-size $< | awk 'NR==2 {printf "firmware: Cortex-M0+ core + harness: flash %d B (text %d + data %d), RAM %d B (data %d + bss %d)\n", $$1+$$2, $$1, $$2, $$2+$$3, $$2, $$3}'

# ---- tick cost bench -------------------------------------------------------------------------
firmware-bench: $(FW_ARM_OUT)/flaplab_core.elf
	nice -n 10 $(PY) bench/tick.py --out $(BUILD)/bench.json

# The symbol check must refuse a program that links double routines and malloc.
$(FW_ARM_OUT)/forbidden.ok: firmware/test/arm/forbidden.cpp $(FW_ARM_CHECK)
	@mkdir -p $(FW_ARM_OUT)
	@set -e; tmp=$(FW_ARM_OUT)/forbidden.elf.$$$$; \
	$(FW_ARM_CXX) -mcpu=cortex-m0plus -mthumb -Os $(FW_NOEXC) $< --specs=nano.specs --specs=nosys.specs -o $$tmp; \
	if $(FW_ARM_CHECK) $$tmp 2>/dev/null; then echo "firmware: the Cortex-M0+ symbol check missed double/malloc" >&2; rm -f $$tmp; exit 1; fi; \
	rm -f $$tmp; touch $@

# ---- native unit tests of the core (ASan + UBSan) ---------------------------------------------
# (with the board conformance checks run on the fake board and the SIL board)
$(FW_OUT)/test_core: firmware/test/test_core.cpp firmware/test/board_conformance.h firmware/sil/sil_board.h $(FW_CORE_SRC) $(FW_CORE_HDR)
	$(call fw_atomic,$@,$(FW_CXX) $(FW_WARN) -O1 -g -fsanitize=address$(fw_comma)undefined \
	  -fno-sanitize-recover=all -I$(FW_CORE) -Ifirmware/sil -Ifirmware/test firmware/test/test_core.cpp \
	  $(FW_CORE_SRC) -o $$tmp)

# ---- the Mechaduino board layer against the Arduino/SPI host stub -----------------------------
FW_BOARD_SRC := $(wildcard firmware/src/*.cpp)
FW_BOARD_HDR := $(wildcard firmware/src/*.h)
FW_STUB := firmware/test/arduino_stub
FW_STUB_SRC := $(FW_STUB)/stub.cpp $(FW_STUB)/stub_main.cpp
$(FW_OUT)/board_stub_test: $(FW_BOARD_SRC) $(FW_BOARD_HDR) $(FW_STUB_SRC) $(wildcard $(FW_STUB)/*.h) firmware/test/board_conformance.h $(FW_CORE_SRC) $(FW_CORE_HDR)
	$(call fw_atomic,$@,$(FW_CXX) $(FW_WARN) $(FW_NOEXC) -O1 -DFLAPLAB_HOST_STUB -I$(FW_STUB) -I$(FW_CORE) -Ifirmware/test \
	  -Ifirmware/src $(FW_BOARD_SRC) $(FW_STUB_SRC) $(FW_CORE_SRC) -o $$tmp)

firmware-stub-build: $(FW_OUT)/board_stub_test

firmware-test: $(FW_OUT)/test_core $(FW_OUT)/board_stub_test firmware-arm $(FW_ARM_OUT)/forbidden.ok
	@$(FW_OUT)/test_core
	@timeout 120 $(FW_OUT)/board_stub_test
