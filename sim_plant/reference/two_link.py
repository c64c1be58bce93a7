"""REFERENCE ONLY (no run of the project uses it): the former written-out 2-link plant, as it was
before the paper's arm became one robot on the n-joint plant (sim_plant.plant). The tests hold the
n-joint plant to it bit for bit (tests/test_plant_links.py) and `make bench` times both side by
side; kernel_args / rk4_steps_nb / joint_torques_nb give it sim_plant.plant's kernel interface for
that. Its docstring below is the original.

The flexible-joint plant, eqs. (1)-(2), with friction (3)-(4) and the torsion model (14)-(16):

    H(q) ddq + C(q, dq) + G(q) = tau                                            (1)
    J ddtheta + tau = u - f(dtheta)                                             (2)
    tau = w alpha(D) + (1 - w) beta(x) + Dmp dD/dt,   D = (theta - q) in deg    (14)-(16), Sec. V

State vector y (10): [q1, q2, dq1, dq2, theta1, theta2, dtheta1, dtheta2, x1, x2]
(rad, rad/s, rad, rad/s, deg). Input: motor torque u (2,), zero-order hold. Output: the
encoder counts of theta (sim_plant.encoder).

Integrator: classical RK4 with a fixed step DEFAULT_DT_S = 1e-4 s (10 steps per 1 ms control
period, so torque changes always fall on step boundaries), plus local sub-stepping of a step
(up to 64x) only where it is needed, see `_substeps_needed`: while a motor crosses the friction
sigmoid's band under a large torque, and at very fast torsion rates where eq. (16) gets stiff.

Why this and not an implicit scheme or the ~1e-5 s step of the notes (measured, this machine):
- Stiffness: the sigmoid slope gamma Fc / 2 = 2500 Nm s/rad on J = 1 is a real eigenvalue of
  -2500 1/s (h lambda = 0.25 at 1e-4 s; RK4 is stable to 2.78); the joint modes with
  up to ~1e5 Nm/rad are ~450 rad/s (h omega = 0.045). Plain RK4 is stable up to 1e-3 s in the
  free fall. What a 1e-4 s step does not resolve is the sigmoid crossing under large torque
  (~1e-5 s at 400 rad/s^2): without sub-stepping the error under random +-400 Nm torques was
  first order, 1.2e-5 rad in theta at 1e-4 s; with it 1.0e-7 rad.
- Max difference to a 1e-6 s reference, theta [rad] / torsion [deg] / x [deg]:
                              dt = 5e-4        2.5e-4           1e-4             1e-5
    free fall 0.5 s           3e-8/2e-6/6e-6   1e-9/1e-7/2e-7   1.2e-9/7e-8/1.6e-7  2e-11/1e-9/3e-9
    torque step 60/-30 Nm     4e-8/7e-6/1e-5   6e-9/3e-7/2e-6   1.9e-9/1.4e-7/8e-7  1e-11/1e-9/2e-9
    random +-400 Nm per ms    6e-7/5e-5/2e-4   1e-7/9e-6/5e-5   1.0e-7/1.6e-6/1.4e-5 2e-10/1e-8/7e-8
  Observed order ~2 (kinks: |dD/dt| in (16), |x|^1.5 at x = 0). One encoder count is 3.8e-4 rad.
- 900 s free fall (Fig. 5): 1e-4 s vs 5e-5 s differ by at most 1.4e-9 rad in theta over the
  whole run and the encoder counts are identical in all 900,001 records; 2e-4 s vs 5e-5 s:
  <= 1.5e-9 rad at t = 1, 5, 50, 300, 900 s. Final state: theta = [-90.012, 0.0021] deg.
- Cost: ~1.3e6 steps/s, the 900 s free fall in ~6-7 s wall (2 cores, one used), compile
  ~3 s once (cached). Plant.advance of one 1 ms period ~7 us.
1e-4 s keeps a 2.5x margin on the hysteresis stability limit (|dD/dt| ~ 200 deg/s before the
sub-stepping has to step in) at a cost well inside the 30 s budget.
"""
from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from sim_plant.encoder import rad_to_count_nb
from sim_plant.friction import friction_nb
from sim_plant.hysteresis import joint_torque_nb, joint_torque_nm, x_rate_nb
from sim_plant.params import FIXTURES, P_ETA, P_FIXTURE, P_GAMMA, P_J, P_M2, P_PSI, P_XI, PlantParams, pack
# the readings and the result record are the one plant's (data, not arithmetic); every kernel
# below is the former plant's, frozen
from sim_plant.plant import FreeFallResult, PlantReadings
from sim_plant.reference.rigid_body import coriolis_nb, gravity_nb, inertia_nb

RAD2DEG = 180.0 / math.pi
N_STATE = 10
IQ, IDQ, ITH, IDTH, IX = 0, 2, 4, 6, 8  # offsets of the per-joint pairs in y

DEFAULT_DT_S = 1e-4
SIGMOID_BAND = 6.0    # |gamma dtheta| below which the sigmoid (4) is not yet flat (tanh(3) = 0.995)
SIGMOID_RES = 0.5     # max change of gamma dtheta per sub-step inside the band
HYST_RES = 0.5        # max (local rate of eq. 16) x (sub-step)
MAX_SUBSTEPS = 64



@njit(cache=True)
def _rhs(p: np.ndarray, y: np.ndarray, u1: float, u2: float, dy: np.ndarray) -> None:
    q1, q2, dq1, dq2 = y[0], y[1], y[2], y[3]
    th1, th2, dth1, dth2 = y[4], y[5], y[6], y[7]
    x1, x2 = y[8], y[9]
    d1 = (th1 - q1) * RAD2DEG
    d2 = (th2 - q2) * RAD2DEG
    dd1 = (dth1 - dq1) * RAD2DEG
    dd2 = (dth2 - dq2) * RAD2DEG
    tau1 = joint_torque_nb(p, 0, d1, x1, dd1)
    tau2 = joint_torque_nb(p, 1, d2, x2, dd2)
    # eq. (1): ddq = H^-1 (tau - C - G), the 2x2 inverse written out
    h11, h12, h22 = inertia_nb(p, q2)
    c1, c2 = coriolis_nb(p, q2, dq1, dq2)
    g1, g2 = gravity_nb(p, q1, q2)
    r1 = tau1 - c1 - g1
    r2 = tau2 - c2 - g2
    inv_det = 1.0 / (h11 * h22 - h12 * h12)
    dy[0] = dq1
    dy[1] = dq2
    dy[2] = (h22 * r1 - h12 * r2) * inv_det
    dy[3] = (h11 * r2 - h12 * r1) * inv_det
    # eq. (2)
    dy[4] = dth1
    dy[5] = dth2
    dy[6] = (u1 - friction_nb(p, 0, dth1) - tau1) / p[P_J]
    dy[7] = (u2 - friction_nb(p, 1, dth2) - tau2) / p[P_J + 1]
    # eq. (16)
    dy[8] = x_rate_nb(p, 0, dd1, x1)
    dy[9] = x_rate_nb(p, 1, dd2, x2)


@njit(cache=True)
def _rhs_fixture(p: np.ndarray, y: np.ndarray, u1: float, u2: float, dy: np.ndarray) -> None:
    """The test benches of identification (Plant(fixture=...)): the links stand still where they
    were mounted; "clamped" (P_FIXTURE 1) keeps eqs. (2), (14)-(16) on a fixed output, "decoupled"
    (2, the link taken off) leaves the motors with inertia and friction alone (no joint torque, no
    torsion for eq. 16 to follow). Apart from _rhs so that the arm's kernel stays as it was (a
    branch inside it cost ~20 % of the free fall's speed, measured)."""
    decoupled = p[P_FIXTURE] == 2.0
    for i in range(2):
        d = (y[ITH + i] - y[IQ + i]) * RAD2DEG
        dd = (y[IDTH + i] - y[IDQ + i]) * RAD2DEG
        tau = 0.0 if decoupled else joint_torque_nb(p, i, d, y[IX + i], dd)
        dy[IQ + i] = 0.0
        dy[IDQ + i] = 0.0
        dy[ITH + i] = y[IDTH + i]
        dy[IDTH + i] = ((u1 if i == 0 else u2) - friction_nb(p, i, y[IDTH + i]) - tau) / p[P_J + i]
        dy[IX + i] = 0.0 if decoupled else x_rate_nb(p, i, dd, y[IX + i])


@njit(cache=True)
def _rk4_step(p: np.ndarray, y: np.ndarray, u1: float, u2: float, h: float, work: np.ndarray,
              out: np.ndarray) -> None:
    """out = one classical RK4 step of size h from y (y unchanged); work rows 0-4 are scratch."""
    k1, k2, k3, k4, yt = work[0], work[1], work[2], work[3], work[4]
    # the four stages written out per mounting: one inlined dispatcher per stage cost the arm 7 %
    # of its free-fall speed (A/B, min of 12 runs), these two copies nothing
    if p[P_FIXTURE] != 0.0:
        _rhs_fixture(p, y, u1, u2, k1)
        for j in range(N_STATE):
            yt[j] = y[j] + 0.5 * h * k1[j]
        _rhs_fixture(p, yt, u1, u2, k2)
        for j in range(N_STATE):
            yt[j] = y[j] + 0.5 * h * k2[j]
        _rhs_fixture(p, yt, u1, u2, k3)
        for j in range(N_STATE):
            yt[j] = y[j] + h * k3[j]
        _rhs_fixture(p, yt, u1, u2, k4)
    else:
        _rhs(p, y, u1, u2, k1)
        for j in range(N_STATE):
            yt[j] = y[j] + 0.5 * h * k1[j]
        _rhs(p, yt, u1, u2, k2)
        for j in range(N_STATE):
            yt[j] = y[j] + 0.5 * h * k2[j]
        _rhs(p, yt, u1, u2, k3)
        for j in range(N_STATE):
            yt[j] = y[j] + h * k3[j]
        _rhs(p, yt, u1, u2, k4)
    sixth = h / 6.0
    for j in range(N_STATE):
        out[j] = y[j] + sixth * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])


@njit(cache=True)
def _substeps_needed(p: np.ndarray, y0: np.ndarray, y1: np.ndarray, dt: float) -> int:
    """How many sub-steps the step y0 -> y1 (size dt) needs, for two local stiff spots.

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
    for i in range(2):
        mi = joint_substeps_nb(y0[IDTH + i], y1[IDTH + i], y0[IX + i], y1[IX + i],
                               y0[IDTH + i] - y0[IDQ + i], y1[IDTH + i] - y1[IDQ + i],
                               p[P_GAMMA + i], p[P_PSI + i], p[P_XI + i], p[P_ETA + i], dt)
        if mi > m:
            m = mi
    return min(m, MAX_SUBSTEPS)


@njit(cache=True)
def joint_substeps_nb(v0: float, v1: float, x0: float, x1: float, w0: float, w1: float, gamma: float,
                      psi: float, xi: float, eta: float, dt: float) -> int:
    """_substeps_needed's criterion for one joint (also the n-joint plant's, sim_plant.narm): motor
    speeds v, hysteresis states x (deg) and torsion rates w = dtheta - dq (rad/s) at both ends."""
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


@njit(cache=True)
def _rk4_steps(p: np.ndarray, y: np.ndarray, u1: float, u2: float, dt: float, n_steps: int,
               work: np.ndarray) -> bool:
    """n_steps of RK4 (sub-stepped where needed) with constant u, in place on y; work is
    (6, N_STATE) scratch. Returns whether y is still finite."""
    y1 = work[5]
    for _ in range(n_steps):
        _rk4_step(p, y, u1, u2, dt, work, y1)
        m = _substeps_needed(p, y, y1, dt)
        if m > 1:
            h = dt / m
            for _ in range(m):
                _rk4_step(p, y, u1, u2, h, work, y1)
                for j in range(N_STATE):
                    y[j] = y1[j]
        else:
            for j in range(N_STATE):
                y[j] = y1[j]
    for j in range(N_STATE):
        if not np.isfinite(y[j]):
            return False
    return True


@njit(cache=True)
def _joint_torques(p: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    t1 = joint_torque_nb(p, 0, (y[4] - y[0]) * RAD2DEG, y[8], (y[6] - y[2]) * RAD2DEG)
    t2 = joint_torque_nb(p, 1, (y[5] - y[1]) * RAD2DEG, y[9], (y[7] - y[3]) * RAD2DEG)
    return t1, t2


def _n_steps(duration_s: float, dt_s: float) -> int:
    n = round(duration_s / dt_s)
    if n < 0 or abs(n * dt_s - duration_s) > 1e-9 * max(1.0, abs(duration_s)):
        raise ValueError(f"duration_s: {duration_s!r} must be a non-negative multiple of dt_s = {dt_s!r}")
    return int(n)


class Plant(PlantReadings):
    """Two-joint flexible arm, integrated on demand with a zero-order-hold motor torque."""

    __slots__ = ("_params", "_dt", "_p", "_y", "_work", "_steps", "_cpr")

    def __init__(self, params: PlantParams, q0_rad, theta0_rad=None, dt_s: float | None = None,
                 fixture: str = "arm") -> None:
        """At rest at q0 (rad); theta0 defaults to q0 (zero torsion); hysteresis state x0 = 0.

        fixture: what the arm is mounted in, the test benches of identification (host/ident):
          "arm"        the two-link arm under gravity, eq. (1) (default);
          "clamped"    both links clamped at q0 (the joint torque acts on a fixed output);
          "decoupled"  the links taken off: the motors turn with friction and inertia alone."""
        q0 = np.asarray(q0_rad, dtype=np.float64)
        th0 = q0 if theta0_rad is None else np.asarray(theta0_rad, dtype=np.float64)
        if q0.shape != (2,) or th0.shape != (2,):
            raise ValueError(f"q0_rad, theta0_rad: expected shape (2,), got {q0.shape}, {th0.shape}")
        if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(th0))):
            raise ValueError("q0_rad, theta0_rad: must be finite")
        dt = DEFAULT_DT_S if dt_s is None else float(dt_s)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"dt_s: {dt_s!r} must be a positive number of seconds")
        self._params = params
        self._dt = dt
        if fixture not in FIXTURES:
            raise ValueError(f"fixture: {fixture!r} is not one of {', '.join(FIXTURES)}")
        self._p = pack(params)
        self._p[P_FIXTURE] = FIXTURES[fixture]
        self._y = np.zeros(N_STATE)
        self._y[IQ:IQ + 2] = q0
        self._y[ITH:ITH + 2] = th0
        self._work = np.empty((6, N_STATE))
        self._steps = 0
        self._cpr = params.encoder.counts_per_rev

    def advance(self, tau_motor_nm, duration_s: float) -> None:
        """Integrate duration_s (a multiple of dt_s) with the motor torque held constant."""
        n = _n_steps(duration_s, self._dt)
        u1, u2 = float(tau_motor_nm[0]), float(tau_motor_nm[1])
        if not (math.isfinite(u1) and math.isfinite(u2)):
            raise ValueError(f"tau_motor_nm: {tau_motor_nm!r} must be finite")
        if not _rk4_steps(self._p, self._y, u1, u2, self._dt, n, self._work):
            raise FloatingPointError(f"plant state became non-finite between t = {self.t_s:.6f} s and "
                                     f"{(self._steps + n) * self._dt:.6f} s: {self._y.tolist()}")
        self._steps += n

    @property
    def params(self) -> PlantParams:
        return self._params

    @property
    def joint_torque_nm(self) -> np.ndarray:
        """tau of eqs. (1)-(2), including the damping term, Nm."""
        return np.array(_joint_torques(self._p, self._y))

    def copy(self) -> "Plant":
        new = Plant.__new__(Plant)
        new._params = self._params
        new._dt = self._dt
        new._p = self._p.copy()
        new._y = self._y.copy()
        new._work = np.empty_like(self._work)
        new._steps = self._steps
        new._cpr = self._cpr
        return new


# --- free fall (Fig. 5): the whole loop in numba ------------------------------------------------

@njit(cache=True)
def _free_fall_nb(p: np.ndarray, y: np.ndarray, dt: float, n_records: int, sub: int, cpr: float,
                  rec: np.ndarray, counts: np.ndarray) -> None:
    """rec[k] = y after k*sub steps (k = 0..n_records-1) with u = 0; counts likewise."""
    work = np.empty((6, N_STATE))
    for k in range(n_records):
        if k > 0:
            _rk4_steps(p, y, 0.0, 0.0, dt, sub, work)
        for j in range(N_STATE):
            rec[k, j] = y[j]
        counts[k, 0] = rad_to_count_nb(y[4], cpr)
        counts[k, 1] = rad_to_count_nb(y[5], cpr)


def free_fall(params: PlantParams, t_end_s: float = 900.0, record_dt_s: float = 1e-3,
              theta0_rad=(0.0, 0.0), dt_s: float | None = None) -> FreeFallResult:
    """Fig. 5: u = 0 from q = theta = theta0 at rest (x = 0), recorded every record_dt_s."""
    dt = DEFAULT_DT_S if dt_s is None else float(dt_s)
    sub = _n_steps(record_dt_s, dt)
    if sub == 0:
        raise ValueError(f"record_dt_s: {record_dt_s!r} must be at least dt_s = {dt!r}")
    n_records = _n_steps(t_end_s, record_dt_s) + 1
    plant = Plant(params, q0_rad=theta0_rad, dt_s=dt)
    y = plant.state
    rec = np.empty((n_records, N_STATE))
    counts = np.empty((n_records, 2), dtype=np.int64)
    t0 = time.perf_counter()
    _free_fall_nb(plant._p, y, dt, n_records, sub, float(params.encoder.counts_per_rev), rec, counts)
    wall = time.perf_counter() - t0
    if not np.all(np.isfinite(rec[-1])):
        raise FloatingPointError(f"free fall: the plant state became non-finite (dt_s = {dt})")
    q, th = rec[:, IQ:IQ + 2], rec[:, ITH:ITH + 2]
    dq, dth, x = rec[:, IDQ:IDQ + 2], rec[:, IDTH:IDTH + 2], rec[:, IX:IX + 2]
    torsion = (th - q) * RAD2DEG
    tau = joint_torque_nm(torsion, x, (dth - dq) * RAD2DEG, params.joint)
    return FreeFallResult(t_s=np.arange(n_records) * record_dt_s, q_rad=q.copy(), dq_rad_s=dq.copy(),
                          theta_rad=th.copy(), dtheta_rad_s=dth.copy(), x_deg=x.copy(),
                          torsion_deg=torsion, joint_torque_nm=tau, counts=counts, dt_s=dt, wall_s=wall)


# --- open loop under a given torque sequence (identification's model) ------------------------

@njit(cache=True)
def _open_loop_nb(p: np.ndarray, y: np.ndarray, u: np.ndarray, dt: float, sub: int,
                  theta: np.ndarray) -> bool:
    """theta[k] = the motor angles at t_k; u[k] is applied on [t_k, t_k+1] (zero-order hold)."""
    work = np.empty((6, N_STATE))
    for k in range(u.shape[0]):
        theta[k, 0] = y[4]
        theta[k, 1] = y[5]
        if not _rk4_steps(p, y, u[k, 0], u[k, 1], dt, sub, work):
            return False
    return True


def open_loop_theta(params: PlantParams, u_nm: np.ndarray, period_s: float, fixture: str = "arm",
                    q0_rad=(0.0, 0.0), dt_s: float | None = None) -> np.ndarray:
    """The motor angles theta [n, 2] (rad) at the start of each period under the applied motor
    torques u_nm [n, 2] (held per period), from rest at q0 with zero torsion: the same integrator
    as Plant, the whole sequence in one compiled call (an identification fit runs it hundreds of
    times)."""
    plant = Plant(params, q0_rad=q0_rad, dt_s=dt_s, fixture=fixture)
    u = np.ascontiguousarray(u_nm, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] != 2:
        raise ValueError(f"u_nm: expected shape (n, 2), got {u.shape}")
    sub = _n_steps(period_s, plant.dt_s)
    theta = np.empty_like(u)
    if not _open_loop_nb(plant._p, plant.state, u, plant.dt_s, sub, theta):
        raise FloatingPointError("open loop: the plant state became non-finite")
    return theta


# --- the interface of sim_plant.plant's kernels, for the bench's side-by-side runs -------------

def kernel_args(params: PlantParams, payload_kg: float = 0.0) -> tuple:
    """(links, pj, mount) as sim_plant.plant.Plant.kernel_args: here the packed parameters twice
    (a payload on link 2's mass, as Robot.with_payload), mount 0."""
    p = pack(params)
    p[P_M2] += payload_kg
    return p, p, 0


@njit(cache=True)
def rk4_steps_nb(links, pj, y, u, dt, n_steps, mount, work) -> bool:
    """sim_plant.plant.rk4_steps_nb's signature on this plant (links = pj = the packed array)."""
    return _rk4_steps(links, y, u[0], u[1], dt, n_steps, work)


@njit(cache=True)
def joint_torques_nb(pj, y, n, tau) -> None:
    t1, t2 = _joint_torques(pj, y)
    tau[0] = t1
    tau[1] = t2
