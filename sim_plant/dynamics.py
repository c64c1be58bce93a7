"""Rigid-body terms of eq. (1), H(q) ddq + C(q, dq) dq + G(q) = tau, for a tree of revolute joints,
compiled (numba), on the constants of `KinematicTree` extracted once from Pinocchio.

- `rnea_nb`: recursive Newton-Euler (Featherstone, "Rigid Body Dynamics Algorithms", Table 5.1):
  tau = H ddq + C dq + G; with ddq = 0 it is the bias C dq + G the forward dynamics needs.
- `crba_nb`: composite rigid bodies (Featherstone Table 6.2): H, each composite held as its mass,
  centre of mass and inertia about that centre, which stays a rigid-body inertia under the
  parent transforms (10 numbers instead of a 6x6 block).
- `forward_dynamics_nb`: ddq = H^-1 (tau - C dq - G), Cholesky of H in place.
Tests check all three against pinocchio.rnea / crba / aba to 1e-9 on random states.

Why our own and not Pinocchio in the loop: the plant evaluates these 4 times per RK4 step,
40,000 times per simulated second, inside the compiled RK4; Pinocchio's Python bindings cannot be
called from numba, so using them would return to the interpreter at every stage.

Conventions: spatial vectors as Featherstone's (angular part first), each split into two
3-vectors; joint i's frame is child = R_i x + p_i in its parent's frame, R_i = R_placement
R_axis(q_i) as Pinocchio (oMi = oMparent * placement * joint(q)); gravity enters as the base's
acceleration -g. The work arrays `ws` are allocated once per plant (no allocation per call).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_plant.robot import KinematicTree

# --- the planar two-joint chain: eq. (1) written out ------------------------------------------
# Spong, Hutchinson, Vidyasagar, "Robot Modeling and Control", Sec. 7.4, with each link's centre
# of mass on its x axis at lc_i, izz_i about it, joint 2 at l along link 1's x axis, gravity g
# along -y of the base:
#     h11 = m1 lc1^2 + m2 (l^2 + lc2^2 + 2 l lc2 cos q2) + I1 + I2
#     h12 = m2 (lc2^2 + l lc2 cos q2) + I2,   h22 = m2 lc2^2 + I2
#     c1  = -m2 l lc2 sin q2 (2 dq1 dq2 + dq2^2),   c2 = m2 l lc2 sin q2 dq1^2
#     g1  = (m1 lc1 + m2 l) g cos q1 + m2 lc2 g cos(q1 + q2),   g2 = m2 lc2 g cos(q1 + q2)
# Only izz enters (both joints turn about z); the paper's printed terms and why they are not an
# inertia matrix: sim_plant/reference/rigid_body.py and ../shared/notes/paper-notes.md.
P2_M1, P2_M2, P2_L, P2_LC1, P2_LC2, P2_I1, P2_I2, P2_G = range(8)


def planar2_constants(tree: KinematicTree) -> np.ndarray | None:
    """[m1, m2, l, lc1, lc2, I1, I2, g] when the tree is a planar chain of two revolute joints
    about z with the geometry above (the paper's arm), else None (the generic terms apply)."""
    if tree.n_joints != 2 or tree.parent.tolist() != [-1, 0]:
        return None
    z = np.array([0.0, 0.0, 1.0])
    if not (np.array_equal(tree.axis[0], z) and np.array_equal(tree.axis[1], z)
            and np.array_equal(tree.rot[0], np.eye(3)) and np.array_equal(tree.rot[1], np.eye(3))):
        return None
    l, ly, _ = tree.trans[1]
    g = tree.gravity_m_s2
    if ly != 0.0 or tree.com_m[0, 1] != 0.0 or tree.com_m[1, 1] != 0.0 or g[0] != 0.0:
        return None
    return np.array([tree.mass_kg[0], tree.mass_kg[1], l, tree.com_m[0, 0], tree.com_m[1, 0],
                     tree.inertia_kgm2[0, 2, 2], tree.inertia_kgm2[1, 2, 2], -g[1]])


@njit(cache=True, inline="always")
def planar2_ddq(c: np.ndarray, q1: float, q2: float, dq1: float, dq2: float, tau1: float, tau2: float
                ) -> tuple[float, float]:
    """(ddq1, ddq2) = H^-1 (tau - C - G) of the planar chain, the 2x2 inverse written out."""
    m1, m2, l, lc1, lc2, i1, i2, g = c[P2_M1], c[P2_M2], c[P2_L], c[P2_LC1], c[P2_LC2], c[P2_I1], c[P2_I2], c[P2_G]
    c2 = np.cos(q2)
    h11 = m1 * lc1 * lc1 + m2 * (l * l + lc2 * lc2 + 2.0 * l * lc2 * c2) + (i1 + i2)
    h12 = m2 * (lc2 * lc2 + l * lc2 * c2) + i2
    h22 = m2 * lc2 * lc2 + i2
    hc = -m2 * l * lc2 * np.sin(q2)
    cc1, cc2 = hc * (2.0 * dq1 * dq2 + dq2 * dq2), -hc * dq1 * dq1
    c12 = np.cos(q1 + q2)
    g2 = m2 * lc2 * g * c12
    g1 = (m1 * lc1 + m2 * l) * g * np.cos(q1) + g2
    r1 = tau1 - cc1 - g1
    r2 = tau2 - cc2 - g2
    inv_det = 1.0 / (h11 * h22 - h12 * h12)
    return (h22 * r1 - h12 * r2) * inv_det, (h11 * r2 - h12 * r1) * inv_det


def tree_arrays(tree: KinematicTree) -> tuple:
    """The constants as the kernels take them: (parent, rot, trans, axis, mass, com, inertia, g,
    rot K, rot K^2) with K = [axis]x, so that rot R_axis(q) = rot + sin q rot K + (1 - cos q) rot K^2
    (Rodrigues) costs 18 multiplications per joint."""
    k = np.zeros((tree.n_joints, 3, 3))
    a = tree.axis
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = a[:, 2], -a[:, 1], a[:, 0]
    rot_k = tree.rot @ k
    return (np.ascontiguousarray(tree.parent), np.ascontiguousarray(tree.rot), np.ascontiguousarray(tree.trans),
            np.ascontiguousarray(tree.axis), np.ascontiguousarray(tree.mass_kg), np.ascontiguousarray(tree.com_m),
            np.ascontiguousarray(tree.inertia_kgm2), np.ascontiguousarray(tree.gravity_m_s2),
            np.ascontiguousarray(rot_k), np.ascontiguousarray(rot_k @ k))


def workspace(n: int) -> tuple:
    """(R (n,3,3), motion/force rows (n, 12), composite mass (n,), composite com and inertia
    (n, 12), H (n, n), vectors (2, n))."""
    return (np.zeros((n, 3, 3)), np.zeros((n, 12)), np.zeros(n), np.zeros((n, 12)), np.zeros((n, n)),
            np.zeros((2, n)))


@njit(cache=True, inline="always", error_model="numpy")
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, inline="always", error_model="numpy")
def _inertia_times(m, x0, x1, x2, Ic, w0, w1, w2, v0, v1, v2):
    """A body's spatial inertia (mass m, com x, rotational inertia Ic about the com) times the
    motion [w; v]: [Ic w + x cross f; f], f = m (v - x cross w)."""
    c0, c1, c2 = _cross(x0, x1, x2, w0, w1, w2)
    f0, f1, f2 = m * (v0 - c0), m * (v1 - c1), m * (v2 - c2)
    c0, c1, c2 = _cross(x0, x1, x2, f0, f1, f2)
    n0 = Ic[0, 0] * w0 + Ic[0, 1] * w1 + Ic[0, 2] * w2 + c0
    n1 = Ic[1, 0] * w0 + Ic[1, 1] * w1 + Ic[1, 2] * w2 + c1
    n2 = Ic[2, 0] * w0 + Ic[2, 1] * w1 + Ic[2, 2] * w2 + c2
    return n0, n1, n2, f0, f1, f2


@njit(cache=True, inline="always", error_model="numpy")
def placements_nb(tr: tuple, q: np.ndarray, R: np.ndarray) -> None:
    """R[i] = rot[i] @ (rotation by q[i] about axis[i]) (Rodrigues, on tree_arrays' rot K, rot K^2)."""
    rot, rk, rk2 = tr[1], tr[8], tr[9]
    for i in range(q.shape[0]):
        s, t = math.sin(q[i]), 1.0 - math.cos(q[i])
        for r in range(3):
            for c in range(3):
                R[i, r, c] = rot[i, r, c] + s * rk[i, r, c] + t * rk2[i, r, c]


@njit(cache=True, inline="always", error_model="numpy")
def rnea_nb(tr: tuple, R: np.ndarray, dq: np.ndarray, ddq: np.ndarray, gravity: bool, mf: np.ndarray,
            tau: np.ndarray) -> None:
    """tau = H ddq + C dq (+ G if gravity), R from placements_nb; mf (n, 12) is scratch:
    per joint the angular and linear velocity, the angular and linear acceleration in its own
    frame, then (overwritten) the force and moment it transmits."""
    parent, trans, axis, mass, com, inertia, g = tr[0], tr[2], tr[3], tr[4], tr[5], tr[6], tr[7]
    n = dq.shape[0]
    for i in range(n):
        lam = parent[i]
        if lam < 0:
            w0 = w1 = w2 = v0 = v1 = v2 = b0 = b1 = b2 = 0.0
            if gravity:
                l0, l1, l2 = -g[0], -g[1], -g[2]
            else:
                l0 = l1 = l2 = 0.0
        else:
            w0, w1, w2, v0, v1, v2 = mf[lam, 0], mf[lam, 1], mf[lam, 2], mf[lam, 3], mf[lam, 4], mf[lam, 5]
            b0, b1, b2, l0, l1, l2 = mf[lam, 6], mf[lam, 7], mf[lam, 8], mf[lam, 9], mf[lam, 10], mf[lam, 11]
        p0, p1, p2 = trans[i, 0], trans[i, 1], trans[i, 2]
        # the parent's motion at the child's origin (v + w x p), then into the child's axes (R^T)
        c0, c1, c2 = _cross(w0, w1, w2, p0, p1, p2)
        t0, t1, t2 = v0 + c0, v1 + c1, v2 + c2
        c0, c1, c2 = _cross(b0, b1, b2, p0, p1, p2)
        s0, s1, s2 = l0 + c0, l1 + c1, l2 + c2
        Ri = R[i]
        a0, a1, a2 = axis[i, 0], axis[i, 1], axis[i, 2]
        qd, qdd = dq[i], ddq[i]
        ja0, ja1, ja2 = a0 * qd, a1 * qd, a2 * qd
        W0 = Ri[0, 0] * w0 + Ri[1, 0] * w1 + Ri[2, 0] * w2 + ja0
        W1 = Ri[0, 1] * w0 + Ri[1, 1] * w1 + Ri[2, 1] * w2 + ja1
        W2 = Ri[0, 2] * w0 + Ri[1, 2] * w1 + Ri[2, 2] * w2 + ja2
        V0 = Ri[0, 0] * t0 + Ri[1, 0] * t1 + Ri[2, 0] * t2
        V1 = Ri[0, 1] * t0 + Ri[1, 1] * t1 + Ri[2, 1] * t2
        V2 = Ri[0, 2] * t0 + Ri[1, 2] * t1 + Ri[2, 2] * t2
        # spatial acceleration: X a_parent + S qdd + v x S qd
        c0, c1, c2 = _cross(W0, W1, W2, ja0, ja1, ja2)
        B0 = Ri[0, 0] * b0 + Ri[1, 0] * b1 + Ri[2, 0] * b2 + a0 * qdd + c0
        B1 = Ri[0, 1] * b0 + Ri[1, 1] * b1 + Ri[2, 1] * b2 + a1 * qdd + c1
        B2 = Ri[0, 2] * b0 + Ri[1, 2] * b1 + Ri[2, 2] * b2 + a2 * qdd + c2
        c0, c1, c2 = _cross(V0, V1, V2, ja0, ja1, ja2)
        L0 = Ri[0, 0] * s0 + Ri[1, 0] * s1 + Ri[2, 0] * s2 + c0
        L1 = Ri[0, 1] * s0 + Ri[1, 1] * s1 + Ri[2, 1] * s2 + c1
        L2 = Ri[0, 2] * s0 + Ri[1, 2] * s1 + Ri[2, 2] * s2 + c2
        mf[i, 0], mf[i, 1], mf[i, 2], mf[i, 3], mf[i, 4], mf[i, 5] = W0, W1, W2, V0, V1, V2
        mf[i, 6], mf[i, 7], mf[i, 8], mf[i, 9], mf[i, 10], mf[i, 11] = B0, B1, B2, L0, L1, L2
    for i in range(n):
        W0, W1, W2, V0, V1, V2 = mf[i, 0], mf[i, 1], mf[i, 2], mf[i, 3], mf[i, 4], mf[i, 5]
        B0, B1, B2, L0, L1, L2 = mf[i, 6], mf[i, 7], mf[i, 8], mf[i, 9], mf[i, 10], mf[i, 11]
        m, x0, x1, x2 = mass[i], com[i, 0], com[i, 1], com[i, 2]
        Ic = inertia[i]
        # f = I a + v x* I v, with I [w; v] = [Ic w + c x f; m (v - c x w)] (body about its com c)
        n0, n1, n2, f0, f1, f2 = _inertia_times(m, x0, x1, x2, Ic, B0, B1, B2, L0, L1, L2)
        k0, k1, k2, h0, h1, h2 = _inertia_times(m, x0, x1, x2, Ic, W0, W1, W2, V0, V1, V2)
        c0, c1, c2 = _cross(W0, W1, W2, k0, k1, k2)
        d0, d1, d2 = _cross(V0, V1, V2, h0, h1, h2)
        e0, e1, e2 = _cross(W0, W1, W2, h0, h1, h2)
        mf[i, 0], mf[i, 1], mf[i, 2] = n0 + c0 + d0, n1 + c1 + d1, n2 + c2 + d2
        mf[i, 3], mf[i, 4], mf[i, 5] = f0 + e0, f1 + e1, f2 + e2
    for i in range(n - 1, -1, -1):
        n0, n1, n2, f0, f1, f2 = mf[i, 0], mf[i, 1], mf[i, 2], mf[i, 3], mf[i, 4], mf[i, 5]
        tau[i] = axis[i, 0] * n0 + axis[i, 1] * n1 + axis[i, 2] * n2
        lam = parent[i]
        if lam >= 0:
            # the force the child's joint transmits, into the parent's frame: R f, R n + p x R f
            Ri = R[i]
            F0 = Ri[0, 0] * f0 + Ri[0, 1] * f1 + Ri[0, 2] * f2
            F1 = Ri[1, 0] * f0 + Ri[1, 1] * f1 + Ri[1, 2] * f2
            F2 = Ri[2, 0] * f0 + Ri[2, 1] * f1 + Ri[2, 2] * f2
            c0, c1, c2 = _cross(trans[i, 0], trans[i, 1], trans[i, 2], F0, F1, F2)
            mf[lam, 0] += Ri[0, 0] * n0 + Ri[0, 1] * n1 + Ri[0, 2] * n2 + c0
            mf[lam, 1] += Ri[1, 0] * n0 + Ri[1, 1] * n1 + Ri[1, 2] * n2 + c1
            mf[lam, 2] += Ri[2, 0] * n0 + Ri[2, 1] * n1 + Ri[2, 2] * n2 + c2
            mf[lam, 3] += F0
            mf[lam, 4] += F1
            mf[lam, 5] += F2


@njit(cache=True, inline="always", error_model="numpy")
def crba_nb(tr: tuple, R: np.ndarray, cm: np.ndarray, cc: np.ndarray, H: np.ndarray) -> None:
    """H(q) (full, symmetric), R from placements_nb; cm (n,), cc (n, 12) scratch: the composite
    bodies' masses, centres of mass (3) and inertias about them (9), each in its joint's frame."""
    parent, trans, axis, mass, com, inertia = tr[0], tr[2], tr[3], tr[4], tr[5], tr[6]
    n = cm.shape[0]
    for i in range(n):
        cm[i] = mass[i]
        for k in range(3):
            cc[i, k] = com[i, k]
            for r in range(3):
                cc[i, 3 + 3 * k + r] = inertia[i, k, r]
    for i in range(n - 1, -1, -1):
        # the column of joint i: F = I^c_i S_i, moved up the chain, M_ij = S_j . F
        a0, a1, a2 = axis[i, 0], axis[i, 1], axis[i, 2]
        m, x0, x1, x2 = cm[i], cc[i, 0], cc[i, 1], cc[i, 2]
        c0, c1, c2 = _cross(x0, x1, x2, a0, a1, a2)
        f0, f1, f2 = -m * c0, -m * c1, -m * c2
        c0, c1, c2 = _cross(x0, x1, x2, f0, f1, f2)
        n0 = cc[i, 3] * a0 + cc[i, 4] * a1 + cc[i, 5] * a2 + c0
        n1 = cc[i, 6] * a0 + cc[i, 7] * a1 + cc[i, 8] * a2 + c1
        n2 = cc[i, 9] * a0 + cc[i, 10] * a1 + cc[i, 11] * a2 + c2
        H[i, i] = a0 * n0 + a1 * n1 + a2 * n2
        j = i
        while parent[j] >= 0:
            Rj = R[j]
            F0 = Rj[0, 0] * f0 + Rj[0, 1] * f1 + Rj[0, 2] * f2
            F1 = Rj[1, 0] * f0 + Rj[1, 1] * f1 + Rj[1, 2] * f2
            F2 = Rj[2, 0] * f0 + Rj[2, 1] * f1 + Rj[2, 2] * f2
            c0, c1, c2 = _cross(trans[j, 0], trans[j, 1], trans[j, 2], F0, F1, F2)
            N0 = Rj[0, 0] * n0 + Rj[0, 1] * n1 + Rj[0, 2] * n2 + c0
            N1 = Rj[1, 0] * n0 + Rj[1, 1] * n1 + Rj[1, 2] * n2 + c1
            N2 = Rj[2, 0] * n0 + Rj[2, 1] * n1 + Rj[2, 2] * n2 + c2
            f0, f1, f2, n0, n1, n2 = F0, F1, F2, N0, N1, N2
            j = parent[j]
            H[i, j] = H[j, i] = axis[j, 0] * n0 + axis[j, 1] * n1 + axis[j, 2] * n2
        lam = parent[i]
        if lam >= 0:
            # composite i into its parent: com R c + p, inertia R Ic R^T, both shifted to the
            # common centre of mass (parallel axes)
            Ri = R[i]
            y0 = Ri[0, 0] * x0 + Ri[0, 1] * x1 + Ri[0, 2] * x2 + trans[i, 0]
            y1 = Ri[1, 0] * x0 + Ri[1, 1] * x1 + Ri[1, 2] * x2 + trans[i, 1]
            y2 = Ri[2, 0] * x0 + Ri[2, 1] * x1 + Ri[2, 2] * x2 + trans[i, 2]
            mp = cm[lam]
            mt = mp + m
            if mt > 0.0:
                z0 = (mp * cc[lam, 0] + m * y0) / mt
                z1 = (mp * cc[lam, 1] + m * y1) / mt
                z2 = (mp * cc[lam, 2] + m * y2) / mt
            else:                       # massless bodies: only their rotational inertia adds
                z0, z1, z2 = y0, y1, y2
            d = (cc[lam, 0] - z0, cc[lam, 1] - z1, cc[lam, 2] - z2)
            e = (y0 - z0, y1 - z1, y2 - z2)
            dd, ee = d[0] * d[0] + d[1] * d[1] + d[2] * d[2], e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
            for r in range(3):
                # row r of R Ic, then of (R Ic) R^T
                t0 = Ri[r, 0] * cc[i, 3] + Ri[r, 1] * cc[i, 6] + Ri[r, 2] * cc[i, 9]
                t1 = Ri[r, 0] * cc[i, 4] + Ri[r, 1] * cc[i, 7] + Ri[r, 2] * cc[i, 10]
                t2 = Ri[r, 0] * cc[i, 5] + Ri[r, 1] * cc[i, 8] + Ri[r, 2] * cc[i, 11]
                for s in range(3):
                    rir = t0 * Ri[s, 0] + t1 * Ri[s, 1] + t2 * Ri[s, 2]
                    shift = mp * ((dd if r == s else 0.0) - d[r] * d[s]) + m * ((ee if r == s else 0.0) - e[r] * e[s])
                    cc[lam, 3 + 3 * r + s] += rir + shift
            cm[lam] = mt
            cc[lam, 0], cc[lam, 1], cc[lam, 2] = z0, z1, z2


@njit(cache=True, inline="always", error_model="numpy")
def cholesky_solve_nb(H: np.ndarray, b: np.ndarray) -> None:
    """b = H^-1 b for symmetric positive definite H; H's lower triangle is overwritten by its
    Cholesky factor L (with 1/L_jj on the diagonal)."""
    n = b.shape[0]
    # the diagonal holds 1/L_jj: one division per column instead of one per entry
    for j in range(n):
        s = H[j, j]
        for k in range(j):
            s -= H[j, k] * H[j, k]
        inv_d = 1.0 / math.sqrt(s)
        H[j, j] = inv_d
        for i in range(j + 1, n):
            s = H[i, j]
            for k in range(j):
                s -= H[i, k] * H[j, k]
            H[i, j] = s * inv_d
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= H[i, k] * b[k]
        b[i] = s * H[i, i]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= H[k, i] * b[k]
        b[i] = s * H[i, i]


@njit(cache=True, inline="always", error_model="numpy")
def forward_dynamics_nb(tr: tuple, ws: tuple, q: np.ndarray, dq: np.ndarray, tau: np.ndarray,
                        ddq: np.ndarray) -> None:
    """ddq = H(q)^-1 (tau - C(q, dq) dq - G(q)), eq. (1) solved for the link accelerations."""
    R, mf, cm, cc, H, vec = ws
    placements_nb(tr, q, R)
    zero = vec[0]
    zero[:] = 0.0
    rnea_nb(tr, R, dq, zero, True, mf, ddq)
    for i in range(ddq.shape[0]):
        ddq[i] = tau[i] - ddq[i]
    crba_nb(tr, R, cm, cc, H)
    cholesky_solve_nb(H, ddq)


# --- numpy entry points (tests, the feed-forward's checks) -------------------------------------

def rnea(tree: KinematicTree, q, dq, ddq, gravity: bool = True) -> np.ndarray:
    """tau = H(q) ddq + C(q, dq) dq (+ G(q)), Nm."""
    n = tree.n_joints
    ws = workspace(n)
    tau = np.empty(n)
    q_, dq_, ddq_ = (np.ascontiguousarray(v, dtype=float) for v in (q, dq, ddq))
    tr = tree_arrays(tree)
    placements_nb(tr, q_, ws[0])
    rnea_nb(tr, ws[0], dq_, ddq_, gravity, ws[1], tau)
    return tau


def mass_matrix(tree: KinematicTree, q) -> np.ndarray:
    """H(q), kg m^2."""
    n = tree.n_joints
    ws = workspace(n)
    tr = tree_arrays(tree)
    placements_nb(tr, np.ascontiguousarray(q, dtype=float), ws[0])
    crba_nb(tr, ws[0], ws[2], ws[3], ws[4])
    return ws[4].copy()


def forward_dynamics(tree: KinematicTree, q, dq, tau) -> np.ndarray:
    """ddq of eq. (1) under the joint torques tau, rad/s^2."""
    n = tree.n_joints
    ddq = np.empty(n)
    forward_dynamics_nb(tree_arrays(tree), workspace(n), np.ascontiguousarray(q, dtype=float),
                        np.ascontiguousarray(dq, dtype=float), np.ascontiguousarray(tau, dtype=float), ddq)
    return ddq


@njit(cache=True, error_model="numpy")
def _inverse_dynamics_rows_nb(tr, ws, q, dq, ddq, tau, h_ddq) -> None:
    R, mf, cm, cc, H, vec = ws
    n = q.shape[1]
    for k in range(q.shape[0]):
        placements_nb(tr, q[k], R)
        rnea_nb(tr, R, dq[k], ddq[k], True, mf, tau[k])
        crba_nb(tr, R, cm, cc, H)
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += H[i, j] * ddq[k, j]
            h_ddq[k, i] = s


def inverse_dynamics_rows(tree: KinematicTree, q, dq, ddq) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (1)'s inverse dynamics along rows (k, n) of (q, dq, ddq): (H ddq + C dq + G, H ddq), Nm;
    compiled (the feed-forward evaluates it on every point of a 10x oversampled trajectory)."""
    q_, dq_, ddq_ = (np.ascontiguousarray(v, dtype=np.float64) for v in (q, dq, ddq))
    tau, h_ddq = np.empty_like(q_), np.empty_like(q_)
    _inverse_dynamics_rows_nb(tree_arrays(tree), workspace(tree.n_joints), q_, dq_, ddq_, tau, h_ddq)
    return tau, h_ddq
