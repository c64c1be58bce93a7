"""Friction curve of eqs. (3)-(4) as printed (sim_plant.friction), Table II values."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from sim_plant.friction import friction_nb, friction_torque_nm, motor_friction_nm, sigmoid
from sim_plant.params import load_plant_params, pack

PARAMS = load_plant_params()
M = PARAMS.motor
FC, FS, B, GAMMA = float(M.coulomb_nm[0]), float(M.stribeck_nm[0]), float(M.viscous_nms_per_rad[0]), float(M.sigmoid_gamma_s_per_rad[0])
V = float(M.stribeck_vel_s_per_rad[0])
SPEEDS = np.concatenate([-np.logspace(2, -6, 400), [0.0], np.logspace(-6, 2, 400)])  # ascending


def f(v):
    return friction_torque_nm(v, FC, FS, B, V, float(M.stribeck_shape[0]), GAMMA)


def test_friction_is_odd_in_speed():
    np.testing.assert_array_equal(f(-SPEEDS), -f(SPEEDS))


def test_friction_at_standstill_is_exactly_zero_without_nan_or_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a divide-by-zero RuntimeWarning would fail the test
        assert f(0.0) == 0.0
        assert np.all(np.isfinite(f(SPEEDS)))
    assert friction_nb(pack(PARAMS), 0, 0.0) == 0.0


def test_sigmoid_is_the_printed_logistic_form():
    v = np.linspace(-0.05, 0.05, 101)
    np.testing.assert_allclose(sigmoid(v, GAMMA), 2.0 / (1.0 + np.exp(-GAMMA * v)) - 1.0, rtol=0, atol=1e-15)


def test_friction_approaches_coulomb_just_beyond_the_sigmoid_width():
    """At v = 0.02 rad/s (10/gamma: sigmoid within 1.4e-2 % of 1; Stribeck term exp(-V^2/v^2) = e^-10000)
    f is Fc plus the small viscous part."""
    v = 10.0 / GAMMA
    assert f(v) == pytest.approx(FC * np.tanh(5.0) + B * v, rel=1e-12)
    assert abs(f(v) - FC) < 0.01 * FC


def test_friction_approaches_coulomb_plus_stribeck_plus_viscous_at_high_speed():
    """Taken as printed, mu = -2 gives exp(-V^2/v^2) -> 1: velocity strengthening to Fc + Fs + B v."""
    for v in (50.0, 100.0):
        expected = FC + FS * np.exp(-(V / v) ** 2) + B * v
        assert f(v) == pytest.approx(expected, rel=1e-12)
        assert abs(f(v) - (FC + FS + B * v)) < FS * (V / v) ** 2 * 1.01


def test_friction_grows_monotonically_with_speed():
    fv = f(SPEEDS)
    assert np.all(np.diff(fv) >= 0.0)


def test_sigmoid_slope_at_standstill_is_gamma_fc_over_two():
    """The stiffness the integrator has to cope with: df/dv(0) = gamma Fc / 2 + B = 2501 Nm s/rad."""
    h = 1e-7
    slope = (f(h) - f(-h)) / (2 * h)
    assert slope == pytest.approx(GAMMA * FC / 2 + B, rel=1e-6)


def test_numba_friction_equals_numpy_friction():
    p = pack(PARAMS)
    for i in range(2):
        expect = motor_friction_nm(PARAMS, np.column_stack([SPEEDS, SPEEDS]))[:, i]
        got = np.array([friction_nb(p, i, float(v)) for v in SPEEDS])
        np.testing.assert_allclose(got, expect, rtol=1e-13, atol=1e-13)


def test_positive_stribeck_shape_weakens_friction_and_is_finite_at_zero():
    """mu > 0 (the usual Stribeck dip): Fc + Fs at low speed, Fc at high speed, still f(0) = 0."""
    g = lambda v: friction_torque_nm(v, FC, FS, 0.0, 0.1, 2.0, GAMMA)  # noqa: E731
    assert g(0.0) == 0.0
    assert g(0.02) == pytest.approx(FC + FS, rel=0.05)
    assert g(10.0) == pytest.approx(FC, rel=1e-6)
