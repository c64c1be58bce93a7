"""Root locus of the elastic joint with the virtual-sensor feedback u = Kp Delta~ (Sec. IV, Fig. 2).

Linearised joint, eqs. (18)-(21): P_l q = K theta, P_m theta = u + K q, P_l = H^ s^2 + K,
P_m = J s^2 + B s + K, and Delta~ = tau~ / K with tau~ = tau / (s/L + 1) (eq. 12).

Derived here from (18), (19) and (22): the closed-loop characteristic polynomial is
    (s/L + 1) (P_l P_m - K^2) - Kp H^ s^2 = 0,
so G(s) = -H^ s^2 / ((s/L + 1)(P_l P_m - K^2)) in 1 + Kp G = 0.
Eq. (25) as printed, G = [K - P_l((s/L + 1) P_m - 1)] / (K^2 (s/L + 1)), adds the number 1 to a
stiffness (Nm/rad): it is not dimensionally consistent, so both are drawn and the derived one is
the one this project uses.
"""
from __future__ import annotations

import numpy as np
from numpy.polynomial import polynomial as P

from host.control.params import JointControlParams
from sim_plant.dynamics import mass_matrix
from sim_plant.robot import Robot

DEG_PER_RAD = 180.0 / np.pi


def _sorted_roots(coeffs_low_first: np.ndarray) -> np.ndarray:
    return np.sort_complex(np.roots(coeffs_low_first[::-1]))


def linear_joint(joint: JointControlParams, robot: Robot) -> dict[str, float]:
    """Linearisation point: K = K1 (the initial slope of (14)-(16) at the origin, both terms),
    H^ = h22 (the decoupled inertia of the 2nd link, at q = 0), B, J of the motor."""
    h = mass_matrix(robot.tree, np.zeros(robot.n_joints))
    return {"K_nm_per_rad": joint.k1_nm_per_deg * DEG_PER_RAD, "H_kgm2": float(h[1, 1]),
            "J_kgm2": joint.j_kgm2, "B_nms_per_rad": joint.b_nms_per_rad, "L_per_s": joint.l_per_s}


def root_locus(joint: JointControlParams, robot: Robot, kp_range=(1e-2, 2e5), n: int = 400) -> dict:
    lin = linear_joint(joint, robot)
    K, H, J, B, L = (lin[k] for k in ("K_nm_per_rad", "H_kgm2", "J_kgm2", "B_nms_per_rad", "L_per_s"))
    Pl = np.array([K, 0.0, H])
    Pm = np.array([K, B, J])
    lag = np.array([1.0, 1.0 / L])
    nominal_den = P.polysub(P.polymul(Pl, Pm), [K * K])
    derived_base = P.polymul(lag, nominal_den)
    derived_kp = np.array([0.0, 0.0, -H])
    printed_base = P.polymul([K * K], lag)
    printed_kp = P.polysub([K], P.polymul(Pl, P.polysub(P.polymul(lag, Pm), [1.0])))
    # Kp > 0 only: at Kp = 0 the printed polynomial drops from degree 5 to 1.
    kps = np.geomspace(max(kp_range[0], 1e-2), kp_range[1], n)
    out = {"kp_range": kp_range, "linearisation": lin,
           "nominal_poles": _sorted_roots(nominal_den), "nominal_zeros": _sorted_roots(Pl)}
    for key, base, gain in (("derived", derived_base, derived_kp), ("printed", printed_base, printed_kp)):
        roots = np.array([_sorted_roots(P.polyadd(base, kp * gain)) for kp in kps])
        out[key] = {"kp": kps, "roots": roots, "max_real": roots.real.max(axis=1)}
    return out


def stable_kp_limit(rl: dict, key: str = "derived", origin_tol: float = 1e-6) -> float:
    """Largest Kp of the sweep up to which every root but the rigid-body one at s = 0 has Re < 0.

    Without position feedback the joint keeps a pole at the origin for every Kp (the constant
    coefficient of the characteristic polynomial is K*K - K^2 = 0), so that root is left out.
    """
    kps, roots = rl[key]["kp"], rl[key]["roots"]
    last = 0.0
    for kp, r in zip(kps, roots):
        rest = r[np.abs(r) > origin_tol * max(1.0, np.abs(r).max())]
        if np.any(rest.real >= 0.0):
            break
        last = float(kp)
    return last
