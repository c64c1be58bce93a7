"""The n-joint plant (sim_plant.narm.plant.ArmPlant): the paper's arm from its URDF reproduces the
2-link plant (free fall, and the six configurations' closed loop with the fixed-point core:
tests/test_arm_ff.py), with Plant's interface; UR5 behaves as a plant should."""
from __future__ import annotations

import numpy as np
import pytest

from sim_plant.narm.plant import ArmPlant, arm_free_fall
from sim_plant.narm.robot import load_robot
from sim_plant.params import load_plant_params
from sim_plant.plant import Plant, free_fall

TOL_RAD = 1e-9


@pytest.fixture(scope="module")
def paper():
    return load_robot("paper2link")


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def test_the_paper_arm_from_its_urdf_falls_as_the_2_link_plant(paper):
    # 3 s: the fall through the fastest part of Fig. 5 (torsion reversals, sub-stepping); make bench
    # compares the whole 900 s (out/bench/plant.json "arm")
    a = free_fall(load_plant_params(), t_end_s=3.0)
    b = arm_free_fall(paper, [0.0, 0.0], 3.0)
    for f in ("q_rad", "theta_rad", "dq_rad_s", "dtheta_rad_s"):
        assert np.abs(getattr(a, f) - getattr(b, f)).max() < TOL_RAD, f
    np.testing.assert_array_equal(a.counts, b.counts)


def test_the_arm_plant_steps_as_the_2_link_plant_under_the_same_torques(paper):
    rng = np.random.default_rng(5)
    a, b = Plant(load_plant_params(), q0_rad=np.radians([-90.0, 0.0])), ArmPlant(paper, np.radians([-90.0, 0.0]))
    for _ in range(300):
        u = rng.uniform(-150.0, 150.0, 2)
        a.advance(u, 1e-3)
        b.advance(u, 1e-3)
    assert a.t_s == b.t_s
    for f in ("q_rad", "theta_rad"):
        assert np.abs(getattr(a, f) - getattr(b, f)).max() < TOL_RAD, f
    np.testing.assert_allclose(a.torsion_deg, b.torsion_deg, rtol=0, atol=1e-6)
    np.testing.assert_allclose(a.joint_torque_nm, b.joint_torque_nm, rtol=0, atol=1e-4)
    np.testing.assert_array_equal(a.encoder_counts(), b.encoder_counts())


def test_a_copy_goes_on_as_the_original_and_apart_from_it(ur5):
    p = ArmPlant(ur5, np.radians([0.0, -45.0, 30.0, -90.0, 10.0, 0.0]))
    p.advance(np.ones(6), 0.05)
    c = p.copy()
    p.advance(np.full(6, 2.0), 0.02)
    c.advance(np.full(6, 2.0), 0.02)
    np.testing.assert_array_equal(p.state, c.state)
    c.advance(np.zeros(6), 0.01)
    assert c.t_s > p.t_s and not np.array_equal(p.state, c.state)


def test_ur5_upright_with_zero_torsion_is_an_equilibrium(ur5):
    # UR5's zero pose stretched up: no gravity torque on any joint, so nothing moves without torque
    q0 = np.radians([0.0, -90.0, 0.0, -90.0, 0.0, 0.0])
    r = arm_free_fall(ur5, q0, 0.5)
    assert np.abs(r.q_rad[-1] - q0).max() < 1e-9


def test_ur5_falls_from_a_horizontal_arm_and_friction_stops_it(ur5):
    r = arm_free_fall(ur5, np.zeros(6), 3.0, record_dt_s=1e-2)
    assert r.q_rad[-1, 1] - r.q_rad[0, 1] > 0.5        # the shoulder drops (about +y: down)
    assert np.abs(r.dq_rad_s[-1]).max() < np.abs(r.dq_rad_s).max()


def test_the_arm_plant_rejects_a_start_of_the_wrong_size_and_a_non_finite_torque(ur5):
    with pytest.raises(ValueError, match=r"expected shape \(6,\)"):
        ArmPlant(ur5, np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        ArmPlant(ur5, np.zeros(6)).advance([np.nan] * 6, 1e-3)


def test_a_diverging_arm_is_reported_not_returned(ur5):
    """The kernels run with fast-math flags (sim_plant.narm.dynamics.FASTMATH) but without
    nnan/ninf, so a state that overflows is still seen: an absurd but finite torque ends in
    FloatingPointError, never in a plant that reads as if nothing happened."""
    plant = ArmPlant(ur5, np.zeros(6))
    with pytest.raises(FloatingPointError, match="non-finite"):
        for _ in range(50):
            plant.advance([1e300] * 6, 1e-3)
