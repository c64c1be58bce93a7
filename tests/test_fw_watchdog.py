"""The watchdog of the input streams in the core (jointfw.h jfw_wd_*): N consecutive control
periods without a valid frame of an armed stream latch the fault 310 + stream at the N-th tick,
not at N - 1; the torque is 0 from then on until jfw_clear_fault, which re-arms."""
from __future__ import annotations

import pytest

from host.control.params import load_joint_params
from host.control.fw import (STREAM_ENCODER, STREAM_SETPOINT, STREAM_SYNC, FixedJointController, ParamError,
                     RuntimeFault, load_library)
from host.canbus.dbc import Mode
from host.control.jointfw import JointInputs

P = load_joint_params()[0]
ALL = (STREAM_SYNC, STREAM_ENCODER, STREAM_SETPOINT)
INP = JointInputs(0, 0.0, 0.0, 50.0, Mode.FF_ONLY)
FAULT = 3


def controller(**timeouts) -> FixedJointController:
    limits = {f"wd_{k}_timeout_periods": v for k, v in timeouts.items()}
    fx = FixedJointController(P, limits=limits)
    fx.wd_arm(0b111)
    return fx


def period(fx, fed=ALL) -> int:
    """One control period: the frames of `fed` arrive, then the watchdog tick; the tick's code."""
    for s in fed:
        fx.wd_feed(s)
    return fx.wd_tick()


def test_defaults_are_1000_periods_for_sync_and_10_for_the_input_streams():
    # issue 9: SYNC in wall time survives a 0.2 s host stall; ENCODER/SETPOINT are the lockstep
    # defaults (counted per SYNC; a paced node's factory block raises them: test_fw_node)
    fx = FixedJointController(P)
    assert list(fx.joint.cfg.wd_timeout_periods) == [1000, 10, 10]
    assert fx.joint.wd_armed_mask == 0          # configure disarms; the port arms on start


@pytest.mark.parametrize("stream", ALL)
@pytest.mark.parametrize("n", [1, 2, 5, 37])
def test_timeout_exactly_at_n_periods_not_at_n_minus_1(stream, n):
    fx = controller(sync=n + 100, encoder=n + 100, setpoint=n + 100)
    fx.joint.cfg.wd_timeout_periods[stream] = n           # only this stream at n
    others = tuple(s for s in ALL if s != stream)
    for _ in range(3):
        assert period(fx) == 0
    for k in range(1, n):
        assert period(fx, others) == 0, f"tripped after {k} < {n} silent periods"
        assert fx.status != FAULT and fx.step(INP).tau_cmd_nm == 50.0
    assert period(fx, others) == 310 + stream
    assert fx.status == FAULT and fx.joint.last_error == 310 + stream
    with pytest.raises(RuntimeFault) as ei:
        fx.step(INP)
    assert ei.value.code == 302 and fx._out.tau_cmd_q16 == 0


def test_a_frame_restarts_the_count():
    fx = controller(encoder=5)
    for _ in range(10):
        for _ in range(4):
            assert period(fx, (STREAM_SYNC, STREAM_SETPOINT)) == 0
        assert period(fx) == 0                            # the encoder frame arrives in time
    assert fx.status != FAULT


def test_fed_streams_never_trip():
    fx = controller(sync=1, encoder=1, setpoint=1)
    for _ in range(20000):                                # past the uint16 range of the counts
        assert period(fx) == 0
    assert list(fx.joint.wd_missed_periods) == [0, 0, 0]


def test_disarmed_streams_never_trip():
    fx = controller(sync=2)
    fx.wd_arm((1 << STREAM_ENCODER) | (1 << STREAM_SETPOINT))   # paced mode: no SYNC
    for _ in range(100):
        assert period(fx, (STREAM_ENCODER, STREAM_SETPOINT)) == 0
    assert fx.joint.wd_missed_periods[STREAM_SYNC] == 0


def test_fault_latches_and_later_ticks_report_nothing():
    fx = controller(sync=3, encoder=3, setpoint=3)
    for _ in range(2):
        assert period(fx, ()) == 0
    assert period(fx, ()) == 310                          # all silent: the lowest stream's code
    for _ in range(50):
        assert period(fx) == 0                            # frames again: still in fault
        with pytest.raises(RuntimeFault):
            fx.step(INP)
        assert fx._out.tau_cmd_q16 == 0
    assert fx.status == FAULT and fx.joint.last_error in (302, 310)


def test_clear_fault_re_arms():
    fx = controller(encoder=4)
    for _ in range(4):
        code = period(fx, (STREAM_SYNC, STREAM_SETPOINT))
    assert code == 311 and fx.status == FAULT
    fx.clear_fault()
    assert fx.status == 1 and list(fx.joint.wd_missed_periods) == [0, 0, 0]
    assert fx.joint.wd_armed_mask == 0b111
    # fed: runs normally
    for _ in range(10):
        assert period(fx) == 0
        assert fx.step(INP).tau_cmd_nm == 50.0
    # silent again: trips again after exactly 4 periods
    for _ in range(3):
        assert period(fx, (STREAM_SYNC, STREAM_SETPOINT)) == 0
    assert period(fx, (STREAM_SYNC, STREAM_SETPOINT)) == 311


def test_reset_restarts_the_counts():
    fx = controller(encoder=4)
    for _ in range(3):
        assert period(fx, (STREAM_SYNC, STREAM_SETPOINT)) == 0
    fx.reset()
    for _ in range(3):
        assert period(fx, (STREAM_SYNC, STREAM_SETPOINT)) == 0
    assert period(fx, (STREAM_SYNC, STREAM_SETPOINT)) == 311


@pytest.mark.parametrize("field", ["wd_sync_timeout_periods", "wd_encoder_timeout_periods",
                                   "wd_setpoint_timeout_periods"])
@pytest.mark.parametrize("value,code", [(0, 101), (-1, 101), (10001, 101), (2.5, 102)])
def test_bad_timeouts_are_rejected_naming_the_field(field, value, code):
    with pytest.raises(ParamError) as ei:
        FixedJointController(P, limits={field: value})
    assert ei.value.code == code and ei.value.field == field
    assert field in str(ei.value)


def test_arm_feed_tick_errors():
    ffi, lib = load_library()
    j = ffi.new("jfw_joint_t *")
    lib.jfw_init(j)
    assert lib.jfw_wd_arm(j, 7) == 301                    # not configured
    assert lib.jfw_wd_tick(j) == 0
    assert lib.jfw_wd_tick(ffi.NULL) == 201 and lib.jfw_wd_feed(ffi.NULL, 0) == 201
    fx = FixedJointController(P)
    assert lib.jfw_wd_arm(fx.joint, 8) == 204
    assert lib.jfw_wd_feed(fx.joint, 3) == 204
    assert lib.jfw_wd_feed(fx.joint, 0xFFFFFFFF) == 204
