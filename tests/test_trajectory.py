"""The Fig. 6 reference: C^4, at the stated poses at the stated times, within stated rates."""
import numpy as np
import pytest

from host.errors import ConfigError
from host.control.trajectory import Trajectory, TrajectoryParams, load_trajectory_params


@pytest.fixture(scope="module")
def traj() -> Trajectory:
    return Trajectory(load_trajectory_params())


def test_poses_match_section_v(traj):
    p = traj.p
    q = np.degrees(traj.derivatives([0.0, p.t_rise_end_s, 0.5 * (p.t_rise_end_s + p.t_hold_end_s),
                                     p.t_return_end_s, p.t_end_s])[0])
    np.testing.assert_allclose(q[0], [-90, 0], atol=1e-12)
    np.testing.assert_allclose(q[1], [0, 90], atol=1e-12)
    np.testing.assert_allclose(q[2], [0, 90], atol=1e-12)
    np.testing.assert_allclose(q[3], [-90, 0], atol=1e-12)
    np.testing.assert_allclose(q[4], [-90, 0], atol=1e-12)


@pytest.mark.parametrize("order", range(5))
def test_derivatives_up_to_fourth_are_continuous_at_every_junction(traj, order):
    p = traj.p
    for tj in (p.t_rise_end_s, p.t_hold_end_s, p.t_return_end_s):
        eps = 1e-9
        left, right = traj.derivatives([tj - eps, tj + eps])[order]
        scale = max(1.0, np.abs(traj.derivatives(np.linspace(0, p.t_end_s, 2001))[order]).max())
        assert np.abs(left - right).max() < 1e-5 * scale, (order, tj)


def test_derivatives_agree_with_finite_differences(traj):
    t = np.linspace(0.05, 3.15, 400)
    h = 1e-5
    for k in range(4):
        fd = (traj.derivatives(t + h)[k] - traj.derivatives(t - h)[k]) / (2 * h)
        exact = traj.derivatives(t)[k + 1]
        assert np.abs(fd - exact).max() < 1e-4 * max(1.0, np.abs(exact).max()), k


def test_both_joints_follow_the_same_shape(traj):
    t = np.linspace(0, traj.t_end_s, 1001)
    d = traj.derivatives(t)
    np.testing.assert_allclose(d[1][:, 0], d[1][:, 1], atol=1e-12)


def test_unordered_segment_times_are_rejected_with_the_field_named():
    with pytest.raises(ConfigError, match="t_rise_end_s"):
        TrajectoryParams(t_rise_end_s=2.0, t_hold_end_s=1.6)
