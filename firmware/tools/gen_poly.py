"""Generate the tables and polynomials of core/qmath.c (core/qmath_tables.h) and check them in the
same integer arithmetic.

    python firmware/tools/gen_poly.py                 prints core/qmath_tables.h
    python firmware/tools/gen_poly.py --out FILE      writes it
    python firmware/tools/gen_poly.py --check         prints the errors of the whole log2 / exp2 / |x|^1.5

log2 (issue 12 item 4): m in [1, 2) is m = c_j (1 + u), j = the top 6 bits of m - 1; INV[j] =
round(2^30 / c_j) at the centre c_j of the interval, so u = m INV[j] 2^-30 - 1 is within +-1/128
and log2 m = LOG2C[j] + log2(1 + u), LOG2C[j] = -log2(INV[j] 2^-30) of the rounded INV[j] (so
the table's rounding of 1/c_j is no error, only LOG2C's rounding to Q30); log2(1+u) is a
degree-4 polynomial. exp2: f in [0, 1) is f = j/64 + r, 2^f = EXP2T[j] 2^r with r < 1/64 and 2^r a
degree-3 polynomial. Each replaces a degree-11 / degree-7 polynomial on [0, 1).
|x|^1.5 (issue 12 item 4, third round: eta = 1.5 without log2 / exp2): 1/sqrt(1 + t), t in [0, 1),
is a degree-2 start for two Newton steps; sqrt(2) for the odd exponents.

Polynomials: Chebyshev least squares on dense nodes (near-minimax) in 60-digit mpmath, converted
to the monomial basis, coefficients rounded to Q30 (the same header on every machine); Horner in Q30 with round half up, partial sums in int32 (the
check asserts that they fit).
"""
from __future__ import annotations

import argparse
import math
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
from mpmath import mp, mpf

Q = 30
TBITS = 6                        # 64 entries per table
LOG2_DEG = 4
EXP2_DEG = 3
RSQRT_DEG = 2                    # 1/sqrt's start for |x|^1.5 (two Newton steps follow)


NODES = 4000                     # Chebyshev nodes of the least-squares fit
DPS = 60                         # decimal digits of the fit's arithmetic (Q30 needs about 10)


def fit(f, a, b, deg: int) -> list[int]:
    """Least squares of degree deg on NODES Chebyshev nodes of [a, b] (near-minimax), as monomial
    coefficients in Q30.

    In mpmath at DPS digits, not numpy: on Chebyshev nodes the least-squares coefficients are the
    discrete Chebyshev transform (discrete orthogonality, deg < NODES), so no linear solve is
    needed. A float64 solve through LAPACK is not good enough for a byte-exact header: converting
    the Chebyshev series on log2's interval of width 1/64 to monomials multiplies the fit's
    rounding by about 128^4, which moved c4 by 16 LSB and made its last digit depend on the CPU's
    OpenBLAS kernel. At 60 digits the result is the exact least-squares solution rounded once, on
    every machine (mpmath's arithmetic is integer-based and correctly rounded)."""
    with mp.workdps(DPS):
        lo, hi = mpf(a), mpf(b)
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        cheb = [mpf(0)] * (deg + 1)
        for k in range(NODES):
            th = mp.pi * (2 * k + 1) / (2 * NODES)
            fx = f(mid + half * mp.cos(th))
            for j in range(deg + 1):
                cheb[j] += fx * mp.cos(j * th)
        cheb = [c * 2 / NODES for c in cheb]
        cheb[0] /= 2
        # sum_j cheb_j T_j(s), s = (x - mid) / half, as a polynomial in s (T_j by recurrence) ...
        t_prev, t_cur = [mpf(1)], [mpf(0), mpf(1)]
        in_s = [cheb[0]] + [mpf(0)] * deg
        for j in range(1, deg + 1):
            for i, v in enumerate(t_cur):
                in_s[i] += cheb[j] * v
            t_prev, t_cur = t_cur, [-v for v in t_prev] + [mpf(0)] * 2
            for i, v in enumerate([mpf(0)] + [2 * v for v in t_prev]):
                t_cur[i] += v
        # ... then in x, expanding ((x - mid) / half)^i binomially.
        mono = [mpf(0)] * (deg + 1)
        for i, c in enumerate(in_s):
            for m in range(i + 1):
                mono[m] += c * mp.binomial(i, m) * (-mid) ** (i - m) / half ** i
        return [int(mp.nint(v * (1 << Q))) for v in mono]


def q30(v) -> int:
    """round(v 2^30), v an mpmath number: the tables' constants, rounded once from DPS digits."""
    with mp.workdps(DPS):
        return int(mp.nint(v * (1 << Q)))


def rshr(x: int, s: int) -> int:
    return (x + (1 << (s - 1))) >> s


def horner(coef: list[int], t_q30: int) -> tuple[int, int]:
    """The value, and the largest |partial sum| that is multiplied again (int32 in qmath.c)."""
    acc, worst = coef[-1], abs(coef[-1])
    for c in reversed(coef[1:-1]):
        acc = rshr(acc * t_q30, Q) + c
        worst = max(worst, abs(acc))
    return rshr(acc * t_q30, Q) + coef[0], worst


def tables() -> dict[str, list[int]]:
    n = 1 << TBITS
    inv = [round(Fraction(1 << Q) / (1 + Fraction(2 * j + 1, 2 * n))) for j in range(n)]
    with mp.workdps(DPS):
        log2c = [q30(-mp.log(mpf(v) / (1 << Q), 2)) for v in inv]
        # u's range over all j: m in [1 + j/n, 1 + (j+1)/n) times INV[j] (the rounding of u included)
        ulo = min((1 + mpf(j) / n) * inv[j] / (1 << Q) - 1 for j in range(n)) - mpf(2) ** -Q
        uhi = max((1 + mpf(j + 1) / n) * inv[j] / (1 << Q) - 1 for j in range(n)) + mpf(2) ** -Q
        lp = fit(lambda t: mp.log(1 + t, 2), ulo, uhi, LOG2_DEG)
        e2 = [q30(mp.power(2, mpf(j) / n)) for j in range(n)]
        ep = fit(lambda t: mp.power(2, t), 0, mpf(1) / n, EXP2_DEG)
        rs = fit(lambda t: 1 / mp.sqrt(1 + t), 0, 1, RSQRT_DEG)
        sqrt2 = q30(mp.sqrt(2))
    return {"LOG2_INV_Q30": inv, "LOG2_C_Q30": log2c, "LOG2_1P_Q30": lp, "EXP2_T_Q30": e2, "EXP2_P_Q30": ep,
            "RSQRT_P_Q30": rs, "SQRT2_Q30": [sqrt2]}


def log2_q30(tb: dict[str, list[int]], m_q30: int) -> tuple[int, int]:
    """log2(m 2^-30) in Q30 for m in [2^30, 2^31), as qmath.c computes it; and its partial-sum max."""
    j = (m_q30 - (1 << Q)) >> (Q - TBITS)
    u = rshr(m_q30 * tb["LOG2_INV_Q30"][j], Q) - (1 << Q)
    p, worst = horner(tb["LOG2_1P_Q30"], u)
    return tb["LOG2_C_Q30"][j] + p, worst


def exp2_q30(tb: dict[str, list[int]], f_q30: int) -> tuple[int, int]:
    """2^(f 2^-30) in Q30 for f in [0, 2^30), as qmath.c computes it; and its partial-sum max."""
    j = f_q30 >> (Q - TBITS)
    r = f_q30 & ((1 << (Q - TBITS)) - 1)
    p, worst = horner(tb["EXP2_P_Q30"], r)
    return rshr(tb["EXP2_T_Q30"][j] * p, Q), max(worst, abs(p))


def pow15_q30(tb: dict[str, list[int]], ax: int) -> tuple[int, int]:
    """|x|^1.5 in Q30 for |x| = ax in Q28, 0 < ax <= 2^31, as qmath.c computes it; and the
    largest partial sum of its Horner."""
    n = ax.bit_length() - 1
    m = ax << (30 - n) if n <= 30 else ax >> (n - 30)           # Q30 in [1, 2)
    r, worst = horner(tb["RSQRT_P_Q30"], m - (1 << Q))
    r <<= 1                                                      # Q31
    for _ in range(2):
        h = 3 * (1 << 30) - (rshr(m * rshr(r * r, 31), 30) >> 1)   # (3 - m r^2) / 2, Q31
        r = rshr(r * h, 31)
    s = rshr(m * r, 30)                                          # sqrt(m) Q31
    if n & 1:
        s = rshr(s * tb["SQRT2_Q30"][0], 30)
    if n > 28:
        return rshr(ax * s, 43 - (n >> 1)), worst
    hi, k = (m * s) >> 31, 42 - n - (n >> 1)
    return (hi if k == 0 else 0 if k > 32 else ((hi >> (k - 1)) + 1) >> 1), worst


def check(tb: dict[str, list[int]]) -> dict[str, float]:
    rng = np.random.default_rng(12)
    ms = np.concatenate([np.linspace(1 << Q, (1 << (Q + 1)) - 1, 200001).astype(np.int64),
                         rng.integers(1 << Q, 1 << (Q + 1), 100000)])
    le, lw = 0.0, 0
    for m in ms:
        v, w = log2_q30(tb, int(m))
        le = max(le, abs(v / (1 << Q) - math.log2(int(m) / (1 << Q))))
        lw = max(lw, w)
    fs = np.concatenate([np.linspace(0, (1 << Q) - 1, 200001).astype(np.int64), rng.integers(0, 1 << Q, 100000)])
    ee, ew = 0.0, 0
    for f in fs:
        v, w = exp2_q30(tb, int(f))
        ee = max(ee, abs(v / (1 << Q) - 2.0 ** (int(f) / (1 << Q))))
        ew = max(ew, w)
    pe, pw = 0.0, 0
    xs = np.unique(np.concatenate([np.geomspace(1, 2**31, 100001).astype(np.int64), rng.integers(1, 2**31, 100000)]))
    for x in xs:
        v, w = pow15_q30(tb, int(x))
        ref = (int(x) / 2**28) ** 1.5
        pe = max(pe, abs(v / (1 << Q) - ref) / max(ref, 1.0 / 16))
        pw = max(pw, w)
    lw = max(lw, pw)
    assert max(lw, ew) < 2**31, "qmath.c's int32 Horner needs the partial sums below 2^31"
    assert all(0 < abs(v) < 2**31 for name in tb for v in tb[name] if v), "the tables are int32"
    return {"log2_max_abs_error": le, "exp2_max_abs_error": ee, "pow15_max_rel_error_above_1/16": pe,
            "partial_sum_max_over_2^31": max(lw, ew) / 2**31}


def header(tb: dict[str, list[int]]) -> str:
    def arr(name: str, vals: list[int]) -> str:
        rows = [", ".join(str(v) for v in vals[i:i + 6]) for i in range(0, len(vals), 6)]
        return f"static const int32_t {name}[{len(vals)}] = {{\n    " + ",\n    ".join(rows) + "};\n"
    out = ["/* qmath_tables.h - generated by firmware/tools/gen_poly.py; do not edit (regenerate:",
           " * python firmware/tools/gen_poly.py --out firmware/core/qmath_tables.h; tests/test_fw_qmath.py",
           " * checks that this file is the generator's output). All values Q30. */",
           "#ifndef JFW_QMATH_TABLES_H", "#define JFW_QMATH_TABLES_H", "", "#include <stdint.h>", "",
           f"#define QM_TBITS {TBITS}u", f"#define QM_LOG2_DEG {LOG2_DEG}u", f"#define QM_EXP2_DEG {EXP2_DEG}u", ""]
    out.append("/* round(2^30 / c_j), c_j = 1 + (j + 1/2) / 64 */")
    out.append(arr("LOG2_INV_Q30", tb["LOG2_INV_Q30"]))
    out.append("/* -log2(LOG2_INV_Q30[j] 2^-30) */")
    out.append(arr("LOG2_C_Q30", tb["LOG2_C_Q30"]))
    out.append("/* log2(1 + u), |u| <= 1/128 + 2^-30, monomial coefficients c0..c4 */")
    out.append(arr("LOG2_1P_Q30", tb["LOG2_1P_Q30"]))
    out.append("/* 2^(j / 64) */")
    out.append(arr("EXP2_T_Q30", tb["EXP2_T_Q30"]))
    out.append("/* 2^r, 0 <= r < 1/64, monomial coefficients c0..c3 */")
    out.append(arr("EXP2_P_Q30", tb["EXP2_P_Q30"]))
    out.append("/* 1/sqrt(1 + t), 0 <= t < 1, monomial coefficients c0..c2: |x|^1.5's start */")
    out.append(arr("RSQRT_P_Q30", tb["RSQRT_P_Q30"]))
    out.append(f"#define QM_RSQRT_DEG {RSQRT_DEG}u")
    out.append(f"#define QM_SQRT2_Q30 {tb['SQRT2_Q30'][0]}")
    out.append("")
    out.append("#endif")
    return "\n".join(out) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the header here instead of printing it")
    ap.add_argument("--check", action="store_true", help="print the errors of log2 / exp2 in the integer arithmetic")
    a = ap.parse_args()
    tb = tables()
    errors = check(tb)                 # asserts the int32 bounds the C code relies on
    if a.check:
        for k, v in errors.items():
            print(f"{k}: {v:.3g}")
        return 0
    text = header(tb)
    if a.out:
        a.out.write_text(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
