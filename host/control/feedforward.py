"""Feed-forward torques and the Control I reference transformation, computed by the host.

Control I (Sec. III): tau_r from the rigid-link inverse dynamics (1) along q_r, the motor
reference theta_r = q_r + chi^-1(tau_r) (5) through the inverse hysteresis map, its derivatives
(6)-(7), and the full feed-forward u_r (8).
Control II (Sec. V, eq. 27): the reduced feed-forward u~_r = (H + J) ddq_r + C + G + f(dq_r),
which ignores the joint elasticity.

Both are computed offline over the whole trajectory (the host streams them to the drivers as
setpoints), in float, with the same model the plant uses: a perfect-model study, as the paper's.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np

from host.control.friction import friction_nm
from host.control.hysteresis import inverse_series
from host.control.params import JointControlParams
from host.control.trajectory import Trajectory
from sim_plant import rigid_body
from sim_plant.params import PlantParams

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


def rigid_body_torques(plant: PlantParams, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(H(q) ddq + C(q, dq) + G(q), H(q) ddq) for every row; eq. (1) with tau on the right."""
    h_ddq = np.matmul(rigid_body.inertia_matrix(plant, q), ddq[..., None])[..., 0]
    return h_ddq + rigid_body.coriolis_vector(plant, q, dq) + rigid_body.gravity_vector(plant, q), h_ddq


# (q, dq, ddq) -> (H ddq + C + G, H ddq), rows of joint vectors: eq. (1)'s inverse dynamics
InverseDynamics = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def compute_feedforward(traj: Trajectory, plant: PlantParams, joints: list[JointControlParams],
                        ts_s: float, oversample: int = 10, align_to_actuation: bool = True) -> FeedForward:
    """The paper's arm: `feedforward_from` with the written-out terms of sim_plant.rigid_body."""
    return feedforward_from(traj, functools.partial(rigid_body_torques, plant), joints, ts_s, oversample,
                            align_to_actuation)


def feedforward_from(traj: Trajectory, inverse_dynamics: InverseDynamics, joints: list[JointControlParams],
                     ts_s: float, oversample: int = 10, align_to_actuation: bool = True) -> FeedForward:
    """Evaluate everything on a grid `oversample` times finer than Ts and return it at t_k = k Ts,
    for any arm whose eq. (1) `inverse_dynamics` gives (the n-joint arms: host.control.arm_ff).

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
    h = ts_s / oversample
    delay = joints[0].actuation_delay_periods
    lead = int(round((delay + 0.5) * oversample)) if align_to_actuation else 0
    n_out = int(round(traj.t_end_s / ts_s)) + 1
    n_fine = (n_out - 1) * oversample + lead + 1
    t_fine = np.arange(n_fine) * h
    d = traj.derivatives(t_fine, order=2)
    q, dq, ddq = d[0], d[1], d[2]
    tau_r, h_ddq = inverse_dynamics(q, dq, ddq)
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
