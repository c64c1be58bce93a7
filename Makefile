# flexjoint: the user-facing commands. Every target sets up what it needs (host/scripts/setup.sh).
SHELL := /bin/bash
PY := .venv/bin/python
PYTEST_ARGS ?=
HIL_ARGS ?=
COMMISSION_ARGS ?=
ROBOT ?=

.PHONY: all setup firmware cross pil pil-image test figures bench hil hil-all faults identify sweep commission commission-study clean help

all: firmware  ## build the host-run firmware (libjointfw.so/.a, joint_fw)

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/' | column -t -s $$'\t'

setup:  ## Debian packages (as root) and .venv with pinned Python packages; idempotent
	@bash host/scripts/setup.sh

firmware: setup  ## build firmware/build/ (core, cffi library, sanitizer build, Linux port)
	@$(MAKE) -s -C firmware all
	@if [ -f firmware/port/linux/Makefile ]; then $(MAKE) -s -C firmware/port/linux all; fi

cross: setup  ## build the core for Cortex-M4 (soft-float), fail on any float, print sizes
	@$(MAKE) -s -C firmware cross

pil-image: setup
	@$(MAKE) -s -C firmware/port/cortex-m4 all

pil: firmware pil-image  ## processor-in-the-loop: the core on an emulated Cortex-M4 (QEMU mps2-an386), bit for bit against x86, its cost: out/bench/pil.json
	$(PY) -m host pil

test: firmware pil-image  ## the whole test suite (cffi fixed vs float, physics, wire, HIL over vcan/UML)
	$(PY) -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder $(PYTEST_ARGS)
	@echo "== the firmware unit tests again, against the -fsanitize=undefined,address build"
	@$(MAKE) -s -C firmware test-sanitize

figures: setup  ## reproduce the paper's figures: out/paper/*.png, metrics.json, REPORT.md
	$(PY) -m host figures

bench: firmware pil-image  ## benchmarks: out/bench/plant.json, firmware.json, fixed_vs_float.json, pil.json, secoc.json, sweep.json, canlayout.json, hil.json, auth.json, drive.json, dashboard.json, dashboard_fault.json
	$(PY) -m host bench

sweep: firmware  ## robustness sweep on dask (default study: model errors, the six configurations and III.DOB): out/sweep/REPORT.md
	$(PY) -m host sweep host/sweep/studies/default.toml --out out/sweep $(SWEEP_ARGS)

hil: firmware  ## the main job: Control I (full) and Control II (FF+PD+VS) over CAN; ROBOT=ur5 (default paper2link, the paper's arm from plant.toml; or a robot.toml path): one joint_fw per joint; HIL_ARGS="--plant-params F --control-params F"
	$(PY) -m host hil $(if $(ROBOT),--robot $(ROBOT)) $(HIL_ARGS)

hil-all: firmware  ## the HIL run with every configuration (the six of Sec. V and III.DOB)
	$(PY) -m host hil --all

faults: firmware  ## the fault-injection suite on the HIL path: out/hil/faults.json
	$(PY) -m host.hil.bus --io-iface vcan1 -- $(PY) -m host.hil.faults --out out/hil

identify: firmware  ## identification over the HIL (Table II), 3 hidden sets, encoder study: out/identify/REPORT.md
	$(PY) -m host identify --hidden 3 --resolution-study

commission: firmware  ## commission the simulated robot's drives: identify over the bus, design the gains, verify on dask, STORE, validate: out/commission/paper2link/REPORT.md (COMMISSION_ARGS="--approach I.full ...")
	$(PY) -m host commission $(if $(ROBOT),--robot $(ROBOT)) $(COMMISSION_ARGS)

commission-study: firmware  ## commissioning on Table II and 3 hidden plants, every approach, against Table I's gains: out/commission/study/REPORT.md
	$(PY) -m host commission --study $(COMMISSION_ARGS)

clean:  ## remove build outputs and generated results
	rm -rf firmware/build out
