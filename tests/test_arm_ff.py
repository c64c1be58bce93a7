"""The n-joint host side (host.control.arm_ff, host.loop.arm): the drivers' blocks, the n-joint
C^4 trajectory, the feed-forward through Pinocchio, and the closed loop on an ArmPlant: for the
paper's arm the same as the 2-link study, for UR5 a loop that tracks."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from host.__main__ import main
from host.control import fw
from host.control.arm_ff import load_arm_joint_params
from host.errors import ConfigError
from host.paths import CONTROL_TOML
from host.loop.arm import arm_feedforward, load_arm_setup, run_arm_configs
from host.loop.closed_loop import CONFIGS, MAIN_CONFIGS, run_closed_loop
from sim_plant.narm.plant import ArmPlant

TOL = 1e-9
SHORT_S = 1.3     # through the rise and into the hold of Fig. 6: every configuration's transient


@pytest.fixture(scope="module")
def paper_setup():
    return load_arm_setup("paper2link")


@pytest.fixture(scope="module")
def paper_ff(paper_setup):
    return arm_feedforward(paper_setup)


@pytest.fixture(scope="module")
def ur5_setup():
    return load_arm_setup("ur5")


@pytest.fixture(scope="module")
def ur5_ff(ur5_setup):
    return arm_feedforward(ur5_setup)


def _head(ff, k: int):
    return dataclasses.replace(ff, **{f.name: getattr(ff, f.name)[:k] for f in dataclasses.fields(ff)})


def test_the_paper_arm_gets_the_2_link_driver_blocks(paper_setup, setup):
    assert paper_setup.joints == setup.joints


def test_the_pinocchio_feedforward_of_the_paper_arm_is_the_2_link_feedforward(paper_ff, ff):
    for f in dataclasses.fields(ff):
        np.testing.assert_allclose(getattr(paper_ff, f.name), getattr(ff, f.name), rtol=0, atol=TOL, err_msg=f.name)


@pytest.mark.parametrize("config", list(CONFIGS))
def test_the_paper_arm_from_its_urdf_runs_the_closed_loop_of_the_2_link_plant(paper_setup, paper_ff, setup, ff,
                                                                             config):
    # the fixed-point core in both loops; make bench compares the whole 5 s (out/bench/plant.json)
    k = int(round(SHORT_S / setup.ts_s))
    a = run_closed_loop(config, _head(ff, k), setup.plant, setup.joints, fw.FixedJointController)
    b = run_closed_loop(config, _head(paper_ff, k), None, paper_setup.joints, fw.FixedJointController,
                        plant=ArmPlant(paper_setup.robot, paper_ff.q_r[0]))
    assert np.abs(a.q_rad - b.q_rad).max() < TOL
    assert np.abs(a.theta_rad - b.theta_rad).max() < TOL
    np.testing.assert_array_equal(a.counts, b.counts)


def test_ur5_drivers_take_each_joints_drive_from_robot_toml(ur5_setup):
    r = ur5_setup.robot
    assert len(ur5_setup.joints) == 6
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


def test_a_control_file_with_the_wrong_number_of_joints_is_rejected_naming_the_key(ur5_setup):
    with pytest.raises(ConfigError, match=r"gains\.kp_printed: expected 6 numbers"):
        load_arm_joint_params(ur5_setup.robot, CONTROL_TOML)      # the paper arm's file: 2 per field


def test_ur5_feedforward_holds_the_upright_pose_with_no_gravity_torque(ur5_ff):
    np.testing.assert_allclose(ur5_ff.tau_r_nm[0], 0.0, atol=1e-9)


@pytest.mark.parametrize("config", MAIN_CONFIGS)
def test_ur5_closed_loop_tracks_the_trajectory_on_every_joint(ur5_setup, ur5_ff, config):
    k = int(round(SHORT_S / ur5_setup.ts_s))
    run = run_arm_configs(ur5_setup, [config], "fixed", _head(ur5_ff, k))[config]
    # a loop that tracks stays within a few degrees; a lost feed-forward drops the shoulder by tens
    assert np.abs(run.link_error_deg).max() < 3.0
    assert np.all(np.isfinite(run.q_rad))


def test_the_cli_runs_a_robot_by_name_and_names_the_shipped_ones_for_an_unknown_one(capsys):
    assert main(["run", "--robot", "no_such_robot", "I.full"]) == 2
    err = capsys.readouterr().err
    assert "paper2link" in err and "ur5" in err and len(err.strip().splitlines()) == 1


def test_the_cli_refuses_the_2_link_plant_file_with_a_robot(capsys):
    assert main(["run", "--robot", "ur5", "--plant-params", "x.toml", "I.full"]) == 2
    assert "--plant-params" in capsys.readouterr().err
