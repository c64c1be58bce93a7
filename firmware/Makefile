# firmware/Makefile - the portable control core (core/, include/).
#
#   make                 build/libjointfw.so (cffi), build/libjointfw.a, build/libjointfw_san.so
#                        (-fsanitize=undefined,address) and build/jointfw_cdef.h (the cffi cdef)
#   make cross           the core for Cortex-M4 (soft-float ABI): fails if a floating-point symbol
#                        or instruction is in it, prints code and data size
#   make test            the cffi unit tests (tests/test_fw_*.py, tests/test_refctl_*.py)
#   make test-sanitize   the same cffi tests against libjointfw_san.so. ASan must be the first DSO
#                        of the process, so python runs with LD_PRELOAD=libasan.so (+ libubsan) and
#                        detect_leaks=0 (CPython's own allocations are not leaks of the core);
#                        halt_on_error makes any UBSan report fail the run.
#   make bench           callgrind instruction counts per step and mode + M4 size -> out/bench/firmware.json
#   make fuzz            libFuzzer (clang, -fsanitize=fuzzer,address,undefined) on the parameter
#                        loader (fuzz/fuzz_params.c) and on the E2E check + the DBC unpack functions
#                        generated into build/gen/ (fuzz/fuzz_e2e.c), FUZZ_TIME seconds each
#                        (default 20); seeds from tests/fuzz/<harness>/, new inputs kept in
#                        build/fuzz/corpus/; fails on any crash, leak or sanitizer report
#                        (the reproducer is written to build/fuzz/<harness>-crash-*)
#   make clean
#
# The core is C11 with no OS header, no float, no libm and no malloc; it includes only
# <stdint.h>, <stdbool.h>, <stddef.h> (checked by `make check-includes`, part of `all`).

ROOT    := $(abspath ..)
BUILD   := build
PY      ?= $(ROOT)/.venv/bin/python
ifeq ($(origin CC),default)
CC      := gcc
endif
WARN    := -Wall -Wextra -Wconversion -Wsign-conversion -Wshadow -Wpedantic -Werror
CSTD    := -std=c11
INC     := -Iinclude -Icore
CFLAGS  ?= -O2
SRCS    := $(wildcard core/*.c)
HDRS    := $(wildcard include/*.h) $(wildcard include/*.def) $(wildcard core/*.h)
OBJS    := $(SRCS:core/%.c=$(BUILD)/obj/%.o)
SANOBJS := $(SRCS:core/%.c=$(BUILD)/san/%.o)
SANFLAGS := -fsanitize=undefined,address -fno-sanitize-recover=all -fno-omit-frame-pointer -g

ARM_CC   ?= arm-none-eabi-gcc
ARM_FLAGS := -mcpu=cortex-m4 -mthumb -mfloat-abi=soft -Os -ffreestanding -ffunction-sections -fdata-sections
ARMOBJS  := $(filter-out $(BUILD)/m4/q_export.o,$(SRCS:core/%.c=$(BUILD)/m4/%.o))

.PHONY: all cross test test-sanitize bench clean check-includes fuzz fuzz-build

all: $(BUILD)/libjointfw.so $(BUILD)/libjointfw.a $(BUILD)/libjointfw_san.so $(BUILD)/jointfw_cdef.h check-includes

$(BUILD)/obj/%.o: core/%.c $(HDRS)
	@mkdir -p $(dir $@)
	$(CC) $(CSTD) $(WARN) $(CFLAGS) -fPIC $(INC) -c $< -o $@

$(BUILD)/san/%.o: core/%.c $(HDRS)
	@mkdir -p $(dir $@)
	$(CC) $(CSTD) $(WARN) -O1 $(SANFLAGS) -fPIC $(INC) -c $< -o $@

$(BUILD)/libjointfw.so: $(OBJS)
	$(CC) -shared -o $@ $^

$(BUILD)/libjointfw.a: $(OBJS)
	rm -f $@ && ar rcs $@ $^

$(BUILD)/libjointfw_san.so: $(SANOBJS)
	$(CC) -shared $(SANFLAGS) -o $@ $^

# the declarations cffi parses: the public header and the block API, preprocessed
$(BUILD)/jointfw_cdef.h: include/jointfw.h include/jfw_e2e.h core/blocks.h
	@mkdir -p $(BUILD)
	printf '#include "jointfw.h"\n#include "jfw_e2e.h"\n#include "blocks.h"\n' | $(CC) -E -P -DJFW_CDEF $(INC) - > $@

check-includes:
	@bad=$$(grep -h '^#include <' $(SRCS) $(HDRS) | grep -v -E '<(stdint|stdbool|stddef)\.h>' || true); \
	if [ -n "$$bad" ]; then echo "core includes a forbidden header: $$bad"; exit 1; fi

# --- Cortex-M4 --------------------------------------------------------------------------------
$(BUILD)/m4/%.o: core/%.c $(HDRS)
	@mkdir -p $(dir $@)
	$(ARM_CC) $(CSTD) $(WARN) $(ARM_FLAGS) $(INC) -c $< -o $@

$(BUILD)/m4/libjointfw.a: $(ARMOBJS)
	rm -f $@ && arm-none-eabi-ar rcs $@ $^

cross: $(BUILD)/m4/libjointfw.a
	@if arm-none-eabi-nm $< | grep -E '__aeabi_[fd]|__(add|sub|mul|div|neg|cmp|eq|ne|lt|le|gt|ge|unord)[sd]f|__float|__fix|__extend|__trunc|\b(sqrt|exp|log|pow)f?\b'; then \
	  echo "cross: FAIL: floating-point symbols in the core"; exit 1; fi
	@if arm-none-eabi-objdump -d $< | grep -E '^\s+[0-9a-f]+:\s+([0-9a-f]{4} ?){1,2}\s+v[a-z]+' ; then \
	  echo "cross: FAIL: VFP instructions in the core"; exit 1; fi
	@echo "cross: no floating-point symbol or instruction in $<"
	@arm-none-eabi-size -t $<

# --- tests and bench ----------------------------------------------------------------------------
test: all
	cd $(ROOT) && $(PY) -m pytest -q tests/test_fw_*.py tests/test_refctl_*.py

test-sanitize: all
	cd $(ROOT) && FLEXJOINT_FW_LIB=$(abspath $(BUILD)/libjointfw_san.so) \
	  LD_PRELOAD="$$($(CC) -print-file-name=libasan.so) $$($(CC) -print-file-name=libubsan.so)" \
	  ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
	  $(PY) -m pytest -q -p no:cacheprovider tests/test_fw_*.py

# The bench driver and the fuzz harness start from the TOML files' parameters, not a typed copy.
TOML_DEFAULTS := $(BUILD)/gen/toml_defaults.h
$(TOML_DEFAULTS): tools/gen_params_header.py $(ROOT)/sim_plant/params/plant.toml $(ROOT)/host/params/control.toml
	$(PY) tools/gen_params_header.py $@

$(BUILD)/bench_step: bench/bench_step.c $(BUILD)/libjointfw.a $(TOML_DEFAULTS)
	$(CC) $(CSTD) $(WARN) -Wno-conversion -O2 $(INC) -I$(BUILD)/gen $< $(BUILD)/libjointfw.a -lm -o $@

bench: $(BUILD)/bench_step $(BUILD)/m4/libjointfw.a cross
	$(PY) bench/run_bench.py --exe $(BUILD)/bench_step --m4-lib $(BUILD)/m4/libjointfw.a \
	  --out $(ROOT)/out/bench/firmware.json

# --- fuzzing (clang's libFuzzer) -----------------------------------------------------------------
FUZZ_CC    ?= clang
FUZZ_TIME  ?= 20
FUZZ_RUNS  ?= -1
FUZZ_FLAGS := -std=c11 -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
              -fno-omit-frame-pointer $(INC)
FUZZ_SEEDS := $(ROOT)/tests/fuzz
CORE_SRCS  := $(filter-out core/q_export.c,$(SRCS))
GEN        := $(BUILD)/gen

# the DBC's C pack/unpack, generated by the port's Makefile (cantools) from dbc/flexjoint.dbc
$(GEN)/fj_can.c: dbc/flexjoint.dbc
	$(MAKE) -C port/linux gen

$(BUILD)/fuzz/fuzz_params: fuzz/fuzz_params.c $(CORE_SRCS) $(HDRS) $(TOML_DEFAULTS)
	@mkdir -p $(dir $@)
	$(FUZZ_CC) $(FUZZ_FLAGS) $(WARN) -I$(BUILD)/gen fuzz/fuzz_params.c $(CORE_SRCS) -o $@

$(BUILD)/fuzz/fuzz_e2e: fuzz/fuzz_e2e.c core/e2e.c $(HDRS) $(GEN)/fj_can.c
	@mkdir -p $(dir $@)
	$(FUZZ_CC) $(FUZZ_FLAGS) $(WARN) -c core/e2e.c -o $(BUILD)/fuzz/e2e.o
	$(FUZZ_CC) $(FUZZ_FLAGS) -Wall -Werror -c $(GEN)/fj_can.c -o $(BUILD)/fuzz/fj_can.o
	$(FUZZ_CC) $(FUZZ_FLAGS) $(WARN) -DFJ_HAVE_CAN_GEN -I$(GEN) fuzz/fuzz_e2e.c \
	  $(BUILD)/fuzz/e2e.o $(BUILD)/fuzz/fj_can.o -o $@

fuzz-build: $(BUILD)/fuzz/fuzz_params $(BUILD)/fuzz/fuzz_e2e

# one run per harness; the first corpus directory (build/) receives the new inputs, the seeds in
# tests/fuzz/ are only read
fuzz: fuzz-build
	@for h in params e2e_can; do \
	  exe=$(BUILD)/fuzz/fuzz_$${h%_can}; mkdir -p $(BUILD)/fuzz/corpus/$$h; \
	  echo "fuzz: $$h for $(FUZZ_TIME) s"; \
	  $$exe -max_total_time=$(FUZZ_TIME) -runs=$(FUZZ_RUNS) -timeout=10 -rss_limit_mb=2048 \
	    -print_final_stats=1 -artifact_prefix=$(BUILD)/fuzz/$$h- \
	    $(BUILD)/fuzz/corpus/$$h $(FUZZ_SEEDS)/$$h 2>$(BUILD)/fuzz/$$h.log; rc=$$?; \
	  grep -E '^stat::(number_of_executed_units|average_exec_per_sec|peak_rss_mb)|^#[0-9]+.*DONE' $(BUILD)/fuzz/$$h.log; \
	  if [ $$rc -ne 0 ]; then tail -40 $(BUILD)/fuzz/$$h.log; echo "fuzz: $$h FAILED (exit $$rc)"; exit 1; fi; \
	done; echo "fuzz: no crash"

clean:
	rm -rf $(BUILD)
