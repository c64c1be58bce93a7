"""The robustness verification a commissioning runs before it writes anything (README
"Commissioning"): the designed drivers and the feed-forward of the identified model, on plants
around that model, on dask (a LocalCluster of single-threaded worker processes: the same rows on
any number of workers, the draws from the seed alone).

The plants, every one judged against the nominal (the identified model as the plant):
- "interval": each parameter of the true plant drawn uniformly within +-(h + MARGIN_REL) of the
  identified value, h the half-width of its 95 % interval (a parameter the data did not identify:
  NOT_IDENTIFIED_REL), the link inertia within +-MARGIN_REL, a payload drawn in [0, rated], every
  group at once; the predicted worst-case link error is the largest of these;
- "corner": every group at -CORNER_REL or +CORNER_REL at once (2^5 sign patterns of friction, J,
  hysteresis, damping, link inertia), no payload;
- "payload": the identified model with PAYLOAD_STEPS of the rated payload at the last link;
- "stress" (reported, not judged): the corners with the rated payload on top. A stiffness off by
  30 % under the payload's torque leaves a static torsion error that no motor-side sensor can see
  (the link is not measured): the controller cannot be asked to hold that within 2x.
Judged: no fault, no breakdown (BREAKDOWN_DEG), saturated in at most SATURATED_MAX of the periods,
and the worst judged plant within RATIO_MAX x the nominal. The model (the drivers' blocks, the
feed-forward) stays the identified one throughout: the plant is what is wrong, as on a robot."""
from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from distributed import as_completed

from host.control import fw
from host.control.feedforward import FeedForward, compute_feedforward
from host.control.params import JointControlParams
from host.errors import ConfigError
from host.hil.session import quantized_setpoints
from host.loop.batch import STOP_ENC_RANGE, STOP_NONFINITE, STOP_OK, run_batch
from host.loop.closed_loop import setpoints_for
from host.sweep.runner import ProgressLine, dask_client
from sim_plant.paper_urdf import paper_robot
from sim_plant.params import ParameterError, PlantParams
from sim_plant.robot import Robot

MARGIN_REL = 0.20
NOT_IDENTIFIED_REL = 0.30
CORNER_REL = 0.30
PAYLOAD_STEPS = (0.25, 0.5, 0.75, 1.0)
JUDGED = ("nominal", "interval", "band", "corner", "payload")
FEASIBLE_TORQUE_SHARE = 0.9   # the feed-forward may take this share of tau_max; the rest is the loop's
DOB_STEP_DOWN = (2.0, 3.0, 4.0)   # w_c = w_n / these, the candidates (settle_on_model)
STEP_DOWN_WORSE = 1.1             # a faster candidate within 10 % of the best RMS on the model is kept
RATIO_MAX = 2.0
BREAKDOWN_DEG = 0.5
SATURATED_MAX = 0.05
# the groups, by plant.toml section and field (the link inertia: [links])
GROUPS: dict[str, tuple[tuple[str, str], ...]] = {
    "friction": (("motor", "coulomb_nm"), ("motor", "stribeck_nm"), ("motor", "viscous_nms_per_rad"),
                 ("motor", "stribeck_vel_s_per_rad"), ("motor", "stribeck_shape")),
    "inertia": (("motor", "inertia_kgm2"),),
    "hysteresis": (("joint", "k1_nm_per_deg"), ("joint", "k3_nm_per_deg3"), ("joint", "weight"),
                   ("joint", "psi"), ("joint", "xi"), ("joint", "eta")),
    "damping": (("joint", "damping_nms_per_deg"),),
    "link_inertia": (("links", "inertia_kgm2"),),
}
# drawn with one error: psi and xi lie along one valley of the identification's cost (only the
# loop's size x_sat = (psi + xi)^(-1/eta) is identified), so they move together
TOGETHER = {"xi": "psi"}
WEIGHT_RANGE = (0.05, 0.95)   # a drawn w is kept inside (0, 1): a w of 1.1 is no plant
Progress = Callable[[str], None]


@dataclass(frozen=True)
class PlantPoint:
    """One plant around the model: relative errors by (section, field), a payload."""
    name: str
    kind: str                  # "nominal", "interval", "band", "corner", "payload", "stress"
    # (section, field, e): true = model x (1 + e); e one number for every joint, or one per joint
    errors: tuple[tuple[str, str, float | tuple[float, ...]], ...]
    payload_kg: float


def _factor(e: float | tuple[float, ...]) -> np.ndarray:
    return 1.0 + np.asarray(e, dtype=np.float64)


def plant_of(model: PlantParams, p: PlantPoint) -> PlantParams:
    sections: dict[str, dict] = {}
    for sec, name, e in p.errors:
        v = getattr(getattr(model, sec), name)
        if sec == "links":             # one number for the arm's links
            sections.setdefault(sec, {})[name] = float(v) * float(np.mean(_factor(e)))
        else:
            sections.setdefault(sec, {})[name] = (np.asarray(v, dtype=np.float64) * _factor(e)).tolist()
    if "joint" in sections and "weight" in sections["joint"]:
        sections["joint"]["weight"] = np.clip(sections["joint"]["weight"], *WEIGHT_RANGE).tolist()
    return model.with_overrides(**sections)


def robot_of(model: PlantParams | Robot, p: PlantPoint) -> Robot:
    """The point's plant as the robot the loop steps: the paper's arm from its plant.toml, or a
    URDF robot (UR5) with its drive's fields and its bodies' inertia scaled alike."""
    if isinstance(model, PlantParams):
        return paper_robot(plant_of(model, p))
    fields: dict[str, dict] = {"motor": {}, "joint": {}}
    link = 0.0
    for sec, name, e in p.errors:
        if sec == "links":
            link = float(np.mean(_factor(e))) - 1.0
        else:
            fields[sec][name] = np.asarray(getattr(getattr(model, sec), name), dtype=np.float64) * _factor(e)
    if "weight" in fields["joint"]:
        fields["joint"]["weight"] = np.clip(fields["joint"]["weight"], *WEIGHT_RANGE)
    r = model.with_drive(motor=dataclasses.replace(model.motor, **fields["motor"]),
                         joint=dataclasses.replace(model.joint, **fields["joint"]))
    return r.with_link_inertia(1.0 + link) if link else r


def points(halfwidth_rel: dict[str, float], rated_payload_kg: float, n_interval: int, seed: int,
           not_identified_rel: float = NOT_IDENTIFIED_REL, n_joints: int = 2) -> list[PlantPoint]:
    """The nominal plant (= the model); n_interval draws within the intervals and MARGIN_REL, each
    joint on its own, with a payload up to the rated one, and each again without it ("band": the
    validation runs without a payload); the corners, the payload steps and the stress cases.
    halfwidth_rel: field -> the 95 % half-width of its identification (the worst joint's); a field
    not in it: not_identified_rel."""
    out = [PlantPoint("nominal", "nominal", (), 0.0)]
    rng = np.random.default_rng(seed)
    fields = [f for g in GROUPS.values() for f in g]
    for i in range(n_interval):
        drawn: dict[str, tuple[float, ...]] = {}
        errs = []
        for sec, name in fields:
            h = MARGIN_REL + (0.0 if sec == "links" else halfwidth_rel.get(name, not_identified_rel))
            if name in TOGETHER and sec != "links":
                h = max(h, MARGIN_REL + halfwidth_rel.get(TOGETHER[name], not_identified_rel))
            e = tuple(float(x) for x in rng.uniform(-h, h, 1 if sec == "links" else n_joints))
            if name in TOGETHER and sec != "links":
                e = drawn[TOGETHER[name]]
            drawn[name] = e
            errs.append((sec, name, e[0] if sec == "links" else e))
        payload = float(rng.uniform(0.0, rated_payload_kg))
        out.append(PlantPoint(f"interval{i:02d}", "interval", tuple(errs), payload))
        out.append(PlantPoint(f"band{i:02d}", "band", tuple(errs), 0.0))
    for signs in itertools.product((-1.0, 1.0), repeat=len(GROUPS)):
        errs = tuple((sec, name, s * CORNER_REL) for s, g in zip(signs, GROUPS.values()) for sec, name in g)
        tag = "".join("+" if s > 0 else "-" for s in signs)
        out.append(PlantPoint(f"corner{tag}", "corner", errs, 0.0))
        if rated_payload_kg > 0:
            out.append(PlantPoint(f"stress{tag}@{rated_payload_kg:g}kg", "stress", errs, rated_payload_kg))
    out += [PlantPoint(f"payload{f * rated_payload_kg:g}kg", "payload", (), f * rated_payload_kg)
            for f in PAYLOAD_STEPS if rated_payload_kg > 0]
    return out


def run_point(config: str, ff: FeedForward, model: PlantParams | Robot, joints: list[JointControlParams],
              t_final_s: float, p: PlantPoint) -> dict:
    """One run: the designed drivers on the point's plant; the row (RMS link error of the worst
    joint, deg; status)."""
    t0 = time.perf_counter()
    row = {"name": p.name, "kind": p.kind, "payload_kg": p.payload_kg,
           "errors": {f"{sec}.{name}": e for sec, name, e in p.errors}}
    try:
        # the setpoints at the wire's resolution, as the drives get them on the bus
        res = run_batch(config, ff, robot_of(model, p), joints, payload_kg=p.payload_kg,
                        setpoints=quantized_setpoints(setpoints_for(config, ff)))
    except (ConfigError, ParameterError, fw.FirmwareError) as e:
        return row | {"rms_deg": math.nan, "status": "rejected", "message": str(e).splitlines()[0], "wall_s": 0.0}
    m = res.metrics(t_final_s)
    k = res.n_done
    sat = float(res.saturated[:k].any(axis=1).mean()) if k else 0.0
    rms = float(max(m["rms_deg"]))
    status = ("unstable" if res.stop == STOP_NONFINITE or not math.isfinite(rms) else
              "encoder range" if res.stop == STOP_ENC_RANGE else "fault" if res.stop != STOP_OK
              else "breakdown" if rms > BREAKDOWN_DEG else "saturated" if sat > SATURATED_MAX else "ok")
    message = ("" if res.stop == STOP_OK else "the plant's state went non-finite" if res.stop == STOP_NONFINITE
               else "an encoder count beyond the firmware's range" if res.stop == STOP_ENC_RANGE
               else fw.error_for(res.stop).args[0])
    return row | {"rms_deg": rms, "rms_deg_per_joint": [float(v) for v in m["rms_deg"]], "saturated_fraction": sat,
                  "status": status, "message": message,
                  "wall_s": time.perf_counter() - t0}


def feasible_payload_kg(approach: str, traj, model: Robot, joints: list[JointControlParams], ts_s: float,
                        up_to_kg: float, share: float = FEASIBLE_TORQUE_SHARE) -> tuple[float, list[float]]:
    """The largest payload (kg, to 0.05 kg, at most up_to_kg) whose feed-forward of `approach` on
    the model, the payload known, stays within `share` of every joint's tau_max along the
    trajectory: beyond it no controller follows the trajectory within the drives' torque. Also the
    largest |u_ff| / tau_max per joint at up_to_kg."""
    lim = np.array([jp.tau_max_nm for jp in joints])

    def peak(m: float) -> np.ndarray:
        ff = compute_feedforward(traj, model.with_payload(m), joints, ts_s)
        u = ff.u_r_nm if approach == "I.full" else ff.u_tilde_r_nm
        return np.abs(u).max(axis=0) / lim

    at_rated = peak(up_to_kg)
    if up_to_kg <= 0 or at_rated.max() <= share:
        return up_to_kg, at_rated.tolist()
    lo, hi = 0.0, up_to_kg
    while hi - lo > 0.05:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if peak(mid).max() <= share else (lo, mid)
    return lo, at_rated.tolist()


def settle_on_model(approach: str, ff: FeedForward, model: PlantParams | Robot, joints: list[JointControlParams],
                    t_final_s: float, steps: tuple[float, ...] = DOB_STEP_DOWN) -> tuple[list[JointControlParams], list[str]]:
    """III.DOB on the identified model as the plant, w_c = w_n / s for each s of `steps` (the
    design's w_n / 2 first): each joint keeps the fastest w_c whose run on the model neither
    saturates (more than SATURATED_MAX of the periods) nor has a link RMS error beyond STEP_DOWN_WORSE
    x the best of the candidates for that joint. The model only: what a designer checks on the
    model before the robustness study. Returns the blocks and a line per joint changed."""
    if approach != "III.DOB":
        return joints, []
    robot = robot_of(model, PlantPoint("nominal", "nominal", (), 0.0))
    wn = [jp.dob_bw_rad_s * steps[0] for jp in joints]
    cand = []
    for s_ in steps:
        js = [dataclasses.replace(jp, dob_bw_rad_s=math.floor(w / s_ * 1e6) / 1e6) for jp, w in zip(joints, wn)]
        res = run_batch(approach, ff, robot, js)
        k = res.n_done
        rms = res.metrics(t_final_s)["rms_deg"] if res.stop == STOP_OK else [math.inf] * len(js)
        sat = res.saturated[:k].mean(axis=0) if k else np.ones(len(js))
        cand.append((s_, js, [float(x) for x in rms], sat))
    out, notes = list(joints), []
    for j in range(len(joints)):
        best = min(c[2][j] for c in cand)
        pick = next((c for c in cand if c[3][j] <= SATURATED_MAX and c[2][j] <= STEP_DOWN_WORSE * best), cand[-1])
        out[j] = pick[1][j]
        if pick is not cand[0]:
            first = cand[0]
            notes.append(f"joint {j + 1}: on the model w_c = w_n / {first[0]:g} gives a link RMS of {first[2][j]:.4f} deg, "
                         f"saturated {100 * first[3][j]:.1f} % of the periods; w_c = w_n / {pick[0]:g} = "
                         f"{out[j].dob_bw_rad_s:.4g} rad/s gives {pick[2][j]:.4f} deg")
    return out, notes


@dataclass(frozen=True)
class Verdict:
    passed: bool
    nominal_rms_deg: float
    worst_interval_rms_deg: float       # the predicted worst case
    worst_corner_rms_deg: float
    worst_payload_rms_deg: float
    worst_stress_rms_deg: float         # reported, not judged
    ratio: float                        # the worst judged plant over the nominal
    reasons: tuple[str, ...]
    rows: tuple[dict, ...]
    wall_s: float
    workers: int

    @property
    def band_deg(self) -> tuple[float, float]:
        """The predicted range of the link RMS error on a plant within the intervals, without a
        payload (as the validation runs)."""
        vals = [r["rms_deg"] for r in self.rows if r["kind"] in ("nominal", "band")]
        return (min(vals), max(vals))

    def as_dict(self) -> dict:
        return {"passed": self.passed, "nominal_rms_deg": self.nominal_rms_deg,
                "worst_interval_rms_deg": self.worst_interval_rms_deg, "worst_corner_rms_deg": self.worst_corner_rms_deg,
                "worst_payload_rms_deg": self.worst_payload_rms_deg, "worst_stress_rms_deg": self.worst_stress_rms_deg,
                "ratio_stress_to_nominal": self.worst_stress_rms_deg / self.nominal_rms_deg if self.nominal_rms_deg > 0 else None,
                "ratio_worst_to_nominal": self.ratio, "band_deg": list(self.band_deg), "reasons": list(self.reasons),
                "runs": len(self.rows), "wall_s": self.wall_s, "workers": self.workers,
                "criteria": {"ratio_max": RATIO_MAX, "breakdown_deg": BREAKDOWN_DEG,
                             "saturated_fraction_max": SATURATED_MAX, "margin_rel": MARGIN_REL,
                             "corner_rel": CORNER_REL, "not_identified_rel": NOT_IDENTIFIED_REL}}


def _worst(rows: list[dict], kind: str, default: float) -> float:
    vals = [r["rms_deg"] for r in rows if r["kind"] == kind]
    if not vals:
        return default
    return max(v if math.isfinite(v) else math.inf for v in vals)


def verdict_of(rows: list[dict], wall_s: float, workers: int) -> Verdict:
    nominal = next((r["rms_deg"] for r in rows if r["kind"] == "nominal"), math.nan)
    judged = [r for r in rows if r["kind"] in JUDGED]
    bad = [r for r in judged if r["status"] != "ok"]
    worst = max(judged, key=lambda r: r["rms_deg"] if math.isfinite(r["rms_deg"]) else math.inf)
    w = worst["rms_deg"] if math.isfinite(worst["rms_deg"]) else math.inf
    ratio = w / nominal if nominal > 0 and math.isfinite(nominal) else math.inf
    reasons = []
    for r in bad[:5]:
        reasons.append(f"{r['name']} (payload {r['payload_kg']:.2f} kg): {r['status']}"
                       + (f", RMS {r['rms_deg']:.4f} deg" if math.isfinite(r["rms_deg"]) else "")
                       + (f", {r['message']}" if r.get("message") else ""))
    if len(bad) > 5:
        reasons.append(f"and {len(bad) - 5} more of {len(judged)} plants")
    if not math.isfinite(ratio) or ratio > RATIO_MAX:
        reasons.append(f"the worst plant ({worst['name']}, payload {worst['payload_kg']:.2f} kg) gives "
                       f"{w:.4f} deg, {ratio:.2f}x the nominal {nominal:.4f} deg (at most {RATIO_MAX:g}x)")
    return Verdict(passed=not reasons, nominal_rms_deg=nominal, worst_interval_rms_deg=_worst(rows, "interval", nominal),
                   worst_corner_rms_deg=_worst(rows, "corner", nominal), worst_payload_rms_deg=_worst(rows, "payload", nominal),
                   worst_stress_rms_deg=_worst(rows, "stress", math.nan), ratio=ratio, reasons=tuple(reasons),
                   rows=tuple(rows), wall_s=wall_s, workers=workers)


def verify(config: str, ff: FeedForward, model: PlantParams | Robot, joints: list[JointControlParams], t_final_s: float,
           pts: list[PlantPoint], workers: int = 2, progress: Progress = print) -> Verdict:
    """Every point on dask; rows in the points' order whatever the workers."""
    t0 = time.perf_counter()
    line = ProgressLine(len(pts), f"verification ({config})")
    with dask_client(None, workers, silence=logging.CRITICAL) as client:   # see dask_client
        ff_f, model_f, joints_f = client.scatter([ff, model, joints], broadcast=True)
        futs = [client.submit(run_point, config, ff_f, model_f, joints_f, t_final_s, p, pure=False) for p in pts]
        done = 0
        rows: list[dict | None] = [None] * len(pts)
        index = {f.key: i for i, f in enumerate(futs)}
        for f in as_completed(futs):
            rows[index[f.key]] = f.result()
            done += 1
            line.update(done)
        line.update(done, force=True)
    progress(f"  {len(pts)} plants in {time.perf_counter() - t0:.1f} s on {workers} workers")
    return verdict_of([r for r in rows if r is not None], time.perf_counter() - t0, workers)
