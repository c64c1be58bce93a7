"""The host's side of the n-joint arms (sim_plant.narm): the drivers' parameters per joint, the
C^4 joint-space trajectory, and the feed-forward of both approaches through Pinocchio.

- Control I: tau_r = RNEA(q_r, dq_r, ddq_r) (eq. 1), the motor reference theta_r = q_r +
  chi^-1(tau_r) through the inverse hysteresis map per joint (5), its derivatives (6)-(7), and
  u_r = J ddtheta_r + tau_r + f(dq_r) (8);
- Control II: u~_r = (H + J) ddq_r + C + G + f(dq_r) (27), H from Pinocchio's CRBA;
both by host.control.feedforward.feedforward_from, the paper's arm's code, with Pinocchio's
inverse dynamics in place of the written-out 2x2 terms (for the paper's arm the two agree to
1e-9: tests/test_arm_ff.py).

Control parameters of a robot: host/params/control.toml for "paper2link" (the paper's arm: the
same file as the 2-link study), host/params/robots/NAME.toml otherwise, in control.toml's layout
with one number per joint, the trajectory as start_deg and via_deg per joint (Fig. 6's timing).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from host.control.feedforward import FeedForward, feedforward_from
from host.control.params import JointControlParams, _load_toml, joint_params_from, validate_control
from host.control.trajectory import Trajectory, load_trajectory_params
from host.errors import ConfigError
from host.paths import CONTROL_TOML
from sim_plant.narm.robot import Robot

ROBOT_CONTROL_DIR = CONTROL_TOML.parent / "robots"


def control_toml_for(robot: Robot) -> Path:
    """The control parameter file of a shipped robot."""
    if robot.name == "paper2link":
        return CONTROL_TOML
    path = ROBOT_CONTROL_DIR / f"{robot.name}.toml"
    if not path.is_file():
        raise ConfigError(f"robot {robot.name!r}: no control parameters ({path}); pass --control-params")
    return path


def load_arm_joint_params(robot: Robot, control_toml: str | Path | None = None,
                          gain_unit: str | None = None) -> list[JointControlParams]:
    """One driver block per joint: the robot's drive (robot.toml) and the control file's gains and
    driver settings, checked against the firmware's ranges as for the paper's arm."""
    ctrl = _load_toml(Path(control_toml) if control_toml else control_toml_for(robot))
    c = validate_control(ctrl, gain_unit, n_joints=robot.n_joints)
    return joint_params_from(c, robot.encoder.counts_per_rev, vars(robot.motor), vars(robot.joint))


def load_arm_trajectory(robot: Robot, control_toml: str | Path | None = None) -> Trajectory:
    path = Path(control_toml) if control_toml else control_toml_for(robot)
    return Trajectory(load_trajectory_params(path, n_joints=robot.n_joints))


class PinocchioInverseDynamics:
    """Eq. (1)'s inverse dynamics of a Pinocchio model along rows of (q, dq, ddq):
    (RNEA = H ddq + C + G, H ddq with H from CRBA)."""

    def __init__(self, model: Any) -> None:
        self.model, self.data = model, model.createData()

    def __call__(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tau, h_ddq = np.empty_like(q), np.empty_like(q)
        for k in range(q.shape[0]):
            tau[k] = pin.rnea(self.model, self.data, q[k], dq[k], ddq[k])
            h = pin.crba(self.model, self.data, q[k])
            h = np.triu(h) + np.triu(h, 1).T          # crba fills the upper triangle only
            h_ddq[k] = h @ ddq[k]
        return tau, h_ddq


def compute_arm_feedforward(traj: Trajectory, robot: Robot, joints: list[JointControlParams], ts_s: float,
                            oversample: int = 10, align_to_actuation: bool = True) -> FeedForward:
    """Control I's (5)-(8) and Control II's (27) feed-forward for the robot along traj."""
    if len(joints) != robot.n_joints:
        raise ConfigError(f"joints: {len(joints)} driver blocks for the {robot.n_joints} joints of {robot.name}")
    return feedforward_from(traj, PinocchioInverseDynamics(robot.model), joints, ts_s, oversample,
                            align_to_actuation)
