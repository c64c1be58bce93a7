"""The PLL velocity estimator (ARCHITECTURE.md step 2) in float: the reference of
firmware/core/pll.c."""
from __future__ import annotations

from typing import Protocol

from host.control.params import JointControlParams


class PllState(Protocol):
    started: bool
    pll_pos_rad: float
    pll_vel_rad_s: float


def pll_update(p: JointControlParams, st: PllState, theta_rad: float) -> tuple[float, float]:
    """One sample of the second-order tracking loop; (omega_obs, omega) in rad/s.

    The integrator state lags by 2a/bw under an acceleration a (10 ms at 200 rad/s): smooth enough
    for the observer, whose own lag 1/L is as long, but too late for the Kd term. The derivative of
    the position estimate, vel + 2 bw e, has no steady lag under constant acceleration."""
    if not st.started:
        st.pll_pos_rad, st.pll_vel_rad_s = theta_rad, 0.0
        e = 0.0
    else:
        st.pll_pos_rad += p.ts_s * st.pll_vel_rad_s
        e = theta_rad - st.pll_pos_rad
        st.pll_pos_rad += p.ts_s * 2.0 * p.vel_bw_rad_s * e
        st.pll_vel_rad_s += p.ts_s * p.vel_bw_rad_s ** 2 * e
    return st.pll_vel_rad_s, st.pll_vel_rad_s + 2.0 * p.vel_bw_rad_s * e
