"""The control law and saturation (ARCHITECTURE.md step 5), in float: the reference of
firmware/core/control.c."""
from __future__ import annotations

import math

from host.canbus.dbc import Mode
from host.control.dob import dob_gains
from host.control.params import JointControlParams

RAD_PER_DEG = math.pi / 180.0


def control_law(p: JointControlParams, mode: Mode, pos_ref_rad: float, theta_rad: float,
                vel_ref_rad_s: float, omega_rad_s: float, torsion_deg: float,
                tau_ff_nm: float) -> tuple[float, bool]:
    """(u, saturated): FF_ONLY u = tau_ff; PD eq. (26); PD_VS eq. (27) with (17)'s virtual-sensor
    term Kp D~; PD_VS_DOB: PD_VS with dob_gains (the caller adds d^ to tau_ff, as jfw_step does);
    u clipped to +-tau_max."""
    e = pos_ref_rad - theta_rad
    de = vel_ref_rad_s - omega_rad_s
    if mode == Mode.FF_ONLY:
        u = tau_ff_nm
    elif mode == Mode.PD:
        u = p.kp_nm_per_rad * e + p.kd_nms_per_rad * de + tau_ff_nm
    else:
        kp, kd = dob_gains(p) if mode == Mode.PD_VS_DOB else (p.kp_nm_per_rad, p.kd_nms_per_rad)
        u = kp * (e + torsion_deg * RAD_PER_DEG) + kd * de + tau_ff_nm
    sat = abs(u) > p.tau_max_nm
    if sat:
        u = math.copysign(p.tau_max_nm, u)
    return u, sat
