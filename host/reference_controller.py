"""Float reference of the joint driver step: the contract `firmware/core` (jfw_step) mirrors.

The algorithm, its order and its units are fixed by ARCHITECTURE.md ("The joint step"); every
block here names the paper's equation it implements (Ruderman, "Compensation of Nonlinear Torsion
in Flexible Joint Robots: Comparison of Two Approaches"):

    friction      f(w) = sig(w) (Fc + Fs exp(-V^-mu |w|^mu)) + B w                 (3), (4)
    observer      dp~/dt = u - f(w) - r,  r = L (p~ - J w)                          (10)-(12)
    virt. sensor  D~ = alpha^-1((r - (1-w) beta(x)) / w), x from eq. (16)          (13)-(16)
    control       u = Kp e + Kd de [+ Kp D~] + tau_ff                              (17), (26), (27)

Angles theta, q in rad; torsion D and hysteresis state x in deg (Table II gives K1, K3 per deg).
Scalar Python floats on purpose: one step is a handful of operations, and `math` on floats is
both faster than numpy on scalars and exactly IEEE double, which the fixed-point tests compare to.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

from host.errors import ConfigError
from sim_plant.params import in_range

_ROOT = Path(__file__).resolve().parents[1]
PLANT_TOML = _ROOT / "sim_plant" / "params" / "plant.toml"
CONTROL_TOML = _ROOT / "host" / "params" / "control.toml"

N_JOINTS = 2
DEG_PER_RAD = 180.0 / math.pi
RAD_PER_DEG = math.pi / 180.0


class Mode(IntEnum):
    """Control law selected per step (ARCHITECTURE.md, step 5)."""
    FF_ONLY = 0   # u = tau_ff: feed-forward (8) or (27)'s u~_r alone
    PD = 1        # (26): u = Kp e + Kd de + tau_ff
    PD_VS = 2     # (27) with (17)'s virtual-sensor term: u = Kp (e + D~) + Kd de + tau_ff


@dataclass(frozen=True)
class JointControlParams:
    """Everything one joint's driver step needs; SI units except the transmission (deg)."""
    ts_s: float                    # control period Ts, s
    counts_per_rev: int            # encoder counts per motor revolution
    kp_nm_per_rad: float           # Kp, Nm/rad (already converted if gain_unit = "deg")
    kd_nms_per_rad: float          # Kd, Nm s/rad
    l_per_s: float                 # L, momentum-observer gain, 1/s
    j_kgm2: float                  # J, motor inertia, kg m^2
    fc_nm: float                   # Fc, Coulomb friction, Nm
    fs_nm: float                   # Fs, Stribeck friction, Nm
    b_nms_per_rad: float           # B, viscous friction, Nm s/rad
    v_s_per_rad: float             # V of eq. (3) as printed (enters as V^-mu |w|^mu)
    mu: float                      # Stribeck shape mu, unitless, != 0
    gamma_s_per_rad: float         # sigmoid scaling gamma of eq. (4), s/rad
    k1_nm_per_deg: float           # K1, Nm/deg
    k3_nm_per_deg3: float          # K3, Nm/deg^3
    w: float                       # elastic/plastic weight, 0 < w < 1
    psi: float                     # hysteresis shape psi
    xi: float                      # hysteresis shape xi
    eta: float                     # hysteresis exponent eta > 0
    vel_bw_rad_s: float            # bandwidth of the PLL velocity estimator, rad/s
    tau_max_nm: float              # torque saturation, Nm
    actuation_delay_periods: int   # d: command computed at t_k is applied from t_{k+d}

    @property
    def x_sat_deg(self) -> float:
        """Bound of the hysteresis state on a loading branch, (psi + xi)^(-1/eta), eq. (16)."""
        return (self.psi + self.xi) ** (-1.0 / self.eta)


def _load_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: parameter file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


# --- control.toml validation: one-line ConfigError naming the field and the allowed range -------
# (the style of sim_plant/params.py's ParameterError). The ranges are the firmware's
# (firmware/core/params.c, jfw_param_range + the derived checks of jfw_params_load), so that a
# file the host accepts is a block the driver accepts, and is rejected here before any process
# starts rather than by a driver over the bus.

GAIN_UNITS = ("rad", "deg")
FW_GAIN_MAX = 2047.0                  # Kp, Kd: Q20 int32 in the core, Nm/rad and Nm s/rad
FW_L_MAX_PER_S = 32767.0              # L: Q16, and L Ts <= 1 (observer pole 1 - L Ts >= 0)
FW_TS_RANGE_S = (1e-5, 0.03)          # Ts: Q36 int32
FW_VEL_BW_MAX_RAD_S = 16383.0         # PLL bandwidth: 2 bw in Q16 < 2^31; and 2 bw Ts < 2, bw^2 Ts < 32768
FW_MAX_DELAY = 8                      # JFW_MAX_DELAY
WIRE_TAU_MAX_NM = 400.0               # TORQUE.tau_cmd_nm / SETPOINT.tau_ff_nm range in the DBC
CONTROL_FIELDS = {
    "gains": ("kp_printed", "kd_printed", "gain_unit", "observer_l_per_s"),
    "driver": ("sample_period_s", "vel_bw_rad_s", "tau_max_nm", "actuation_delay_periods"),
    "trajectory": None,               # checked by host.trajectory.load_trajectory_params
}


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    lb = "(-inf" if lo is None else ("(" if lo_open else "[") + f"{lo:.6g}"
    ub = "inf)" if hi is None else f"{hi:.6g}" + (")" if hi_open else "]")
    return f"{lb}, {ub}"


def _cfg_range(name: str, v: float, lo: float | None, hi: float | None, lo_open: bool = False,
               hi_open: bool = False, why: str = "") -> float:
    if not in_range(v, lo, hi, lo_open, hi_open):
        raise ConfigError(f"{name}: {v!r} is outside the allowed range "
                          f"{_range_text(lo, hi, lo_open, hi_open)}{f' ({why})' if why else ''}")
    return v


def _cfg_number(name: str, value, lo=None, hi=None, lo_open=False, hi_open=False, why="") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name}: expected a number, got {type(value).__name__} {value!r}")
    return _cfg_range(name, float(value), lo, hi, lo_open, hi_open, why)


def _cfg_integer(name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name}: expected an integer in [{lo}, {hi}], got {type(value).__name__} {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(f"{name}: {value!r} is outside the allowed range [{lo}, {hi}]")
    return value


def _cfg_per_joint(name: str, value, lo=None, hi=None, lo_open=False, hi_open=False, why="",
                   scale: float = 1.0) -> list[float]:
    """N_JOINTS numbers; the range applies to value * scale, and is reported in the file's unit."""
    if not isinstance(value, list) or len(value) != N_JOINTS:
        raise ConfigError(f"{name}: expected {N_JOINTS} numbers [joint 1, joint 2], got {value!r}")
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"{name}[{i}]: expected a number, got {type(v).__name__} {v!r}")
        out.append(_cfg_range(f"{name}[{i}]", float(v), None if lo is None else lo / scale,
                              None if hi is None else hi / scale, lo_open, hi_open, why))
    return out


def _cfg_sections(ctrl: dict) -> tuple[dict, dict]:
    for sec in ctrl:
        if sec not in CONTROL_FIELDS:
            raise ConfigError(f"{sec}: unknown section; allowed: {', '.join(CONTROL_FIELDS)}")
    out = []
    for sec in ("gains", "driver"):
        if sec not in ctrl:
            raise ConfigError(f"{sec}: missing section [{sec}]")
        tab = ctrl[sec]
        if not isinstance(tab, dict):
            raise ConfigError(f"{sec}: expected a TOML table [{sec}]")
        allowed = CONTROL_FIELDS[sec]
        for k in tab:
            if k not in allowed:
                raise ConfigError(f"{sec}.{k}: unknown field; allowed: {', '.join(allowed)}")
        for k in allowed:
            if k not in tab and k != "gain_unit":
                raise ConfigError(f"{sec}.{k}: missing")
        out.append(tab)
    return out[0], out[1]


def validate_control(ctrl: dict, gain_unit: str | None = None) -> dict:
    """Checks a parsed control.toml ([gains], [driver]; [trajectory] is host.trajectory's) against
    the firmware's ranges; returns the values as floats/ints by field, ConfigError otherwise."""
    gains, drv = _cfg_sections(ctrl)
    unit = gain_unit if gain_unit is not None else gains.get("gain_unit", "rad")
    if unit not in GAIN_UNITS:
        src = "--gain-unit" if gain_unit is not None else "gains.gain_unit"
        raise ConfigError(f"{src}: {unit!r} is not one of {', '.join(repr(u) for u in GAIN_UNITS)}")
    scale = DEG_PER_RAD if unit == "deg" else 1.0
    ts = _cfg_number("driver.sample_period_s", drv["sample_period_s"], *FW_TS_RANGE_S,
                     why="s; the firmware's Q36 period")
    gain_why = f"Nm/{unit}; the firmware's Kp, Kd <= {FW_GAIN_MAX:g} per rad"
    kp = _cfg_per_joint("gains.kp_printed", gains["kp_printed"], 0.0, FW_GAIN_MAX, scale=scale, why=gain_why)
    kd = _cfg_per_joint("gains.kd_printed", gains["kd_printed"], 0.0, FW_GAIN_MAX, scale=scale, why=gain_why)
    l_hi = min(FW_L_MAX_PER_S, 1.0 / ts)
    l_per_s = _cfg_per_joint("gains.observer_l_per_s", gains["observer_l_per_s"], 0.0, l_hi, lo_open=True,
                             why=f"1/s; L Ts <= 1 at sample_period_s = {ts:g}")
    bw_hi = min(FW_VEL_BW_MAX_RAD_S, 1.0 / ts, math.sqrt(32768.0 / ts))
    bw = _cfg_per_joint("driver.vel_bw_rad_s", drv["vel_bw_rad_s"], 0.0, bw_hi, lo_open=True, hi_open=True,
                        why=f"rad/s; the PLL gain 2 bw Ts < 2 at sample_period_s = {ts:g}")
    tau = _cfg_per_joint("driver.tau_max_nm", drv["tau_max_nm"], 0.0, WIRE_TAU_MAX_NM, lo_open=True,
                         why="Nm; the TORQUE frame carries +-400 Nm")
    delay = _cfg_integer("driver.actuation_delay_periods", drv["actuation_delay_periods"], 0, FW_MAX_DELAY)
    return {"unit": unit, "scale": scale, "ts_s": ts, "kp": kp, "kd": kd, "l_per_s": l_per_s,
            "vel_bw_rad_s": bw, "tau_max_nm": tau, "actuation_delay_periods": delay}


def _validate_plant(path: Path) -> None:
    """plant.toml through sim_plant's own checks, its ParameterError as the host's ConfigError."""
    from sim_plant.params import ParameterError, load_plant_params
    try:
        load_plant_params(path)
    except ParameterError as exc:
        raise ConfigError(str(exc)) from None


# Where each field of JointControlParams comes from, for error messages that name the TOML key.
TOML_KEY_OF_FIELD: dict[str, str] = {
    "ts_s": "driver.sample_period_s", "counts_per_rev": "encoder.counts_per_rev",
    "kp_nm_per_rad": "gains.kp_printed", "kd_nms_per_rad": "gains.kd_printed",
    "l_per_s": "gains.observer_l_per_s", "j_kgm2": "motor.inertia_kgm2", "fc_nm": "motor.coulomb_nm",
    "fs_nm": "motor.stribeck_nm", "b_nms_per_rad": "motor.viscous_nms_per_rad",
    "v_s_per_rad": "motor.stribeck_vel_s_per_rad", "mu": "motor.stribeck_shape",
    "gamma_s_per_rad": "motor.sigmoid_gamma_s_per_rad", "k1_nm_per_deg": "joint.k1_nm_per_deg",
    "k3_nm_per_deg3": "joint.k3_nm_per_deg3", "w": "joint.weight", "psi": "joint.psi", "xi": "joint.xi",
    "eta": "joint.eta", "vel_bw_rad_s": "driver.vel_bw_rad_s", "tau_max_nm": "driver.tau_max_nm",
    "actuation_delay_periods": "driver.actuation_delay_periods",
}


def load_joint_params(plant_toml: str | Path | None = None, control_toml: str | Path | None = None,
                      gain_unit: str | None = None) -> list[JointControlParams]:
    """Per-joint driver parameters from plant.toml (Table II) and control.toml (Table I + driver).

    gain_unit overrides control.toml's [gains].gain_unit: "rad" takes the printed Kp, Kd as
    Nm/rad, Nm s/rad; "deg" reads them per deg, i.e. multiplies them by 180/pi.
    Every field is checked (type, shape, range; unknown keys rejected): ConfigError with a
    one-line message naming the field and the allowed range.
    """
    plant_path = Path(plant_toml) if plant_toml else PLANT_TOML
    _validate_plant(plant_path)
    plant = _load_toml(plant_path)
    ctrl = _load_toml(Path(control_toml) if control_toml else CONTROL_TOML)
    c = validate_control(ctrl, gain_unit)
    mot, jnt = plant["motor"], plant["joint"]
    out = []
    for i in range(N_JOINTS):
        out.append(JointControlParams(
            ts_s=c["ts_s"],
            counts_per_rev=int(plant["encoder"]["counts_per_rev"]),
            kp_nm_per_rad=c["kp"][i] * c["scale"],
            kd_nms_per_rad=c["kd"][i] * c["scale"],
            l_per_s=c["l_per_s"][i],
            j_kgm2=float(mot["inertia_kgm2"][i]),
            fc_nm=float(mot["coulomb_nm"][i]),
            fs_nm=float(mot["stribeck_nm"][i]),
            b_nms_per_rad=float(mot["viscous_nms_per_rad"][i]),
            v_s_per_rad=float(mot["stribeck_vel_s_per_rad"][i]),
            mu=float(mot["stribeck_shape"][i]),
            gamma_s_per_rad=float(mot["sigmoid_gamma_s_per_rad"][i]),
            k1_nm_per_deg=float(jnt["k1_nm_per_deg"][i]),
            k3_nm_per_deg3=float(jnt["k3_nm_per_deg3"][i]),
            w=float(jnt["weight"][i]),
            psi=float(jnt["psi"][i]),
            xi=float(jnt["xi"][i]),
            eta=float(jnt["eta"][i]),
            vel_bw_rad_s=c["vel_bw_rad_s"][i],
            tau_max_nm=c["tau_max_nm"][i],
            actuation_delay_periods=c["actuation_delay_periods"],
        ))
    return out


# --- blocks -------------------------------------------------------------------------------------

def sigmoid(omega_rad_s: float, gamma_s_per_rad: float) -> float:
    """Eq. (4), 2/(1+exp(-gamma w)) - 1, evaluated as tanh(gamma w / 2): same function, no overflow."""
    return math.tanh(0.5 * gamma_s_per_rad * omega_rad_s)


def stribeck_exp(omega_rad_s: float, v_s_per_rad: float, mu: float) -> float:
    """exp(-V^-mu |w|^mu) of eq. (3). At w = 0 the limit is 0 for mu < 0 (|w|^mu -> inf), 1 for mu > 0."""
    a = abs(omega_rad_s)
    if a == 0.0:
        return 0.0 if mu < 0.0 else 1.0
    lg = mu * (math.log(a) - math.log(v_s_per_rad))   # log of V^-mu |w|^mu, no overflow of the power
    if lg > 700.0:
        return 0.0
    return math.exp(-math.exp(lg))


def friction_nm(params: JointControlParams, omega_rad_s: float) -> float:
    """Motor friction, eq. (3) with the sigmoid of eq. (4), Nm."""
    p = params
    return (sigmoid(omega_rad_s, p.gamma_s_per_rad)
            * (p.fc_nm + p.fs_nm * stribeck_exp(omega_rad_s, p.v_s_per_rad, p.mu))
            + p.b_nms_per_rad * omega_rad_s)


def alpha_nm(delta_deg: float, k1: float, k3: float) -> float:
    """Eq. (14) static stiffening spring; eq. (15) is the same cubic of x."""
    return k1 * delta_deg + k3 * delta_deg ** 3


def alpha_inv_deg(y_nm: float, k1: float, k3: float) -> float:
    """The one real root d of k1 d + k3 d^3 = y (k1 > 0, k3 >= 0): alpha^-1 of eq. (13).

    Cardano for the depressed cubic d^3 + p d - q = 0 (p = k1/k3 > 0, one real root), in the
    form u - p/(3u) with u the cube root of larger magnitude (no cancellation of two cube roots),
    then one Newton step to polish the last bits.
    """
    if y_nm == 0.0:
        return 0.0
    if k3 == 0.0:
        return y_nm / k1
    p, q = k1 / k3, y_nm / k3
    s = math.sqrt(0.25 * q * q + (p / 3.0) ** 3)
    t = 0.5 * q + math.copysign(s, q)
    u = math.copysign(abs(t) ** (1.0 / 3.0), t)
    d = u - p / (3.0 * u)
    return d - (k1 * d + k3 * d ** 3 - y_nm) / (k1 + 3.0 * k3 * d * d)


@dataclass
class InverseHysteresis:
    """Virtual sensor of joint torsion, eqs. (13)-(16): joint torque (Nm) -> torsion (deg).

    Eq. (13) solved implicitly per sample (see step()), x following eq. (16) in the torsion domain,
    dx = dD (1 - (psi sgn(dD x) + xi)|x|^eta) (rate-independent), clamped to
    +-x_sat = (psi+xi)^(-1/eta), the loading-branch bound the exact solution never leaves.
    """
    k1_nm_per_deg: float
    k3_nm_per_deg3: float
    w: float
    psi: float
    xi: float
    eta: float
    x_deg: float = 0.0
    delta_deg: float = 0.0        # D~_{k-1}, the previous output
    direction: float = 1.0        # sign of the last nonzero dD: selects the branch for the slope

    @classmethod
    def from_params(cls, p: JointControlParams) -> "InverseHysteresis":
        return cls(p.k1_nm_per_deg, p.k3_nm_per_deg3, p.w, p.psi, p.xi, p.eta)

    @property
    def x_sat_deg(self) -> float:
        return (self.psi + self.xi) ** (-1.0 / self.eta)

    def reset(self) -> None:
        self.x_deg, self.delta_deg, self.direction = 0.0, 0.0, 1.0

    def beta_nm(self) -> float:
        """Eq. (15) on the current state."""
        return alpha_nm(self.x_deg, self.k1_nm_per_deg, self.k3_nm_per_deg3)

    def branch_factor(self, direction: float) -> float:
        """dx/dD = 1 - (psi sgn(dD x) + xi)|x|^eta of eq. (16) at the current x, for a direction.

        >= 0 while |x| <= x_sat; the max() only guards against rounding at the bound.
        """
        x = self.x_deg
        s = 1.0 if direction * x > 0.0 else (-1.0 if direction * x < 0.0 else 0.0)
        return max(0.0, 1.0 - (self.psi * s + self.xi) * abs(x) ** self.eta)

    def step(self, tau_nm: float) -> float:
        """One sample of eq. (13), solved implicitly; returns D~_k in deg.

        Eq. (13) has beta(D~) inside alpha^-1: it is implicit in the torsion. Evaluating beta on
        the previous x instead (explicit) is unstable whenever (1-w)/w * dx/dD > 1, i.e. for
        w < 0.5 near x = 0 (Table II: w = 0.4, the error grows by -1.5 per sample and x chatters
        between +-x_sat). So D~_k is the root of
            F(D) = w alpha(D) + (1-w) beta(x_{k-1} + g (D - D~_{k-1})) - tau_k = 0,
        g = dx/dD of eq. (16) on x_{k-1} in the direction of the change (linearly implicit Euler of
        eq. 16 in the torsion domain). F is strictly increasing (F' >= w k1), the direction is the
        sign of F(D~_{k-1}) and the root lies in [D~_{k-1}, D~_{k-1} + |dtau| / (k1 (w + (1-w) g))]:
        a bracketed Newton iteration finds it. Then x_k = x_{k-1} + g dD, clamped to +-x_sat.
        """
        k1, k3, w = self.k1_nm_per_deg, self.k3_nm_per_deg3, self.w
        x0, d0 = self.x_deg, self.delta_deg
        dtau = tau_nm - (w * alpha_nm(d0, k1, k3) + (1.0 - w) * alpha_nm(x0, k1, k3))
        if dtau == 0.0:
            return d0
        direction = 1.0 if dtau > 0.0 else -1.0
        g = self.branch_factor(direction)
        a = x0 - g * d0
        lo, hi = d0, d0 + dtau / (k1 * (w + (1.0 - w) * g))
        if lo > hi:
            lo, hi = hi, lo
        d = d0
        for _ in range(60):
            xx = a + g * d
            f = w * alpha_nm(d, k1, k3) + (1.0 - w) * alpha_nm(xx, k1, k3) - tau_nm
            fp = w * (k1 + 3.0 * k3 * d * d) + (1.0 - w) * (k1 + 3.0 * k3 * xx * xx) * g
            if f > 0.0:
                hi = d
            elif f < 0.0:
                lo = d
            else:
                break
            dn = d - f / fp
            if not (lo < dn < hi):           # Newton left the bracket: bisect
                dn = 0.5 * (lo + hi)
            if dn == d:
                break
            d = dn
        xs = self.x_sat_deg
        self.x_deg = min(max(x0 + g * (d - d0), -xs), xs)
        if d != d0:
            self.direction = direction
        self.delta_deg = d
        return d

    def slope_deg_per_nm(self, direction: float | None = None) -> float:
        """dD/dtau on the current branch of the continuous model (for eq. (6)'s d chi^-1 / d tau).

        tau = w alpha(D) + (1-w) beta(x) with dx/dD = 1 - (psi sgn(dD x) + xi)|x|^eta, so
        dtau/dD = w alpha'(D) + (1-w) beta'(x) dx/dD. direction: +1 loading, -1 unloading;
        default the direction of the last change.
        """
        d = self.direction if direction is None else (1.0 if direction >= 0.0 else -1.0)
        x, dl, k1, k3 = self.x_deg, self.delta_deg, self.k1_nm_per_deg, self.k3_nm_per_deg3
        s = 1.0 if d * x > 0.0 else (-1.0 if d * x < 0.0 else 0.0)
        dx_dd = 1.0 - (self.psi * s + self.xi) * abs(x) ** self.eta
        dtau_dd = self.w * (k1 + 3.0 * k3 * dl * dl) + (1.0 - self.w) * (k1 + 3.0 * k3 * x * x) * dx_dd
        return 1.0 / dtau_dd


# --- the joint step -------------------------------------------------------------------------------

@dataclass
class JointInputs:
    enc_count: int           # encoder count c_k
    pos_ref_rad: float       # theta_r (Control I full) or q_r
    vel_ref_rad_s: float     # its derivative
    tau_ff_nm: float         # host feed-forward: u_r (8) or u~_r (27)
    mode: Mode


@dataclass
class JointOutputs:
    tau_cmd_nm: float        # saturated u_k, applied with the actuation delay
    theta_rad: float         # decoded motor angle
    omega_rad_s: float       # PLL velocity for the PD, vel + 2 bw e (ARCHITECTURE.md step 2)
    tau_obs_nm: float        # observer residual r_k, eqs. (10)-(12)
    torsion_est_deg: float   # virtual-sensor torsion D~_k, eq. (13)
    saturated: bool          # u_k was clipped to +-tau_max


@dataclass
class JointState:
    started: bool = False
    pll_pos_rad: float = 0.0
    pll_vel_rad_s: float = 0.0
    omega_prev_rad_s: float = 0.0    # omega_obs_{k-1}: the friction in (10) is evaluated on it
    p_obs_nms: float = 0.0           # p~, generalized-momentum estimate, eq. (10)
    r_prev_nm: float = 0.0           # r_{k-1}
    # u_hist[i] = u_{k-1-i}; u_hist[d] is the torque applied during the last period
    u_hist_nm: list[float] = field(default_factory=list)
    hyst: InverseHysteresis | None = None

    @classmethod
    def initial(cls, params: JointControlParams) -> "JointState":
        return cls(u_hist_nm=[0.0] * (params.actuation_delay_periods + 1),
                   hyst=InverseHysteresis.from_params(params))


def step(params: JointControlParams, state: JointState, inputs: JointInputs) -> JointOutputs:
    """One control period of one joint, ARCHITECTURE.md steps 1-6 in order. Mutates state."""
    p, st = params, state
    if st.hyst is None or len(st.u_hist_nm) != p.actuation_delay_periods + 1:
        fresh = JointState.initial(p)
        st.u_hist_nm, st.hyst = fresh.u_hist_nm, fresh.hyst
    mode = Mode(inputs.mode)
    # 1. encoder count -> motor angle
    theta = inputs.enc_count * (2.0 * math.pi / p.counts_per_rev)
    # 2. PLL velocity estimator (second-order tracking loop)
    if not st.started:
        st.pll_pos_rad, st.pll_vel_rad_s = theta, 0.0
        e = 0.0
    else:
        st.pll_pos_rad += p.ts_s * st.pll_vel_rad_s
        e = theta - st.pll_pos_rad
        st.pll_pos_rad += p.ts_s * 2.0 * p.vel_bw_rad_s * e
        st.pll_vel_rad_s += p.ts_s * p.vel_bw_rad_s ** 2 * e
    # The integrator state lags by 2a/bw under an acceleration a (10 ms at 200 rad/s): smooth enough
    # for the observer, whose own lag 1/L is as long, but too late for the Kd term. The derivative of
    # the position estimate, vel + 2 bw e, has no steady lag under constant acceleration.
    omega_obs = st.pll_vel_rad_s
    omega = st.pll_vel_rad_s + 2.0 * p.vel_bw_rad_s * e
    # 3. momentum observer (10)-(12), explicit Euler on the previous residual
    if not st.started:
        st.p_obs_nms = p.j_kgm2 * omega_obs
    else:
        u_applied = st.u_hist_nm[p.actuation_delay_periods]
        st.p_obs_nms += p.ts_s * (u_applied - friction_nm(p, st.omega_prev_rad_s) - st.r_prev_nm)
    r = p.l_per_s * (st.p_obs_nms - p.j_kgm2 * omega_obs)
    # 4. virtual sensor (13)-(16)
    delta = st.hyst.step(r)
    # 5. control law
    e = inputs.pos_ref_rad - theta
    de = inputs.vel_ref_rad_s - omega
    if mode == Mode.FF_ONLY:
        u = inputs.tau_ff_nm
    elif mode == Mode.PD:
        u = p.kp_nm_per_rad * e + p.kd_nms_per_rad * de + inputs.tau_ff_nm
    else:
        u = p.kp_nm_per_rad * (e + delta * RAD_PER_DEG) + p.kd_nms_per_rad * de + inputs.tau_ff_nm
    sat = abs(u) > p.tau_max_nm
    if sat:
        u = math.copysign(p.tau_max_nm, u)
    # 6. shift the command history
    st.u_hist_nm.insert(0, u)
    st.u_hist_nm.pop()
    st.omega_prev_rad_s, st.r_prev_nm, st.started = omega_obs, r, True
    return JointOutputs(u, theta, omega, r, delta, sat)


class JointController:
    """One joint's float driver: `.step(JointInputs) -> JointOutputs`, `.reset()`."""

    def __init__(self, params: JointControlParams):
        self.params = params
        self.state = JointState.initial(params)

    def reset(self) -> None:
        self.state = JointState.initial(self.params)

    def step(self, inputs: JointInputs) -> JointOutputs:
        return step(self.params, self.state, inputs)
