"""The one n-joint plant (sim_plant.plant): the paper's arm as a robot on it is, bit for bit, the
former written-out 2-link plant (sim_plant.reference.two_link) in the free fall, under random
torques, on identification's benches and in the closed loop with the fixed-point core; its
generic link terms agree with the written-out ones; UR5 behaves as a plant should."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from host.control import fw
from host.loop.batch import run_batch
from host.loop.closed_loop import CONFIGS, run_closed_loop
from sim_plant import plant as nplant
from sim_plant.dynamics import tree_arrays, workspace
from sim_plant.params import load_plant_params
from sim_plant.plant import MOUNTS, Plant, free_fall, open_loop_theta
from sim_plant.reference import two_link
from sim_plant.robot import load_robot

RECORDS = ("q_rad", "dq_rad_s", "theta_rad", "dtheta_rad_s", "x_deg", "torsion_deg", "joint_torque_nm", "counts")


@pytest.fixture(scope="module")
def paper():
    return load_robot("paper2link")


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def test_the_paper_arm_falls_bit_for_bit_as_the_former_2_link_plant(paper):
    # 3 s: the fall through the fastest part of Fig. 5 (torsion reversals, sub-stepping); make bench
    # compares the whole 900 s (out/bench/plant.json, paper2link_vs_two_link_reference_free_fall)
    a = two_link.free_fall(load_plant_params(), t_end_s=3.0)
    b = free_fall(paper, t_end_s=3.0)
    for f in RECORDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


def test_the_paper_arm_steps_bit_for_bit_as_the_former_plant_under_random_torques(paper):
    rng = np.random.default_rng(5)
    q0 = np.radians([-90.0, 0.0])
    a, b = two_link.Plant(load_plant_params(), q0_rad=q0), Plant(paper, q0)
    for _ in range(300):
        u = rng.uniform(-400.0, 400.0, 2)       # large enough to cross the sigmoid: sub-stepping
        a.advance(u, 1e-3)
        b.advance(u, 1e-3)
    assert a.t_s == b.t_s
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.joint_torque_nm, b.joint_torque_nm)
    np.testing.assert_array_equal(a.encoder_counts(), b.encoder_counts())


@pytest.mark.parametrize("fixture", list(MOUNTS))
def test_identifications_benches_are_bit_for_bit_the_former_plants(paper, fixture):
    u = np.random.default_rng(7).uniform(-60.0, 60.0, (800, 2))
    a = two_link.open_loop_theta(load_plant_params(), u, 1e-3, fixture=fixture)
    b = open_loop_theta(paper, u, 1e-3, fixture=fixture)
    np.testing.assert_array_equal(a, b)
    if fixture != "arm":       # the links stand still on a bench
        p = Plant(paper, np.zeros(2), fixture=fixture)
        p.advance([30.0, -30.0], 0.2)
        np.testing.assert_array_equal(p.q_rad, [0.0, 0.0])


@pytest.mark.parametrize("config", list(CONFIGS))
def test_the_closed_loop_on_the_paper_arm_is_the_former_plants_bit_for_bit(setup, ff, config):
    # 1.3 s, through the rise and into the hold of Fig. 6; make bench compares the whole 5 s
    k = int(round(1.3 / setup.ts_s))
    sp_ff = _head(ff, k)
    a = run_closed_loop(config, sp_ff, None, setup.joints, fw.FixedJointController,
                        plant=two_link.Plant(setup.plant, ff.q_r[0]))
    b = run_closed_loop(config, sp_ff, setup.robot, setup.joints, fw.FixedJointController)
    np.testing.assert_array_equal(a.q_rad, b.q_rad)
    np.testing.assert_array_equal(a.theta_rad, b.theta_rad)
    np.testing.assert_array_equal(a.tau_cmd_nm, b.tau_cmd_nm)


def test_the_batch_loop_on_the_former_kernel_is_the_same_loop_bit_for_bit(setup, ff):
    # the bench times both in one loop (host/sweep/bench.py): what it times must be the same run
    a = run_batch("II.FF+PD+VS", ff, setup.robot, setup.joints)
    b = run_batch("II.FF+PD+VS", ff, setup.robot, setup.joints,
                  plant_kernels=(two_link, two_link.kernel_args(setup.plant)))
    for f in ("q_rad", "theta_rad", "counts", "tau_cmd_nm", "joint_torque_nm"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


def test_the_generic_link_terms_step_the_paper_arm_as_the_written_out_ones(paper):
    """The planar form is the paper's arm's fast path; the generic RNEA/CRBA on the same tree
    must give the same motion to rounding (so either is the robot's dynamics, not a model choice)."""
    rng = np.random.default_rng(11)
    y_a = Plant(paper, np.radians([-90.0, 10.0])).state
    y_b = y_a.copy()
    planar, pj, _ = Plant(paper, np.zeros(2)).kernel_args
    generic = (tree_arrays(paper.tree), workspace(2))
    work_a, work_b = nplant.new_work(2), nplant.new_work(2)
    for _ in range(200):
        u = rng.uniform(-150.0, 150.0, 2)
        assert nplant.rk4_steps_nb(planar, pj, y_a, u, 1e-4, 10, 0, work_a)
        assert nplant.rk4_steps_nb(generic, pj, y_b, u, 1e-4, 10, 0, work_b)
    assert planar.ndim == 1
    np.testing.assert_allclose(y_a, y_b, rtol=0, atol=1e-9)


def _head(ff, k: int):
    return dataclasses.replace(ff, **{f.name: getattr(ff, f.name)[:k] for f in dataclasses.fields(ff)})


def test_a_copy_goes_on_as_the_original_and_apart_from_it(ur5):
    p = Plant(ur5, np.radians([0.0, -45.0, 30.0, -90.0, 10.0, 0.0]))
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
    r = free_fall(ur5, t_end_s=0.5, theta0_rad=q0)
    assert np.abs(r.q_rad[-1] - q0).max() < 1e-9


def test_ur5_falls_from_a_horizontal_arm_and_friction_stops_it(ur5):
    r = free_fall(ur5, t_end_s=3.0, record_dt_s=1e-2)
    assert r.q_rad[-1, 1] - r.q_rad[0, 1] > 0.5        # the shoulder drops (about +y: down)
    assert np.abs(r.dq_rad_s[-1]).max() < np.abs(r.dq_rad_s).max()


def test_the_plant_rejects_a_start_of_the_wrong_size_a_non_finite_torque_and_an_unknown_mount(ur5):
    with pytest.raises(ValueError, match=r"expected shape \(6,\)"):
        Plant(ur5, np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        Plant(ur5, np.zeros(6)).advance([np.nan] * 6, 1e-3)
    with pytest.raises(ValueError, match="fixture: 'vice' is not one of arm, clamped, decoupled"):
        Plant(ur5, np.zeros(6), fixture="vice")


def test_a_diverging_arm_is_reported_not_returned(ur5):
    plant = Plant(ur5, np.zeros(6))
    with pytest.raises(FloatingPointError, match="non-finite"):
        for _ in range(50):
            plant.advance([1e300] * 6, 1e-3)
