"""Velocity and position limits of the core (jfw_params_t fields 21-23): theta_k outside
[theta_min_rad, theta_max_rad] latches JFW_E_LIMIT_POSITION (330), |omega_k| > vel_max_rad_s
latches JFW_E_LIMIT_VELOCITY (331); both inclusive, torque 0 from the faulting step on.
References outside the limits are input errors (204), not faults."""
from __future__ import annotations

import numpy as np
import pytest

from host.control.params import load_joint_params
from host.control.fw import (FixedJointController, InputError, ParamError, RuntimeFault, limit_defaults,
                     load_library)
from host.canbus.dbc import Mode
from host.control.jointfw import JointInputs
from host.control.fw import PARAM_FIELDS, to_micro
from host.loop.closed_loop import run_closed_loop
from host.loop.runs import feedforward_for, load_setup

P = load_joint_params()[0]
FAULT = 3


def theta_q24(fx, count: int) -> int:
    """The step's decoded angle of `count` (step 1: Q40 -> Q24, rounded)."""
    q40 = int(fx.lib.jfw_enc_theta_q40(ffi_cfg(fx), count))
    return (q40 + (1 << 15)) >> 16


def ffi_cfg(fx):
    return fx.ffi.addressof(fx.joint, "cfg")


def test_defaults():
    d = limit_defaults()
    assert d["vel_max_rad_s"] == 20.0 and d["theta_min_rad"] == -6.3 and d["theta_max_rad"] == 6.3
    c = FixedJointController(P).joint.cfg
    assert c.omega_max_q22 == 20 << 22 and c.theta_max_q24 == round(6.3 * 2**24) == -c.theta_min_q24


@pytest.mark.parametrize("side", [+1, -1])
def test_position_limit_exact_threshold(side):
    lim = 1.0
    limits = {"theta_max_rad": lim, "theta_min_rad": -lim}
    fx = FixedJointController(P, limits=limits)
    bound = fx.joint.cfg.theta_max_q24 if side > 0 else fx.joint.cfg.theta_min_q24
    # the last count inside the window (theta_q24 == bound is inside)
    c = int(lim / (2 * np.pi) * P.counts_per_rev) * side
    while side * theta_q24(fx, c + side) <= side * bound:
        c += side
    while side * theta_q24(fx, c) > side * bound:
        c -= side
    assert side * theta_q24(fx, c) <= side * bound < side * theta_q24(fx, c + side)
    out = fx.step(JointInputs(c, 0.0, 0.0, 30.0, Mode.FF_ONLY))
    assert out.tau_cmd_nm == 30.0 and fx.status != FAULT
    fx2 = FixedJointController(P, limits=limits)
    with pytest.raises(RuntimeFault) as ei:
        fx2.step(JointInputs(c + side, 0.0, 0.0, 30.0, Mode.FF_ONLY))
    assert ei.value.code == 330 and fx2._out.tau_cmd_q16 == 0 and fx2.status == FAULT
    assert fx2._out.theta_q24 == theta_q24(fx2, c + side)     # the offending angle is reported
    assert fx2.joint.last_error == 330


def test_position_bound_itself_is_inside():
    # a window edge exactly on a decoded angle: count 4096 of 16384 is pi/2 exactly in Q24?
    fx = FixedJointController(P)
    t = theta_q24(fx, 4096)
    fx.joint.cfg.theta_max_q24 = t
    fx.step(JointInputs(4096, 0.0, 0.0, 1.0, Mode.FF_ONLY))
    fx.joint.cfg.theta_max_q24 = t - 1
    with pytest.raises(RuntimeFault) as ei:
        fx.step(JointInputs(4096, 0.0, 0.0, 1.0, Mode.FF_ONLY))
    assert ei.value.code == 330


def ramp_counts(n: int, speed_rad_s: float) -> list[int]:
    return [int(np.floor(speed_rad_s * k * P.ts_s / (2 * np.pi) * P.counts_per_rev)) for k in range(n)]


def test_velocity_limit_exact_threshold():
    counts = ramp_counts(400, 8.0)
    free = FixedJointController(P)
    omegas = [free.step_raw(c, 0, 0, 0, 0).omega_q22 for c in counts]
    k_peak = int(np.argmax(omegas))
    peak = omegas[k_peak]
    assert peak > 7 << 22                                     # the PLL has converged to ~8 rad/s
    # limit == the peak: inclusive, never trips
    fx = FixedJointController(P)
    fx.joint.cfg.omega_max_q22 = peak
    for c in counts:
        fx.step_raw(c, 0, 0, 0, 0)
    # one LSB below: trips exactly at the peak's step (or the first step above it)
    fx = FixedJointController(P)
    fx.joint.cfg.omega_max_q22 = peak - 1
    k_first = next(k for k, w in enumerate(omegas) if w > peak - 1)
    for k, c in enumerate(counts):
        if k < k_first:
            assert fx.step_raw(c, 0, 0, int(20 * 65536), 0).tau_cmd_q16 == 20 * 65536
        else:
            with pytest.raises(RuntimeFault) as ei:
                fx.step_raw(c, 0, 0, int(20 * 65536), 0)
            assert ei.value.code == 331 and fx._out.tau_cmd_q16 == 0
            assert fx._out.omega_q22 == omegas[k]
            break
    assert fx.status == FAULT and fx.joint.last_error == 331


@pytest.mark.parametrize("direction", [+1, -1])
def test_velocity_limit_from_the_parameter_block(direction):
    fx = FixedJointController(P, limits={"vel_max_rad_s": 5.0})
    with pytest.raises(RuntimeFault) as ei:
        for c in ramp_counts(400, 8.0 * direction):
            fx.step_raw(c, 0, 0, 0, 1)
    assert ei.value.code == 331
    assert abs(fx._out.omega_q22) > fx.joint.cfg.omega_max_q22 == 5 << 22


def test_torque_is_zero_after_a_limit_fault_until_cleared():
    fx = FixedJointController(P, limits={"theta_max_rad": 0.5})
    inp = JointInputs(0, 0.0, 0.0, 100.0, Mode.FF_ONLY)
    assert fx.step(inp).tau_cmd_nm == 100.0
    far = JointInputs(int(0.6 / (2 * np.pi) * P.counts_per_rev), 0.0, 0.0, 100.0, Mode.FF_ONLY)
    with pytest.raises(RuntimeFault) as ei:
        fx.step(far)
    assert ei.value.code == 330 and fx._out.tau_cmd_q16 == 0
    for i in (inp, far, inp):                  # back inside: still off, latched
        with pytest.raises(RuntimeFault) as ei:
            fx.step(i)
        assert ei.value.code == 302 and fx._out.tau_cmd_q16 == 0
    fx.clear_fault()
    assert fx.step(inp).tau_cmd_nm == 100.0


@pytest.mark.parametrize("kw", [dict(pos_ref_rad=6.3 + 2**-23), dict(pos_ref_rad=-6.3 - 2**-23),
                                dict(vel_ref_rad_s=20.0 + 2**-21), dict(vel_ref_rad_s=-20.0 - 2**-21)])
def test_references_outside_the_limits_are_input_errors(kw):
    fx = FixedJointController(P)
    good = JointInputs(10, 0.1, 0.0, 1.0, Mode.PD)
    base = dict(enc_count=10, pos_ref_rad=0.1, vel_ref_rad_s=0.0, tau_ff_nm=1.0, mode=Mode.PD)
    with pytest.raises(InputError) as ei:
        fx.step(JointInputs(**{**base, **kw}))
    assert ei.value.code == 204 and fx.status != FAULT
    assert fx.step(good) == FixedJointController(P).step(good)   # nothing reached the state


@pytest.mark.parametrize("sign", [+1, -1])
def test_references_on_the_limits_are_accepted(sign):
    """Inclusive limits: a reference on them is stepped (PD pulls towards it), not refused."""
    fx = FixedJointController(P)
    out = fx.step(JointInputs(0, sign * 6.3, sign * 20.0, 0.0, Mode.PD))
    assert fx.status != FAULT
    assert np.sign(out.tau_cmd_nm) == sign and abs(out.tau_cmd_nm) > 1.0


@pytest.mark.parametrize("limits,code,field", [
    ({"vel_max_rad_s": 0.0}, 101, "vel_max_rad_s"),
    ({"vel_max_rad_s": 501.0}, 101, "vel_max_rad_s"),
    ({"theta_max_rad": 128.0}, 101, "theta_max_rad"),
    ({"theta_min_rad": -128.0}, 101, "theta_min_rad"),
    ({"theta_min_rad": 1.0, "theta_max_rad": 1.0}, 103, "theta_max_rad"),
    ({"theta_min_rad": 2.0, "theta_max_rad": 1.0}, 103, "theta_max_rad"),
    ({"no_such_limit": 1.0}, 104, "no_such_limit"),
])
def test_bad_limits_are_rejected_naming_the_field(limits, code, field):
    with pytest.raises(ParamError) as ei:
        FixedJointController(P, limits=limits)
    assert ei.value.code == code and ei.value.field == field


def test_a_block_without_the_limit_fields_is_rejected_not_run_unlimited():
    ffi, lib = load_library()
    p = ffi.new("jfw_params_t *")               # zeroed: limits 0, as a port that forgot them
    for name in PARAM_FIELDS:
        setattr(p, name, to_micro(getattr(P, name), name))
    j, bad = ffi.new("jfw_joint_t *"), ffi.new("int32_t *")
    lib.jfw_init(j)
    assert lib.jfw_configure(j, p, bad) == 101 and bad[0] == 21
    lib.jfw_params_defaults(p)
    assert lib.jfw_configure(j, p, bad) == 0
    v = ffi.new("int64_t *")
    assert not lib.jfw_param_default(0, v) and not lib.jfw_param_default(lib.JFW_N_PARAMS, v)
    assert lib.jfw_param_default(26, v) and v[0] == 10_000_000          # lockstep; paced: jfw_node.h
    assert lib.jfw_param_default(24, v) and v[0] == 1000_000_000
    assert lib.jfw_param_default(27, v) and v[0] == 1_000_000          # e2e_policy AVAILABILITY


@pytest.mark.parametrize("config", ["I.FF", "I.FF+PD", "I.full", "II.FF", "II.FF+PD", "II.FF+PD+VS"])
def test_fig6_trajectory_never_trips_the_default_limits(config):
    setup = load_setup()
    r = run_closed_loop(config, feedforward_for(setup), setup.robot, setup.joints,
                        controller_factory=FixedJointController)      # a fault would raise
    d = limit_defaults()
    assert np.abs(r.theta_rad).max() < d["theta_max_rad"] / 2
    omega = np.diff(r.theta_rad, axis=0) / setup.joints[0].ts_s
    assert np.abs(omega).max() < d["vel_max_rad_s"] / 2
