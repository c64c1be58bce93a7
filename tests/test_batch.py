"""The compiled batch loop (host/loop/batch.py) is the in-process fixed-point loop, bit for bit.

Both step the same numba RK4 of sim_plant and the same C core; every recorded signal of every
configuration must be equal, not close. A driver fault ends the compiled run at the period where
the Python loop raises it, with the same records up to there.
"""
import numpy as np
import pytest

from host.control import fw
from host.loop.batch import STOP_OK, run_batch
from host.loop.closed_loop import CONFIGS, run_closed_loop
from host.loop.runs import feedforward_for, load_setup

SIGNALS = ("q_rad", "theta_rad", "counts", "joint_torque_nm", "tau_cmd_nm", "tau_obs_nm", "torsion_est_deg")


@pytest.mark.parametrize("gain_unit", ["rad", "deg"])
def test_the_compiled_loop_is_the_fixed_point_loop_bit_for_bit(gain_unit):
    s = load_setup(gain_unit=gain_unit)
    f = feedforward_for(s)
    for c in CONFIGS:
        py = run_closed_loop(c, f, s.robot, s.joints, controller_factory=fw.FixedJointController)
        nb = run_batch(c, f, s.robot, s.joints)
        assert nb.stop == STOP_OK and nb.n_done == len(py.t_s), c
        for name in SIGNALS:
            assert np.array_equal(getattr(nb, name), getattr(py, name)), (c, name)
        assert nb.metrics(s.traj.p.t_return_end_s) == py.metrics(s.traj.p.t_return_end_s), c


class _Counting:
    """FixedJointController that counts its steps (the period a fault was raised at)."""
    steps = 0

    def __init__(self, jp, limits):
        self.ctl = fw.FixedJointController(jp, limits=limits)

    def step(self, inputs):
        out = self.ctl.step(inputs)
        _Counting.steps += 1
        return out


def test_a_driver_fault_stops_the_compiled_run_where_the_python_loop_raises_it(setup, ff):
    """A velocity limit the trajectory exceeds: 331 (JFW_E_LIMIT_VELOCITY) at the same period."""
    limits = {"vel_max_rad_s": 0.5}
    _Counting.steps = 0
    with pytest.raises(fw.RuntimeFault) as e:
        run_closed_loop("I.full", ff, setup.robot, setup.joints,
                        controller_factory=lambda jp: _Counting(jp, limits))
    assert e.value.code == 331
    nb = run_batch("I.full", ff, setup.robot, setup.joints, limits=limits)
    assert nb.stop == 331 and not nb.completed
    k = nb.n_done
    assert _Counting.steps in (2 * k, 2 * k + 1)     # joint 1's step of period k, or joint 2's
    free = run_batch("I.full", ff, setup.robot, setup.joints)   # the same run up to the fault
    assert np.array_equal(nb.q_rad[:k + 1], free.q_rad[:k + 1])
