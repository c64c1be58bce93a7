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
IO_DBC  := $(ROOT)/firmware/dbc/plant_io.dbc
CORE    := $(ROOT)/firmware/core
NODE    := $(ROOT)/firmware/node
INC     := $(ROOT)/firmware/include

CC      ?= gcc
WARN    := -Wall -Wextra -Wconversion -Wsign-conversion -Wshadow -Wpedantic -Werror
CFLAGS  ?= -std=c11 -O2 -g
CFLAGS  += $(WARN)
# The generated file also defines double-valued range checks we never call; drop them at link.
GCFLAGS := -ffunction-sections -fdata-sections
LDFLAGS += -Wl,--gc-sections

.PHONY: all gen clean
all: $(BIN)/can_pingpong $(BIN)/wire_vectors $(BIN)/joint_fw $(BIN)/can_log $(BIN)/clock_check $(BIN)/can_udp_gateway

gen: $(GEN)/fj_can.c $(GEN)/fj_io.c

# Every output is written under a temporary name and renamed: two makes at once (parallel test
# workers) then never see or link a half-written file.
$(GEN)/fj_can.c $(GEN)/fj_can.h &: $(DBC)
	@mkdir -p $(GEN)
	tmp=$$(mktemp -d $(GEN)/.gen.XXXXXX) && \
	$(PYTHON) -m cantools generate_c_source --no-floating-point-numbers --database-name fj_can -o $$tmp $(DBC) && \
	mv -f $$tmp/fj_can.h $(GEN)/fj_can.h && mv -f $$tmp/fj_can.c $(GEN)/fj_can.c && rmdir $$tmp

# the plant I/O link's frames (board_io.c), from its own DBC: a bus of its own
$(GEN)/fj_io.c $(GEN)/fj_io.h &: $(IO_DBC)
	@mkdir -p $(GEN)
	tmp=$$(mktemp -d $(GEN)/.gen.XXXXXX) && \
	$(PYTHON) -m cantools generate_c_source --no-floating-point-numbers --database-name fj_io -o $$tmp $(IO_DBC) && \
	mv -f $$tmp/fj_io.h $(GEN)/fj_io.h && mv -f $$tmp/fj_io.c $(GEN)/fj_io.c && rmdir $$tmp

$(BIN)/fj_io.o: $(GEN)/fj_io.c $(GEN)/fj_io.h
	@mkdir -p $(BIN)
	$(CC) $(CFLAGS) $(GCFLAGS) -I$(GEN) -c $< -o $@.$$$$ && mv -f $@.$$$$ $@

$(GEN)/wire_vectors.c: $(DBC) gen_wire_vectors_c.py
	@mkdir -p $(GEN)
	$(PYTHON) gen_wire_vectors_c.py $(DBC) $@.$$$$ fj_can && mv -f $@.$$$$ $@

$(BIN)/fj_can.o: $(GEN)/fj_can.c $(GEN)/fj_can.h
	@mkdir -p $(BIN)
	$(CC) $(CFLAGS) $(GCFLAGS) -I$(GEN) -c $< -o $@.$$$$ && mv -f $@.$$$$ $@

# The control core and the node layer (with the DBC's pack/unpack) are built by firmware/Makefile
# (it knows their flags); rebuilt when one of their files changes. The E2E code, the state
# machine and every frame's content are there: the port keeps no copy of them.
$(BUILD)/libjointfw.a: $(wildcard $(CORE)/*.c $(CORE)/*.h $(NODE)/*.c $(NODE)/*.h) $(wildcard $(INC)/*.h $(INC)/*.def) $(DBC)
	$(MAKE) -C $(ROOT)/firmware build/libjointfw.a

$(BIN)/wire_vectors: $(GEN)/wire_vectors.c $(BIN)/fj_can.o $(BUILD)/libjointfw.a
	$(CC) $(CFLAGS) $(GCFLAGS) -I$(GEN) -I$(INC) $^ $(LDFLAGS) -o $@.$$$$ && mv -f $@.$$$$ $@

# joint_fw: main.c (CLI, run loops), clock.c (the lockstep clock), node_bus.c (socket <-> node layer), param_file.c,
# board_io.c (the board over the plant I/O link, --io-iface)
JFW_OBJS := $(BIN)/main.o $(BIN)/node_bus.o $(BIN)/param_file.o $(BIN)/clock.o $(BIN)/board_io.o $(BIN)/key_file.o
$(BIN)/main.o: main.c clock.h node_bus.h param_file.h stop.h board_io.h key_file.h $(wildcard $(INC)/*.h $(INC)/*.def)
$(BIN)/key_file.o: key_file.c key_file.h $(wildcard $(INC)/*.h)
$(BIN)/board_io.o: board_io.c board_io.h socketcan.h $(GEN)/fj_io.h $(wildcard $(INC)/*.h)
$(BIN)/clock.o: clock.c clock.h
$(BIN)/node_bus.o: node_bus.c node_bus.h socketcan.h $(GEN)/fj_can.h $(wildcard $(INC)/*.h $(INC)/*.def)
$(BIN)/param_file.o: param_file.c param_file.h $(wildcard $(INC)/*.h $(INC)/*.def)
$(JFW_OBJS): $(BIN)/%.o: %.c
	@mkdir -p $(BIN)
	$(CC) $(CFLAGS) -I$(GEN) -I$(INC) -c $< -o $@.$$$$ && mv -f $@.$$$$ $@

$(BIN)/joint_fw: $(JFW_OBJS) $(BIN)/socketcan.o $(BIN)/stop.o $(BIN)/fj_io.o $(BUILD)/libjointfw.a
	$(CC) $(CFLAGS) $(JFW_OBJS) $(BIN)/socketcan.o $(BIN)/stop.o $(BIN)/fj_io.o $(BUILD)/libjointfw.a $(LDFLAGS) -o $@.$$$$ && mv -f $@.$$$$ $@

$(BIN)/clock_check: clock_check.c $(BIN)/clock.o
	$(CC) $(CFLAGS) clock_check.c $(BIN)/clock.o $(LDFLAGS) -o $@.$$$$ && mv -f $@.$$$$ $@

$(BIN)/can_pingpong: can_pingpong.c socketcan.h stop.h $(BIN)/socketcan.o $(BIN)/stop.o
	$(CC) $(CFLAGS) can_pingpong.c $(BIN)/socketcan.o $(BIN)/stop.o $(LDFLAGS) -o $@.$$$$ && mv -f $@.$$$$ $@

clean:
	rm -rf $(GEN) $(BIN)

$(BIN)/socketcan.o: socketcan.c socketcan.h
	@mkdir -p $(BIN)
	$(CC) $(CFLAGS) -c $< -o $@.$$$$ && mv -f $@.$$$$ $@

$(BIN)/can_log: can_log.c socketcan.h stop.h $(BIN)/socketcan.o $(BIN)/stop.o
	$(CC) $(CFLAGS) can_log.c $(BIN)/socketcan.o $(BIN)/stop.o -o $@.$$$$ && mv -f $@.$$$$ $@

# the robot's bus to python-can's udp_multicast (host.drive.bridge execs it with the DBC's filters)
$(BIN)/can_udp_gateway: can_udp_gateway.c socketcan.h stop.h $(BIN)/socketcan.o $(BIN)/stop.o
	$(CC) $(CFLAGS) can_udp_gateway.c $(BIN)/socketcan.o $(BIN)/stop.o -o $@.$$$$ && mv -f $@.$$$$ $@

$(BIN)/stop.o: stop.c stop.h
	@mkdir -p $(BIN)
	$(CC) $(CFLAGS) -c $< -o $@.$$$$ && mv -f $@.$$$$ $@
