"""Fixed point against float beyond Table II (issue 12, item 5): seeded random parameter sets
within the loader's ranges, both readings of Table I's gains, the C core against the float
reference in the closed loop, and, to separate arithmetic from chaos, the C core on the float
run's exact inputs (open loop).

In the closed loop the two runs see the same encoder counts until a rounding difference moves a
motor across a count edge; from then on they are two different (equally valid) trajectories, and
the difference of their link errors says how sensitive the loop is, not how exact the arithmetic
is. So each comparison reports both: the closed-loop difference with the step of the first count
that differs, and the open-loop error of the C core's torque command on the float run's counts and
setpoints (the arithmetic alone: every step gets the same inputs as the float step did)."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from host.control import fw
from host.control.jointfw import JointInputs
from host.control.params import PARAM_TABLE, JointControlParams
from host.loop.closed_loop import RunResult, run_closed_loop, setpoints_for
from host.loop.runs import StudySetup, feedforward_for, load_setup, paper_setup

# A parameter set is a robot and its controller: the plant's motor and transmission (Table II's
# sections of plant.toml) drawn, the controller's model of them equal to the plant's (as Table I/II
# are), and the controller's own gains, observer and PLL bandwidth drawn; each a log-uniform factor
# within [1/SPREAD, SPREAD] of its Table I/II value (w and eta uniform in their ranges), clipped to
# the C loader's range (jfw_params.def), for both readings of Table I's gains.
SPREAD = 2.0
# JointControlParams field <- (plant section, field)
MODEL_FIELDS = {"j_kgm2": ("motor", "inertia_kgm2"), "fc_nm": ("motor", "coulomb_nm"),
                "fs_nm": ("motor", "stribeck_nm"), "b_nms_per_rad": ("motor", "viscous_nms_per_rad"),
                "v_s_per_rad": ("motor", "stribeck_vel_s_per_rad"), "gamma_s_per_rad": ("motor", "sigmoid_gamma_s_per_rad"),
                "k1_nm_per_deg": ("joint", "k1_nm_per_deg"), "k3_nm_per_deg3": ("joint", "k3_nm_per_deg3"),
                "psi": ("joint", "psi"), "xi": ("joint", "xi"), "w": ("joint", "weight"), "eta": ("joint", "eta")}
CONTROLLER_FIELDS = ("kp_nm_per_rad", "kd_nms_per_rad", "l_per_s", "vel_bw_rad_s")
W_RANGE = (0.3, 0.7)             # eqs. (14)-(15)'s weight, both sides of Table II's 0.4
ETA_RANGE = (1.0, 2.0)           # eta >= 1: below, |x|^eta's infinite slope at 0 (FIXED_POINT.md)
_SPEC = {p.name: p for p in PARAM_TABLE}

# The criterion that holds for every set (tests/test_closed_loop.py checks it, make bench records it):
# - arithmetic, open loop on the float run's counts and setpoints: at every step
#   |u fixed - u float| <= 4 LSB of the Q16 torque (the output's and tau_ff's roundings 0.5 + 0.5,
#   Kd times the PLL's <= 2 LSB of Q22 omega ~1.6 at Kd ~ 50 Nm s/rad, Kp times the Q24 position and
#   the virtual sensor's torsion error < 1), and |D~ fixed - D~ float| <= 2e-5 deg (the observer's
#   torque error of ~1 LSB of Q16 moves D~ by 1/k1 of it, plus the block's own 140 LSB of Q28);
# - closed loop: |link error fixed - float| <= 1e-3 deg (the bound) until the first period
#   whose encoder count differs between the two runs, and over the whole run when none does. After
#   that period the runs are two trajectories, and their difference (reported) is the loop's
#   sensitivity to one count, not an arithmetic error.
OPEN_LOOP_TORQUE_MAX_NM = 4 / 2**16
OPEN_LOOP_TORSION_MAX_DEG = 2e-5
CLOSED_LOOP_BEFORE_FLIP_MAX_DEG = 1e-3


@dataclass(frozen=True)
class Comparison:
    seed: int
    gain_unit: str
    config: str
    closed_loop_max_deg: float           # max |link error fixed - float| over the run
    first_count_flip: int | None         # the first period whose encoder count differs
    closed_loop_before_flip_deg: float   # max |difference| before that period (the whole run if none)
    open_loop_torque_max_nm: float       # max |u fixed - u float| on the float run's inputs
    open_loop_torsion_max_deg: float     # max |D~ fixed - D~ float| on the float run's inputs

    def violations(self) -> list[str]:
        """What of the criterion above this comparison breaks (empty: it holds)."""
        out = []
        if self.open_loop_torque_max_nm > OPEN_LOOP_TORQUE_MAX_NM:
            out.append(f"open-loop |du| {self.open_loop_torque_max_nm:.3g} Nm > {OPEN_LOOP_TORQUE_MAX_NM:.3g}")
        if self.open_loop_torsion_max_deg > OPEN_LOOP_TORSION_MAX_DEG:
            out.append(f"open-loop |dD~| {self.open_loop_torsion_max_deg:.3g} deg > {OPEN_LOOP_TORSION_MAX_DEG:.3g}")
        if self.closed_loop_before_flip_deg > CLOSED_LOOP_BEFORE_FLIP_MAX_DEG:
            out.append(f"closed loop before the first count flip {self.closed_loop_before_flip_deg:.3g} deg "
                       f"> {CLOSED_LOOP_BEFORE_FLIP_MAX_DEG:.3g}")
        return [f"seed {self.seed}, gains per {self.gain_unit}, {self.config}: {v}" for v in out]

    def as_dict(self) -> dict:
        return {k: (v if not isinstance(v, float) else float(f"{v:.3g}")) for k, v in self.__dict__.items()}


def summary(cs: list[Comparison]) -> dict:
    """The family in a few numbers, and every comparison."""
    flipped = [c for c in cs if c.first_count_flip is not None]
    return {
        "criterion": {"open_loop_torque_max_nm": OPEN_LOOP_TORQUE_MAX_NM,
                      "open_loop_torsion_max_deg": OPEN_LOOP_TORSION_MAX_DEG,
                      "closed_loop_before_first_count_flip_max_deg": CLOSED_LOOP_BEFORE_FLIP_MAX_DEG,
                      "holds_for_every_set": all(not c.violations() for c in cs),
                      "violations": [v for c in cs for v in c.violations()]},
        "comparisons": len(cs),
        "with_a_count_flip": len(flipped),
        "open_loop_torque_max_nm": max(c.open_loop_torque_max_nm for c in cs),
        "open_loop_torsion_max_deg": max(c.open_loop_torsion_max_deg for c in cs),
        "closed_loop_before_flip_max_deg": max(c.closed_loop_before_flip_deg for c in cs),
        "closed_loop_max_deg_without_flip": max((c.closed_loop_max_deg for c in cs if c.first_count_flip is None), default=0.0),
        "closed_loop_max_deg_after_a_flip": max((c.closed_loop_max_deg for c in flipped), default=0.0),
        "earliest_count_flip_step": min((c.first_count_flip for c in flipped), default=None),
        "runs": [c.as_dict() for c in cs],
    }


def _draw(name: str, v: float, rng: np.random.Generator) -> float:
    if name == "w":
        x = float(rng.uniform(*W_RANGE))
    elif name == "eta":
        x = float(rng.uniform(*ETA_RANGE))
    else:
        x = v * float(np.exp(rng.uniform(-math.log(SPREAD), math.log(SPREAD))))
    s = _SPEC[name]
    return min(max(x, s.min), s.max)


def random_joint(base: JointControlParams, rng: np.random.Generator) -> JointControlParams:
    return replace(base, **{n: _draw(n, getattr(base, n), rng) for n in (*MODEL_FIELDS, *CONTROLLER_FIELDS)})


def random_setup(seed: int, gain_unit: str) -> StudySetup:
    """Table I/II with gain_unit, every joint drawn (seeded; a draw the C loader refuses, e.g. a
    derived constant out of its format, is drawn again), the plant carrying the drawn model."""
    base = load_setup(gain_unit=gain_unit)
    rng = np.random.default_rng(seed)
    joints = []
    for jp in base.joints:
        for _ in range(100):
            cand = random_joint(jp, rng)
            try:
                fw.load_config(cand)
                break
            except fw.ParamError:
                continue             # refused by the loader: draw again
        joints.append(cand)
    sections: dict[str, dict] = {"motor": {}, "joint": {}}
    for name, (sec, field) in MODEL_FIELDS.items():
        sections[sec][field] = np.array([getattr(j, name) for j in joints])
    return paper_setup(base.plant.with_overrides(**sections), joints, base.traj)


def open_loop(setup: StudySetup, config: str, ff, float_run: RunResult) -> tuple[float, float]:
    """The C core on the float run's counts and setpoints: max |du| (Nm), max |dD~| (deg)."""
    sp = setpoints_for(config, ff)
    du, dd = 0.0, 0.0
    for j, jp in enumerate(setup.joints):
        c = fw.FixedJointController(jp)
        for k in range(len(float_run.t_s)):
            o = c.step(JointInputs(enc_count=int(float_run.counts[k, j]), pos_ref_rad=float(sp.pos_ref_rad[k, j]),
                                   vel_ref_rad_s=float(sp.vel_ref_rad_s[k, j]), tau_ff_nm=float(sp.tau_ff_nm[k, j]),
                                   mode=sp.mode))
            du = max(du, abs(o.tau_cmd_nm - float_run.tau_cmd_nm[k, j]))
            dd = max(dd, abs(o.torsion_est_deg - float_run.torsion_est_deg[k, j]))
    return du, dd


def compare(setup: StudySetup, config: str, seed: int = -1, gain_unit: str = "") -> Comparison:
    ff = feedforward_for(setup)
    a = run_closed_loop(config, ff, setup.robot, setup.joints)
    b = run_closed_loop(config, ff, setup.robot, setup.joints, controller_factory=fw.FixedJointController)
    d = np.abs(a.link_error_deg - b.link_error_deg).max(axis=1)
    flips = np.flatnonzero(np.any(a.counts != b.counts, axis=1))
    flip = int(flips[0]) if len(flips) else None
    du, dd = open_loop(setup, config, ff, a)
    return Comparison(seed=seed, gain_unit=gain_unit, config=config, closed_loop_max_deg=float(d.max()),
                      first_count_flip=flip, closed_loop_before_flip_deg=float(d[:flip].max() if flip else d.max()),
                      open_loop_torque_max_nm=du,
                      open_loop_torsion_max_deg=dd)


def family(seeds: range | list[int], configs: tuple[str, ...], units: tuple[str, ...] = ("rad", "deg")) -> list[Comparison]:
    out = []
    for seed in seeds:
        for unit in units:
            setup = random_setup(seed, unit)
            out += [compare(setup, c, seed, unit) for c in configs]
    return out
