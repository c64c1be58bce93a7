"""Where jfw_step's Cortex-M4 instructions go: per function, from a QEMU instruction trace.

    .venv/bin/python firmware/bench/m4_profile.py [--steps 1500] [--config II.FF+PD+VS]

Runs the PIL image (make pil-image) on the first STEPS periods of one Fig. 6 configuration with
`-singlestep -d exec,nochain` (one logged translation block per executed instruction), maps each
PC to its function with arm-none-eabi-nm, and counts only inside jfw_step's calls (from its entry
to the return into the harness). Prints instructions per joint step per function, over all
steps and by the step's total (no solve / a 2-iteration solve / a 3-iteration solve). The total
includes nothing of the harness, but it is a trace over the first STEPS periods, not the whole
trajectory's mean that `make pil` reports (out/bench/pil.json).
"""
from __future__ import annotations

import argparse
import bisect
import collections
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from host.pil.record import record_steps
from host.pil.target import PIL_ELF
from host.pil.vectors import CalibCase, encode
from host.loop.runs import load_setup

HARNESS = ("measure", "run_steps", "pil_run")
BANDS = ((0, 1200, "no solve"), (1200, 2100, "2 iterations"), (2100, 10**9, "3 or more"))


def functions(elf: Path) -> list[tuple[int, int, str]]:
    out = subprocess.run(["arm-none-eabi-nm", "-S", "-n", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    syms = []
    for ln in out.splitlines():
        p = ln.split()
        if len(p) == 4 and p[2] in "tTwW":
            syms.append((int(p[0], 16), int(p[1], 16), p[3]))
    return sorted(syms)


def trace(vectors: bytes, elf: Path, td: Path) -> Path:
    """The image's execution log on `vectors`, in td (hundreds of MB for 1500 periods)."""
    (td / "pil_in.bin").write_bytes(vectors)
    subprocess.run(["qemu-system-arm", "-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial", "none",
                    "-semihosting-config", "enable=on,target=native", "-singlestep", "-d", "exec,nochain",
                    "-D", "log.txt", "-kernel", str(elf)], cwd=td, capture_output=True, timeout=1200, check=True)
    return td / "log.txt"


def per_step(log: Path, syms: list[tuple[int, int, str]]) -> list[collections.Counter]:
    starts = [s[0] for s in syms]
    step_entry = next(a for a, _, n in syms if n == "jfw_step")
    steps: list[collections.Counter] = []
    inside = False
    pat = re.compile(r"\[[0-9a-f]+/([0-9a-f]+)/")
    with log.open() as f:
        for ln in f:
            m = pat.search(ln)
            if not m:
                continue
            pc = int(m.group(1), 16) & ~1
            i = bisect.bisect_right(starts, pc) - 1
            name = syms[i][2] if i >= 0 and pc < syms[i][0] + max(syms[i][1], 2) else "?"
            if pc == step_entry:
                steps.append(collections.Counter())
                inside = True
            elif name in HARNESS:
                inside = False
            if inside:
                steps[-1][name] += 1
    return steps


def report(steps: list[collections.Counter], title: str, top: int = 16) -> None:
    agg: collections.Counter = collections.Counter()
    for c in steps:
        agg.update(c)
    n = max(len(steps), 1)
    print(f"{title}: {len(steps)} joint steps, mean {sum(agg.values()) / n:.0f} instructions")
    for k, v in agg.most_common(top):
        print(f"  {v / n:8.1f}  {k}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1500, help="periods of the trajectory to trace (default 1500)")
    ap.add_argument("--config", default="II.FF+PD+VS", help="Fig. 6 configuration (default II.FF+PD+VS)")
    ap.add_argument("--gain-unit", default="rad", choices=("rad", "deg"), help="reading of Table I's gains")
    a = ap.parse_args()
    if not PIL_ELF.exists():
        print(f"{PIL_ELF} is missing: run `make pil-image`", file=sys.stderr)
        return 1
    case = record_steps(load_setup(gain_unit=a.gain_unit), a.config, "profile", a.steps, 1)
    with tempfile.TemporaryDirectory(prefix="m4prof-") as td:
        steps = per_step(trace(encode([CalibCase(), case]), PIL_ELF, Path(td)), functions(PIL_ELF))
    report(steps, f"{a.config}, gains per {a.gain_unit}, first {a.steps} periods")
    totals = [sum(c.values()) for c in steps]
    for lo, hi, what in BANDS:
        report([c for c, t in zip(steps, totals) if lo <= t < hi], f"steps of {lo}-{hi} instructions ({what})", 10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
