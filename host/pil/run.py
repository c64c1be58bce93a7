"""`make pil`: record the vectors, run them on the emulated Cortex-M4 and on x86, compare bit for
bit, measure the cost, and write out/bench/pil.json."""
from __future__ import annotations

import json
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from host.errors import PilError
from host.pil import cost, target
from host.pil.check import CaseCheck, check_block, check_node, check_step
from host.pil.record import block_cases, record_nodes, record_steps
from host.pil.vectors import (BlockResult, CalibCase, CalibResult, Case, NodeResult, StepCase, StepResult, decode,
                              encode)
from host.loop.closed_loop import CONFIGS
from host.loop.runs import load_setup

# the configurations whose closed loop is replayed: every mode (I.FF: FF_ONLY, I.full: PD,
# II.FF+PD+VS: PD_VS) with Table I's gains per rad, and the two main ones with them per deg
FULL_RUNS: tuple[tuple[str, str], ...] = tuple((c, "rad") for c in CONFIGS) + (("I.full", "deg"), ("II.FF+PD+VS", "deg"))
SHORT_RUNS: tuple[tuple[str, str], ...] = (("I.full", "rad"), ("II.FF+PD+VS", "rad"))
NODE_CONFIGS = ("I.full", "II.FF+PD+VS")      # lockstep sessions replayed through the node layer


@dataclass(frozen=True)
class PilPlan:
    runs: tuple[tuple[str, str], ...] = FULL_RUNS
    n_steps: int | None = None        # None: the whole trajectory
    reps: int = 8                     # runs of each step per measurement (resolution 40 / reps)
    block_scale: float = 1.0          # < 1: thinned block sweeps
    x86: bool = True                  # callgrind counts of the same vectors on x86-64
    node_configs: tuple[str, ...] = NODE_CONFIGS
    node_cycles: int | None = None    # periods of each node session (None: the whole trajectory)

    @staticmethod
    def short() -> "PilPlan":
        """The case of `make test`: the two main configurations' first 400 periods, thinned sweeps,
        one 300-period session through the node layer."""
        return PilPlan(runs=SHORT_RUNS, n_steps=400, reps=2, block_scale=0.03, x86=False,
                       node_configs=("II.FF+PD+VS",), node_cycles=300)


@dataclass
class PilReport:
    checks: list[CaseCheck]
    calib: CalibResult
    costs: list[cost.StepCost]
    node_costs: list[cost.NodeCost] = field(default_factory=list)
    x86: dict = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def identical(self) -> bool:
        return all(c.ok for c in self.checks)

    @property
    def vs_iterations_max(self) -> int:
        return max(int(c.vs_iterations.max()) for c in self.costs)

    def share_identical(self, kind: str) -> float:
        cs = [c for c in self.checks if c.kind == kind]
        return 100.0 * sum(c.identical for c in cs) / max(1, sum(c.records for c in cs))

    def first_differences(self) -> list[str]:
        return [str(c.first) for c in self.checks if c.first is not None]

    def as_dict(self, plan: PilPlan) -> dict:
        per_mode: dict[str, dict] = {}
        for c in self.costs:
            m = per_mode.setdefault(c.mode, {"mean": 0.0, "worst": 0.0, "bound_at_iteration_cap": 0.0, "cases": []})
            d = c.as_dict()
            m["mean"] = max(m["mean"], d["mean"])
            m["worst"] = max(m["worst"], d["worst"])
            m["bound_at_iteration_cap"] = max(m["bound_at_iteration_cap"], d["bound_at_iteration_cap"])
            m["cases"].append(c.case)
        rates = {mode: {"from_worst_measured": cost.rates(v["worst"]),
                        "from_bound_at_iteration_cap": cost.rates(v["bound_at_iteration_cap"])}
                 for mode, v in per_mode.items()}
        node = {c.case: c.as_dict() for c in self.node_costs}
        node_worst = max((c.per_period.max() for c in self.node_costs), default=0.0)
        return {
            "command": "make pil" if plan.n_steps is None else "make test (short PIL case)",
            "target": f"QEMU {target.MACHINE} (Cortex-M4), -icount {target.ICOUNT}, image "
                      "firmware/build/m4pil/pil.elf (firmware/port/cortex-m4, arm-none-eabi-gcc -O3 -flto, soft-float)",
            "bit_identity": {
                "steps_identical_pct": round(self.share_identical("step"), 4),
                "block_calls_identical_pct": round(self.share_identical("block"), 4),
                "node_events_identical_pct": round(self.share_identical("node"), 4),
                "all_identical": self.identical,
                "first_differences": self.first_differences(),
                "cases": [c.as_dict() for c in self.checks],
            },
            "calibration": {"instructions_per_tick": self.calib.instructions_per_tick,
                            "measurement_overhead_instructions": round(self.calib.overhead_instructions, 2),
                            "reps_per_step": plan.reps,
                            "resolution_instructions": self.calib.instructions_per_tick / plan.reps},
            "cortex_m4_instructions_per_joint_step": {
                "what_it_is": cost.INSTRUCTIONS_ARE,
                "per_mode_is": "over the mode's cases: mean = the largest case mean, worst = the largest single "
                               "step, bound_at_iteration_cap = the worst step with its solver at 40 iterations "
                               "(fit: instructions per iteration)",
                "per_mode": {k: {kk: vv for kk, vv in v.items() if kk != "cases"} | {"cases": v["cases"]}
                             for k, v in per_mode.items()},
                "per_case": {c.case: c.as_dict() for c in self.costs},
            },
            "x86_64_instructions_per_joint_step": self.x86,
            "cycles_estimate": {"assumption": cost.CYCLE_ASSUMPTION, "cpi": cost.CPI_ASSUMED,
                                "per_mode": {k: {"mean": round(cost.cycles(v["mean"])),
                                                 "worst": round(cost.cycles(v["worst"])),
                                                 "bound_at_iteration_cap": round(cost.cycles(v["bound_at_iteration_cap"]))}
                                             for k, v in per_mode.items()}},
            "max_control_rate": {"f_clk_hz": cost.F_CLK_HZ, "cpu_budget": cost.CPU_BUDGET,
                                 "what": "the joint steps only (jfw_step per joint per period), at the "
                                         "estimated cycles; the node layer's frame handling is not in it",
                                 "per_mode": rates,
                                 "with_the_node_layer": {
                                     "what": "one driver's node layer per period, its worst period (frames in, "
                                             "E2E, the step, TORQUE out, timers) in the recorded sessions",
                                     "worst_instructions_per_joint_period": round(float(node_worst), 1),
                                     **(cost.rates(float(node_worst)) if node_worst > 0 else {})}},
            "node_layer_instructions_per_period": node,
            "vs_newton": {"iterations_max": self.vs_iterations_max, "bound": cost.VS_ITERATION_BOUND,
                          "cap": cost.VS_ITERATION_CAP,
                          "within_bound": self.vs_iterations_max <= cost.VS_ITERATION_BOUND},
            "wall_s": round(self.wall_s, 1),
        }


def build_cases(plan: PilPlan) -> list[Case]:
    cases: list[Case] = [CalibCase()]
    setups = {u: load_setup(gain_unit=u) for u in sorted({u for _, u in plan.runs} | {"rad", "deg"})}
    for config, unit in plan.runs:
        cases.append(record_steps(setups[unit], config, f"{config}, gains per {unit}", plan.n_steps, plan.reps))
    cases += block_cases(setups["rad"].joints[0], setups["deg"].joints[0], plan.block_scale)
    for config in plan.node_configs:
        # the encoder over CAN in layout 1, and the robot's bus as make hil runs it
        cases += record_nodes(setups["rad"], config, plan.node_cycles)
        cases += record_nodes(setups["rad"], config, plan.node_cycles, robot_bus=True)
        cases += record_nodes(setups["rad"], config, plan.node_cycles, robot_bus=True, authenticated=True)
    return cases


def _single_joint_prefix(c: StepCase, joint: int, n: int) -> StepCase:
    return StepCase(name=c.name, params=[c.params[joint]], inputs=c.inputs[:n, joint:joint + 1],
                    period_us=c.period_us, reps=1)


def x86_costs(cases: list[StepCase], costs: list[cost.StepCost]) -> dict:
    """callgrind (toggle-collect jfw_step) on the same vectors: the mean over the whole case, and
    the step the Cortex-M4 found worst, as I(steps 0..k) - I(steps 0..k-1) on its joint."""
    out = {"method": "valgrind --tool=callgrind --toggle-collect=jfw_step on firmware/build/m4pil/pil_host "
                     "(the PIL application built with gcc -O2 for x86-64) running the same vectors",
           "per_case": {}}
    for c, sc in zip(cases, costs):
        n, nj, _ = c.inputs.shape
        one = StepCase(name=c.name, params=c.params, inputs=c.inputs, period_us=c.period_us, reps=1)
        mean = target.host_instructions(encode([one])) / (n * nj)
        k, j = sc.worst_at
        worst = (target.host_instructions(encode([_single_joint_prefix(c, j, k + 1)]))
                 - (target.host_instructions(encode([_single_joint_prefix(c, j, k)])) if k > 0 else 0))
        out["per_case"][c.name] = {"mode": sc.mode, "mean": round(mean, 1),
                                   "at_cortex_m4_worst_step": worst, "step": k, "joint": j + 1}
    return out


def run(plan: PilPlan, emulator: target.Emulator | None = None) -> PilReport:
    t0 = time.perf_counter()
    emu = emulator if emulator is not None else target.find_emulator()
    cases = build_cases(plan)
    results = decode(cases, emu.run(encode(cases)))
    calib = next(r for r in results if isinstance(r, CalibResult))
    checks: list[CaseCheck] = []
    costs: list[cost.StepCost] = []
    node_costs: list[cost.NodeCost] = []
    for r in results:
        if isinstance(r, StepResult):
            checks.append(check_step(r))
            costs.append(cost.step_cost(r, calib))
        elif isinstance(r, BlockResult):
            checks.append(check_block(r))
        elif isinstance(r, NodeResult):
            checks.append(check_node(r))
            node_costs.append(cost.node_cost(r, calib))
    rep = PilReport(checks, calib, costs, node_costs)
    if plan.x86:
        rep.x86 = x86_costs([c for c in cases if isinstance(c, StepCase)], costs)
    rep.wall_s = time.perf_counter() - t0
    return rep


def image_size() -> dict:
    r = subprocess.run(["arm-none-eabi-size", str(target.PIL_ELF)], capture_output=True, text=True)
    if r.returncode != 0:
        raise PilError(f"arm-none-eabi-size failed: {r.stderr.strip()}")
    text, data, bss = (int(v) for v in r.stdout.splitlines()[1].split()[:3])
    return {"text_bytes": text, "data_bytes": data, "bss_bytes": bss}


def summary_lines(rep: PilReport, d: dict) -> list[str]:
    bi = d["bit_identity"]
    lines = [f"pil: {bi['steps_identical_pct']:.2f} % of steps, {bi['block_calls_identical_pct']:.2f} % of block "
             f"calls and {bi['node_events_identical_pct']:.2f} % of node-layer events bit-identical to x86"]
    lines += [f"pil: {s}" for s in rep.first_differences()]
    for mode, v in d["cortex_m4_instructions_per_joint_step"]["per_mode"].items():
        lines.append(f"pil: Cortex-M4 {mode:8s} mean {v['mean']:7.1f}  worst {v['worst']:7.1f} instructions/step "
                     f"(bound at the 40-iteration cap {v['bound_at_iteration_cap']:.0f})")
    for name, v in d["x86_64_instructions_per_joint_step"].get("per_case", {}).items():
        lines.append(f"pil: x86-64 {name:28s} mean {v['mean']:7.1f}  at the M4's worst step {v['at_cortex_m4_worst_step']}")
    for mode, v in d["max_control_rate"]["per_mode"].items():
        r = v["from_worst_measured"]
        lines.append(f"pil: {mode:8s} max rate at 170 MHz, 50 % CPU, CPI 1.5 (worst step): "
                     f"1 joint {r['1_joints_hz']} Hz, 2 joints {r['2_joints_hz']} Hz, 6 joints {r['6_joints_hz']} Hz")
    for name, v in d["node_layer_instructions_per_period"].items():
        lines.append(f"pil: node layer {name}: mean {v['mean']:.0f}, worst {v['worst']:.0f} instructions/period")
    wn = d["max_control_rate"]["with_the_node_layer"]
    if "1_joints_hz" in wn:
        lines.append(f"pil: with the node layer (worst period {wn['worst_instructions_per_joint_period']:.0f}): "
                     f"1 joint {wn['1_joints_hz']} Hz, 2 joints {wn['2_joints_hz']} Hz, 6 joints {wn['6_joints_hz']} Hz")
    nv = d["vs_newton"]
    lines.append(f"pil: virtual sensor iterations max {nv['iterations_max']} (bound {nv['bound']}, cap {nv['cap']})")
    return lines


def write(out: Path, plan: PilPlan = PilPlan()) -> tuple[PilReport, dict]:
    """Runs the plan and writes out/pil.json: the report and what was written."""
    rep = run(plan)
    d = rep.as_dict(plan)
    d["image"] = image_size()
    out.mkdir(parents=True, exist_ok=True)
    (out / "pil.json").write_text(json.dumps(d, indent=2) + "\n")
    return rep, d


def main(out: Path, plan: PilPlan = PilPlan()) -> int:
    """`make pil`: writes out/pil.json, prints the figures; 1 if any output differs or the
    iteration bound is exceeded."""
    rep, d = write(out, plan)
    for line in summary_lines(rep, d):
        print(line)
    print(f"pil: wrote {out / 'pil.json'} ({rep.wall_s:.0f} s)")
    return 0 if rep.identical and d["vs_newton"]["within_bound"] else 1

