"""The flexible-joint plant of an n-joint arm (sim_plant.narm.robot): eqs. (1)-(4), (14)-(16) +
damping per joint, the rigid links from the URDF (sim_plant.narm.dynamics), compiled as a whole.

State y (5 n): [q (n), dq (n), theta (n), dtheta (n), x (n)] (rad, rad/s, rad, rad/s, deg).
The integrator is sim_plant.plant's: classical RK4 at DEFAULT_DT_S with the same per-joint substep
criterion (`joint_substeps_nb`), the same friction and torsion formulas (`friction_core_nb`,
`joint_torque_core_nb`, `x_rate_core_nb`), so the same accuracy; what differs for the paper's arm
is only the rigid-body arithmetic (a generic RNEA/CRBA instead of the written-out 2x2 terms),
which moves the free fall and the closed loop by < 1e-9 rad (tests/test_narm_plant.py,
tests/test_arm_ff.py; make bench over the whole runs: ~1e-14 rad, the same encoder counts).

`ArmPlant` has `sim_plant.plant.Plant`'s interface (advance, encoder_counts, q_rad, theta_rad,
torsion_deg, joint_torque_nm, copy, t_s, dt_s), so host/loop/closed_loop.py's run_loop steps it.
"""
from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from sim_plant.encoder import rad_to_count_nb
from sim_plant.friction import friction_core_nb
from sim_plant.hysteresis import joint_torque_core_nb, x_rate_core_nb
from sim_plant.narm.dynamics import FASTMATH, forward_dynamics_nb, tree_arrays, workspace
from sim_plant.narm.robot import Robot
from sim_plant.plant import (DEFAULT_DT_S, MAX_SUBSTEPS, RAD2DEG, FreeFallResult, PlantReadings, _n_steps,
                             joint_substeps_nb)

# rows of the per-joint parameter matrix the kernel reads (one column per joint)
_ROWS = (("motor", "inertia_kgm2"), ("motor", "coulomb_nm"), ("motor", "stribeck_nm"),
         ("motor", "viscous_nms_per_rad"), ("motor", "stribeck_vel_s_per_rad"), ("motor", "stribeck_shape"),
         ("motor", "sigmoid_gamma_s_per_rad"), ("joint", "damping_nms_per_deg"), ("joint", "k1_nm_per_deg"),
         ("joint", "k3_nm_per_deg3"), ("joint", "weight"), ("joint", "psi"), ("joint", "xi"), ("joint", "eta"))
R_J, R_FC, R_FS, R_B, R_V, R_MU, R_GAMMA, R_DMP, R_K1, R_K3, R_W, R_PSI, R_XI, R_ETA = range(len(_ROWS))


def joint_matrix(robot: Robot) -> np.ndarray:
    """(14, n) float64: the drive parameters per joint in _ROWS order."""
    return np.ascontiguousarray(np.stack([getattr(getattr(robot, sec), f) for sec, f in _ROWS]))


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _joint_torques_nb(pj: np.ndarray, y: np.ndarray, n: int, tau: np.ndarray) -> None:
    for i in range(n):
        d = (y[2 * n + i] - y[i]) * RAD2DEG
        dd = (y[3 * n + i] - y[n + i]) * RAD2DEG
        tau[i] = joint_torque_core_nb(d, y[4 * n + i], dd, pj[R_K1, i], pj[R_K3, i], pj[R_W, i], pj[R_DMP, i])


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _rhs(tr: tuple, ws: tuple, pj: np.ndarray, y: np.ndarray, u: np.ndarray, tau: np.ndarray,
         dy: np.ndarray) -> None:
    n = u.shape[0]
    _joint_torques_nb(pj, y, n, tau)
    # eq. (1) on the links: dy[2n:3n] receives ddq
    forward_dynamics_nb(tr, ws, y[:n], y[n:2 * n], tau, dy[n:2 * n])
    for i in range(n):
        dth = y[3 * n + i]
        dy[i] = y[n + i]
        dy[2 * n + i] = dth
        # eq. (2)
        f = friction_core_nb(dth, pj[R_FC, i], pj[R_FS, i], pj[R_B, i], pj[R_V, i], pj[R_MU, i], pj[R_GAMMA, i])
        dy[3 * n + i] = (u[i] - f - tau[i]) / pj[R_J, i]
        # eq. (16)
        dd = (dth - y[n + i]) * RAD2DEG
        dy[4 * n + i] = x_rate_core_nb(dd, y[4 * n + i], pj[R_PSI, i], pj[R_XI, i], pj[R_ETA, i])


# _rk4_step is not inlined (numba's IR inlining copies the rigid-body terms into every call
# site: with it inlined at its 2 call sites, 8 copies took minutes to compile); its 4 stages are
# (4 copies, ~40 s cold, cached after): a loop of stages around one call was ~10 % slower.
@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _rk4_step(tr, ws, pj, y, u, h, work, out) -> None:
    """out = one RK4 step of size h from y; work rows 0-4 scratch, row 6 the joint torques."""
    k1, k2, k3, k4, yt, tau = work[0], work[1], work[2], work[3], work[4], work[6]
    m = y.shape[0]
    _rhs(tr, ws, pj, y, u, tau, k1)
    for j in range(m):
        yt[j] = y[j] + 0.5 * h * k1[j]
    _rhs(tr, ws, pj, yt, u, tau, k2)
    for j in range(m):
        yt[j] = y[j] + 0.5 * h * k2[j]
    _rhs(tr, ws, pj, yt, u, tau, k3)
    for j in range(m):
        yt[j] = y[j] + h * k3[j]
    _rhs(tr, ws, pj, yt, u, tau, k4)
    sixth = h / 6.0
    for j in range(m):
        out[j] = y[j] + sixth * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])


@njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _substeps_needed(pj: np.ndarray, y0: np.ndarray, y1: np.ndarray, n: int, dt: float) -> int:
    m = 1
    for i in range(n):
        mi = joint_substeps_nb(y0[3 * n + i], y1[3 * n + i], y0[4 * n + i], y1[4 * n + i],
                               y0[3 * n + i] - y0[n + i], y1[3 * n + i] - y1[n + i],
                               pj[R_GAMMA, i], pj[R_PSI, i], pj[R_XI, i], pj[R_ETA, i], dt)
        if mi > m:
            m = mi
    return min(m, MAX_SUBSTEPS)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def rk4_steps_nb(tr: tuple, ws: tuple, pj: np.ndarray, y: np.ndarray, u: np.ndarray, dt: float, n_steps: int,
                 work: np.ndarray) -> bool:
    """n_steps RK4 steps (sub-stepped where sim_plant.plant would) with constant u, in place on y;
    work is (7, 5 n) scratch. Returns whether y is still finite."""
    n = u.shape[0]
    y1 = work[5]
    m_state = y.shape[0]
    for _ in range(n_steps):
        _rk4_step(tr, ws, pj, y, u, dt, work, y1)
        m = _substeps_needed(pj, y, y1, n, dt)
        if m > 1:
            h = dt / m
            for _ in range(m):
                _rk4_step(tr, ws, pj, y, u, h, work, y1)
                for j in range(m_state):
                    y[j] = y1[j]
        else:
            for j in range(m_state):
                y[j] = y1[j]
    for j in range(m_state):
        if not np.isfinite(y[j]):
            return False
    return True


class ArmPlant(PlantReadings):
    """An n-joint flexible arm, integrated on demand with a zero-order-hold motor torque."""

    __slots__ = ("_robot", "_dt", "_tr", "_ws", "_pj", "_y", "_work", "_steps", "_cpr", "_n", "_u")

    def __init__(self, robot: Robot, q0_rad, theta0_rad=None, dt_s: float | None = None) -> None:
        """At rest at q0 (rad); theta0 defaults to q0 (zero torsion); hysteresis state x0 = 0."""
        n = robot.n_joints
        q0 = np.asarray(q0_rad, dtype=np.float64)
        th0 = q0 if theta0_rad is None else np.asarray(theta0_rad, dtype=np.float64)
        if q0.shape != (n,) or th0.shape != (n,):
            raise ValueError(f"q0_rad, theta0_rad: expected shape ({n},) for {robot.name}, got {q0.shape}, {th0.shape}")
        if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(th0))):
            raise ValueError("q0_rad, theta0_rad: must be finite")
        dt = DEFAULT_DT_S if dt_s is None else float(dt_s)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"dt_s: {dt_s!r} must be a positive number of seconds")
        self._robot, self._dt, self._n = robot, dt, n
        self._tr = tree_arrays(robot.tree)
        self._ws = workspace(n)
        self._pj = joint_matrix(robot)
        self._y = np.zeros(5 * n)
        self._y[:n] = q0
        self._y[2 * n:3 * n] = th0
        self._work = np.empty((7, 5 * n))
        self._u = np.zeros(n)
        self._steps = 0
        self._cpr = robot.encoder.counts_per_rev

    def advance(self, tau_motor_nm, duration_s: float) -> None:
        """Integrate duration_s (a multiple of dt_s) with the motor torque held constant."""
        steps = _n_steps(duration_s, self._dt)
        u = self._u
        u[:] = tau_motor_nm
        # a Python loop: for 6 numbers cheaper than numpy's isfinite (the loop calls this 1,000 times a second)
        for v in u.tolist():
            if not math.isfinite(v):
                raise ValueError(f"tau_motor_nm: {tau_motor_nm!r} must be finite")
        if not rk4_steps_nb(self._tr, self._ws, self._pj, self._y, u, self._dt, steps, self._work):
            raise FloatingPointError(f"plant state became non-finite between t = {self.t_s:.6f} s and "
                                     f"{(self._steps + steps) * self._dt:.6f} s: {self._y.tolist()}")
        self._steps += steps

    @property
    def robot(self) -> Robot:
        return self._robot

    @property
    def joint_torque_nm(self) -> np.ndarray:
        """tau of eqs. (1)-(2), including the damping term, Nm."""
        tau = np.empty(self._n)
        _joint_torques_nb(self._pj, self._y, self._n, tau)
        return tau

    def copy(self) -> "ArmPlant":
        new = ArmPlant.__new__(ArmPlant)
        new._robot, new._dt, new._n, new._tr, new._pj = self._robot, self._dt, self._n, self._tr, self._pj
        new._ws = workspace(self._n)
        new._y = self._y.copy()
        new._work = np.empty_like(self._work)
        new._u = np.zeros(self._n)
        new._steps = self._steps
        new._cpr = self._cpr
        return new


@njit(cache=True)
def _free_fall_nb(tr, ws, pj, y, dt, n_records, sub, cpr, rec, counts) -> None:
    n = counts.shape[1]
    u = np.zeros(n)
    work = np.empty((7, y.shape[0]))
    for k in range(n_records):
        if k > 0:
            rk4_steps_nb(tr, ws, pj, y, u, dt, sub, work)
        for j in range(y.shape[0]):
            rec[k, j] = y[j]
        for i in range(n):
            counts[k, i] = rad_to_count_nb(y[2 * n + i], cpr)


def arm_free_fall(robot: Robot, q0_rad, t_end_s: float, record_dt_s: float = 1e-3,
                  dt_s: float | None = None) -> FreeFallResult:
    """u = 0 from q = theta = q0 at rest (x = 0), recorded every record_dt_s; the whole run in one
    compiled call (sim_plant.plant.free_fall for the n-joint arm)."""
    plant = ArmPlant(robot, q0_rad, dt_s=dt_s)
    dt, n = plant.dt_s, robot.n_joints
    sub = _n_steps(record_dt_s, dt)
    if sub == 0:
        raise ValueError(f"record_dt_s: {record_dt_s!r} must be at least dt_s = {dt!r}")
    n_records = _n_steps(t_end_s, record_dt_s) + 1
    y = plant.state
    rec = np.empty((n_records, 5 * n))
    counts = np.empty((n_records, n), dtype=np.int64)
    t0 = time.perf_counter()
    _free_fall_nb(plant._tr, plant._ws, plant._pj, y, dt, n_records, sub, float(plant._cpr), rec, counts)
    wall = time.perf_counter() - t0
    if not np.all(np.isfinite(rec[-1])):
        raise FloatingPointError(f"free fall: the plant state became non-finite (dt_s = {dt})")
    q, dq, th, dth, x = (rec[:, k * n:(k + 1) * n].copy() for k in range(5))
    torsion = (th - q) * RAD2DEG
    tau = np.empty((n_records, n))
    for k in range(n_records):
        _joint_torques_nb(plant._pj, rec[k], n, tau[k])
    return FreeFallResult(t_s=np.arange(n_records) * record_dt_s, q_rad=q, dq_rad_s=dq, theta_rad=th,
                          dtheta_rad_s=dth, x_deg=x, torsion_deg=torsion, joint_torque_nm=tau, counts=counts,
                          dt_s=dt, wall_s=wall)
