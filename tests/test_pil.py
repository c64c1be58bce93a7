"""Processor-in-the-loop (issue 12): the core built for Cortex-M4 (firmware/port/cortex-m4) and run
in QEMU's mps2-an386 computes what the x86 build computes, bit for bit, on vectors recorded from
the in-process fixed-point loop and on the cffi block tests' sweeps; its cost is measured with the
emulator's instruction count, and the virtual sensor's iterations stay within their bound.

This is the short case (two configurations, the first 400 periods, thinned sweeps); `make pil`
runs the whole trajectory of every configuration and writes out/bench/pil.json."""
from __future__ import annotations

import re
import shutil

import numpy as np
import pytest

from host.pil import cost, target
from host.pil.check import check_node, check_step
from host.pil.record import record_nodes, record_steps
from host.pil.run import PilPlan, build_cases, run
from host.paths import FIRMWARE
from host.pil.vectors import BLOCKS, EV_RX, STEP_OUT_FIELDS, BlockCase, NodeResult, StepResult, decode, encode
from host.study import fixed_vs_float
from host.loop.closed_loop import CONFIGS
from host.loop.runs import load_setup
from tests.exclusive import cpu_heavy

pytestmark = pytest.mark.pil


@pytest.fixture(autouse=True)
def _not_beside_the_hil_fault_suite():
    with cpu_heavy():       # not beside the fault suite's timing (tests/exclusive.py)
        yield


def test_the_emulator_is_installed():
    """No silent pass: without qemu-system-arm the PIL cannot run, and `make setup` installs it."""
    assert shutil.which(target.QEMU) is not None, f"{target.QEMU} is missing: run `make setup`"


@pytest.fixture(scope="module")
def short_run():
    with cpu_heavy():
        return run(PilPlan.short())


def test_every_output_of_every_step_block_call_and_node_event_is_bit_identical_to_x86(short_run):
    bad = short_run.first_differences()
    assert short_run.identical, "\n".join(bad)
    kinds = {c.kind for c in short_run.checks}
    assert kinds == {"step", "block", "node"}
    assert all(c.records > 0 and c.identical == c.records for c in short_run.checks)


def test_both_main_configurations_are_replayed_on_the_target(short_run):
    names = {c.name for c in short_run.checks if c.kind == "step"}
    assert names == {"I.full, gains per rad", "II.FF+PD+VS, gains per rad"}


def test_the_node_layer_steps_and_answers_every_period_of_the_session(short_run):
    """The recorded session is a real run: each driver sent a TORQUE per SYNC, and the image's
    node layer cost per period includes a step (more than the step's own minimum)."""
    nodes = [c for c in short_run.checks if c.kind == "node"]
    # both drivers of the session in layout 1 with the encoder over CAN, on the robot's bus, and
    # on the robot's bus authenticated (issue 23)
    assert len(nodes) == 6 and all(c.ok for c in nodes)
    assert sum("on the robot's bus" in c.name for c in nodes) == 4
    assert sum("authenticated" in c.name for c in nodes) == 2
    step_min = min(float(c.instructions.min()) for c in short_run.costs)
    for nc in short_run.node_costs:
        assert len(nc.per_period) >= 299 and float(np.median(nc.per_period)) > step_min
    # an authenticated period verifies its CYCLE (44 bytes: 4 AES blocks) and seals its TORQUE_SLIM
    # (1 block): more than 4 blocks of AES, ~1,040 instructions each, above the same period without
    by = {nc.case: float(np.median(nc.per_period)) for nc in short_run.node_costs}
    for name, med in by.items():
        if "authenticated" in name:
            assert med - by[name.replace(", authenticated", "")] > 4 * 1000, (name, by)


def test_the_stamp_counts_instructions_forty_per_systick_tick(short_run):
    """-icount shift=0: 1 ns of virtual time per instruction; SysTick at 25 MHz: 40 ns per tick.
    A loop of known length (two instructions per iteration) reads exactly that."""
    assert short_run.calib.instructions_per_tick == pytest.approx(40.0, abs=1e-9)
    assert 0 < short_run.calib.overhead_instructions < 1000


def test_every_step_has_a_cost_and_none_overran_its_period(short_run):
    # one cost per replayed step case: an empty list must not pass
    steps = {c.name for c in short_run.checks if c.kind == "step"}
    assert {c.case for c in short_run.costs} == steps and len(short_run.costs) == len(steps)
    for c in short_run.costs:
        assert c.instructions.size > 0 and np.all(c.instructions > 0)
        assert c.worst * cost.cycles(1.0) < 1e-3 * cost.F_CLK_HZ     # far inside a 1 ms period


def test_the_x86_build_of_the_pil_application_answers_as_the_cffi_library():
    """The host copy of pil_main.c (the one callgrind counts) computes the recorded outputs."""
    case = record_steps(load_setup(), "II.FF+PD+VS", "x86 copy", n_steps=200)
    res = decode([case], target.run_host(encode([case])))[0]
    assert isinstance(res, StepResult) and check_step(res).ok


def test_on_the_robots_bus_each_step_reads_its_board_once_and_writes_its_torque_once():
    """The board's calls are part of what the image must reproduce: in the recorded session each
    CYCLE the drive steps on reads the encoder of that cycle and writes that cycle's torque."""
    setup = load_setup()
    cases = record_nodes(setup, "II.FF+PD+VS", 40, robot_bus=True)
    assert [c.board and c.grouped for c in cases] == [True, True]
    for c in cases:
        steps = [e for e in c.events if e.expected_reads]
        assert len(steps) == 40
        for e in steps:
            assert e.kind == EV_RX and len(e.expected_reads) == len(e.expected_writes) == 1
            assert e.expected_writes[0][0] == e.expected_reads[0] and e.answers[0] is not None


def test_a_torque_written_differently_by_the_image_is_a_difference_named_so():
    case = record_nodes(load_setup(), "I.full", 20, robot_bus=True)[0]
    writes = [list(e.expected_writes) for e in case.events]
    k = next(i for i, w in enumerate(writes) if w)
    writes[k][0] = (writes[k][0][0], writes[k][0][1] + 1)
    res = NodeResult(case, 0, [e.expected for e in case.events], np.zeros(len(case.events), np.uint32),
                     [e.expected_reads for e in case.events], writes)
    first = check_node(res).first
    assert first is not None and first.step == k and first.field == "torques written (k, tau_cmd_q16)"


def test_a_difference_is_reported_at_its_first_step_with_the_field_and_both_values():
    case = record_steps(load_setup(), "I.full", "tampered", n_steps=50)
    res = StepResult(case, [0, 0], case.expected.copy(), np.zeros(case.expected.shape[:2], np.uint32))
    f = STEP_OUT_FIELDS.index("torsion_q28")
    res.outputs[30, 1, f] += 1
    res.outputs[40, 0, 1] += 1
    first = check_step(res).first
    assert first is not None and (first.step, first.joint, first.field) == (30, 1, "torsion_q28")
    assert first.pil == first.x86 + 1
    assert "step 30, joint 2, torsion_q28" in str(first)


@pytest.mark.parametrize("gain_unit", ["rad", "deg"])
def test_no_step_of_any_configuration_exceeds_the_virtual_sensor_iteration_bound(gain_unit):
    """Every period of Fig. 6, every configuration (the x86 core's count, which the PIL shows equal
    on the target): at most VS_ITERATION_BOUND iterations, and so within the core's cap."""
    setup = load_setup(gain_unit=gain_unit)
    for config in CONFIGS:
        case = record_steps(setup, config, config)
        it = case.expected[:, :, STEP_OUT_FIELDS.index("vs_iterations")]
        assert it.max() <= cost.VS_ITERATION_BOUND <= cost.VS_ITERATION_CAP, (config, int(it.max()))
        assert it.max() > 0                                          # the solver did run


@pytest.mark.parametrize("seed", [0, 3])
def test_no_step_on_a_random_parameter_set_exceeds_the_iteration_bound(seed):
    for unit in ("rad", "deg"):
        setup = fixed_vs_float.random_setup(seed, unit)
        for config in ("I.full", "II.FF+PD+VS"):
            it = record_steps(setup, config, config).expected[:, :, STEP_OUT_FIELDS.index("vs_iterations")]
            assert 0 < it.max() <= cost.VS_ITERATION_BOUND, (unit, config, int(it.max()))


def test_the_vectors_cover_every_block_of_the_core():
    """Every function of core/blocks.h (jfw_vs_update and its _iter form are one block) has a
    block in the image's table and a case among the vectors."""
    text = (FIRMWARE / "core" / "blocks.h").read_text()
    declared = {re.sub(r"_update(_iter)?$", "", n) for n in re.findall(r"^\w[\w ]*\bjfw_(\w+)\(", text, re.M)}
    cases = build_cases(PilPlan(runs=(), block_scale=0.001, x86=False))
    assert declared == set(BLOCKS) == {c.block for c in cases if isinstance(c, BlockCase)}
