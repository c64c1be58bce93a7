/* pll.c - ARCHITECTURE.md steps 1-2: encoder count to angle, PLL velocity estimate.
 *
 * The tracking loop (as ODrive's encoder estimator) is used instead of a difference quotient
 * because a 14-bit count differenced at 1 kHz has a velocity LSB of 0.38 rad/s; the loop averages
 * that over ~1/bw. Its states are int64 Q40: at bw = 200 rad/s the per-step corrections are
 * ~1e-7 of an encoder count, which a Q24 angle could not accumulate.
 */
#include "blocks.h"
#include "q.h"

int64_t jfw_enc_theta_q40(const jfw_config_t *cfg, int32_t count)
{
    /* |count| <= count_max keeps |count * rad_per_count_q48| <= 127 * 2^48 < 2^55 */
    return q_rshr64((int64_t)count * cfg->rad_per_count_q48, 8);
}

#define PLL_VEL_LIM_Q40 ((int64_t)1 << 49)   /* +-512 rad/s, the omega format's range */

int32_t jfw_pll_update(const jfw_config_t *cfg, jfw_state_t *st, int64_t theta_q40,
                       int32_t *omega_pd_q22)
{
    if (!st->started) {
        st->pll_pos_q40 = theta_q40;
        st->pll_vel_q40 = 0;
        st->pll_vel_q22 = 0;
        *omega_pd_q22 = 0;
        return 0;
    }
    /* pos += Ts vel: Q36 * Q22 = Q58 -> Q40 (vel rounded to Q22 first: 1e-10 rad per step) */
    int32_t vel_q22 = st->pll_vel_q22;   /* q_sat32(q_rshr64(pll_vel_q40, 18)), from the last step */
    st->pll_pos_q40 += q_rshr64((int64_t)cfg->ts_q36 * vel_q22, 18);
    /* e in Q32 (+-0.5 rad = +-1300 counts of tracking error before it clips) */
    int32_t e_q32 = q_sat32(q_rshr64(theta_q40 - st->pll_pos_q40, 8));
    st->pll_pos_q40 += q_rshr64((int64_t)cfg->pll_g1_q30 * e_q32, 22);   /* Q62 -> Q40 */
    st->pll_vel_q40 = q_clamp64(st->pll_vel_q40 + q_rshr64((int64_t)cfg->pll_g2_q16 * e_q32, 8),
                                -PLL_VEL_LIM_Q40, PLL_VEL_LIM_Q40);      /* Q48 -> Q40 */
    int32_t omega_obs = q_sat32(q_rshr64(st->pll_vel_q40, 18));
    st->pll_vel_q22 = omega_obs;          /* issue 12 item 4, fourth round: kept, not rounded again */
    /* The integrator state lags by 2a/bw under an acceleration a: fine for the observer (its own
     * lag 1/L is as long), too late for the Kd term. vel + 2 bw e, the derivative of the position
     * estimate, has no steady lag (ARCHITECTURE.md step 2). Q16 * Q32 = Q48 -> Q22. */
    *omega_pd_q22 = q_sat32((int64_t)omega_obs + q_rshr64((int64_t)cfg->pll_kp_q16 * e_q32, 26));
    return omega_obs;
}
