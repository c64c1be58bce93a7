"""Forward Bouc-Wen-like torsion-torque model, eqs. (14)-(16), with the joint damping of Sec. V.

Torsion D = theta - q and the hysteresis state x are in deg (Table II gives K1 in Nm/deg, K3 in
Nm/deg^3, the damping in Nm s/deg):

    alpha(D) = k1 D + k3 D^3                                                    (14)
    beta(x)  = k1 x + k3 x^3,  x = int dx/dt dt                                 (15)
    dx/dt    = dD/dt - psi |dD/dt| |x|^(eta-1) x - xi dD/dt |x|^eta             (16)
    tau      = w alpha(D) + (1 - w) beta(x) + Dmp dD/dt                         (Sec. V, tau = chi + D dDelta)

|x|^(eta-1) x is written sign(x) |x|^eta: the same for x != 0, and it avoids 0^(eta-1), which
is infinite for eta < 1.

Eq. (16) is rate-independent: dx = dD (1 - (psi sgn(dD x) + xi) |x|^eta). On a monotone branch
x saturates at x_sat = (psi + xi)^(-1/eta) (0.0116 deg with Table II); `x_along_path` integrates
x in the D domain, which is what the loop-shape tests and the virtual sensor reason in.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from sim_plant.params import P_DMP, P_ETA, P_K1, P_K3, P_PSI, P_W, P_XI, JointParams


def alpha_nm(torsion_deg: np.ndarray | float, k1_nm_per_deg: np.ndarray | float,
             k3_nm_per_deg3: np.ndarray | float) -> np.ndarray:
    """Eq. (14), the elastic (stiffening spring) term, Nm."""
    d = np.asarray(torsion_deg, dtype=np.float64)
    return k1_nm_per_deg * d + k3_nm_per_deg3 * d**3


def beta_nm(x_deg: np.ndarray | float, k1_nm_per_deg: np.ndarray | float,
            k3_nm_per_deg3: np.ndarray | float) -> np.ndarray:
    """Eq. (15), the hysteretic term: the same cubic applied to the state x, Nm."""
    return alpha_nm(x_deg, k1_nm_per_deg, k3_nm_per_deg3)


def x_rate_deg_s(dtorsion_deg_s: np.ndarray | float, x_deg: np.ndarray | float,
                 psi: np.ndarray | float, xi: np.ndarray | float, eta: np.ndarray | float) -> np.ndarray:
    """Eq. (16), dx/dt in deg/s."""
    dd = np.asarray(dtorsion_deg_s, dtype=np.float64)
    x = np.asarray(x_deg, dtype=np.float64)
    ax_eta = np.abs(x) ** eta
    return dd - psi * np.abs(dd) * np.sign(x) * ax_eta - xi * dd * ax_eta


def joint_torque_nm(torsion_deg: np.ndarray | float, x_deg: np.ndarray | float,
                    dtorsion_deg_s: np.ndarray | float, joint: JointParams) -> np.ndarray:
    """tau = w alpha(D) + (1 - w) beta(x) + Dmp dD/dt, Nm; last axis = joint."""
    w = joint.weight
    return (w * alpha_nm(torsion_deg, joint.k1_nm_per_deg, joint.k3_nm_per_deg3)
            + (1.0 - w) * beta_nm(x_deg, joint.k1_nm_per_deg, joint.k3_nm_per_deg3)
            + joint.damping_nms_per_deg * np.asarray(dtorsion_deg_s, dtype=np.float64))


def x_sat_deg(psi: np.ndarray | float, xi: np.ndarray | float, eta: np.ndarray | float) -> np.ndarray:
    """Bound of x on a monotone loading branch, where (psi + xi)|x|^eta = 1."""
    return (np.asarray(psi, dtype=np.float64) + xi) ** (-1.0 / np.asarray(eta, dtype=np.float64))


def x_along_path(torsion_path_deg: np.ndarray, x0_deg: float, psi: float, xi: float, eta: float,
                 substeps: int = 64) -> np.ndarray:
    """x at every point of a torsion path (one joint), eq. (16) in the D domain.

    Rate independence makes time irrelevant: between consecutive path points the direction of
    dD is fixed and dx/dD = 1 - (psi sgn(dD x) + xi)|x|^eta is integrated with RK4 in
    `substeps` sub-steps. The path should be sampled finely enough that it is monotone between
    samples (a reversal inside an interval is cut off at the sample).
    """
    path = np.ascontiguousarray(torsion_path_deg, dtype=np.float64)
    return _x_along_path_nb(path, float(x0_deg), float(psi), float(xi), float(eta), int(substeps))


@njit(cache=True)
def _dx_dd(x: float, direction: float, psi: float, xi: float, eta: float) -> float:
    ax_eta = abs(x) ** eta
    s = 1.0 if direction * x > 0.0 else (-1.0 if direction * x < 0.0 else 0.0)
    return 1.0 - (psi * s + xi) * ax_eta


@njit(cache=True)
def _x_along_path_nb(path: np.ndarray, x0: float, psi: float, xi: float, eta: float,
                     substeps: int) -> np.ndarray:
    out = np.empty(path.shape[0])
    x = x0
    out[0] = x
    for k in range(1, path.shape[0]):
        dd = path[k] - path[k - 1]
        if dd != 0.0:
            direction = 1.0 if dd > 0.0 else -1.0
            h = dd / substeps
            for _ in range(substeps):
                k1 = _dx_dd(x, direction, psi, xi, eta)
                k2 = _dx_dd(x + 0.5 * h * k1, direction, psi, xi, eta)
                k3 = _dx_dd(x + 0.5 * h * k2, direction, psi, xi, eta)
                k4 = _dx_dd(x + h * k3, direction, psi, xi, eta)
                x += h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
        out[k] = x
    return out


# --- numba versions on the packed parameter array ---------------------------------------------

@njit(cache=True)
def x_rate_nb(p: np.ndarray, i: int, dtorsion_deg_s: float, x_deg: float) -> float:
    """Eq. (16) for joint i, deg/s."""
    return x_rate_core_nb(dtorsion_deg_s, x_deg, p[P_PSI + i], p[P_XI + i], p[P_ETA + i])


@njit(cache=True)
def x_rate_core_nb(dtorsion_deg_s: float, x_deg: float, psi: float, xi: float, eta: float) -> float:
    """Eq. (16) on explicit parameters (the 2-link and the n-joint kernels), deg/s."""
    ax = abs(x_deg)
    # sqrt is several times cheaper than pow and Table II has eta = 1.5
    ax_eta = ax * np.sqrt(ax) if eta == 1.5 else ax ** eta
    sx = 1.0 if x_deg > 0.0 else (-1.0 if x_deg < 0.0 else 0.0)
    return dtorsion_deg_s - (psi * abs(dtorsion_deg_s) * sx + xi * dtorsion_deg_s) * ax_eta


@njit(cache=True)
def joint_torque_nb(p: np.ndarray, i: int, torsion_deg: float, x_deg: float, dtorsion_deg_s: float) -> float:
    """tau = w alpha(D) + (1 - w) beta(x) + Dmp dD/dt for joint i, Nm."""
    return joint_torque_core_nb(torsion_deg, x_deg, dtorsion_deg_s, p[P_K1 + i], p[P_K3 + i], p[P_W + i],
                                p[P_DMP + i])


@njit(cache=True)
def joint_torque_core_nb(torsion_deg: float, x_deg: float, dtorsion_deg_s: float, k1: float, k3: float,
                         w: float, dmp: float) -> float:
    """Eqs. (14)-(15) plus the damping of Sec. V on explicit parameters, Nm."""
    d, x = torsion_deg, x_deg
    return w * (k1 * d + k3 * d * d * d) + (1.0 - w) * (k1 * x + k3 * x * x * x) + dmp * dtorsion_deg_s
