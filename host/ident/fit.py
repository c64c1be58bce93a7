"""Fitting the joint's parameters to logged experiments: grey-box, the paper's own model structure
(eqs. 2-4, 14-16 + damping) with unknown parameters, from the torque the driver commanded and the
encoder counts it was sent, nothing else.

Two stages per joint, as a lab does them:
1. friction and motor inertia (J, Fc, Fs, V, mu, B; eqs. 2-3) on the decoupled drive: an
   equation-error start (eq. 2 with tau = 0 is linear in J, Fc, Fs, B once V and mu are fixed: a
   grid over V, mu with linear least squares), then output error: the model driven by the same
   torque, its velocity over 20 ms windows against the encoder's (velocity, because a small
   friction error integrates into an unbounded angle drift);
2. torsion (K1, K3, w, psi, xi, eta, D; eqs. 14-16 + damping) on the clamped link, with stage 1's
   J and friction held: output error on the motor angle itself (the spring holds it).
Both with scipy.optimize.least_squares (trust-region reflective, bounds), in log coordinates
(value = start * exp(z): the sign of mu is kept, a relative step is the same for K3 ~ 5e4 and
eta ~ 1.5). The sigmoid steepness gamma (eq. 4) is not fitted: its width (~2/gamma = 4 mrad/s)
is far below what a 14-bit encoder resolves at 1 kHz (one count per period is 6.1 rad/s); it is
taken from the prior.

Uncertainty: the covariance s^2 (J^T J)^-1 of the fit's Jacobian in z, s^2 = SSR/(m - n); the
95 % interval is z +- 1.96 sigma (a relative interval). The residuals are quantization and
torque noise filtered by the plant, not white: the interval is a lower bound, and it is used to
say what the data cannot separate (a wide interval, a correlation near +-1), not as a test of
accuracy (REPORT.md and tests/test_identify.py state the criterion).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.optimize import least_squares

from host.errors import IdentificationError
from sim_plant.friction import friction_torque_nm
from sim_plant.params import PlantParams
from sim_plant.paper_urdf import paper_robot
from sim_plant.plant import open_loop_theta

TWO_PI = 2.0 * math.pi
FRICTION = ("inertia_kgm2", "coulomb_nm", "stribeck_nm", "stribeck_vel_s_per_rad", "stribeck_shape",
            "viscous_nms_per_rad")
TORSION = ("k1_nm_per_deg", "k3_nm_per_deg3", "weight", "psi", "xi", "eta", "damping_nms_per_deg")
SECTION = {**{n: "motor" for n in FRICTION}, **{n: "joint" for n in TORSION}}
# physical bounds of the search (inclusive), the units of the field names
BOUNDS: dict[str, tuple[float, float]] = {
    "inertia_kgm2": (0.01, 100.0), "coulomb_nm": (0.01, 1000.0), "stribeck_nm": (0.01, 1000.0),
    "stribeck_vel_s_per_rad": (0.05, 50.0), "stribeck_shape": (-8.0, -0.3), "viscous_nms_per_rad": (1e-3, 100.0),
    "k1_nm_per_deg": (1.0, 1e5), "k3_nm_per_deg3": (1.0, 1e7), "weight": (0.02, 0.98), "psi": (1.0, 1e4),
    "xi": (1.0, 1e4), "eta": (1.0, 3.0), "damping_nms_per_deg": (1e-3, 100.0)}
VEL_WINDOW = 20           # periods of the velocity residual (stage 1)
MIN_SPEED_RAD_S = 0.05    # below this the equation-error start ignores a sample (the sigmoid's region)


@dataclass
class FitResult:
    """One stage of one joint: the estimate, its 95 % interval and the correlation of the fitted
    parameters, in the units of the field names."""
    joint: int
    stage: str
    names: tuple[str, ...]
    value: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    rel_halfwidth: dict[str, float]
    correlation: np.ndarray
    rms_residual: float
    residual_unit: str
    n_samples: int
    nfev: int
    residuals: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    def strongly_correlated(self, threshold: float = 0.95) -> list[tuple[str, str, float]]:
        out = []
        for a in range(len(self.names)):
            for b in range(a + 1, len(self.names)):
                r = float(self.correlation[a, b])
                if abs(r) >= threshold:
                    out.append((self.names[a], self.names[b], r))
        return out


def x_sat_rel_halfwidth(res: FitResult) -> float:
    """The 95 % relative half-width of the loop's size x_sat = (psi + xi)^(-1/eta), eq. (16)'s
    bound, from the fit's intervals and correlations of psi, xi, eta (the delta method in log
    space, as the fit's own intervals): what the calibration encoder claims to identify, while psi,
    xi, eta separately are not."""
    names = ("psi", "xi", "eta")
    idx = [res.names.index(n) for n in names]
    sig = np.array([math.log1p(res.rel_halfwidth[n]) / 1.96 for n in names])
    cov = res.correlation[np.ix_(idx, idx)] * np.outer(sig, sig)
    psi, xi, eta = (res.value[n] for n in names)
    s = psi + xi
    g = np.array([-psi / (s * eta), -xi / (s * eta), math.log(s) / eta])      # d log x_sat / d log(psi, xi, eta)
    return float(math.expm1(min(1.96 * math.sqrt(max(float(g @ cov @ g), 0.0)), 700.0)))


def counts_to_rad(counts: np.ndarray, counts_per_rev: int) -> np.ndarray:
    """The middle of each count's segment (the floor quantizer's unbiased estimate), rad."""
    return (np.asarray(counts, dtype=np.float64) + 0.5) * (TWO_PI / counts_per_rev)


def with_joint_values(base: PlantParams, joint: int, values: dict[str, float]) -> PlantParams:
    """base with joint `joint`'s entries of the named fields replaced."""
    changes: dict[str, dict[str, list[float]]] = {"motor": {}, "joint": {}}
    for name, v in values.items():
        sec = SECTION[name]
        arr = np.array(getattr(getattr(base, sec), name), dtype=np.float64)
        arr[joint] = v
        changes[sec][name] = arr.tolist()
    return base.with_overrides(**{k: v for k, v in changes.items() if v})


def simulate_joint(base: PlantParams, joint: int, values: dict[str, float], u_joint: np.ndarray, ts_s: float,
              fixture: str) -> np.ndarray:
    u = np.zeros((u_joint.size, 2))
    u[:, joint] = u_joint
    return open_loop_theta(paper_robot(with_joint_values(base, joint, values)), u, ts_s, fixture)[:, joint]


def _least_squares(names: tuple[str, ...], start: dict[str, float], residual, joint: int, stage: str,
                   unit: str, max_nfev: int, to_model: Callable[[dict[str, float]], dict[str, float]] | None = None,
                   bounds: dict[str, tuple[float, float]] | None = None) -> FitResult:
    """least_squares in z (value = start * exp(z)) over the fit coordinates `names`; `to_model`
    maps them to the model's parameters (identity by default), whose intervals and correlations
    are reported (the covariance carried over by the Jacobian of that map: the delta method)."""
    to_model = to_model if to_model is not None else (lambda v: v)
    bounds = {**BOUNDS, **(bounds or {})}
    # a start outside the bounds (a segment that hardly excites a parameter: the equation error
    # then gives anything) starts on the bound: the fit's interval says what the data fixes
    x0 = np.array([min(max(start[n], bounds[n][0]), bounds[n][1]) for n in names])
    lo = np.array([math.log(max(bounds[n][0] / x0[i], 1e-12)) if x0[i] > 0 else math.log(bounds[n][1] / x0[i])
                   for i, n in enumerate(names)])
    hi = np.array([math.log(bounds[n][1] / x0[i]) if x0[i] > 0 else math.log(max(bounds[n][0] / x0[i], 1e-12))
                   for i, n in enumerate(names)])
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)

    def values_of(z: np.ndarray) -> dict[str, float]:
        return {n: float(x0[i] * math.exp(z[i])) for i, n in enumerate(names)}

    sol = least_squares(lambda z: residual(to_model(values_of(z))), np.zeros(len(names)),
                        bounds=(lo - 1e-12, hi + 1e-12), method="trf", x_scale=1.0, diff_step=1e-4,
                        max_nfev=max_nfev)
    m, n = sol.fun.size, len(names)
    s2 = float(sol.fun @ sol.fun) / max(m - n, 1)
    cov_z = np.linalg.pinv(sol.jac.T @ sol.jac) * s2
    val = to_model(values_of(sol.x))
    model_names = tuple(val)
    # G = d log|theta| / dz of the map to the model's parameters, by central differences
    G = np.empty((len(model_names), n))
    for i in range(n):
        dz = np.zeros(n)
        dz[i] = 1e-6
        a, b = to_model(values_of(sol.x + dz)), to_model(values_of(sol.x - dz))
        G[:, i] = [(math.log(abs(a[k])) - math.log(abs(b[k]))) / 2e-6 for k in model_names]
    cov = G @ cov_z @ G.T
    sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.nan_to_num(cov / np.outer(sig, sig))
    half = np.minimum(1.96 * sig, 700.0)       # an unidentifiable direction: a huge, finite interval
    ci = {nm: tuple(sorted((val[nm] * math.exp(-half[i]), val[nm] * math.exp(half[i]))))
          for i, nm in enumerate(model_names)}
    rel = {nm: float(math.expm1(half[i])) for i, nm in enumerate(model_names)}
    return FitResult(joint=joint, stage=stage, names=model_names, value=val, ci95=ci, rel_halfwidth=rel,
                     correlation=corr, rms_residual=float(np.sqrt(np.mean(sol.fun**2))), residual_unit=unit,
                     n_samples=m, nfev=int(sol.nfev), residuals=sol.fun.copy())


def central_diff(x: np.ndarray, half: int, ts_s: float) -> np.ndarray:
    d = np.full_like(x, np.nan)
    d[half:-half] = (x[2 * half:] - x[:-2 * half]) / (2 * half * ts_s)
    return d


def speed_accel_torque(theta_rad: np.ndarray, u_nm: np.ndarray, ts_s: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed and acceleration from 50 ms central differences of the angle, and the torque averaged
    over the same window as the acceleration (NaN where a window runs off the record)."""
    v = central_diff(theta_rad, 25, ts_s)
    a = central_diff(v, 25, ts_s)
    ua = np.convolve(u_nm, np.ones(101) / 101, mode="same")
    return v, a, ua


def friction_start(theta_rad: np.ndarray, u_nm: np.ndarray, ts_s: float, gamma: float) -> dict[str, float]:
    """Equation error of eq. (2) with tau = 0: u = J a + sig(v) (Fc + Fs exp(-(|v|/V)^mu)) + B v on
    speed_accel_torque's estimates; linear in (J, Fc, Fs, B) for a given (V, mu), which a grid
    covers."""
    v, a, ua = speed_accel_torque(theta_rad, u_nm, ts_s)
    ok = np.isfinite(v) & np.isfinite(a) & (np.abs(v) > MIN_SPEED_RAD_S)
    v, a, ua = v[ok], a[ok], ua[ok]
    sig = np.tanh(0.5 * gamma * v)
    best = None
    for V in np.geomspace(0.1, 20.0, 40):
        for mu in np.linspace(-5.0, -0.5, 19):
            e = np.exp(-np.power(np.abs(v) / V, mu))
            A = np.column_stack([a, sig, sig * e, v])
            coef, *_ = np.linalg.lstsq(A, ua, rcond=None)
            r = float(np.sum((A @ coef - ua) ** 2))
            if np.all(coef > 0) and (best is None or r < best[0]):
                best = (r, coef, V, mu)
    if best is None:
        raise IdentificationError("no positive (J, Fc, Fs, B) fits the equation error of eq. (2): the "
                                  "experiment does not move the motor through its friction curve")
    _, (J, fc, fs, b), V, mu = best
    return {"inertia_kgm2": float(J), "coulomb_nm": float(fc), "stribeck_nm": float(fs),
            "stribeck_vel_s_per_rad": float(V), "stribeck_shape": float(mu), "viscous_nms_per_rad": float(b)}


def fit_friction(base: PlantParams, joint: int, counts: np.ndarray, u_applied_nm: np.ndarray, ts_s: float,
                 counts_per_rev: int, max_nfev: int = 60) -> FitResult:
    """Stage 1 on a decoupled-drive experiment of one joint (from rest)."""
    theta = counts_to_rad(counts, counts_per_rev)
    theta = theta - theta[0] + 0.5 * TWO_PI / counts_per_rev    # from rest at the first count
    gamma = float(base.motor.sigmoid_gamma_s_per_rad[joint])
    start = friction_start(theta, u_applied_nm, ts_s, gamma)
    w = VEL_WINDOW
    dmeas = (theta[w:] - theta[:-w]) / (w * ts_s)

    def residual(values: dict[str, float]) -> np.ndarray:
        th = simulate_joint(base, joint, values, u_applied_nm, ts_s, "decoupled")
        return (th[w:] - th[:-w]) / (w * ts_s) - dmeas

    return _least_squares(FRICTION, start, residual, joint, "friction", "rad/s", max_nfev)


def torsion_start(base: PlantParams, joint: int, friction: dict[str, float], counts: np.ndarray,
                  u_applied_nm: np.ndarray, ts_s: float, counts_per_rev: int) -> dict[str, float]:
    """A quasi-static start on the clamped link: tau = u - f(v) - J a (stage 1's model) against
    the torsion D = theta in deg, regressed on D, D^3, sign(dD) (the saturated loop's offset) and
    dD/dt; w starts at 1/2 and the loop's offset gives x_sat, hence psi + xi at eta = 1.5."""
    theta = counts_to_rad(counts, counts_per_rev)
    v = central_diff(theta, 10, ts_s)
    a = central_diff(v, 10, ts_s)
    ok = np.isfinite(a)
    m = {k: np.array([x]) for k, x in friction.items()}
    f = friction_torque_nm(v[ok], m["coulomb_nm"], m["stribeck_nm"], m["viscous_nms_per_rad"],
                           m["stribeck_vel_s_per_rad"], m["stribeck_shape"],
                           base.motor.sigmoid_gamma_s_per_rad[joint])
    tau = u_applied_nm[ok] - f - friction["inertia_kgm2"] * a[ok]
    d = np.degrees(theta[ok])
    dd = np.degrees(v[ok])
    A = np.column_stack([d, d**3, np.sign(dd), dd])
    (a1, a3, c, dmp), *_ = np.linalg.lstsq(A, tau, rcond=None)
    w = 0.5
    k1 = max(a1 / w, BOUNDS["k1_nm_per_deg"][0])
    k3 = max(a3 / w, BOUNDS["k3_nm_per_deg3"][0])
    xs = float(np.clip(abs(c) / ((1 - w) * k1), 0.003, 0.05))
    s = xs ** -1.5
    return {"k1_nm_per_deg": float(k1), "k3_nm_per_deg3": float(k3), "weight": w, "psi": 0.4 * s, "xi": 0.6 * s,
            "eta": 1.5, "damping_nms_per_deg": float(np.clip(dmp, 0.05, 20.0))}


# The torsion fit's coordinates: the elastic branch fixes w K1 and w K3, the loop's size x_sat and
# its shape eta and the share of psi in psi + xi; in (K1, K3, w, psi, xi, eta) the same valley
# runs diagonally and the trust region crawls along it (measured: two fits of one log ended 5 %
# apart in x_sat before, 0.5 % after).
TORSION_FIT = ("wk1", "wk3", "weight", "damping_nms_per_deg", "x_sat_deg", "eta", "psi_share")
TORSION_FIT_BOUNDS = {"wk1": (0.1, 1e5), "wk3": (0.1, 1e7), "x_sat_deg": (1e-4, 0.5), "psi_share": (0.01, 0.99)}


def torsion_model(v: dict[str, float]) -> dict[str, float]:
    a = v["x_sat_deg"] ** (-v["eta"])
    return {"k1_nm_per_deg": v["wk1"] / v["weight"], "k3_nm_per_deg3": v["wk3"] / v["weight"],
            "weight": v["weight"], "psi": v["psi_share"] * a, "xi": (1.0 - v["psi_share"]) * a, "eta": v["eta"],
            "damping_nms_per_deg": v["damping_nms_per_deg"]}


def fit_torsion(base: PlantParams, joint: int, friction: dict[str, float], counts: np.ndarray,
                u_applied_nm: np.ndarray, ts_s: float, counts_per_rev: int, max_nfev: int = 80) -> FitResult:
    """Stage 2 on a clamped-link experiment of one joint (from rest at zero torsion), with stage
    1's J and friction."""
    base = with_joint_values(base, joint, friction)
    theta = counts_to_rad(counts, counts_per_rev)
    lsb = TWO_PI / counts_per_rev
    st = torsion_start(base, joint, friction, counts, u_applied_nm, ts_s, counts_per_rev)
    start = {"wk1": st["weight"] * st["k1_nm_per_deg"], "wk3": st["weight"] * st["k3_nm_per_deg3"],
             "weight": st["weight"], "damping_nms_per_deg": st["damping_nms_per_deg"],
             "x_sat_deg": (st["psi"] + st["xi"]) ** (-1.0 / st["eta"]), "eta": st["eta"],
             "psi_share": st["psi"] / (st["psi"] + st["xi"])}

    def residual(values: dict[str, float]) -> np.ndarray:
        return (simulate_joint(base, joint, values, u_applied_nm, ts_s, "clamped") - theta) / lsb

    return _least_squares(TORSION_FIT, start, residual, joint, "torsion", "counts", max_nfev,
                          to_model=torsion_model, bounds=TORSION_FIT_BOUNDS)
