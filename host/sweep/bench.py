"""`make bench`'s sweep part (out/bench/sweep.json): closed-loop runs/s of the compiled loop against
the Python loop on one core, their bit-identity on the runs measured, and sweep throughput on dask
with 1 and 2 workers in the same call (each cluster warmed up first: compile time excluded)."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from host.control.fw import FixedJointController
from host.loop.batch import run_batch
from host.loop.closed_loop import CONFIGS, run_closed_loop
from host.loop.runs import feedforward_for, load_setup
from host.sweep.runner import dask_client, run_sweep, warm_up
from host.sweep.spec import parse_spec
from sim_plant.reference import two_link

BENCH_SPEC = """
[study]
name = "bench"
seed = 1
configs = "all"
gain_units = ["deg"]

[[block]]
name = "mc10"
kind = "monte_carlo"
draws = {draws}
factors = {{ friction_error_rel = {{ uniform = [-0.1, 0.1] }}, hysteresis_error_rel = {{ uniform = [-0.1, 0.1] }}, inertia_error_rel = {{ uniform = [-0.1, 0.1] }} }}
"""


def bench_loops(n_compiled: int = 60, n_python: int = 6, rounds: int = 3) -> dict:
    """Runs/s of the compiled loop on the one n-joint plant and, in the same loop, on the former
    2-link kernel (sim_plant.reference.two_link), alternated `rounds` times (best of each), their
    records bit for bit; the Python loop; UR5 in the compiled loop."""
    setup = load_setup()
    ff = feedforward_for(setup)
    configs = list(CONFIGS)

    def rate(**kw) -> float:
        t0 = time.perf_counter()
        for i in range(n_compiled):
            run_batch(configs[i % len(configs)], ff, setup.robot, setup.joints, **kw)
        return n_compiled / (time.perf_counter() - t0)

    former = (two_link, two_link.kernel_args(setup.plant))       # the former 2-link kernel, same loop
    run_batch(configs[0], ff, setup.robot, setup.joints)                                     # compile
    run_batch(configs[0], ff, setup.robot, setup.joints, plant_kernels=former)
    new, ref = [], []
    for _ in range(rounds):
        new.append(rate())
        ref.append(rate(plant_kernels=former))
    same_as_reference = all(
        np.array_equal(getattr(run_batch(c, ff, setup.robot, setup.joints), a),
                       getattr(run_batch(c, ff, setup.robot, setup.joints, plant_kernels=former), a))
        for c in configs for a in ("q_rad", "theta_rad", "counts", "tau_cmd_nm", "joint_torque_nm"))
    t0 = time.perf_counter()
    py_runs = [run_closed_loop(configs[i % len(configs)], ff, setup.robot, setup.joints,
                               controller_factory=FixedJointController) for i in range(n_python)]
    python = n_python / (time.perf_counter() - t0)
    identical = all(np.array_equal(getattr(py, a), getattr(run_batch(py.config, ff, setup.robot, setup.joints), a))
                    for py in py_runs for a in ("q_rad", "theta_rad", "counts", "tau_cmd_nm", "tau_obs_nm",
                                                "torsion_est_deg"))
    ur5 = load_setup(robot="ur5")
    ff5 = feedforward_for(ur5)
    run_batch(configs[0], ff5, ur5.robot, ur5.joints)
    t0 = time.perf_counter()
    for c in configs:
        run_batch(c, ff5, ur5.robot, ur5.joints)
    ur5_rate = len(configs) / (time.perf_counter() - t0)
    compiled = max(new)
    return {"compiled_loop_runs_per_s": round(compiled, 1),
            "compiled_loop_two_link_reference_runs_per_s": round(max(ref), 1),
            "ratio_n_joint_plant_over_two_link_reference": round(compiled / max(ref), 3),
            "bit_identical_to_two_link_reference": bool(same_as_reference),
            "python_loop_runs_per_s": round(python, 2),
            "speedup": round(compiled / python, 1), "bit_identical_on_runs_measured": bool(identical),
            "ur5_compiled_loop_runs_per_s": round(ur5_rate, 2),
            "runs": {"compiled": n_compiled, "rounds": rounds, "python": n_python, "ur5": len(configs)},
            "target_runs_per_s": 30}


def bench_sweep(out: Path, draws: int = 24) -> dict:
    spec = parse_spec(BENCH_SPEC.format(draws=draws))
    res: dict = {"runs": draws * len(CONFIGS), "what": "a Monte-Carlo sweep of +-10 % model error, every "
                                                      "configuration (the six of Sec. V and III.DOB), gains per deg; "
                                                      "feed-forward per point"}
    for workers in (1, 2):
        with dask_client(workers=workers) as client:
            client.run(warm_up)
            s = run_sweep(spec, out / f"sweep_bench_{workers}", client=client, fresh=True, progress=lambda m: None)
        res[f"workers_{workers}"] = {"wall_s": round(s.wall_s, 2), "runs_per_s": round(s.runs_per_s, 2)}
    res["ratio_2_over_1"] = round(res["workers_2"]["runs_per_s"] / res["workers_1"]["runs_per_s"], 2)
    res["target_ratio"] = 1.8
    res["cpus"] = len(os.sched_getaffinity(0))
    return res


def run(out: Path) -> dict:
    load = os.getloadavg()[0]
    res = {"loops": bench_loops(), "sweep": bench_sweep(out)}
    # the machine may be shared: the load says how much of it these figures had
    res["load_avg_1min_before_after"] = [round(load, 2), round(os.getloadavg()[0], 2)]
    (out / "sweep.json").write_text(json.dumps(res, indent=2))
    return res
