"""The driver's parameters: the table of firmware/include/jfw_params.def (index, name, unit, range,
default, TOML key; the C core is expanded from the same file), the dataclass derived from it, and
the loader of plant.toml + control.toml with one-line errors naming the TOML key and the range.

    jp = load_joint_params()[0]          # joint 1, Table I/II
    PARAM_TABLE[2].name, PARAM_TABLE[2].unit, PARAM_TABLE[2].max  # 'kp_nm_per_rad', 'Nm/rad', 2047.0
"""
from __future__ import annotations

import ast
import dataclasses
import functools
import math
import re
import tomllib
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

from host.canbus import dbc
from host.errors import ConfigError
from host.paths import CONTROL_TOML, FIRMWARE, PARAMS_DEF, PLANT_TOML
from sim_plant.params import ParameterError, in_range, load_plant_params

N_JOINTS = 2
DEG_PER_RAD = 180.0 / math.pi
MICRO = 1_000_000


# --- the table --------------------------------------------------------------------------------

@dataclass(frozen=True)
class ParamSpec:
    """One line of jfw_params.def; the range and the default in micro-units as the C core has them."""
    index: int
    name: str
    unit: str
    min_micro: int
    max_micro: int
    integer: bool
    default_micro: int | None
    toml_key: str           # where the host reads it ("" for the limits the rig sets per mode)

    @property
    def min(self) -> float:
        return self.min_micro / MICRO

    @property
    def max(self) -> float:
        return self.max_micro / MICRO


def _header_int(name: str) -> int:
    m = re.search(rf"^#define\s+{name}\s+(\d+)", (FIRMWARE / "include" / "jointfw.h").read_text(), re.M)
    if m is None:
        raise RuntimeError(f"jointfw.h defines no {name}")
    return int(m.group(1))


def _eval_micro(expr: str, names: dict[str, int]) -> int | None:
    """An integer constant expression of the table (literals, JFW_M, JFW_MAX_DELAY, + - *)."""
    expr = re.sub(r"(\d+)LL\b", r"\1", expr.strip())
    if expr == "JFW_NO_DEFAULT":
        return None

    def ev(n: ast.AST) -> int:
        if isinstance(n, ast.Expression):
            return ev(n.body)
        if isinstance(n, ast.Constant) and type(n.value) is int:
            return n.value
        if isinstance(n, ast.Name) and n.id in names:
            return names[n.id]
        if isinstance(n, ast.UnaryOp) and isinstance(n.op, (ast.USub, ast.UAdd)):
            v = ev(n.operand)
            return -v if isinstance(n.op, ast.USub) else v
        if isinstance(n, ast.BinOp) and isinstance(n.op, (ast.Add, ast.Sub, ast.Mult)):
            a, b = ev(n.left), ev(n.right)
            return a + b if isinstance(n.op, ast.Add) else (a - b if isinstance(n.op, ast.Sub) else a * b)
        raise ValueError(f"jfw_params.def: not a constant expression of the table: {expr!r}")
    return ev(ast.parse(expr, mode="eval"))


def _split_args(s: str) -> list[str]:
    out, depth, cur, in_str = [], 0, "", False
    for ch in s:
        if ch == '"':
            in_str = not in_str
        elif not in_str and ch == "(":
            depth += 1
        elif not in_str and ch == ")":
            depth -= 1
        if ch == "," and depth == 0 and not in_str:
            out.append(cur.strip())
            cur = ""
        else:
            cur += ch
    out.append(cur.strip())
    return out


@functools.cache
def param_table(path: Path = PARAMS_DEF) -> tuple[ParamSpec, ...]:
    """The rows of jfw_params.def in index order."""
    text = re.sub(r"/\*.*?\*/", "", path.read_text(), flags=re.S)
    names = {"JFW_M": MICRO, "JFW_MAX_DELAY": _header_int("JFW_MAX_DELAY")}
    rows = []
    for i, m in enumerate(re.finditer(r"^\s*JFW_PARAM\((.*)\)\s*$", text, re.M)):
        a = _split_args(m.group(1))
        if len(a) != 7:
            raise ValueError(f"{path}: row {i}: 7 columns expected, got {len(a)}: {m.group(0).strip()}")
        rows.append(ParamSpec(index=i, name=a[0], unit=a[1].strip('"'), min_micro=_eval_micro(a[2], names),
                              max_micro=_eval_micro(a[3], names), integer=a[4] == "1",
                              default_micro=_eval_micro(a[5], names), toml_key=a[6].strip('"')))
    return tuple(rows)


PARAM_TABLE = param_table()
SPEC = {p.name: p for p in PARAM_TABLE}
# The control parameters (no default in the core: the host must give them) and the limits and
# watchdog timeouts that follow them (defaults in the core, set per controller or per rig mode).
CONTROL_SPECS = tuple(p for p in PARAM_TABLE if p.default_micro is None)
CONTROL_FIELDS_C = tuple(p.name for p in CONTROL_SPECS)
LIMIT_FIELDS = tuple(p.name for p in PARAM_TABLE if p.default_micro is not None)
# Where each field of JointControlParams comes from, for error messages that name the TOML key.
TOML_KEY_OF_FIELD: dict[str, str] = {p.name: p.toml_key for p in CONTROL_SPECS}


def _x_sat_deg(self) -> float:
    """Bound of the hysteresis state on a loading branch, (psi + xi)^(-1/eta), eq. (16)."""
    return (self.psi + self.xi) ** (-1.0 / self.eta)


JointControlParams = dataclasses.make_dataclass(
    "JointControlParams",
    [(p.name, int if p.integer else float) for p in CONTROL_SPECS],
    frozen=True, namespace={"x_sat_deg": property(_x_sat_deg), "__module__": __name__,
                            "__doc__": "Everything one joint's driver step needs, field for field the "
                                       "control rows of jfw_params.def (units in the names; the "
                                       "transmission per deg, the rest SI)."})


def block_crc32(values_micro: Sequence[int]) -> int:
    """CRC-32 (IEEE, zlib's) of a parameter block: its int64 micro-unit values in index order, 8
    little-endian bytes each. What a driver reports of its held block in HEARTBEAT hb_param_crc32
    (the DBC says how), so a host can tell that a driver holds exactly what it wrote."""
    return zlib.crc32(b"".join(int(v).to_bytes(8, "little", signed=True) for v in values_micro))


# --- control.toml validation: one-line ConfigError naming the field and the allowed range -------
# The ranges are the firmware's (the table above, plus the derived checks of jfw_params_load), so
# that a file the host accepts is a block the driver accepts, and is rejected here before any
# process starts rather than by a driver over the bus.

GAIN_UNITS = ("rad", "deg")
FW_GAIN_MAX = SPEC["kp_nm_per_rad"].max               # Kp, Kd: Q20 int32 in the core, per rad
FW_L_MAX_PER_S = SPEC["l_per_s"].max                  # L: Q16, and L Ts <= 1 (observer pole >= 0)
FW_DOB_L_MAX_PER_S = SPEC["dob_l_per_s"].max          # L_d of mode PD_VS_DOB: the same format and bound
FW_TS_RANGE_S = (SPEC["ts_s"].min, SPEC["ts_s"].max)  # Ts: Q36 int32
FW_VEL_BW_MAX_RAD_S = SPEC["vel_bw_rad_s"].max        # 2 bw in Q16; and 2 bw Ts < 2, bw^2 Ts < 32768
FW_MAX_DELAY = int(SPEC["actuation_delay_periods"].max)
WIRE_TAU_MAX_NM = dbc.physical_range("TORQUE", "tau_cmd_nm")[1]   # what a TORQUE frame carries


def read_toml(path: Path) -> dict:
    """A TOML file, or ConfigError naming it (missing, not TOML)."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: parameter file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


CONTROL_FIELDS = {
    "gains": ("kp_printed", "kd_printed", "gain_unit", "observer_l_per_s", "dob_l_per_s",
              "dob_bw_rad_s"),
    "driver": ("sample_period_s", "vel_bw_rad_s", "tau_max_nm", "actuation_delay_periods"),
    "trajectory": None,               # checked by host.control.trajectory.load_trajectory_params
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
                   scale: float = 1.0, n: int = N_JOINTS) -> list[float]:
    """n numbers; the range applies to value * scale, and is reported in the file's unit."""
    if not isinstance(value, list) or len(value) != n:
        what = "[joint 1, joint 2]" if n == N_JOINTS else "one per joint"
        raise ConfigError(f"{name}: expected {n} numbers {what}, got {value!r}")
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


def validate_control(ctrl: dict, gain_unit: str | None = None, n_joints: int = N_JOINTS) -> dict:
    """Checks a parsed control.toml ([gains], [driver]; [trajectory] is host.control.trajectory's) against
    the firmware's ranges, n_joints numbers per per-joint field; returns the values as floats/ints by
    field, ConfigError otherwise."""
    gains, drv = _cfg_sections(ctrl)
    unit = gain_unit if gain_unit is not None else gains.get("gain_unit", "rad")
    if unit not in GAIN_UNITS:
        src = "--gain-unit" if gain_unit is not None else "gains.gain_unit"
        raise ConfigError(f"{src}: {unit!r} is not one of {', '.join(repr(u) for u in GAIN_UNITS)}")
    scale = DEG_PER_RAD if unit == "deg" else 1.0
    ts = _cfg_number("driver.sample_period_s", drv["sample_period_s"], *FW_TS_RANGE_S,
                     why="s; the firmware's Q36 period")
    gain_why = f"Nm/{unit}; the firmware's Kp, Kd <= {FW_GAIN_MAX:g} per rad"
    kp = _cfg_per_joint("gains.kp_printed", gains["kp_printed"], 0.0, FW_GAIN_MAX, scale=scale, why=gain_why, n=n_joints)
    kd = _cfg_per_joint("gains.kd_printed", gains["kd_printed"], 0.0, FW_GAIN_MAX, scale=scale, why=gain_why, n=n_joints)
    l_hi = min(FW_L_MAX_PER_S, 1.0 / ts)
    l_per_s = _cfg_per_joint("gains.observer_l_per_s", gains["observer_l_per_s"], 0.0, l_hi, lo_open=True,
                             why=f"1/s; L Ts <= 1 at sample_period_s = {ts:g}", n=n_joints)
    dob_bw = _cfg_per_joint("gains.dob_bw_rad_s", gains["dob_bw_rad_s"], 0.0, FW_GAIN_MAX,
                            why="rad/s; and Kp + J w_c^2, Kd + 2 J w_c <= 2047 per rad (the firmware's check)",
                            n=n_joints)
    dob_l = _cfg_per_joint("gains.dob_l_per_s", gains["dob_l_per_s"], 0.0, min(FW_DOB_L_MAX_PER_S, 1.0 / ts),
                           why=f"1/s; L_d Ts <= 1 at sample_period_s = {ts:g}", n=n_joints)
    bw_hi = min(FW_VEL_BW_MAX_RAD_S, 1.0 / ts, math.sqrt(32768.0 / ts))
    bw = _cfg_per_joint("driver.vel_bw_rad_s", drv["vel_bw_rad_s"], 0.0, bw_hi, lo_open=True, hi_open=True,
                        why=f"rad/s; the PLL gain 2 bw Ts < 2 at sample_period_s = {ts:g}", n=n_joints)
    tau = _cfg_per_joint("driver.tau_max_nm", drv["tau_max_nm"], 0.0, WIRE_TAU_MAX_NM, lo_open=True,
                         why="Nm; the TORQUE frame carries +-400 Nm", n=n_joints)
    delay = _cfg_integer("driver.actuation_delay_periods", drv["actuation_delay_periods"], 0, FW_MAX_DELAY)
    # by the TOML key that jfw_params.def names for each field (the gains per rad, as the core takes them)
    return {"driver.sample_period_s": ts,
            "gains.kp_printed": [v * scale for v in kp], "gains.kd_printed": [v * scale for v in kd],
            "gains.observer_l_per_s": l_per_s, "gains.dob_l_per_s": dob_l, "gains.dob_bw_rad_s": dob_bw,
            "driver.vel_bw_rad_s": bw, "driver.tau_max_nm": tau, "driver.actuation_delay_periods": delay}


def load_joint_params(plant_toml: str | Path | None = None, control_toml: str | Path | None = None,
                      gain_unit: str | None = None) -> list[JointControlParams]:
    """Per-joint driver parameters from plant.toml (Table II) and control.toml (Table I + driver).

    gain_unit overrides control.toml's [gains].gain_unit: "rad" takes the printed Kp, Kd as
    Nm/rad, Nm s/rad; "deg" reads them per deg, i.e. multiplies them by 180/pi.
    Every field is checked (type, shape, range; unknown keys rejected): ConfigError with a
    one-line message naming the field and the allowed range.
    """
    plant_path = Path(plant_toml) if plant_toml else PLANT_TOML
    try:
        plant = load_plant_params(plant_path)
    except ParameterError as exc:
        raise ConfigError(str(exc)) from None
    return drive_joint_params(vars(plant.motor), vars(plant.joint), plant.encoder.counts_per_rev,
                              control_toml if control_toml else CONTROL_TOML, gain_unit, n_joints=2)


def drive_joint_params(mot: Mapping, jnt: Mapping, counts_per_rev: int, control_toml: str | Path,
                       gain_unit: str | None = None, n_joints: int = 2) -> list[JointControlParams]:
    """One driver block per joint of a robot's drive ([motor], [joint] fields, a sequence each;
    the encoder's counts per revolution) and its control file's gains and driver settings, every
    field checked against the firmware's ranges: the one path of every robot (load_joint_params
    for the paper's arm from plant.toml, host.loop.runs.load_setup for any robot)."""
    c = validate_control(read_toml(Path(control_toml)), gain_unit, n_joints=n_joints)
    return joint_params_from(c, counts_per_rev, mot, jnt)


def joint_params_from(c: dict, counts_per_rev: int, mot: Mapping, jnt: Mapping) -> list[JointControlParams]:
    """One JointControlParams per joint from validate_control's values and the plant's [motor] and
    [joint] fields (plant.toml's names, a sequence per field, as many as c's per-joint lists): each
    field from where jfw_params.def's TOML key says, [encoder] being counts_per_rev."""
    plant = {"motor": mot, "joint": jnt}
    out = []
    for i in range(len(c["gains.kp_printed"])):
        kw = {}
        for p in CONTROL_SPECS:
            section, key = p.toml_key.split(".", 1)
            if section == "encoder":
                v = counts_per_rev
            elif section in plant:
                v = plant[section][key][i]
            else:
                v = c[p.toml_key][i] if isinstance(c[p.toml_key], list) else c[p.toml_key]
            kw[p.name] = int(v) if p.integer else float(v)
        out.append(JointControlParams(**kw))
        _check_dob_gains(out[-1], i)
    return out


def _check_dob_gains(jp: JointControlParams, i: int) -> None:
    """PD_VS_DOB's gains Kp + J w_c^2, Kd + 2 J w_c within the firmware's Q20 range (its derived
    check, params.c): w_c meets J, which plant.toml gives, so it is checked on the joint."""
    w = jp.dob_bw_rad_s
    hi = math.sqrt(max(0.0, FW_GAIN_MAX - jp.kp_nm_per_rad) / jp.j_kgm2)
    hi = min(hi, max(0.0, FW_GAIN_MAX - jp.kd_nms_per_rad) / (2.0 * jp.j_kgm2))
    if w > hi:
        raise ConfigError(f"gains.dob_bw_rad_s[{i}]: {w!r} is outside the allowed range [0, {hi:.6g}] "
                          f"(rad/s; Kp + J w_c^2 and Kd + 2 J w_c <= {FW_GAIN_MAX:g} per rad with J = {jp.j_kgm2:g})")
