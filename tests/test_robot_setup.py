"""One setup for every robot (host.loop.runs.load_setup): the drivers' blocks, the n-joint C^4
trajectory and the one feed-forward (compiled RNEA/CRBA on the robot's tree), for the paper's arm
the same as its written-out terms give, for UR5 a loop that tracks; the robot's folder holds all
of its configuration."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from host.__main__ import main
from host.control.feedforward import compute_feedforward
from host.control.params import load_joint_params
from host.errors import ConfigError
from host.loop.batch import run_batch
from host.loop.closed_loop import MAIN_CONFIGS
from host.loop.runs import CONTROLLERS, feedforward_for, load_setup, run_configs
from host.paths import CONTROL_TOML, PLANT_TOML, ROBOTS
from sim_plant.reference import rigid_body
from sim_plant.robot import load_robot, shipped_robots

SHORT_S = 1.3     # through the rise and into the hold of Fig. 6: every configuration's transient


@pytest.fixture(scope="module")
def ur5_setup():
    return load_setup(robot="ur5")


@pytest.fixture(scope="module")
def ur5_ff(ur5_setup):
    return feedforward_for(ur5_setup)


def _head(ff, k: int):
    return dataclasses.replace(ff, **{f.name: getattr(ff, f.name)[:k] for f in dataclasses.fields(ff)})


def test_every_shipped_robot_keeps_all_of_its_configuration_in_its_folder():
    for name in shipped_robots():
        folder = ROBOTS / name
        assert (folder / "robot.toml").is_file() and (folder / "control.toml").is_file(), name
    assert CONTROL_TOML.parent == PLANT_TOML.parent == ROBOTS / "paper2link"


@pytest.mark.parametrize("how", ["paper2link", str(ROBOTS / "paper2link" / "robot.toml")])
def test_the_paper_arm_by_name_or_robot_toml_is_the_default_setup(setup, how):
    named = load_setup(robot=how)
    assert named.joints == setup.joints and named.plant is not None
    shipped = load_robot("paper2link")
    for f in ("parent", "rot", "trans", "axis", "mass_kg", "com_m", "inertia_kgm2", "gravity_m_s2"):
        np.testing.assert_array_equal(getattr(named.robot.tree, f), getattr(shipped.tree, f), err_msg=f)


def test_the_feedforward_of_the_paper_arm_is_its_written_out_inverse_dynamics(setup, ff):
    # the feed-forward's eq. (1) by the generic compiled RNEA/CRBA against the 2x2 terms of Sec. V
    tau = (np.matmul(rigid_body.inertia_matrix(setup.plant, ff.q_r), ff.ddq_r[..., None])[..., 0]
           + rigid_body.coriolis_vector(setup.plant, ff.q_r, ff.dq_r) + rigid_body.gravity_vector(setup.plant, ff.q_r))
    np.testing.assert_allclose(ff.tau_r_nm, tau, rtol=0, atol=1e-9)


def test_the_feedforward_refuses_driver_blocks_of_another_robot(setup, ur5_setup):
    with pytest.raises(ConfigError, match="for the 6 joints of ur5"):
        compute_feedforward(setup.traj, ur5_setup.robot, setup.joints, setup.ts_s)


def test_ur5_drivers_take_each_joints_drive_from_robot_toml(ur5_setup):
    r = ur5_setup.robot
    assert len(ur5_setup.joints) == 6 and ur5_setup.plant is None
    np.testing.assert_array_equal([j.j_kgm2 for j in ur5_setup.joints], r.motor.inertia_kgm2)
    np.testing.assert_array_equal([j.k1_nm_per_deg for j in ur5_setup.joints], r.joint.k1_nm_per_deg)


def test_ur5_torque_limits_are_the_urdf_effort_limits(ur5_setup):
    np.testing.assert_array_equal([j.tau_max_nm for j in ur5_setup.joints], ur5_setup.robot.model.effortLimit)


def test_the_n_joint_trajectory_has_the_fig_6_shape_on_every_joint(ur5_setup):
    traj = ur5_setup.traj
    t, d = traj.sample(1e-3)
    p = traj.p
    np.testing.assert_allclose(d[0][0], np.radians(p.start_deg), atol=1e-12)
    hold = (t >= p.t_rise_end_s) & (t < p.t_hold_end_s)
    np.testing.assert_allclose(d[0][hold], np.broadcast_to(np.radians(p.via_deg), d[0][hold].shape), atol=1e-12)
    shape = (d[0] - d[0][0]) / np.radians(np.subtract(p.via_deg, p.start_deg))
    np.testing.assert_allclose(shape, np.broadcast_to(shape[:, :1], shape.shape), atol=1e-12)
    for k in range(1, 5):      # C^4: the derivatives vanish at the junctions, so no jumps there
        assert np.abs(traj.derivatives(np.array([p.t_rise_end_s - 1e-9, p.t_rise_end_s]), order=4)[k]).max() < 1e-4


def test_a_control_file_with_the_wrong_number_of_joints_is_rejected_naming_the_key():
    with pytest.raises(ConfigError, match=r"gains\.kp_printed: expected 6 numbers"):
        load_setup(robot="ur5", control_toml=CONTROL_TOML)      # the paper arm's file: 2 per field


def test_the_paper_arms_plant_file_is_refused_with_another_robot():
    with pytest.raises(ConfigError, match="--plant-params"):
        load_setup(robot="ur5", plant_toml=PLANT_TOML)


def test_ur5_feedforward_holds_the_upright_pose_with_no_gravity_torque(ur5_ff):
    np.testing.assert_allclose(ur5_ff.tau_r_nm[0], 0.0, atol=1e-9)


@pytest.mark.parametrize("config", MAIN_CONFIGS)
def test_ur5_closed_loop_tracks_the_trajectory_on_every_joint(ur5_setup, ur5_ff, config):
    k = int(round(SHORT_S / ur5_setup.ts_s))
    run = run_configs(ur5_setup, [config], ff=_head(ur5_ff, k), controller_factory=CONTROLLERS["fixed"])[config]
    # a loop that tracks stays within a few degrees; a lost feed-forward drops the shoulder by tens
    assert np.abs(run.link_error_deg).max() < 3.0
    assert np.all(np.isfinite(run.q_rad))


def test_the_paper_arms_blocks_from_plant_toml_are_its_robots(setup):
    # load_joint_params reads plant.toml's sections, load_setup the robot made of them
    assert load_joint_params() == setup.joints


def test_the_batch_loop_runs_ur5_as_the_python_loop_bit_for_bit(ur5_setup, ur5_ff):
    ff = _head(ur5_ff, 400)
    a = run_batch("II.FF+PD+VS", ff, ur5_setup.robot, ur5_setup.joints)
    b = run_configs(ur5_setup, ["II.FF+PD+VS"], ff=ff, controller_factory=CONTROLLERS["fixed"])["II.FF+PD+VS"]
    assert a.stop == 0 and a.q_rad.shape == (400, 6)
    for f in ("q_rad", "theta_rad", "counts", "tau_cmd_nm", "tau_obs_nm", "torsion_est_deg"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    heavy = run_batch("II.FF+PD+VS", ff, ur5_setup.robot, ur5_setup.joints, payload_kg=5.0)
    assert not np.array_equal(heavy.q_rad, a.q_rad)          # the payload is in the plant


def test_the_cli_runs_a_robot_by_name_and_names_the_shipped_ones_for_an_unknown_one(capsys):
    assert main(["run", "--robot", "no_such_robot", "I.full"]) == 2
    err = capsys.readouterr().err
    assert "paper2link" in err and "ur5" in err and len(err.strip().splitlines()) == 1


def test_the_cli_refuses_the_2_link_plant_file_with_a_robot(capsys):
    assert main(["run", "--robot", "ur5", "--plant-params", "x.toml", "I.full"]) == 2
    assert "--plant-params" in capsys.readouterr().err
