# protocol rules for the top-level Makefile (see its header for the shared variables).
#
#   make protocol-gen      regenerate protocol_schema.h, config_fields.h, the host's generated
#                          modules (device_config.py), SPEC.md's tables and vectors.json from messages.toml
#   make protocol-test     generated files current + native codec unit test + Cortex-M0+ build
#   make protocol-tools    the native vector driver and the sanitizer fuzz harness (pytest uses them)
#   make protocol-fuzz     the long fuzz run (part of `make fuzz`) -> build/fuzz.json
#
# Native outputs go to build/protocol/, written atomically (several pytest workers may build).

PROTO_SRC := firmware/lib/flaplab_core/src/protocol
PROTO_CPP := $(PROTO_SRC)/crc32.cpp $(PROTO_SRC)/cobs.cpp $(PROTO_SRC)/frame.cpp
PROTO_HDR := $(wildcard $(PROTO_SRC)/*.h)
PROTO_OUT := $(BUILD)/protocol
PROTO_WARN := -std=c++17 -Wall -Wextra -Werror -Wdouble-promotion -Wconversion -Wsign-conversion -Wshadow
PROTO_CXX ?= g++
PROTO_ARM_CXX ?= arm-none-eabi-g++
PROTO_ARM_FLAGS := -mcpu=cortex-m0plus -mthumb -Os -fno-exceptions -fno-rtti -ffunction-sections -fdata-sections
PROTO_SAN := -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
PROTO_FUZZ_SEED ?= 1
PROTO_FUZZ_FRAMES_CPP ?= 1000000
PROTO_FUZZ_FRAMES_PY ?= 100000

NATIVE_TEST_TARGETS += protocol-test
FUZZ_TARGETS += protocol-fuzz

.PHONY: protocol-gen protocol-check-gen protocol-test protocol-tools protocol-driver protocol-fuzzer protocol-arm protocol-fuzz

protocol-gen:
	$(PY) protocol/gen_cpp.py
	$(PY) protocol/gen_py.py
	$(PY) protocol/gen_spec.py
	$(PY) protocol/vectors/make_vectors.py

protocol-check-gen:
	@$(PY) protocol/gen_cpp.py --check
	@$(PY) protocol/gen_py.py --check

# $(1): output, $(2): compiler + flags, $(3): sources
define proto_link
	@mkdir -p $(PROTO_OUT)
	$(2) -I$(PROTO_SRC) $(3) -o $(1).tmp.$$$$ && mv -f $(1).tmp.$$$$ $(1)
endef

$(PROTO_OUT)/codec_test: protocol/native/codec_test.cpp $(PROTO_CPP) $(PROTO_HDR)
	$(call proto_link,$@,$(PROTO_CXX) $(PROTO_WARN) -O1,protocol/native/codec_test.cpp $(PROTO_CPP))

$(PROTO_OUT)/vector_driver: protocol/native/vector_driver.cpp $(PROTO_CPP) $(PROTO_HDR)
	$(call proto_link,$@,$(PROTO_CXX) $(PROTO_WARN) -O1,protocol/native/vector_driver.cpp $(PROTO_CPP))

$(PROTO_OUT)/fuzz_decoder: protocol/fuzz/fuzz_decoder.cpp $(PROTO_CPP) $(PROTO_HDR)
	$(call proto_link,$@,$(PROTO_CXX) $(PROTO_WARN) $(PROTO_SAN),protocol/fuzz/fuzz_decoder.cpp $(PROTO_CPP))

# The codec as the board builds it: every source and every header's inline code, Cortex-M0+.
$(PROTO_OUT)/arm/codec.a: $(PROTO_CPP) $(PROTO_HDR) protocol/native/arm_use.cpp
	@mkdir -p $(PROTO_OUT)/arm
	@set -e; tmp=$$(mktemp -d $(PROTO_OUT)/arm/tmp.XXXXXX); \
	for f in $(PROTO_CPP) protocol/native/arm_use.cpp; do \
	  $(PROTO_ARM_CXX) $(PROTO_WARN) $(PROTO_ARM_FLAGS) -I$(PROTO_SRC) -c $$f -o $$tmp/$$(basename $$f .cpp).o; \
	done; \
	arm-none-eabi-ar rcs $$tmp/codec.a $$tmp/*.o; mv -f $$tmp/codec.a $@; rm -rf $$tmp

protocol-arm: $(PROTO_OUT)/arm/codec.a
	@arm-none-eabi-size -t $< | tail -1 | awk '{print "protocol: Cortex-M0+ codec text " $$1 " B, data " $$2 " B, bss " $$3 " B"}'

protocol-driver: $(PROTO_OUT)/vector_driver
protocol-fuzzer: $(PROTO_OUT)/fuzz_decoder
protocol-tools: protocol-driver protocol-fuzzer

protocol-test: protocol-check-gen $(PROTO_OUT)/codec_test protocol-arm
	@$(PY) protocol/vectors/make_vectors.py --check
	@$(PY) protocol/gen_spec.py --check
	@$(PROTO_OUT)/codec_test

protocol-fuzz: setup protocol-tools
	nice -n 10 $(PY) protocol/fuzz/run.py --seed $(PROTO_FUZZ_SEED) \
	  --frames-cpp $(PROTO_FUZZ_FRAMES_CPP) --frames-py $(PROTO_FUZZ_FRAMES_PY) --out $(BUILD)/fuzz.json
