"""Inside a bus (`make bench`'s auth part, issue 23): the lockstep HIL's rate with the bus
authenticated against without, in one run. `make hil`'s configuration (II.FF+PD+VS, layout 2, the
encoders on the drives' boards over the plant I/O link), five runs alternating without and with
authentication (the machine's load drifts: medians); with it, each period the master seals a CYCLE
and checks two TORQUE_SLIM in Python (`cryptography`'s AES-CMAC), each drive checks its CYCLE and
seals its TORQUE_SLIM in C.

    python -m host.hil.bus -- python -m host.hil.auth_bench out/bench/auth.json
"""
from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

from host.canbus import busload
from host.hil.rig import run_inside

ORDER = (False, True, False, True, False)
REPEAT = 3          # passes of the trajectory per run: one pass (~2 s here) is at the mercy of a burst of load


def one_run(iface: str, io_iface: str, authenticated: bool) -> dict:
    rates, rejected = [], {}
    for _ in range(REPEAT):
        with tempfile.TemporaryDirectory(prefix="flexjoint-auth-bench-") as tmp:
            m = run_inside(["II.FF+PD+VS"], iface, Path(tmp), compare=False, grouped=True, io_iface=io_iface,
                           authenticated=authenticated, progress=lambda s: None)
        if m["authenticated"] != authenticated:
            raise RuntimeError(f"asked for authenticated={authenticated}, the run says {m['authenticated']}")
        rates.append(m["cycles_per_s"])
        rejected = m.get("auth_rejected_by_host", {}) or rejected
    # the periods per second over the passes (harmonic mean: the time they took)
    return {"authenticated": authenticated, "cycles_per_s": len(rates) / sum(1.0 / r for r in rates),
            "passes_cycles_per_s": rates, "frames_per_cycle": m["frames_per_cycle"],
            "auth_rejected_by_host": rejected}


def measure(iface: str, io_iface: str) -> dict:
    runs = []
    for i, auth in enumerate(ORDER):
        r = one_run(iface, io_iface, auth)
        runs.append({"run": i, **r})
        print(f"run {i} ({'with' if auth else 'without'} authentication): {r['cycles_per_s']:.0f} cycles/s",
              flush=True)
    on = [r["cycles_per_s"] for r in runs if r["authenticated"]]
    off = [r["cycles_per_s"] for r in runs if not r["authenticated"]]
    return {"what": "lockstep HIL rate, II.FF+PD+VS, layout 2 on the plant I/O link, with the bus authenticated "
                    "(issue 23) against without, alternated in one run",
            "runs": runs, "ratio_authenticated": statistics.median(on) / statistics.median(off),
            "ratio_spread": [min(on) / max(off), max(on) / min(off)],
            "bus_load_1khz_2_joints": {"authenticated_frames": busload.cycle_bus_load(2, layout="grouped")["load"],
                                       "before_issue_23": busload.cycle_bus_load(2, layout="grouped",
                                                                                 authenticated=False)["load"]}}


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else Path("out/bench/auth.json")
    res = measure(os.environ.get("FLEXJOINT_IFACE", "vcan0"), os.environ.get("FLEXJOINT_IO_IFACE", "vcan1"))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(json.dumps({k: res[k] for k in ("ratio_authenticated", "ratio_spread")}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
