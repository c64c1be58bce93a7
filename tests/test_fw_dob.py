"""The third configuration (issue 11 item 5): mode PD_VS_DOB, the motor-side disturbance observer
(firmware/core/dob.c, host/control/dob.py) and the stiffness w_c it comes with.

Block against a double reference with an LSB and an SNR bound (as tests/test_fw_blocks.py), the
saturation corners exact, the loader's checks of the two new parameters, the closed loop fixed
against float, and the property the configuration exists for: it holds where I.full and
II.FF+PD+VS break down.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from host.canbus.dbc import Mode
from host.control import fw
from host.control.dob import dob_gains, dob_update
from host.control.feedforward import compute_feedforward
from sim_plant.paper_urdf import paper_robot
from host.control.jointfw import JointController, JointInputs
from host.control.params import load_joint_params
from host.errors import ConfigError
from host.paths import CONTROL_TOML
from host.study import fixed_vs_float
from host.loop.batch import run_batch
from host.loop.runs import feedforward_for, load_setup
from host.sweep.spec import GROUPS
from tests.exclusive import cpu_heavy
from tests.test_fw_blocks import max_lsb, observer_inputs, snr_db

P = load_joint_params()[0]
I32_MIN, I32_MAX = -(1 << 31), (1 << 31) - 1


@pytest.fixture(scope="module")
def core():
    ffi, lib = fw.load_library()
    return ffi, lib, fw.load_config(P), fw.quantized_params(P)


# --- the block: (10)-(12) on the tracking error --------------------------------------------------

# Q16 d^: output rounding 0.5 + L_d x the Q24 rounding of p - J dw (100 * 2^-24 = 0.39 LSB) + the
# Q40 rounding of J dw (1e-6 LSB): 0.9 LSB; the reference is fed the core's own d^_{k-1}.
DOB_MAX_LSB = 0.9
DOB_MIN_SNR_DB = 100.0   # d^ ~ 1-30 Nm against <= 0.9 LSB (1.4e-5 Nm): >= 117 dB


def test_disturbance_observer_matches_double_euler(core):
    ffi, lib, cfg, qp = core
    s = ffi.new("jfw_state_t *")
    n = 3000
    t, omega, u_app = observer_inputs(n, 11)
    vel_ref = np.round(2.0 * np.sin(2 * np.pi * 0.7 * t - 0.05) * 2**22).astype(int)    # the ripple is the error
    tff_app = np.round((35 * np.sin(2 * np.pi * 0.3 * t) + 3 * np.sign(np.sin(2 * np.pi * 0.7 * t))) * 2**16).astype(int)
    d = cfg.delay
    p_ref, prev = 0.0, 0.0
    out, ref = [], []
    for k in range(n):
        s.u_hist_q16[d], s.tff_hist_q16[d] = int(u_app[k]), int(tff_app[k])
        got = lib.jfw_dob_update(cfg, s, int(omega[k]), int(vel_ref[k]))
        jw = qp["j"] * (omega[k] - vel_ref[k]) / 2**22
        p_ref = jw if k == 0 else p_ref + qp["ts_s"] * ((u_app[k] - tff_app[k]) / 2**16 - prev)
        r = qp["dob_l"] * (p_ref - jw)
        s.dob_prev_q16 = got
        out.append(got / 2**16)
        ref.append(r)
        prev = got / 2**16
    lsb, snr = max_lsb(ref, out, 16), snr_db(ref, out)
    print(f"dob: {lsb:.3f} LSB(Q16), {snr:.1f} dB")
    assert out[0] == 0.0 and s.dob_active == 1
    assert lsb <= DOB_MAX_LSB and snr >= DOB_MIN_SNR_DB


def test_the_float_reference_follows_the_block_each_on_its_own_state(core):
    """host/control/dob.py (the float step's block) on the quantized parameters and the same
    applied torques and velocities: with the inputs given (open loop) the recursion is a stable
    first-order filter of pole 1 - L_d Ts, so the two stay within the block's bound."""
    ffi, lib, cfg, qp = core
    s = ffi.new("jfw_state_t *")
    q = replace(P, j_kgm2=qp["j"], ts_s=qp["ts_s"], dob_l_per_s=qp["dob_l"], tau_max_nm=qp["tau_max"])
    fs = JointController(q).state
    d = cfg.delay
    out, ref = [], []
    for k in range(2000):
        uq, tq = round(30 * math.sin(k / 20) * 2**16), round((25 * math.sin(k / 20 + 0.1) + 4) * 2**16)
        wq, wrq = round(1.5 * math.sin(k / 30) * 2**22), round(1.5 * math.sin(k / 30 - 0.02) * 2**22)
        s.u_hist_q16[d], s.tff_hist_q16[d] = uq, tq
        fs.u_hist_nm[d], fs.tff_hist_nm[d] = uq / 2**16, tq / 2**16
        got = lib.jfw_dob_update(cfg, s, wq, wrq)
        s.dob_prev_q16 = got
        fs.dob_prev_nm = dob_update(q, fs, wq / 2**22, wrq / 2**22)
        out.append(got / 2**16)
        ref.append(fs.dob_prev_nm)
    lsb, snr = max_lsb(ref, out, 16), snr_db(ref, out)
    print(f"dob float module vs block: {lsb:.3f} LSB(Q16), {snr:.1f} dB")
    assert lsb <= DOB_MAX_LSB and snr >= DOB_MIN_SNR_DB


def test_the_estimate_saturates_at_tau_max_and_extreme_inputs_do_not_overflow(core):
    ffi, lib, cfg, qp = core
    lim = cfg.tau_max_q16
    for sign in (1, -1):
        s = ffi.new("jfw_state_t *")
        assert lib.jfw_dob_update(cfg, s, 0, 0) == 0                 # the first call: d^ = 0
        s.u_hist_q16[cfg.delay], s.tff_hist_q16[cfg.delay] = (I32_MAX, I32_MIN) if sign > 0 else (I32_MIN, I32_MAX)
        for _ in range(5000):                                      # p runs into its clamp
            s.dob_prev_q16 = lib.jfw_dob_update(cfg, s, 0, 0)
        assert s.dob_prev_q16 == sign * lim                        # exactly the limit
        assert abs(s.dob_p_q40) <= 1 << 56
    s = ffi.new("jfw_state_t *")
    lib.jfw_dob_update(cfg, s, I32_MIN, I32_MAX)                   # w - w_r beyond int32: saturated
    s.dob_prev_q16 = lib.jfw_dob_update(cfg, s, I32_MAX, I32_MIN)
    assert -lim <= s.dob_prev_q16 <= lim


# --- the control law of PD_VS_DOB: the gains Kp + J w_c^2, Kd + 2 J w_c --------------------------

def law_max_lsb(kp: float) -> float:
    """Q16: the one rounding of the Q32 sum (0.5) and D~ rounded to rad Q24 (half an LSB, 2^-25 rad)
    times the mode's Kp, which w_c makes 400 Nm/rad larger than Table I's: 0.9 LSB per rad reading."""
    return 0.5 + kp * 2**-25 * 2**16 + 0.01


@given(st.integers(-(1 << 28), 1 << 28), st.integers(-(1 << 28), 1 << 28), st.integers(-(1 << 26), 1 << 26),
       st.integers(-(1 << 26), 1 << 26), st.integers(-(1 << 27), 1 << 27), st.integers(-(1 << 25), 1 << 25),
       st.sampled_from(["rad", "deg"]))
@settings(max_examples=300, deadline=None)
def test_control_law_of_the_third_mode_and_its_saturation(pr, th, vr, om, dl, ff, unit):
    ffi, lib = fw.load_library()
    p = load_joint_params(gain_unit=unit)[0]
    cfg, qp = fw.load_config(p), fw.quantized_params(p)
    kp, kd = dob_gains(p)
    assert abs(qp["kp_dob"] - kp) <= 2**-20 and abs(qp["kd_dob"] - kd) <= 2**-20
    sat = ffi.new("uint8_t *")
    u = lib.jfw_control_law(cfg, int(Mode.PD_VS_DOB), pr, th, vr, om, dl, ff, sat) / 2**16
    r = qp["kp_dob"] * ((pr - th) / 2**24 + math.radians(dl / 2**28)) + qp["kd_dob"] * (vr - om) / 2**22 + ff / 2**16
    lim = qp["tau_max"]
    bound = law_max_lsb(qp["kp_dob"])
    assert abs(u - max(-lim, min(lim, r))) * 2**16 <= bound
    if abs(abs(r) - lim) * 2**16 > bound:
        assert bool(sat[0]) == (abs(r) > lim)


def test_saturation_corners_of_the_third_mode_are_exact(core):
    ffi, lib, cfg, qp = core
    sat = ffi.new("uint8_t *")
    lim, m = cfg.tau_max_q16, int(Mode.PD_VS_DOB)
    assert lib.jfw_control_law(cfg, m, 0, 0, 0, 0, 0, lim, sat) == lim and sat[0] == 0
    assert lib.jfw_control_law(cfg, m, 0, 0, 0, 0, 0, lim + 1, sat) == lim and sat[0] == 1
    assert lib.jfw_control_law(cfg, m, I32_MAX, I32_MIN, I32_MAX, I32_MIN, I32_MAX, I32_MAX, sat) == lim
    assert lib.jfw_control_law(cfg, m, I32_MIN, I32_MAX, I32_MIN, I32_MAX, I32_MIN, I32_MIN, sat) == -lim


# --- the step: the mode's range, no bump at the switch, NaN refused -------------------------------

def test_the_step_accepts_mode_3_and_refuses_4_with_202():
    fx = fw.FixedJointController(P)
    assert fx.step_raw(10, 0, 0, 0, int(Mode.PD_VS_DOB)).status == 2
    with pytest.raises(fw.InputError) as ei:
        fx.step_raw(10, 0, 0, 0, 4)
    assert ei.value.code == 202


def test_switching_the_observer_on_is_bumpless_in_c_and_float():
    fx, fl = fw.FixedJointController(P), JointController(P)
    for k in range(400):
        mode = Mode.PD_VS if k < 200 else Mode.PD_VS_DOB
        inp = JointInputs(enc_count=round(300 * math.sin(k / 50)), pos_ref_rad=0.1 * math.sin(k / 50),
                          vel_ref_rad_s=0.1 / 0.05 * math.cos(k / 50), tau_ff_nm=5.0, mode=mode)
        fx.step(inp)
        fl.step(inp)
        if k == 200:
            assert fx.joint.st.dob_prev_q16 == 0 and fl.state.dob_prev_nm == 0.0
        if k == 201:
            assert fx.joint.st.dob_prev_q16 != 0 and fl.state.dob_prev_nm != 0.0


def test_a_nan_setpoint_never_reaches_the_third_mode():
    fx = fw.FixedJointController(P)
    with pytest.raises(fw.InputError):
        fx.step(JointInputs(10, 0.0, math.nan, 0.0, Mode.PD_VS_DOB))
    assert fx.joint.st.dob_active == 0


# --- the loader: the two new parameters -------------------------------------------------------------

def test_a_stiffness_beyond_the_q20_gains_is_refused_naming_dob_bw():
    with pytest.raises(fw.ParamError) as ei:
        fw.load_config(replace(P, dob_bw_rad_s=46.0))              # J w_c^2 = 2116 > 2047 Nm/rad
    assert ei.value.code == 103 and ei.value.field == "dob_bw_rad_s"
    fw.load_config(replace(P, dob_bw_rad_s=45.0))                  # 2025 + 1.3 fits


def test_an_observer_faster_than_the_sample_rate_is_refused_in_c_and_in_the_toml(tmp_path):
    with pytest.raises(fw.ParamError) as ei:
        fw.load_config(replace(P, dob_l_per_s=1000.5))             # L_d Ts > 1
    assert ei.value.code == 103 and ei.value.field == "dob_l_per_s"
    toml = tmp_path / "control.toml"
    toml.write_text(CONTROL_TOML.read_text().replace("dob_l_per_s = [100.0, 100.0]", "dob_l_per_s = [100.0, 1000.5]"))
    with pytest.raises(ConfigError, match=r"gains.dob_l_per_s\[1\]: 1000.5 is outside the allowed range \[0, 1000\]"):
        load_joint_params(control_toml=toml)


# --- the closed loop: fixed against float ------------------------------------------------------------

@pytest.mark.parametrize("gain_unit", ["rad", "deg"])
def test_fixed_point_matches_float_in_the_closed_loop_until_the_first_count_differs(gain_unit):
    """The criterion of host/study/fixed_vs_float.py for the closed loop: 1e-3 deg until the first
    period whose encoder count differs (the whole run if none). Its open-loop half does not apply
    to this mode: on replayed counts the observer's p integrates the PD torque (v - d^ = PD when
    nothing saturates), so LSB differences of the two PD torques add up without the loop that
    corrects them in closed loop (a controller with integral action); the block bound above is
    the arithmetic's."""
    with cpu_heavy():
        c = fixed_vs_float.compare(load_setup(gain_unit=gain_unit), "III.DOB", -1, gain_unit)
    print(c)
    assert c.closed_loop_before_flip_deg <= fixed_vs_float.CLOSED_LOOP_BEFORE_FLIP_MAX_DEG
    # after a flip the runs are two trajectories of a loop that tracks to a few hundredths of a deg
    assert c.closed_loop_max_deg < 0.05


@pytest.mark.parametrize("seed", [0, 1])
def test_fixed_matches_float_before_the_first_count_flip_on_random_parameter_sets(seed):
    """Beyond Table II (host/study/fixed_vs_float.py's seeded robots and controllers, both gain
    readings): the same closed-loop criterion for the third mode."""
    with cpu_heavy():
        cs = [fixed_vs_float.compare(fixed_vs_float.random_setup(seed, u), "III.DOB", seed, u) for u in ("rad", "deg")]
    for c in cs:
        print(c)
        assert c.closed_loop_before_flip_deg <= fixed_vs_float.CLOSED_LOOP_BEFORE_FLIP_MAX_DEG


# --- what the configuration is for ---------------------------------------------------------------------

@pytest.mark.parametrize("gain_unit", ["rad", "deg"])
@pytest.mark.parametrize("group,err", [("friction", 0.2), ("inertia", -0.2)])
def test_the_third_configuration_holds_where_both_approaches_break_down(gain_unit, group, err):
    """A model 20 % off in friction or inertia (model = Table II x (1 + e) in the drivers and the
    feed-forward, the plant Table II): I.full and II.FF+PD+VS exceed the sweep's 0.5 deg breakdown
    line (REPORT.md of make sweep), III.DOB stays within 2x of its own nominal RMS."""
    setup = load_setup(gain_unit=gain_unit)
    fields = {"friction": GROUPS["friction"], "inertia": ("j_kgm2",)}[group]
    joints = [replace(j, **{f: getattr(j, f) * (1 + err) for f in fields}) for j in setup.joints]
    model_plant = setup.plant
    if group == "inertia":
        model_plant = setup.plant.with_overrides(links={"inertia_kgm2": setup.plant.links.inertia_kgm2 * (1 + err)})
    ff_nominal = feedforward_for(setup)
    ff = compute_feedforward(setup.traj, paper_robot(model_plant), joints, setup.ts_s)
    worst = {c: max(run_batch(c, ff, setup.robot, joints).metrics(3.2)["rms_deg"]) for c in ("I.full", "II.FF+PD+VS", "III.DOB")}
    nominal = max(run_batch("III.DOB", ff_nominal, setup.robot, setup.joints).metrics(3.2)["rms_deg"])
    print(gain_unit, group, err, worst, nominal)
    assert worst["I.full"] > 0.5 and worst["II.FF+PD+VS"] > 0.5
    assert worst["III.DOB"] <= 2.0 * nominal
