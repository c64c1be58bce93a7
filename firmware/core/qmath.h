/* qmath.h - fixed-point log2, exp2 and |x|^eta (no libm), and the exact 64-bit a*b/c the
 * parameter loader derives its constants with. Errors are listed in FIXED_POINT.md. */
#ifndef JFW_QMATH_H
#define JFW_QMATH_H

#include <stdbool.h>
#include <stdint.h>

#include "q.h"

#define Q_LOG2_NEG_INF ((int32_t)(-0x7fffffff - 1))   /* q_log2_q24(0) */

/* log2(v * 2^-frac) as Q24 (int32); v > 0, frac <= 62. Q_LOG2_NEG_INF for v == 0. */
int32_t q_log2_q24(uint64_t v, unsigned frac);
/* the same for a 32-bit v (bit for bit q_log2_q24 of it, with 32-bit arithmetic) */
int32_t q_log2_u32_q24(uint32_t v, unsigned frac);

/* 2^(y * 2^-24) as Q(out_frac), rounded; saturates at INT64_MAX, underflows to 0. out_frac <= 62. */
int64_t q_exp2_q24(int32_t y_q24, unsigned out_frac);

/* 2^(y * 2^-30) as Q(out_frac) for |y| < 2^61, rounded; as q_exp2_q24 (which is it at y_q24 2^6) */
int64_t q_exp2_q30(int64_t y_q30, unsigned out_frac);

/* |x|^eta for x in Q28 (deg) and eta in Q24 (eta > 0), as Q30. 0 for x == 0. */
int64_t q_pow_abs_q30(int32_t x_q28, int32_t eta_q24);
/* |x|^1.5 in Q30 for x in Q28: q_pow_abs_q30 at eta = 1.5 without log2 / exp2 */
int64_t q_pow15_abs_q30(int32_t x_q28);

/* 2^63 / d for d in [2^31, 2^32), from below: 2^63/d - 2 < result < 2^63/d (a Q32 reciprocal of
 * d 2^-31 in [1, 2)); one 32-bit division and three 32x32 products, no 64-bit division; inline,
 * ~15 Cortex-M4 instructions that a call would add to */
static inline uint32_t q_recip_u32(uint32_t d)
{
    /* issue 12 item 4, fourth round: a reciprocal instead of a 64-bit division (__aeabi_ldivmod,
     * ~65 Cortex-M4 instructions; the M4 divides only 32 by 32 bits). Seed from the 32-bit divider
     * on d's top 16 bits, rounded up so that the seed stays below: r0 = 2^63/d (1 - y),
     * 0 <= y < 2^-14; then r0 (1 + y + y^2), the series of 1/(1 - y) to its third term, leaves
     * y^3 < 2^-42 and the truncations (each down): 2^63/d - 2 < r < 2^63/d (tests/test_fw_qmath.py
     * holds every d at the 2^15 seed boundaries and a random sample to it) */
    uint32_t r0 = (0xffffffffu / ((d >> 16) + 1u)) << 15;
    uint64_t e = ((uint64_t)1 << 63) - (uint64_t)d * r0;    /* 2^63 y, in [0, 2^49) */
    uint32_t y = (uint32_t)(e >> 17);                      /* y in Q46, < 2^32 */
    uint32_t y2 = (uint32_t)(((uint64_t)y * y) >> 46);     /* y^2 in Q46 */
    return r0 + (uint32_t)(((uint64_t)r0 * (y + y2)) >> 46);
}

/* floor(n / d) for d != 0 and n / d < 2^32 (n's high word below d): the 64-by-32 long division
 * in two 16-bit quotient digits, each from one 32-bit division and at most two corrections
 * (Hacker's Delight, 2nd ed., Fig. 9-3, divlu). Exact: the same quotient as C's `/`, which on a
 * 32-bit target is a library call (__aeabi_uldivmod, ~65 Cortex-M4 instructions: issue 12 item
 * 4, fifth round). Normalising d to its top bit makes each digit's estimate from d's top 16 bits
 * at most 2 too large; n's high word < d keeps n 2^s within 64 bits. */
static inline uint32_t q_udiv_u64_u32_soft(uint64_t n, uint32_t d)
{
    unsigned s = q_clz32(d);
    d <<= s;
    n <<= s;
    const uint32_t dh = d >> 16, dl = d & 0xffffu;
    const uint32_t nh = (uint32_t)(n >> 32), n1 = (uint32_t)n >> 16, n0 = (uint32_t)n & 0xffffu;
    uint32_t q1 = nh / dh, r = nh - q1 * dh;
    /* q1 < 2^16 is tested first, so q1 dl < 2^32; r < 2^16 keeps r 2^16 + n1 within 32 bits */
    while (q1 > 0xffffu || q1 * dl > ((r << 16) | n1)) {
        q1--;
        r += dh;
        if (r > 0xffffu) {
            break;
        }
    }
    const uint32_t n21 = (nh << 16) + n1 - q1 * d;     /* the remainder < d: mod 2^32 is exact */
    uint32_t q0 = n21 / dh;
    r = n21 - q0 * dh;
    while (q0 > 0xffffu || q0 * dl > ((r << 16) | n0)) {
        q0--;
        r += dh;
        if (r > 0xffffu) {
            break;
        }
    }
    return (q1 << 16) + q0;
}

/* num / den truncated towards 0 for den >= 1, as C's `/`, on a 32-bit target: the 32-bit
 * divider where both operands fit, the long division above where den and the quotient do, the
 * library's 64-bit division (__aeabi_ldivmod, ~65 Cortex-M4 instructions) only beyond. Compiled
 * everywhere, so that the tests hold it against Python's integers on the build machine too */
static inline int64_t q_div_s64_32bit(int64_t num, int64_t den)
{
    const uint64_t a = num < 0 ? (uint64_t)0 - (uint64_t)num : (uint64_t)num;
    int64_t q;
    if (den > (int64_t)UINT32_MAX || (a >> 32) >= (uint64_t)den) {
        return num / den;
    } else if ((a >> 32) == 0u) {
        q = (int64_t)((uint32_t)a / (uint32_t)den);
    } else {
        q = (int64_t)q_udiv_u64_u32_soft(a, (uint32_t)den);
    }
    return num < 0 ? -q : q;
}

/* num / den truncated towards 0, den >= 1: the native division where the target has a 64-bit
 * divider (one instruction on x86-64 and AArch64), q_div_s64_32bit on a 32-bit one (issue 12
 * item 4, fifth round). The same quotient either way: `make pil` holds the Cortex-M4's against
 * the x86-64's bit for bit, tests/test_fw_qmath.py both paths against Python's integers. */
static inline int64_t q_div_s64(int64_t num, int64_t den)
{
#if UINTPTR_MAX > 0xffffffffu
    return num / den;
#else
    return q_div_s64_32bit(num, den);
#endif
}

/* round(a * b / c) on unsigned 64-bit operands with a 128-bit intermediate; *ovf set (and the
 * result undefined) when c == 0 or the quotient does not fit in int64. Load-time only. */
uint64_t q_umuldiv(uint64_t a, uint64_t b, uint64_t c, bool *ovf);

#endif
