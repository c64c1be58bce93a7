# firmware/port/linux: the SocketCAN side of the driver (Linux only).
# The C pack/unpack is generated from the DBC at build time into $(GEN) (never edited, never
# committed: the DBC is the one description of the wire).
#
#   make -C firmware/port/linux            all programs into firmware/build/linux
#   make -C firmware/port/linux gen        only the generated pack/unpack
#   make -C firmware/port/linux clean

ROOT    := $(abspath ../../..)
PYTHON  ?= $(ROOT)/.venv/bin/python
BUILD   ?= $(ROOT)/firmware/build
GEN     := $(BUILD)/gen
BIN     := $(BUILD)/linux
DBC     := $(ROOT)/firmware/dbc/flexjoint.dbc
CORE    := $(ROOT)/firmware/core
INC     := $(ROOT)/firmware/include

CC      ?= gcc
WARN    := -Wall -Wextra -Wconversion -Wsign-conversion -Wshadow -Wpedantic -Werror
CFLAGS  ?= -std=c11 -O2 -g
CFLAGS  += $(WARN)
# The generated file also defines double-valued range checks we never call; drop them at link.
GCFLAGS := -ffunction-sections -fdata-sections
LDFLAGS += -Wl,--gc-sections

.PHONY: all gen clean
all: $(BIN)/can_pingpong $(BIN)/wire_vectors

gen: $(GEN)/fj_can.c

$(GEN)/fj_can.c $(GEN)/fj_can.h: $(DBC)
	@mkdir -p $(GEN)
	$(PYTHON) -m cantools generate_c_source --no-floating-point-numbers --database-name fj_can -o $(GEN) $(DBC)

$(GEN)/wire_vectors.c: $(DBC) gen_wire_vectors_c.py
	@mkdir -p $(GEN)
	$(PYTHON) gen_wire_vectors_c.py $(DBC) $@ fj_can

$(BIN)/fj_can.o: $(GEN)/fj_can.c $(GEN)/fj_can.h
	@mkdir -p $(BIN)
	$(CC) $(CFLAGS) $(GCFLAGS) -I$(GEN) -c $< -o $@

$(BIN)/wire_vectors: $(GEN)/wire_vectors.c $(BIN)/fj_can.o
	$(CC) $(CFLAGS) $(GCFLAGS) -I$(GEN) $^ $(LDFLAGS) -o $@

$(BIN)/can_pingpong: can_pingpong.c
	@mkdir -p $(BIN)
	$(CC) $(CFLAGS) $< $(LDFLAGS) -o $@

clean:
	rm -rf $(GEN) $(BIN)
