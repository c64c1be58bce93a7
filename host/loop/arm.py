"""The study's closed loop on an n-joint arm from a URDF (sim_plant.narm): the robot, its drivers'
parameters, the trajectory and the feed-forward through Pinocchio, and the six configurations of
Sec. V run in-process through host.loop.closed_loop.run_closed_loop with an ArmPlant.

    setup = load_arm_setup("ur5")
    runs = run_arm_configs(setup, list(CONFIGS), controller="fixed")   # {config: RunResult}
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from host.control import fw
from host.control.arm_ff import compute_arm_feedforward, load_arm_joint_params, load_arm_trajectory
from host.control.feedforward import FeedForward
from host.control.jointfw import JointController
from host.control.params import JointControlParams
from host.control.trajectory import Trajectory
from host.errors import ConfigError
from host.loop.closed_loop import ControllerFactory, RunResult, run_closed_loop
from sim_plant.narm.plant import ArmPlant
from sim_plant.narm.robot import Robot, load_robot
from sim_plant.params import ParameterError

CONTROLLERS: dict[str, ControllerFactory] = {"float": JointController, "fixed": fw.FixedJointController}


@dataclass(frozen=True)
class ArmSetup:
    robot: Robot
    joints: list[JointControlParams]
    traj: Trajectory

    @property
    def ts_s(self) -> float:
        return self.joints[0].ts_s


def load_arm_setup(robot: str | Path, control_toml: str | Path | None = None,
                   gain_unit: str | None = None) -> ArmSetup:
    """A shipped robot by name (or a robot.toml) with its control file; every field checked here."""
    try:
        r = load_robot(robot)
    except ParameterError as e:
        raise ConfigError(str(e)) from None
    return ArmSetup(robot=r, joints=load_arm_joint_params(r, control_toml, gain_unit),
                    traj=load_arm_trajectory(r, control_toml))


def arm_feedforward(setup: ArmSetup) -> FeedForward:
    return compute_arm_feedforward(setup.traj, setup.robot, setup.joints, setup.ts_s)


def run_arm_configs(setup: ArmSetup, configs: list[str], controller: str = "fixed", ff: FeedForward | None = None,
                    progress: Callable[[str], None] | None = None) -> dict[str, RunResult]:
    """Each configuration over the whole trajectory, from rest at q_r(0) with zero torsion."""
    if controller not in CONTROLLERS:
        raise ConfigError(f"controller: {controller!r} is not one of {', '.join(CONTROLLERS)}")
    ff = ff if ff is not None else arm_feedforward(setup)
    runs = {}
    for c in configs:
        t0 = time.perf_counter()
        runs[c] = run_closed_loop(c, ff, None, setup.joints, CONTROLLERS[controller],
                                  plant=ArmPlant(setup.robot, q0_rad=ff.q_r[0]))
        if progress:
            rms = runs[c].metrics(setup.traj.p.t_return_end_s)["rms_deg"]
            progress(f"  {c:<12} rms " + " / ".join(f"{e:.4f}" for e in rms) + f" deg  ({time.perf_counter() - t0:.1f} s)")
    return runs
