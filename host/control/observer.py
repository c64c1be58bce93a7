"""The generalized-momentum observer, eqs. (10)-(12), in float: the reference of
firmware/core/observer.c."""
from __future__ import annotations

from typing import Protocol

from host.control.friction import friction_nm
from host.control.params import JointControlParams


class ObserverState(Protocol):
    started: bool
    p_obs_nms: float
    omega_prev_rad_s: float
    r_prev_nm: float
    u_hist_nm: list[float]


def observer_update(p: JointControlParams, st: ObserverState, omega_obs_rad_s: float) -> float:
    """Eqs. (10)-(12), explicit Euler on the previous residual: r_k (the joint torque estimate), Nm.
    The applied torque is the command of d periods before the last one (u_hist[d])."""
    if not st.started:
        st.p_obs_nms = p.j_kgm2 * omega_obs_rad_s
    else:
        u_applied = st.u_hist_nm[p.actuation_delay_periods]
        st.p_obs_nms += p.ts_s * (u_applied - friction_nm(p, st.omega_prev_rad_s) - st.r_prev_nm)
    return p.l_per_s * (st.p_obs_nms - p.j_kgm2 * omega_obs_rad_s)
