"""The flexible-joint plant of an n-joint arm (sim_plant.robot), eqs. (1)-(4), (14)-(16) + damping:

    H(q) ddq + C(q, dq) + G(q) = tau                                            (1)
    J ddtheta + tau = u - f(dtheta)                                             (2)
    tau = w alpha(D) + (1 - w) beta(x) + Dmp dD/dt,   D = (theta - q) in deg    (14)-(16), Sec. V

One plant for every robot: the paper's two-link arm ("paper2link") is a robot like UR5.
State y (5 n): [q (n), dq (n), theta (n), dtheta (n), x (n)] (rad, rad/s, rad, rad/s, deg).
Input: motor torque u (n,), zero-order hold. Output: the encoder counts of theta (sim_plant.encoder).

The links' eq. (1) comes in one of two forms, chosen from the robot's kinematic tree when the
plant is made (`link_model`), each compiled into the kernel by its type:
- a planar chain of two revolute joints about parallel z axes, gravity in the plane along -y
  (the paper's arm): the written-out H, C, G of Spong et al., Sec. 7.4, from the tree's constants
  (sim_plant.dynamics.planar2_ddq), ~4x cheaper than the generic terms;
- any other tree: RNEA/CRBA and a Cholesky solve (sim_plant.dynamics.forward_dynamics_nb).
The two agree to ~1e-15 on the paper's arm (tests/test_plant_links.py), and the written-out form
is, operation for operation, the former 2-link plant (sim_plant/reference/two_link.py, kept as the
tests' reference): the paper's figures are bit-identical through the move.

Integrator: classical RK4 with a fixed step DEFAULT_DT_S = 1e-4 s (10 steps per 1 ms control
period, so torque changes always fall on step boundaries), plus local sub-stepping of a step
(up to 64x) only where it is needed, `joint_substeps_nb`: while a motor crosses the friction
sigmoid's band under a large torque, and at very fast torsion rates where eq. (16) gets stiff.

Why this and not an implicit scheme or the ~1e-5 s step of the notes (measured on the paper's arm):
- Stiffness: the sigmoid slope gamma Fc / 2 = 2500 Nm s/rad on J = 1 is a real eigenvalue of
  -2500 1/s (h lambda = 0.25 at 1e-4 s; RK4 is stable to 2.78); the joint modes with
  up to ~1e5 Nm/rad are ~450 rad/s (h omega = 0.045). What a 1e-4 s step does not resolve is the
  sigmoid crossing under large torque (~1e-5 s at 400 rad/s^2): without sub-stepping the error
  under random +-400 Nm torques was first order, 1.2e-5 rad in theta at 1e-4 s; with it 1.0e-7 rad.
- Max difference to a 1e-6 s reference, theta [rad] / torsion [deg] / x [deg]:
                              dt = 5e-4        2.5e-4           1e-4             1e-5
    free fall 0.5 s           3e-8/2e-6/6e-6   1e-9/1e-7/2e-7   1.2e-9/7e-8/1.6e-7  2e-11/1e-9/3e-9
    torque step 60/-30 Nm     4e-8/7e-6/1e-5   6e-9/3e-7/2e-6   1.9e-9/1.4e-7/8e-7  1e-11/1e-9/2e-9
    random +-400 Nm per ms    6e-7/5e-5/2e-4   1e-7/9e-6/5e-5   1.0e-7/1.6e-6/1.4e-5 2e-10/1e-8/7e-8
  Observed order ~2 (kinks: |dD/dt| in (16), |x|^1.5 at x = 0). One encoder count is 3.8e-4 rad.
- 900 s free fall (Fig. 5): 1e-4 s vs 5e-5 s differ by at most 1.4e-9 rad in theta over the
  whole run and the encoder counts are identical in all 900,001 records. Final state:
  theta = [-90.012, 0.0021] deg.
1e-4 s keeps a 2.5x margin on the hysteresis stability limit (|dD/dt| ~ 200 deg/s before the
sub-stepping has to step in).

Strict IEEE arithmetic throughout (no fast-math): LLVM's contraction into FMA depends on the CPU
the kernel is compiled on, and no result of the project may.

The mounts of identification's test benches (Plant(fixture=...)): "arm" (eq. 1 under gravity),
"clamped" (the links held where they were mounted: the joint torque acts on a fixed output) and
"decoupled" (the links taken off: the motors with inertia and friction alone).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numba.core import types
from numba.extending import overload

from sim_plant.dynamics import forward_dynamics_nb, planar2_constants, planar2_ddq, tree_arrays, workspace
from sim_plant.encoder import rad_to_count, rad_to_count_nb
from sim_plant.friction import friction_core_nb
from sim_plant.hysteresis import joint_torque_core_nb, joint_torque_nm, x_rate_core_nb
from sim_plant.robot import Robot

RAD2DEG = 180.0 / math.pi
DEFAULT_DT_S = 1e-4
SIGMOID_BAND = 6.0    # |gamma dtheta| below which the sigmoid (4) is not yet flat (tanh(3) = 0.995)
SIGMOID_RES = 0.5     # max change of gamma dtheta per sub-step inside the band
HYST_RES = 0.5        # max (local rate of eq. 16) x (sub-step)
MAX_SUBSTEPS = 64
MOUNTS = {"arm": 0, "clamped": 1, "decoupled": 2}

# rows of the per-joint parameter matrix the kernel reads (one column per joint)
_ROWS = (("motor", "inertia_kgm2"), ("motor", "coulomb_nm"), ("motor", "stribeck_nm"),
         ("motor", "viscous_nms_per_rad"), ("motor", "stribeck_vel_s_per_rad"), ("motor", "stribeck_shape"),
         ("motor", "sigmoid_gamma_s_per_rad"), ("joint", "damping_nms_per_deg"), ("joint", "k1_nm_per_deg"),
         ("joint", "k3_nm_per_deg3"), ("joint", "weight"), ("joint", "psi"), ("joint", "xi"), ("joint", "eta"))
R_J, R_FC, R_FS, R_B, R_V, R_MU, R_GAMMA, R_DMP, R_K1, R_K3, R_W, R_PSI, R_XI, R_ETA = range(len(_ROWS))


def joint_matrix(robot: Robot) -> np.ndarray:
    """(14 n,) float64: the drive parameters, row r of _ROWS for joint i at r * n + i (flat, so that
    with n a compile-time constant every read is a constant offset)."""
    return np.ascontiguousarray(np.stack([getattr(getattr(robot, sec), f) for sec, f in _ROWS]).ravel())


def link_model(robot: Robot) -> Any:
    """The links' eq. (1) as the kernels take it: the planar two-joint constants (a float64 array)
    where the tree is such a chain, else (tree_arrays, workspace) of the generic terms."""
    c = planar2_constants(robot.tree)
    return c if c is not None else (tree_arrays(robot.tree), workspace(robot.n_joints))


def joint_count(links, u):
    """The number of joints, a compile-time constant where the link model fixes it (compiled only)."""
    raise NotImplementedError("joint_count runs inside the compiled kernels only")


@overload(joint_count, inline="always")
def _joint_count_ol(links, u):
    # the planar chain's 2 as a constant lets LLVM unroll every per-joint and per-state loop
    # (measured: the paper's free fall ~15 % faster than with n read from u)
    if isinstance(links, types.Array):
        return lambda links, u: 2
    return lambda links, u: u.shape[0]


@njit(cache=True, inline="always", error_model="numpy")
def joint_torques_nb(pj: np.ndarray, y: np.ndarray, n: int, tau: np.ndarray) -> None:
    """tau of eqs. (1)-(2) per joint, damping included, Nm (tau (n,) is written)."""
    for i in range(n):
        d = (y[2 * n + i] - y[i]) * RAD2DEG
        dd = (y[3 * n + i] - y[n + i]) * RAD2DEG
        tau[i] = joint_torque_core_nb(d, y[4 * n + i], dd, pj[R_K1 * n + i], pj[R_K3 * n + i], pj[R_W * n + i], pj[R_DMP * n + i])


def _rhs_arm(links, pj, y, u, tau, dy):
    """dy = f(y, u) of eqs. (1)-(2), (16) on the arm (compiled only: see the overload)."""
    raise NotImplementedError("_rhs_arm runs inside the compiled kernels only")


def _inline_planar2_only(expr, caller_info, callee_info) -> bool:
    # IR-inline the planar form (its ~60 flops are worth no call), call the generic one (inlining
    # RNEA/CRBA into the 4 stages tripled the cold compile of UR5, 28 s -> 176 s, measured)
    return isinstance(callee_info.signature.args[0], types.Array)


@overload(_rhs_arm, inline=_inline_planar2_only)
def _rhs_arm_ol(links, pj, y, u, tau, dy):
    if isinstance(links, types.Array):
        return _rhs_planar2
    if isinstance(links, types.BaseTuple):
        def tree(links, pj, y, u, tau, dy):
            _rhs_tree(links, pj, y, u, tau, dy)
        return tree
    return None


@njit(cache=True, error_model="numpy")
def _rhs_tree(links, pj, y, u, tau, dy):
    n = u.shape[0]
    joint_torques_nb(pj, y, n, tau)
    # eq. (1) on the links: dy[n:2n] receives ddq
    forward_dynamics_nb(links[0], links[1], y[:n], y[n:2 * n], tau, dy[n:2 * n])
    for i in range(n):
        dth = y[3 * n + i]
        dy[i] = y[n + i]
        dy[2 * n + i] = dth
        # eq. (2)
        f = friction_core_nb(dth, pj[R_FC * n + i], pj[R_FS * n + i], pj[R_B * n + i], pj[R_V * n + i],
                             pj[R_MU * n + i], pj[R_GAMMA * n + i])
        dy[3 * n + i] = (u[i] - f - tau[i]) / pj[R_J * n + i]
        # eq. (16)
        dd = (dth - y[n + i]) * RAD2DEG
        dy[4 * n + i] = x_rate_core_nb(dd, y[4 * n + i], pj[R_PSI * n + i], pj[R_XI * n + i], pj[R_ETA * n + i])


def _rhs_planar2(links, pj, y, u, tau, dy):
    # _rhs_tree with n = 2 and eq. (1) written out, the torques kept in registers: the paper's
    # arm at the former 2-link kernel's speed (make bench: paper2link_vs_two_link_reference_free_fall)
    d1, d2 = (y[4] - y[0]) * RAD2DEG, (y[5] - y[1]) * RAD2DEG
    dd1, dd2 = (y[6] - y[2]) * RAD2DEG, (y[7] - y[3]) * RAD2DEG
    t1 = joint_torque_core_nb(d1, y[8], dd1, pj[R_K1 * 2 + 0], pj[R_K3 * 2 + 0], pj[R_W * 2 + 0], pj[R_DMP * 2 + 0])
    t2 = joint_torque_core_nb(d2, y[9], dd2, pj[R_K1 * 2 + 1], pj[R_K3 * 2 + 1], pj[R_W * 2 + 1], pj[R_DMP * 2 + 1])
    a1, a2 = planar2_ddq(links, y[0], y[1], y[2], y[3], t1, t2)
    dy[0], dy[1], dy[2], dy[3] = y[2], y[3], a1, a2
    dy[4], dy[5] = y[6], y[7]
    f1 = friction_core_nb(y[6], pj[R_FC * 2 + 0], pj[R_FS * 2 + 0], pj[R_B * 2 + 0], pj[R_V * 2 + 0], pj[R_MU * 2 + 0], pj[R_GAMMA * 2 + 0])
    f2 = friction_core_nb(y[7], pj[R_FC * 2 + 1], pj[R_FS * 2 + 1], pj[R_B * 2 + 1], pj[R_V * 2 + 1], pj[R_MU * 2 + 1], pj[R_GAMMA * 2 + 1])
    dy[6] = (u[0] - f1 - t1) / pj[R_J * 2 + 0]
    dy[7] = (u[1] - f2 - t2) / pj[R_J * 2 + 1]
    dy[8] = x_rate_core_nb(dd1, y[8], pj[R_PSI * 2 + 0], pj[R_XI * 2 + 0], pj[R_ETA * 2 + 0])
    dy[9] = x_rate_core_nb(dd2, y[9], pj[R_PSI * 2 + 1], pj[R_XI * 2 + 1], pj[R_ETA * 2 + 1])


@njit(cache=True, inline="always", error_model="numpy")
def _rhs_bench(pj: np.ndarray, y: np.ndarray, u: np.ndarray, decoupled: bool, dy: np.ndarray) -> None:
    """Identification's benches: the links stand still where they were mounted; "clamped" keeps
    eqs. (2), (14)-(16) on a fixed output, "decoupled" leaves the motors with inertia and friction
    alone (no joint torque, no torsion for eq. 16 to follow)."""
    n = u.shape[0]
    for i in range(n):
        d = (y[2 * n + i] - y[i]) * RAD2DEG
        dd = (y[3 * n + i] - y[n + i]) * RAD2DEG
        tau = 0.0 if decoupled else joint_torque_core_nb(d, y[4 * n + i], dd, pj[R_K1 * n + i], pj[R_K3 * n + i],
                                                         pj[R_W * n + i], pj[R_DMP * n + i])
        dth = y[3 * n + i]
        dy[i] = 0.0
        dy[n + i] = 0.0
        dy[2 * n + i] = dth
        f = friction_core_nb(dth, pj[R_FC * n + i], pj[R_FS * n + i], pj[R_B * n + i], pj[R_V * n + i], pj[R_MU * n + i], pj[R_GAMMA * n + i])
        dy[3 * n + i] = (u[i] - f - tau) / pj[R_J * n + i]
        dy[4 * n + i] = 0.0 if decoupled else x_rate_core_nb(dd, y[4 * n + i], pj[R_PSI * n + i], pj[R_XI * n + i],
                                                             pj[R_ETA * n + i])


# _rk4_step is not inlined (numba's IR inlining copies the rigid-body terms into every call
# site: with it inlined at its 2 call sites, 8 copies took minutes to compile); its 4 stages are
# written out per mount (a loop of stages around one call was ~10 % slower; one dispatcher per
# stage cost the free fall 7 %, these copies nothing).
@njit(cache=True, error_model="numpy")
def _rk4_step(links, pj, y, u, h, mount, work, out) -> None:
    """out = one RK4 step of size h from y; work rows 0-4 scratch, row 6 the joint torques."""
    k1, k2, k3, k4, yt, tau = work[0], work[1], work[2], work[3], work[4], work[6]
    m = 5 * joint_count(links, u)
    if mount != 0:
        dec = mount == 2
        _rhs_bench(pj, y, u, dec, k1)
        for j in range(m):
            yt[j] = y[j] + 0.5 * h * k1[j]
        _rhs_bench(pj, yt, u, dec, k2)
        for j in range(m):
            yt[j] = y[j] + 0.5 * h * k2[j]
        _rhs_bench(pj, yt, u, dec, k3)
        for j in range(m):
            yt[j] = y[j] + h * k3[j]
        _rhs_bench(pj, yt, u, dec, k4)
    else:
        _rhs_arm(links, pj, y, u, tau, k1)
        for j in range(m):
            yt[j] = y[j] + 0.5 * h * k1[j]
        _rhs_arm(links, pj, yt, u, tau, k2)
        for j in range(m):
            yt[j] = y[j] + 0.5 * h * k2[j]
        _rhs_arm(links, pj, yt, u, tau, k3)
        for j in range(m):
            yt[j] = y[j] + h * k3[j]
        _rhs_arm(links, pj, yt, u, tau, k4)
    sixth = h / 6.0
    for j in range(m):
        out[j] = y[j] + sixth * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])


@njit(cache=True, error_model="numpy")
def joint_substeps_nb(v0: float, v1: float, x0: float, x1: float, w0: float, w1: float, gamma: float,
                      psi: float, xi: float, eta: float, dt: float) -> int:
    """How many sub-steps one joint needs for the step 0 -> 1 (size dt): motor speeds v,
    hysteresis states x (deg) and torsion rates w = dtheta - dq (rad/s) at both ends.

    1. The sigmoid (4) switches f from -Fc to +Fc within |dtheta| < ~2/gamma (4 mrad/s): under
       a large torque the motor crosses that band in ~1e-5 s, a quasi-discontinuity that a 1e-4 s
       step smears (first-order error). Steps that touch the band and move dtheta by more than
       SIGMOID_RES/gamma are refined; in the slow creep dtheta stays in the band but changes
       slowly, so it costs nothing there.
    2. Eq. (16) has the local rate d(dx/dt)/dx ~ eta (psi + xi) |x|^(eta-1) |dD/dt| (about
       130 |dD/dt| per s near saturation, dD/dt in deg/s): at fast torsion changes (> ~200 deg/s
       at dt = 1e-4) RK4 would leave its stability region; keep that rate times the step below
       HYST_RES.
    """
    m = 1
    if v0 * v1 <= 0.0 or min(abs(v0), abs(v1)) * gamma < SIGMOID_BAND:
        mi = int(math.ceil(abs(v1 - v0) * gamma / SIGMOID_RES))
        if mi > m:
            m = mi
    gain = eta * (abs(psi) + abs(xi))
    for ax0, w in ((abs(x0), w0), (abs(x1), w1)):
        ax = max(ax0, 1e-9)
        rate = gain * ax ** (eta - 1.0) * abs(w) * RAD2DEG
        mi = int(math.ceil(rate * dt / HYST_RES))
        if mi > m:
            m = mi
    return m


@njit(cache=True, inline="always", error_model="numpy")
def _substeps_needed(pj: np.ndarray, y0: np.ndarray, y1: np.ndarray, n: int, dt: float) -> int:
    m = 1
    for i in range(n):
        mi = joint_substeps_nb(y0[3 * n + i], y1[3 * n + i], y0[4 * n + i], y1[4 * n + i],
                               y0[3 * n + i] - y0[n + i], y1[3 * n + i] - y1[n + i],
                               pj[R_GAMMA * n + i], pj[R_PSI * n + i], pj[R_XI * n + i], pj[R_ETA * n + i], dt)
        if mi > m:
            m = mi
    return min(m, MAX_SUBSTEPS)


@njit(cache=True, error_model="numpy")
def rk4_steps_nb(links, pj: np.ndarray, y: np.ndarray, u: np.ndarray, dt: float, n_steps: int, mount: int,
                 work: np.ndarray) -> bool:
    """n_steps RK4 steps (sub-stepped where needed) with constant u, in place on y; links from
    `link_model`, pj from `joint_matrix`, mount a MOUNTS value, work (7, 5 n) scratch (`new_work`).
    Returns whether y is still finite. The one integrator of every plant, loop and bench."""
    n = joint_count(links, u)
    y1 = work[5]
    m_state = 5 * n
    for _ in range(n_steps):
        _rk4_step(links, pj, y, u, dt, mount, work, y1)
        m = _substeps_needed(pj, y, y1, n, dt)
        if m > 1:
            h = dt / m
            for _ in range(m):
                _rk4_step(links, pj, y, u, h, mount, work, y1)
                for j in range(m_state):
                    y[j] = y1[j]
        else:
            for j in range(m_state):
                y[j] = y1[j]
    for j in range(m_state):
        if not np.isfinite(y[j]):
            return False
    return True


def new_work(n_joints: int) -> np.ndarray:
    """rk4_steps_nb's scratch for n joints."""
    return np.empty((7, 5 * n_joints))


def n_steps_of(duration_s: float, dt_s: float) -> int:
    """duration_s / dt_s as a whole number of integration steps (refused when it is not one)."""
    n = round(duration_s / dt_s)
    if n < 0 or abs(n * dt_s - duration_s) > 1e-9 * max(1.0, abs(duration_s)):
        raise ValueError(f"duration_s: {duration_s!r} must be a non-negative multiple of dt_s = {dt_s!r}")
    return int(n)


class PlantReadings:
    """What a plant shows of its state y = [q, dq, theta, dtheta, x] (blocks of one entry per
    joint) and its clock; the subclass holds _y, _dt, _steps (integration steps so far) and _cpr
    (encoder counts per revolution). Shared with sim_plant.reference.two_link's Plant."""

    __slots__ = ()
    _y: np.ndarray
    _dt: float
    _steps: int
    _cpr: int

    def _block(self, k: int) -> np.ndarray:
        n = self._y.shape[0] // 5
        return self._y[k * n:(k + 1) * n]

    def encoder_counts(self) -> np.ndarray:
        """int64 (n,): floor(theta / (2 pi) * counts_per_rev)."""
        return rad_to_count(self._block(2), self._cpr)

    @property
    def dt_s(self) -> float:
        """Integration step, s (fixed for the plant's life: t_s is steps * dt_s)."""
        return self._dt

    @property
    def t_s(self) -> float:
        # steps * dt rather than a running sum, so t_s does not drift over 10^7 steps
        return self._steps * self._dt

    @property
    def q_rad(self) -> np.ndarray:
        return self._block(0).copy()

    @property
    def dq_rad_s(self) -> np.ndarray:
        return self._block(1).copy()

    @property
    def theta_rad(self) -> np.ndarray:
        return self._block(2).copy()

    @property
    def dtheta_rad_s(self) -> np.ndarray:
        return self._block(3).copy()

    @property
    def x_deg(self) -> np.ndarray:
        return self._block(4).copy()

    @property
    def torsion_deg(self) -> np.ndarray:
        return (self._block(2) - self._block(0)) * RAD2DEG

    @property
    def state(self) -> np.ndarray:
        """Copy of the state vector y (layout in the module docstring)."""
        return self._y.copy()



class Plant(PlantReadings):
    """An n-joint flexible arm, integrated on demand with a zero-order-hold motor torque."""

    __slots__ = ("_robot", "_dt", "_links", "_pj", "_y", "_work", "_steps", "_cpr", "_n", "_u", "_mount")

    def __init__(self, robot: Robot, q0_rad, theta0_rad=None, dt_s: float | None = None,
                 fixture: str = "arm") -> None:
        """At rest at q0 (rad); theta0 defaults to q0 (zero torsion); hysteresis state x0 = 0.

        fixture: what the arm is mounted in, the test benches of identification (host/ident):
          "arm"        the arm under gravity, eq. (1) (default);
          "clamped"    every link clamped at q0 (the joint torque acts on a fixed output);
          "decoupled"  the links taken off: the motors turn with friction and inertia alone."""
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
        if fixture not in MOUNTS:
            raise ValueError(f"fixture: {fixture!r} is not one of {', '.join(MOUNTS)}")
        self._robot, self._dt, self._n, self._mount = robot, dt, n, MOUNTS[fixture]
        self._links = link_model(robot)
        self._pj = joint_matrix(robot)
        self._y = np.zeros(5 * n)
        self._y[:n] = q0
        self._y[2 * n:3 * n] = th0
        self._work = new_work(n)
        self._u = np.zeros(n)
        self._steps = 0
        self._cpr = robot.encoder.counts_per_rev

    def advance(self, tau_motor_nm, duration_s: float) -> None:
        """Integrate duration_s (a multiple of dt_s) with the motor torque held constant."""
        steps = n_steps_of(duration_s, self._dt)
        u = self._u
        u[:] = tau_motor_nm
        # a Python loop: for 6 numbers cheaper than numpy's isfinite (the loop calls this 1,000 times a second)
        for v in u.tolist():
            if not math.isfinite(v):
                raise ValueError(f"tau_motor_nm: {tau_motor_nm!r} must be finite")
        if not rk4_steps_nb(self._links, self._pj, self._y, u, self._dt, steps, self._mount, self._work):
            raise FloatingPointError(f"plant state became non-finite between t = {self.t_s:.6f} s and "
                                     f"{(self._steps + steps) * self._dt:.6f} s: {self._y.tolist()}")
        self._steps += steps

    @property
    def robot(self) -> Robot:
        return self._robot

    @property
    def link_form(self) -> str:
        """Which form of eq. (1) the kernel runs: "planar2" (written out) or "tree" (RNEA/CRBA)."""
        return "planar2" if isinstance(self._links, np.ndarray) else "tree"

    @property
    def kernel_args(self) -> tuple:
        """(links, pj, mount) as rk4_steps_nb takes them (for loops compiled around the plant)."""
        return self._links, self._pj, self._mount

    @property
    def joint_torque_nm(self) -> np.ndarray:
        """tau of eqs. (1)-(2), including the damping term, Nm."""
        tau = np.empty(self._n)
        joint_torques_nb(self._pj, self._y, self._n, tau)
        return tau

    def copy(self) -> "Plant":
        new = Plant.__new__(Plant)
        new._robot, new._dt, new._n, new._pj, new._mount = self._robot, self._dt, self._n, self._pj, self._mount
        new._links = link_model(self._robot)          # the generic form's workspace is per plant
        new._y = self._y.copy()
        new._work = np.empty_like(self._work)
        new._u = np.zeros(self._n)
        new._steps = self._steps
        new._cpr = self._cpr
        return new


# --- free fall (Fig. 5): the whole loop in numba ------------------------------------------------

@dataclass(frozen=True)
class FreeFallResult:
    """Rows are t_s (every record_dt_s), columns the joints."""
    t_s: np.ndarray
    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    theta_rad: np.ndarray
    dtheta_rad_s: np.ndarray
    x_deg: np.ndarray
    torsion_deg: np.ndarray
    joint_torque_nm: np.ndarray
    counts: np.ndarray
    dt_s: float
    wall_s: float


@njit(cache=True, error_model="numpy")
def _free_fall_nb(links, pj, y, dt, n_records, sub, cpr, rec, counts) -> None:
    """rec[k] = y after k*sub steps (k = 0..n_records-1) with u = 0; counts likewise."""
    n = counts.shape[1]
    u = np.zeros(n)
    work = np.empty((7, y.shape[0]))
    for k in range(n_records):
        if k > 0:
            rk4_steps_nb(links, pj, y, u, dt, sub, 0, work)
        for j in range(y.shape[0]):
            rec[k, j] = y[j]
        for i in range(n):
            counts[k, i] = rad_to_count_nb(y[2 * n + i], cpr)


def free_fall(robot: Robot, t_end_s: float = 900.0, record_dt_s: float = 1e-3, theta0_rad=None,
              dt_s: float | None = None) -> FreeFallResult:
    """Fig. 5: u = 0 from q = theta = theta0 (default 0) at rest (x = 0), recorded every
    record_dt_s; the whole run in one compiled call."""
    q0 = np.zeros(robot.n_joints) if theta0_rad is None else theta0_rad
    plant = Plant(robot, q0_rad=q0, dt_s=dt_s)
    dt, n = plant.dt_s, robot.n_joints
    sub = n_steps_of(record_dt_s, dt)
    if sub == 0:
        raise ValueError(f"record_dt_s: {record_dt_s!r} must be at least dt_s = {dt!r}")
    n_records = n_steps_of(t_end_s, record_dt_s) + 1
    y = plant.state
    rec = np.empty((n_records, 5 * n))
    counts = np.empty((n_records, n), dtype=np.int64)
    links, pj, _ = plant.kernel_args
    t0 = time.perf_counter()
    _free_fall_nb(links, pj, y, dt, n_records, sub, float(robot.encoder.counts_per_rev), rec, counts)
    wall = time.perf_counter() - t0
    if not np.all(np.isfinite(rec[-1])):
        raise FloatingPointError(f"free fall: the plant state became non-finite (dt_s = {dt})")
    q, dq, th, dth, x = (rec[:, k * n:(k + 1) * n].copy() for k in range(5))
    torsion = (th - q) * RAD2DEG
    tau = joint_torque_nm(torsion, x, (dth - dq) * RAD2DEG, robot.joint)
    return FreeFallResult(t_s=np.arange(n_records) * record_dt_s, q_rad=q, dq_rad_s=dq, theta_rad=th,
                          dtheta_rad_s=dth, x_deg=x, torsion_deg=torsion, joint_torque_nm=tau, counts=counts,
                          dt_s=dt, wall_s=wall)


# --- open loop under a given torque sequence (identification's model) ------------------------

@njit(cache=True, error_model="numpy")
def _open_loop_nb(links, pj, y, u, dt, sub, mount, theta) -> bool:
    """theta[k] = the motor angles at t_k; u[k] is applied on [t_k, t_k+1] (zero-order hold)."""
    n = u.shape[1]
    work = np.empty((7, y.shape[0]))
    for k in range(u.shape[0]):
        for i in range(n):
            theta[k, i] = y[2 * n + i]
        if not rk4_steps_nb(links, pj, y, u[k], dt, sub, mount, work):
            return False
    return True


def open_loop_theta(robot: Robot, u_nm: np.ndarray, period_s: float, fixture: str = "arm",
                    q0_rad=None, dt_s: float | None = None) -> np.ndarray:
    """The motor angles theta [k, n] (rad) at the start of each period under the applied motor
    torques u_nm [k, n] (held per period), from rest at q0 (default 0) with zero torsion: the same
    integrator as Plant, the whole sequence in one compiled call (an identification fit runs it
    hundreds of times)."""
    n = robot.n_joints
    plant = Plant(robot, q0_rad=np.zeros(n) if q0_rad is None else q0_rad, dt_s=dt_s, fixture=fixture)
    u = np.ascontiguousarray(u_nm, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] != n:
        raise ValueError(f"u_nm: expected shape (k, {n}), got {u.shape}")
    sub = n_steps_of(period_s, plant.dt_s)
    theta = np.empty_like(u)
    links, pj, mount = plant.kernel_args
    if not _open_loop_nb(links, pj, plant.state, u, plant.dt_s, sub, mount, theta):
        raise FloatingPointError("open loop: the plant state became non-finite")
    return theta
