"""Motor friction, eqs. (3)-(4), in float: the reference of firmware/core/friction.c."""
from __future__ import annotations

import math

from host.control.params import JointControlParams


def sigmoid(omega_rad_s: float, gamma_s_per_rad: float) -> float:
    """Eq. (4), 2/(1+exp(-gamma w)) - 1, evaluated as tanh(gamma w / 2): same function, no overflow."""
    return math.tanh(0.5 * gamma_s_per_rad * omega_rad_s)


def stribeck_exp(omega_rad_s: float, v_s_per_rad: float, mu: float) -> float:
    """exp(-V^-mu |w|^mu) of eq. (3). At w = 0 the limit is 0 for mu < 0 (|w|^mu -> inf), 1 for mu > 0."""
    a = abs(omega_rad_s)
    if a == 0.0:
        return 0.0 if mu < 0.0 else 1.0
    lg = mu * (math.log(a) - math.log(v_s_per_rad))   # log of V^-mu |w|^mu, no overflow of the power
    if lg > 700.0:
        return 0.0
    return math.exp(-math.exp(lg))


def friction_nm(params: JointControlParams, omega_rad_s: float) -> float:
    """Motor friction, eq. (3) with the sigmoid of eq. (4), Nm."""
    p = params
    return (sigmoid(omega_rad_s, p.gamma_s_per_rad)
            * (p.fc_nm + p.fs_nm * stribeck_exp(omega_rad_s, p.v_s_per_rad, p.mu))
            + p.b_nms_per_rad * omega_rad_s)
