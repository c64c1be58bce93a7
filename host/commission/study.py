"""Commissioning on plants the design never saw (`make commission-study`, issue 24 item 3): Table II
and hidden sets drawn from a seed within the identification's ranges (host.ident.pipeline's
HIDDEN_REL, HIDDEN_ABS), each commissioned from its own identification, for every approach.

Per plant and approach, judged:
- the commissioned gains' link RMS error on the true plant no worse than Table I's gains on the
  same plant with the same (identified) model: both in the compiled fixed-point loop;
- the robustness verdict (host/commission/verify.py) on the plant's identified model;
- where the verdict let the drives be written: the validation's measured error over the bus
  within the predicted band.
An approach the verification refuses is recorded with its reasons (nothing stored), and its
gains are still compared with Table I's in-process."""
from __future__ import annotations

import dataclasses
import json
import time

import numpy as np
from pathlib import Path
from typing import Callable

from host.commission import design as D
from host.commission.report import metrics as record_metrics
from host.commission import verify as V
from host.commission.run import RATED_PAYLOAD_KG, Commissioning, Options
from host.commission.target import SimulatedRobot
from host.control import fw
from host.control.feedforward import FeedForward
from host.errors import CommissionFailed, CommissionRefused
from host.hil.session import nodes_for
from host.ident import pipeline
from host.loop.batch import run_batch
from host.hil.session import quantized_setpoints
from host.loop.closed_loop import run_closed_loop, setpoints_for
from host.loop.runs import StudySetup, feedforward_for, load_setup
from host.study import fixed_vs_float
from sim_plant.paper_urdf import paper_robot
from sim_plant.params import PlantParams

HIDDEN_SEEDS = (2401, 2402, 2403)
Progress = Callable[[str], None]


def plants(seeds=HIDDEN_SEEDS) -> dict[str, tuple[PlantParams, str]]:
    """name -> (the true plant, where it comes from)."""
    t2 = load_setup().plant
    out = {"table2": (t2, "Table II")}
    for s in seeds:
        out[f"hidden{s}"] = (pipeline.hidden_plant(t2, s), f"host.ident.pipeline.hidden_plant(Table II, seed {s})")
    return out


def table1_vs_designed(c: Commissioning, approach: str, true: PlantParams) -> dict:
    """The link RMS (worst joint, deg) on the true plant of Table I's gains and of the blocks the
    commissioning designed for `approach` (c.designed: after the model check, as stored), each
    with the identified model's drivers' model and feed-forward (c.ff: it reads no gain), in the
    compiled loop on the setpoints the bus carries."""
    model, ff = c.model, c.ff
    robot = paper_robot(true)
    out = {}
    t_final = model.traj.p.t_return_end_s
    sp = quantized_setpoints(setpoints_for(approach, ff))
    for label, joints in (("table1", model.joints), ("designed", c.designed)):
        res = run_batch(approach, ff, robot, joints, setpoints=sp)
        out[f"{label}_rms_deg"] = float(max(res.metrics(t_final)["rms_deg"]))
        out[f"{label}_stop"] = int(res.stop)
    out["designed_no_worse"] = out["designed_rms_deg"] <= out["table1_rms_deg"] and out["designed_stop"] == 0
    return out


RANDOM_SETS = 16            # make bench's fixed-against-float sets (host/bench.py)


def sensitivity(seeds=range(RANDOM_SETS), approach: str = "III.DOB") -> dict:
    """Issue 24 item 2's criterion on the commissioned gains: the fixed-point and the float run of
    `approach` with the designed gains (from each set's model, which is its plant), on Table II and
    make bench's random sets (host/study/fixed_vs_float.py), their link errors' largest and RMS
    difference after the first encoder count that differs, against the run's RMS link error."""
    sets = [("table2", load_setup())] + [(f"random{s}", fixed_vs_float.random_setup(s, "rad")) for s in seeds]
    rows = []
    for name, st in sets:
        ff = feedforward_for(st)        # it reads the drivers' model, not their gains: one for both
        for label, setup in (("table1", st), ("designed", _designed(st, approach, ff))):
            a = run_closed_loop(approach, ff, setup.robot, setup.joints)
            b = run_closed_loop(approach, ff, setup.robot, setup.joints, controller_factory=fw.FixedJointController)
            d = np.abs(a.link_error_deg - b.link_error_deg)
            flips = np.flatnonzero(np.any(a.counts != b.counts, axis=1))
            rms = float(max(b.metrics(setup.traj.p.t_return_end_s)["rms_deg"]))
            k = int(flips[0]) if len(flips) else d.shape[0]
            after = d[k:]
            rows.append({"set": name, "gains": label, "rms_deg": rms, "first_count_flip": int(flips[0]) if len(flips) else None,
                         "max_diff_after_flip_deg": float(after.max()) if after.size else 0.0,
                         "rms_diff_after_flip_deg": float(np.sqrt(np.mean(after ** 2))) if after.size else 0.0,
                         "max_ratio": float(after.max()) / rms if after.size else 0.0})
    worst = {g: max(r["max_ratio"] for r in rows if r["gains"] == g) for g in ("table1", "designed")}
    return {"approach": approach, "criterion_max_ratio": 0.1, "worst_max_ratio": worst,
            "holds": {g: w <= 0.1 for g, w in worst.items()}, "rows": rows}


def urdf_robot_check(robot: str = "ur5", approach: str = "III.DOB", draws: int = 32, seed: int = 1,
                     workers: int = 2, progress: Progress = print) -> dict:
    """The design and the verification on a URDF robot's own model (its robot.toml: the
    identification is built for the paper's arm only, so its model is taken as identified, the
    intervals 0 and the +-20 % margin on top): whether the commissioned configuration holds the
    rated payload and +-30 % in every group, and its gains against its control.toml's on the model."""
    setup = load_setup(robot=robot)
    ff = feedforward_for(setup)         # it reads the drivers' model, not their gains: one for both
    designed = _designed(setup, approach, ff)
    t_final = setup.traj.p.t_return_end_s
    joints, notes = V.settle_on_model(approach, ff, setup.robot, designed.joints, t_final)
    rated = RATED_PAYLOAD_KG.get(robot, 0.0)
    feasible, peaks = V.feasible_payload_kg(approach, setup.traj, setup.robot, joints, setup.ts_s, rated)
    progress(f"  {robot}: {'; '.join(notes) or 'the design runs on its model unsaturated'}; rated payload {rated:g} kg, "
             f"feasible on the trajectory {feasible:.2f} kg (peak feed-forward at the rated: "
             f"{', '.join(f'{100 * x:.0f} %' for x in peaks)} of tau_max)")
    pts = V.points({}, feasible, draws, seed, not_identified_rel=0.0, n_joints=setup.n_joints)
    v = V.verify(approach, ff, setup.robot, joints, t_final, pts, workers=workers, progress=progress)
    table1 = run_batch(approach, ff, setup.robot, setup.joints)
    return {"robot": robot, "approach": approach, "rated_payload_kg": rated, "feasible_payload_kg": feasible,
            "peak_share_of_tau_max_at_rated": peaks, "settle_notes": notes,
            "verification": v.as_dict(), "rows": list(v.rows),
            "gains": [{"kp": jp.kp_nm_per_rad, "kd": jp.kd_nms_per_rad, "dob_bw": jp.dob_bw_rad_s, "dob_l": jp.dob_l_per_s}
                      for jp in joints],
            "control_toml_rms_deg": float(max(table1.metrics(t_final)["rms_deg"])), "designed_rms_deg": v.nominal_rms_deg}


def _designed(setup: StudySetup, approach: str, ff: FeedForward) -> StudySetup:
    return dataclasses.replace(setup, joints=D.designed_joints(setup.joints, D.design(setup.robot, setup.joints, ff.q_r),
                                                               approach))


def run_study(out: Path, opts: Options, seeds=HIDDEN_SEEDS, approaches=D.APPROACHES, progress: Progress = print) -> dict:
    t0 = time.perf_counter()
    result: dict = {"approaches": list(approaches), "seeds": list(seeds), "plants": {},
                    "options": {"draws": opts.draws, "seed": opts.seed, "rated_payload_kg": opts.rated_payload_kg}}
    for name, (true, source) in plants(seeds).items():
        progress(f"== {name}: {source}")
        popts = dataclasses.replace(opts, out=out, robot="paper2link", name=name)
        row: dict = {"source": source, "true": true.as_dict(), "approaches": {}}
        nodes = tuple(nodes_for(2))
        with SimulatedRobot(true, nodes, load_setup().joints) as robot:
            c = Commissioning(robot, popts, progress)
            c.check_drives()
            t1 = time.perf_counter()
            c.identify()
            row["identification_s"] = time.perf_counter() - t1
            row["comparison"] = pipeline.comparison(true, c.ident)
            for approach in approaches:
                progress(f"-- {name} {approach}")
                c.rec.steps_s.clear()
                c.rec.validation = {}
                c.rec.stored = {}
                c.rec.refused = []
                a: dict = {}
                try:
                    c.commission(approach)
                except (CommissionRefused, CommissionFailed) as e:
                    a["refused"] = [str(e), *e.reasons]
                    a["failed_after_store"] = isinstance(e, CommissionFailed)
                m = record_metrics(c.rec)
                a["verification"] = {k: v for k, v in m["verification"].items() if k != "rows"}
                a["validation"] = m["validation"]
                a["stored"] = m["stored"]
                a["steps_s"] = m["steps_s"]
                a["gains"] = [{"kp": d.kp_nm_per_rad, "kd": d.kd_nms_per_rad, "wn": d.wn_rad_s, "bound": d.bound}
                              for d in c.rec.design]
                a["vs_table1"] = table1_vs_designed(c, approach, true)
                row["approaches"][approach] = a
                v = a["verification"]
                val = a["validation"]
                progress(f"   {approach}: designed {a['vs_table1']['designed_rms_deg']:.4f} deg vs Table I "
                         f"{a['vs_table1']['table1_rms_deg']:.4f} deg on the true plant; verification "
                         f"{'passed' if v['passed'] else 'FAILED'} ({v['ratio_worst_to_nominal']:.2f}x)"
                         + (f"; validation {val['measured_rms_deg']:.4f} deg in {val['predicted_band_deg'][0]:.4f}-"
                            f"{val['predicted_band_deg'][1]:.4f}: {'within' if val['within_prediction'] else 'OUTSIDE'}"
                            if val else "; not stored, not validated"))
        result["plants"][name] = row
    progress("== fixed against float after the first differing count (III.DOB, Table II and the random sets)")
    t1 = time.perf_counter()
    result["sensitivity"] = sensitivity()
    result["sensitivity"]["wall_s"] = time.perf_counter() - t1
    w = result["sensitivity"]["worst_max_ratio"]
    progress(f"   worst largest difference over the run's RMS: designed {w['designed']:.2f}, Table I {w['table1']:.2f} "
             "(criterion 0.1)")
    progress("== UR5: the design and the verification on its own model")
    t1 = time.perf_counter()
    result["ur5"] = urdf_robot_check("ur5", draws=opts.draws, seed=opts.seed, workers=opts.workers, progress=progress)
    result["ur5"]["wall_s"] = time.perf_counter() - t1
    u = result["ur5"]["verification"]
    progress(f"   UR5 III.DOB: nominal {u['nominal_rms_deg']:.4f} deg (control.toml's gains "
             f"{result['ur5']['control_toml_rms_deg']:.4f}); worst judged {u['ratio_worst_to_nominal']:.2f}x: "
             f"{'passed' if u['passed'] else 'FAILED'}")
    result["wall_s"] = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(result, indent=1, default=float))
    write_report(result, out)
    return result


def write_report(result: dict, out: Path) -> Path:
    L = ["# Commissioning on plants the design never saw", "",
         f"`make commission-study`: Table II and hidden sets of seeds {', '.join(map(str, result['seeds']))}, "
         f"{result['wall_s'] / 60:.1f} min; rated payload {result['options']['rated_payload_kg']:g} kg.", "",
         "| plant | approach | designed RMS deg | Table I RMS deg | no worse | verification | ratio | validation deg | band deg | within |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for name, row in result["plants"].items():
        for approach, a in row["approaches"].items():
            v, val, t = a["verification"], a["validation"], a["vs_table1"]
            band = f"{val['predicted_band_deg'][0]:.4f}-{val['predicted_band_deg'][1]:.4f}" if val else "-"
            L.append(f"| {name} | {approach} | {t['designed_rms_deg']:.4f} | {t['table1_rms_deg']:.4f} | "
                     f"{'yes' if t['designed_no_worse'] else 'NO'} | {'passed' if v['passed'] else 'refused'} | "
                     f"{v['ratio_worst_to_nominal']:.2f}x | {val['measured_rms_deg']:.4f} | {band} | "
                     f"{'yes' if val['within_prediction'] else 'NO'} |" if val else
                     f"| {name} | {approach} | {t['designed_rms_deg']:.4f} | {t['table1_rms_deg']:.4f} | "
                     f"{'yes' if t['designed_no_worse'] else 'NO'} | {'passed' if v['passed'] else 'refused'} | "
                     f"{v['ratio_worst_to_nominal']:.2f}x | - | - | - |")
    sens = result.get("sensitivity")
    if sens:
        L += ["", f"## Fixed against float after the first differing count ({sens['approach']})", "",
              "| set | gains | RMS deg | first flip | largest diff after deg | RMS diff after deg | largest / RMS |",
              "|---|---|---|---|---|---|---|"]
        for r in sens["rows"]:
            L.append(f"| {r['set']} | {r['gains']} | {r['rms_deg']:.4f} | {r['first_count_flip']} | "
                     f"{r['max_diff_after_flip_deg']:.4f} | {r['rms_diff_after_flip_deg']:.4f} | {r['max_ratio']:.2f} |")
        L += ["", f"Worst largest difference over the run's RMS: designed {sens['worst_max_ratio']['designed']:.2f}, "
                  f"Table I {sens['worst_max_ratio']['table1']:.2f} (criterion {sens['criterion_max_ratio']:g})."]
    u = result.get("ur5")
    if u:
        v = u["verification"]
        L += ["", "## UR5: the design and the verification on its own model", "",
              "The identification is built for the paper's arm: UR5's robot.toml is taken as the identified model "
              "(intervals 0, the +-20 % margin on top).", "",
              f"- the model check: {'; '.join(u['settle_notes']) or 'no joint changed'}",
              f"- rated payload {u['rated_payload_kg']:g} kg; feasible on the trajectory {u['feasible_payload_kg']:.2f} kg "
              f"(the feed-forward at the rated payload needs {', '.join(f'{100 * x:.0f} %' for x in u['peak_share_of_tau_max_at_rated'])} "
              "of each joint's tau_max); the verification holds the feasible one",
              f"- nominal link RMS {v['nominal_rms_deg']:.4f} deg (control.toml's gains: {u['control_toml_rms_deg']:.4f} deg); "
              f"worst within the intervals {v['worst_interval_rms_deg']:.4f}, corners {v['worst_corner_rms_deg']:.4f}, "
              f"payload {v['worst_payload_rms_deg']:.4f} deg: {v['ratio_worst_to_nominal']:.2f}x, "
              f"**{'passed' if v['passed'] else 'FAILED'}**"]
        L += [f"  - {r}" for r in v["reasons"]]
    L += ["", "A refused approach stored nothing; its reasons:", ""]
    for name, row in result["plants"].items():
        for approach, a in row["approaches"].items():
            if a.get("refused"):
                L.append(f"- {name} {approach}: " + "; ".join(a["refused"][1:3]))
    path = out / "REPORT.md"
    path.write_text("\n".join(L) + "\n")
    return path
