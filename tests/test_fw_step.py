"""The whole C step (jfw_step through host.control.fw.FixedJointController) against the float reference
step, and the seam's error handling: parameters, inputs, NaN, faults."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from host.control.jointfw import JointController
from host.control.params import load_joint_params
from host.control.fw import (FixedJointController, InputError, ParamError, RuntimeFault, load_library,
                     params_to_c)
from host.canbus.dbc import Mode
from host.control.jointfw import JointInputs

P = load_joint_params()[0]


def synthetic_sequence(n: int, seed: int):
    """Encoder counts of a motion with velocity reversals and encoder noise, references, feed-forward,
    and the mode switching every 700 steps through FF_ONLY, PD, PD_VS."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * P.ts_s
    theta = 1.2 * np.sin(2 * np.pi * 0.4 * t) + 0.05 * np.sin(2 * np.pi * 3.1 * t)
    counts = np.floor(theta / (2 * np.pi) * P.counts_per_rev).astype(int) + rng.integers(-1, 2, n)
    modes = [Mode((k // 700) % 3) for k in range(n)]
    return [JointInputs(int(counts[k]), float(1.2 * np.sin(2 * np.pi * 0.4 * t[k] + 0.05)),
                        float(1.2 * 2 * np.pi * 0.4 * np.cos(2 * np.pi * 0.4 * t[k])),
                        float(120 * np.sin(2 * np.pi * 0.4 * t[k]) + rng.normal(0, 2)), modes[k])
            for k in range(n)]


# Thresholds of the whole step, fixed vs float (the float with the unquantized parameters):
#  theta: one rounding to Q24 -> 0.5 LSB = 3e-8 rad.
#  omega (the PD's velocity, vel + 2 bw e): the PLL block's 2 LSB(Q22) = 4.8e-7 rad/s.
#  r: the friction (3)-(4) is evaluated on omega_obs_{k-1}, the integrator state (1 LSB); near standstill its slope is
#     gamma/2 (Fc + Fs E) = 2500 Nm s/rad, so omega's 2.4e-7 rad/s become 6e-4 Nm of friction,
#     integrated by the observer with gain L Ts / (1 - (1 - L Ts)) = 1: bound 1e-3 Nm.
#  torsion: r's error through dD/dtau <= 1/(w k1) = 8.3e-3 deg/Nm: 8.3e-6 deg; + VS block 5e-7.
#  u: Kp (theta + D~) + Kd omega errors: Kd 4.8e-7 + Kp 1e-5 deg -> < 1e-5 Nm at Table I
#     rad gains, 1.5e-4 Nm at deg gains (Kp = 74.5 Nm/rad); + 0.5 LSB(Q16) rounding.
STEP_BOUNDS = {"theta_rad": 3.1e-8, "omega_rad_s": 4.9e-7, "tau_obs_nm": 1e-3,
               "torsion_est_deg": 1e-5}
STEP_MIN_SNR_DB = {"theta_rad": 150.0, "omega_rad_s": 120.0, "tau_obs_nm": 80.0,
                   "torsion_est_deg": 80.0, "tau_cmd_nm": 100.0}


@pytest.mark.parametrize("unit,seed", [("rad", 0), ("deg", 1)])
def test_whole_step_tracks_float_reference(unit, seed):
    p = load_joint_params(gain_unit=unit)[0]
    fx, fl = FixedJointController(p), JointController(p)
    seq = synthetic_sequence(4200, seed)
    a = [fx.step(i) for i in seq]
    b = [fl.step(i) for i in seq]
    u_bound = 1e-5 + p.kp_nm_per_rad * (math.radians(1e-5) + 3.1e-8) + p.kd_nms_per_rad * 2.5e-7 + 2**-17
    for name in list(STEP_BOUNDS) + ["tau_cmd_nm"]:
        x = np.array([getattr(o, name) for o in a])
        y = np.array([getattr(o, name) for o in b])
        err = float(np.max(np.abs(x - y)))
        noise = float(np.sum((x - y) ** 2))
        snr = math.inf if noise == 0 else 10 * math.log10(float(np.sum(y ** 2)) / noise)
        print(f"step {unit} {name}: max {err:.3g}, SNR {snr:.1f} dB")
        assert err <= STEP_BOUNDS.get(name, u_bound), name
        assert snr >= STEP_MIN_SNR_DB[name], name
    assert [o.saturated for o in a] == [o.saturated for o in b]


def test_reset_reproduces_the_first_run():
    fx = FixedJointController(P)
    seq = synthetic_sequence(300, 5)
    first = [fx.step(i) for i in seq]
    fx.reset()
    assert [fx.step(i) for i in seq] == first


# --- parameters ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("field,value,code", [
    ("w", 1.5, 101), ("w", 0.0, 101), ("j_kgm2", -1.0, 101), ("tau_max_nm", 1e6, 101),
    ("k3_nm_per_deg3", 2e5, 101), ("eta", 0.0, 101), ("mu", 0.0, 101),
    ("counts_per_rev", 16384.5, 102), ("actuation_delay_periods", 9, 101),
    ("vel_bw_rad_s", 5000.0, 103), ("vel_bw_rad_s", 19000.0, 101), ("l_per_s", 2000.0, 103),
    ("vel_bw_rad_s", 1e-6, 103),               # the PLL gains round to 0: no estimator
    ("eta", 0.1, 103),                         # x_sat = 800^-10 deg underflows the Q28 state (found by fuzzing)
    ("xi", 0.2, 103),
])
def test_rejected_parameter_names_its_field(field, value, code):
    changes = {field: value}
    if field == "xi":
        changes["psi"] = 0.3                 # psi + xi < 1: x_sat > 1 deg, blamed on xi
    if field == "vel_bw_rad_s" and value == 19000.0:
        changes["ts_s"] = 5e-5               # g1, g2 would fit; 2 bw in Q16 would overflow 2^31
    with pytest.raises(ParamError) as ei:
        FixedJointController(replace(P, **changes))
    expected = field
    assert ei.value.code == code and ei.value.field == expected
    assert expected in str(ei.value)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_nan_and_inf_parameters_never_reach_the_core(value):
    for field in ("kp_nm_per_rad", "w", "ts_s"):
        with pytest.raises(ParamError) as ei:
            FixedJointController(replace(P, **{field: value}))
        assert ei.value.field == field


def test_failed_configure_keeps_the_previous_configuration():
    ffi, lib = load_library()
    j = ffi.new("jfw_joint_t *")
    lib.jfw_init(j)
    bad = ffi.new("int32_t *")
    assert lib.jfw_configure(j, params_to_c(ffi, P), bad) == 0
    kp = j.cfg.kp_q20
    assert lib.jfw_configure(j, params_to_c(ffi, replace(P, kp_nm_per_rad=1.0, w=2.0)), bad) == 101
    assert bad[0] == 14 and j.cfg.kp_q20 == kp and j.status == 1


def test_parameter_access_by_index():
    ffi, lib = load_library()
    p = params_to_c(ffi, P)
    v = ffi.new("int64_t *")
    assert lib.jfw_param_set(p, 14, 250000) == 0 and p.w == 250000
    assert lib.jfw_param_get(p, 14, v) == 0 and v[0] == 250000
    n = lib.JFW_N_PARAMS
    assert lib.jfw_param_set(p, n, 0) == 104 and lib.jfw_param_set(p, -1, 0) == 104
    assert lib.jfw_param_name(n) == ffi.NULL and lib.jfw_param_name(-1) == ffi.NULL
    assert ffi.string(lib.jfw_param_name(0)) == b"ts_s"


# --- inputs, faults -------------------------------------------------------------------------------------

@pytest.mark.parametrize("field", ["pos_ref_rad", "vel_ref_rad_s", "tau_ff_nm"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 1e12])
def test_nan_inf_and_unrepresentable_inputs_are_rejected(field, value):
    fx = FixedJointController(P)
    good = JointInputs(10, 0.1, 0.0, 1.0, Mode.PD_VS)
    kw = dict(enc_count=10, pos_ref_rad=0.1, vel_ref_rad_s=0.0, tau_ff_nm=1.0, mode=Mode.PD_VS)
    kw[field] = value
    with pytest.raises(InputError) as ei:
        fx.step(JointInputs(**kw))
    assert ei.value.code == 204
    # nothing reached the core: the next step is the first step of a fresh controller
    assert fx.step(good) == FixedJointController(P).step(good)


def test_bad_mode_and_encoder_range_leave_the_state_untouched():
    fx = FixedJointController(P)
    fx.step(JointInputs(10, 0.1, 0.0, 1.0, Mode.PD_VS))
    snap = bytes(fx.ffi.buffer(fx.joint))
    with pytest.raises(InputError) as ei:
        fx.step_raw(10, 0, 0, 0, 4)          # 3 is PD_VS_DOB (issue 11), the last mode
    assert ei.value.code == 202
    with pytest.raises(InputError) as ei:
        fx.step_raw(fx.joint.cfg.count_max + 1, 0, 0, 0, 1)
    assert ei.value.code == 203
    after = bytearray(fx.ffi.buffer(fx.joint))
    # only last_error (the trailing int32) changed
    off = fx.ffi.offsetof("jfw_joint_t", "last_error")
    assert after[:off] == snap[:off] and fx.joint.last_error == 203


def test_fault_turns_torque_off_until_cleared():
    fx = FixedJointController(P)
    inp = JointInputs(0, 0.0, 0.0, 100.0, Mode.FF_ONLY)
    assert fx.step(inp).tau_cmd_nm == 100.0
    fx.fault(310)
    with pytest.raises(RuntimeFault) as ei:
        fx.step(inp)
    assert ei.value.code == 302 and fx._out.tau_cmd_q16 == 0 and fx.status == 3
    assert fx.joint.last_error == 310          # the cause survives the refused steps
    fx.clear_fault()
    assert fx.status == 1 and fx.step(inp).tau_cmd_nm == 100.0


def test_unconfigured_joint_refuses_to_step():
    ffi, lib = load_library()
    j, i, o = ffi.new("jfw_joint_t *"), ffi.new("jfw_inputs_t *"), ffi.new("jfw_outputs_t *")
    lib.jfw_init(j)
    assert lib.jfw_step(j, i, o) == 301 and o.tau_cmd_q16 == 0
    assert lib.jfw_step(j, ffi.NULL, o) == 201
    assert lib.jfw_reset(j) == 301


def test_missing_library_says_how_to_build_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="make -C firmware"):
        load_library(tmp_path / "nope.so")
