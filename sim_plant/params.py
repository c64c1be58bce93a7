"""Plant parameters (Table II of the paper): typed, validated, immutable.

`load_plant_params()` reads `sim_plant/robots/paper2link/plant.toml` (or another file of the same layout),
checks every field and returns a frozen `PlantParams`. Every constructor validates, so a
`dataclasses.replace(...)` or `PlantParams.with_overrides(...)` copy is checked as well.

Per-joint quantities are read-only float64 numpy arrays of shape (2,) ([joint 1, joint 2]), so
that host code can do vector arithmetic on them without accidentally mutating shared parameters.

Units are in the field names (see ARCHITECTURE.md): the transmission quantities (torsion,
hysteresis state, K1, K3, D) are in deg as Table II gives them; everything else is SI.

`pack()` flattens the parameters into one float64 array for the numba kernels; the `P_*` offsets
below are its layout (immutable module constants, not state).
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Mapping

import numpy as np

DEFAULT_PARAMS_PATH = Path(__file__).with_name("robots") / "paper2link" / "plant.toml"
MASS_CONVENTIONS = ("equal", "half")
N_JOINTS = 2


class ParameterError(ValueError):
    """A plant parameter is missing, of the wrong type or shape, or out of its allowed range."""


# ---------------------------------------------------------------------------------------------
# field checks: each raises ParameterError with a one-line message naming the field and the range

def _scalar(name: str, value: Any, lo: float | None = None, hi: float | None = None,
            lo_open: bool = True, hi_open: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{name}: expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    _check_range(name, v, lo, hi, lo_open, hi_open)
    return v


def in_range(v: float, lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> bool:
    """v finite and within the bounds (None: unbounded; open or closed at each end)."""
    if not math.isfinite(v):
        return False
    if lo is not None and (v <= lo if lo_open else v < lo):
        return False
    return hi is None or (v < hi if hi_open else v <= hi)


def _check_range(name: str, v: float, lo: float | None, hi: float | None,
                 lo_open: bool, hi_open: bool) -> None:
    if not in_range(v, lo, hi, lo_open, hi_open):
        lb = "(-inf" if lo is None else ("(" if lo_open else "[") + f"{lo:g}"
        ub = "inf)" if hi is None else f"{hi:g}" + (")" if hi_open else "]")
        raise ParameterError(f"{name}: {v!r} is outside the allowed range {lb}, {ub}")


def _per_joint(name: str, value: Any, lo: float | None = None, hi: float | None = None,
               lo_open: bool = True, hi_open: bool = True, n: int | None = N_JOINTS) -> np.ndarray:
    """One number per joint: exactly n of them, or (n None: the n-joint arms of sim_plant.robot,
    whose loader checks the count against the URDF) any nonzero count."""
    want = "[joint 1, joint 2]" if n == N_JOINTS else "one per joint"
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected {n or 'some'} numbers {want}, got {value!r}") from None
    shape_ok = arr.shape == (n,) if n is not None else (arr.ndim == 1 and arr.size > 0)
    if not shape_ok or (isinstance(value, (list, tuple)) and any(isinstance(v, bool) for v in value)):
        raise ParameterError(f"{name}: expected {n or 'some'} numbers {want}, got {value!r}")
    for i, v in enumerate(arr):
        _check_range(f"{name}[{i}]", float(v), lo, hi, lo_open, hi_open)
    arr.setflags(write=False)
    return arr


class _Section:
    """Value equality for frozen sections holding numpy arrays (the generated __eq__ would
    compare arrays element-wise and fail on truth testing)."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name))
                   for f in dataclasses.fields(self))

    __hash__ = None  # type: ignore[assignment]  # holds arrays: not hashable

    # how many numbers a per-joint field holds: the paper's arm 2; None for ArmMotorParams and
    # ArmJointParams, the n-joint arms of sim_plant.robot (whose loader matches n to the URDF)
    _n_joints: ClassVar[int | None] = N_JOINTS

    def _per_joint(self, name: str, value: Any, lo: float | None = None, hi: float | None = None,
                   lo_open: bool = True, hi_open: bool = True) -> np.ndarray:
        return _per_joint(name, value, lo, hi, lo_open, hi_open, n=self._n_joints)


def _set(obj: object, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)  # frozen dataclass: normalise in __post_init__


# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class LinkParams(_Section):
    """Rigid links, Section V: l1 = l2 = l, c1 = c2 = com_ratio*l, I1 = I2 = I."""
    mass_kg: float
    length_m: float
    com_ratio: float
    inertia_kgm2: float
    gravity_m_s2: float
    mass_convention: str = "equal"

    def __post_init__(self) -> None:
        _set(self, "mass_kg", _scalar("links.mass_kg", self.mass_kg, 0.0))
        _set(self, "length_m", _scalar("links.length_m", self.length_m, 0.0))
        _set(self, "com_ratio", _scalar("links.com_ratio", self.com_ratio, 0.0, 1.0, True, False))
        _set(self, "inertia_kgm2", _scalar("links.inertia_kgm2", self.inertia_kgm2, 0.0, lo_open=False))
        _set(self, "gravity_m_s2", _scalar("links.gravity_m_s2", self.gravity_m_s2, 0.0, lo_open=False))
        if self.mass_convention not in MASS_CONVENTIONS:
            raise ParameterError(f"links.mass_convention: {self.mass_convention!r} is not one of "
                                 f"{', '.join(repr(c) for c in MASS_CONVENTIONS)}")

    @property
    def masses_kg(self) -> tuple[float, float]:
        """(m1, m2): "equal" m1 = m2 = m; "half" m1 = m, m2 = m/2 (the paper's stated m1 = 2 m2 = m)."""
        m = self.mass_kg
        return (m, m) if self.mass_convention == "equal" else (m, 0.5 * m)

    @property
    def com_m(self) -> float:
        """c1 = c2, distance of each link's centre of mass from its joint axis, m."""
        return self.com_ratio * self.length_m


@dataclass(frozen=True, eq=False)
class MotorParams(_Section):
    """Motor drives, eqs. (2)-(4), reflected through the gear."""
    inertia_kgm2: np.ndarray
    coulomb_nm: np.ndarray
    stribeck_nm: np.ndarray
    viscous_nms_per_rad: np.ndarray
    stribeck_vel_s_per_rad: np.ndarray
    stribeck_shape: np.ndarray
    sigmoid_gamma_s_per_rad: np.ndarray

    def __post_init__(self) -> None:
        _set(self, "inertia_kgm2", self._per_joint("motor.inertia_kgm2", self.inertia_kgm2, 0.0))
        _set(self, "coulomb_nm", self._per_joint("motor.coulomb_nm", self.coulomb_nm, 0.0, lo_open=False))
        _set(self, "stribeck_nm", self._per_joint("motor.stribeck_nm", self.stribeck_nm, 0.0, lo_open=False))
        _set(self, "viscous_nms_per_rad",
             self._per_joint("motor.viscous_nms_per_rad", self.viscous_nms_per_rad, 0.0, lo_open=False))
        _set(self, "stribeck_vel_s_per_rad",
             self._per_joint("motor.stribeck_vel_s_per_rad", self.stribeck_vel_s_per_rad, 0.0))
        mu = self._per_joint("motor.stribeck_shape", self.stribeck_shape)
        if np.any(mu == 0.0):
            raise ParameterError(f"motor.stribeck_shape: {mu.tolist()} must be nonzero (eq. 3: mu != 0)")
        _set(self, "stribeck_shape", mu)
        _set(self, "sigmoid_gamma_s_per_rad",
             self._per_joint("motor.sigmoid_gamma_s_per_rad", self.sigmoid_gamma_s_per_rad, 0.0))


@dataclass(frozen=True, eq=False)
class JointParams(_Section):
    """Transmission, eqs. (14)-(16) plus the joint damping of Section V; torsion in deg."""
    damping_nms_per_deg: np.ndarray
    k1_nm_per_deg: np.ndarray
    k3_nm_per_deg3: np.ndarray
    weight: np.ndarray
    psi: np.ndarray
    xi: np.ndarray
    eta: np.ndarray

    def __post_init__(self) -> None:
        _set(self, "damping_nms_per_deg",
             self._per_joint("joint.damping_nms_per_deg", self.damping_nms_per_deg, 0.0, lo_open=False))
        _set(self, "k1_nm_per_deg", self._per_joint("joint.k1_nm_per_deg", self.k1_nm_per_deg, 0.0))
        _set(self, "k3_nm_per_deg3", self._per_joint("joint.k3_nm_per_deg3", self.k3_nm_per_deg3, 0.0, lo_open=False))
        # w = 1 (purely elastic) is allowed for the energy tests; the paper requires 0 < w < 1
        # only for the inverse model (13), which divides by w.
        _set(self, "weight", self._per_joint("joint.weight", self.weight, 0.0, 1.0, True, False))
        psi = self._per_joint("joint.psi", self.psi, 0.0, lo_open=False)
        xi = self._per_joint("joint.xi", self.xi)
        _set(self, "psi", psi)
        _set(self, "xi", xi)
        # psi + xi > 0 bounds the loading branch at x_sat = (psi + xi)^(-1/eta)
        if np.any(psi + xi <= 0.0):
            raise ParameterError(f"joint.psi + joint.xi: {(psi + xi).tolist()} must be > 0 (bounded hysteresis state)")
        _set(self, "eta", self._per_joint("joint.eta", self.eta, 0.0))

    @property
    def x_sat_deg(self) -> np.ndarray:
        """Bound of the hysteresis state on a monotone branch, (psi + xi)^(-1/eta), deg."""
        return (self.psi + self.xi) ** (-1.0 / self.eta)


class ArmMotorParams(MotorParams):
    """MotorParams of an n-joint arm (sim_plant.robot): the same fields, checks and units, n numbers each."""
    _n_joints = None


class ArmJointParams(JointParams):
    """JointParams of an n-joint arm (sim_plant.robot): the same fields, checks and units, n numbers each."""
    _n_joints = None


@dataclass(frozen=True, eq=False)
class EncoderParams(_Section):
    counts_per_rev: int = 16384

    def __post_init__(self) -> None:
        v = self.counts_per_rev
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
            raise ParameterError(f"encoder.counts_per_rev: {v!r} must be a positive integer")
        _set(self, "counts_per_rev", int(v))


_SECTIONS: dict[str, type] = {"links": LinkParams, "motor": MotorParams, "joint": JointParams,
                              "encoder": EncoderParams}


@dataclass(frozen=True, eq=False)
class PlantParams(_Section):
    links: LinkParams
    motor: MotorParams
    joint: JointParams
    encoder: EncoderParams = field(default_factory=EncoderParams)

    def __post_init__(self) -> None:
        for name, cls in _SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ParameterError(f"{name}: expected {cls.__name__}, got {type(getattr(self, name)).__name__}")

    def with_overrides(self, **sections: Mapping[str, Any]) -> "PlantParams":
        """A validated copy with some fields replaced, by section:
        `p.with_overrides(joint={"weight": [1, 1], "damping_nms_per_deg": [0, 0]})`."""
        changes: dict[str, Any] = {}
        for name, fields in sections.items():
            if name not in _SECTIONS:
                raise ParameterError(f"{name}: unknown section; allowed: {', '.join(_SECTIONS)}")
            changes[name] = _replace_checked(getattr(self, name), name, fields)
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """Plain-python view (lists for arrays), e.g. for writing run metadata."""
        out: dict[str, dict[str, Any]] = {}
        for name in _SECTIONS:
            sec = getattr(self, name)
            out[name] = {f.name: (v.tolist() if isinstance(v := getattr(sec, f.name), np.ndarray) else v)
                         for f in dataclasses.fields(sec)}
        return out


def _replace_checked(section: Any, name: str, fields: Mapping[str, Any]) -> Any:
    known = {f.name for f in dataclasses.fields(section)}
    unknown = set(fields) - known
    if unknown:
        raise ParameterError(f"{name}.{sorted(unknown)[0]}: unknown field; allowed: {', '.join(sorted(known))}")
    return dataclasses.replace(section, **fields)


def _build_section(name: str, raw: Any) -> Any:
    cls = _SECTIONS[name]
    if not isinstance(raw, dict):
        raise ParameterError(f"{name}: expected a TOML table [{name}]")
    known = {f.name for f in dataclasses.fields(cls)}
    required = {f.name for f in dataclasses.fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
    unknown = set(raw) - known
    if unknown:
        raise ParameterError(f"{name}.{sorted(unknown)[0]}: unknown field; allowed: {', '.join(sorted(known))}")
    missing = required - set(raw)
    if missing:
        raise ParameterError(f"{name}.{sorted(missing)[0]}: missing")
    return cls(**raw)


def load_plant_params(path: str | Path | None = None) -> PlantParams:
    """Read and validate a plant TOML file (default: the packaged Table II file)."""
    p = DEFAULT_PARAMS_PATH if path is None else Path(path)
    try:
        with p.open("rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"{p}: parameter file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{p}: not valid TOML ({exc})") from None
    unknown = set(raw) - set(_SECTIONS)
    if unknown:
        raise ParameterError(f"{sorted(unknown)[0]}: unknown section; allowed: {', '.join(_SECTIONS)}")
    for name in ("links", "motor", "joint"):
        if name not in raw:
            raise ParameterError(f"{name}: missing section [{name}] in {p}")
    sections = {name: _build_section(name, raw[name]) for name in _SECTIONS if name in raw}
    return PlantParams(**sections)


# ---------------------------------------------------------------------------------------------
# flat packing for the numba kernels: scalars first, then each per-joint quantity as 2 entries

P_M1, P_M2, P_L, P_LC, P_I, P_G = range(6)
_PER_JOINT_ORDER = (
    ("motor", "inertia_kgm2"), ("motor", "coulomb_nm"), ("motor", "stribeck_nm"),
    ("motor", "viscous_nms_per_rad"), ("motor", "stribeck_vel_s_per_rad"), ("motor", "stribeck_shape"),
    ("motor", "sigmoid_gamma_s_per_rad"),
    ("joint", "damping_nms_per_deg"), ("joint", "k1_nm_per_deg"), ("joint", "k3_nm_per_deg3"),
    ("joint", "weight"), ("joint", "psi"), ("joint", "xi"), ("joint", "eta"),
)
(P_J, P_FC, P_FS, P_B, P_V, P_MU, P_GAMMA,
 P_DMP, P_K1, P_K3, P_W, P_PSI, P_XI, P_ETA) = range(6, 6 + 2 * len(_PER_JOINT_ORDER), 2)
# the test fixture the arm is mounted in (Plant(fixture=...)): the last entry, set by the Plant
P_FIXTURE = 6 + 2 * len(_PER_JOINT_ORDER)
PACKED_SIZE = P_FIXTURE + 1
FIXTURES = {"arm": 0.0, "clamped": 1.0, "decoupled": 2.0}


def pack(params: PlantParams) -> np.ndarray:
    """Flat float64 array for the kernels; entry P_X + i is quantity X of joint i."""
    m1, m2 = params.links.masses_kg
    lk = params.links
    head = [m1, m2, lk.length_m, lk.com_m, lk.inertia_kgm2, lk.gravity_m_s2]
    per_joint = [getattr(getattr(params, sec), name) for sec, name in _PER_JOINT_ORDER]
    out = np.concatenate([np.array(head, dtype=np.float64), *per_joint, [FIXTURES["arm"]]])
    assert out.shape == (PACKED_SIZE,)
    return out
