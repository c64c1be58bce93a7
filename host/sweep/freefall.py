"""The plant-only study: the free fall of Fig. 5 over the mass convention and the initial pose,
against the paper's "final equilibrium after about 900 s" and "creep of about 1 deg (joint 1)
and 9 deg (joint 2)". One task per (convention, pose), a row of metrics each."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from host.loop.runs import free_fall_metrics
from sim_plant.paper_urdf import paper_robot
from sim_plant.params import load_plant_params
from sim_plant.plant import free_fall

PAPER_SETTLE_S = 900.0
PAPER_CREEP_DEG = (1.0, 9.0)
FACTOR = 2.0          # within a factor 2 of the paper's figure counts as reproduced (as out/paper/REPORT.md)
RECORD_DT_S = 0.01


@dataclass(frozen=True)
class FreeFallTask:
    mass_convention: str
    pose_deg: tuple[float, float]
    t_end_s: float

    @property
    def fall_id(self) -> str:
        return f"{self.mass_convention}/{self.pose_deg[0]:+.1f},{self.pose_deg[1]:+.1f}"


def _near(x: float, target: float) -> bool:
    return target / FACTOR <= x <= target * FACTOR


def run_free_fall_task(task: FreeFallTask) -> list[dict]:
    plant = load_plant_params().with_overrides(links={"mass_convention": task.mass_convention})
    res = free_fall(paper_robot(plant), t_end_s=task.t_end_s, record_dt_s=RECORD_DT_S, theta0_rad=np.radians(task.pose_deg))
    m = free_fall_metrics(res, plant.encoder.counts_per_rev)
    creep = m["creep_after_5s_deg"]
    settled = m["settle_time_s"] < task.t_end_s - 1.0
    return [{"fall_id": task.fall_id, "mass_convention": task.mass_convention, "q1_0_deg": task.pose_deg[0],
             "q2_0_deg": task.pose_deg[1], "t_end_s": task.t_end_s, "settle_time_s": m["settle_time_s"],
             "settled": settled, "creep_deg_j1": creep[0], "creep_deg_j2": creep[1],
             "final_torsion_deg_j1": m["final_torsion_deg"][0], "final_torsion_deg_j2": m["final_torsion_deg"][1],
             "final_theta_deg_j1": m["final_theta_deg"][0], "final_theta_deg_j2": m["final_theta_deg"][1],
             "settle_like_paper": bool(settled and _near(m["settle_time_s"], PAPER_SETTLE_S)),
             "creep_like_paper": bool(all(_near(c, p) for c, p in zip(creep, PAPER_CREEP_DEG)
                                          if math.isfinite(c))),
             "wall_s": res.wall_s}]
