"""Feed-forward torques and the Control I reference transformation, computed by the host.

Control I (Sec. III): tau_r from the rigid-link inverse dynamics (1) along q_r, the motor
reference theta_r = q_r + chi^-1(tau_r) (5) through the inverse hysteresis map, its derivatives
(6)-(7), and the full feed-forward u_r (8).
Control II (Sec. V, eq. 27): the reduced feed-forward u~_r = (H + J) ddq_r + C + G + f(dq_r),
which ignores the joint elasticity.

Both are computed offline over the whole trajectory (the host streams them to the drivers as
setpoints), in float, for any robot: eq. (1)'s inverse dynamics by the compiled RNEA and CRBA of
sim_plant.dynamics on the robot's kinematic tree (held to Pinocchio's in the tests), with the
same model the plant uses unless the caller passes another robot: a perfect-model study, as the
paper's. Compiled rather than numpy's vectorised sin and cos, which take another code path on
AVX-512 machines: the feed-forward is the same on every CPU.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.control.friction import friction_nm
from host.control.hysteresis import inverse_series
from host.control.params import JointControlParams
from host.control.trajectory import Trajectory
from host.errors import ConfigError
from sim_plant.dynamics import inverse_dynamics_rows
from sim_plant.robot import Robot

DEG = np.pi / 180.0


@dataclass(frozen=True)
class FeedForward:
    """Per sample k (rows) and joint (columns); rad, rad/s, rad/s^2, Nm."""
    t_s: np.ndarray
    q_r: np.ndarray
    dq_r: np.ndarray
    ddq_r: np.ndarray
    tau_r_nm: np.ndarray        # eq. (1) along q_r
    torsion_r_deg: np.ndarray   # chi^-1(tau_r), eq. (5)
    theta_r: np.ndarray         # eq. (5)
    dtheta_r: np.ndarray
    ddtheta_r: np.ndarray       # eq. (6)
    u_r_nm: np.ndarray          # eq. (8), Control I
    u_tilde_r_nm: np.ndarray    # eq. (27), Control II


def compute_feedforward(traj: Trajectory, robot: Robot, joints: list[JointControlParams], ts_s: float,
                        oversample: int = 10, align_to_actuation: bool = True) -> FeedForward:
    """Control I's (5)-(8) and Control II's (27) feed-forward for the robot along traj: everything
    evaluated on a grid `oversample` times finer than Ts and returned at t_k = k Ts.

    align_to_actuation: the torque computed at t_k is held on [t_(k+d), t_(k+d+1)] (d = actuation
    delay, ARCHITECTURE.md), so the feed-forward torques streamed for sample k are evaluated at the
    middle of that interval, t_k + (d + 1/2) Ts. Without it the FF lags by 1.5 periods, which an
    FF-only (open-loop) run integrates into a drift; the position and velocity references stay at
    t_k, where the encoder is sampled.

    The inverse hysteresis map is a discrete-state solver (it integrates eq. (16) in the torsion
    domain), so it runs on the fine grid to follow tau_r closely; tau_r's time derivatives for
    eq. (6) are central differences of the analytic tau_r on that grid (tau_r is C^2 since q_r is
    C^4, so they converge at second order).
    """
    if len(joints) != robot.n_joints or len(traj.p.start_deg) != robot.n_joints:
        raise ConfigError(f"joints: {len(joints)} driver blocks and a trajectory of {len(traj.p.start_deg)} joints "
                          f"for the {robot.n_joints} joints of {robot.name}")
    h = ts_s / oversample
    delay = joints[0].actuation_delay_periods
    lead = int(round((delay + 0.5) * oversample)) if align_to_actuation else 0
    n_out = int(round(traj.t_end_s / ts_s)) + 1
    n_fine = (n_out - 1) * oversample + lead + 1
    t_fine = np.arange(n_fine) * h
    d = traj.derivatives(t_fine, order=2)
    q, dq, ddq = d[0], d[1], d[2]
    tau_r, h_ddq = inverse_dynamics_rows(robot.tree, q, dq, ddq)
    dtau_r = np.gradient(tau_r, h, axis=0, edge_order=2)
    ddtau_r = np.gradient(dtau_r, h, axis=0, edge_order=2)

    torsion_deg = np.empty_like(tau_r)
    slope_rad_per_nm = np.empty_like(tau_r)
    for j, jp in enumerate(joints):
        # InverseHysteresis.step / slope_deg_per_nm along tau_r, compiled (the same bits)
        col = np.ascontiguousarray(tau_r[:, j])
        tors, slope = np.empty(n_fine), np.empty(n_fine)
        inverse_series(jp.k1_nm_per_deg, jp.k3_nm_per_deg3, jp.w, jp.psi, jp.xi, jp.eta, col, tors, slope)
        torsion_deg[:, j] = tors
        slope_rad_per_nm[:, j] = slope * DEG

    # eq. (5); eq. (6) and its first-order analogue, with the paper's rate-independence assumption
    # d/dt (d chi^-1 / d tau) = 0 (the slope is taken as constant between samples).
    theta_r = q + torsion_deg * DEG
    dtheta_r = dq + slope_rad_per_nm * dtau_r
    ddtheta_r = ddq + slope_rad_per_nm * ddtau_r

    J = np.array([jp.j_kgm2 for jp in joints])
    f_ref = np.column_stack([np.vectorize(lambda w, jp=jp: friction_nm(jp, w))(dq[:, j])
                             for j, jp in enumerate(joints)])
    u_r = J * ddtheta_r + tau_r + f_ref                    # eq. (8)
    u_tilde = h_ddq + J * ddq + (tau_r - h_ddq) + f_ref    # eq. (27): (H + J) ddq_r + C + G + f

    at_k = slice(0, (n_out - 1) * oversample + 1, oversample)
    at_apply = slice(lead, lead + (n_out - 1) * oversample + 1, oversample)
    return FeedForward(t_s=t_fine[at_k], q_r=q[at_k], dq_r=dq[at_k], ddq_r=ddq[at_k],
                       tau_r_nm=tau_r[at_k], torsion_r_deg=torsion_deg[at_k], theta_r=theta_r[at_k],
                       dtheta_r=dtheta_r[at_k], ddtheta_r=ddtheta_r[at_k], u_r_nm=u_r[at_apply],
                       u_tilde_r_nm=u_tilde[at_apply])
