"""Plant benchmark: wall time of the 900 s free fall of Fig. 5 and the cost of Plant.advance; the
n-joint plant's real-time factor (bench_arm_plant) and the paper's arm from its URDF against the
2-link plant over the whole free fall (compare_paper_free_fall).

Compile time is excluded (a short warm-up run first; with cache=True the compiled kernels are
reused from __pycache__ in later processes). `python -m sim_plant.bench` prints the dict as JSON.
"""
from __future__ import annotations

import json
import os
import platform
import time

import numpy as np

from sim_plant.narm.plant import ArmPlant, arm_free_fall
from sim_plant.narm.robot import load_robot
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


def bench_arm_plant(robot_name: str, q0_rad, t_end_s: float, n_advance_calls: int = 2000) -> dict:
    """The n-joint plant (sim_plant.narm) on one core: a free fall of t_end_s from q0 in one compiled
    call, and ArmPlant.advance per 1 ms period as the closed loop calls it. Same step and substep
    criterion as the 2-link plant (DEFAULT_DT_S)."""
    robot = load_robot(robot_name)
    t0 = time.perf_counter()
    arm_free_fall(robot, q0_rad, 0.01)
    warmup_s = time.perf_counter() - t0
    cpu0 = time.thread_time()
    r = arm_free_fall(robot, q0_rad, t_end_s)
    cpu_s = time.thread_time() - cpu0
    plant = ArmPlant(robot, q0_rad)
    u = np.zeros(robot.n_joints)
    plant.advance(u, 1e-3)
    t0 = time.perf_counter()
    for _ in range(n_advance_calls):
        plant.advance(u, 1e-3)
    advance_s = (time.perf_counter() - t0) / n_advance_calls
    return {"robot": robot_name, "joints": robot.n_joints, "urdf": robot.urdf_path.name,
            "free_fall_q0_rad": [float(v) for v in q0_rad], "free_fall_sim_s": t_end_s,
            "free_fall_wall_s": r.wall_s, "realtime_factor": t_end_s / r.wall_s,
            # the thread's own CPU time: the factor on one core, without the time the shared
            # machine's other processes take from it
            "free_fall_cpu_s": cpu_s, "realtime_factor_cpu": t_end_s / cpu_s, "dt_s": r.dt_s,
            "advance_1ms_wall_us": advance_s * 1e6, "warmup_incl_compile_or_cache_load_s": warmup_s}


def compare_paper_free_fall(t_end_s: float = 900.0) -> dict:
    """Fig. 5's free fall on the 2-link plant and on the paper's arm from its URDF: the largest
    differences over the whole run and whether the encoder counts are the same in every record."""
    a = free_fall(load_plant_params(), t_end_s=t_end_s)
    b = arm_free_fall(load_robot("paper2link"), [0.0, 0.0], t_end_s)
    return {"t_end_s": t_end_s, "records": int(a.t_s.size),
            "max_abs_diff_q_rad": float(np.abs(a.q_rad - b.q_rad).max()),
            "max_abs_diff_theta_rad": float(np.abs(a.theta_rad - b.theta_rad).max()),
            "max_abs_diff_x_deg": float(np.abs(a.x_deg - b.x_deg).max()),
            "counts_identical": bool(np.array_equal(a.counts, b.counts)),
            "wall_s_2link": a.wall_s, "wall_s_urdf": b.wall_s}
