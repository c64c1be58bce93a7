"""The third configuration's motor-side disturbance observer (mode PD_VS_DOB, issue 11 item 5), in
float: the reference of firmware/core/dob.c.

It is the generalized-momentum observer of eqs. (10)-(12) moved onto the tracking error: with
v = u - tau_ff (the torque beyond the host's feed-forward) and the motor's velocity error w - w_r,
    J d(w - w_r)/dt = v - d,   dp/dt = v - d^,   d^ = L_d (p - J (w - w_r)),
so that dd^/dt + L_d d^ = L_d d: d^ follows every torque the feed-forward did not plan (friction
and inertia errors, the joint torque of a wrong link model) with the bandwidth L_d. The observer
integrates the torque actually applied (saturated, delayed), so it cannot wind up.
"""
from __future__ import annotations

from typing import Protocol

from host.control.params import JointControlParams


class DobState(Protocol):
    dob_active: bool
    dob_p_nms: float
    dob_prev_nm: float
    u_hist_nm: list[float]
    tff_hist_nm: list[float]


def dob_update(p: JointControlParams, st: DobState, omega_obs_rad_s: float, vel_ref_rad_s: float) -> float:
    """d^_k, Nm, within +-tau_max (explicit Euler on d^_{k-1}, as observer_update). Starts at 0 when
    the observer was off in the last step (no bump when the mode switches on)."""
    jw = p.j_kgm2 * (omega_obs_rad_s - vel_ref_rad_s)
    if not st.dob_active:
        st.dob_p_nms = jw
    else:
        d = p.actuation_delay_periods
        v_applied = st.u_hist_nm[d] - st.tff_hist_nm[d]
        st.dob_p_nms += p.ts_s * (v_applied - st.dob_prev_nm)
    st.dob_active = True
    est = p.dob_l_per_s * (st.dob_p_nms - jw)
    return max(-p.tau_max_nm, min(p.tau_max_nm, est))


def dob_gains(p: JointControlParams) -> tuple[float, float]:
    """(Kp, Kd) of mode PD_VS_DOB: Table I's plus the stiffness w_c for the motor inertia J the
    observer leaves, a double pole at -w_c: Kp + J w_c^2, Nm/rad, and Kd + 2 J w_c, Nm s/rad."""
    w = p.dob_bw_rad_s
    return p.kp_nm_per_rad + p.j_kgm2 * w * w, p.kd_nms_per_rad + 2.0 * p.j_kgm2 * w
