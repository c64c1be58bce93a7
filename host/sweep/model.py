"""One design point on a worker: the true plant, the controllers' (wrong) model of it, the
feed-forward from the model, and every configuration through the compiled loop; one row per run.

Where each error goes (model = Table II x (1 + e), the plant stays Table II):
- friction, hysteresis, motor inertia J: the drivers' parameters (the observer, the virtual
  sensor, the friction compensation) and the feed-forward (5)-(8), (27);
- link inertia I: the feed-forward's rigid-body model (1);
- damping: no controller models the joint damping D, so its "error" is the plant's D off Table II;
- payload on link 2: the plant only (a mass at link 2's centre of mass, Robot.with_payload);
- encoder resolution, Ts, d, L: plant and drivers alike (no error: an operating condition).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from host.control import fw
from host.control.feedforward import compute_feedforward
from host.errors import ConfigError
from host.loop.batch import STOP_NONFINITE, STOP_OK, run_batch
from host.loop.runs import load_setup
from host.sweep.design import PARAMETERS, Point
from host.sweep.spec import GROUPS, SweepSpec, Thresholds
from sim_plant.paper_urdf import paper_robot

CONTROLLER_FIELDS = GROUPS["friction"] + GROUPS["hysteresis"] + ("j_kgm2",)
STATUSES = ("ok", "breakdown", "saturated", "fault", "unstable", "rejected")


@dataclass(frozen=True)
class Task:
    """What a worker needs for one point (small, pickled to the worker)."""
    point: Point
    configs: tuple[str, ...]
    gain_unit: str
    mass_convention: str
    thresholds: Thresholds


    @property
    def task_id(self) -> str:
        return f"{self.gain_unit}/{self.point.point_id}"


def tasks_for(spec: SweepSpec, points: list[Point]) -> list[Task]:
    """Every point under every reading of Table I's gains (the same draws: paired comparisons)."""
    return [Task(p, spec.configs, u, spec.mass_convention, spec.thresholds) for u in spec.gain_units for p in points]


def _scaled(v, e: float):
    return v * (1.0 + e)


def models_for(task: Task):
    """(true plant, model plant for the feed-forward, model joints, payload) of the point."""
    setup = load_setup(mass_convention=task.mass_convention, gain_unit=task.gain_unit)
    pt = task.point
    e, v = pt.errors, pt.values
    cpr = 2 ** int(v["encoder_bits"])
    plant = setup.plant.with_overrides(
        encoder={"counts_per_rev": cpr},
        joint={"damping_nms_per_deg": _scaled(setup.plant.joint.damping_nms_per_deg, e["damping_nms_per_deg"])})
    model_plant = setup.plant.with_overrides(
        encoder={"counts_per_rev": cpr},
        links={"inertia_kgm2": _scaled(setup.plant.links.inertia_kgm2, e["link_inertia_kgm2"])})
    joints = [dataclasses.replace(jp, counts_per_rev=cpr, ts_s=float(v["sample_period_s"]),
                                  actuation_delay_periods=int(v["actuation_delay_periods"]),
                                  l_per_s=float(v["observer_l_per_s"]),
                                  **{f: _scaled(getattr(jp, f), e[f]) for f in CONTROLLER_FIELDS})
              for jp in setup.joints]
    return setup, plant, model_plant, joints, float(v["payload_kg"])


def classify(m: dict, th: Thresholds) -> str:
    if m["stop"] == STOP_NONFINITE or not math.isfinite(m["rms_deg"]):
        return "unstable"
    if m["stop"] != STOP_OK:
        return "fault"
    if m["rms_deg"] > th.rms_deg:
        return "breakdown"
    if m["saturated_fraction"] > th.saturated_fraction:
        return "saturated"
    return "ok"


def _row_head(task: Task, config: str) -> dict:
    pt = task.point
    row = {"run_id": f"{task.task_id}/{config}", "task_id": task.task_id, "point_id": pt.point_id,
           "gain_unit": task.gain_unit, "block": pt.block, "index": pt.index, "level": pt.level, "config": config}
    row.update({f"err_{p}": pt.errors[p] for p in PARAMETERS})
    row.update(pt.values)
    return row


def _metrics(res, t_final_s: float) -> dict:
    m = res.metrics(t_final_s)
    k = res.n_done
    vs = np.sqrt(np.mean((res.torsion_est_deg[:k] - res.torsion_deg) ** 2, axis=0)) if k else [math.nan] * 2
    out = {"rms_deg_j1": m["rms_deg"][0], "rms_deg_j2": m["rms_deg"][1], "rms_deg": max(m["rms_deg"]),
           "final_deg_j1": m["final_deg"][0], "final_deg_j2": m["final_deg"][1], "final_deg": max(m["final_deg"]),
           "max_deg": max(m["max_deg"]), "vs_rms_err_deg": float(max(vs)),
           "saturated_fraction": float(res.saturated[:k].any(axis=1).mean()) if k else 0.0,
           "stop": res.stop, "stop_joint": res.stop_joint, "periods_run": k}
    return {key: (float(x) if isinstance(x, (float, np.floating)) else x) for key, x in out.items()}


def _rejected(task: Task, message: str) -> list[dict]:
    rows = []
    for c in task.configs:
        row = _row_head(task, c)
        row.update({k: math.nan for k in ("rms_deg_j1", "rms_deg_j2", "rms_deg", "final_deg_j1", "final_deg_j2",
                                          "final_deg", "max_deg", "vs_rms_err_deg", "saturated_fraction")})
        row.update({"stop": 0, "stop_joint": -1, "periods_run": 0, "status": "rejected", "message": message,
                    "wall_s": 0.0})
        rows.append(row)
    return rows


def run_task(task: Task) -> list[dict]:
    """Every configuration on the task's point: one row each (factors, metrics, status)."""
    t0 = time.perf_counter()
    try:
        setup, plant, model_plant, joints, payload = models_for(task)
        robot = paper_robot(plant)
        ff = compute_feedforward(setup.traj, paper_robot(model_plant), joints, joints[0].ts_s)
    except (ConfigError, ValueError) as e:      # a model the plant or the feed-forward refuses
        return _rejected(task, str(e).splitlines()[0])
    ff_s = time.perf_counter() - t0
    rows = []
    t_final = setup.traj.p.t_return_end_s
    for c in task.configs:
        row = _row_head(task, c)
        t1 = time.perf_counter()
        try:
            res = run_batch(c, ff, robot, joints, payload_kg=payload)
        except fw.FirmwareError as e:           # a parameter block the fixed-point core refuses
            rows += [r for r in _rejected(task, str(e).splitlines()[0]) if r["config"] == c]
            continue
        row.update(_metrics(res, t_final))
        row["status"] = classify(row, task.thresholds)
        row["message"] = "" if res.stop in (STOP_OK, STOP_NONFINITE) else fw.error_for(res.stop).args[0]
        row["wall_s"] = time.perf_counter() - t1 + ff_s / len(task.configs)
        rows.append(row)
    return rows
