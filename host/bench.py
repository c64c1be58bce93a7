"""`make bench`: speed and size figures as JSON under out/bench/ (never timed assertions in tests)."""
from __future__ import annotations

import json
import platform
import subprocess
import time
from pathlib import Path

from host.simulate import CONFIGS


def _machine() -> dict:
    return {"machine": platform.machine(), "python": platform.python_version(),
            "cpus": len(__import__("os").sched_getaffinity(0))}


def bench_plant(out: Path) -> dict:
    from sim_plant.bench import bench_plant as plant_figures
    from host.study import feedforward_for, load_setup, run_configs
    res = dict(plant_figures())
    setup = load_setup()
    ff = feedforward_for(setup)
    run_configs(setup, ["II.FF"], ff=ff)  # warm-up: numba compile, caches
    res["closed_loop_wall_s"] = {}
    for c in CONFIGS:
        t0 = time.perf_counter()
        run_configs(setup, [c], ff=ff)
        res["closed_loop_wall_s"][c] = round(time.perf_counter() - t0, 3)
    res["closed_loop_controller"] = "float reference (Python) per step, plant in numba"
    res.update(_machine())
    (out / "plant.json").write_text(json.dumps(res, indent=2))
    return res


def bench_firmware(out: Path) -> dict:
    subprocess.run(["make", "-s", "-C", "firmware", "bench"], check=True)
    return json.loads((out / "firmware.json").read_text())


def bench_hil(out: Path) -> dict:
    from host import rig
    return rig.bench(out)


def run_all(out: Path, skip: set[str] = frozenset()) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name, fn in (("plant", bench_plant), ("firmware", bench_firmware), ("hil", bench_hil)):
        if name in skip:
            continue
        print(f"bench {name} ...", flush=True)
        res = fn(out)
        print(json.dumps(res, indent=1))
