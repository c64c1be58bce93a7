/* friction.c - motor friction, eqs. (3)-(4):
 *     f(w) = sig(w) (Fc + Fs exp(-V^-mu |w|^mu)) + B w,   sig(w) = 2/(1+exp(-gamma w)) - 1.
 * sig is odd, so it is computed on |w| as (1 - E)/(1 + E), E = exp(-gamma |w|) = 2^(-gamma log2e |w|),
 * which never overflows. V^-mu |w|^mu = 2^(-mu log2 V + mu log2 |w|) for any mu != 0: the
 * exponent is formed in the log domain, so mu = -2 (Table II) is no special case.
 */
#include "blocks.h"
#include "q.h"
#include "qmath.h"

#define ONE_Q30 ((int64_t)1 << 30)
#define LOG2E_Q30 ((int64_t)1549082005)          /* log2(e) * 2^30 */
#define Q24_INT(n) ((int64_t)(n) * (1 << 24))

static int64_t abs_omega(int32_t omega_q22)
{
    return omega_q22 < 0 ? -(int64_t)omega_q22 : (int64_t)omega_q22;
}

static int32_t sigmoid_q30(const jfw_config_t *cfg, int32_t omega_q22)
{
    int64_t a = abs_omega(omega_q22);
    /* gamma log2e |w|: Q16 * Q22 = Q38 -> Q24 */
    int64_t z = q_rshr64((int64_t)cfg->gamma_log2e_q16 * a, 14);
    int64_t s;
    if (z >= Q24_INT(32)) {
        s = ONE_Q30;                                 /* E < 2^-32: below half an LSB of Q30 */
    } else {
        int64_t e = q_exp2_q24((int32_t)-z, 30u);    /* (0, 2^30] */
        /* (1 - E) / (1 + E) rounded: the quotient <= 2^30 and the divisor in (2^30, 2^31] */
        s = q_div_s64(q_lsh64(ONE_Q30 - e, 30) + (ONE_Q30 + e) / 2, ONE_Q30 + e);
    }
    return (int32_t)(omega_q22 < 0 ? -s : s);
}

/* eq. (3)'s exp(-V^-mu |w|^mu) at mu = -2 (Table II): exp(-(V/|w|)^2) = 2^-(k^2), k = V sqrt(log2 e) / |w| from one reciprocal
 * of |w| (issue 12 item 4, fourth round: log2 and exp2 of the general path were ~1/5 of a moving
 * joint's step on Cortex-M4). k is Q29 (< 2^32: k < sqrt(32) above w0), k^2 a Q30 exponent, so
 * no Q24 rounding of t: 2^63/m (2^-31 relative), c_m (2^-31) and k's rounding (half an LSB of
 * Q29) move exp(-t) by < 2 LSB(Q30), exp2 by 1.85 */
static int32_t stribeck_exp_m2_q30(const jfw_config_t *cfg, uint32_t a)
{
    if (a <= (uint32_t)cfg->stribeck_w0_q22) {
        return 0;                   /* (V/w)^2 log2 e >= 32: below half an LSB of Q30; w = 0 too */
    }
    unsigned n = q_clz32(a);
    int32_t sh = cfg->stribeck_k_sh - (int32_t)n;          /* >= 31 above w0 */
    if (sh > 63) {
        return (int32_t)ONE_Q30;                           /* k < 2^-30: exp(-t) rounds to 1 */
    }
    uint64_t p = (uint64_t)cfg->stribeck_c_m * q_recip_u32(a << n);
    uint32_t k_q29 = (uint32_t)(((p >> (sh - 1)) + 1u) >> 1);
    uint64_t k2 = (uint64_t)k_q29 * k_q29;                 /* Q58 */
    int64_t arg_q30 = (int64_t)(((k2 >> 27) + 1u) >> 1);   /* t log2 e, Q30, < 2^36 */
    if (arg_q30 >= (int64_t)32 << 30) {
        return 0;
    }
    return (int32_t)q_exp2_q30(-arg_q30, 30u);
}

static int32_t stribeck_exp_q30(const jfw_config_t *cfg, int32_t omega_q22)
{
    int64_t a = abs_omega(omega_q22);
    if (cfg->mu_is_m2) {
        return stribeck_exp_m2_q30(cfg, (uint32_t)a);
    }
    if (a == 0) {
        return cfg->mu_q24 < 0 ? 0 : (int32_t)ONE_Q30;   /* the limits of |w|^mu at 0 */
    }
    int64_t lw = q_log2_u32_q24((uint32_t)a, 22u);                 /* log2 |w|, [-22, 9] */
    int64_t lt = cfg->stribeck_lc_q24 + q_rshr64((int64_t)cfg->mu_q24 * lw, 24);
    if (lt >= Q24_INT(7)) {
        return 0;                  /* t >= 128: exp(-t) < 2^-184 */
    }
    if (lt < Q24_INT(-40)) {
        return (int32_t)ONE_Q30;  /* t < 2^-40: 1 - t rounds to 1 */
    }
    int64_t t_q24 = q_exp2_q24((int32_t)lt, 24u);    /* < 2^31 */
    int64_t arg = q_rshr64(t_q24 * LOG2E_Q30, 30);   /* t log2 e, Q24 */
    if (arg >= Q24_INT(32)) {
        return 0;
    }
    return (int32_t)q_exp2_q24((int32_t)-arg, 30u);
}

/* the blocks for the tests; jfw_friction_q16 calls the static ones, which the compiler may inline
 * (issue 12 item 4, fourth round: an exported function called in its own file stays a call in
 * the -fPIC x86-64 library, ~20 instructions per step) */
int32_t jfw_sigmoid_q30(const jfw_config_t *cfg, int32_t omega_q22)
{
    return sigmoid_q30(cfg, omega_q22);
}

int32_t jfw_stribeck_exp_q30(const jfw_config_t *cfg, int32_t omega_q22)
{
    return stribeck_exp_q30(cfg, omega_q22);
}

int32_t jfw_friction_q16(const jfw_config_t *cfg, int32_t omega_q22)
{
    if (omega_q22 == 0) {
        return 0;          /* sig(0) = 0 and B 0 = 0: a joint at rest skips the exponentials */
    }
    int64_t sig = sigmoid_q30(cfg, omega_q22);
    int64_t es = stribeck_exp_q30(cfg, omega_q22);
    int64_t c = (int64_t)cfg->fc_q16 + q_rshr64((int64_t)cfg->fs_q16 * es, 30);   /* < 2^32 */
    /* magnitude on |w|, sign last: f stays exactly odd under the round-half-up rule */
    int64_t asig = q_abs64(sig);
    /* sig = 1 (gamma |w| log2 e >= 32: |w| > 0.044 rad/s at Table II) leaves c itself, exactly:
     * no 64-bit product (issue 12 item 4, fourth round) */
    int64_t fm = asig == ONE_Q30 ? c : q_rshr64(asig * c, 30);                     /* (3), Q16 */
    int64_t fv = q_rshr64((int64_t)cfg->b_q16 * abs_omega(omega_q22), 22);         /* B |w| */
    return q_sat32(omega_q22 < 0 ? -(fm + fv) : fm + fv);
}
