"""Inside a bus (host/hil/rig.py bench): the HIL lockstep rate beside raw ping-pong rates on the same bus,
for `make hil`'s default (layout 2, the encoders on the drives' boards over the plant I/O link
vcan1) and both layouts with the encoder over CAN (firmware/dbc/README.md), each with its ratio.

    python -m host.hil.bus -- python -m host.hil.rig_bench out/bench/hil.json
"""
from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

from host.canbus import busload
from host.hil.rig import BITRATE, run_inside


REPEATS = 3      # the shared machine's load drifts within a minute: A B C, C B A, A B C, medians
DEFAULT = "grouped_io_link"
# variant -> (layout 2, the plant I/O link's interface or None: encoder over CAN)
VARIANTS = {DEFAULT: (True, "vcan1"), "grouped": (True, None), "per_joint": (False, None)}


def one_run(iface: str, variant: str) -> dict:
    """II.FF+PD+VS in lockstep in `variant`, then the C-to-C ping-pong on the same bus."""
    grouped, io_iface = VARIANTS[variant]
    io_iface = os.environ.get("FLEXJOINT_IO_IFACE", io_iface) if io_iface else None
    with tempfile.TemporaryDirectory(prefix="flexjoint-hil-bench-") as tmp:
        m = run_inside(["II.FF+PD+VS"], iface, Path(tmp), compare=False, grouped=grouped,
                       pingpong=True, progress=lambda s: print(s, flush=True), io_iface=io_iface)
    return {"lockstep_cycles_per_s": m["cycles_per_s"], "frames_per_cycle": m["frames_per_cycle"],
            "bus_load_at_1khz_2_joints": m["bus_load"], "pingpong_same_bus": m["pingpong_same_bus"],
            "c_to_c_round_trips_per_s": m["pingpong_same_bus"]["c_to_c_round_trips_per_s"],
            "hil_vs_pingpong_ratio": m["hil_vs_pingpong_ratio"], "transport": m["transport"]}


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else Path("out/bench/hil.json")
    iface = os.environ.get("FLEXJOINT_IFACE", "vcan0")
    runs: dict[str, list[dict]] = {v: [] for v in VARIANTS}
    for r in range(REPEATS):
        for variant in (list(VARIANTS) if r % 2 == 0 else list(VARIANTS)[::-1]):
            runs[variant].append(one_run(iface, variant))
    by_layout = {}
    for layout, rs in runs.items():
        by_layout[layout] = {
            "frames_per_cycle": rs[0]["frames_per_cycle"],
            "bus_load_at_1khz_2_joints": rs[0]["bus_load_at_1khz_2_joints"],
            "lockstep_cycles_per_s": [r["lockstep_cycles_per_s"] for r in rs],
            "c_to_c_round_trips_per_s": [r["c_to_c_round_trips_per_s"] for r in rs],
            # each ratio against the C-to-C rate measured right after its run, same bus, same load
            "hil_vs_pingpong_ratio": [r["hil_vs_pingpong_ratio"] for r in rs],
            "median_ratio": statistics.median(r["hil_vs_pingpong_ratio"] for r in rs),
            "median_cycles_per_s": statistics.median(r["lockstep_cycles_per_s"] for r in rs),
            # under another job's load both rates drop by up to 10x from one minute to the next;
            # the best of each is the closest to the machine's own
            "best_cycles_per_s": max(r["lockstep_cycles_per_s"] for r in rs),
            "best_ratio": max(r["lockstep_cycles_per_s"] for r in rs) / max(
                max(r["c_to_c_round_trips_per_s"] for r in rr) for rr in runs.values())}
    first = runs[DEFAULT][0]
    res = {
        "transport": first["transport"], "mode": "lockstep", "bitrate": BITRATE,
        "default": f"{DEFAULT} (make hil)",
        "lockstep_cycles_per_s": by_layout[DEFAULT]["median_cycles_per_s"], "target_cycles_per_s": 1000.0,
        "hil_vs_pingpong_median_ratio": by_layout[DEFAULT]["median_ratio"], "ratio_target": 0.3,
        "frames_per_cycle": first["frames_per_cycle"],
        "bus_load_at_1khz_2_joints": first["bus_load_at_1khz_2_joints"], "bus_load_target": 0.5,
        "bus_load_detail": busload.cycle_bus_load(2, layout="grouped", encoder_on_bus=False),
        "pingpong_same_bus": first["pingpong_same_bus"],
        "repeats": REPEATS, "order": ", ".join(VARIANTS) + "; then reversed; ...",
        "by_layout": by_layout,
        "load_average_after": os.getloadavg(),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
