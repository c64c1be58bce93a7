/* params.c - the parameter block: names, allowed ranges, and the one-time conversion to the Q
 * formats of jfw_config_t with the derived constants. Everything here runs at load, never in
 * the control period, so it may use the exact 128-bit q_umuldiv and long divisions. */
#include <stddef.h>

#include "jointfw.h"
#include "q.h"
#include "qmath.h"

#define M 1000000LL                          /* micro-units per unit */
#define TWO_PI_Q48 1768559438007110LL        /* 2 pi * 2^48 */
#define LOG2_1E6_Q24 334396231LL             /* log2(10^6) * 2^24 */
#define LOG2E_Q40 1586259972792LL            /* log2(e) * 2^40 */
#define SQRT_LOG2E_Q50 1352343608159252LL     /* sqrt(log2 e) * 2^50 */
#define SQRT_LOG2E_32_Q40 233459798785LL      /* sqrt(log2(e) / 32) * 2^40 */

typedef struct {
    const char *name;
    int64_t min, max;                        /* inclusive, micro-units */
    bool integer;
    bool has_default;                        /* the issue-5/9 fields (21..27) */
    int64_t def;                             /* default, micro-units */
} field_t;

/* The table is include/jfw_params.def (ranges, integer flags, defaults and why each range is
 * what it is); the offsets come from the same lines, so the index and the field cannot drift. */
static const field_t FIELDS[JFW_N_PARAMS] = {
#define JFW_PARAM(name, unit, min_micro, max_micro, integer, default_micro, toml_key) \
    {#name, (min_micro), (max_micro), (integer) != 0, (default_micro) != JFW_NO_DEFAULT, \
     (default_micro) != JFW_NO_DEFAULT ? (default_micro) : 0},
#include "jfw_params.def"
#undef JFW_PARAM
};

static const size_t OFFSETS[JFW_N_PARAMS] = {
#define JFW_PARAM(name, unit, min_micro, max_micro, integer, default_micro, toml_key) \
    offsetof(jfw_params_t, name),
#include "jfw_params.def"
#undef JFW_PARAM
};
_Static_assert(JFW_N_PARAMS == 31, "JFW_API_VERSION 6 has 31 parameters: a new field is an API change");
_Static_assert(sizeof(jfw_params_t) == JFW_N_PARAMS * sizeof(int64_t), "one int64 per field");

static int64_t field_value(const jfw_params_t *p, int32_t i)
{
    return *(const int64_t *)(const void *)((const char *)p + OFFSETS[i]);
}

const char *jfw_param_name(int32_t index)
{
    return (index >= 0 && index < JFW_N_PARAMS) ? FIELDS[index].name : NULL;
}

jfw_err_t jfw_param_range(int32_t index, int64_t *min_micro, int64_t *max_micro)
{
    if (index < 0 || index >= JFW_N_PARAMS) {
        return JFW_E_PARAM_INDEX;
    }
    if (min_micro) {
        *min_micro = FIELDS[index].min;
    }
    if (max_micro) {
        *max_micro = FIELDS[index].max;
    }
    return JFW_OK;
}

bool jfw_param_default(int32_t index, int64_t *value_micro)
{
    if (index < 0 || index >= JFW_N_PARAMS || !FIELDS[index].has_default) {
        return false;
    }
    if (value_micro) {
        *value_micro = FIELDS[index].def;
    }
    return true;
}

void jfw_params_defaults(jfw_params_t *p)
{
    if (!p) {
        return;
    }
    for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
        if (FIELDS[i].has_default) {
            (void)jfw_param_set(p, i, FIELDS[i].def);
        }
    }
}

jfw_err_t jfw_param_set(jfw_params_t *p, int32_t index, int64_t value_micro)
{
    if (!p) {
        return JFW_E_INPUT_NULL;
    }
    if (index < 0 || index >= JFW_N_PARAMS) {
        return JFW_E_PARAM_INDEX;
    }
    *(int64_t *)(void *)((char *)p + OFFSETS[index]) = value_micro;
    return JFW_OK;
}

jfw_err_t jfw_param_get(const jfw_params_t *p, int32_t index, int64_t *value_micro)
{
    if (!p || !value_micro) {
        return JFW_E_INPUT_NULL;
    }
    if (index < 0 || index >= JFW_N_PARAMS) {
        return JFW_E_PARAM_INDEX;
    }
    *value_micro = field_value(p, index);
    return JFW_OK;
}

uint32_t jfw_params_crc32(const jfw_params_t *p)
{
    if (!p) {
        return 0u;
    }
    /* bit by bit, no table: it runs at 10 Hz (HEARTBEAT) and on a parameter change, 240 bytes,
     * never in the control period; 1 kB of table would cost more flash than it saves */
    uint32_t crc = 0xFFFFFFFFu;
    for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
        uint64_t v = (uint64_t)field_value(p, i);   /* two's complement, byte by byte LE */
        for (int b = 0; b < 8; b++) {
            crc ^= (uint32_t)((v >> (8 * b)) & 0xFFu);
            for (int k = 0; k < 8; k++) {
                crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
            }
        }
    }
    return crc ^ 0xFFFFFFFFu;
}

/* round(v * 2^frac / 10^6) for a value already range-checked (so it fits) */
static int64_t from_micro(int64_t v, unsigned frac)
{
    bool ovf;
    uint64_t a = (uint64_t)(v < 0 ? -v : v);
    int64_t q = (int64_t)q_umuldiv(a, (uint64_t)1 << frac, (uint64_t)M, &ovf);
    return v < 0 ? -q : q;
}

#define X_SAT_MIN_Q28 256                 /* 9.5e-7 deg */
#define FAIL(code, idx) do { if (bad_field) { *bad_field = (idx); } return (code); } while (0)

jfw_err_t jfw_params_load(jfw_config_t *cfg, const jfw_params_t *p, int32_t *bad_field)
{
    if (bad_field) {
        *bad_field = -1;
    }
    if (!cfg || !p) {
        return JFW_E_INPUT_NULL;
    }
    for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
        int64_t v = field_value(p, i);
        if (v < FIELDS[i].min || v > FIELDS[i].max) {
            FAIL(JFW_E_PARAM_RANGE, i);
        }
        if (FIELDS[i].integer && v % M != 0) {
            FAIL(JFW_E_PARAM_NOT_INTEGER, i);
        }
    }
    if (p->mu > -1000 && p->mu < 1000) {
        FAIL(JFW_E_PARAM_RANGE, 10);   /* mu != 0 */
    }

    jfw_config_t c = {0};
    bool ovf;
    c.ts_q36 = (int32_t)from_micro(p->ts_s, 36);
    c.rad_per_count_q48 = (int64_t)q_umuldiv((uint64_t)TWO_PI_Q48, (uint64_t)M,
                                             (uint64_t)p->counts_per_rev, &ovf);
    c.count_max = (int32_t)(q_lsh64(127, 48) / c.rad_per_count_q48);   /* theta within +-127 rad */

    /* PLL gains: Ts 2 bw (Q30) and Ts bw^2 (Q16), from Ts in Q60 to keep the rounding at 1e-16 */
    uint64_t ts_q60 = q_umuldiv((uint64_t)p->ts_s, (uint64_t)1 << 60, (uint64_t)M, &ovf);
    uint64_t g1 = q_umuldiv(ts_q60, 2u * (uint64_t)p->vel_bw_rad_s, (uint64_t)M << 30, &ovf);
    if (ovf || g1 >= ((uint64_t)1 << 31)) {
        FAIL(JFW_E_PARAM_DERIVED, 18);
    }
    uint64_t tsbw_q60 = q_umuldiv(ts_q60, (uint64_t)p->vel_bw_rad_s, (uint64_t)M, &ovf);
    uint64_t g2 = q_umuldiv(tsbw_q60, (uint64_t)p->vel_bw_rad_s, (uint64_t)M << 44, &ovf);
    if (ovf || g2 >= ((uint64_t)1 << 31)) {
        FAIL(JFW_E_PARAM_DERIVED, 18);
    }
    c.pll_g1_q30 = (int32_t)g1;
    c.pll_g2_q16 = (int32_t)g2;
    /* 2 bw in Q16 must stay below 2^31, i.e. bw < 16384 rad/s: the field's range says so; the
     * check stays beside the conversion it protects */
    int64_t kp_q16 = from_micro(2 * p->vel_bw_rad_s, 16);
    if (kp_q16 >= ((int64_t)1 << 31)) {
        FAIL(JFW_E_PARAM_DERIVED, 18);
    }
    /* a bandwidth so low that a gain rounds to 0 is no estimator: the PLL would never track */
    if (kp_q16 == 0 || g1 == 0) {
        FAIL(JFW_E_PARAM_DERIVED, 18);
    }
    c.pll_kp_q16 = (int32_t)kp_q16;

    /* the Euler observer: L Ts <= 1 (pole 1 - L Ts in [0, 1): no ringing of the residual) */
    if (q_umuldiv((uint64_t)p->l_per_s, (uint64_t)p->ts_s, 1u, &ovf) > (uint64_t)(M * M)) {
        FAIL(JFW_E_PARAM_DERIVED, 4);
    }

    /* the disturbance observer is the same Euler scheme: L_d Ts <= 1 */
    if (q_umuldiv((uint64_t)p->dob_l_per_s, (uint64_t)p->ts_s, 1u, &ovf) > (uint64_t)(M * M)) {
        FAIL(JFW_E_PARAM_DERIVED, JFW_PARAM_dob_l_per_s);
    }
    c.dob_l_q16 = (int32_t)from_micro(p->dob_l_per_s, 16);
    /* PD_VS_DOB's gains, in micro-units first so that the sum is checked against the Q20 range */
    uint64_t jw = q_umuldiv((uint64_t)p->j_kgm2, (uint64_t)p->dob_bw_rad_s, (uint64_t)M, &ovf);
    uint64_t jww = q_umuldiv(jw, (uint64_t)p->dob_bw_rad_s, (uint64_t)M, &ovf);
    int64_t gain_max = FIELDS[JFW_PARAM_kp_nm_per_rad].max;
    if (jww > (uint64_t)gain_max || (int64_t)jww + p->kp_nm_per_rad > gain_max ||
        2 * jw > (uint64_t)gain_max || (int64_t)(2 * jw) + p->kd_nms_per_rad > gain_max) {
        FAIL(JFW_E_PARAM_DERIVED, JFW_PARAM_dob_bw_rad_s);
    }
    c.kp_dob_q20 = (int32_t)from_micro(p->kp_nm_per_rad + (int64_t)jww, 20);
    c.kd_dob_q20 = (int32_t)from_micro(p->kd_nms_per_rad + (int64_t)(2 * jw), 20);

    c.kp_q20 = (int32_t)from_micro(p->kp_nm_per_rad, 20);
    c.kd_q20 = (int32_t)from_micro(p->kd_nms_per_rad, 20);
    c.l_q16 = (int32_t)from_micro(p->l_per_s, 16);
    c.j_q24 = (int32_t)from_micro(p->j_kgm2, 24);
    c.fc_q16 = (int32_t)from_micro(p->fc_nm, 16);
    c.fs_q16 = (int32_t)from_micro(p->fs_nm, 16);
    c.b_q16 = (int32_t)from_micro(p->b_nms_per_rad, 16);
    c.mu_q24 = (int32_t)from_micro(p->mu, 24);
    int64_t log2v_q24 = (int64_t)q_log2_q24((uint64_t)p->v_s_per_rad, 0u) - LOG2_1E6_Q24;
    int64_t lc = -q_rshr64((int64_t)c.mu_q24 * log2v_q24, 24);        /* log2 V^-mu */
    if (lc <= -((int64_t)100 << 24) || lc >= ((int64_t)100 << 24)) {
        FAIL(JFW_E_PARAM_DERIVED, 9);
    }
    c.stribeck_lc_q24 = (int32_t)lc;
    /* mu given as exactly -2 (Table II; the micro-units, as eta_is_1p5): V^-mu |w|^mu = (V/|w|)^2,
     * exp(-t) = 2^-(k^2) with k = V sqrt(log2 e) / |w|, one reciprocal of |w| instead of log2 and
     * exp2 (issue 12 item 4, fourth round). V sqrt(log2 e) in Q50 is in [2^40.3, 2^60.3] for V
     * in [1e-3, 1000]; its top 32 bits are kept (2^-31 relative) */
    c.mu_is_m2 = p->mu == -2000000;
    uint64_t c50 = q_umuldiv((uint64_t)p->v_s_per_rad, (uint64_t)SQRT_LOG2E_Q50, (uint64_t)M, &ovf);
    int32_t nb = 0;                                        /* c50 in [2^nb, 2^(nb+1)) */
    while (nb < 63 && (c50 >> (nb + 1)) != 0u) {
        nb++;
    }
    c.stribeck_c_m = (uint32_t)(c50 >> (nb - 31));         /* nb >= 40 */
    /* k in Q29 = c_m 2^(nb-81) 2^(22+n) (2^63/m) 2^-63 2^29 = (c_m 2^63/m) >> (93 - nb - n) */
    c.stribeck_k_sh = 93 - nb;
    /* exp(-(V/w)^2) < 2^-32 for |w| <= V / sqrt(32 ln 2) = V sqrt(log2 e / 32): <= 2^29.7 in Q22 */
    c.stribeck_w0_q22 = (int32_t)q_umuldiv((uint64_t)p->v_s_per_rad, (uint64_t)SQRT_LOG2E_32_Q40,
                                           (uint64_t)M << 18, &ovf);
    c.gamma_log2e_q16 = (int32_t)q_umuldiv((uint64_t)p->gamma_s_per_rad, (uint64_t)LOG2E_Q40,
                                           (uint64_t)M << 24, &ovf);
    c.k1_q16 = (int32_t)from_micro(p->k1_nm_per_deg, 16);
    c.k3_q12 = (int32_t)from_micro(p->k3_nm_per_deg3, 12);
    c.w_q24 = (int32_t)from_micro(p->w, 24);
    c.one_minus_w_q24 = (1 << 24) - c.w_q24;
    c.psi_q16 = (int32_t)from_micro(p->psi, 16);
    c.xi_q16 = (int32_t)from_micro(p->xi, 16);
    c.eta_q24 = (int32_t)from_micro(p->eta, 24);
    /* the micro-units, not the Q24 value: only an eta given as exactly 1.5 takes the square root
     * (issue 12 item 4, third round); any other goes through log2 / exp2 */
    c.eta_is_1p5 = p->eta == 1500000;
    /* x_sat = (psi + xi)^(-1/eta) <= 1 deg needs psi + xi >= 1 */
    if (p->psi + p->xi < M) {
        FAIL(JFW_E_PARAM_DERIVED, 16);
    }
    int64_t lpx = (int64_t)q_log2_q24((uint64_t)(p->psi + p->xi), 0u) - LOG2_1E6_Q24;  /* >= 0 */
    int64_t ex = -(q_lsh64(lpx, 24) + c.eta_q24 / 2) / c.eta_q24;      /* -log2(psi+xi)/eta, Q24 */
    if (ex < -((int64_t)60 << 24)) {
        FAIL(JFW_E_PARAM_DERIVED, 17);
    }
    c.x_sat_q28 = (int32_t)q_exp2_q24((int32_t)ex, 28u);
    /* below 256 LSB the hysteresis state has less than 0.4 % resolution, and at 0 eq. (16) would
     * silently turn the model purely elastic: the Q28 state cannot hold such a (psi, xi, eta) */
    if (c.x_sat_q28 < X_SAT_MIN_Q28) {
        FAIL(JFW_E_PARAM_DERIVED, 17);
    }
    /* the virtual sensor's bracket |D~ - D~_{k-1}| <= |dtau| / (k1 w) (F' >= k1 (w + (1-w) g) and
     * g >= 0) as a multiplication: k1 w rounded down (and at least 1 LSB) and its reciprocal
     * rounded up, so that the bracket only widens; |dtau| < 4 k1 w keeps |dtau| inv < 2^63 */
    int64_t k1w_q16 = ((int64_t)c.k1_q16 * c.w_q24) >> 24;
    if (k1w_q16 < 1) {
        k1w_q16 = 1;
    }
    c.inv_k1w_q44 = (((int64_t)1 << 60) + k1w_q16 - 1) / k1w_q16;
    c.k1w_x4_q16 = 4 * k1w_q16;
    c.tau_max_q16 = (int32_t)from_micro(p->tau_max_nm, 16);
    c.delay = (int32_t)(p->actuation_delay_periods / M);

    /* limits: an empty window would fault on every step, so theta_min < theta_max (index of the
     * max reported). Both are within +-127 rad, the angle range count_max already guarantees. */
    if (p->theta_min_rad >= p->theta_max_rad) {
        FAIL(JFW_E_PARAM_DERIVED, 23);
    }
    c.omega_max_q22 = (int32_t)from_micro(p->vel_max_rad_s, 22);      /* <= 500 * 2^22 < 2^31 */
    c.theta_min_q24 = (int32_t)from_micro(p->theta_min_rad, 24);      /* |.| <= 127 * 2^24    */
    c.theta_max_q24 = (int32_t)from_micro(p->theta_max_rad, 24);
    c.wd_timeout_periods[JFW_STREAM_SYNC] = (uint16_t)(p->wd_sync_timeout_periods / M);
    c.wd_timeout_periods[JFW_STREAM_ENCODER] = (uint16_t)(p->wd_encoder_timeout_periods / M);
    c.wd_timeout_periods[JFW_STREAM_SETPOINT] = (uint16_t)(p->wd_setpoint_timeout_periods / M);
    *cfg = c;
    return JFW_OK;
}
