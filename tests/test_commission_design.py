"""The commissioning's gain design (host/commission/design.py), as a specification:

- the gains follow the stated rules from the model alone: a double pole at -w_n on the motor
  inertia (Kp = J w_n^2, Kd = 2 J w_n), w_n the smallest of the joint mode over its margin, the
  dead time's bound and the firmware's gain range, and the design names the bound that set it;
- the link inertia each motor sees is eq. (1)'s mass-matrix diagonal at its largest;
- the observers' bandwidths come from the sample period;
- III.DOB puts the loop's stiffness in the observer's w_c (Kp = Kd = 0), the other approaches run
  without it; every designed block loads in the fixed-point core.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from host.commission import design as D
from host.control import fw
from host.control.feedforward import compute_feedforward
from host.control.params import FW_GAIN_MAX
from host.loop.runs import load_setup

SETUP = load_setup()


def test_a_soft_joint_is_bounded_by_its_mode():
    d = D.design_joint(0, j_kgm2=0.2, k1_nm_per_deg=2.0, link_inertia_kgm2=1.0, ts_s=1e-3, delay_periods=1)
    k = 2.0 * 180.0 / math.pi
    assert d.mode_rad_s == pytest.approx(math.sqrt(k * (1 / 0.2 + 1 / 1.0)))
    assert d.bound == "the joint mode"
    assert d.wn_rad_s == pytest.approx(d.mode_rad_s / D.RESONANCE_MARGIN)
    assert d.kp_nm_per_rad == pytest.approx(0.2 * d.wn_rad_s ** 2, abs=1e-6)
    assert d.kd_nms_per_rad == pytest.approx(2 * 0.2 * d.wn_rad_s, abs=1e-6)


def test_a_long_delay_bounds_the_loop_by_its_dead_time():
    d = D.design_joint(0, j_kgm2=0.05, k1_nm_per_deg=300.0, link_inertia_kgm2=1.0, ts_s=1e-3, delay_periods=30)
    assert d.dead_time_s == pytest.approx(30.5e-3 + 1 / 200.0)
    assert d.bound == "the dead time"
    assert d.wn_rad_s == pytest.approx(D.DELAY_PHASE_RAD / d.dead_time_s)


def test_a_stiff_joint_is_bounded_by_the_firmware_range_and_stays_inside_it():
    d = D.design_joint(0, j_kgm2=1.0, k1_nm_per_deg=3000.0, link_inertia_kgm2=1.0, ts_s=1e-3, delay_periods=0)
    assert d.bound == "the firmware's gain range"
    assert d.kp_nm_per_rad <= FW_GAIN_MAX
    assert d.kp_nm_per_rad == pytest.approx(FW_GAIN_MAX, abs=1e-5)


def test_the_observers_follow_the_sample_period():
    for ts in (5e-4, 1e-3, 2e-3):
        d = D.design_joint(0, 1.0, 300.0, 1.0, ts, 1)
        assert d.vel_bw_rad_s == pytest.approx(D.PLL_BW_TS / ts)
        assert d.observer_l_per_s == pytest.approx(D.OBSERVER_L_TS / ts)
        assert d.dob_l_per_s == pytest.approx(D.DOB_L_TS / ts)


def test_the_link_inertia_seen_is_the_mass_matrix_diagonal_at_its_largest():
    # the paper's arm (m = 10 kg, l = 0.5 m, c = l/2, I = 0.5 kg m^2, equal masses): M11 is largest
    # with the elbow straight, I1 + I2 + m c^2 + m (l^2 + c^2 + 2 l c) = 7.25 kg m^2; M22 = I + m c^2
    q = np.array([[0.0, 0.0], [0.3, 1.0], [-1.0, 2.0]])
    il = D.link_inertia_max(SETUP.robot, q)
    assert il[0] == pytest.approx(7.25, rel=1e-9)
    assert il[1] == pytest.approx(1.125, rel=1e-9)


@pytest.mark.parametrize("approach", D.APPROACHES)
def test_every_designed_block_loads_in_the_core(approach):
    ff = compute_feedforward(SETUP.traj, SETUP.robot, SETUP.joints, SETUP.ts_s)
    designs = D.design(SETUP.robot, SETUP.joints, ff.q_r)
    joints = D.designed_joints(SETUP.joints, designs, approach)
    for jp, d in zip(joints, designs):
        fw.load_config(jp)
        if approach == "III.DOB":
            assert (jp.kp_nm_per_rad, jp.kd_nms_per_rad) == (0.0, 0.0)
            assert jp.dob_bw_rad_s == pytest.approx(d.wn_rad_s / D.DOB_WN_DIVISOR, abs=1e-6)
        else:
            assert jp.dob_bw_rad_s == 0.0
            assert jp.kp_nm_per_rad == d.kp_nm_per_rad


def test_an_unknown_approach_is_refused_by_name():
    with pytest.raises(ValueError, match="I.full"):
        D.designed_joints(SETUP.joints, [], "IV")
