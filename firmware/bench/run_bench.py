"""Instructions per joint step, per mode, with callgrind; Cortex-M4 size; -> out/bench/firmware.json.

Only jfw_step is counted (--toggle-collect=jfw_step), and the per-step cost is the difference of
two runs, (I(N2) - I(N1)) / (N2 - N1), so nothing fixed (configuration, the first step's start-up
path) is in it. The worst step: one more run that has callgrind dump its counts after every step
(bench_step's "dump", a client request), each dump one step's instructions. Callgrind counts
executed x86-64 instructions: repeatable, unlike a timer.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

MODES = {0: "FF_ONLY", 1: "PD", 2: "PD_VS", 3: "PD_VS_DOB"}   # 3: the third configuration (issue 11)
TARGET_VS = 2000


def instructions(exe: str, mode: int, n: int) -> int:
    with tempfile.TemporaryDirectory() as td:
        out = Path(td) / "cg.out"
        subprocess.run(["valgrind", "--tool=callgrind", "--toggle-collect=jfw_step",
                        f"--callgrind-out-file={out}", exe, str(mode), str(n)],
                       check=True, capture_output=True, text=True)
        text = out.read_text()
    m = re.search(r"^(?:summary|totals):\s+(\d+)", text, re.M)
    if not m:
        raise RuntimeError("no totals in callgrind output")
    return int(m.group(1))


def per_step(exe: str, mode: int, n: int) -> list[int]:
    """The instructions of each of n steps (the first, the start-up step, included)."""
    with tempfile.TemporaryDirectory() as td:
        base = Path(td) / "cg.out"
        subprocess.run(["valgrind", "--tool=callgrind", "--toggle-collect=jfw_step",
                        f"--callgrind-out-file={base}", exe, str(mode), str(n), "dump"],
                       check=True, capture_output=True, text=True)
        counts = []
        for k in range(1, n + 1):
            m = re.search(r"^summary:\s+(\d+)", (Path(td) / f"cg.out.{k}").read_text(), re.M)
            counts.append(int(m.group(1)) if m else 0)
    return counts


def m4_size(lib: str) -> dict:
    res = subprocess.run(["arm-none-eabi-size", "-t", lib], check=True, capture_output=True, text=True)
    total = [ln for ln in res.stdout.splitlines() if "(TOTALS)" in ln][0].split()
    text, data, bss = (int(v) for v in total[:3])
    return {"text_bytes": text, "data_bytes": data, "bss_bytes": bss,
            "note": "core library, -Os -mcpu=cortex-m4 -mthumb -mfloat-abi=soft; const tables are in text; "
                    "the per-joint state (jfw_joint_t) is allocated by the caller"}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--exe", required=True)
    ap.add_argument("--m4-lib", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--n1", type=int, default=1000)
    ap.add_argument("--n2", type=int, default=5000)
    ap.add_argument("--n-worst", type=int, default=2000, help="steps of the per-step run (one sine period: 2000)")
    a = ap.parse_args()
    per, worst = {}, {}
    for mode, name in MODES.items():
        i1, i2 = instructions(a.exe, mode, a.n1), instructions(a.exe, mode, a.n2)
        per[name] = round((i2 - i1) / (a.n2 - a.n1), 1)
        steps = per_step(a.exe, mode, a.n_worst)[1:]          # the start-up step is not a period's cost
        k = max(range(len(steps)), key=steps.__getitem__)
        worst[name] = {"worst": steps[k], "at_step": k + 1, "mean_of_these_steps": round(sum(steps) / len(steps), 1)}
    sz = m4_size(a.m4_lib)
    jsz = re.search(r"sizeof\(jfw_joint_t\) (\d+)", subprocess.run(
        [a.exe, "2", "1"], check=True, capture_output=True, text=True).stdout)
    result = {
        "instructions_per_step_per_joint": per,
        "worst_step_per_joint": worst,
        "worst_method": f"callgrind dumping after every step (bench_step MODE {a.n_worst} dump), steps 1..{a.n_worst - 1}",
        "method": f"valgrind --tool=callgrind --toggle-collect=jfw_step, (I(N2)-I(N1))/(N2-N1), "
                  f"N1={a.n1}, N2={a.n2}, x86-64 gcc -O2",
        "target_pd_vs": TARGET_VS,
        "pd_vs_within_target": per["PD_VS"] <= TARGET_VS,
        "cortex_m4": sz,
        "jfw_joint_t_bytes_x86_64": int(jsz.group(1)) if jsz else None,
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(result, indent=2) + "\n")
    for name, v in per.items():
        print(f"bench: {name:8s} {v:8.1f} instructions/step/joint, worst step {worst[name]['worst']}")
    print(f"bench: Cortex-M4 text {sz['text_bytes']} B, data {sz['data_bytes']} B, bss {sz['bss_bytes']} B")
    print(f"bench: wrote {a.out}")
    return 0 if per["PD_VS"] <= TARGET_VS else 1


if __name__ == "__main__":
    sys.exit(main())
