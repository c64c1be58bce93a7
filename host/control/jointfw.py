"""Float reference of the joint driver step: the contract `firmware/core` (jfw_step) mirrors.

The algorithm, its order and its units are fixed by ARCHITECTURE.md ("The joint step"); every
block here names the paper's equation it implements (Ruderman, "Compensation of Nonlinear Torsion
in Flexible Joint Robots: Comparison of Two Approaches"):

    friction      f(w) = sig(w) (Fc + Fs exp(-V^-mu |w|^mu)) + B w                 (3), (4)
    observer      dp~/dt = u - f(w) - r,  r = L (p~ - J w)                          (10)-(12)
    virt. sensor  D~ = alpha^-1((r - (1-w) beta(x)) / w), x from eq. (16)          (13)-(16)
    control       u = Kp e + Kd de [+ Kp D~] + tau_ff                              (17), (26), (27)
    third config. (10)-(12) on the tracking error: d^ added, gains + J w_c^2, 2 J w_c   (dob.py)

Angles theta, q in rad; torsion D and hysteresis state x in deg (Table II gives K1, K3 per deg).
Scalar Python floats on purpose: one step is a handful of operations, and `math` on floats is
both faster than numpy on scalars and exactly IEEE double, which the fixed-point tests compare to.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from host.canbus.dbc import Mode
from host.control.control import control_law
from host.control.dob import dob_update
from host.control.hysteresis import InverseHysteresis
from host.control.observer import observer_update
from host.control.params import JointControlParams
from host.control.pll import pll_update


@dataclass
class JointInputs:
    enc_count: int           # encoder count c_k
    pos_ref_rad: float       # theta_r (Control I full) or q_r
    vel_ref_rad_s: float     # its derivative
    tau_ff_nm: float         # host feed-forward: u_r (8) or u~_r (27)
    mode: Mode


@dataclass
class JointOutputs:
    tau_cmd_nm: float        # saturated u_k, applied with the actuation delay
    theta_rad: float         # decoded motor angle
    omega_rad_s: float       # PLL velocity for the PD, vel + 2 bw e (ARCHITECTURE.md step 2)
    tau_obs_nm: float        # observer residual r_k, eqs. (10)-(12)
    torsion_est_deg: float   # virtual-sensor torsion D~_k, eq. (13)
    saturated: bool          # u_k was clipped to +-tau_max


@dataclass
class JointState:
    started: bool = False
    pll_pos_rad: float = 0.0
    pll_vel_rad_s: float = 0.0
    omega_prev_rad_s: float = 0.0    # omega_obs_{k-1}: the friction in (10) is evaluated on it
    p_obs_nms: float = 0.0           # p~, generalized-momentum estimate, eq. (10)
    r_prev_nm: float = 0.0           # r_{k-1}
    # u_hist[i] = u_{k-1-i}; u_hist[d] is the torque applied during the last period
    u_hist_nm: list[float] = field(default_factory=list)
    tff_hist_nm: list[float] = field(default_factory=list)   # the host's tau_ff beside u_hist
    dob_active: bool = False         # the disturbance observer ran in the last step (PD_VS_DOB)
    dob_p_nms: float = 0.0           # its momentum of the tracking error
    dob_prev_nm: float = 0.0         # d^_{k-1}
    hyst: InverseHysteresis | None = None

    @classmethod
    def initial(cls, params: JointControlParams) -> "JointState":
        return cls(u_hist_nm=[0.0] * (params.actuation_delay_periods + 1),
                   tff_hist_nm=[0.0] * (params.actuation_delay_periods + 1), hyst=InverseHysteresis.from_params(params))


def step(params: JointControlParams, state: JointState, inputs: JointInputs) -> JointOutputs:
    """One control period of one joint, ARCHITECTURE.md steps 1-6 in order. Mutates state."""
    p, st = params, state
    if st.hyst is None or len(st.u_hist_nm) != p.actuation_delay_periods + 1:
        fresh = JointState.initial(p)
        st.u_hist_nm, st.tff_hist_nm, st.hyst = fresh.u_hist_nm, fresh.tff_hist_nm, fresh.hyst
    mode = Mode(inputs.mode)
    # 1. encoder count -> motor angle
    theta = inputs.enc_count * (2.0 * math.pi / p.counts_per_rev)
    # 2. PLL velocity estimator (second-order tracking loop)
    omega_obs, omega = pll_update(p, st, theta)
    # 3. momentum observer (10)-(12), explicit Euler on the previous residual
    r = observer_update(p, st, omega_obs)
    # 4. virtual sensor (13)-(16)
    delta = st.hyst.step(r)
    # 3b. the third configuration's disturbance observer, off (and restarted) in the other modes
    dob = 0.0
    if mode == Mode.PD_VS_DOB:
        dob = dob_update(p, st, omega_obs, inputs.vel_ref_rad_s)
    else:
        st.dob_active = False
    # 5. control law
    u, sat = control_law(p, mode, inputs.pos_ref_rad, theta, inputs.vel_ref_rad_s, omega, delta,
                         inputs.tau_ff_nm + dob)
    # 6. shift the command history
    st.u_hist_nm.insert(0, u)
    st.u_hist_nm.pop()
    st.tff_hist_nm.insert(0, inputs.tau_ff_nm)
    st.tff_hist_nm.pop()
    st.dob_prev_nm = dob
    st.omega_prev_rad_s, st.r_prev_nm, st.started = omega_obs, r, True
    return JointOutputs(u, theta, omega, r, delta, sat)


class JointController:
    """One joint's float driver: `.step(JointInputs) -> JointOutputs`, `.reset()`."""

    def __init__(self, params: JointControlParams):
        self.params = params
        self.state = JointState.initial(params)

    def reset(self) -> None:
        self.state = JointState.initial(self.params)

    def step(self, inputs: JointInputs) -> JointOutputs:
        return step(self.params, self.state, inputs)
