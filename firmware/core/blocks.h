/* blocks.h - the blocks of jfw_step, one function each, exported so the cffi tests can drive
 * them alone against a double reference. Not part of the seam (jointfw.h). */
#ifndef JFW_BLOCKS_H
#define JFW_BLOCKS_H

#ifndef JFW_CDEF
#include <stdbool.h>
#include <stdint.h>
#include "jointfw.h"
#endif

/* step 1: encoder count -> angle, rad Q40 (PLL precision) */
int64_t jfw_enc_theta_q40(const jfw_config_t *cfg, int32_t count);
/* step 2: PLL velocity estimator; updates st->pll_*; returns omega_obs (the integrator state,
 * for the observer) and writes omega_pd (vel + 2 bw e, for the PD), both rad/s Q22 */
int32_t jfw_pll_update(const jfw_config_t *cfg, jfw_state_t *st, int64_t theta_q40,
                       int32_t *omega_pd_q22);
/* eq. (4): sig(omega) in Q30 */
int32_t jfw_sigmoid_q30(const jfw_config_t *cfg, int32_t omega_q22);
/* exp(-V^-mu |omega|^mu) of eq. (3), Q30 */
int32_t jfw_stribeck_exp_q30(const jfw_config_t *cfg, int32_t omega_q22);
/* eq. (3): friction torque, Nm Q16 */
int32_t jfw_friction_q16(const jfw_config_t *cfg, int32_t omega_q22);
/* step 3, eqs. (10)-(12): updates st->p_obs_q40; returns r_k, Nm Q16 */
int32_t jfw_observer_update(const jfw_config_t *cfg, jfw_state_t *st, int32_t omega_q22);
/* step 3b (mode PD_VS_DOB, issue 11): the disturbance observer on the tracking error, (10)-(12)
 * with v = u - tau_ff and w - w_r; updates st->dob_p_q40, st->dob_active; returns d^_k, Nm Q16,
 * within +-tau_max */
int32_t jfw_dob_update(const jfw_config_t *cfg, jfw_state_t *st, int32_t omega_q22, int32_t vel_ref_q22);
/* eq. (14): alpha(d) = k1 d + k3 d^3, d deg Q28 with |d| <= 2 deg; Nm Q16 */
int64_t jfw_alpha_q16(const jfw_config_t *cfg, int64_t d_q28);
/* step 4, eqs. (13)-(16): updates *x_q28, *delta_q28; returns D~_k, deg Q28 */
int32_t jfw_vs_update(const jfw_config_t *cfg, int32_t *x_q28, int32_t *delta_q28, int32_t r_q16);
/* the same, and *iterations (if not NULL) = the iterations of the solve (0 .. JFW_VS_MAX_ITER);
 * kept, if not NULL, holds w alpha(*delta) + (1-w) beta(*x), k3 (*delta)^2 and k3 (*x)^2 on entry
 * (the step keeps them in its state) and is updated with them; NULL: evaluated here */
int32_t jfw_vs_update_iter(const jfw_config_t *cfg, int32_t *x_q28, int32_t *delta_q28, int32_t r_q16,
                           uint8_t *iterations, jfw_vs_kept_t *kept);
/* step 5, (17)/(26)/(27) + saturation: u, Nm Q16 (PD_VS_DOB: as PD_VS, the step passes
 * tau_ff + d^ as tau_ff) */
int32_t jfw_control_law(const jfw_config_t *cfg, uint8_t mode, int32_t pos_ref_q24,
                        int32_t theta_q24, int32_t vel_ref_q22, int32_t omega_q22,
                        int32_t torsion_q28, int32_t tau_ff_q16, uint8_t *saturated);

/* fixed-point primitives, wrapped for the tests (the core uses the inline versions in q.h) */
int32_t jfw_q_sadd(int32_t a, int32_t b);
int32_t jfw_q_ssub(int32_t a, int32_t b);
int32_t jfw_q_smul(int32_t a, int32_t b, uint32_t s);
int32_t jfw_q_sabs(int32_t a);
int32_t jfw_q_sneg(int32_t a);
int32_t jfw_q_log2_q24(uint64_t v, uint32_t frac);
int64_t jfw_q_exp2_q24(int32_t y_q24, uint32_t out_frac);
int64_t jfw_q_pow_abs_q30(int32_t x_q28, int32_t eta_q24);
int64_t jfw_q_pow15_abs_q30(int32_t x_q28);
uint32_t jfw_q_recip_u32(uint32_t d);
uint32_t jfw_q_udiv_u64_u32_soft(uint64_t n, uint32_t d);
int64_t jfw_q_div_s64_32bit(int64_t num, int64_t den);

/* jfw_step is compiled with every call in it inlined where the compiler can (GCC's and clang's
 * flatten; across the blocks' files only with link-time optimisation, as the Cortex-M4 image is
 * built): the blocks' calls, with the control law's nine arguments, were ~25 of a joint step's
 * ~1,020 Cortex-M4 instructions (issue 12 item 4, fifth round). Other compilers: no attribute. */
#if defined(__GNUC__) || defined(__clang__)
#define JFW_FLATTEN __attribute__((flatten))
#else
#define JFW_FLATTEN
#endif

#endif
