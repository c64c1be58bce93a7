"""Motor-drive friction, eqs. (3)-(4), taken as printed:

    f(v)   = sig(v) (Fc + Fs exp(-V^(-mu) |v|^mu)) + B v                       (3)
    sig(v) = 2 / (1 + exp(-gamma v)) - 1  =  tanh(gamma v / 2)                 (4)

v = dtheta/dt in rad/s. We evaluate sig as tanh(gamma v / 2): the same function, but it neither
overflows exp() for large negative gamma v nor loses precision near v = 0.
V^(-mu) |v|^mu is evaluated as (|v| / V)^mu. With Table II (mu = -2, V = 2) the exponential
is exp(-V^2 / v^2): friction rises from Fc near standstill (beyond the sigmoid's width ~2/gamma)
to Fc + Fs at high speed, plus the viscous B v: velocity strengthening, not the usual Stribeck
dip (see ../shared/notes/paper-notes.md). At v = 0 and mu < 0, |v|^mu is infinite and the
exponential's limit is 0; sig(0) = 0 anyway, so f(0) = 0 exactly, without a NaN.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from sim_plant.params import P_B, P_FC, P_FS, P_GAMMA, P_MU, P_V, PlantParams


def sigmoid(v_rad_s: np.ndarray | float, gamma_s_per_rad: np.ndarray | float) -> np.ndarray:
    """Eq. (4) as tanh(gamma v / 2)."""
    return np.tanh(0.5 * np.asarray(gamma_s_per_rad) * np.asarray(v_rad_s, dtype=np.float64))


def friction_torque_nm(v_rad_s: np.ndarray | float, coulomb_nm: np.ndarray | float,
                       stribeck_nm: np.ndarray | float, viscous_nms_per_rad: np.ndarray | float,
                       stribeck_vel_s_per_rad: np.ndarray | float, stribeck_shape: np.ndarray | float,
                       sigmoid_gamma_s_per_rad: np.ndarray | float) -> np.ndarray:
    """Eq. (3), vectorised with numpy broadcasting over all arguments."""
    v = np.asarray(v_rad_s, dtype=np.float64)
    mu = np.asarray(stribeck_shape, dtype=np.float64)
    with np.errstate(divide="ignore", over="ignore"):
        # 0^mu = inf for mu < 0 and (tiny)^mu may overflow: exp(-inf) = 0 is the correct limit.
        stribeck_exp = np.exp(-np.power(np.abs(v) / stribeck_vel_s_per_rad, mu))
    return (sigmoid(v, sigmoid_gamma_s_per_rad) * (coulomb_nm + stribeck_nm * stribeck_exp)
            + viscous_nms_per_rad * v)


def motor_friction_nm(params: PlantParams, dtheta_rad_s: np.ndarray) -> np.ndarray:
    """f(dtheta) for both motors; dtheta's last axis is the joint (size 2)."""
    m = params.motor
    return friction_torque_nm(dtheta_rad_s, m.coulomb_nm, m.stribeck_nm, m.viscous_nms_per_rad,
                              m.stribeck_vel_s_per_rad, m.stribeck_shape, m.sigmoid_gamma_s_per_rad)


@njit(cache=True)
def friction_nb(p: np.ndarray, i: int, v: float) -> float:
    """Eq. (3) for motor i on the packed parameter array."""
    return friction_core_nb(v, p[P_FC + i], p[P_FS + i], p[P_B + i], p[P_V + i], p[P_MU + i], p[P_GAMMA + i])


@njit(cache=True)
def friction_core_nb(v: float, fc: float, fs: float, b: float, vs: float, mu: float, gamma: float) -> float:
    """Eq. (3) on explicit parameters: the one formula of the 2-link and the n-joint kernels."""
    if v == 0.0:
        return 0.0  # sig(0) = 0; also avoids 0^mu for mu < 0
    a = (abs(v) / vs) ** mu
    return np.tanh(0.5 * gamma * v) * (fc + fs * np.exp(-a)) + b * v
