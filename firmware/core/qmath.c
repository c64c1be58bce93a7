/* qmath.c - log2 / exp2 on Q30 mantissas: 64-entry tables and short polynomials, generated with
 * their error check by firmware/tools/gen_poly.py (core/qmath_tables.h).
 *
 * log2: v = 2^n * m, m in [1, 2): n from the leading zero count; m = c_j (1 + u) with c_j the
 * centre of m's 1/64 interval, u = m / c_j - 1 (one multiplication by the table's 1/c_j) within
 * +-1/128, log2(m) = -log2(1/c_j) + log2(1 + u), log2(1+u) of degree 4. |error| <= 1.6e-9 before
 * the final rounding to Q24 (LSB 6e-8).
 * exp2: y = n + f, f = j/64 + r, 2^f = 2^(j/64) 2^r with 2^r of degree 3 on [0, 1/64), |error|
 * <= 1.9e-9 (Q30), then shifted by n. Before issue 12 item 4 these were degree-11 and degree-7
 * polynomials on [0, 1) (12 and 8 multiply-adds, 3.8e-9 and 2.5e-9): the tables (768 bytes of
 * ROM) take 5 and 4 multiplies, and are more accurate. |x|^eta = 2^(eta log2|x|) keeps the
 * logarithm in Q30 (not rounded to Q24 first).
 */
#include "qmath.h"

#include "q.h"
#include "qmath_tables.h"

static int64_t horner_q30(const int32_t *c, unsigned deg, int32_t t_q30)
{
    /* |t| < 2^30 and every partial sum that is multiplied again is below 0.73 * 2^31
     * (gen_poly.py checks it): the products are 32x32->64 (one SMULL on Cortex-M4) and the
     * sums stay int32; the last one is int64 */
    int32_t acc = c[deg];
    for (unsigned i = deg - 1u; i > 0u; i--) {
        acc = (int32_t)(q_rshr64((int64_t)acc * t_q30, 30) + c[i]);
    }
    return q_rshr64((int64_t)acc * t_q30, 30) + c[0];
}

static unsigned clz64(uint64_t v)   /* v != 0 */
{
#if defined(__GNUC__) || defined(__clang__)
    return (unsigned)__builtin_clzll(v);
#else
    unsigned n = 0;
    while (!(v & 0x8000000000000000u)) { v <<= 1; n++; }
    return n;
#endif
}

/* log2(2^n m 2^-frac) in Q30 for the mantissa m in [2^30, 2^31) (Q30) */
static int64_t log2_mant_q30(unsigned n, uint32_t m, unsigned frac)
{
    unsigned j = (unsigned)(m >> (30u - QM_TBITS)) & ((1u << QM_TBITS) - 1u);
    /* m / c_j - 1: m < 2^31 and 1/c_j < 2^30 in Q30, so the product is < 2^61; |u| < 2^23 */
    int32_t u = (int32_t)(q_rshr64((int64_t)m * LOG2_INV_Q30[j], 30) - ((int64_t)1 << 30));
    int64_t lm = (int64_t)LOG2_C_Q30[j] + horner_q30(LOG2_1P_Q30, QM_LOG2_DEG, u);
    int64_t ip = (int64_t)n - (int64_t)frac;          /* in [-62, 63] */
    return q_lsh64(ip, 30) + lm;
}

/* log2(v 2^-frac) in Q30 for v != 0: q_log2_q24 rounds it to Q24; |x|^eta uses it whole. The
 * mantissa keeps 30 bits below the leading one: the bits dropped cost < 1.4e-9 in log2 */
static int64_t log2_q30(uint64_t v, unsigned frac)
{
    unsigned n = 63u - clz64(v);
    return log2_mant_q30(n, (uint32_t)(n >= 30u ? v >> (n - 30u) : v << (30u - n)), frac);
}

/* the same for a 32-bit v (the callers in the control period: |omega|, |x|): 32-bit shifts and
 * leading-zero count, which Cortex-M4 has as single instructions, not their 64-bit sequences */
static int64_t log2_u32_q30(uint32_t v, unsigned frac)
{
    unsigned n = 31u - q_clz32(v);
    return log2_mant_q30(n, n >= 30u ? v >> (n - 30u) : v << (30u - n), frac);
}

int32_t q_log2_q24(uint64_t v, unsigned frac)
{
    if (v == 0u) {
        return Q_LOG2_NEG_INF;
    }
    return q_sat32(q_rshr64(log2_q30(v, frac), 6));   /* ip 2^30 is a multiple of 2^6: exact */
}

int32_t q_log2_u32_q24(uint32_t v, unsigned frac)
{
    if (v == 0u) {
        return Q_LOG2_NEG_INF;
    }
    return q_sat32(q_rshr64(log2_u32_q30(v, frac), 6));
}

/* 2^(y 2^-30) as Q(out_frac) for |y| < 2^61: q_exp2_q24 on y_q24 2^6, |x|^eta and the Stribeck
 * term at mu = -2 on their Q30 exponents */
static int64_t exp2_q30(int64_t y_q30, unsigned out_frac)
{
    int32_t n = (int32_t)(y_q30 >> 30);                /* floor */
    int32_t f30 = (int32_t)(y_q30 - q_lsh64(n, 30));   /* [0, 2^30) */
    unsigned j = (unsigned)f30 >> (30u - QM_TBITS);
    int32_t r = f30 & (((int32_t)1 << (30u - QM_TBITS)) - 1);   /* [0, 2^24): r < 1/64 */
    /* 2^(j/64) < 2^31 times 2^r < 1.011 * 2^30: < 2^62; m in [2^30, 2^31] */
    int64_t m = q_rshr64((int64_t)EXP2_T_Q30[j] * horner_q30(EXP2_P_Q30, QM_EXP2_DEG, r), 30);
    int32_t sh = n + (int32_t)out_frac - 30;
    if (sh >= 0) {
        if (sh > 31) {
            return INT64_MAX;                 /* m < 2^32 so m 2^sh < 2^63 for sh <= 31 */
        }
        return q_lsh64(m, (unsigned)sh);
    }
    if (sh < -32) {
        return 0;
    }
    return q_rshr64(m, (unsigned)-sh);
}

int64_t q_exp2_q30(int64_t y_q30, unsigned out_frac)
{
    return exp2_q30(y_q30, out_frac);
}

int64_t q_exp2_q24(int32_t y_q24, unsigned out_frac)
{
    return exp2_q30(q_lsh64(y_q24, 6), out_frac);
}

int64_t q_pow_abs_q30(int32_t x_q28, int32_t eta_q24)
{
    if (x_q28 == 0) {
        return 0;
    }
    uint64_t ax = (uint64_t)(x_q28 < 0 ? -(int64_t)x_q28 : (int64_t)x_q28);
    /* eta log2|x| from the Q30 logarithm (issue 12 item 4: rounding log2 to Q24 first was most of
     * the error, 0.5 LSB(Q24) times eta): |log2|x|| <= 28 and eta <= 16, so < 2^62.8 in Q54 */
    int64_t l = log2_u32_q30((uint32_t)ax, 28u);       /* [-28, 3]; |x_q28| <= 2^31 */
    int64_t e = q_rshr64((int64_t)eta_q24 * l, 24);    /* Q30 */
    if (e < -(int64_t)40 * ((int64_t)1 << 30)) {
        return 0;        /* below 2^-40: 0 in Q30 */
    }
    if (e > (int64_t)31 * ((int64_t)1 << 30)) {
        return INT64_MAX;
    }
    return exp2_q30(e, 30u);
}

/* round(a b 2^-s) for a b < 2^63 - 2^(s-1): one UMULL on Cortex-M4 */
static uint64_t umul_rshr(uint32_t a, uint32_t b, unsigned s)
{
    return ((uint64_t)a * b + ((uint64_t)1 << (s - 1u))) >> s;
}

/* r (3 - m r^2) / 2 in Q31 for m in Q30: r^2 < 2^32 and m r^2 ~ 2^31 (Q31) while r is within
 * 1e-2 of 1/sqrt(m), so every term is uint32 */
static uint32_t rsqrt_newton(uint32_t m, uint32_t r)
{
    uint32_t h = (3u << 30) - ((uint32_t)umul_rshr(m, (uint32_t)umul_rshr(r, r, 31u), 30u) >> 1);
    return (uint32_t)umul_rshr(r, h, 31u);
}

int64_t q_pow15_abs_q30(int32_t x_q28)
{
    if (x_q28 == 0) {
        return 0;
    }
    uint32_t ax = x_q28 < 0 ? 0u - (uint32_t)x_q28 : (uint32_t)x_q28;   /* <= 2^31 */
    /* eta = 1.5 (Table II, issue 12 item 4, third round): |x|^1.5 = |x| sqrt|x|, with
     * |x| = 2^(n-28) m, m in [1, 2): 1/sqrt(m) from a degree-2 start (3e-3) and two Newton steps
     * r (3 - m r^2) / 2 (1.4e-5, then below the Q31 rounding), all on 32x32 products; ~1/4 of
     * log2 + exp2 and more accurate (gen_poly.py --check) */
    unsigned n = 31u - q_clz32(ax);
    uint32_t m = n <= 30u ? ax << (30u - n) : ax >> 1;                  /* Q30 */
    uint32_t r = (uint32_t)horner_q30(RSQRT_P_Q30, QM_RSQRT_DEG, (int32_t)(m - (1u << 30))) << 1;  /* Q31, < 2^31 */
    r = rsqrt_newton(m, r);
    r = rsqrt_newton(m, r);
    uint32_t s = (uint32_t)umul_rshr(m, r, 30u);                      /* sqrt(m), Q31, < 2^31.5 */
    if (n & 1u) {
        s = (uint32_t)umul_rshr(s, QM_SQRT2_Q30, 30u);                /* sqrt(2 m) < 2^32 */
    }
    if (n > 28u) {
        /* |x| sqrt|x| = ax 2^-28 s 2^-31 2^((n-28)/2): ax s < 2^63 */
        return (int64_t)umul_rshr(s, ax, 43u - (n >> 1));
    }
    /* |x| <= 1 deg (the hysteresis state's range): ax = m 2^(n-30) exactly, and the top word of
     * m s in [2^61, 2^63) leaves a 32-bit rounding shift by k = 42 - n - n/2 (never 1) */
    uint32_t hi = (uint32_t)(((uint64_t)m * s) >> 31);
    unsigned k = 42u - n - (n >> 1);
    if (k == 0u) {
        return hi;
    }
    return k > 32u ? 0 : (int64_t)(((hi >> (k - 1u)) + 1u) >> 1);
}

uint64_t q_umuldiv(uint64_t a, uint64_t b, uint64_t c, bool *ovf)
{
    *ovf = false;
    if (c == 0u) { *ovf = true; return 0u; }
    uint64_t al = a & 0xffffffffu, ah = a >> 32, bl = b & 0xffffffffu, bh = b >> 32;
    uint64_t p0 = al * bl, p1 = al * bh, p2 = ah * bl, p3 = ah * bh;
    uint64_t mid = (p0 >> 32) + (p1 & 0xffffffffu) + (p2 & 0xffffffffu);
    uint64_t lo = (mid << 32) | (p0 & 0xffffffffu);
    uint64_t hi = p3 + (p1 >> 32) + (p2 >> 32) + (mid >> 32);
    uint64_t half = c / 2u;                            /* round to nearest */
    lo += half;
    if (lo < half) {
        hi++;
    }
    if (hi >= c) { *ovf = true; return 0u; }          /* quotient >= 2^64 */
    uint64_t q = 0u, rem = hi;
    for (int i = 0; i < 64; i++) {                     /* restoring long division, 128 / 64 */
        uint64_t carry = rem >> 63;
        rem = (rem << 1) | (lo >> 63);
        lo <<= 1;
        q <<= 1;
        if (carry || rem >= c) { rem -= c; q |= 1u; }
    }
    if (q > (uint64_t)INT64_MAX) {
        *ovf = true;
    }
    return q;
}
