"""The plant's integrator (sim_plant.plant): convergence at the chosen step against a 10x finer
step, free-fall physics, and the step-wise API the host and the HIL rely on.

Bounds below are about 10x the differences measured at dt = 1e-4 s vs 1e-5 s (in brackets).
The observed order is about 2, not 4: the right-hand side has kinks (|dD/dt| in eq. 16 at
torsion-rate reversals, |x|^1.5 at x = 0). For scale: one encoder count is 3.8e-4 rad, the
hysteresis state saturates at 0.0116 deg.
"""
from __future__ import annotations

import numpy as np
import pytest

from sim_plant.params import load_plant_params
from sim_plant.paper_urdf import paper_robot
from sim_plant.plant import DEFAULT_DT_S, Plant, free_fall

PARAMS = load_plant_params()
FINE_DT_S = DEFAULT_DT_S / 10
TS_S = 1e-3  # the controller period: advance() is called with it


def free_fall_states(dt_s: float, t_end_s: float = 0.5) -> np.ndarray:
    r = free_fall(paper_robot(PARAMS), t_end_s=t_end_s, record_dt_s=TS_S, dt_s=dt_s)
    return np.hstack([r.theta_rad, r.torsion_deg, r.x_deg])


def driven_states(dt_s: float, torques_nm: np.ndarray) -> np.ndarray:
    plant = Plant(paper_robot(PARAMS), q0_rad=np.radians([-90.0, 0.0]), dt_s=dt_s)
    rows = []
    for u in torques_nm:
        plant.advance(u, TS_S)
        rows.append(np.concatenate([plant.theta_rad, plant.torsion_deg, plant.x_deg]))
    return np.array(rows)


def max_diffs(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    e = np.abs(a - b)
    return e[:, 0:2].max(), e[:, 2:4].max(), e[:, 4:6].max()


def test_default_step_divides_the_controller_period():
    assert DEFAULT_DT_S == 1e-4
    assert round(TS_S / DEFAULT_DT_S) * DEFAULT_DT_S == pytest.approx(TS_S, abs=1e-15)


def test_free_fall_converges_at_the_default_step():
    """0.5 s from horizontal: theta < 1e-8 rad [1.2e-9], torsion < 1e-6 deg [7e-8], x < 2e-6 deg [1.6e-7]."""
    th, tors, x = max_diffs(free_fall_states(DEFAULT_DT_S), free_fall_states(FINE_DT_S))
    assert th < 1e-8 and tors < 1e-6 and x < 2e-6


def test_torque_step_response_converges_at_the_default_step():
    """From hanging, u = [60, -30] Nm from t = 10 ms, 0.5 s: theta < 2e-8 rad [1.9e-9],
    torsion < 2e-6 deg [1.4e-7], x < 1e-5 deg [7.9e-7]."""
    u = np.zeros((500, 2))
    u[10:] = [60.0, -30.0]
    th, tors, x = max_diffs(driven_states(DEFAULT_DT_S, u), driven_states(FINE_DT_S, u))
    assert th < 2e-8 and tors < 2e-6 and x < 1e-5


def test_random_full_scale_torques_stay_accurate_at_the_default_step():
    """Worst case: a new uniform random torque in +-400 Nm (the driver's saturation) every 1 ms,
    0.3 s: the motors reverse under full torque and cross the friction sigmoid in ~1e-5 s, where
    the kernel sub-steps. theta < 1e-6 rad [1.0e-7], torsion < 2e-5 deg [1.6e-6], x < 1e-4 deg [1.4e-5]."""
    u = np.random.default_rng(0).uniform(-400.0, 400.0, (300, 2))
    th, tors, x = max_diffs(driven_states(DEFAULT_DT_S, u), driven_states(FINE_DT_S, u))
    assert th < 1e-6 and tors < 2e-5 and x < 1e-4


def test_free_fall_swings_out_within_five_seconds_and_then_creeps_hanging_down():
    """Fig. 5's "fast time scale up to about t = 5 s": the arm swings through the hanging pose a
    few times, then only the slow creep (~1e-3 rad/s) is left, about hanging down."""
    r = free_fall(paper_robot(PARAMS), t_end_s=6.0, record_dt_s=1e-2)
    q_deg = np.degrees(r.q_rad)
    assert q_deg[:, 0].min() < -120.0  # it falls through the hanging pose
    late = r.t_s >= 5.0
    assert np.abs(q_deg[late, 0] + 90.0).max() < 3.0 and np.abs(q_deg[late, 1]).max() < 1.0
    assert np.abs(r.dq_rad_s[late]).max() < 5e-3
    assert np.all(np.isfinite(r.theta_rad))
    assert np.all(np.isfinite(r.theta_rad))


def test_free_fall_matches_stepping_the_plant_with_zero_torque():
    r = free_fall(paper_robot(PARAMS), t_end_s=0.2, record_dt_s=TS_S)
    plant = Plant(paper_robot(PARAMS), q0_rad=[0.0, 0.0])
    for _ in range(200):
        plant.advance(np.zeros(2), TS_S)
    np.testing.assert_array_equal(plant.theta_rad, r.theta_rad[-1])
    np.testing.assert_array_equal(plant.encoder_counts(), r.counts[-1])
    np.testing.assert_allclose(plant.joint_torque_nm, r.joint_torque_nm[-1], rtol=1e-12, atol=1e-12)


def test_plant_starts_at_rest_with_zero_torsion_and_theta_defaulting_to_q():
    plant = Plant(paper_robot(PARAMS), q0_rad=[0.1, 0.2])
    np.testing.assert_array_equal(plant.theta_rad, [0.1, 0.2])
    np.testing.assert_array_equal(plant.dq_rad_s, 0.0)
    np.testing.assert_array_equal(plant.dtheta_rad_s, 0.0)
    np.testing.assert_array_equal(plant.x_deg, 0.0)
    np.testing.assert_array_equal(plant.torsion_deg, 0.0)
    assert plant.t_s == 0.0


def test_hanging_arm_without_torque_stays_at_rest():
    plant = Plant(paper_robot(PARAMS), q0_rad=np.radians([-90.0, 0.0]))
    plant.advance([0.0, 0.0], 1.0)
    assert np.abs(plant.q_rad - np.radians([-90.0, 0.0])).max() < 1e-9
    assert plant.t_s == pytest.approx(1.0, abs=1e-12)


def test_time_counts_steps_without_drift():
    plant = Plant(paper_robot(PARAMS), q0_rad=[0.0, 0.0])
    for _ in range(1000):
        plant.advance((0.0, 0.0), TS_S)
    assert plant.t_s == 1.0


def test_advance_rejects_a_duration_that_is_not_a_multiple_of_the_step():
    plant = Plant(paper_robot(PARAMS), q0_rad=[0.0, 0.0])
    with pytest.raises(ValueError, match="multiple of dt_s"):
        plant.advance([0.0, 0.0], 1.5e-4)
    with pytest.raises(ValueError, match="multiple of dt_s"):
        plant.advance([0.0, 0.0], -1e-3)


def test_advance_rejects_a_non_finite_torque():
    plant = Plant(paper_robot(PARAMS), q0_rad=[0.0, 0.0])
    with pytest.raises(ValueError, match="tau_motor_nm"):
        plant.advance([np.nan, 0.0], TS_S)


def test_a_diverging_integration_raises_instead_of_returning_garbage():
    """A step far beyond stability (0.1 s against the 2500 1/s friction eigenvalue) must not
    silently produce NaN states."""
    plant = Plant(paper_robot(PARAMS), q0_rad=[0.0, 0.0], dt_s=0.1)
    with pytest.raises(FloatingPointError, match="non-finite"):
        plant.advance([400.0, -400.0], 20.0)


def test_constructor_rejects_bad_initial_state_and_step():
    with pytest.raises(ValueError):
        Plant(paper_robot(PARAMS), q0_rad=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        Plant(paper_robot(PARAMS), q0_rad=[np.nan, 0.0])
    with pytest.raises(ValueError):
        Plant(paper_robot(PARAMS), q0_rad=[0.0, 0.0], dt_s=0.0)


def test_copy_is_independent_and_identical():
    a = Plant(paper_robot(PARAMS), q0_rad=[0.0, 0.0])
    a.advance([5.0, -5.0], 0.05)
    b = a.copy()
    a.advance([50.0, 0.0], 0.05)
    b.advance([50.0, 0.0], 0.05)
    np.testing.assert_array_equal(a.state, b.state)
    assert a.t_s == b.t_s
    b.advance([0.0, 0.0], 0.01)
    assert a.t_s != b.t_s and not np.array_equal(a.state, b.state)


def test_state_properties_are_copies():
    plant = Plant(paper_robot(PARAMS), q0_rad=[0.0, 0.0])
    for name in ("q_rad", "dq_rad_s", "theta_rad", "dtheta_rad_s", "x_deg", "torsion_deg", "joint_torque_nm"):
        v = getattr(plant, name)
        assert v.shape == (2,)
        v[:] = 123.0
        assert not np.any(getattr(plant, name) == 123.0), name


def test_motor_torque_drives_the_motor_against_the_joint():
    """Sign convention of eq. (2): a positive u accelerates theta positively and winds up
    positive torsion (theta ahead of q)."""
    plant = Plant(paper_robot(PARAMS), q0_rad=np.radians([-90.0, 0.0]))
    plant.advance([100.0, 100.0], 0.01)
    assert np.all(plant.dtheta_rad_s > 0.0)
    assert np.all(plant.torsion_deg > 0.0) and np.all(plant.joint_torque_nm > 0.0)
