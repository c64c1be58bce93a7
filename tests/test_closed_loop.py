"""The closed loop in-process: plant + one driver step per joint per period (ARCHITECTURE.md).

The fixed-point C step (through cffi) must give the same link errors as the float reference on
the same quantized plant. Bound: both loops see the same encoder counts until a rounding
difference in u moves one motor across a count edge; with PD feedback a torque difference du
moves the link by about du/Kp, and du is a few LSB of the torque format (1/65536 Nm) plus the
propagated difference of the observer and virtual sensor (VS term Kp*dDelta~ with dDelta~ ~1e-4
deg). That gives well under 1e-3 deg; a count flip (0.022 deg of motor angle) lasts a period or
two and is filtered by the plant's inertia. The test asserts the issue's 1e-3 deg target.
"""
import numpy as np
import pytest

from host.loop.closed_loop import MAIN_CONFIGS, run_closed_loop
from host.loop.runs import load_setup
from host.control import fw
from host.bench import fixed_vs_float_deg
from host.study import fixed_vs_float
from tests.exclusive import cpu_heavy

MAX_FIXED_VS_FLOAT_DEG = 1e-3


@pytest.fixture(scope="module")
def float_runs(setup, ff):
    return {c: run_closed_loop(c, ff, setup.robot, setup.joints) for c in MAIN_CONFIGS}


def test_the_closed_loop_starts_at_rest_on_the_reference(float_runs):
    for r in float_runs.values():
        assert np.abs(r.link_error_deg[0]).max() < 1e-9


@pytest.mark.parametrize("config", MAIN_CONFIGS)
def test_the_main_configurations_track_the_trajectory_to_a_fraction_of_a_degree(float_runs, config):
    # Torsion under gravity is about 0.1-0.2 deg (Table II); a loop that tracks at all stays within a
    # few times that, a broken one (sign error, lost FF) is off by degrees.
    assert np.abs(float_runs[config].link_error_deg).max() < 1.0


def test_the_virtual_sensor_follows_the_plant_torsion(float_runs):
    r = float_runs["II.FF+PD+VS"]
    err = r.torsion_est_deg - r.torsion_deg
    amplitude = np.sqrt(np.mean(r.torsion_deg**2, axis=0))
    assert np.all(np.sqrt(np.mean(err**2, axis=0)) < 0.2 * amplitude)


@pytest.mark.parametrize("gain_unit", ["rad", "deg"])
@pytest.mark.parametrize("config", MAIN_CONFIGS)
def test_fixed_point_firmware_matches_the_float_reference_in_the_loop(config, gain_unit):
    # Both readings of Table I: with the gains per deg (57x stiffer) a rounding difference moves
    # a motor across an encoder edge more often, and each such flip is worth Kp * 3.8e-4 rad.
    diff = fixed_vs_float_deg(load_setup(gain_unit=gain_unit), config, fw.FixedJointController)
    assert diff <= MAX_FIXED_VS_FLOAT_DEG, f"max |fixed - float| = {diff:.2e} deg"


# --- beyond Table II: seeded random robots and controllers (issue 12) ----------------------------

@pytest.mark.parametrize("seed", range(6))
def test_fixed_point_matches_float_on_random_parameter_sets_within_the_criterion(seed):
    """Each set (plant model and controller drawn within a factor 2 of Table I/II, both gain
    readings, both main configurations): the C core's arithmetic on the float run's own inputs
    stays within 4 torque LSB and 2e-5 deg of torsion at every step, and the closed loop within
    1e-3 deg until the first encoder count differs (host/study/fixed_vs_float.py states why the
    divergence after it is not an arithmetic error)."""
    with cpu_heavy():       # not beside the HIL fault suite (tests/exclusive.py)
        cs = fixed_vs_float.family([seed], MAIN_CONFIGS)
    assert len(cs) == 4
    assert [v for c in cs for v in c.violations()] == []
    for c in cs:
        if c.first_count_flip is None:           # no flip: the whole run is held to the bound
            assert c.closed_loop_max_deg == c.closed_loop_before_flip_deg <= MAX_FIXED_VS_FLOAT_DEG


def test_a_random_set_is_a_different_robot_the_c_loader_accepts():
    a, b = fixed_vs_float.random_setup(0, "rad"), fixed_vs_float.random_setup(1, "rad")
    assert a.joints != b.joints and a.joints == fixed_vs_float.random_setup(0, "rad").joints   # seeded
    for s in (a, b):
        for j, jp in enumerate(s.joints):
            fw.load_config(jp)                   # raises if the loader refuses it
            assert s.plant.motor.inertia_kgm2[j] == jp.j_kgm2 and s.plant.joint.k1_nm_per_deg[j] == jp.k1_nm_per_deg
