"""Fit the fixed-point polynomials of core/qmath.c and check them in exact integer arithmetic.

    python firmware/tools/gen_poly.py        prints the C coefficient tables and their errors

Chebyshev least squares on dense nodes (near-minimax), converted to the monomial basis on the
reduced interval, coefficients rounded to Q30; the error reported is that of the integer Horner
evaluation exactly as qmath.c does it (arithmetic shift, round half up), so rounding is included.
"""
import numpy as np

Q = 30


def fit(f, a, b, deg):
    x = np.cos(np.pi * (np.arange(4000) + 0.5) / 4000) * (b - a) / 2 + (a + b) / 2
    c = np.polynomial.chebyshev.Chebyshev.fit(x, f(x), deg, domain=[a, b])
    mono = c.convert(kind=np.polynomial.Polynomial, domain=[a, b], window=[a, b]).coef
    return [int(round(v * (1 << Q))) for v in mono]


def horner(coef, t_q30):
    acc = coef[-1]
    for c in reversed(coef[:-1]):
        acc = ((acc * t_q30 + (1 << (Q - 1))) >> Q) + c
    return acc


def partial_sums_max(coef, t_q30):
    """max |partial sum| that Horner multiplies by t again: qmath.c keeps these in int32."""
    acc, worst = coef[-1], 0
    for c in reversed(coef[1:-1]):
        worst = max(worst, abs(acc))
        acc = ((acc * t_q30 + (1 << (Q - 1))) >> Q) + c
    return max(worst, abs(acc))


def check(name, f, a, b, deg):
    coef = fit(f, a, b, deg)
    ts = np.linspace(a, b, 200001, endpoint=False)
    tq = [int(round(t * (1 << Q))) for t in ts]
    err = max(abs(horner(coef, t) / (1 << Q) - f(t / (1 << Q))) for t in tq)
    part = max(partial_sums_max(coef, t) for t in tq)
    assert part < 2**31 and max(abs(c) for c in coef) < 2**31, "qmath.c's int32 Horner needs them below 2^31"
    print(f"/* {name}: degree {deg} on [{a}, {b}), max |error| {err:.3g} (Q30 LSB {2**-Q:.3g}), "
          f"max |partial sum| {part / 2**31:.3f} * 2^31 */")
    print(f"static const int32_t {name}[{deg + 1}] = {{" + ", ".join(f"{c}" for c in coef) + "};")
    return coef, err


if __name__ == "__main__":
    for d in (10, 11, 12, 13):
        check(f"LOG2_1P_Q30_deg{d}", lambda t: np.log2(1.0 + t), 0.0, 1.0, d)
    for d in (6, 7, 8):
        check(f"EXP2_Q30_deg{d}", lambda t: np.exp2(t), 0.0, 1.0, d)
