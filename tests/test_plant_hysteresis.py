"""The forward torsion model (14)-(16) alone, driven by a prescribed torsion D(t) (deg), Table II.

Numbers with Table II (k1 = 300 Nm/deg, k3 = 5e4 Nm/deg^3, w = 0.4, psi = 300, xi = 500, eta = 1.5):
- x saturates at x_sat = (psi + xi)^(-1/eta) = 800^(-2/3) = 0.011604 deg;
- on a major loop (amplitude >> x_sat) x has reached -+x_sat when the torque crosses zero, so the
  zero-torque torsion D0 solves w alpha(D0) = (1 - w) beta(x_sat): D0 = 0.016981 deg, and the lost
  motion (loop width at zero torque) is 2 D0 = 0.033961 deg.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from sim_plant.hysteresis import (alpha_nm, beta_nm, joint_torque_nb, joint_torque_nm, x_along_path, x_rate_deg_s,
                                  x_rate_nb, x_sat_deg)
from sim_plant.params import load_plant_params, pack

PARAMS = load_plant_params()
J = PARAMS.joint
K1, K3, W = float(J.k1_nm_per_deg[0]), float(J.k3_nm_per_deg3[0]), float(J.weight[0])
PSI, XI, ETA = float(J.psi[0]), float(J.xi[0]), float(J.eta[0])
X_SAT_DEG = 800.0 ** (-2.0 / 3.0)
N_PER_CYCLE = 4000


def static_torque_nm(d_deg, x_deg):
    """tau without the damping term: the quasi-static torsion-torque map."""
    return W * alpha_nm(d_deg, K1, K3) + (1.0 - W) * beta_nm(x_deg, K1, K3)


def sine_cycles(amplitude_deg: float, cycles: int = 3):
    phase = np.linspace(0.0, cycles, cycles * N_PER_CYCLE + 1)
    d = amplitude_deg * np.sin(2 * np.pi * phase)
    x = x_along_path(d, 0.0, PSI, XI, ETA, substeps=16)
    return d, x


def last_cycle(a):
    return a[-(N_PER_CYCLE + 1):]


def zero_torque_torsions(d, tau):
    i = np.nonzero(np.diff(np.sign(tau)) != 0)[0]
    return d[i] - tau[i] * (d[i + 1] - d[i]) / (tau[i + 1] - tau[i])


def test_saturation_value_is_the_stated_constant():
    assert x_sat_deg(PSI, XI, ETA) == pytest.approx(X_SAT_DEG, rel=1e-14)
    assert X_SAT_DEG == pytest.approx(0.011604, abs=1e-6)
    np.testing.assert_allclose(J.x_sat_deg, X_SAT_DEG, rtol=1e-14)


def test_state_saturates_at_x_sat_on_a_monotone_branch_and_never_exceeds_it():
    d = np.linspace(0.0, 0.2, 20001)
    x = x_along_path(d, 0.0, PSI, XI, ETA)
    assert np.all(np.diff(x) >= 0.0)
    assert x.max() <= X_SAT_DEG * (1 + 1e-12)
    assert x[-1] == pytest.approx(X_SAT_DEG, rel=1e-9)


def test_loop_is_closed_after_the_first_cycle():
    d, x = sine_cycles(0.1)
    second, third = x[N_PER_CYCLE:2 * N_PER_CYCLE + 1], x[2 * N_PER_CYCLE:]
    assert np.abs(third - second).max() < 1e-9 * X_SAT_DEG
    assert x[-1] == pytest.approx(x[-1 - N_PER_CYCLE], abs=1e-12)


def test_loop_dissipates_energy_ascending_branch_above_descending():
    """Positive area: the cycle integral of tau dD (Nm deg) is the energy lost per cycle; in the
    (D horizontal, tau vertical) plane the loop runs clockwise (counter-clockwise with tau horizontal)."""
    d, x = sine_cycles(0.1)
    dc, tc = last_cycle(d), last_cycle(static_torque_nm(d, x))
    area_nm_deg = np.sum(0.5 * (tc[1:] + tc[:-1]) * np.diff(dc))
    assert area_nm_deg > 0.0
    # at D = 0 the torque is higher while D increases than while it decreases
    q = N_PER_CYCLE // 4
    rising, falling = tc[0], tc[2 * q]  # phase 0: D = 0 rising; phase 1/2: D = 0 falling
    assert rising > 0.0 > falling


def test_lost_motion_on_the_major_loop_is_twice_the_saturated_zero_torque_torsion():
    d0_expected = brentq(lambda d: W * (K1 * d + K3 * d**3) - (1 - W) * (K1 * X_SAT_DEG + K3 * X_SAT_DEG**3), 0.0, 0.1)
    assert d0_expected == pytest.approx(0.016981, abs=1e-6)
    d, x = sine_cycles(0.2)
    zeros = zero_torque_torsions(last_cycle(d), last_cycle(static_torque_nm(d, x)))
    assert len(zeros) == 2
    lost_motion_deg = zeros.max() - zeros.min()
    assert lost_motion_deg > 0.0
    assert lost_motion_deg == pytest.approx(2 * d0_expected, rel=1e-4)


def test_minor_loop_has_less_lost_motion_than_the_major_loop():
    d_minor, x_minor = sine_cycles(0.02)
    d_major, x_major = sine_cycles(0.2)
    lm = [np.ptp(zero_torque_torsions(last_cycle(d), last_cycle(static_torque_nm(d, x))))
          for d, x in ((d_minor, x_minor), (d_major, x_major))]
    assert 0.0 < lm[0] < lm[1]


def test_time_domain_state_equation_is_rate_independent():
    """Integrating dx/dt of eq. (16) in time (RK4, the plant's kernel function) at two very
    different frequencies gives the same x(D) as the D-domain integration."""
    p = pack(PARAMS)
    amp = 0.05
    d_path = None
    results = []
    for freq_hz in (0.5, 50.0):
        n = 2 * N_PER_CYCLE
        h = 1.0 / freq_hz / N_PER_CYCLE
        t = np.arange(n + 1) * h
        w = 2 * np.pi * freq_hz
        dd = lambda s: amp * w * np.cos(w * s)  # noqa: E731
        x = np.empty(n + 1)
        x[0] = 0.0
        for k in range(n):
            s = t[k]
            k1 = x_rate_nb(p, 0, dd(s), x[k])
            k2 = x_rate_nb(p, 0, dd(s + h / 2), x[k] + h / 2 * k1)
            k3 = x_rate_nb(p, 0, dd(s + h / 2), x[k] + h / 2 * k2)
            k4 = x_rate_nb(p, 0, dd(s + h), x[k] + h * k3)
            x[k + 1] = x[k] + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        results.append(x)
        d_path = amp * np.sin(w * t)
    x_d_domain = x_along_path(d_path, 0.0, PSI, XI, ETA, substeps=16)
    np.testing.assert_allclose(results[0], results[1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(results[0], x_d_domain, rtol=0, atol=1e-8)  # measured 2e-10


def test_state_rate_at_zero_state_is_the_torsion_rate_without_nan():
    """|x|^(eta-1) x is evaluated as sign(x)|x|^eta: finite at x = 0 even for eta < 1."""
    p = pack(PARAMS.with_overrides(joint={"eta": [0.5, 0.5]}))
    assert x_rate_nb(p, 0, 3.0, 0.0) == 3.0
    with np.errstate(all="raise"):
        assert x_rate_deg_s(3.0, 0.0, PSI, XI, 0.5) == 3.0


def test_numba_state_rate_equals_numpy_state_rate():
    p = pack(PARAMS)
    rng = np.random.default_rng(7)
    for dd, x in zip(rng.uniform(-100, 100, 300), rng.uniform(-0.02, 0.02, 300)):
        assert x_rate_nb(p, 1, dd, x) == pytest.approx(float(x_rate_deg_s(dd, x, PSI, XI, ETA)), rel=1e-12, abs=1e-12)


def test_joint_torque_is_weighted_sum_plus_damping():
    d, x, dd = np.array([0.1, -0.05]), np.array([0.01, -0.002]), np.array([2.0, -3.0])
    expected = W * (K1 * d + K3 * d**3) + (1 - W) * (K1 * x + K3 * x**3) + J.damping_nms_per_deg * dd
    np.testing.assert_allclose(joint_torque_nm(d, x, dd, J), expected, rtol=1e-14)


def test_numba_joint_torque_equals_numpy_joint_torque():
    p = pack(PARAMS)
    rng = np.random.default_rng(8)
    d, x, dd = rng.uniform(-0.3, 0.3, (3, 200)) * np.array([[1.0], [0.04], [300.0]])
    for i in range(2):
        expect = joint_torque_nm(np.column_stack([d, d]), np.column_stack([x, x]), np.column_stack([dd, dd]), J)[:, i]
        got = np.array([joint_torque_nb(p, i, a, b, c) for a, b, c in zip(d, x, dd)])
        np.testing.assert_allclose(got, expect, rtol=1e-13, atol=1e-12)
