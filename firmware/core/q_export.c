/* q_export.c - out-of-line copies of the q.h / qmath.h primitives for the cffi tests. */
#include "blocks.h"
#include "q.h"
#include "qmath.h"

int32_t jfw_q_sadd(int32_t a, int32_t b) { return q_sadd(a, b); }
int32_t jfw_q_ssub(int32_t a, int32_t b) { return q_ssub(a, b); }
int32_t jfw_q_smul(int32_t a, int32_t b, uint32_t s)
{
    return (s >= 1u && s <= 62u) ? q_smul(a, b, s) : 0;
}
int32_t jfw_q_sabs(int32_t a) { return q_sabs(a); }
int32_t jfw_q_sneg(int32_t a) { return q_sneg(a); }
int32_t jfw_q_log2_q24(uint64_t v, uint32_t frac) { return q_log2_q24(v, frac <= 62u ? frac : 62u); }
int64_t jfw_q_exp2_q24(int32_t y_q24, uint32_t out_frac) { return q_exp2_q24(y_q24, out_frac <= 62u ? out_frac : 62u); }
int64_t jfw_q_pow_abs_q30(int32_t x_q28, int32_t eta_q24) { return q_pow_abs_q30(x_q28, eta_q24); }
int64_t jfw_q_pow15_abs_q30(int32_t x_q28) { return q_pow15_abs_q30(x_q28); }
uint32_t jfw_q_recip_u32(uint32_t d) { return d >= 0x80000000u ? q_recip_u32(d) : 0u; }
/* outside their domains 0, not undefined behaviour: the tests probe the domains' edges */
uint32_t jfw_q_udiv_u64_u32_soft(uint64_t n, uint32_t d)
{
    return (d != 0u && (n >> 32) < d) ? q_udiv_u64_u32_soft(n, d) : 0u;
}
int64_t jfw_q_div_s64_32bit(int64_t num, int64_t den)
{
    return (den >= 1 && num != INT64_MIN) ? q_div_s64_32bit(num, den) : 0;
}
