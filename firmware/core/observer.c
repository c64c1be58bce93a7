/* observer.c - ARCHITECTURE.md step 3: generalized-momentum observer, eqs. (10)-(12),
 *     dp~/dt = u - f(w) - r,   r = L (p~ - J w),   so that  dr/dt + L r = L tau   (12).
 * p~ is int64 Q40 because r = L (p~ - J w) multiplies its resolution by L: at L = 100 a Q24 p~
 * alone would already be 6e-6 Nm, and the Euler increments Ts (u - f - r) are ~1e-3 Nm s.
 */
#include "blocks.h"
#include "q.h"

#define P_LIM_Q40 ((int64_t)1 << 56)   /* +-65536 N m s: keeps every product below 2^63 */

int32_t jfw_observer_update(const jfw_config_t *cfg, jfw_state_t *st, int32_t omega_q22)
{
    if (!st->started) {
        st->p_obs_q40 = q_rshr64((int64_t)cfg->j_q24 * omega_q22, 6);   /* p~_0 = J w_0 */
    } else {
        int32_t u_app = st->u_hist_q16[cfg->delay];    /* applied during the last period */
        int32_t f = jfw_friction_q16(cfg, st->omega_prev_q22);
        int32_t sum = q_sat32((int64_t)u_app - f - st->r_prev_q16);
        /* explicit Euler of (10): Ts * sum, Q36 * Q16 = Q52 -> Q40 */
        st->p_obs_q40 = q_clamp64(st->p_obs_q40 + q_rshr64((int64_t)cfg->ts_q36 * sum, 12),
                                  -P_LIM_Q40, P_LIM_Q40);
    }
    int64_t jw_q40 = q_rshr64((int64_t)cfg->j_q24 * omega_q22, 6);       /* Q46 -> Q40 */
    int32_t diff_q24 = q_sat32(q_rshr64(st->p_obs_q40 - jw_q40, 16));    /* +-128 N m s */
    return q_sat32(q_rshr64((int64_t)cfg->l_q16 * diff_q24, 24));        /* (11): Q40 -> Q16 */
}
