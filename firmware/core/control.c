/* control.c - ARCHITECTURE.md step 5: the control law and the torque saturation.
 *   FF_ONLY: u = tau_ff;  PD (26): u = Kp e + Kd de + tau_ff;
 *   PD_VS (27) with the virtual-sensor term of (17): u = Kp (e + D~ pi/180) + Kd de + tau_ff;
 *   PD_VS_DOB (issue 11): the law of PD_VS with the gains Kp + J w_c^2, Kd + 2 J w_c (params.c);
 *   the step passes tau_ff + d^ (dob.c) as tau_ff, so the estimate is saturated with the rest.
 * The sum is formed in Q32 int64 (each term < 2^57) and rounded once to Q16: a per-term rounding
 * would cost up to 1.5 LSB.
 */
#include "blocks.h"
#include "q.h"

#define DEG2RAD_Q32 ((int64_t)74961321)   /* pi/180 * 2^32 */

int32_t jfw_control_law(const jfw_config_t *cfg, uint8_t mode, int32_t pos_ref_q24,
                        int32_t theta_q24, int32_t vel_ref_q22, int32_t omega_q22,
                        int32_t torsion_q28, int32_t tau_ff_q16, uint8_t *saturated)
{
    int64_t u;
    if (mode == JFW_MODE_FF_ONLY) {
        u = tau_ff_q16;
    } else {
        int64_t e = (int64_t)pos_ref_q24 - theta_q24;
        if (mode == JFW_MODE_PD_VS || mode == JFW_MODE_PD_VS_DOB) {
            e += q_rshr64((int64_t)torsion_q28 * DEG2RAD_Q32, 36);      /* deg Q28 -> rad Q24 */
        }
        int32_t e32 = q_sat32(e);                                         /* +-128 rad */
        int32_t de32 = q_sat32((int64_t)vel_ref_q22 - omega_q22);
        const bool dob = mode == JFW_MODE_PD_VS_DOB;
        int32_t kp = dob ? cfg->kp_dob_q20 : cfg->kp_q20;
        int32_t kd = dob ? cfg->kd_dob_q20 : cfg->kd_q20;
        int64_t acc_q32 = q_rshr64((int64_t)kp * e32, 12)                 /* Q44 -> Q32 */
                        + q_rshr64((int64_t)kd * de32, 10)                /* Q42 -> Q32 */
                        + q_lsh64(tau_ff_q16, 16);
        u = q_rshr64(acc_q32, 16);
    }
    const int64_t lim = cfg->tau_max_q16;
    *saturated = (uint8_t)(u > lim || u < -lim);
    return (int32_t)q_clamp64(u, -lim, lim);
}
