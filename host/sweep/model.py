"""One design point on a worker: the true plant, the controllers' (wrong) model of it, the
feed-forward from the model, and every configuration through the compiled loop; one row per run.

Where each error goes (model = the robot's nominal values x (1 + e), the plant stays nominal; for
the paper's arm: Table II, varied in its plant.toml, so its rows are what they were before the arm
became one robot among others):
- friction, hysteresis, motor inertia J: the drivers' parameters (the observer, the virtual
  sensor, the friction compensation) and the feed-forward (5)-(8), (27);
- link inertia I: the feed-forward's rigid-body model (1) (every body's rotational inertia);
- damping: no controller models the joint damping D, so its "error" is the plant's D off Table II;
- payload on the last link: the plant only (a mass at its centre of mass, Robot.with_payload);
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
from host.loop.runs import is_paper_robot, load_setup
from host.sweep.design import PARAMETERS, Point
from host.sweep.spec import GROUPS, SweepSpec, Thresholds
from sim_plant.paper_urdf import paper_robot
from sim_plant.params import EncoderParams
from sim_plant.robot import load_robot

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
    robot: str = "paper2link"
    n_joints: int = 2


    @property
    def task_id(self) -> str:
        return f"{self.gain_unit}/{self.point.point_id}"


def tasks_for(spec: SweepSpec, points: list[Point]) -> list[Task]:
    """Every point under every reading of Table I's gains (the same draws: paired comparisons)."""
    n = _n_joints(spec.robot)
    return [Task(p, spec.configs, u, spec.mass_convention, spec.thresholds, spec.robot, n)
            for u in spec.gain_units for p in points]


def _n_joints(robot: str) -> int:
    return load_robot(robot).n_joints      # the paper's arm too: its shipped robot.toml


def _scaled(v, e: float):
    return v * (1.0 + e)


def models_for(task: Task):
    """(setup, the true plant's robot, the model's robot for the feed-forward, the model joints,
    the payload) of the point."""
    paper = is_paper_robot(task.robot)
    setup = load_setup(mass_convention=task.mass_convention if paper else None, gain_unit=task.gain_unit,
                       robot=task.robot)
    pt = task.point
    e, v = pt.errors, pt.values
    cpr = 2 ** int(v["encoder_bits"])
    joints = [dataclasses.replace(jp, counts_per_rev=cpr, ts_s=float(v["sample_period_s"]),
                                  actuation_delay_periods=int(v["actuation_delay_periods"]),
                                  l_per_s=float(v["observer_l_per_s"]),
                                  **{f: _scaled(getattr(jp, f), e[f]) for f in CONTROLLER_FIELDS})
              for jp in setup.joints]
    if setup.plant is None:
        r = setup.robot
        enc = EncoderParams(counts_per_rev=cpr)
        jnt = dataclasses.replace(r.joint, damping_nms_per_deg=_scaled(r.joint.damping_nms_per_deg,
                                                                        e["damping_nms_per_deg"]))
        plant_robot = r.with_drive(joint=jnt, encoder=enc)
        model_robot = r.with_drive(encoder=enc).with_link_inertia(1.0 + e["link_inertia_kgm2"])
        return setup, plant_robot, model_robot, joints, float(v["payload_kg"])
    plant = setup.plant.with_overrides(
        encoder={"counts_per_rev": cpr},
        joint={"damping_nms_per_deg": _scaled(setup.plant.joint.damping_nms_per_deg, e["damping_nms_per_deg"])})
    model_plant = setup.plant.with_overrides(
        encoder={"counts_per_rev": cpr},
        links={"inertia_kgm2": _scaled(setup.plant.links.inertia_kgm2, e["link_inertia_kgm2"])})
    return setup, paper_robot(plant), paper_robot(model_plant), joints, float(v["payload_kg"])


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


def per_joint_keys(n_joints: int) -> list[str]:
    """The row's per-joint columns: rms_deg_j1.., final_deg_j1.. (one per joint of the robot)."""
    return [f"{q}_deg_j{i + 1}" for q in ("rms", "final") for i in range(n_joints)]


def _metrics(res, t_final_s: float) -> dict:
    m = res.metrics(t_final_s)
    k = res.n_done
    n = res.q_rad.shape[1]
    vs = np.sqrt(np.mean((res.torsion_est_deg[:k] - res.torsion_deg) ** 2, axis=0)) if k else [math.nan] * n
    out = {f"rms_deg_j{i + 1}": m["rms_deg"][i] for i in range(n)}
    out.update({f"final_deg_j{i + 1}": m["final_deg"][i] for i in range(n)})
    out.update({"rms_deg": max(m["rms_deg"]), "final_deg": max(m["final_deg"]),
                "max_deg": max(m["max_deg"]), "vs_rms_err_deg": float(max(vs)),
                "saturated_fraction": float(res.saturated[:k].any(axis=1).mean()) if k else 0.0,
                "stop": res.stop, "stop_joint": res.stop_joint, "periods_run": k})
    return {key: (float(x) if isinstance(x, (float, np.floating)) else x) for key, x in out.items()}


def _rejected(task: Task, message: str) -> list[dict]:
    rows = []
    for c in task.configs:
        row = _row_head(task, c)
        row.update({k: math.nan for k in per_joint_keys(task.n_joints) + ["rms_deg", "final_deg", "max_deg",
                                                                             "vs_rms_err_deg", "saturated_fraction"]})
        row.update({"stop": 0, "stop_joint": -1, "periods_run": 0, "status": "rejected", "message": message,
                    "wall_s": 0.0})
        rows.append(row)
    return rows


def run_task(task: Task) -> list[dict]:
    """Every configuration on the task's point: one row each (factors, metrics, status)."""
    t0 = time.perf_counter()
    try:
        setup, robot, model_robot, joints, payload = models_for(task)
        ff = compute_feedforward(setup.traj, model_robot, joints, joints[0].ts_s)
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
