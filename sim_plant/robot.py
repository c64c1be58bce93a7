"""A serial arm from a URDF with the project's flexible joint per axis: the robot description.

A robot is a folder sim_plant/robots/NAME/ with robot.toml:

    [robot]
    urdf = "paper2link.urdf"                 # a path relative to robot.toml, or
    # urdf_package = "example-robot-data"    #   a file of an installed Python package (its
    # urdf_path = "cmeel.prefix/share/..."   #   distribution's own file list finds it)
    gravity_m_s2 = [0.0, -9.8, 0.0]          # gravity in the URDF's base frame, m/s^2
    transmission = "plant.toml" # the [motor], [joint], [encoder] tables of that file, or
    # [motor], [joint], [encoder] here, one number per joint (the fields and units of plant.toml)

The rigid links come from the URDF through Pinocchio (fixed joints merged into their parent
body); every moving joint must be a one-axis revolute joint (nq = nv = 1). The per-joint motor
(eqs. 2-4) and transmission (eqs. 14-16 + damping) follow the joints in the URDF's order.

`KinematicTree` holds what the compiled dynamics (sim_plant.dynamics) need, extracted once
from the Pinocchio model: per joint the parent, the placement in the parent's frame, the axis,
and the body's mass, centre of mass and inertia about it.
"""
from __future__ import annotations

import dataclasses
import importlib.metadata
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from sim_plant.params import ArmJointParams, ArmMotorParams, EncoderParams, ParameterError

ROBOTS_DIR = Path(__file__).resolve().parent / "robots"
_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
_TRANSMISSION_SECTIONS = ("motor", "joint", "encoder")


@dataclass(frozen=True, eq=False)
class KinematicTree:
    """Model constants for the compiled rigid-body terms; arrays are per moving joint i (0-based).

    parent[i]          index of the parent joint, -1 for the base
    rot[i], trans[i]   placement of joint i's frame in its parent's frame (child = R x + p)
    axis[i]            unit rotation axis in joint i's frame
    mass_kg[i], com_m[i], inertia_kgm2[i]   body i: mass, centre of mass in its frame, inertia
                       about the centre of mass (3x3)
    gravity_m_s2       gravity in the base frame (3,)
    """
    parent: np.ndarray
    rot: np.ndarray
    trans: np.ndarray
    axis: np.ndarray
    mass_kg: np.ndarray
    com_m: np.ndarray
    inertia_kgm2: np.ndarray
    gravity_m_s2: np.ndarray

    @property
    def n_joints(self) -> int:
        return int(self.parent.shape[0])


@dataclass(frozen=True, eq=False)
class Robot:
    """A robot: its name, the URDF, the Pinocchio model, the constants, the per-joint drive."""
    name: str
    urdf_path: Path | None           # None: a model built in memory (sim_plant.paper_urdf.paper_robot)
    joint_names: tuple[str, ...]
    model: Any                      # pinocchio.Model (gravity set from robot.toml)
    tree: KinematicTree
    motor: ArmMotorParams
    joint: ArmJointParams
    encoder: EncoderParams

    @property
    def n_joints(self) -> int:
        return self.tree.n_joints

    def with_payload(self, payload_kg: float) -> "Robot":
        """The robot with a point mass at the last link's centre of mass (its inertia about that
        centre unchanged): what the robustness sweeps add to the plant and not to the model. Only
        the kinematic tree, which the plant and the feed-forward read, carries it; `model` (the
        Pinocchio model: the tests' reference, the URDF's effort limits) stays the URDF's."""
        if not (math.isfinite(payload_kg) and payload_kg >= 0.0):
            raise ParameterError(f"payload_kg: {payload_kg!r} must be a non-negative number of kg")
        if payload_kg == 0.0:
            return self
        mass = self.tree.mass_kg.copy()
        mass[-1] += payload_kg
        return dataclasses.replace(self, tree=dataclasses.replace(self.tree, mass_kg=mass))

    def with_link_inertia(self, factor: float) -> "Robot":
        """Every body's rotational inertia about its centre of mass times factor (the masses and
        the centres unchanged): the sweeps' link-inertia model error. The tree only, as with_payload."""
        if not (math.isfinite(factor) and factor > 0.0):
            raise ParameterError(f"link inertia factor: {factor!r} must be a positive number")
        return dataclasses.replace(self, tree=dataclasses.replace(self.tree, inertia_kgm2=self.tree.inertia_kgm2 * factor))

    def with_drive(self, motor: ArmMotorParams | None = None, joint: ArmJointParams | None = None,
                   encoder: EncoderParams | None = None) -> "Robot":
        """The robot with another drive (checked per joint as robot.toml's)."""
        motor, joint, encoder = motor or self.motor, joint or self.joint, encoder or self.encoder
        _check_drive(self.n_joints, self.name, motor, joint)
        return dataclasses.replace(self, motor=motor, joint=joint, encoder=encoder)


def _check_drive(n_joints: int, where: str, motor: ArmMotorParams, joint: ArmJointParams) -> None:
    """One number per joint in every drive field: ParameterError naming the first that has not."""
    for sec_name, obj in (("motor", motor), ("joint", joint)):
        for f, v in vars(obj).items():
            if v.shape != (n_joints,):
                raise ParameterError(f"{sec_name}.{f}: expected {n_joints} numbers (one per joint of "
                                     f"{where}), got {v.tolist()}")


def robot_from_model(name: str, urdf_path: Path | None, model: Any, motor: ArmMotorParams,
                     joint: ArmJointParams, encoder: EncoderParams) -> Robot:
    """A Robot of a Pinocchio model (gravity set) and one drive per moving joint, checked."""
    tree = extract_tree(model)
    _check_drive(tree.n_joints, urdf_path.name if urdf_path else name, motor, joint)
    return Robot(name=name, urdf_path=urdf_path, joint_names=tuple(model.names[1:]), model=model, tree=tree,
                 motor=motor, joint=joint, encoder=encoder)


def _read_toml(path: Path) -> dict:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"{path}: file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML ({exc})") from None


def robot_toml_path(name_or_path: str | Path) -> Path:
    """sim_plant/robots/NAME/robot.toml for a shipped robot's name, else the path as given."""
    p = Path(name_or_path)
    if p.suffix == ".toml":
        return p
    path = ROBOTS_DIR / str(name_or_path) / "robot.toml"
    if not path.is_file():
        raise ParameterError(f"robot: {name_or_path!r} is not a shipped robot ({', '.join(shipped_robots())}) "
                             "nor a robot.toml path")
    return path


def shipped_robots() -> list[str]:
    return sorted(p.parent.name for p in ROBOTS_DIR.glob("*/robot.toml"))


def _package_file(package: str, rel: str) -> Path:
    """A file an installed distribution lists (example-robot-data ships its URDFs as data files)."""
    try:
        dist = importlib.metadata.distribution(package)
    except importlib.metadata.PackageNotFoundError:
        raise ParameterError(f"robot.urdf_package: {package!r} is not installed (requirements.txt)") from None
    for f in dist.files or ():
        if str(f) == rel:
            return Path(str(dist.locate_file(f)))
    raise ParameterError(f"robot.urdf_path: {rel!r} is not a file of {package}")


def _urdf_path(sec: dict, base: Path) -> Path:
    if "urdf" in sec:
        if "urdf_package" in sec or "urdf_path" in sec:
            raise ParameterError("robot: give urdf, or urdf_package with urdf_path, not both")
        path = (base / str(sec["urdf"])).resolve()
    elif "urdf_package" in sec and "urdf_path" in sec:
        path = _package_file(str(sec["urdf_package"]), str(sec["urdf_path"]))
    else:
        raise ParameterError("robot: missing urdf (or urdf_package and urdf_path)")
    if not path.is_file():
        raise ParameterError(f"robot.urdf: {path} not found")
    return path


def extract_tree(model: Any) -> KinematicTree:
    """The constants of a Pinocchio model whose moving joints are one-axis revolute joints."""
    n = model.njoints - 1
    parent, rot, trans, axis = np.empty(n, np.int64), np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3))
    mass, com, inertia = np.empty(n), np.empty((n, 3)), np.empty((n, 3, 3))
    for i in range(1, model.njoints):
        jm = model.joints[i]
        kind = jm.shortname()
        if jm.nq != 1 or jm.nv != 1 or jm.idx_v != i - 1:
            raise ParameterError(f"urdf: joint {model.names[i]!r} ({kind}) is not a one-axis revolute joint "
                                 "(continuous joints and multi-DoF joints are not supported)")
        if kind in _AXES:
            axis[i - 1] = _AXES[kind]
        elif kind == "JointModelRevoluteUnaligned":
            axis[i - 1] = np.asarray(jm.extract().axis, dtype=float)
        else:
            raise ParameterError(f"urdf: joint {model.names[i]!r} is {kind}; only revolute joints are supported")
        parent[i - 1] = model.parents[i] - 1
        placement = model.jointPlacements[i]
        rot[i - 1], trans[i - 1] = placement.rotation, placement.translation
        body = model.inertias[i]
        mass[i - 1], com[i - 1], inertia[i - 1] = body.mass, body.lever, body.inertia
    return KinematicTree(parent=parent, rot=rot, trans=trans, axis=axis, mass_kg=mass, com_m=com,
                         inertia_kgm2=inertia, gravity_m_s2=np.asarray(model.gravity.linear, dtype=float).copy())


def _vector3(name: str, value: Any) -> np.ndarray:
    try:
        v = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        v = np.empty(0)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ParameterError(f"{name}: expected 3 finite numbers [x, y, z], got {value!r}")
    return v


def _section(cls: type, name: str, raw: Any) -> Any:
    if not isinstance(raw, dict):
        raise ParameterError(f"{name}: expected a TOML table [{name}]")
    try:
        return cls(**raw)
    except TypeError as exc:
        raise ParameterError(f"{name}: {exc}") from None


def load_robot(name_or_path: str | Path) -> Robot:
    """A shipped robot by name ("paper2link", "ur5") or a robot.toml by path, checked."""
    path = robot_toml_path(name_or_path)
    raw = _read_toml(path)
    sec = raw.get("robot")
    if not isinstance(sec, dict):
        raise ParameterError(f"{path}: missing section [robot]")
    allowed = {"urdf", "urdf_package", "urdf_path", "gravity_m_s2", "transmission", "name"}
    unknown = set(sec) - allowed
    if unknown:
        raise ParameterError(f"robot.{sorted(unknown)[0]}: unknown field; allowed: {', '.join(sorted(allowed))}")
    urdf = _urdf_path(sec, path.parent)
    model = pin.buildModelFromUrdf(str(urdf))
    model.gravity = pin.Motion(_vector3("robot.gravity_m_s2", sec.get("gravity_m_s2")), np.zeros(3))
    if "transmission" in sec:
        if any(s in raw for s in _TRANSMISSION_SECTIONS):
            raise ParameterError("robot.transmission: give the file or the [motor]/[joint]/[encoder] tables, not both")
        trans_raw = _read_toml((path.parent / str(sec["transmission"])).resolve())
    else:
        trans_raw = raw
    for s in ("motor", "joint"):
        if s not in trans_raw:
            raise ParameterError(f"{s}: missing section [{s}]")
    motor = _section(ArmMotorParams, "motor", trans_raw["motor"])
    joint = _section(ArmJointParams, "joint", trans_raw["joint"])
    encoder = _section(EncoderParams, "encoder", trans_raw.get("encoder", {}))
    return robot_from_model(str(sec.get("name", path.parent.name)), urdf, model, motor, joint, encoder)
