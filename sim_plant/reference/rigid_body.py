"""Rigid-link dynamics of the two-link planar arm, the left-hand side of eq. (1):
H(q) ddq + C(q, dq) + G(q).

Derived from first principles (Spong, Hutchinson, Vidyasagar, "Robot Modeling and Control",
two-link planar arm, Sec. 7.4) with l1 = l2 = l, lc1 = lc2 = lc = com_ratio*l, I1 = I2 = I and
link masses (m1, m2) from `links.mass_convention`:

    h11 = m1 lc^2 + m2 (l^2 + lc^2 + 2 l lc cos q2) + 2 I
    h12 = m2 (lc^2 + l lc cos q2) + I
    h22 = m2 lc^2 + I
    c1  = -m2 l lc sin q2 (2 dq1 dq2 + dq2^2)
    c2  =  m2 l lc sin q2 dq1^2
    G   = dP/dq with P = m1 g lc sin q1 + m2 g (l sin q1 + lc sin(q1 + q2)):
    g1  = (m1 lc + m2 l) g cos q1 + m2 lc g cos(q1 + q2)
    g2  = m2 lc g cos(q1 + q2)

q1 = -90 deg hangs down (Z up: the link tip is at Z = l sin q1, as eq. (29)).

The paper's printed terms (Sec. V, assumption m1 = 2 m2 = m, lc = l/2):
    h11 = m l^2 (0.875 + 0.5 cos q2) + 2I        -> matches "half"  (m2 = m/2)
    h12 = m l^2 (0.25 + 0.5 cos q2) + I          -> matches "equal" (m2 = m)
    h22 = 0.25 m l^2 + I                         -> "equal"
    c1  = -0.5 m l^2 sin q2 (2 dq2 dq1 + dq2^2)  -> "equal"
    c2  = 0.5 m l^2 sin q2 dq1^2                 -> "equal"
    g1  = m l g (1.5 cos q1 + 0.5 cos(q1 + q2))  -> "equal"
    g2  = 0.5 m l g cos(q1 + q2)                 -> "equal"
so with "equal" only h11 differs from print: derived h11 = m l^2 (1.5 + cos q2) + 2I. The printed
mix is not an inertia matrix: with Table II values det H < 0 for |q2| below about 37 deg
(`printed_inertia_matrix`, kept only so a test can show this).

The numpy functions serve the host's feed-forward; the `*_nb` numba functions, on the packed
parameter array of `params.pack`, serve the plant kernel. Both implement the same formulas and a
test checks them against each other and against Pinocchio.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from sim_plant.params import P_G, P_I, P_L, P_LC, P_M1, P_M2, PlantParams


def _geometry(params: PlantParams) -> tuple[float, float, float, float, float, float]:
    m1, m2 = params.links.masses_kg
    lk = params.links
    return m1, m2, lk.length_m, lk.com_m, lk.inertia_kgm2, lk.gravity_m_s2


def inertia_matrix(params: PlantParams, q_rad: np.ndarray) -> np.ndarray:
    """H(q), 2x2, kg m^2 (symmetric positive definite); q of shape (..., 2) gives (..., 2, 2)."""
    m1, m2, l, lc, inertia, _ = _geometry(params)
    c2 = np.cos(np.asarray(q_rad)[..., 1])
    h11 = m1 * lc**2 + m2 * (l**2 + lc**2 + 2.0 * l * lc * c2) + 2.0 * inertia
    h12 = m2 * (lc**2 + l * lc * c2) + inertia
    h22 = np.full_like(c2, m2 * lc**2 + inertia)
    return np.stack([np.stack([h11, h12], axis=-1), np.stack([h12, h22], axis=-1)], axis=-2)


def coriolis_vector(params: PlantParams, q_rad: np.ndarray, dq_rad_s: np.ndarray) -> np.ndarray:
    """C(q, dq), the Coriolis/centrifugal torque vector of eq. (1), Nm; rows (..., 2) as q."""
    _, m2, l, lc, _, _ = _geometry(params)
    h = -m2 * l * lc * np.sin(np.asarray(q_rad)[..., 1])
    dq = np.asarray(dq_rad_s)
    dq1, dq2 = dq[..., 0], dq[..., 1]
    return np.stack([h * (2.0 * dq1 * dq2 + dq2**2), -h * dq1**2], axis=-1)


def gravity_vector(params: PlantParams, q_rad: np.ndarray) -> np.ndarray:
    """G(q) = dP/dq, Nm; rows (..., 2) as q."""
    m1, m2, l, lc, _, g = _geometry(params)
    q = np.asarray(q_rad)
    c12 = np.cos(q[..., 0] + q[..., 1])
    return np.stack([(m1 * lc + m2 * l) * g * np.cos(q[..., 0]) + m2 * lc * g * c12, m2 * lc * g * c12], axis=-1)


def potential_energy_j(params: PlantParams, q_rad: np.ndarray) -> float:
    """P(q) = m1 g lc sin q1 + m2 g (l sin q1 + lc sin(q1 + q2)), J (zero with the arm horizontal)."""
    m1, m2, l, lc, _, g = _geometry(params)
    return float(m1 * g * lc * np.sin(q_rad[0]) + m2 * g * (l * np.sin(q_rad[0]) + lc * np.sin(q_rad[0] + q_rad[1])))


def printed_inertia_matrix(params: PlantParams, q_rad: np.ndarray) -> np.ndarray:
    """H(q) exactly as printed in Sec. V (NOT an inertia matrix: indefinite near q2 = 0).
    Only for documenting the inconsistency; the plant never uses it."""
    m, l, inertia = params.links.mass_kg, params.links.length_m, params.links.inertia_kgm2
    c2 = np.cos(q_rad[1])
    h11 = m * l**2 * (0.875 + 0.5 * c2) + 2.0 * inertia
    h12 = m * l**2 * (0.25 + 0.5 * c2) + inertia
    h22 = 0.25 * m * l**2 + inertia
    return np.array([[h11, h12], [h12, h22]])


# --- numba versions on the packed parameter array (same formulas as above) --------------------

@njit(cache=True)
def inertia_nb(p: np.ndarray, q2: float) -> tuple[float, float, float]:
    """(h11, h12, h22) of H(q); H depends on q2 only."""
    m1, m2, l, lc, inertia = p[P_M1], p[P_M2], p[P_L], p[P_LC], p[P_I]
    c2 = np.cos(q2)
    h11 = m1 * lc * lc + m2 * (l * l + lc * lc + 2.0 * l * lc * c2) + 2.0 * inertia
    h12 = m2 * (lc * lc + l * lc * c2) + inertia
    h22 = m2 * lc * lc + inertia
    return h11, h12, h22


@njit(cache=True)
def coriolis_nb(p: np.ndarray, q2: float, dq1: float, dq2: float) -> tuple[float, float]:
    h = -p[P_M2] * p[P_L] * p[P_LC] * np.sin(q2)
    return h * (2.0 * dq1 * dq2 + dq2 * dq2), -h * dq1 * dq1


@njit(cache=True)
def gravity_nb(p: np.ndarray, q1: float, q2: float) -> tuple[float, float]:
    m1, m2, l, lc, g = p[P_M1], p[P_M2], p[P_L], p[P_LC], p[P_G]
    c12 = np.cos(q1 + q2)
    g2 = m2 * lc * g * c12
    return (m1 * lc + m2 * l) * g * np.cos(q1) + g2, g2


@njit(cache=True)
def potential_nb(p: np.ndarray, q1: float, q2: float) -> float:
    m1, m2, l, lc, g = p[P_M1], p[P_M2], p[P_L], p[P_LC], p[P_G]
    return m1 * g * lc * np.sin(q1) + m2 * g * (l * np.sin(q1) + lc * np.sin(q1 + q2))
