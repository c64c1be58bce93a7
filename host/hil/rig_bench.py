"""Inside a bus (host/hil/rig.py bench): the HIL lockstep rate beside raw ping-pong rates on the same bus,
for both layouts of the cyclic wire (firmware/dbc/README.md "Layout 2"), each with its ratio.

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


REPEATS = 3      # the shared machine's load drifts within a minute: A B, B A, A B, medians


def one_run(iface: str, layout: str) -> dict:
    """II.FF+PD+VS in lockstep in `layout`, then the C-to-C ping-pong on the same bus."""
    with tempfile.TemporaryDirectory(prefix="flexjoint-hil-bench-") as tmp:
        m = run_inside(["II.FF+PD+VS"], iface, Path(tmp), compare=False, grouped=layout == "grouped",
                       pingpong=True, progress=lambda s: print(s, flush=True))
    return {"lockstep_cycles_per_s": m["cycles_per_s"], "frames_per_cycle": m["frames_per_cycle"],
            "bus_load_at_1khz_2_joints": m["bus_load"], "pingpong_same_bus": m["pingpong_same_bus"],
            "c_to_c_round_trips_per_s": m["pingpong_same_bus"]["c_to_c_round_trips_per_s"],
            "hil_vs_pingpong_ratio": m["hil_vs_pingpong_ratio"], "transport": m["transport"]}


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else Path("out/bench/hil.json")
    iface = os.environ.get("FLEXJOINT_IFACE", "vcan0")
    runs: dict[str, list[dict]] = {"per_joint": [], "grouped": []}
    for r in range(REPEATS):
        for layout in (("per_joint", "grouped") if r % 2 == 0 else ("grouped", "per_joint")):
            runs[layout].append(one_run(iface, layout))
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
    first = runs["per_joint"][0]
    res = {
        "transport": first["transport"], "mode": "lockstep", "bitrate": BITRATE,
        "lockstep_cycles_per_s": by_layout["per_joint"]["median_cycles_per_s"], "target_cycles_per_s": 1000.0,
        "frames_per_cycle": first["frames_per_cycle"],
        "bus_load_at_1khz_2_joints": first["bus_load_at_1khz_2_joints"], "bus_load_target": 0.5,
        "bus_load_detail": busload.cycle_bus_load(2),
        "pingpong_same_bus": first["pingpong_same_bus"],
        "repeats": REPEATS, "order": "per_joint, grouped; then grouped, per_joint; ...",
        "by_layout": by_layout,
        "load_average_after": os.getloadavg(),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
