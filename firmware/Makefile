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
HDRS    := include/jointfw.h $(wildcard core/*.h)
OBJS    := $(SRCS:core/%.c=$(BUILD)/obj/%.o)
SANOBJS := $(SRCS:core/%.c=$(BUILD)/san/%.o)
SANFLAGS := -fsanitize=undefined,address -fno-sanitize-recover=all -fno-omit-frame-pointer -g

ARM_CC   ?= arm-none-eabi-gcc
ARM_FLAGS := -mcpu=cortex-m4 -mthumb -mfloat-abi=soft -Os -ffreestanding -ffunction-sections -fdata-sections
ARMOBJS  := $(filter-out $(BUILD)/m4/q_export.o,$(SRCS:core/%.c=$(BUILD)/m4/%.o))

.PHONY: all cross test test-sanitize bench clean check-includes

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
$(BUILD)/jointfw_cdef.h: include/jointfw.h core/blocks.h
	@mkdir -p $(BUILD)
	printf '#include "jointfw.h"\n#include "blocks.h"\n' | $(CC) -E -P -DJFW_CDEF $(INC) - > $@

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

$(BUILD)/bench_step: bench/bench_step.c $(BUILD)/libjointfw.a
	$(CC) $(CSTD) $(WARN) -Wno-conversion -O2 $(INC) $< $(BUILD)/libjointfw.a -lm -o $@

bench: $(BUILD)/bench_step $(BUILD)/m4/libjointfw.a cross
	$(PY) bench/run_bench.py --exe $(BUILD)/bench_step --m4-lib $(BUILD)/m4/libjointfw.a \
	  --out $(ROOT)/out/bench/firmware.json

clean:
	rm -rf $(BUILD)
