"""Inside a bus (host/hil/rig.py bench): the HIL lockstep rate beside raw ping-pong rates on the same bus,
for both layouts of the cyclic wire (firmware/dbc/README.md "Layout 2"), each with its ratio.

    python -m host.hil.bus -- python -m host.hil.rig_bench out/bench/hil.json
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

from host.canbus import busload
from host.hil.rig import BITRATE, run_inside


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else Path("out/bench/hil.json")
    iface = os.environ.get("FLEXJOINT_IFACE", "vcan0")
    by_layout = {}
    for layout in ("per_joint", "grouped"):
        with tempfile.TemporaryDirectory(prefix="flexjoint-hil-bench-") as tmp:
            m = run_inside(["II.FF+PD+VS"], iface, Path(tmp), compare=False, grouped=layout == "grouped",
                           pingpong=True, progress=lambda s: print(s, flush=True))
        by_layout[layout] = {
            "lockstep_cycles_per_s": m["cycles_per_s"], "frames_per_cycle": m["frames_per_cycle"],
            "bus_load_at_1khz_2_joints": m["bus_load"],
            "pingpong_same_bus": m["pingpong_same_bus"],
            # the C-to-C rate measured right after this run, on the same bus, under the same load
            "hil_vs_pingpong_ratio": m["hil_vs_pingpong_ratio"]}
    first = by_layout["per_joint"]
    res = {
        "transport": m["transport"], "mode": m["mode"], "bitrate": BITRATE,
        "lockstep_cycles_per_s": first["lockstep_cycles_per_s"], "target_cycles_per_s": 1000.0,
        "frames_per_cycle": first["frames_per_cycle"],
        "bus_load_at_1khz_2_joints": first["bus_load_at_1khz_2_joints"], "bus_load_target": 0.5,
        "bus_load_detail": busload.cycle_bus_load(2),
        "pingpong_same_bus": first["pingpong_same_bus"],
        "by_layout": by_layout,
        "load_average": os.getloadavg(),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
