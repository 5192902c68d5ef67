# The Mechaduino image as `pio run -e mechaduino` builds it, with Debian's arm-none-eabi-gcc:
# firmware/src + lib/flaplab_core + the pinned Arduino SAMD framework -> build/firmware/
# firmware.elf and firmware.bin. Run through `make firmware-image` (firmware/firmware.mk), which
# calls this file as a sub-make with -j$(JOBS); objects are kept in build/firmware/image/, so a
# rerun rebuilds only what changed.
#
# The flags come from firmware/tools/image_flags.py, which reads platformio.ini and library.json
# (the one place they are declared) and adds the atmelsam@8.2.0 builder's own.
#
# Parameters:
#   ARDUINO_SAMD_PKGS  directory in PlatformIO's package layout holding framework-arduino-samd/,
#                      framework-cmsis/ and framework-cmsis-atmel/ (PlatformIO's own:
#                      ~/.platformio/packages)
SHELL := /bin/bash
.DEFAULT_GOAL := image
BUILD ?= $(CURDIR)/build
# Default: ../shared/vendor/arduino-samd beside the checkout (for a git worktree, beside the
# repository's main checkout, so every worktree finds the same one).
fw_img_checkout := $(patsubst %/.git,%,$(shell git rev-parse --path-format=absolute --git-common-dir 2>/dev/null))
ARDUINO_SAMD_PKGS ?= $(abspath $(or $(fw_img_checkout),$(CURDIR))/../shared/vendor/arduino-samd)
FW_IMG_CC ?= arm-none-eabi-gcc
FW_IMG_CXX ?= arm-none-eabi-g++
FW_IMG_AR ?= arm-none-eabi-gcc-ar
FW_IMG_OUT := $(BUILD)/firmware
FW_IMG_OBJ := $(FW_IMG_OUT)/image
FW_IMG_FLAGS_MK := $(FW_IMG_OBJ)/flags.mk
FW_IMG_ELF := $(FW_IMG_OUT)/firmware.elf
FW_IMG_BIN := $(FW_IMG_OUT)/firmware.bin
# SAMD21G18A: 256 KB flash less the 8 KB bootloader, 32 KB RAM.
FW_IMG_FLASH_MAX := 253952
FW_IMG_RAM_MAX := 32768

fw_img_need := $(ARDUINO_SAMD_PKGS)/framework-arduino-samd/cores/arduino/Arduino.h \
  $(ARDUINO_SAMD_PKGS)/framework-cmsis/CMSIS/Include/core_cm0plus.h \
  $(ARDUINO_SAMD_PKGS)/framework-cmsis-atmel/CMSIS/Device/ATMEL/sam.h
fw_img_missing := $(strip $(foreach f,$(fw_img_need),$(if $(wildcard $(f)),,$(f))))
ifneq ($(fw_img_missing),)
$(error firmware-image: the Arduino SAMD framework is not at ARDUINO_SAMD_PKGS=$(ARDUINO_SAMD_PKGS) (missing $(firstword $(fw_img_missing))); point ARDUINO_SAMD_PKGS at a PlatformIO packages directory)
endif

# The flags (rewritten only when they change, so objects rebuild only then).
fw_img_gen := $(shell python3 firmware/tools/image_flags.py --pkgs '$(ARDUINO_SAMD_PKGS)' \
  --make '$(FW_IMG_FLAGS_MK)' 2>&1 || echo FAILED)
ifneq ($(fw_img_gen),)
$(error firmware-image: $(fw_img_gen))
endif
include $(FW_IMG_FLAGS_MK)

FW_IMG_LIBDIR_flaplab_core := $(CURDIR)/firmware/lib/flaplab_core/src
FW_IMG_LIBDIR_src := $(CURDIR)/firmware/src
FW_IMG_ARCHIVES := FrameworkArduino FrameworkArduinoVariant SPI flaplab_core

# Include path of every unit: the framework's, then each library's (as PlatformIO's LDF finds
# them for our sources; the framework's own units need only theirs and it does no harm).
FW_IMG_INCLUDES := $(addprefix -I,$(FW_IMG_FRAMEWORK_INCLUDES) $(FW_IMG_LIBDIR_SPI) \
  $(FW_IMG_LIBDIR_flaplab_core))
FW_IMG_CPP := $(FW_IMG_DEFINES) $(FW_IMG_INCLUDES)

fw_img_sources = $(shell find $(1) \( -name '*.c' -o -name '*.cpp' -o -name '*.S' \) -print | LC_ALL=C sort)

# The framework is not ours to make warning-free (PlatformIO shows its warnings; CMSIS 4.5's
# `register` alone gives two per unit): its compiler output goes to OBJ.log, shown on failure.
fw_img_quiet = > $$@.log 2>&1 || { cat $$@.log >&2; exit 1; }

# $(1): unit name, $(2): source dir, $(3): extra CCFLAGS, $(4): extra -I, $(5): output redirect
define fw_img_unit
FW_IMG_SRCS_$(1) := $$(call fw_img_sources,$(2))
FW_IMG_OBJS_$(1) := $$(patsubst $(2)/%,$(FW_IMG_OBJ)/$(1)/%.o,$$(FW_IMG_SRCS_$(1)))
$(FW_IMG_OBJ)/$(1)/%.c.o: $(2)/%.c $(FW_IMG_FLAGS_MK)
	@mkdir -p $$(@D)
	@echo "  CC    $(1)/$$*.c"
	@$(FW_IMG_CC) -o $$@ -c $(FW_IMG_CFLAGS) $(FW_IMG_CCFLAGS) $(3) $(FW_IMG_CPP) $(4) -MMD -MP $$< $(5)
$(FW_IMG_OBJ)/$(1)/%.cpp.o: $(2)/%.cpp $(FW_IMG_FLAGS_MK)
	@mkdir -p $$(@D)
	@echo "  CXX   $(1)/$$*.cpp"
	@$(FW_IMG_CXX) -o $$@ -c $(FW_IMG_CXXFLAGS) $(FW_IMG_CCFLAGS) $(3) $(FW_IMG_CPP) $(4) -MMD -MP $$< $(5)
$(FW_IMG_OBJ)/$(1)/%.S.o: $(2)/%.S $(FW_IMG_FLAGS_MK)
	@mkdir -p $$(@D)
	@echo "  AS    $(1)/$$*.S"
	@$(FW_IMG_CC) -o $$@ -c $(FW_IMG_ASPPFLAGS) $(FW_IMG_CCFLAGS) $(3) $(FW_IMG_CPP) $(4) -MMD -MP $$< $(5)
-include $$(FW_IMG_OBJS_$(1):.o=.d)
endef

FW_IMG_OURS := flaplab_core
$(foreach a,$(FW_IMG_ARCHIVES),$(eval $(call fw_img_unit,$(a),$(FW_IMG_LIBDIR_$(a)),$(if $(filter $(FW_IMG_OURS),$(a)),$(FW_IMG_CORE_LIB_FLAGS)),,$(if $(filter $(FW_IMG_OURS),$(a)),,$(fw_img_quiet)))))
$(eval $(call fw_img_unit,src,$(FW_IMG_LIBDIR_src),$(FW_IMG_SRC_FLAGS),-I$(FW_IMG_LIBDIR_src)))

# One static archive per library, as PlatformIO links them (only referenced members get in).
$(FW_IMG_OBJ)/lib%.a:
	@rm -f $@
	@$(FW_IMG_AR) rc $@ $^

$(foreach a,$(FW_IMG_ARCHIVES),$(eval $(FW_IMG_OBJ)/lib$(a).a: $$(FW_IMG_OBJS_$(a))))

FW_IMG_LIBFILES := $(foreach a,$(FW_IMG_ARCHIVES),$(FW_IMG_OBJ)/lib$(a).a)

$(FW_IMG_ELF): $(FW_IMG_OBJS_src) $(FW_IMG_LIBFILES) $(FW_IMG_LDSCRIPT) $(FW_IMG_FLAGS_MK)
	@echo "  LD    $(notdir $@)"
	@$(FW_IMG_CXX) -o $@.tmp -T $(FW_IMG_LDSCRIPT) $(FW_IMG_LINKFLAGS) $(FW_IMG_OBJS_src) \
	  -Wl,-Map=$(FW_IMG_OUT)/firmware.map -Wl,--start-group $(FW_IMG_LIBFILES) $(FW_IMG_LIBS) -Wl,--end-group
	@mv -f $@.tmp $@

$(FW_IMG_BIN): $(FW_IMG_ELF)
	@arm-none-eabi-objcopy -O binary $< $@.tmp && mv -f $@.tmp $@

.PHONY: image
# Flash = text + data (what the .bin holds), RAM = data + bss (the stack lives in what is left).
image: $(FW_IMG_BIN)
	@arm-none-eabi-size -B -d $(FW_IMG_ELF) | awk -v fmax=$(FW_IMG_FLASH_MAX) -v rmax=$(FW_IMG_RAM_MAX) \
	  'NR==2 { f = $$1 + $$2; r = $$2 + $$3; \
	    printf "firmware image: flash %d of %d B (%.1f%%), RAM %d of %d B (%.1f%%) -> %s\n", \
	      f, fmax, 100 * f / fmax, r, rmax, 100 * r / rmax, "$(FW_IMG_ELF)"; \
	    if (f > fmax || r > rmax) { print "firmware image: over the SAMD21G18A budget" > "/dev/stderr"; exit 1 } }'
