"""The written-out rigid-link terms H, C, G (sim_plant.reference.rigid_body, the reference the n-joint
terms are held to) against Pinocchio, an independent rigid-body
library, over random states, for both mass conventions; and why the paper's printed H is not used."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from sim_plant.reference import rigid_body
from sim_plant.params import load_plant_params, pack

TOL = 1e-9
N_STATES = 200


def pinocchio_arm(params):
    """The two-link planar arm built in Pinocchio: revolute z joints, links along x, gravity -y
    (so q1 = -90 deg hangs down, as Z up in the paper)."""
    m1, m2 = params.links.masses_kg
    l, lc, inertia = params.links.length_m, params.links.com_m, params.links.inertia_kgm2
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "joint1")
    model.appendBodyToJoint(j1, pin.Inertia(m1, np.array([lc, 0.0, 0.0]), np.diag([0.0, 0.0, inertia])),
                            pin.SE3.Identity())
    j2 = model.addJoint(j1, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([l, 0.0, 0.0])), "joint2")
    model.appendBodyToJoint(j2, pin.Inertia(m2, np.array([lc, 0.0, 0.0]), np.diag([0.0, 0.0, inertia])),
                            pin.SE3.Identity())
    model.gravity = pin.Motion(np.array([0.0, -params.links.gravity_m_s2, 0.0]), np.zeros(3))
    return model, model.createData()


def random_states(seed: int = 1):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (N_STATES, 2))
    dq = rng.uniform(-10.0, 10.0, (N_STATES, 2))
    return q, dq


@pytest.fixture(params=["equal", "half"])
def params(request):
    return load_plant_params().with_overrides(links={"mass_convention": request.param})


def test_inertia_matrix_matches_pinocchio_crba(params):
    model, data = pinocchio_arm(params)
    for q, _ in zip(*random_states()):
        m_pin = pin.crba(model, data, q)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T  # crba guarantees the upper triangle only
        np.testing.assert_allclose(rigid_body.inertia_matrix(params, q), m_pin, rtol=0, atol=TOL)


def test_coriolis_vector_matches_pinocchio_nonlinear_effects_minus_gravity(params):
    model, data = pinocchio_arm(params)
    for q, dq in zip(*random_states()):
        c_pin = pin.nonLinearEffects(model, data, q, dq) - pin.computeGeneralizedGravity(model, data, q)
        np.testing.assert_allclose(rigid_body.coriolis_vector(params, q, dq), c_pin, rtol=0, atol=TOL)


def test_gravity_vector_matches_pinocchio_generalized_gravity(params):
    model, data = pinocchio_arm(params)
    for q, _ in zip(*random_states()):
        np.testing.assert_allclose(rigid_body.gravity_vector(params, q),
                                   pin.computeGeneralizedGravity(model, data, q), rtol=0, atol=TOL)


def test_gravity_is_the_gradient_of_the_potential_energy(params):
    eps = 1e-6
    for q, _ in zip(*random_states(2)):
        grad = [(rigid_body.potential_energy_j(params, q + eps * e) - rigid_body.potential_energy_j(params, q - eps * e))
                / (2 * eps) for e in np.eye(2)]
        np.testing.assert_allclose(rigid_body.gravity_vector(params, q), grad, rtol=0, atol=1e-6)


def test_numba_kernels_equal_the_numpy_functions(params):
    p = pack(params)
    for q, dq in zip(*random_states(3)):
        h11, h12, h22 = rigid_body.inertia_nb(p, q[1])
        np.testing.assert_allclose([[h11, h12], [h12, h22]], rigid_body.inertia_matrix(params, q), rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(rigid_body.coriolis_nb(p, q[1], dq[0], dq[1]),
                                   rigid_body.coriolis_vector(params, q, dq), rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(rigid_body.gravity_nb(p, q[0], q[1]), rigid_body.gravity_vector(params, q),
                                   rtol=1e-13, atol=1e-12)
        assert rigid_body.potential_nb(p, q[0], q[1]) == pytest.approx(rigid_body.potential_energy_j(params, q), abs=1e-12)


def test_derived_inertia_matrix_is_positive_definite_for_every_elbow_angle(params):
    for q2 in np.linspace(-np.pi, np.pi, 721):
        assert np.linalg.eigvalsh(rigid_body.inertia_matrix(params, np.array([0.0, q2]))).min() > 0.0


def test_printed_inertia_matrix_is_indefinite_at_outstretched_elbow():
    """Documents the paper's inconsistency: with Table II values the printed h11, h12, h22 give
    det H = 4.4375 * 1.125 - 2.375^2 = -0.649 kg^2 m^4 at q2 = 0, where the free fall and the
    trajectory start: no inertia matrix, so the plant uses the derived terms."""
    params = load_plant_params()
    h = rigid_body.printed_inertia_matrix(params, np.zeros(2))
    np.testing.assert_allclose(h, [[4.4375, 2.375], [2.375, 1.125]], rtol=1e-12)
    assert np.linalg.det(h) == pytest.approx(-0.649, abs=1e-3)
    assert np.linalg.det(rigid_body.inertia_matrix(params, np.zeros(2))) > 0.0


def test_derived_terms_differ_from_print_only_in_h11_with_equal_masses():
    params = load_plant_params().with_overrides(links={"mass_convention": "equal"})
    m, l, inertia = params.links.mass_kg, params.links.length_m, params.links.inertia_kgm2
    for q, _ in zip(*random_states(4)):
        h = rigid_body.inertia_matrix(params, q)
        hp = rigid_body.printed_inertia_matrix(params, q)
        np.testing.assert_allclose(h[0, 1], hp[0, 1], rtol=1e-13)
        np.testing.assert_allclose(h[1, 1], hp[1, 1], rtol=1e-13)
        np.testing.assert_allclose(h[0, 0], m * l**2 * (1.5 + np.cos(q[1])) + 2 * inertia, rtol=1e-13)


def test_printed_h11_is_the_half_mass_convention():
    params = load_plant_params().with_overrides(links={"mass_convention": "half"})
    for q, _ in zip(*random_states(5)):
        np.testing.assert_allclose(rigid_body.inertia_matrix(params, q)[0, 0],
                                   rigid_body.printed_inertia_matrix(params, q)[0, 0], rtol=1e-13)
