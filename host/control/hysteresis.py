"""Torsion hysteresis, eqs. (13)-(16), in float: the reference of firmware/core/hysteresis.c (the
virtual sensor, the inverse hysteresis map)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numba.extending import register_jitable

from host.control.params import JointControlParams

# The step's arithmetic is written once, as plain functions (register_jitable: interpreted when
# Python calls them, compiled into `inverse_series`, the feed-forward's fast path). Powers are
# float powers (** 3.0): in Python float ** 3 is pow(d, 3.0) too, while numba would expand an
# integer power into multiplications (other bits); so both paths give the same bits.


@register_jitable
def alpha_nm(delta_deg: float, k1: float, k3: float) -> float:
    """Eq. (14) static stiffening spring; eq. (15) is the same cubic of x."""
    return k1 * delta_deg + k3 * delta_deg ** 3.0


def alpha_inv_deg(y_nm: float, k1: float, k3: float) -> float:
    """The one real root d of k1 d + k3 d^3 = y (k1 > 0, k3 >= 0): alpha^-1 of eq. (13).

    Cardano for the depressed cubic d^3 + p d - q = 0 (p = k1/k3 > 0, one real root), in the
    form u - p/(3u) with u the cube root of larger magnitude (no cancellation of two cube roots),
    then one Newton step to polish the last bits.
    """
    if y_nm == 0.0:
        return 0.0
    if k3 == 0.0:
        return y_nm / k1
    p, q = k1 / k3, y_nm / k3
    s = math.sqrt(0.25 * q * q + (p / 3.0) ** 3)
    t = 0.5 * q + math.copysign(s, q)
    u = math.copysign(abs(t) ** (1.0 / 3.0), t)
    d = u - p / (3.0 * u)
    return d - (k1 * d + k3 * d ** 3 - y_nm) / (k1 + 3.0 * k3 * d * d)


@dataclass
class InverseHysteresis:
    """Virtual sensor of joint torsion, eqs. (13)-(16): joint torque (Nm) -> torsion (deg).

    Eq. (13) solved implicitly per sample (see step()), x following eq. (16) in the torsion domain,
    dx = dD (1 - (psi sgn(dD x) + xi)|x|^eta) (rate-independent), clamped to
    +-x_sat = (psi+xi)^(-1/eta), the loading-branch bound the exact solution never leaves.
    """
    k1_nm_per_deg: float
    k3_nm_per_deg3: float
    w: float
    psi: float
    xi: float
    eta: float
    x_deg: float = 0.0
    delta_deg: float = 0.0        # D~_{k-1}, the previous output
    direction: float = 1.0        # sign of the last nonzero dD: selects the branch for the slope

    @classmethod
    def from_params(cls, p: JointControlParams) -> "InverseHysteresis":
        return cls(p.k1_nm_per_deg, p.k3_nm_per_deg3, p.w, p.psi, p.xi, p.eta)

    @property
    def x_sat_deg(self) -> float:
        return (self.psi + self.xi) ** (-1.0 / self.eta)

    def reset(self) -> None:
        self.x_deg, self.delta_deg, self.direction = 0.0, 0.0, 1.0

    def beta_nm(self) -> float:
        """Eq. (15) on the current state."""
        return alpha_nm(self.x_deg, self.k1_nm_per_deg, self.k3_nm_per_deg3)

    def branch_factor(self, direction: float) -> float:
        """dx/dD = 1 - (psi sgn(dD x) + xi)|x|^eta of eq. (16) at the current x, for a direction.

        >= 0 while |x| <= x_sat; the max() only guards against rounding at the bound.
        """
        return branch_factor(self.psi, self.xi, self.eta, self.x_deg, direction)

    def step(self, tau_nm: float) -> float:
        """One sample of eq. (13), solved implicitly; returns D~_k in deg.

        Eq. (13) has beta(D~) inside alpha^-1: it is implicit in the torsion. Evaluating beta on
        the previous x instead (explicit) is unstable whenever (1-w)/w * dx/dD > 1, i.e. for
        w < 0.5 near x = 0 (Table II: w = 0.4, the error grows by -1.5 per sample and x chatters
        between +-x_sat). So D~_k is the root of
            F(D) = w alpha(D) + (1-w) beta(x_{k-1} + g (D - D~_{k-1})) - tau_k = 0,
        g = dx/dD of eq. (16) on x_{k-1} in the direction of the change (linearly implicit Euler of
        eq. 16 in the torsion domain). F is strictly increasing (F' >= w k1), the direction is the
        sign of F(D~_{k-1}) and the root lies in [D~_{k-1}, D~_{k-1} + |dtau| / (k1 (w + (1-w) g))]:
        a bracketed Newton iteration finds it. Then x_k = x_{k-1} + g dD, clamped to +-x_sat.
        """
        d, x, direction = inverse_step(self.k1_nm_per_deg, self.k3_nm_per_deg3, self.w, self.psi, self.xi,
                                       self.eta, self.x_deg, self.delta_deg, tau_nm)
        self.x_deg = x
        if direction != 0.0:
            self.direction = direction
        self.delta_deg = d
        return d

    def slope_deg_per_nm(self, direction: float | None = None) -> float:
        """dD/dtau on the current branch of the continuous model (for eq. (6)'s d chi^-1 / d tau).

        tau = w alpha(D) + (1-w) beta(x) with dx/dD = 1 - (psi sgn(dD x) + xi)|x|^eta, so
        dtau/dD = w alpha'(D) + (1-w) beta'(x) dx/dD. direction: +1 loading, -1 unloading;
        default the direction of the last change.
        """
        d = self.direction if direction is None else (1.0 if direction >= 0.0 else -1.0)
        return inverse_slope(self.k1_nm_per_deg, self.k3_nm_per_deg3, self.w, self.psi, self.xi, self.eta,
                             self.x_deg, self.delta_deg, d)


@register_jitable
def branch_factor(psi: float, xi: float, eta: float, x: float, direction: float) -> float:
    """dx/dD = 1 - (psi sgn(dD x) + xi)|x|^eta of eq. (16) at x, for a direction; >= 0 while
    |x| <= x_sat (the max() only guards against rounding at the bound)."""
    s = 1.0 if direction * x > 0.0 else (-1.0 if direction * x < 0.0 else 0.0)
    return max(0.0, 1.0 - (psi * s + xi) * abs(x) ** eta)


@register_jitable
def inverse_step(k1: float, k3: float, w: float, psi: float, xi: float, eta: float, x0: float, d0: float,
                 tau_nm: float) -> tuple[float, float, float]:
    """InverseHysteresis.step on explicit state: (D~_k, x_k, the direction of the change, or 0.0
    when D~ did not change)."""
    dtau = tau_nm - (w * alpha_nm(d0, k1, k3) + (1.0 - w) * alpha_nm(x0, k1, k3))
    if dtau == 0.0:
        return d0, x0, 0.0
    direction = 1.0 if dtau > 0.0 else -1.0
    g = branch_factor(psi, xi, eta, x0, direction)
    a = x0 - g * d0
    lo, hi = d0, d0 + dtau / (k1 * (w + (1.0 - w) * g))
    if lo > hi:
        lo, hi = hi, lo
    d = d0
    for _ in range(60):
        xx = a + g * d
        f = w * alpha_nm(d, k1, k3) + (1.0 - w) * alpha_nm(xx, k1, k3) - tau_nm
        fp = w * (k1 + 3.0 * k3 * d * d) + (1.0 - w) * (k1 + 3.0 * k3 * xx * xx) * g
        if f > 0.0:
            hi = d
        elif f < 0.0:
            lo = d
        else:
            break
        dn = d - f / fp
        if not (lo < dn < hi):           # Newton left the bracket: bisect
            dn = 0.5 * (lo + hi)
        if dn == d:
            break
        d = dn
    xs = (psi + xi) ** (-1.0 / eta)
    x = min(max(x0 + g * (d - d0), -xs), xs)
    return d, x, (direction if d != d0 else 0.0)


@register_jitable
def inverse_slope(k1: float, k3: float, w: float, psi: float, xi: float, eta: float, x: float, dl: float,
                  d: float) -> float:
    """InverseHysteresis.slope_deg_per_nm on explicit state, d = +-1 the branch."""
    s = 1.0 if d * x > 0.0 else (-1.0 if d * x < 0.0 else 0.0)
    dx_dd = 1.0 - (psi * s + xi) * abs(x) ** eta
    dtau_dd = w * (k1 + 3.0 * k3 * dl * dl) + (1.0 - w) * (k1 + 3.0 * k3 * x * x) * dx_dd
    return 1.0 / dtau_dd


@njit(cache=True)
def inverse_series(k1: float, k3: float, w: float, psi: float, xi: float, eta: float, tau_nm: np.ndarray,
                   torsion_deg: np.ndarray, slope_deg_per_nm: np.ndarray) -> None:
    """InverseHysteresis.from_params(...).step(tau) and .slope_deg_per_nm() along tau_nm from the
    reset state, compiled: the same functions, the same bits, ~100x faster than the loop."""
    x, dl, direction = 0.0, 0.0, 1.0
    for k in range(tau_nm.shape[0]):
        dl, x, dirn = inverse_step(k1, k3, w, psi, xi, eta, x, dl, tau_nm[k])
        if dirn != 0.0:
            direction = dirn
        torsion_deg[k] = dl
        slope_deg_per_nm[k] = inverse_slope(k1, k3, w, psi, xi, eta, x, dl, direction)
