"""C core blocks (firmware/core) against double references, each with two thresholds: max error
in LSB of the block's output format and SNR in dB (CMSIS-DSP style). The double references use
the parameter values the core actually runs with (host.control.fw.quantized_params), so parameter
rounding is not counted against the arithmetic. Each threshold's derivation is next to it.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from host.control.friction import friction_nm, stribeck_exp
from host.control.hysteresis import InverseHysteresis
from host.control.params import JointControlParams, load_joint_params
from host.control.fw import load_config, load_library, quantized_params
from host.pil.sweeps import omega_grid, torque_history

P = load_joint_params()[0]
I32_MIN, I32_MAX = -(1 << 31), (1 << 31) - 1


@pytest.fixture(scope="module")
def fw():
    ffi, lib = load_library()
    return ffi, lib, load_config(P), quantized_params(P)


def snr_db(r, o) -> float:
    r, o = np.asarray(r, float), np.asarray(o, float)
    assert np.all(np.isfinite(r)) and np.all(np.isfinite(o))
    noise = float(np.sum((r - o) ** 2))
    return math.inf if noise == 0.0 else 10 * math.log10(float(np.sum(r ** 2)) / noise)


def max_lsb(r, o, frac: int) -> float:
    e = np.abs(np.asarray(r, float) - np.asarray(o, float)) * 2.0 ** frac
    assert np.all(np.isfinite(e))
    return float(np.max(e))


def qparams(qp) -> JointControlParams:
    """JointControlParams carrying the core's quantized values."""
    return replace(P, ts_s=qp["ts_s"], kp_nm_per_rad=qp["kp"], kd_nms_per_rad=qp["kd"], l_per_s=qp["l"],
                   j_kgm2=qp["j"], fc_nm=qp["fc"], fs_nm=qp["fs"], b_nms_per_rad=qp["b"], mu=qp["mu"],
                   k1_nm_per_deg=qp["k1"], k3_nm_per_deg3=qp["k3"], w=qp["w"], psi=qp["psi"],
                   xi=qp["xi"], eta=qp["eta"])


# --- step 1: encoder ---------------------------------------------------------------------------------

ENC_MAX_LSB = 0.51       # Q24 output: one rounding (0.5) + the Q48 rad/count constant (< 1e-6 LSB)


def test_encoder_angle_over_the_whole_count_range(fw):
    ffi, lib, cfg, qp = fw
    counts = np.unique(np.concatenate([np.arange(-20000, 20001), np.linspace(-cfg.count_max, cfg.count_max, 20001).astype(int)]))
    out = np.array([lib.jfw_enc_theta_q40(cfg, int(c)) for c in counts], dtype=float) / 2**40
    r = counts * (2 * math.pi / P.counts_per_rev)
    lsb, snr = max_lsb(r, out, 24), snr_db(r, out)
    print(f"encoder: {lsb:.4f} LSB(Q24), {snr:.1f} dB")
    assert lsb <= ENC_MAX_LSB and snr >= 200.0   # error ~1e-12 rad against angles of ~1 rad


# --- step 2: PLL ---------------------------------------------------------------------------------------

PLL_MAX_LSB = 1.0        # Q22 omega: 0.5 rounding of the output + ~1e-8 rad/s from the Q22 vel in
                         # the prediction and the Q32 error (the loop is stable, they do not add up)
PLL_MIN_SNR_DB = 120.0   # omega ~ 3 rad/s, error <= 1 LSB (2.4e-7): >= 140 dB


# omega_pd = vel + 2 bw e: the observer's output error plus 2 bw times the Q32 error's rounding
# (400 * 2^-33 rad/s = 0.2 LSB(Q22)) plus the final rounding: <= 2 LSB
PLL_PD_MAX_LSB = 2.0
PLL_PD_MIN_SNR_DB = 110.0


def test_pll_matches_double_loop_with_same_gains(fw):
    ffi, lib, cfg, qp = fw
    st_ = ffi.new("jfw_state_t *")
    om_pd = ffi.new("int32_t *")
    n = 4000
    t = np.arange(n) * 1e-3
    theta = np.sin(2 * np.pi * 0.5 * t) + 0.3 * np.sin(2 * np.pi * 3.0 * t)
    counts = np.floor(theta / (2 * np.pi) * P.counts_per_rev).astype(int)
    ts, g1, g2, kp = qp["ts_s"], qp["pll_g1"], qp["pll_g2"], qp["pll_kp"]
    pos = vel = e = 0.0
    out, r, out_pd, r_pd = [], [], [], []
    for k, c in enumerate(counts):
        th = c * qp["rad_per_count"]
        om = lib.jfw_pll_update(cfg, st_, lib.jfw_enc_theta_q40(cfg, int(c)), om_pd)
        st_.started = 1
        if k == 0:
            pos, vel, e = th, 0.0, 0.0
        else:
            pos += ts * vel
            e = th - pos
            pos += g1 * e
            vel += g2 * e
        out.append(om / 2**22)
        r.append(vel)
        out_pd.append(om_pd[0] / 2**22)
        r_pd.append(vel + kp * e)
    lsb, snr = max_lsb(r, out, 22), snr_db(r, out)
    lsb_pd, snr_pd = max_lsb(r_pd, out_pd, 22), snr_db(r_pd, out_pd)
    print(f"pll: {lsb:.3f} LSB(Q22), {snr:.1f} dB; pd velocity {lsb_pd:.3f} LSB, {snr_pd:.1f} dB")
    assert lsb <= PLL_MAX_LSB and snr >= PLL_MIN_SNR_DB
    assert lsb_pd <= PLL_PD_MAX_LSB and snr_pd >= PLL_PD_MIN_SNR_DB


# --- eqs. (3)-(4): friction --------------------------------------------------------------------------

# Q30: z = gamma log2e |w| rounded to Q24 moves E = 2^-z by E ln2 0.5 LSB(Q24), and
# sig = (1-E)/(1+E) by 2E/(1+E)^2 of that: <= ln2 2^-26 = 1.03e-8 = 11.1 LSB; + exp2's 2.7/2 + division 0.5
SIG_MAX_LSB = 14.0
SIG_MIN_SNR_DB = 150.0
FRIC_MAX_LSB = 1.5       # Q16 output: one final rounding + ~0.3 LSB from sig, exp and B w
FRIC_MIN_SNR_DB = 110.0  # friction ~10 Nm, error <= 1.5 LSB (2.3e-5 Nm): >= 112 dB


def test_sigmoid_eq4_dense_sweep(fw):
    ffi, lib, cfg, qp = fw
    w = omega_grid()
    out = np.array([lib.jfw_sigmoid_q30(cfg, int(q)) for q in w], dtype=float) / 2**30
    gamma_eff = cfg.gamma_log2e_q16 / 2**16 / math.log2(math.e)
    r = np.tanh(0.5 * gamma_eff * w / 2**22)
    lsb, snr = max_lsb(r, out, 30), snr_db(r, out)
    print(f"sigmoid: {lsb:.2f} LSB(Q30), {snr:.1f} dB")
    assert lsb <= SIG_MAX_LSB and snr >= SIG_MIN_SNR_DB
    assert lib.jfw_sigmoid_q30(cfg, 0) == 0


def test_friction_eq3_dense_sweep(fw):
    ffi, lib, cfg, qp = fw
    p = qparams(qp)
    p = replace(p, gamma_s_per_rad=cfg.gamma_log2e_q16 / 2**16 / math.log2(math.e))
    w = omega_grid()
    out = np.array([lib.jfw_friction_q16(cfg, int(q)) for q in w], dtype=float) / 2**16
    r = np.array([friction_nm(p, q / 2**22) for q in w])
    lsb, snr = max_lsb(r, out, 16), snr_db(r, out)
    print(f"friction: {lsb:.3f} LSB(Q16), {snr:.1f} dB")
    assert lsb <= FRIC_MAX_LSB and snr >= FRIC_MIN_SNR_DB
    assert lib.jfw_friction_q16(cfg, 0) == 0


@given(st.integers(-(1 << 31), (1 << 31) - 1))
@settings(max_examples=300, deadline=None)
def test_friction_property_any_omega(w_q22):
    ffi, lib = load_library()
    cfg, qp = load_config(P), quantized_params(P)
    p = replace(qparams(qp), gamma_s_per_rad=cfg.gamma_log2e_q16 / 2**16 / math.log2(math.e))
    out = lib.jfw_friction_q16(cfg, w_q22) / 2**16
    r = friction_nm(p, w_q22 / 2**22)
    assert abs(out - r) * 2**16 <= FRIC_MAX_LSB
    if w_q22 != I32_MIN:                                 # f is exactly odd (eq. 3 is)
        assert lib.jfw_friction_q16(cfg, w_q22) == -lib.jfw_friction_q16(cfg, -w_q22)


@pytest.mark.parametrize("mu", [-2.0, -1.0, 0.5, 2.0])
def test_stribeck_exponential_any_mu(fw, mu):
    """exp(-V^-mu |w|^mu) for mu of both signs (the limit at w = 0 is 0 for mu < 0, 1 for mu > 0)."""
    ffi, lib, _, _ = fw
    cfg = load_config(replace(P, mu=mu))
    w = omega_grid()
    out = np.array([lib.jfw_stribeck_exp_q30(cfg, int(q)) for q in w], dtype=float) / 2**30
    r = np.array([stribeck_exp(q / 2**22, P.v_s_per_rad, mu) for q in w])
    lsb, snr = max_lsb(r, out, 30), snr_db(r, out)
    print(f"stribeck mu={mu}: {lsb:.1f} LSB(Q30), {snr:.1f} dB")
    # exp(-t), t = 2^lt, lt = lc + mu log2|w|: lt is off by <= (2 |mu| 0.53 + 1) LSB(Q24) (two log2,
    # two roundings), which moves exp(-t) by t e^-t ln2 dlt <= ln2/e 3.1 2^-24 = 4.8e-8 at |mu| = 2;
    # t and t log2e rounded to Q24 add e^-t ln2 2^-24 = 4.1e-8; exp2 2.5e-9: 9.1e-8 = 98 LSB
    assert lsb <= 98 and snr >= 140.0


@pytest.mark.parametrize("v", [1e-3, 0.05, 2.0, 1000.0])
def test_stribeck_exponential_mu_m2_any_v(fw, v):
    """mu = -2 (Table II) takes (V/|w|)^2 by a reciprocal (issue 12 item 4, fourth round): its
    shifts depend on V, so V over its whole allowed range [1e-3, 1000], with the general path's
    bound (its error budget is below it: no Q24 rounding of t)."""
    ffi, lib, _, _ = fw
    cfg = load_config(replace(P, mu=-2.0, v_s_per_rad=v))
    assert cfg.mu_is_m2 == 1
    w = np.unique(np.concatenate([omega_grid(), np.round(np.logspace(-22, 31, 4000, base=2.0)),
                                  [I32_MAX, I32_MIN]])).astype(np.int64)
    w = w[(w >= I32_MIN) & (w <= I32_MAX)]
    out = np.array([lib.jfw_stribeck_exp_q30(cfg, int(q)) for q in w], dtype=float) / 2**30
    r = np.array([stribeck_exp(q / 2**22, v, -2.0) for q in w])
    lsb, snr = max_lsb(r, out, 30), snr_db(r, out)
    print(f"stribeck mu=-2 V={v}: {lsb:.1f} LSB(Q30), {snr:.1f} dB")
    assert lsb <= 98 and snr >= 140.0
    assert lib.jfw_stribeck_exp_q30(cfg, 0) == 0


# --- eqs. (10)-(12): observer ----------------------------------------------------------------------

OBS_MAX_LSB = 1.5        # Q16 r: output rounding 0.5 + L * (Q24 rounding of p~ - J w) = 0.2 + Q22 omega in J w
OBS_MIN_SNR_DB = 110.0   # r ~ 10-100 Nm vs <= 1.5 LSB


def observer_inputs(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t s, omega Q22, applied torque Q16): a motion of 2 rad/s at 0.7 Hz with a 5 Hz ripple, a
    40 Nm torque at 0.3 Hz with 5 Nm of noise; what an observer block is driven with."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    omega = np.round((2.0 * np.sin(2 * np.pi * 0.7 * t) + 0.5 * np.sin(2 * np.pi * 5 * t)) * 2**22).astype(int)
    u_app = np.round((40 * np.sin(2 * np.pi * 0.3 * t) + rng.normal(0, 5, n)) * 2**16).astype(int)
    return t, omega, u_app


def test_observer_matches_double_euler_with_the_core_friction(fw):
    ffi, lib, cfg, qp = fw
    st_ = ffi.new("jfw_state_t *")
    n = 3000
    t, omega, u_app = observer_inputs(n, 3)
    d = cfg.delay
    p_ref = r_prev = 0.0
    out, rr = [], []
    for k in range(n):
        st_.u_hist_q16[d] = int(u_app[k])
        r = lib.jfw_observer_update(cfg, st_, int(omega[k]))
        if k == 0:
            p_ref = qp["j"] * omega[0] / 2**22
        else:
            f = lib.jfw_friction_q16(cfg, int(omega[k - 1])) / 2**16
            p_ref += qp["ts_s"] * (u_app[k] / 2**16 - f - r_prev)
        r_ref = qp["l"] * (p_ref - qp["j"] * omega[k] / 2**22)
        st_.started, st_.omega_prev_q22, st_.r_prev_q16 = 1, int(omega[k]), r
        out.append(r / 2**16)
        rr.append(r_ref)
        r_prev = r_ref
    lsb, snr = max_lsb(rr, out, 16), snr_db(rr, out)
    print(f"observer: {lsb:.3f} LSB(Q16), {snr:.1f} dB")
    assert lsb <= OBS_MAX_LSB and snr >= OBS_MIN_SNR_DB


# --- eqs. (13)-(16): virtual sensor ------------------------------------------------------------------

# Q16: roundings of k1 d and (k3 d^2) d (0.5 + 0.5), k3 d^2 rounded to Q14 times |d| <= 0.3 deg
# (0.6), d^2 rounded to Q30 times k3 |d| (0.45): 2.05 LSB
ALPHA_MAX_LSB = 2.1
ALPHA_MIN_SNR_DB = 150.0


def test_alpha_eq14_dense_sweep(fw):
    """alpha(d) over |d| <= 0.3 deg (the torsion a 400 Nm joint reaches with Table II: 0.25 deg)."""
    ffi, lib, cfg, qp = fw
    d = np.unique(np.round(np.linspace(-0.3, 0.3, 20001) * 2**28).astype(np.int64))
    out = np.array([lib.jfw_alpha_q16(cfg, int(q)) for q in d], dtype=float) / 2**16
    dd = d / 2**28
    r = qp["k1"] * dd + qp["k3"] * dd ** 3
    lsb, snr = max_lsb(r, out, 16), snr_db(r, out)
    print(f"alpha: {lsb:.3f} LSB(Q16), {snr:.1f} dB")
    assert lsb <= ALPHA_MAX_LSB and snr >= ALPHA_MIN_SNR_DB


# The VS output is bounded by the torque's resolution: 1 LSB of Q16 torque is 1/(w k1) = 1.3e-7
# deg = 34 LSB of Q28 torsion, and F carries ~3 such roundings; x then integrates eq. (16) with
# |x|^eta at 5e-8 relative. Budget: <= 4 torque LSB -> 140 LSB(Q28) = 5e-7 deg.
VS_MAX_LSB = 140.0
VS_MIN_SNR_DB = 100.0    # torsion ~0.1 deg against <= 5e-7 deg: >= 106 dB


@pytest.mark.parametrize("seed,amp", [(0, 300.0), (1, 50.0), (2, 5.0), (3, 400.0)])
def test_virtual_sensor_matches_float_inverse_hysteresis(fw, seed, amp):
    ffi, lib, cfg, qp = fw
    tau_q = np.round(torque_history(seed, 4000, amp) * 2**16).astype(int)
    x, dl = ffi.new("int32_t *"), ffi.new("int32_t *")
    vs = InverseHysteresis(qp["k1"], qp["k3"], qp["w"], qp["psi"], qp["xi"], qp["eta"])
    out, r, xo, xr = [], [], [], []
    for q in tau_q:
        out.append(lib.jfw_vs_update(cfg, x, dl, int(q)) / 2**28)
        r.append(vs.step(q / 2**16))
        xo.append(x[0] / 2**28)
        xr.append(vs.x_deg)
    lsb, snr = max_lsb(r, out, 28), snr_db(r, out)
    xl = max_lsb(xr, xo, 28)
    print(f"vs seed={seed} amp={amp}: {lsb:.1f} LSB(Q28), {snr:.1f} dB; x: {xl:.1f} LSB(Q28)")
    assert lsb <= VS_MAX_LSB and snr >= VS_MIN_SNR_DB
    assert xl <= VS_MAX_LSB
    assert max(abs(v) for v in xo) <= cfg.x_sat_q28 / 2**28


@pytest.mark.parametrize("eta,psi,xi", [
    (0.5, 300.0, 500.0), (1.0, 300.0, 500.0), (2.0, 300.0, 500.0),   # issue 3: any eta, not only 1.5
    (1.5, 500.0, 300.0),                                             # psi > xi: eq. (16)'s factor > 1 on unloading
])
def test_virtual_sensor_matches_float_for_other_hysteresis_shapes(eta, psi, xi):
    p = replace(P, eta=eta, psi=psi, xi=xi)
    ffi, lib = load_library()
    cfg, qp = load_config(p), quantized_params(p)
    tau_q = np.round(torque_history(5, 4000, 300.0) * 2**16).astype(int)
    x, dl = ffi.new("int32_t *"), ffi.new("int32_t *")
    vs = InverseHysteresis(qp["k1"], qp["k3"], qp["w"], qp["psi"], qp["xi"], qp["eta"])
    out, r = [], []
    for q in tau_q:
        out.append(lib.jfw_vs_update(cfg, x, dl, int(q)) / 2**28)
        r.append(vs.step(q / 2**16))
    lsb, snr = max_lsb(r, out, 28), snr_db(r, out)
    print(f"vs eta={eta} psi={psi} xi={xi}: {lsb:.1f} LSB(Q28), {snr:.1f} dB")
    # eta < 1: |x|^eta has an infinite slope at x = 0, so the first LSB of the Q28 state moves
    # eq. (16)'s factor by (psi + xi) 2^(-28 eta) (5 % at eta = 0.5) and the budget above, derived
    # for eta = 1.5, does not hold; 1e4 LSB = 3.7e-5 deg is still 1/2700 of a 0.1 deg torsion.
    max_lsb_allowed = VS_MAX_LSB if eta >= 1.0 else 1e4
    assert lsb <= max_lsb_allowed and snr >= VS_MIN_SNR_DB


@pytest.mark.parametrize("seed,amp", [(0, 300.0), (3, 400.0), (6, 5000.0)])
def test_virtual_sensor_with_the_kept_torque_is_bit_identical(fw, seed, amp):
    """jfw_step keeps w alpha(D~) + (1-w) beta(x) in its state for the next entry check, and k3 D~^2,
    k3 x^2 for the first iteration (issue 12 item 4): the solve with them must be the solve that
    evaluates them, step for step, and the kept values must be those at the new state, also where x was clamped to x_sat or the
    torque is far beyond the saturation (amp 5000 Nm: large solves, clamped states)."""
    ffi, lib, cfg, qp = fw
    tau_q = np.round(torque_history(seed, 3000, amp) * 2**16).astype(int)
    xa, da, xb, db = (ffi.new("int32_t *") for _ in range(4))
    ita, itb, kept = ffi.new("uint8_t *"), ffi.new("uint8_t *"), ffi.new("jfw_vs_kept_t *")
    clamped = 0
    for q in tau_q:
        a = lib.jfw_vs_update_iter(cfg, xa, da, int(q), ita, ffi.NULL)
        b = lib.jfw_vs_update_iter(cfg, xb, db, int(q), itb, kept)
        assert (a, xa[0], da[0], ita[0]) == (b, xb[0], db[0], itb[0])
        clamped += abs(xb[0]) == cfg.x_sat_q28
        # the kept torque is the entry check's evaluation at the new state: w alpha(D) + (1-w)
        # alpha(x), rounded once from Q40 (hysteresis.c torque_q16)
        ref = (cfg.w_q24 * lib.jfw_alpha_q16(cfg, db[0]) + cfg.one_minus_w_q24 * lib.jfw_alpha_q16(cfg, xb[0])
               + (1 << 23)) >> 24
        assert kept.tau_q16 == ref
        # and k3 D^2, k3 x^2 at it (hysteresis.c k3d2_q14: D^2 rounded to Q30, k3 D^2 to Q14)
        for v, k in ((db[0], kept.k3d2_q14), (xb[0], kept.k3x2_q14)):
            assert k == (cfg.k3_q12 * ((v * v + (1 << 25)) >> 26) + (1 << 27)) >> 28
    assert amp < 1000 or clamped > 0


@pytest.mark.parametrize("seed,amp", [(0, 300.0), (1, 50.0), (2, 5.0), (3, 400.0)])
def test_virtual_sensor_accepts_only_a_point_within_one_torque_lsb(fw, seed, amp):
    """The solve's stop, on which the block's budget rests (FIXED_POINT.md "The solve on its
    polynomial", issue 25): a D~ is taken where eq. (13)'s own torque is within 1 LSB of r, whether
    the polynomial in the step proposed it or the bracketed solve found it. Within the saturation
    (|r| <= 400 Nm at Table II the Q28 grid of D is finer than the torque LSB), at every step that
    solved and whose x was not clamped to x_sat (there the kept torque is at the clamped x)."""
    ffi, lib, cfg, qp = fw
    tau_q = np.round(torque_history(seed, 3000, amp) * 2**16).astype(int)
    x, d, it, kept = ffi.new("int32_t *"), ffi.new("int32_t *"), ffi.new("uint8_t *"), ffi.new("jfw_vs_kept_t *")
    solved = 0
    for q in tau_q:
        lib.jfw_vs_update_iter(cfg, x, d, int(q), it, kept)
        if it[0] > 0 and abs(x[0]) != cfg.x_sat_q28:
            solved += 1
            assert abs(kept.tau_q16 - int(q)) <= 1, (int(q), kept.tau_q16, it[0])
    assert solved > 1000


# --- step 5: control law + saturation -----------------------------------------------------------------

LAW_MAX_LSB = 1.0        # Q16: the sum is rounded once; D~ -> rad in Q24 adds Kp 3e-8 Nm


@given(st.integers(-(1 << 28), 1 << 28), st.integers(-(1 << 28), 1 << 28), st.integers(-(1 << 26), 1 << 26),
       st.integers(-(1 << 26), 1 << 26), st.integers(-(1 << 27), 1 << 27), st.integers(-(1 << 25), 1 << 25),
       st.sampled_from([0, 1, 2]), st.sampled_from(["rad", "deg"]))
@settings(max_examples=500, deadline=None)
def test_control_law_and_saturation(pr, th, vr, om, dl, ff, mode, unit):
    ffi, lib = load_library()
    p = load_joint_params(gain_unit=unit)[0]
    cfg, qp = load_config(p), quantized_params(p)
    sat = ffi.new("uint8_t *")
    u = lib.jfw_control_law(cfg, mode, pr, th, vr, om, dl, ff, sat) / 2**16
    e, de = (pr - th) / 2**24, (vr - om) / 2**22
    if mode == 0:
        r = ff / 2**16
    else:
        vs = math.radians(dl / 2**28) if mode == 2 else 0.0
        r = qp["kp"] * (e + vs) + qp["kd"] * de + ff / 2**16
    lim = qp["tau_max"]
    rs = max(-lim, min(lim, r))
    assert abs(u - rs) * 2**16 <= LAW_MAX_LSB
    if abs(abs(r) - lim) * 2**16 > LAW_MAX_LSB:       # the flag is exact away from the limit
        assert bool(sat[0]) == (abs(r) > lim)


def test_saturation_corners_exact(fw):
    ffi, lib, cfg, qp = fw
    sat = ffi.new("uint8_t *")
    lim = cfg.tau_max_q16
    for mode in (0, 1, 2):
        assert lib.jfw_control_law(cfg, mode, 0, 0, 0, 0, 0, I32_MAX, sat) == lim and sat[0] == 1
        assert lib.jfw_control_law(cfg, mode, 0, 0, 0, 0, 0, I32_MIN, sat) == -lim and sat[0] == 1
        assert lib.jfw_control_law(cfg, mode, 0, 0, 0, 0, 0, lim, sat) == lim and sat[0] == 0
        assert lib.jfw_control_law(cfg, mode, 0, 0, 0, 0, 0, -lim, sat) == -lim and sat[0] == 0
    # extreme errors saturate instead of overflowing
    assert lib.jfw_control_law(cfg, 2, I32_MAX, I32_MIN, I32_MAX, I32_MIN, I32_MAX, I32_MAX, sat) == lim
    assert lib.jfw_control_law(cfg, 2, I32_MIN, I32_MAX, I32_MIN, I32_MAX, I32_MIN, I32_MIN, sat) == -lim
