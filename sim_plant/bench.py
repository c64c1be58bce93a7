"""Plant benchmark: wall time of the 900 s free fall of Fig. 5 and the cost of Plant.advance.

Compile time is excluded (a short warm-up run first; with cache=True the compiled kernels are
reused from __pycache__ in later processes). `python -m sim_plant.bench` prints the dict as JSON.
"""
from __future__ import annotations

import json
import os
import platform
import time

import numpy as np

from sim_plant.params import PlantParams, load_plant_params
from sim_plant.plant import DEFAULT_DT_S, Plant, free_fall


def bench_plant(params: PlantParams | None = None, t_end_s: float = 900.0, dt_s: float = DEFAULT_DT_S,
                n_advance_calls: int = 5000) -> dict:
    """Measure; returns plain floats/ints/strings (JSON-ready)."""
    p = load_plant_params() if params is None else params
    t0 = time.perf_counter()
    free_fall(p, t_end_s=0.01, dt_s=dt_s)
    warmup_s = time.perf_counter() - t0

    r = free_fall(p, t_end_s=t_end_s, dt_s=dt_s)
    steps = int(round(t_end_s / dt_s))

    # Plant.advance as the closed loop uses it: one 1 ms period per call
    plant = Plant(p, q0_rad=np.radians([-90.0, 0.0]), dt_s=dt_s)
    u = np.zeros(2)
    plant.advance(u, 1e-3)
    t0 = time.perf_counter()
    for _ in range(n_advance_calls):
        plant.advance(u, 1e-3)
    advance_s = (time.perf_counter() - t0) / n_advance_calls

    return {
        "free_fall_sim_s": t_end_s,
        "free_fall_wall_s": r.wall_s,
        "dt_s": dt_s,
        "integration_steps": steps,
        "steps_per_s": steps / r.wall_s,
        "realtime_factor": t_end_s / r.wall_s,
        "advance_1ms_wall_us": advance_s * 1e6,
        "warmup_incl_compile_or_cache_load_s": warmup_s,
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "python": platform.python_version(),
    }


if __name__ == "__main__":
    print(json.dumps(bench_plant(), indent=2))
