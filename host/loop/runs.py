"""The study's runs on any robot: its setup (one type for every robot), the configurations of
Sec. V in-process, the free fall, as metrics.

Shared by `make figures` (in-process, float controllers), the HIL (same schema) and the tests.

    setup = load_setup()                      # the paper's arm (paper2link) from its plant.toml
    setup = load_setup(robot="ur5")           # any robot of sim_plant/robots/NAME (or a robot.toml)
    runs = run_configs(setup, list(CONFIGS))  # {config: RunResult}
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from host.control import fw
from host.control.feedforward import FeedForward, compute_feedforward
from host.control.jointfw import JointController
from host.control.params import JointControlParams, TOML_KEY_OF_FIELD, drive_joint_params
from host.control.trajectory import Trajectory, load_trajectory_params
from host.errors import ConfigError
from host.loop.closed_loop import CONFIGS, ControllerFactory, RunResult, run_closed_loop
from host.paths import ROBOTS
from sim_plant.paper_urdf import paper_robot
from sim_plant.params import ParameterError, PlantParams, load_plant_params
from sim_plant.plant import FreeFallResult, free_fall
from sim_plant.robot import Robot, load_robot, robot_toml_path

Progress = Callable[[str], None]
PAPER_ROBOT = "paper2link"
CONTROLLERS: dict[str, ControllerFactory] = {"float": JointController, "fixed": fw.FixedJointController}


@dataclass(frozen=True)
class StudySetup:
    """A robot, its drivers' parameters and its trajectory: what every run of the project starts
    from. `plant` is the paper arm's plant.toml the robot was made of (identification, the sweeps
    and the paper's figures vary or print its numbers); None for a robot read from its URDF."""
    robot: Robot
    joints: list[JointControlParams]
    traj: Trajectory
    plant: PlantParams | None = None

    @property
    def ts_s(self) -> float:
        return self.joints[0].ts_s

    @property
    def n_joints(self) -> int:
        return self.robot.n_joints


def paper_setup(plant: PlantParams, joints: list[JointControlParams], traj: Trajectory) -> StudySetup:
    """The paper's arm with these plant.toml numbers (a varied plant of a study)."""
    return StudySetup(robot=paper_robot(plant), joints=joints, traj=traj, plant=plant)


def control_toml_for(robot: str | Path) -> Path:
    """The control file of a robot: control.toml beside its robot.toml."""
    try:
        path = robot_toml_path(robot).parent / "control.toml"
    except ParameterError as e:
        raise ConfigError(str(e)) from None
    if not path.is_file():
        raise ConfigError(f"robot {str(robot)!r}: no control parameters ({path}); pass --control-params")
    return path


def is_paper_robot(robot: str | Path | None) -> bool:
    """The paper's arm, by name or by its robot.toml: the robot made from plant.toml."""
    if robot is None or str(robot) == PAPER_ROBOT:
        return True
    try:
        return robot_toml_path(robot).resolve().parent == (ROBOTS / PAPER_ROBOT)
    except ParameterError:
        return False


def load_setup(mass_convention: str | None = None, gain_unit: str | None = None,
               plant_toml: str | Path | None = None, control_toml: str | Path | None = None,
               robot: str | Path | None = None) -> StudySetup:
    """A robot with its control file; every field is checked here, before anything starts.

    robot None or "paper2link" (or its robot.toml): the paper's arm from plant.toml (default: the
    shipped Table II), with the two ambiguous choices of the paper overridable (mass_convention,
    gain_unit). Another shipped robot's name or a robot.toml path: the robot from its URDF and
    robot.toml. Either way its drivers and trajectory come from the control.toml beside its
    robot.toml (or control_toml), through one loader."""
    plant = None
    if is_paper_robot(robot):
        try:
            plant = load_plant_params(plant_toml)
        except ParameterError as e:
            raise ConfigError(str(e)) from None
        if mass_convention is not None:
            plant = plant.with_overrides(links={"mass_convention": mass_convention})
        r = paper_robot(plant)
    else:
        if plant_toml is not None or mass_convention is not None:
            raise ConfigError("--robot brings its own plant (robot.toml): --plant-params and --mass-convention "
                              "are the paper's arm's")
        try:
            r = load_robot(robot)
        except ParameterError as e:
            raise ConfigError(str(e)) from None
    path = Path(control_toml) if control_toml else control_toml_for(r.name if plant is not None else robot)
    joints = drive_joint_params(vars(r.motor), vars(r.joint), r.encoder.counts_per_rev, path, gain_unit,
                                n_joints=r.n_joints)
    check_against_firmware(joints)
    return StudySetup(robot=r, joints=joints, traj=Trajectory(load_trajectory_params(path, n_joints=r.n_joints)),
                      plant=plant)


def check_against_firmware(joints: list[JointControlParams]) -> None:
    """The C core's own loader on every joint's block, so that a value only the fixed-point formats
    cannot hold fails here, in one line naming the TOML key, and not as an EMCY after the drivers
    started. Without a built library (the float study alone) there is nothing to check against."""
    try:
        fw.load_library()
    except FileNotFoundError:      # no built library: the float study alone, nothing to check
        return
    for i, jp in enumerate(joints):
        try:
            fw.load_config(jp)
        except fw.ParamError as e:
            key = TOML_KEY_OF_FIELD.get(e.field or "", e.field)
            detail = str(e).split(" rejected ", 1)[-1]
            raise ConfigError(f"{key}[{i}]: {getattr(jp, e.field or '', '?')!r} is rejected by the "
                              f"fixed-point firmware {detail}") from None


def feedforward_for(setup: StudySetup) -> FeedForward:
    return compute_feedforward(setup.traj, setup.robot, setup.joints, setup.ts_s)


def run_configs(setup: StudySetup, configs: list[str], ff: FeedForward | None = None,
                controller_factory: ControllerFactory | None = None,
                progress: Progress | None = None) -> dict[str, RunResult]:
    ff = ff if ff is not None else feedforward_for(setup)
    runs = {}
    for c in configs:
        t0 = time.perf_counter()
        kw = {} if controller_factory is None else {"controller_factory": controller_factory}
        runs[c] = run_closed_loop(c, ff, setup.robot, setup.joints, **kw)
        if progress:
            rms = runs[c].metrics(setup.traj.p.t_return_end_s)["rms_deg"]
            progress(f"  {c:<12} rms " + " / ".join(f"{e:.4f}" for e in rms) + f" deg  ({time.perf_counter() - t0:.1f} s)")
    return runs


def run_metrics(runs: dict[str, RunResult], t_final_s: float) -> dict[str, dict[str, list[float]]]:
    return {c: r.metrics(t_final_s) for c, r in runs.items()}


def vs_torsion_rms_err_deg(run: RunResult) -> list[float]:
    """Virtual sensor against the plant's true torsion (Fig. 8 b); over the steps that report it
    (layout 2's HIL: the TELEMETRY_STEP samples, NaN between)."""
    return np.sqrt(np.nanmean((run.torsion_est_deg - run.torsion_deg) ** 2, axis=0)).tolist()


def free_fall_metrics(ff: FreeFallResult, counts_per_rev: int) -> dict:
    t = ff.t_s
    theta_deg = np.degrees(ff.theta_rad)
    i5 = int(np.searchsorted(t, 5.0))
    creep = np.abs(theta_deg[-1] - theta_deg[i5])
    final = ff.counts[-1]
    outside = np.any(np.abs(ff.counts - final) > 1, axis=1)
    idx = np.nonzero(outside)[0]
    settle = float(t[idx[-1] + 1]) if idx.size and idx[-1] + 1 < t.size else (0.0 if not idx.size else float(t[-1]))
    return {"creep_after_5s_deg": creep.tolist(), "settle_time_s": settle,
            "final_torsion_deg": ff.torsion_deg[-1].tolist(),
            "final_theta_deg": theta_deg[-1].tolist(), "t_end_s": float(t[-1]),
            "counts_per_rev": counts_per_rev}


def run_free_fall(setup: StudySetup, t_end_s: float = 900.0) -> FreeFallResult:
    return free_fall(setup.robot, t_end_s=t_end_s, record_dt_s=1e-3)


def all_configs() -> list[str]:
    return list(CONFIGS)


def variant_label(mass_convention: str, gain_unit: str) -> str:
    return f"mass={mass_convention}, gains in Nm/{gain_unit}"

