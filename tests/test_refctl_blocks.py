"""Float reference controller (host/control/): blocks and step behaviour."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from host.canbus.dbc import Mode
from host.control.hysteresis import alpha_inv_deg, alpha_nm, inverse_series, InverseHysteresis
from host.control.friction import friction_nm
from host.control.jointfw import JointController, JointInputs, JointState, step
from host.control.params import load_joint_params
from dataclasses import replace
from scipy.signal import lsim

P = load_joint_params()[0]


# --- independent forward Bouc-Wen model (eqs. 14-16), RK4 in the torsion domain ----------------

def forward_x(path_deg: np.ndarray, psi: float, xi: float, eta: float, sub: int = 32) -> np.ndarray:
    def dxdd(x, d):
        s = np.sign(d * x)
        return 1.0 - (psi * s + xi) * abs(x) ** eta
    xs = np.empty_like(path_deg)
    x = 0.0
    xs[0] = x
    for k in range(1, len(path_deg)):
        dd = path_deg[k] - path_deg[k - 1]
        h = dd / sub
        d = np.sign(dd)
        for _ in range(sub):
            a = dxdd(x, d); b = dxdd(x + 0.5 * h * a, d); c = dxdd(x + 0.5 * h * b, d); e = dxdd(x + h * c, d)
            x += h * (a + 2 * b + 2 * c + e) / 6.0
        xs[k] = x
    return xs


def smooth_path(rng: np.random.Generator, n: int, amp_deg: float) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)
    path = np.zeros(n)
    for f in range(1, 6):
        path += rng.normal() / f * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    path -= path[0]
    return amp_deg * path / max(np.max(np.abs(path)), 1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_inverse_hysteresis_recovers_torsion_of_forward_model(seed):
    """Round trip: tau from the forward model -> InverseHysteresis -> D~ == D within 0.5 max|dD|.

    The sensor integrates eq. (16) with one linearly implicit Euler step per sample (the factor
    g on x_{k-1}), the forward model with RK4: their x differ by O(max|dD|) (measured <= 0.19
    max|dD| over these seeds); 0.5 max|dD| + 1e-9 deg leaves margin and catches any instability
    (the explicit-in-x scheme fails this by 100x: its error grows to ~x_sat).
    """
    rng = np.random.default_rng(seed)
    path = smooth_path(rng, 3000, amp_deg=rng.uniform(0.005, 0.3))
    x = forward_x(path, P.psi, P.xi, P.eta)
    tau = P.w * alpha_nm(path, P.k1_nm_per_deg, P.k3_nm_per_deg3) + (1 - P.w) * alpha_nm(
        x, P.k1_nm_per_deg, P.k3_nm_per_deg3)
    vs = InverseHysteresis.from_params(P)
    est = np.array([vs.step(float(t)) for t in tau])
    bound = 0.5 * np.max(np.abs(np.diff(path))) + 1e-9
    err = np.max(np.abs(est - path))
    print(f"observer residual error {err:.3f} Nm, bound {bound:.3f} Nm")
    assert err <= bound, (err, bound)
    assert abs(vs.x_deg - x[-1]) <= bound


def test_hysteresis_state_never_leaves_x_sat():
    """Monotone loading drives x to the bound x_sat = (psi+xi)^(-1/eta) and not beyond."""
    vs = InverseHysteresis.from_params(P)
    for tau in np.linspace(0, 800, 2000):
        vs.step(float(tau))
        assert abs(vs.x_deg) <= P.x_sat_deg
    assert vs.x_deg == pytest.approx(P.x_sat_deg, rel=1e-3)


@given(st.floats(-1e5, 1e5, allow_nan=False))
def test_alpha_inverse_is_the_real_root(y):
    d = alpha_inv_deg(y, P.k1_nm_per_deg, P.k3_nm_per_deg3)
    assert abs(alpha_nm(d, P.k1_nm_per_deg, P.k3_nm_per_deg3) - y) <= 1e-12 * max(1.0, abs(y))


def test_slope_matches_finite_difference_on_the_loading_branch():
    """slope_deg_per_nm() == dD/dtau of the forward model on the same branch."""
    path = np.linspace(0.0, 0.05, 20001)
    x = forward_x(path, P.psi, P.xi, P.eta, sub=4)
    tau = P.w * alpha_nm(path, P.k1_nm_per_deg, P.k3_nm_per_deg3) + (1 - P.w) * alpha_nm(
        x, P.k1_nm_per_deg, P.k3_nm_per_deg3)
    k = 10000
    vs = InverseHysteresis.from_params(P)
    vs.x_deg, vs.delta_deg, vs.direction = float(x[k]), float(path[k]), 1.0
    fd = (path[k + 1] - path[k - 1]) / (tau[k + 1] - tau[k - 1])
    assert vs.slope_deg_per_nm() == pytest.approx(fd, rel=1e-4)


def test_friction_zero_velocity_and_odd_symmetry():
    assert friction_nm(P, 0.0) == 0.0
    for w in (1e-6, 0.01, 0.5, 3.0, 20.0):
        assert friction_nm(P, -w) == -friction_nm(P, w)
    # eq. (3) with mu = -2, V = 2: Fc + Fs exp(-4/w^2) + B w once the sigmoid is saturated
    w = 2.0
    assert friction_nm(P, w) == pytest.approx(P.fc_nm + P.fs_nm * math.exp(-4.0 / w**2) + P.b_nms_per_rad * w,
                                              rel=1e-12)


# --- observer residual vs the analytic first-order lag ----------------------------------------------

def test_observer_residual_is_first_order_lag_of_joint_torque():
    """Synthetic motor J dd(theta) = u - f(dtheta) - tau_known; r tracks L/(s+L) tau_known.

    A 2^24-count encoder keeps quantization out of this test (it checks the observer, not the
    encoder). The observer sees the PLL velocity, which is the true one through bw^2/(s+bw)^2:
    it lags by 2 a / bw. Linearised, r = L/(s+L) [tau + J d/dt(w - w^) + f(w) - f(w^)], so the
    stated bound is 1.5 (J 2/bw max|jerk| + max|f'| 2/bw max|acc|) + 0.02 Nm (the Euler observer's
    phase error at these frequencies, L Ts / 2 of a sample, ~0.015 Nm): about 3 Nm here, against
    the 20 Nm excitation. A wrong sign, gain or lag in (10)-(12) breaks it by tens of Nm.
    """
    p = replace(P, counts_per_rev=1 << 24, actuation_delay_periods=1)
    ts, n, sub = p.ts_s, 3000, 20
    t = np.arange(n) * ts
    tau_known = lambda tt: 15.0 * np.sin(2 * np.pi * 1.0 * tt) + 5.0 * np.sin(2 * np.pi * 3.3 * tt)
    u_cmd = 30.0 + 10.0 * np.sin(2 * np.pi * 0.7 * t)   # keeps dtheta > 0: away from the sigmoid
    ctl = JointController(p)
    th, om = 0.0, 3.0
    hist = [0.0] * (p.actuation_delay_periods)
    r = np.empty(n)
    om_true = np.empty(n)
    h = ts / sub
    for k in range(n):
        c = math.floor(th / (2 * math.pi) * p.counts_per_rev)
        out = ctl.step(JointInputs(c, 0.0, 0.0, float(u_cmd[k]), Mode.FF_ONLY))
        r[k] = out.tau_obs_nm
        om_true[k] = om
        hist.append(out.tau_cmd_nm)
        u_app = hist.pop(0)
        for i in range(sub):   # RK4 of the motor over [t_k, t_k+1]
            tt = t[k] + i * h
            acc = lambda tq, w: (u_app - friction_nm(p, w) - tau_known(tq)) / p.j_kgm2
            k1w = acc(tt, om); k1t = om
            k2w = acc(tt + h / 2, om + h / 2 * k1w); k2t = om + h / 2 * k1w
            k3w = acc(tt + h / 2, om + h / 2 * k2w); k3t = om + h / 2 * k2w
            k4w = acc(tt + h, om + h * k3w); k4t = om + h * k3w
            th += h / 6 * (k1t + 2 * k2t + 2 * k3t + k4t)
            om += h / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
        assert om > 0.2
    tf = np.linspace(0, t[-1], 20 * n)
    _, r_ref, _ = lsim(([p.l_per_s], [1.0, p.l_per_s]), tau_known(tf), tf)
    r_ref = np.interp(t, tf, r_ref)
    settle = t > 0.3   # PLL start (vel = 0 at k = 0) and the observer's own transient
    err = np.max(np.abs(r[settle] - r_ref[settle]))
    acc = np.gradient(om_true, ts)
    jerk = np.gradient(acc, ts)
    fprime = max(abs(friction_nm(p, w + 1e-4) - friction_nm(p, w - 1e-4)) / 2e-4 for w in om_true[settle])
    lag = 2.0 / p.vel_bw_rad_s
    bound = 1.5 * (p.j_kgm2 * lag * np.max(np.abs(jerk[settle])) + fprime * lag * np.max(np.abs(acc[settle]))) + 0.02
    assert bound < 5.0    # the excitation keeps the bound meaningful
    print(f"observer residual error {err:.3f} Nm, bound {bound:.3f} Nm")
    assert err <= bound, (err, bound)


# --- control law, saturation, modes ------------------------------------------------------------------

def _fresh_state_step(mode, pos_ref=0.0, vel_ref=0.0, tau_ff=0.0, count=0):
    st_ = JointState.initial(P)
    return step(P, st_, JointInputs(count, pos_ref, vel_ref, tau_ff, mode))


def test_ff_only_passes_feedforward_and_pd_adds_feedback():
    assert _fresh_state_step(Mode.FF_ONLY, pos_ref=1.0, tau_ff=7.0).tau_cmd_nm == 7.0
    out = _fresh_state_step(Mode.PD, pos_ref=1.0, vel_ref=2.0, tau_ff=7.0)
    assert out.tau_cmd_nm == pytest.approx(P.kp_nm_per_rad * 1.0 + P.kd_nms_per_rad * 2.0 + 7.0)
    # on the first step r = 0, D~ = 0: PD_VS == PD
    assert _fresh_state_step(Mode.PD_VS, pos_ref=1.0, vel_ref=2.0, tau_ff=7.0).tau_cmd_nm == out.tau_cmd_nm


def test_pd_vs_adds_kp_times_predicted_torsion():
    ctl_pd, ctl_vs = JointController(P), JointController(P)
    for k in range(50):
        inp = JointInputs(k * 3, 0.5, 0.0, 50.0, Mode.PD)
        ctl_pd.step(inp)
        b = ctl_vs.step(JointInputs(k * 3, 0.5, 0.0, 50.0, Mode.PD_VS))
    assert b.torsion_est_deg != 0.0
    # the states diverge once the commands differ, so compare the law on b's own signals
    e = 0.5 - b.theta_rad
    assert b.tau_cmd_nm == pytest.approx(P.kp_nm_per_rad * (e + math.radians(b.torsion_est_deg))
                                         + P.kd_nms_per_rad * (0.0 - b.omega_rad_s) + 50.0, rel=1e-12)


@pytest.mark.parametrize("mode", list(Mode))
def test_saturation_clips_and_flags(mode):
    for ff in (1e4, -1e4):
        out = _fresh_state_step(mode, tau_ff=ff)
        assert out.tau_cmd_nm == math.copysign(P.tau_max_nm, ff) and out.saturated
    assert not _fresh_state_step(mode, tau_ff=P.tau_max_nm).saturated


def test_observer_integrates_the_delayed_applied_torque():
    """With d = 1 the command of step k enters p~ at step k+2 (applied during [t_k+1, t_k+2])."""
    ctl = JointController(P)
    ctl.step(JointInputs(0, 0.0, 0.0, 100.0, Mode.FF_ONLY))
    o1 = ctl.step(JointInputs(0, 0.0, 0.0, 0.0, Mode.FF_ONLY))
    o2 = ctl.step(JointInputs(0, 0.0, 0.0, 0.0, Mode.FF_ONLY))
    assert o1.tau_obs_nm == 0.0
    assert o2.tau_obs_nm == pytest.approx(P.l_per_s * P.ts_s * 100.0)


def test_reset_restores_initial_behaviour():
    ctl = JointController(P)
    first = ctl.step(JointInputs(5, 0.1, 0.0, 3.0, Mode.PD_VS))
    for k in range(20):
        ctl.step(JointInputs(5 + k, 0.1, 0.0, 30.0, Mode.PD_VS))
    ctl.reset()
    assert ctl.step(JointInputs(5, 0.1, 0.0, 3.0, Mode.PD_VS)) == first


def test_gain_unit_deg_scales_printed_gains():
    rad, deg = load_joint_params(gain_unit="rad")[0], load_joint_params(gain_unit="deg")[0]
    assert deg.kp_nm_per_rad == pytest.approx(rad.kp_nm_per_rad * 180 / math.pi)
    assert deg.kd_nms_per_rad == pytest.approx(rad.kd_nms_per_rad * 180 / math.pi)
    with pytest.raises(ValueError):
        load_joint_params(gain_unit="grad")


def test_the_compiled_inverse_hysteresis_series_is_the_reference_bit_for_bit(setup, ff):
    """inverse_series (the feed-forward's fast path) against InverseHysteresis.step and
    slope_deg_per_nm, sample by sample along Control I's joint torque reference."""
    for j, jp in enumerate(setup.joints):
        tau = np.ascontiguousarray(ff.tau_r_nm[:, j])
        tors, slope = np.empty_like(tau), np.empty_like(tau)
        inverse_series(jp.k1_nm_per_deg, jp.k3_nm_per_deg3, jp.w, jp.psi, jp.xi, jp.eta, tau, tors, slope)
        ref = InverseHysteresis.from_params(jp)
        want = [(ref.step(float(t)), ref.slope_deg_per_nm()) for t in tau]
        assert np.array_equal(tors, [w[0] for w in want]) and np.array_equal(slope, [w[1] for w in want])
