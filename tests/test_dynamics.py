"""The n-joint rigid-body terms (sim_plant.dynamics, compiled) against Pinocchio's own
algorithms on the same URDF, for both shipped robots over random states; the paper's arm as a URDF
against its written-out terms (sim_plant.reference.rigid_body); the planar two-joint form; the
compiled inverse dynamics the feed-forward uses; the robot loader's checks."""
from __future__ import annotations

import dataclasses
import numpy as np
import pinocchio as pin
import pytest

from sim_plant.reference import rigid_body
from sim_plant import dynamics, paper_urdf
from sim_plant.robot import ROBOTS_DIR, load_robot, shipped_robots
from sim_plant.params import ParameterError, load_plant_params

TOL = 1e-9
N_STATES = 100


@pytest.fixture(scope="module", params=["paper2link", "ur5"])
def robot(request):
    return load_robot(request.param)


def random_states(n: int, seed: int = 3):
    rng = np.random.default_rng(seed)
    for _ in range(N_STATES):
        yield (rng.uniform(-np.pi, np.pi, n), rng.uniform(-8.0, 8.0, n), rng.uniform(-50.0, 50.0, n),
               rng.uniform(-100.0, 100.0, n))


def test_both_robots_ship_and_load_by_name():
    assert {"paper2link", "ur5"} <= set(shipped_robots())
    assert load_robot("ur5").n_joints == 6 and load_robot("paper2link").n_joints == 2


def test_rnea_matches_pinocchio_rnea(robot):
    m, d = robot.model, robot.model.createData()
    for q, dq, ddq, _ in random_states(robot.n_joints):
        np.testing.assert_allclose(dynamics.rnea(robot.tree, q, dq, ddq), pin.rnea(m, d, q, dq, ddq), rtol=0, atol=TOL)


def test_rnea_without_gravity_matches_pinocchio_nonlinear_effects_minus_gravity(robot):
    m, d = robot.model, robot.model.createData()
    for q, dq, _, _ in random_states(robot.n_joints):
        want = pin.nonLinearEffects(m, d, q, dq) - pin.computeGeneralizedGravity(m, d, q)
        np.testing.assert_allclose(dynamics.rnea(robot.tree, q, dq, np.zeros_like(q), gravity=False), want,
                                   rtol=0, atol=TOL)


def test_crba_matches_pinocchio_crba(robot):
    m, d = robot.model, robot.model.createData()
    for q, _, _, _ in random_states(robot.n_joints):
        h = pin.crba(m, d, q)
        np.testing.assert_allclose(dynamics.mass_matrix(robot.tree, q), np.triu(h) + np.triu(h, 1).T,
                                   rtol=0, atol=TOL)


def test_forward_dynamics_matches_pinocchio_aba(robot):
    m, d = robot.model, robot.model.createData()
    for q, dq, _, tau in random_states(robot.n_joints):
        np.testing.assert_allclose(dynamics.forward_dynamics(robot.tree, q, dq, tau), pin.aba(m, d, q, dq, tau),
                                   rtol=0, atol=TOL)


def test_the_paper_arm_urdf_has_the_written_out_terms_of_eq_1():
    robot, params = load_robot("paper2link"), load_plant_params()
    for q, dq, _, _ in random_states(2):
        np.testing.assert_allclose(dynamics.mass_matrix(robot.tree, q), rigid_body.inertia_matrix(params, q),
                                   rtol=0, atol=TOL)
        np.testing.assert_allclose(dynamics.rnea(robot.tree, q, dq, np.zeros(2)),
                                   rigid_body.coriolis_vector(params, q, dq) + rigid_body.gravity_vector(params, q),
                                   rtol=0, atol=TOL)


def test_the_shipped_paper_urdf_is_what_plant_toml_generates():
    assert paper_urdf.URDF_PATH.read_text() == paper_urdf.paper_urdf(load_plant_params())
    assert paper_urdf.main(["--check"]) == 0


def test_the_paper_arm_takes_gravity_and_its_drive_from_plant_toml():
    robot, params = load_robot("paper2link"), load_plant_params()
    np.testing.assert_array_equal(robot.tree.gravity_m_s2, [0.0, -params.links.gravity_m_s2, 0.0])
    assert robot.motor == type(robot.motor)(**vars(params.motor))
    assert robot.joint == type(robot.joint)(**vars(params.joint))
    assert robot.encoder == params.encoder


def test_ur5_comes_from_the_installed_example_robot_data_package():
    robot = load_robot("ur5")
    assert robot.urdf_path.is_file() and "share/example-robot-data/robots" in robot.urdf_path.as_posix()
    assert robot.joint_names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
                                 "wrist_2_joint", "wrist_3_joint")


def _write_robot(tmp_path, body: str):
    urdf = paper_urdf.URDF_PATH
    (tmp_path / "robot.toml").write_text(f'[robot]\nurdf = "{urdf}"\ngravity_m_s2 = [0.0, -9.8, 0.0]\n' + body)
    return tmp_path / "robot.toml"


def test_a_drive_with_the_wrong_number_of_joints_is_rejected_naming_the_field(tmp_path):
    body = (ROBOTS_DIR / "ur5" / "robot.toml").read_text().split("[motor]", 1)[1]   # UR5's 6-joint drive
    path = _write_robot(tmp_path, "[motor]" + body)
    with pytest.raises(ParameterError, match=r"motor\.inertia_kgm2: expected 2 numbers"):
        load_robot(path)


def test_an_unknown_robot_name_is_rejected_listing_the_shipped_ones():
    with pytest.raises(ParameterError, match="ur5"):
        load_robot("no_such_robot")


def test_the_planar_two_joint_form_is_chosen_for_the_paper_arm_alone():
    c = dynamics.planar2_constants(load_robot("paper2link").tree)
    lk = load_plant_params().links
    assert c is not None and c.tolist() == [lk.mass_kg, lk.mass_kg, lk.length_m, lk.com_m, lk.com_m,
                                            lk.inertia_kgm2, lk.inertia_kgm2, lk.gravity_m_s2]
    assert dynamics.planar2_constants(load_robot("ur5").tree) is None


def _varied(tree, **arrays):
    out = {}
    for name, (index, value) in arrays.items():
        a = getattr(tree, name).copy()
        a[index] = value
        out[name] = a
    return dataclasses.replace(tree, **out)


@pytest.mark.parametrize("change", [
    {"com_m": ((1, 1), 0.05)},                 # a centre of mass off its link's x axis
    {"gravity_m_s2": ((0,), 1.0)},             # gravity with an x component
    {"axis": ((1, 2), -1.0)},                  # joint 2 turning about -z
    {"rot": ((1, 0, 1), 0.1)},                 # joint 2's frame rotated
    {"trans": ((1, 1), 0.1)},                  # joint 2 off link 1's x axis
], ids=["com_off_axis", "gravity_x", "axis_minus_z", "rotated_frame", "joint_off_axis"])
def test_a_chain_outside_the_planar_forms_assumptions_takes_the_generic_terms(change):
    assert dynamics.planar2_constants(_varied(load_robot("paper2link").tree, **change)) is None


def test_offsets_along_z_keep_the_planar_form_and_its_motion():
    """z offsets of the centres of mass and of joint 2, and gravity's z part, do not enter the
    z-axis dynamics: the planar form stays chosen and still equals the generic terms."""
    tree = _varied(load_robot("paper2link").tree, com_m=((0, 2), 0.03), trans=((1, 2), -0.02))
    tree = _varied(tree, gravity_m_s2=((2,), -1.5))
    c = dynamics.planar2_constants(tree)
    assert c is not None
    for q, dq, _, tau in random_states(2):
        got = dynamics.planar2_ddq.py_func(c, q[0], q[1], dq[0], dq[1], tau[0], tau[1])
        np.testing.assert_allclose(got, dynamics.forward_dynamics(tree, q, dq, tau), rtol=0, atol=TOL)


def test_the_planar_two_joint_form_is_the_generic_forward_dynamics():
    robot = load_robot("paper2link")
    c = dynamics.planar2_constants(robot.tree)
    for q, dq, _, tau in random_states(2):
        got = dynamics.planar2_ddq.py_func(c, q[0], q[1], dq[0], dq[1], tau[0], tau[1])
        np.testing.assert_allclose(got, dynamics.forward_dynamics(robot.tree, q, dq, tau), rtol=0, atol=TOL)


@pytest.mark.parametrize("name", shipped_robots())
def test_the_compiled_inverse_dynamics_along_rows_is_pinocchios(name):
    robot = load_robot(name)
    m, d = robot.model, robot.model.createData()
    rows = list(random_states(robot.n_joints))
    q, dq, ddq = (np.array([r[k] for r in rows]) for k in range(3))
    tau, h_ddq = dynamics.inverse_dynamics_rows(robot.tree, q, dq, ddq)
    for k in range(len(rows)):
        np.testing.assert_allclose(tau[k], pin.rnea(m, d, q[k], dq[k], ddq[k]), rtol=0, atol=TOL)
        h = pin.crba(m, d, q[k])
        h = np.triu(h) + np.triu(h, 1).T
        np.testing.assert_allclose(h_ddq[k], h @ ddq[k], rtol=0, atol=TOL)


def test_a_payload_adds_its_mass_to_the_last_link_at_its_centre_of_mass():
    robot = load_robot("ur5")
    heavy = robot.with_payload(5.0)
    assert heavy.tree.mass_kg[-1] == robot.tree.mass_kg[-1] + 5.0
    np.testing.assert_array_equal(heavy.tree.mass_kg[:-1], robot.tree.mass_kg[:-1])
    np.testing.assert_array_equal(heavy.tree.com_m, robot.tree.com_m)
    assert robot.with_payload(0.0) is robot
    with pytest.raises(ParameterError, match="payload_kg"):
        robot.with_payload(-1.0)


def test_the_paper_robot_of_plant_toml_is_the_shipped_paper2link():
    a, b = paper_urdf.paper_robot(load_plant_params()), load_robot("paper2link")
    for f in ("parent", "rot", "trans", "axis", "mass_kg", "com_m", "inertia_kgm2", "gravity_m_s2"):
        np.testing.assert_array_equal(getattr(a.tree, f), getattr(b.tree, f), err_msg=f)
    assert a.motor == b.motor and a.joint == b.joint and a.encoder == b.encoder
