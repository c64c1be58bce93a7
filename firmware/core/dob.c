/* dob.c - mode PD_VS_DOB (issue 11 item 5): the motor-side disturbance observer, ARCHITECTURE.md
 * step 3b. It is the generalized-momentum observer of eqs. (10)-(12) moved from the motor's
 * momentum to the momentum of its tracking error (FIXED_POINT.md "Disturbance observer"):
 *     J (dw - dw_r)/dt = v - d,   v = u - tau_ff   (the torque beyond the host's feed-forward)
 *     dp/dt = v - d^,   d^ = L_d (p - J (w - w_r))   so that  dd^/dt + L_d d^ = L_d d   (cf. 12)
 * d collects every torque the feed-forward did not plan: friction and inertia errors, the joint
 * torque's error from a wrong link model. The step adds d^ to tau_ff.
 * No anti-windup logic is needed beyond the clamps: v is formed from the torque actually applied
 * (saturated, delayed by d periods), so d^ estimates a physical torque whether or not u was
 * clipped, and nothing integrates the tracking error itself.
 * Formats as observer.c: p int64 Q40 (L_d multiplies its resolution), d^ Nm Q16.
 */
#include "blocks.h"
#include "q.h"

#define P_LIM_Q40 ((int64_t)1 << 56)   /* +-65536 N m s: keeps every product below 2^63 */

int32_t jfw_dob_update(const jfw_config_t *cfg, jfw_state_t *st, int32_t omega_q22, int32_t vel_ref_q22)
{
    int32_t dw_q22 = q_ssub(omega_q22, vel_ref_q22);
    int64_t jw_q40 = q_rshr64((int64_t)cfg->j_q24 * dw_q22, 6);          /* Q46 -> Q40 */
    if (!st->dob_active) {
        st->dob_p_q40 = jw_q40;            /* d^ starts at 0: no bump when the mode switches on */
    } else {
        /* the torque applied during the last period, less the feed-forward it carried */
        int32_t v = q_ssub(st->u_hist_q16[cfg->delay], st->tff_hist_q16[cfg->delay]);
        int32_t sum = q_ssub(v, st->dob_prev_q16);
        st->dob_p_q40 = q_clamp64(st->dob_p_q40 + q_rshr64((int64_t)cfg->ts_q36 * sum, 12),
                                  -P_LIM_Q40, P_LIM_Q40);
    }
    st->dob_active = 1;
    int32_t diff_q24 = q_sat32(q_rshr64(st->dob_p_q40 - jw_q40, 16));     /* +-128 N m s */
    int64_t d = q_rshr64((int64_t)cfg->dob_l_q16 * diff_q24, 24);         /* Q40 -> Q16 */
    /* beyond tau_max the estimate could not be applied anyway; the clamp keeps d^_{k-1} in the
     * integrand a torque the drive can give */
    return (int32_t)q_clamp64(d, -(int64_t)cfg->tau_max_q16, cfg->tau_max_q16);
}
