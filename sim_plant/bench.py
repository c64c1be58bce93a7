"""Plant benchmark: the free fall of Fig. 5 on the one n-joint plant per robot (bench_plant), the
cost of Plant.advance, and the paper's arm on it against the former written-out 2-link kernel
(sim_plant.reference.two_link) over the whole 900 s free fall, side by side in one process
(compare_with_two_link).

Compile time is excluded (a short warm-up run first; with cache=True the compiled kernels are
reused from __pycache__ in later processes). `python -m sim_plant.bench` prints the dict as JSON.
"""
from __future__ import annotations

import json
import os
import platform
import time

import numpy as np

from sim_plant.params import load_plant_params
from sim_plant.plant import Plant, free_fall
from sim_plant.reference import two_link
from sim_plant.robot import load_robot


def bench_plant(robot_name: str = "paper2link", q0_rad=None, t_end_s: float = 900.0,
                n_advance_calls: int = 2000) -> dict:
    """A free fall of t_end_s from q0 (default 0) in one compiled call, and Plant.advance per 1 ms
    period as the closed loop calls it, on one core; JSON-ready."""
    robot = load_robot(robot_name)
    q0 = np.zeros(robot.n_joints) if q0_rad is None else np.asarray(q0_rad, dtype=float)
    t0 = time.perf_counter()
    free_fall(robot, t_end_s=0.01, theta0_rad=q0)
    warmup_s = time.perf_counter() - t0
    cpu0 = time.thread_time()
    r = free_fall(robot, t_end_s=t_end_s, theta0_rad=q0)
    cpu_s = time.thread_time() - cpu0
    plant = Plant(robot, q0)
    u = np.zeros(robot.n_joints)
    plant.advance(u, 1e-3)
    t0 = time.perf_counter()
    for _ in range(n_advance_calls):
        plant.advance(u, 1e-3)
    advance_s = (time.perf_counter() - t0) / n_advance_calls
    steps = int(round(t_end_s / r.dt_s))
    return {"robot": robot_name, "joints": robot.n_joints,
            "link_form": plant.link_form,
            "free_fall_q0_rad": q0.tolist(), "free_fall_sim_s": t_end_s, "free_fall_wall_s": r.wall_s,
            "realtime_factor": t_end_s / r.wall_s, "integration_steps": steps, "steps_per_s": steps / r.wall_s,
            # the thread's own CPU time: the factor on one core, without the time the shared
            # machine's other processes take from it
            "free_fall_cpu_s": cpu_s, "realtime_factor_cpu": t_end_s / cpu_s, "dt_s": r.dt_s,
            "advance_1ms_wall_us": advance_s * 1e6, "warmup_incl_compile_or_cache_load_s": warmup_s,
            "cpu_count": os.cpu_count(), "machine": platform.machine(), "python": platform.python_version()}


def compare_with_two_link(t_end_s: float = 900.0, rounds: int = 2) -> dict:
    """Fig. 5's free fall on the former 2-link kernel and on the paper's arm as a robot of the
    n-joint plant, alternated `rounds` times (the best wall time of each): the speed ratio and
    whether every record is bit-identical."""
    params, robot = load_plant_params(), load_robot("paper2link")
    two_link.free_fall(params, t_end_s=0.01)
    free_fall(robot, t_end_s=0.01)
    walls_ref, walls_new = [], []
    for _ in range(rounds):
        a = two_link.free_fall(params, t_end_s=t_end_s)
        b = free_fall(robot, t_end_s=t_end_s)
        walls_ref.append(a.wall_s)
        walls_new.append(b.wall_s)
    fields = ("q_rad", "dq_rad_s", "theta_rad", "dtheta_rad_s", "x_deg", "torsion_deg", "joint_torque_nm", "counts")
    return {"t_end_s": t_end_s, "records": int(a.t_s.size), "rounds": rounds,
            "bit_identical": {f: bool(np.array_equal(getattr(a, f), getattr(b, f))) for f in fields},
            "wall_s_two_link_reference": min(walls_ref), "wall_s_n_joint_plant": min(walls_new),
            "speed_ratio_n_joint_over_reference": min(walls_ref) / min(walls_new)}


if __name__ == "__main__":
    print(json.dumps({"plant": bench_plant(), "vs_two_link": compare_with_two_link()}, indent=2))
