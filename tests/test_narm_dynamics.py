"""The n-joint rigid-body terms (sim_plant.narm.dynamics, compiled) against Pinocchio's own
algorithms on the same URDF, for both shipped robots over random states; the paper's arm as a URDF
against its written-out terms (sim_plant.rigid_body); the robot loader's checks."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from sim_plant import rigid_body
from sim_plant.narm import dynamics, paper_urdf
from sim_plant.narm.robot import ROBOTS_DIR, load_robot, shipped_robots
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
