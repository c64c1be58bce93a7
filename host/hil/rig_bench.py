"""Inside a bus (host/hil/rig.py bench): the HIL lockstep rate beside raw ping-pong rates on the same bus.

    python -m host.hil.bus -- python -m host.hil.rig_bench out/bench/hil.json
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

from host.hil import ping
from host.canbus import busload
from host.hil.rig import BITRATE, run_inside


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else Path("out/bench/hil.json")
    iface = os.environ.get("FLEXJOINT_IFACE", "vcan0")
    rates = ping.pingpong_rates(iface)
    with tempfile.TemporaryDirectory(prefix="flexjoint-hil-bench-") as tmp:
        m = run_inside(["II.FF+PD+VS"], iface, Path(tmp), compare=False, progress=lambda s: print(s, flush=True))
    res = {
        "transport": m["transport"], "mode": m["mode"], "bitrate": BITRATE,
        "lockstep_cycles_per_s": m["cycles_per_s"], "target_cycles_per_s": 1000.0,
        "frames_per_cycle": m["frames_per_cycle"],
        "bus_load_at_1khz_2_joints": m["bus_load"], "bus_load_target": 0.5,
        "bus_load_detail": busload.cycle_bus_load(2),
        "pingpong_same_bus": rates,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
