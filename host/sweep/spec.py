"""A sweep's description: a TOML file, checked field by field (ConfigError naming the field).

    spec = load_spec("host/sweep/studies/default.toml")

Layout (units in the names; host/sweep/studies/default.toml is the worked example):

    [study]
    name = "model-error"                 # the output folder out/sweep/<name>/
    seed = 20261215                      # every random draw follows from it
    configs = ["I.full", "II.FF+PD+VS"]  # or "all": the six of Sec. V and III.DOB (issue 11)
    gain_units = ["rad", "deg"]          # how Table I's gains are read: every point runs under each
    mass_convention = "equal"            # the plant's, and the controllers' model of it (paper2link only)
    robot = "paper2link"                 # or "ur5", a shipped robot, or a robot.toml path

    [thresholds]                         # where a run counts as broken down
    rms_deg = 1.0                        # worst joint's link RMS error beyond this, deg
    saturated_fraction = 0.05            # share of periods with the torque at its limit

    [[block]]                            # a set of runs
    name = "friction"
    kind = "grid"                        # every combination of the levels below
    factors = { friction_error_rel = [-0.3, -0.2, 0.2, 0.3] }

    [[block]]
    name = "all groups, 20 %"
    kind = "monte_carlo"                 # `draws` samples of the distributions below
    draws = 80
    factors = { friction_error_rel = { uniform = [-0.2, 0.2] }, ... }

    [free_fall]                          # optional: the plant-only study of Fig. 5
    mass_conventions = ["equal", "half"]
    initial_poses_deg = [[0.0, 0.0], [0.0, 45.0]]
    t_end_s = 1200.0

The factors (FACTORS below): the model errors are relative (model = Table II x (1 + e)); in a
monte_carlo block a group's distribution is drawn once per parameter of the group (so the
sensitivity of each parameter can be told apart), in a grid block one level applies to them all.
"""
from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from host.errors import ConfigError
from host.loop.closed_loop import CONFIGS

# Parameter groups of the controllers' model: the fields of JointControlParams a group scales,
# and the plant fields (section, name) that the group scales in the feed-forward's rigid-body model.
GROUPS: dict[str, tuple[str, ...]] = {
    "friction": ("fc_nm", "fs_nm", "b_nms_per_rad", "v_s_per_rad", "mu", "gamma_s_per_rad"),
    "hysteresis": ("k1_nm_per_deg", "k3_nm_per_deg3", "w", "psi", "xi", "eta"),
    "inertia": ("j_kgm2", "link_inertia_kgm2"),
    "damping": ("damping_nms_per_deg",),
}
# what each factor is, its unit, and its allowed range [lo, hi]
FACTORS: dict[str, tuple[str, float, float]] = {
    "friction_error_rel": ("model error of the motor friction (3)-(4), every parameter, 1 = 100 %", -0.9, 2.0),
    "hysteresis_error_rel": ("model error of the torsion model (14)-(16), every parameter", -0.9, 2.0),
    "inertia_error_rel": ("model error of the motor inertia J and the link inertia I", -0.9, 2.0),
    "damping_error_rel": ("the plant's joint damping D off Table II (no controller models D)", -0.9, 2.0),
    "payload_kg": ("payload on link 2 at its centre of mass, unknown to the model, kg", 0.0, 100.0),
    "encoder_bits": ("encoder resolution of plant and drivers, bit per revolution", 8, 20),
    "sample_period_s": ("control period Ts, s (a multiple of the plant's 1e-4 s step)", 2e-4, 1e-2),
    "actuation_delay_periods": ("actuation delay d, periods", 0, 8),
    "observer_l_per_s": ("momentum-observer gain L, 1/s", 1.0, 1000.0),
}
INTEGER_FACTORS = ("encoder_bits", "actuation_delay_periods")
ERROR_FACTORS = tuple(f"{g}_error_rel" for g in GROUPS)
DISTRIBUTIONS = ("uniform", "normal")
BLOCK_KINDS = ("grid", "monte_carlo")


@dataclass(frozen=True)
class Distribution:
    kind: str                   # "uniform": [low, high]; "normal": [mean, standard deviation]
    a: float
    b: float


@dataclass(frozen=True)
class Block:
    name: str
    kind: str
    factors: dict[str, tuple[float, ...] | Distribution]
    draws: int = 0


@dataclass(frozen=True)
class Thresholds:
    rms_deg: float = 1.0
    saturated_fraction: float = 0.05


@dataclass(frozen=True)
class FreeFallSpec:
    mass_conventions: tuple[str, ...]
    initial_poses_deg: tuple[tuple[float, float], ...]
    t_end_s: float


@dataclass(frozen=True)
class SweepSpec:
    name: str
    seed: int
    configs: tuple[str, ...]
    gain_units: tuple[str, ...]
    mass_convention: str
    thresholds: Thresholds
    blocks: tuple[Block, ...]
    free_fall: FreeFallSpec | None = None
    source: str = field(default="", compare=False)     # the TOML text, for the results' fingerprint
    robot: str = "paper2link"     # a shipped robot's name or a robot.toml path

    @property
    def fingerprint(self) -> str:
        """What the results depend on: a resumed sweep must have the same."""
        return hashlib.sha256(self.source.encode()).hexdigest()[:16]


def _table(raw: dict, key: str, where: str) -> dict:
    v = raw.get(key)
    if not isinstance(v, dict):
        raise ConfigError(f"{where}{key}: expected a TOML table [{where}{key}]")
    return v


def _unknown(tab: dict, allowed: tuple[str, ...], where: str) -> None:
    for k in tab:
        if k not in allowed:
            raise ConfigError(f"{where}{k}: unknown field; allowed: {', '.join(allowed)}")


def _number(v, name: str, lo: float | None = None, hi: float | None = None, integer: bool = False) -> float:
    ok_type = isinstance(v, int) if integer else isinstance(v, (int, float))
    if isinstance(v, bool) or not ok_type:
        raise ConfigError(f"{name}: expected {'an integer' if integer else 'a number'}, got {v!r}")
    if not math.isfinite(float(v)) or (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ConfigError(f"{name}: {v!r} is outside the allowed range [{lo:g}, {hi:g}]")
    return int(v) if integer else float(v)


def _factor_value(name: str, where: str, v) -> float:
    _, lo, hi = FACTORS[name]
    return _number(v, where, lo, hi, integer=name in INTEGER_FACTORS)


def _distribution(name: str, where: str, v: dict) -> Distribution:
    if len(v) != 1 or next(iter(v)) not in DISTRIBUTIONS:
        raise ConfigError(f"{where}: expected one of {{uniform = [low, high]}} or {{normal = [mean, sd]}}, got {v!r}")
    kind, ab = next(iter(v.items()))
    if not isinstance(ab, list) or len(ab) != 2:
        raise ConfigError(f"{where}.{kind}: expected two numbers, got {ab!r}")
    if name in INTEGER_FACTORS:
        raise ConfigError(f"{where}: {name} is an integer factor: give its levels in a grid block")
    _, lo, hi = FACTORS[name]
    if kind == "uniform":
        a, b = (_number(x, f"{where}.uniform[{i}]", lo, hi) for i, x in enumerate(ab))
        if a > b:
            raise ConfigError(f"{where}.uniform: low {a} > high {b}")
    else:
        a = _number(ab[0], f"{where}.normal[0]", lo, hi)
        b = _number(ab[1], f"{where}.normal[1]", 0.0, hi - lo)
    return Distribution(kind, a, b)


def _block(i: int, raw) -> Block:
    where = f"block[{i}]."
    if not isinstance(raw, dict):
        raise ConfigError(f"block[{i}]: expected a table [[block]]")
    _unknown(raw, ("name", "kind", "factors", "draws"), where)
    name = raw.get("name", f"block{i}")
    if not isinstance(name, str) or not name or "/" in name:
        raise ConfigError(f"{where}name: expected a non-empty string without '/', got {name!r}")
    kind = raw.get("kind")
    if kind not in BLOCK_KINDS:
        raise ConfigError(f"{where}kind: {kind!r} is not one of {', '.join(BLOCK_KINDS)}")
    facs = _table(raw, "factors", where)
    out: dict = {}
    for fname, v in facs.items():
        fw = f"{where}factors.{fname}"
        if fname not in FACTORS:
            raise ConfigError(f"{fw}: unknown factor; allowed: {', '.join(FACTORS)}")
        if kind == "grid":
            levels = v if isinstance(v, list) else [v]
            if not levels:
                raise ConfigError(f"{fw}: expected at least one level")
            out[fname] = tuple(_factor_value(fname, f"{fw}[{j}]", x) for j, x in enumerate(levels))
        elif isinstance(v, dict):
            out[fname] = _distribution(fname, fw, v)
        else:
            out[fname] = (_factor_value(fname, fw, v),)       # a fixed value in a Monte-Carlo block
    draws = 0
    if kind == "monte_carlo":
        draws = int(_number(raw.get("draws"), f"{where}draws", 1, 100000, integer=True))
    elif "draws" in raw:
        raise ConfigError(f"{where}draws: only a monte_carlo block has draws")
    return Block(name=name, kind=kind, factors=out, draws=draws)


def _free_fall(raw: dict) -> FreeFallSpec:
    where = "free_fall."
    _unknown(raw, ("mass_conventions", "initial_poses_deg", "t_end_s"), where)
    mc = raw.get("mass_conventions", ["equal", "half"])
    if not isinstance(mc, list) or not mc or any(m not in ("equal", "half") for m in mc):
        raise ConfigError(f"{where}mass_conventions: expected a list of 'equal' and/or 'half', got {mc!r}")
    poses = raw.get("initial_poses_deg", [[0.0, 0.0]])
    if not isinstance(poses, list) or not poses:
        raise ConfigError(f"{where}initial_poses_deg: expected a list of [q1, q2] in deg")
    out = []
    for i, p in enumerate(poses):
        if not isinstance(p, list) or len(p) != 2:
            raise ConfigError(f"{where}initial_poses_deg[{i}]: expected [q1, q2] in deg, got {p!r}")
        out.append(tuple(_number(x, f"{where}initial_poses_deg[{i}][{j}]", -180.0, 180.0) for j, x in enumerate(p)))
    t_end = _number(raw.get("t_end_s", 900.0), f"{where}t_end_s", 10.0, 1e5)
    return FreeFallSpec(tuple(mc), tuple(out), t_end)


def parse_spec(text: str, origin: str = "<spec>") -> SweepSpec:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{origin}: not valid TOML ({e})") from None
    _unknown(raw, ("study", "thresholds", "block", "free_fall"), "")
    st = _table(raw, "study", "")
    _unknown(st, ("name", "seed", "configs", "gain_units", "mass_convention", "robot"), "study.")
    name = st.get("name")
    if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
        raise ConfigError(f"study.name: expected a folder name, got {name!r}")
    seed = int(_number(st.get("seed"), "study.seed", 0, 2**63 - 1, integer=True))
    configs = st.get("configs", "all")
    configs = list(CONFIGS) if configs == "all" else configs
    if not isinstance(configs, list) or not configs or any(c not in CONFIGS for c in configs):
        raise ConfigError(f"study.configs: expected \"all\" or a list of {', '.join(CONFIGS)}; got {configs!r}")
    units = st.get("gain_units", ["rad"])
    if not isinstance(units, list) or not units or any(u not in ("rad", "deg") for u in units) \
            or len(set(units)) != len(units):
        raise ConfigError(f"study.gain_units: expected a list of 'rad' and/or 'deg' (Table I's gains per rad "
                          f"or per deg), got {units!r}")
    mass = st.get("mass_convention", "equal")
    if mass not in ("equal", "half"):
        raise ConfigError(f"study.mass_convention: {mass!r} is not one of 'equal', 'half'")
    robot = st.get("robot", "paper2link")
    if not isinstance(robot, str) or not robot:
        raise ConfigError(f"study.robot: expected a shipped robot's name or a robot.toml path, got {robot!r}")
    if robot != "paper2link" and ("mass_convention" in st or "free_fall" in raw):
        raise ConfigError(f"study.robot = {robot!r}: mass_convention and [free_fall] are the paper's arm's "
                          "(paper2link) only")
    th_raw = raw.get("thresholds", {})
    if not isinstance(th_raw, dict):
        raise ConfigError("thresholds: expected a TOML table [thresholds]")
    _unknown(th_raw, ("rms_deg", "saturated_fraction"), "thresholds.")
    th = Thresholds(rms_deg=_number(th_raw.get("rms_deg", 1.0), "thresholds.rms_deg", 1e-6, 1e6),
                    saturated_fraction=_number(th_raw.get("saturated_fraction", 0.05),
                                               "thresholds.saturated_fraction", 0.0, 1.0))
    blocks_raw = raw.get("block", [])
    if not isinstance(blocks_raw, list) or not blocks_raw:
        raise ConfigError("block: expected at least one [[block]]")
    blocks = tuple(_block(i, b) for i, b in enumerate(blocks_raw))
    names = [b.name for b in blocks]
    if len(set(names)) != len(names):
        raise ConfigError(f"block[].name: names must be unique, got {names}")
    if "free_fall" in raw and not isinstance(raw["free_fall"], dict):
        raise ConfigError("free_fall: expected a TOML table [free_fall]")
    ff = _free_fall(raw["free_fall"]) if "free_fall" in raw else None
    return SweepSpec(name=name, seed=seed, configs=tuple(configs), gain_units=tuple(units), mass_convention=mass,
                     thresholds=th, blocks=blocks, free_fall=ff, source=text, robot=robot)


def load_spec(path: str | Path) -> SweepSpec:
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{p}: sweep spec not found") from None
    return parse_spec(text, str(p))
