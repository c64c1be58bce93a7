"""The cost of a joint step on the target, from the image's stamps, and what it allows.

What the number is: QEMU with -icount shift=0 advances virtual time by 1 ns per guest
instruction, and SysTick on the 25 MHz clock of mps2-an386 ticks every 40 ns, so a stamp
difference is a count of executed Cortex-M4 (Thumb-2) instructions, resolution 40 / reps; the
CALIB case measures the instructions per tick on a loop of known length, and the cost of the
measurement itself (state restore, call), which is subtracted. What it is not: cycles. QEMU is
not cycle-accurate; the cycle figure below is instructions x an assumed CPI."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.errors import PilError
from host.canbus import dbc, wire
from host.pil.vectors import EV_RX, STEP_OUT_FIELDS, TICKS_INVALID, CalibResult, NodeResult, StepResult

# The virtual sensor's Newton/bisection iterations per step (jfw_outputs_t.vs_iterations): the
# core caps them at JFW_VS_MAX_ITER = 40 (the guaranteed bound; its cost is reported too). The
# bound below is empirical: on Fig. 6 (all six configurations, both gain readings) the worst step
# takes 3, on the random parameter sets 0-7 of host/study/fixed_vs_float.py 4 (Chebyshev steps
# and a once-rounded torque, issue 12 item 4; before them 5 and 7; before the solve stopped at one
# torque LSB and could step onto its bracket's far end, 15, the rejected far end leaving bisection
# alone); 10 is the bound a regression of the solver's convergence must not pass
# (tests/test_pil.py), and the one the measured worst case holds for.
VS_ITERATION_BOUND = 10
VS_ITERATION_CAP = 40

F_CLK_HZ = 170e6                 # an STM32G4's Cortex-M4 at its top clock
CPI_ASSUMED = 1.5                # cycles per instruction assumed for the estimate (see CYCLE_ASSUMPTION)
CPU_BUDGET = 0.5                 # the share of the CPU the control steps may take
CYCLE_ASSUMPTION = (
    "cycles = instructions x 1.5: on Cortex-M4 most integer instructions take 1 cycle, the 32x32->64 "
    "multiplies (SMULL/UMLAL) 1, loads 2, taken branches 2-4, and the 64-bit divisions are the "
    "library's __aeabi_ldivmod (counted as its instructions); at 170 MHz from flash with the ART "
    "accelerator a CPI of 1.2-1.5 is typical for such code. An estimate, not a measurement: DWT->CYCCNT "
    "on a real board replaces it.")
INSTRUCTIONS_ARE = (
    "executed Cortex-M4 Thumb-2 instructions of jfw_step per joint step, counted by QEMU's -icount "
    "(1 ns per instruction) read through SysTick (40 instructions per tick, divided by the repetitions "
    "of each step), the measurement's own cost subtracted; not cycles: QEMU is not cycle-accurate "
    "(no pipeline, wait states or multiply/divide latencies)")


@dataclass(frozen=True)
class StepCost:
    case: str
    mode: str
    instructions: np.ndarray         # [n, nj] per step and joint
    vs_iterations: np.ndarray        # [n, nj]

    @property
    def mean(self) -> float:
        return float(self.instructions.mean())

    @property
    def worst(self) -> float:
        return float(self.instructions.max())

    @property
    def worst_at(self) -> tuple[int, int]:
        k, j = np.unravel_index(int(np.argmax(self.instructions)), self.instructions.shape)
        return int(k), int(j)

    def per_iteration(self) -> tuple[float, float]:
        """Least squares instructions = a + b x iterations over the steps with iterations > 0."""
        it = self.vs_iterations.ravel().astype(float)
        ins = self.instructions.ravel()
        m = it > 0
        if m.sum() < 2 or np.ptp(it[m]) == 0:
            return float(ins.mean()), 0.0
        b, a = np.polyfit(it[m], ins[m], 1)
        return float(a), float(b)

    def as_dict(self) -> dict:
        a, b = self.per_iteration()
        k, j = self.worst_at
        return {"mode": self.mode, "mean": round(self.mean, 1), "worst": round(self.worst, 1),
                "worst_at_step": k, "worst_at_joint": j + 1,
                "vs_iterations_at_worst": int(self.vs_iterations[k, j]),
                "vs_iterations_max": int(self.vs_iterations.max()),
                "vs_iterations_mean": round(float(self.vs_iterations.mean()), 2),
                "fit_instructions_per_vs_iteration": round(b, 1), "fit_base": round(a, 1),
                "bound_at_iteration_cap": round(self.worst + max(0.0, b) * (VS_ITERATION_CAP - int(self.vs_iterations[k, j])), 1)}


MODE_NAMES = {int(m): m.name for m in dbc.Mode}     # the DBC's mode table, the one source


def step_cost(res: StepResult, calib: CalibResult) -> StepCost:
    if np.any(res.ticks == TICKS_INVALID):
        raise PilError(f"{res.case.name}: a measured step saw the period interrupt (the period overran)")
    ins = res.ticks.astype(float) * calib.instructions_per_tick / res.case.reps - calib.overhead_instructions
    modes = set(int(m) for m in np.unique(res.case.inputs[:, :, 4]))
    mode = "/".join(MODE_NAMES.get(m, str(m)) for m in sorted(modes))
    return StepCost(res.case.name, mode, ins, res.outputs[:, :, STEP_OUT_FIELDS.index("vs_iterations")])


def cycles(instructions: float) -> float:
    return instructions * CPI_ASSUMED


def max_rate_hz(instructions_per_joint_step: float, joints: int) -> float:
    """The highest control rate at which `joints` steps per period fit CPU_BUDGET of F_CLK_HZ."""
    return CPU_BUDGET * F_CLK_HZ / (joints * cycles(instructions_per_joint_step))


def rates(instructions_per_joint_step: float) -> dict[str, float]:
    return {f"{n}_joints_hz": round(max_rate_hz(instructions_per_joint_step, n)) for n in (1, 2, 6)}


@dataclass(frozen=True)
class NodeCost:
    """The node layer of one driver per control period (all its calls from one SYNC to the next:
    ENCODER, SETPOINT, the SYNC that steps and sends TORQUE, the timers), instructions."""
    case: str
    per_period: np.ndarray

    def as_dict(self) -> dict:
        return {"periods": len(self.per_period), "mean": round(float(self.per_period.mean()), 1),
                "worst": round(float(self.per_period.max()), 1),
                "resolution_instructions": "40 (one stamp tick: each call is measured once, its state moves on)"}


def node_cost(res: NodeResult, calib: CalibResult) -> NodeCost:
    if np.any(res.ticks == TICKS_INVALID):
        raise PilError(f"{res.case.name}: a measured node call saw the period interrupt")
    # the period's trigger: the SYNC, or in layout 2 the CYCLE of the node's group
    sync_id = wire.step_trigger_id(res.case.node_id, res.case.grouped)
    ins = res.ticks.astype(float) * calib.instructions_per_tick
    periods, acc, seen = [], 0.0, False
    for e, v in zip(res.case.events, ins):
        acc += v
        if e.kind == EV_RX and e.frame is not None and e.frame[0] == sync_id:
            if seen:
                periods.append(acc)
            acc, seen = 0.0, True
    return NodeCost(res.case.name, np.asarray(periods if periods else [0.0]))
