"""From a log and its description to parameter files; the hidden-set draws and the closed-loop
check of what was identified.

Which estimate goes into the files: friction and J from the "decoupled" segment; the torsion
parameters from the clamped segment with the finest encoder (the calibration encoder when the
log has one). A parameter counts as identified by a sensor set when its 95 % interval from the
fit's Jacobian is within +-IDENTIFIABLE_REL of the estimate: wider means the data did not fix it
(host/ident/fit.py says why the interval is a lower bound)."""
from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import multiprocessing
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from host.control.fw import FixedJointController
from host.errors import IdentificationError
from host.ident import fit
from host.ident.description import Description, ExperimentSegment, load_description
from host.ident.experiments import CALIBRATION_COUNTS_PER_REV, default_plan
from host.ident.logdata import (JointSamples, LogFrames, check_segments, load_dbc, read_frames, read_log,
                                segment_samples)
from host.ident.runner import run_in_memory
from host.loop.closed_loop import MAIN_CONFIGS
from host.loop.runs import StudySetup, feedforward_for, load_setup, paper_setup, run_configs
from sim_plant.params import PlantParams

IDENTIFIABLE_REL = 0.05
# What each experiment identifies, by design, at the stated noise (experiments.py): the claim
# the validation checks within 5 %. The fit's own intervals and correlations are reported beside
# it as the evidence: on the 14-bit clamped link K1, K3, w and the hysteresis shape correlate at
# |r| > 0.99 (the loop spans half a count), and nothing of the torsion is claimed from it; with the
# 24-bit calibration encoder K1, K3, w, D and the loop's size x_sat = (psi + xi)^(-1/eta) are
# fixed, while psi, xi and eta separately are not (|r| > 0.99 between them, errors of tens of per
# cent at an x_sat within 1 %: REPORT.md).
IDENTIFIED_BY = {
    "decoupled": fit.FRICTION,
    "clamped@14bit": (),
    "clamped@24bit": ("k1_nm_per_deg", "k3_nm_per_deg3", "weight", "damping_nms_per_deg", "x_sat_deg (derived)"),
}


def identified_by(kind: str, counts_per_rev: int) -> tuple[str, ...]:
    if kind == "decoupled":
        return IDENTIFIED_BY["decoupled"]
    return IDENTIFIED_BY["clamped@24bit" if counts_per_rev >= CALIBRATION_COUNTS_PER_REV else "clamped@14bit"]
Progress = Callable[[str], None]
# hidden parameter sets: relative ranges around Table II (x (1 + U(-r, r))) or absolute ranges
HIDDEN_REL = {"inertia_kgm2": 0.3, "coulomb_nm": 0.3, "stribeck_nm": 0.3, "stribeck_vel_s_per_rad": 0.3,
              "viscous_nms_per_rad": 0.3, "k1_nm_per_deg": 0.3, "k3_nm_per_deg3": 0.3,
              "damping_nms_per_deg": 0.3}
HIDDEN_ABS = {"stribeck_shape": (-2.6, -1.4), "weight": (0.3, 0.5), "psi": (200.0, 400.0), "xi": (400.0, 650.0),
              "eta": (1.3, 1.7)}


@dataclass
class JointFits:
    joint: int
    friction: fit.FitResult
    torsion: dict[str, fit.FitResult]      # clamped segment name -> fit
    counts_per_rev: dict[str, int]         # segment name -> encoder
    wall_s: float

    @property
    def torsion_source(self) -> str:
        return max(self.torsion, key=lambda s: self.counts_per_rev[s])


def _fit_joint(base: PlantParams, joint: int, ts_s: float, friction_seg: tuple[str, int, JointSamples],
               clamped: list[tuple[str, int, JointSamples]]) -> JointFits:
    t0 = time.perf_counter()
    name, cpr, s = friction_seg
    try:
        fr = fit.fit_friction(base, joint, s.counts, s.u_applied_nm, ts_s, cpr)
    except IdentificationError as e:
        raise IdentificationError(f"{name}: joint {joint}: {e}") from None
    tor = {}
    finest = max(c for _, c, _ in clamped)
    for cname, ccpr, cs in clamped:
        # a coarser encoder's fit only shows what it cannot resolve: a few iterations do that
        tor[cname] = fit.fit_torsion(base, joint, fr.value, cs.counts, cs.u_applied_nm, ts_s, ccpr,
                                     max_nfev=80 if ccpr == finest else 20)
    cprs = {name: cpr, **{c: p for c, p, _ in clamped}}
    return JointFits(joint=joint, friction=fr, torsion=tor, counts_per_rev=cprs, wall_s=time.perf_counter() - t0)


@dataclass
class Identification:
    desc: Description
    fits: dict[int, JointFits]
    samples: dict[str, dict[int, JointSamples]]
    wall_s: float
    log: LogFrames | None = None       # what was read of the log, and what was dropped


def needed_segments(desc: Description) -> dict[int, tuple[ExperimentSegment, list[ExperimentSegment]]]:
    """Per joint its decoupled segment and its clamped ones, refused (naming what is missing)
    before the log is read: without a clamped segment with the calibration encoder the torsion
    would come from the 14-bit one, which identifies none of it (IDENTIFIED_BY), and the values
    it gave would be stopped, if at all, only by a range check after the fit."""
    out = {}
    has = ", ".join(f"{s.name!r} ({s.kind}, {s.counts_per_rev} counts/rev)" for s in desc.experiments)
    for j in range(len(desc.joints)):
        dec = [s for s in desc.experiments if s.kind == "decoupled" and j in s.joints]
        cla = [s for s in desc.experiments if s.kind == "clamped" and j in s.joints]
        if not dec or not cla:
            raise IdentificationError(f"joint {j}: the description needs a 'decoupled' and a 'clamped' "
                                      f"experiment of this joint (has {has})")
        if not any(c.counts_per_rev >= CALIBRATION_COUNTS_PER_REV for c in cla):
            raise IdentificationError(
                f"joint {j}: no clamped experiment with a calibration encoder of 2^24 counts/rev or finer "
                f"(has {has}): the torsion (K1, K3, w, D, x_sat) is identified by that one only, a 14-bit "
                "encoder identifies none of it (README \"Identification\")")
        out[j] = (dec[0], cla)
    return out


def identify(desc: Description, prior: PlantParams, workers: int = 2, progress: Progress = print,
             start_method: str = "fork") -> Identification:
    """Every joint's two stages on the log's segments (joints in parallel processes, started by
    `start_method`: "forkserver" from a process that runs other threads), after the description,
    the DBC and the log were checked (host/ident/logdata.py): nothing is fitted from a log that
    lacks a segment, or a sample of one."""
    t0 = time.perf_counter()
    segments = needed_segments(desc)
    db = load_dbc(desc)
    log = read_log(desc, db)
    progress(f"  {desc.log.name}: {log.summary()}")
    check_segments(desc, log)
    samples = {seg.name: segment_samples(desc, seg, log.frames, db, log.dropped) for seg in desc.experiments}
    ts = desc.sample_period_s
    jobs = {j: ((dec.name, dec.counts_per_rev, samples[dec.name][j]),
                [(c.name, c.counts_per_rev, samples[c.name][j]) for c in cla])
            for j, (dec, cla) in segments.items()}
    fits: dict[int, JointFits] = {}
    if workers > 1 and len(jobs) > 1:
        ctx = multiprocessing.get_context(start_method)
        with cf.ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx) as ex:
            futs = {ex.submit(_fit_joint, prior, j, ts, *a): j for j, a in jobs.items()}
            for f in cf.as_completed(futs):
                fits[futs[f]] = f.result()
                progress(f"  fitted joint {futs[f]} in {fits[futs[f]].wall_s:.1f} s")
    else:
        for j, a in jobs.items():
            fits[j] = _fit_joint(prior, j, ts, *a)
            progress(f"  fitted joint {j} in {fits[j].wall_s:.1f} s")
    return Identification(desc=desc, fits=dict(sorted(fits.items())), samples=samples,
                          wall_s=time.perf_counter() - t0, log=log)


@dataclass(frozen=True)
class NotIdentified:
    """A parameter this log does not fix, the value the parameter files have instead, and why."""
    joint: int
    name: str
    segment: str | None        # the segment it was fitted on (None: not fitted at all)
    fitted: float | None
    used: float
    source: str                # "prior" or "fit"
    why: str

    def text(self) -> str:
        fitted = "" if self.fitted is None else f" (fitted {self.fitted:.6g} on {self.segment!r})"
        return f"joint {self.joint} {self.name}: not identified{fitted}: {self.why}; plant.toml has the {self.source}'s " \
               f"{self.used:.6g}"


# the hysteresis shape: psi, xi and eta lie along one valley of the cost (IDENTIFIED_BY), only
# the loop's size x_sat = (psi + xi)^(-1/eta) is claimed; the three go together or not at all
SHAPE = ("psi", "xi", "eta")
X_SAT = "x_sat_deg (derived)"
# parameters one curve is made of: one of them not identified, all of them take the prior's, or
# the mix is a curve neither the data nor the prior has (K1 and K3 are fitted as w K1 and w K3: a
# prior's w beside a fitted K1 changes the stiffness the data fixed; the Stribeck curve of eq. 3)
TOGETHER = (("k1_nm_per_deg", "k3_nm_per_deg3", "weight"),
            ("coulomb_nm", "stribeck_nm", "stribeck_vel_s_per_rad", "stribeck_shape", "viscous_nms_per_rad"))
AT_BOUND_REL = 1e-3


def _off_bounds(name: str, v: float) -> str | None:
    """Why `v` is no estimate: at or beyond the range the fit allows (fit.BOUNDS), where the
    data drove it (K1 and K3 are fitted as w K1 and w K3 and can leave their range)."""
    lo, hi = fit.BOUNDS[name]
    if v <= lo + AT_BOUND_REL * abs(lo) or v >= hi - AT_BOUND_REL * abs(hi):
        return f"the fit ended at {v:.6g}, on or beyond its bound [{lo:g}, {hi:g}]"
    return None


def _stage_not_identified(prior: PlantParams, joint: int, seg: ExperimentSegment, res: fit.FitResult
                          ) -> list[NotIdentified]:
    claim = identified_by(seg.kind, seg.counts_per_rev)
    rows = []
    shape_off = [w for n in SHAPE if n in res.names and (w := _off_bounds(n, res.value[n]))]
    if X_SAT in claim and all(n in res.names for n in SHAPE) and not shape_off:
        hw = fit.x_sat_rel_halfwidth(res)
        if hw > IDENTIFIABLE_REL:
            shape_off = [f"the loop's size x_sat = (psi + xi)^(-1/eta) has a 95 % interval of +-{100 * hw:.3g} %, "
                         f"wider than +-{100 * IDENTIFIABLE_REL:.0f} %: the data does not fix it"]
    for name in res.names:
        v, hw = res.value[name], res.rel_halfwidth[name]
        prior_v = float(getattr(getattr(prior, fit.SECTION[name]), name)[joint])
        if name in claim:
            why = _off_bounds(name, v) or (f"its 95 % interval is +-{100 * hw:.3g} % of the estimate, wider than "
                                           f"+-{100 * IDENTIFIABLE_REL:.0f} %" if hw > IDENTIFIABLE_REL else None)
            if why:
                rows.append(NotIdentified(joint, name, seg.name, v, prior_v, "prior", why + ": the data does not fix it"))
        elif name in SHAPE and shape_off:
            rows.append(NotIdentified(joint, name, seg.name, v, prior_v, "prior",
                                      f"{shape_off[0]} (psi, xi, eta go together: the loop's size)"))
        elif name in SHAPE:
            rows.append(NotIdentified(joint, name, seg.name, v, v, "fit",
                                      "psi, xi, eta separately are not identified by design (one valley of the cost); "
                                      "the fit's three, which give the identified loop size x_sat"))
    to_prior = {r.name for r in rows if r.source == "prior"}
    for group in TOGETHER:
        first = next((n for n in group if n in to_prior), None)
        if first is None:
            continue
        for name in group:
            if name in res.names and name not in to_prior:
                prior_v = float(getattr(getattr(prior, fit.SECTION[name]), name)[joint])
                rows.append(NotIdentified(joint, name, seg.name, res.value[name], prior_v, "prior",
                                          f"fitted with {first}, which the data does not fix ({', '.join(group)} "
                                          f"make one curve: the prior's, not a mix)"))
    return rows


def not_identified(prior: PlantParams, ident: Identification) -> list[NotIdentified]:
    """Every parameter of the parameter files that this log does not identify: a parameter the
    experiment identifies by design (IDENTIFIED_BY) whose fit ended on a bound or whose 95 %
    interval is wider than +-IDENTIFIABLE_REL gets the prior's value (the fit's would be whatever
    the optimizer stopped at; the interval is a lower bound: fit.py); the hysteresis shape the
    fit's (it fixes x_sat) unless one of the three is on a bound; gamma is never fitted."""
    rows = []
    segs = {s.name: s for s in ident.desc.experiments}
    for j, jf in ident.fits.items():
        dec = next(s for s in ident.desc.experiments if s.kind == "decoupled" and j in s.joints)
        rows += _stage_not_identified(prior, j, dec, jf.friction)
        rows += _stage_not_identified(prior, j, segs[jf.torsion_source], jf.torsion[jf.torsion_source])
        rows.append(NotIdentified(j, "sigmoid_gamma_s_per_rad", None, None,
                                  float(prior.motor.sigmoid_gamma_s_per_rad[j]), "prior",
                                  "not in the fit (the sign function's smoothing of eq. 3)"))
    return rows


def identified_plant(prior: PlantParams, ident: Identification) -> PlantParams:
    """The prior with every fitted field of every joint replaced (friction from the decoupled
    segment, torsion from the finest clamped one), except what this log does not identify
    (not_identified: the prior's); the encoder is the drive's (the decoupled segment's), the one
    the driver runs with."""
    p = prior
    instead = {(r.joint, r.name): r.used for r in not_identified(prior, ident)}
    for j, jf in ident.fits.items():
        values = {**jf.friction.value, **jf.torsion[jf.torsion_source].value}
        p = fit.with_joint_values(p, j, {n: instead.get((j, n), v) for n, v in values.items()})
    cpr = next(s.counts_per_rev for s in ident.desc.experiments if s.kind == "decoupled")
    return p.with_overrides(encoder={"counts_per_rev": cpr})


# --- parameter files -------------------------------------------------------------------------

def write_identified_plant(path: Path, prior: PlantParams, ident: Identification, header: str
                           ) -> tuple[PlantParams, list[NotIdentified]]:
    """plant.toml of the identified plant at `path`, its header followed by a line per parameter
    that has the prior's value (not_identified); returns the plant and every NotIdentified."""
    ip = identified_plant(prior, ident)
    missing = not_identified(prior, ident)
    path.write_text(plant_toml_text(ip, header + "".join(f"{r.text()}\n" for r in missing if r.source == "prior")))
    return ip, missing


_UNITS = {"inertia_kgm2": "J, kg m^2", "coulomb_nm": "Fc, Nm", "stribeck_nm": "Fs, Nm",
          "viscous_nms_per_rad": "B, Nm s/rad", "stribeck_vel_s_per_rad": "V, s/rad (as printed, eq. 3)",
          "stribeck_shape": "mu, unitless", "sigmoid_gamma_s_per_rad": "gamma, s/rad (not identified: the prior's)",
          "damping_nms_per_deg": "D, Nm s/deg", "k1_nm_per_deg": "K1, Nm/deg", "k3_nm_per_deg3": "K3, Nm/deg^3",
          "weight": "w, unitless", "psi": "psi, unitless", "xi": "xi, unitless", "eta": "eta, unitless"}


def plant_toml_text(p: PlantParams, header: str) -> str:
    """A plant TOML in sim_plant/robots/paper2link/plant.toml's format (every key with its unit)."""
    lk = p.links
    lines = [f"# {ln}" for ln in header.splitlines()] + [
        "", "[links]                        # not identified: the prior's",
        f"mass_kg = {lk.mass_kg!r}", f"length_m = {lk.length_m!r}", f"com_ratio = {lk.com_ratio!r}",
        f"inertia_kgm2 = {lk.inertia_kgm2!r}", f"gravity_m_s2 = {lk.gravity_m_s2!r}",
        f'mass_convention = "{lk.mass_convention}"', "", "[motor]"]
    for sec in ("motor", "joint"):
        if sec == "joint":
            lines += ["", "[joint]"]
        obj = getattr(p, sec)
        for f in dataclasses.fields(obj):
            vals = ", ".join(repr(float(v)) for v in getattr(obj, f.name))
            lines.append(f"{f.name} = [{vals}]    # {_UNITS[f.name]}")
    lines += ["", "[encoder]", f"counts_per_rev = {p.encoder.counts_per_rev}    # counts per motor revolution"]
    return "\n".join(lines) + "\n"


# --- hidden sets and the comparison ----------------------------------------------------------

def hidden_plant(table2: PlantParams, seed: int) -> PlantParams:
    """A seeded draw inside the stated ranges (HIDDEN_REL around Table II, HIDDEN_ABS), each joint
    on its own."""
    rng = np.random.default_rng(seed)
    motor, joint = {}, {}
    for name in fit.FRICTION + fit.TORSION:
        sec = fit.SECTION[name]
        base = np.array(getattr(getattr(table2, sec), name), dtype=np.float64)
        if name in HIDDEN_REL:
            v = base * (1.0 + rng.uniform(-HIDDEN_REL[name], HIDDEN_REL[name], base.shape))
        else:
            lo, hi = HIDDEN_ABS[name]
            v = rng.uniform(lo, hi, base.shape)
        (motor if sec == "motor" else joint)[name] = v.tolist()
    return table2.with_overrides(motor=motor, joint=joint)


def x_sat_of(values: dict[str, float]) -> float:
    return (values["psi"] + values["xi"]) ** (-1.0 / values["eta"])


def comparison(true: PlantParams, ident: Identification) -> dict:
    """Per joint and parameter: true, identified, relative error, 95 % interval, identified-by-
    the-data flag, for the friction fit and every clamped fit; plus the derived x_sat."""
    out: dict = {}
    for j, jf in ident.fits.items():
        rows: dict = {}
        kinds = {s.name: s.kind for s in ident.desc.experiments}
        friction_seg = next(s.name for s in ident.desc.experiments if s.kind == "decoupled" and j in s.joints)
        for stage, seg, res in ([("friction", friction_seg, jf.friction)]
                                + [(f"torsion:{s}", s, r) for s, r in jf.torsion.items()]):
            claim = identified_by(kinds[seg], jf.counts_per_rev[seg])
            for name in res.names:
                tv = float(getattr(getattr(true, fit.SECTION[name]), name)[j])
                v = res.value[name]
                rows.setdefault(stage, {})[name] = {
                    "true": tv, "identified": v, "rel_error": (v - tv) / tv, "ci95": list(res.ci95[name]),
                    "ci95_rel_halfwidth": res.rel_halfwidth[name],
                    "identifiable": name in claim,
                    "true_inside_ci95": res.ci95[name][0] <= tv <= res.ci95[name][1]}
            if stage.startswith("torsion"):
                tx = float(true.joint.x_sat_deg[j])
                name = "x_sat_deg (derived)"
                rows[stage][name] = {"true": tx, "identified": x_sat_of(res.value),
                                     "rel_error": (x_sat_of(res.value) - tx) / tx, "identifiable": name in claim,
                                     "ci95_rel_halfwidth": fit.x_sat_rel_halfwidth(res)}
            rows[stage + " correlated"] = [list(c) for c in res.strongly_correlated()]
            rows[stage + " rms_residual"] = {"value": res.rms_residual, "unit": res.residual_unit,
                                             "n": res.n_samples, "nfev": res.nfev}
        out[str(j)] = rows
    return out


def closed_loop(true: PlantParams, ident_plant: PlantParams, control_toml: Path | None, plant_toml_dir: Path,
                configs=MAIN_CONFIGS) -> dict:
    """RMS link error of each configuration with the fixed-point core, on the true plant, with
    the controller's model (feed-forward, inverse hysteresis, observer) from the identified
    parameters vs from the true ones."""
    plant_toml_dir.mkdir(parents=True, exist_ok=True)
    res: dict = {}
    rms: dict[str, dict] = {}
    for label, model in (("true", true), ("identified", ident_plant)):
        path = plant_toml_dir / f"model_{label}.toml"
        path.write_text(plant_toml_text(model, f"the controller's model for the closed-loop check ({label})"))
        setup = load_setup(plant_toml=path, control_toml=control_toml)
        # the model is the controller's; the simulated arm is always the true plant
        ff = feedforward_for(setup)
        runs = run_configs(paper_setup(true, setup.joints, setup.traj), list(configs), ff=ff,
                           controller_factory=FixedJointController)
        t_final = setup.traj.p.t_return_end_s
        rms[label] = {c: r.metrics(t_final)["rms_deg"] for c, r in runs.items()}
    for c in configs:
        res[c] = {"rms_true_model_deg": rms["true"][c], "rms_identified_model_deg": rms["identified"][c],
                  "ratio": [a / b for a, b in zip(rms["identified"][c], rms["true"][c])]}
    return res


def joint_params_loadable(plant_toml: Path, control_toml: Path | None) -> None:
    """The written files load as they are: load_setup runs the plant's and the drivers' loaders
    (every field checked) and the firmware's own."""
    load_setup(plant_toml=plant_toml, control_toml=control_toml)


def worst_ratio(cl: dict) -> float:
    return max(max(v["ratio"]) for v in cl.values())


def identifiable_errors(cmp: dict, stages=("friction", "torsion")) -> list[tuple[str, str, float]]:
    """(joint, parameter, |relative error|) of every parameter the data identified."""
    out = []
    for j, rows in cmp.items():
        for stage, params in rows.items():
            if not isinstance(params, dict) or " " in stage:
                continue
            if not any(stage.startswith(s) for s in stages):
                continue
            for name, r in params.items():
                if r.get("identifiable"):
                    out.append((j, f"{stage}.{name}", abs(r["rel_error"])))
    return out


# --- which encoder resolution identifies the torsion -------------------------------------------

def _fit_torsion_job(base: PlantParams, joint: int, friction: dict[str, float], samples: JointSamples,
                     ts_s: float, cpr: int) -> fit.FitResult:
    return fit.fit_torsion(base, joint, friction, samples.counts, samples.u_applied_nm, ts_s, cpr)


def resolution_study(true: PlantParams, prior_setup: StudySetup, prior: PlantParams, friction: dict[int, dict],
                     bits: tuple[int, ...], out: Path, noise_nm: float, seed: int, workers: int = 2,
                     progress: Progress = print) -> dict:
    """The clamped-link experiment with a motor encoder of each resolution in `bits` (on a
    MemoryBus), fitted with the friction identified before: per resolution and joint the
    relative error and 95 % half-width of every torsion parameter and of x_sat."""
    res: dict = {}
    tors = next(e for e in default_plan(prior_setup.ts_s, 16384) if e.name == "torsion")
    ctx = multiprocessing.get_context("fork")
    for b in bits:
        cpr = 1 << b
        ex = dataclasses.replace(tors, name=f"torsion_{b}bit", counts_per_rev=cpr)
        t0 = time.perf_counter()
        desc = load_description(run_in_memory([ex], true, prior_setup, out / f"{b}bit", seed=seed,
                                              noise_nm=noise_nm, progress=lambda s: None))
        smp = segment_samples(desc, desc.experiments[0], read_frames(desc))
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futs = {j: pool.submit(_fit_torsion_job, prior, j, friction[j], smp[j], desc.sample_period_s, cpr)
                    for j in smp}
            fits = {j: f.result() for j, f in futs.items()}
        row: dict = {}
        for j, r in fits.items():
            tv = {n: float(getattr(true.joint, n)[j]) for n in fit.TORSION}
            row[str(j)] = {n: {"rel_error": (r.value[n] - tv[n]) / tv[n], "ci95_rel_halfwidth": r.rel_halfwidth[n]}
                           for n in fit.TORSION}
            tx = float(true.joint.x_sat_deg[j])
            row[str(j)]["x_sat_deg (derived)"] = {"rel_error": (x_sat_of(r.value) - tx) / tx}
        res[str(b)] = row
        worst = max(abs(row[j]["x_sat_deg (derived)"]["rel_error"]) for j in row)
        progress(f"  {b:2d}-bit encoder: torsion fitted in {time.perf_counter() - t0:5.1f} s, "
                 f"worst x_sat error {100 * worst:.2f} %")
    return res
