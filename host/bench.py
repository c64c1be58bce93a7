"""`make bench`: speed and size figures as JSON under out/bench/ (never timed assertions in tests)."""
from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from host.canbus import busload
from host.control import fw
from host.dashboard import bench as dashboard_bench
from host.dashboard import fault_bench as dashboard_fault_bench
from host.hil import rig
from host.pil import run as pil_run
from host.pil import secoc_cost
from host.study import fixed_vs_float
from host.loop.closed_loop import CONFIGS, MAIN_CONFIGS, run_closed_loop
from host.loop.runs import feedforward_for, load_setup, run_configs
from host.sweep import bench as sweep_bench
from host.loop.delay import delayed
from sim_plant.bench import bench_plant as plant_figures
from sim_plant.bench import compare_with_two_link
from sim_plant.plant import Plant
from sim_plant.reference import two_link


def _machine() -> dict:
    return {"machine": platform.machine(), "python": platform.python_version(),
            "cpus": len(os.sched_getaffinity(0))}


def bench_plant(out: Path) -> dict:
    res = dict(plant_figures("paper2link", t_end_s=900.0))
    setup = load_setup()
    ff = feedforward_for(setup)
    run_configs(setup, ["II.FF"], ff=ff)  # warm-up: numba compile, caches
    res["closed_loop_wall_s"] = {}
    for c in CONFIGS:
        t0 = time.perf_counter()
        run_configs(setup, [c], ff=ff)
        res["closed_loop_wall_s"][c] = round(time.perf_counter() - t0, 3)
    res["closed_loop_controller"] = "float reference (Python) per step, plant in numba"
    res["arm"] = bench_arms()
    res.update(_machine())
    (out / "plant.json").write_text(json.dumps(res, indent=2))
    return res


def _replay_rtf(plant: Plant, u_applied_nm: np.ndarray, ts_s: float) -> tuple[float, float]:
    """Real-time factors (wall, the thread's CPU time) of the plant alone along a run: its applied
    torques replayed, one advance per period as run_loop calls it."""
    t0, c0 = time.perf_counter(), time.thread_time()
    for u in u_applied_nm:
        plant.advance(u, ts_s)
    sim_s = u_applied_nm.shape[0] * ts_s
    return sim_s / (time.perf_counter() - t0), sim_s / (time.thread_time() - c0)


def bench_arms() -> dict:
    """The one n-joint plant: its real-time factor for the paper's arm and for UR5 (free fall; and
    the plant alone along UR5's II.FF+PD+VS closed loop, replayed); the paper's arm against the
    former 2-link kernel (sim_plant.reference.two_link), side by side, over the whole free fall and
    the configurations' 5 s closed loop with the C core; and UR5's configurations (C core per joint)."""
    res: dict = {"load_avg_1_5_15": list(os.getloadavg()),
                 "free_fall": {"paper2link": plant_figures("paper2link", t_end_s=60.0),
                               "ur5": plant_figures("ur5", t_end_s=20.0)}}
    res["paper2link_vs_two_link_reference_free_fall"] = compare_with_two_link(900.0)
    setup = load_setup()
    ff = feedforward_for(setup)
    cmp = {}
    for c in CONFIGS:
        a = run_closed_loop(c, ff, None, setup.joints, fw.FixedJointController,
                            plant=two_link.Plant(setup.plant, ff.q_r[0]))
        b = run_closed_loop(c, ff, setup.robot, setup.joints, fw.FixedJointController)
        cmp[c] = {"bit_identical_q": bool(np.array_equal(a.q_rad, b.q_rad)),
                  "bit_identical_theta": bool(np.array_equal(a.theta_rad, b.theta_rad)),
                  "counts_identical": bool(np.array_equal(a.counts, b.counts)),
                  "tau_cmd_identical": bool(np.array_equal(a.tau_cmd_nm, b.tau_cmd_nm))}
    res["paper2link_vs_two_link_reference_closed_loop_5s_fixed_core"] = cmp
    ur5 = load_setup(robot="ur5")
    t0 = time.perf_counter()
    ff5 = feedforward_for(ur5)
    res["ur5_feedforward_wall_s"] = round(time.perf_counter() - t0, 3)
    runs = run_configs(ur5, list(CONFIGS), ff=ff5, controller_factory=fw.FixedJointController)
    res["ur5_configs_fixed_core"] = {
        c: {"rms_deg": r.metrics(ur5.traj.p.t_return_end_s)["rms_deg"],
            "max_deg": r.metrics(ur5.traj.p.t_return_end_s)["max_deg"], "loop_wall_s": round(r.wall_s, 3)}
        for c, r in runs.items()}
    r = runs["II.FF+PD+VS"]
    delay = ur5.joints[0].actuation_delay_periods
    applied = delayed(r.tau_cmd_nm, delay)
    rtf = [_replay_rtf(Plant(ur5.robot, ff5.q_r[0]), applied, ur5.ts_s) for _ in range(3)]
    res["ur5_plant_alone_along_II.FF+PD+VS"] = {
        "realtime_factor_best_of_3": max(w for w, _ in rtf), "realtime_factor_cpu_best_of_3": max(c for _, c in rtf),
        "what": "the applied torques of the run replayed into a fresh Plant, one advance per 1 ms period"}
    return res


def fixed_vs_float_deg(setup, config: str, fixed_factory) -> float:
    """max |link error (fixed C core) - link error (float reference)| over the trajectory, deg."""
    ff = feedforward_for(setup)
    a = run_closed_loop(config, ff, setup.robot, setup.joints)
    b = run_closed_loop(config, ff, setup.robot, setup.joints, controller_factory=fixed_factory)
    return float(np.abs(a.link_error_deg - b.link_error_deg).max())


RANDOM_SETS = 16


def bench_fixed_vs_float(out: Path) -> dict:
    """out/bench/fixed_vs_float.json: the closed-loop agreement of the C core with the float
    reference (the test asserts <= 1e-3 deg; this records the number)."""
    res: dict = {"quantity": "max |q error fixed - q error float| over the Fig. 6 trajectory, deg",
                 "bound_asserted_by_tests_deg": 1e-3, "runs": {}}
    for unit in ("rad", "deg"):
        setup = load_setup(gain_unit=unit)
        for c in MAIN_CONFIGS:
            res["runs"][f"{c}, gains per {unit}"] = fixed_vs_float_deg(setup, c, fw.FixedJointController)
    res["random_parameter_sets"] = {
        "what": f"{RANDOM_SETS} seeded random robots and controllers (host/study/fixed_vs_float.py: plant model "
                "and gains drawn within a factor 2 of Table I/II, the loader's ranges), both gain readings, "
                "both main configurations",
        **fixed_vs_float.summary(fixed_vs_float.family(range(RANDOM_SETS), MAIN_CONFIGS))}
    (out / "fixed_vs_float.json").write_text(json.dumps(res, indent=2))
    return res


def bench_firmware(out: Path) -> dict:
    subprocess.run(["make", "-s", "-C", "firmware", "bench",
                    f"BENCH_OUT={(out / 'firmware.json').resolve()}"], check=True)
    return json.loads((out / "firmware.json").read_text())


def bench_pil(out: Path) -> dict:
    """out/bench/pil.json: the core on the emulated Cortex-M4, bit for bit, and its cost (make pil)."""
    rep, d = pil_run.write(out)
    for line in pil_run.summary_lines(rep, d):
        print(line)
    bi = d["bit_identity"]
    return {"steps_identical_pct": bi["steps_identical_pct"], "block_calls_identical_pct": bi["block_calls_identical_pct"],
            "node_events_identical_pct": bi["node_events_identical_pct"],
            "vs_newton": d["vs_newton"], "written": str(out / "pil.json")}


def bench_secoc(out: Path) -> dict:
    """out/bench/secoc.json: the bus authentication's AES-CMAC on the emulated Cortex-M4 (issue 23)."""
    res = secoc_cost.report(secoc_cost.measure())
    (out / "secoc.json").write_text(json.dumps(res, indent=1))
    return {"cmac_init_instructions": res["cmac_init_instructions"],
            "verify_instructions_by_payload_bytes": res["verify_instructions_by_payload_bytes"],
            "written": str(out / "secoc.json")}


def bench_canlayout(out: Path) -> dict:
    """out/bench/canlayout.json: frames per period and worst-case load of both cyclic layouts for
    1..8 joints at 1 kHz, from the DBC (no measurement: the arithmetic of host/canbus/busload.py)."""
    res = busload.load_table()
    (out / "canlayout.json").write_text(json.dumps(res, indent=2))
    return {"largest_joint_count_under_60pct": res["largest_joint_count_under_limit"],
            "written": str(out / "canlayout.json")}


def bench_hil(out: Path) -> dict:
    return rig.bench(out)


def bench_auth(out: Path) -> dict:
    """out/bench/auth.json: the lockstep HIL's rate with the bus authenticated against without
    (issue 23, host/hil/auth_bench.py)."""
    return rig.bench_on_bus("host.hil.auth_bench", out / "auth.json", 1800.0)


def bench_drive(out: Path) -> dict:
    """out/bench/drive.json: the drive tool against UR5's six joint_fw drives (host/drive/bus_bench.py)."""
    return rig.bench_on_bus("host.drive.bus_bench", out / "drive.json", 1800.0)


def bench_dashboard(out: Path) -> dict:
    """out/bench/dashboard.json: the lockstep HIL's rate with the dashboard's page open against
    without, the robot and the browser on separate CPUs and on shared ones (host/dashboard/bench.py)."""
    res = dashboard_bench.measure_both(out / "dashboard.json")
    return {"ratio_with_page_open": res["ratio_with_page_open"], "ratio_target": res["ratio_target"],
            **{m: r["ratio_with_page_open"] for m, r in res["modes"].items()}, "written": str(out / "dashboard.json")}


def bench_dashboard_fault(out: Path) -> dict:
    """out/bench/dashboard_fault.json: how soon the page shows a drive's fault after its EMCY
    (target 1 s; host/dashboard/fault_bench.py)."""
    res = dashboard_fault_bench.measure()
    (out / "dashboard_fault.json").write_text(json.dumps(res, indent=2))
    return {k: v for k, v in res.items() if k != "what"} | {"written": str(out / "dashboard_fault.json")}


def bench_sweep(out: Path) -> dict:
    return sweep_bench.run(out)


def run_all(out: Path, skip: set[str] = frozenset()) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name, fn in (("plant", bench_plant), ("firmware", bench_firmware),
                     ("fixed_vs_float", bench_fixed_vs_float), ("pil", bench_pil), ("secoc", bench_secoc),
                     ("sweep", bench_sweep),
                     ("canlayout", bench_canlayout), ("hil", bench_hil), ("auth", bench_auth), ("drive", bench_drive),
                     ("dashboard", bench_dashboard), ("dashboard_fault", bench_dashboard_fault)):
        if name in skip:
            continue
        print(f"bench {name} ...", flush=True)
        res = fn(out)
        print(json.dumps(res, indent=1))
