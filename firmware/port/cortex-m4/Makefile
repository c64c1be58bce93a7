# firmware/port/cortex-m4: the core and the node layer as a bare-metal Cortex-M4 image
# (startup.c, mps2_an386.ld, board.h and its board_*.c, pil_main.c), for QEMU's mps2-an386.
#
#   make -C firmware/port/cortex-m4          build/m4/pil.elf (the image) and build/pil_host
#                                            (the same application on the build machine, for
#                                            callgrind's x86-64 counts)
#   make -C firmware/port/cortex-m4 clean
#
# The image links the core (all of core/, with q_export.c for the block vectors), the node layer
# and the DBC's pack/unpack, compiled here with the port's flags (PIL_OPT, default -O3 -flto: the
# speed a product would build with; `make cross` measures size at -Os). Link-time optimisation
# lets jfw_step's flatten (core/blocks.h JFW_FLATTEN) inline the blocks from their files: PD_VS on
# Fig. 6, mean Cortex-M4 instructions per joint step, -O2 1025, -O2 -flto 1017, with flatten 990,
# -O3 -flto with flatten 981 (issue 12 item 4, fifth round; FIXED_POINT.md "Cost of the step").
# Soft-float ABI and no FPU use: the core has no float, and the image is checked for none like
# `make cross` does.

ROOT    := $(abspath ../../..)
FW      := $(ROOT)/firmware
BUILD   ?= $(FW)/build
GEN     := $(BUILD)/gen
OUT     := $(BUILD)/m4pil
PY      ?= $(ROOT)/.venv/bin/python
ARM_CC  ?= arm-none-eabi-gcc
CC_HOST ?= gcc
PIL_OPT ?= -O3 -flto
WARN    := -Wall -Wextra -Wconversion -Wsign-conversion -Wshadow -Wpedantic -Werror
INC     := -I$(FW)/include -I$(FW)/core -I$(GEN) -I.
ARM_FLAGS := -mcpu=cortex-m4 -mthumb -mfloat-abi=soft -ffunction-sections -fdata-sections
CORE_SRCS := $(wildcard $(FW)/core/*.c)
NODE_SRCS := $(wildcard $(FW)/node/*.c)
HDRS    := $(wildcard $(FW)/include/*.h $(FW)/include/*.def $(FW)/core/*.h $(FW)/node/*.h) board.h
PORT_SRCS := startup.c board_mps2_an386.c pil_main.c

.PHONY: all clean
all: $(OUT)/pil.elf $(OUT)/pil_host $(OUT)/secoc_cost.elf

$(GEN)/fj_can.c $(GEN)/fj_can.h:
	$(MAKE) -C $(FW)/port/linux gen

$(GEN)/fj_can_nofloat.c: $(GEN)/fj_can.c
	$(MAKE) -C $(FW) build/gen/fj_can_nofloat.c

# one compile for the whole image; the core's own rules (-std=c11, the warnings) hold here too
$(OUT)/pil.elf: $(PORT_SRCS) $(CORE_SRCS) $(NODE_SRCS) $(HDRS) mps2_an386.ld $(GEN)/fj_can_nofloat.c $(GEN)/fj_can.h
	@mkdir -p $(OUT)
	$(ARM_CC) -std=c11 $(WARN) $(ARM_FLAGS) $(PIL_OPT) $(INC) --specs=rdimon.specs -nostartfiles \
	  -T mps2_an386.ld -Wl,--gc-sections -Wl,-Map=$(OUT)/pil.map \
	  $(PORT_SRCS) $(CORE_SRCS) $(NODE_SRCS) $(GEN)/fj_can_nofloat.c -o $@.tmp
	@if arm-none-eabi-objdump -d $@.tmp | grep -E '^\s+[0-9a-f]+:\s+([0-9a-f]{4} ?){1,2}\s+v[a-z]+' > /dev/null; then \
	  echo "pil: FAIL: VFP instructions in the image"; rm -f $@.tmp; exit 1; fi
	mv -f $@.tmp $@
	@arm-none-eabi-size $@

$(OUT)/pil_host: board_host.c pil_main.c $(CORE_SRCS) $(NODE_SRCS) $(HDRS) $(GEN)/fj_can.c $(GEN)/fj_can.h
	@mkdir -p $(OUT)
	$(CC_HOST) -std=c11 $(WARN) -O2 -g -DPIL_HOST_MAIN $(INC) board_host.c pil_main.c $(CORE_SRCS) $(NODE_SRCS) -x c $(GEN)/fj_can.c -o $@.tmp
	mv -f $@.tmp $@

# the bus authentication's cost (secoc_cost.c): AES-CMAC and the SecOC MAC alone, on the same board
$(OUT)/secoc_cost.elf: startup.c board_mps2_an386.c secoc_cost.c $(FW)/node/cmac.c $(FW)/node/secoc.c $(HDRS) mps2_an386.ld
	@mkdir -p $(OUT)
	$(ARM_CC) -std=c11 $(WARN) $(ARM_FLAGS) $(PIL_OPT) $(INC) --specs=rdimon.specs -nostartfiles \
	  -T mps2_an386.ld -Wl,--gc-sections startup.c board_mps2_an386.c secoc_cost.c $(FW)/node/cmac.c \
	  $(FW)/node/secoc.c -o $@.tmp
	mv -f $@.tmp $@

clean:
	rm -rf $(OUT)
