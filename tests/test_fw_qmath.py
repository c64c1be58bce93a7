"""C core fixed-point primitives (core/q.h, core/qmath.c) against exact integer / double references.

Metrics, as CMSIS-DSP's tests: the max error in LSB of the output format and the SNR in dB,
10 log10(sum ref^2 / sum (ref - out)^2). Each block has both thresholds; each threshold is derived
in the docstring from the algorithm's error budget and sits above the measured value.
"""
from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, strategies as st

from host.control.fw import load_library
from host.pil.sweeps import DIVISION_QUOTIENTS, divisors

I32_MIN, I32_MAX = -(1 << 31), (1 << 31) - 1
i32 = st.integers(I32_MIN, I32_MAX)


FW = Path(__file__).resolve().parents[1] / "firmware"


def test_qmath_tables_are_the_generators_output():
    """core/qmath_tables.h has one source, firmware/tools/gen_poly.py: the committed header is
    exactly what it prints now (it also asserts that the int32 Horner's partial sums fit)."""
    r = subprocess.run([sys.executable, str(FW / "tools" / "gen_poly.py")], capture_output=True, text=True,
                       timeout=120, check=True)
    assert r.stdout == (FW / "core" / "qmath_tables.h").read_text()


@pytest.fixture(scope="module")
def lib():
    return load_library()[1]


def sat32(x: int) -> int:
    return max(I32_MIN, min(I32_MAX, x))


def rshr(x: int, s: int) -> int:
    return (x + (1 << (s - 1))) >> s      # Python >> is floor, as the core's arithmetic shift


def snr_db(ref, out) -> float:
    ref, out = np.asarray(ref, float), np.asarray(out, float)
    noise = np.sum((ref - out) ** 2)
    assert np.all(np.isfinite(out)) and np.all(np.isfinite(ref))
    return math.inf if noise == 0 else 10 * math.log10(np.sum(ref ** 2) / noise)


def max_lsb(ref, out, frac: int) -> float:
    err = np.abs(np.asarray(ref, float) - np.asarray(out, float)) * 2.0 ** frac
    assert np.all(np.isfinite(err))
    return float(np.max(err))


# --- saturation corners, exact ----------------------------------------------------------------------

def test_saturating_add_sub_neg_abs_corners(lib):
    assert lib.jfw_q_sadd(I32_MAX, 1) == I32_MAX
    assert lib.jfw_q_sadd(I32_MAX, I32_MAX) == I32_MAX
    assert lib.jfw_q_sadd(I32_MIN, -1) == I32_MIN
    assert lib.jfw_q_sadd(I32_MIN, I32_MIN) == I32_MIN
    assert lib.jfw_q_sadd(I32_MAX, I32_MIN) == -1
    assert lib.jfw_q_ssub(I32_MIN, 1) == I32_MIN
    assert lib.jfw_q_ssub(I32_MAX, -1) == I32_MAX
    assert lib.jfw_q_ssub(0, I32_MIN) == I32_MAX
    assert lib.jfw_q_sneg(I32_MIN) == I32_MAX
    assert lib.jfw_q_sabs(I32_MIN) == I32_MAX
    assert lib.jfw_q_sabs(I32_MIN + 1) == I32_MAX


def test_saturating_multiply_corners(lib):
    # Q31 x Q31 -> Q31: (-1) * (-1) = +1 does not fit and saturates
    assert lib.jfw_q_smul(I32_MIN, I32_MIN, 31) == I32_MAX
    assert lib.jfw_q_smul(I32_MAX, I32_MAX, 31) == I32_MAX - 1
    assert lib.jfw_q_smul(I32_MIN, I32_MAX, 31) == I32_MIN + 1
    assert lib.jfw_q_smul(I32_MAX, I32_MAX, 1) == I32_MAX
    assert lib.jfw_q_smul(I32_MIN, I32_MAX, 1) == I32_MIN


@given(i32, i32)
def test_saturating_add_sub_equal_exact_integer_result(a, b):
    lib = load_library()[1]
    assert lib.jfw_q_sadd(a, b) == sat32(a + b)
    assert lib.jfw_q_ssub(a, b) == sat32(a - b)


@given(i32, i32, st.integers(1, 62))
def test_saturating_multiply_is_round_half_up_then_saturate(a, b, s):
    lib = load_library()[1]
    assert lib.jfw_q_smul(a, b, s) == sat32(rshr(a * b, s))


# --- log2 / exp2 / |x|^eta -----------------------------------------------------------------------

LOG2_MAX_LSB = 1.0      # Q24: poly 3.8e-9 + mantissa cut 1.4e-9 = 0.09 LSB, + 0.5 rounding; measured 0.53
LOG2_MIN_SNR_DB = 150.0  # |log2| ~ 1..30 against <= 0.6 LSB (3.6e-8): >= 150 dB; measured 180


def test_log2_dense_sweep(lib):
    """q_log2_q24 over 20,000 log-spaced values from 2^-28 to 2^34 (frac = 28)."""
    v = np.unique(np.round(np.logspace(0, 62, 20000, base=2.0)).astype(np.uint64))
    out = np.array([lib.jfw_q_log2_q24(int(x), 28) for x in v]) / 2**24
    ref = np.log2(v.astype(float)) - 28
    lsb, snr = max_lsb(ref, out, 24), snr_db(ref, out)
    print(f"log2: max {lsb:.3f} LSB(Q24), SNR {snr:.1f} dB")
    assert lsb <= LOG2_MAX_LSB and snr >= LOG2_MIN_SNR_DB


@given(st.integers(1, (1 << 64) - 1), st.integers(0, 62))
def test_log2_property(v, frac):
    lib = load_library()[1]
    out = lib.jfw_q_log2_q24(v, frac) / 2**24
    assert abs(out - (math.log2(v) - frac)) * 2**24 <= LOG2_MAX_LSB


def test_log2_of_zero_is_the_negative_infinity_sentinel(lib):
    assert lib.jfw_q_log2_q24(0, 0) == I32_MIN


EXP2_MAX_LSB = 4.0      # Q30: poly 2.5e-9 = 2.7 LSB at 2^y -> 1, + 0.5 rounding; measured 1.85
EXP2_MIN_SNR_DB = 160.0  # relative error <= 2.5e-9 -> >= 172 dB; measured 181


def test_exp2_dense_sweep(lib):
    """2^y for y in [-24, 1) at 40,000 Q24 points, output Q30: the error in LSB of Q30."""
    y = np.unique(np.linspace(-24 * 2**24, 2**24 - 1, 40000).astype(np.int64))
    out = np.array([lib.jfw_q_exp2_q24(int(q), 30) for q in y], dtype=float)
    ref = np.exp2(y / 2**24) * 2**30
    lsb = float(np.max(np.abs(out - ref)))
    snr = snr_db(ref, out)
    print(f"exp2: max {lsb:.3f} LSB(Q30), SNR {snr:.1f} dB")
    assert lsb <= EXP2_MAX_LSB and snr >= EXP2_MIN_SNR_DB


def test_exp2_saturates_and_underflows(lib):
    assert lib.jfw_q_exp2_q24(40 << 24, 30) == (1 << 63) - 1
    assert lib.jfw_q_exp2_q24(-(40 << 24), 0) == 0
    assert lib.jfw_q_exp2_q24(I32_MIN, 30) == 0
    assert lib.jfw_q_exp2_q24(0, 30) == 1 << 30


# |x|^eta = 2^(eta log2|x|) with the log2 rounded to Q24: relative error <= ln2 eta 0.53 LSB(Q24)
# + exp2's 2.5e-9 = 4.6e-8 at eta = 2, i.e. 49 LSB of Q30 at |x|^eta = 1 (the format's top).
POW_MAX_LSB = 64.0       # Q30, over the whole sweep
POW_MAX_REL = 6e-8       # where |x|^eta >= 1/16 (there 1 LSB of Q30 is < 1.5e-8 relative)
POW_MIN_SNR_DB = 140.0   # measured 152-158 dB


def assert_pow_bounds(ref: np.ndarray, out: np.ndarray, label: str) -> None:
    big = ref >= 1 / 16
    rel = float(np.max(np.abs(out[big] - ref[big]) / ref[big]))
    lsb = max_lsb(ref, out, 30)
    snr = snr_db(ref, out)
    print(f"pow {label}: max rel {rel:.2e}, max {lsb:.2f} LSB(Q30), SNR {snr:.1f} dB")
    assert lsb <= POW_MAX_LSB and rel <= POW_MAX_REL and snr >= POW_MIN_SNR_DB


@pytest.mark.parametrize("eta", [0.5, 1.0, 1.5, 2.0])
def test_pow_abs_sweep_any_eta(lib, eta):
    """|x|^eta over x in (0, 1] deg (Q28), as the hysteresis uses it; Table II has eta = 1.5."""
    x = np.unique(np.round(np.logspace(-20, 0, 5000, base=2.0) * 2**28).astype(np.int64))
    eq = round(eta * 2**24)
    out = np.array([lib.jfw_q_pow_abs_q30(int(v), eq) for v in x], dtype=float) / 2**30
    assert_pow_bounds((x / 2**28) ** (eq / 2**24), out, f"eta={eta}")
    assert lib.jfw_q_pow_abs_q30(0, eq) == 0
    assert lib.jfw_q_pow_abs_q30(-int(x[-1]), eq) == lib.jfw_q_pow_abs_q30(int(x[-1]), eq)


def test_pow15_sweep_and_corners(lib):
    """eta = 1.5 (Table II) as |x| sqrt|x| (issue 12 item 4, third round): the same bounds as the
    log2 / exp2 path, over x in (0, 1] deg and the whole int32 range (both parities of the
    leading bit, INT32_MIN included), odd in x."""
    x = np.unique(np.concatenate([np.round(np.logspace(-20, 0, 5000, base=2.0) * 2**28),
                                  np.round(np.logspace(0, 31, 3000, base=2.0)),
                                  np.random.default_rng(15).integers(1, 2**31, 3000)]).astype(np.int64))
    x = x[(x >= 1) & (x <= 2**31)]
    out = np.array([lib.jfw_q_pow15_abs_q30(int(-v) if v == 2**31 else int(v)) for v in x], dtype=float) / 2**30
    assert_pow_bounds((x / 2**28) ** 1.5, out, "1.5 by square root")
    assert lib.jfw_q_pow15_abs_q30(0) == 0
    assert lib.jfw_q_pow15_abs_q30(1 << 28) == 1 << 30          # 1 deg: exact
    for v in (1, 3, 12345, 1 << 20, (1 << 28) - 1, I32_MAX):
        assert lib.jfw_q_pow15_abs_q30(-v) == lib.jfw_q_pow15_abs_q30(v)
    # against the general path at eta = 1.5 over the hysteresis' range: both within a few LSB
    xs = x[x <= 2**28]
    gen = np.array([lib.jfw_q_pow_abs_q30(int(v), 3 << 23) for v in xs], dtype=np.int64)
    fast = np.array([lib.jfw_q_pow15_abs_q30(int(v)) for v in xs], dtype=np.int64)
    assert int(np.max(np.abs(gen - fast))) <= 8


def test_pow15_is_the_generators_arithmetic(lib):
    """gen_poly.py --check bounds |x|^1.5 in its own copy of qmath.c's integer arithmetic: the
    copy must be the C code, bit for bit (both branches of the final shift, odd and even n)."""
    spec = importlib.util.spec_from_file_location("gen_poly", FW / "tools" / "gen_poly.py")
    gp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gp)
    tb = gp.tables()
    xs = np.unique(np.concatenate([np.round(np.logspace(0, 31, 4000, base=2.0)).astype(np.int64),
                                   np.random.default_rng(16).integers(1, 2**31, 2000)]))
    for v in xs[xs <= 2**31 - 1]:
        assert lib.jfw_q_pow15_abs_q30(int(v)) == gp.pow15_q30(tb, int(v))[0], v


def test_recip_u32_bound(lib):
    """q_recip_u32 (issue 12 item 4, fourth round): 2^63/d - 2 < r < 2^63/d for d in [2^31, 2^32),
    exactly in integers. Its seed divides by d's top 16 bits plus one, so the error is largest
    just below and at each multiple of 2^16: every one of them, both ends, and a random sample."""
    k = np.arange(1, 1 << 15, dtype=np.int64)
    d = np.concatenate([(1 << 31) + (k << 16) - 1, (1 << 31) + (k << 16), [1 << 31, (1 << 32) - 1],
                        np.random.default_rng(17).integers(1 << 31, 1 << 32, 100000)])
    for v in d.tolist():
        r = lib.jfw_q_recip_u32(v)
        assert r * v < 1 << 63 < (r + 2) * v, v


def test_long_division_is_the_exact_quotient(lib):
    """q_udiv_u64_u32_soft, the 64-by-32 long division of the 32-bit targets (issue 12 item 4,
    fifth round), is floor(n / d) exactly wherever its precondition n / d < 2^32 holds: n = q d + r
    with quotients at the ends of its two 16-bit digits and remainders 0, 1 and d - 1, where the
    digit estimates need their corrections, for divisors of every bit length."""
    rng = np.random.default_rng(23)
    checked = 0
    for d in divisors(rng, 3000):
        for q in DIVISION_QUOTIENTS + (int(rng.integers(0, 1 << 32)),):
            for r in {0, 1, d - 1, int(rng.integers(0, d))}:
                if r >= d:
                    continue
                n = q * d + r
                assert lib.jfw_q_udiv_u64_u32_soft(n, d) == q, (n, d)
                checked += 1
    assert checked > 50000


def test_division_of_the_32_bit_targets_is_cs_division(lib):
    """q_div_s64_32bit, what q_div_s64 is on Cortex-M4, truncates towards 0 like C's `/` on int64
    in each of its ways: both operands in 32 bits, the long division (quotient < 2^32), and the
    library division beyond (quotient >= 2^32 or den >= 2^32); positive and negative numerators.
    On x86-64 q_div_s64 is `/` itself, and `make pil` holds the two against each other in the
    closed loop."""
    rng = np.random.default_rng(29)
    nums = [0, 1, -1, (1 << 32) - 1, 1 << 32, -(1 << 32), (1 << 63) - 1, -(1 << 63) + 1]
    dens = divisors(rng, 600) + [1 << 32, (1 << 32) + 1, (1 << 62) + 3, (1 << 63) - 1]
    ways = {"32-bit": 0, "long": 0, "library": 0}
    for den in dens:
        for num in nums + [int(v) for v in rng.integers(-(1 << 62), 1 << 62, 8)] + [den * int(rng.integers(0, 1 << 32)) + 7]:
            for s in (num, -num):
                if abs(s) >= 1 << 63:
                    continue
                q = abs(s) // den
                want = q if s >= 0 else -q
                assert lib.jfw_q_div_s64_32bit(s, den) == want, (s, den)
                a = abs(s)
                ways["library" if den >= 1 << 32 or (a >> 32) >= den else "32-bit" if a < 1 << 32 else "long"] += 1
    assert min(ways.values()) > 500, ways
