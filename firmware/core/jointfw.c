/* jointfw.c - the joint step: ARCHITECTURE.md steps 1-6 in order, the limits on the measured
 * state (issue 5), and the status machine the watchdog (watchdog.c) and the port's fault handling
 * build on. */
#include <stddef.h>

#include "blocks.h"
#include "q.h"

static void state_zero(jfw_state_t *st)
{
    *st = (jfw_state_t){0};
}

/* the watchdog's counts restart (a reset or a cleared fault is a new start for the streams) */
static void wd_restart(jfw_joint_t *j)
{
    for (int32_t s = 0; s < JFW_N_STREAMS; s++) {
        j->wd_missed_periods[s] = 0;
    }
    j->wd_fed_mask = 0;
}

void jfw_init(jfw_joint_t *j)
{
    if (!j) {
        return;
    }
    *j = (jfw_joint_t){0};
    j->status = JFW_STATUS_UNCONFIGURED;
}

jfw_err_t jfw_configure(jfw_joint_t *j, const jfw_params_t *p, int32_t *bad_field)
{
    if (bad_field) {
        *bad_field = -1;
    }
    if (!j || !p) {
        return JFW_E_INPUT_NULL;
    }
    jfw_config_t c;
    jfw_err_t err = jfw_params_load(&c, p, bad_field);
    if (err != JFW_OK) {
        j->last_error = (int32_t)err;
        return err;
    }
    j->cfg = c;
    j->configured = 1;
    state_zero(&j->st);
    /* new timeouts: the port arms the streams again when it starts (jfw_wd_arm) */
    j->wd_armed_mask = 0;
    wd_restart(j);
    j->status = JFW_STATUS_READY;
    return JFW_OK;
}

jfw_err_t jfw_reset(jfw_joint_t *j)
{
    if (!j) {
        return JFW_E_INPUT_NULL;
    }
    if (j->status == JFW_STATUS_UNCONFIGURED) {
        return JFW_E_NOT_CONFIGURED;
    }
    if (j->status == JFW_STATUS_FAULT) {
        return JFW_E_FAULT_ACTIVE;
    }
    state_zero(&j->st);
    wd_restart(j);
    j->status = JFW_STATUS_READY;
    return JFW_OK;
}

void jfw_fault(jfw_joint_t *j, int32_t code)
{
    if (!j) {
        return;
    }
    j->status = JFW_STATUS_FAULT;
    j->last_error = code;
}

jfw_err_t jfw_clear_fault(jfw_joint_t *j)
{
    if (!j) {
        return JFW_E_INPUT_NULL;
    }
    if (j->status != JFW_STATUS_FAULT) {
        return JFW_OK;
    }
    j->status = j->configured ? JFW_STATUS_READY : JFW_STATUS_UNCONFIGURED;
    state_zero(&j->st);
    wd_restart(j);                     /* re-armed: the armed streams are supervised again */
    return JFW_OK;
}

static jfw_err_t reject(jfw_joint_t *j, jfw_outputs_t *out, jfw_err_t err)
{
    *out = (jfw_outputs_t){0};                       /* torque 0 on every error path */
    /* While in fault last_error keeps the fault's cause (310, 330, ...): the emergency frame and
     * a later diagnosis need it, and every refused step would otherwise replace it with 302. */
    if (err != JFW_E_FAULT_ACTIVE) {
        j->last_error = (int32_t)err;
    }
    out->status = j->status;
    return err;
}

/* A limit on the measured state was exceeded: latch the fault, torque stays 0 (the caller zeroed
 * out before it set the values that say why). */
static jfw_err_t limit_fault(jfw_joint_t *j, jfw_outputs_t *out, jfw_err_t err)
{
    jfw_fault(j, (int32_t)err);
    out->status = j->status;
    return err;
}

static jfw_err_t check_encoder(const jfw_joint_t *j, int32_t enc_count)
{
    if (!j) {
        return JFW_E_INPUT_NULL;
    }
    if (enc_count > j->cfg.count_max || enc_count < -j->cfg.count_max) {
        return JFW_E_INPUT_ENC_RANGE;
    }
    return JFW_OK;
}

static jfw_err_t check_setpoint(const jfw_joint_t *j, int32_t pos_ref_q24, int32_t vel_ref_q22, uint8_t mode)
{
    if (!j) {
        return JFW_E_INPUT_NULL;
    }
    if (mode > JFW_MODE_PD_VS_DOB) {
        return JFW_E_INPUT_MODE;
    }
    const jfw_config_t *c = &j->cfg;
    /* A reference outside the limits is a bad input, not a fault of the joint: rejected with the
     * state untouched, like a reference that does not fit its format (host side). */
    if (pos_ref_q24 < c->theta_min_q24 || pos_ref_q24 > c->theta_max_q24 ||
        vel_ref_q22 > c->omega_max_q22 || vel_ref_q22 < -c->omega_max_q22) {
        return JFW_E_INPUT_RANGE;
        }
    return JFW_OK;
}

/* the port's checks; jfw_step calls the static ones, which the compiler may inline (an exported
 * function called in its own file stays a call in the -fPIC x86-64 library, issue 12 item 4) */
jfw_err_t jfw_check_encoder(const jfw_joint_t *j, int32_t enc_count)
{
    return check_encoder(j, enc_count);
}

jfw_err_t jfw_check_setpoint(const jfw_joint_t *j, int32_t pos_ref_q24, int32_t vel_ref_q22, uint8_t mode)
{
    return check_setpoint(j, pos_ref_q24, vel_ref_q22, mode);
}

JFW_FLATTEN jfw_err_t jfw_step(jfw_joint_t *j, const jfw_inputs_t *in, jfw_outputs_t *out)
{
    if (!j || !in || !out) {
        return JFW_E_INPUT_NULL;
    }
    /* out is zeroed on each error path and written whole at the end of a step (issue 12 item 4,
     * fourth round: not zeroed and then written again) */
    if (j->status == JFW_STATUS_UNCONFIGURED) {
        return reject(j, out, JFW_E_NOT_CONFIGURED);
    }
    if (j->status == JFW_STATUS_FAULT) {
        return reject(j, out, JFW_E_FAULT_ACTIVE);
    }
    /* the mode first, then the count, then the references: the order of the error codes */
    if (in->mode > JFW_MODE_PD_VS_DOB) {
        return reject(j, out, JFW_E_INPUT_MODE);
    }
    jfw_err_t e = check_encoder(j, in->enc_count);
    if (e == JFW_OK) {
        e = check_setpoint(j, in->pos_ref_q24, in->vel_ref_q22, in->mode);
    }
    if (e != JFW_OK) {
        return reject(j, out, e);
    }
    const jfw_config_t *c = &j->cfg;

    jfw_state_t *st = &j->st;
    /* 1. angle; the window is inclusive: theta_k == theta_max is allowed */
    int64_t theta_q40 = jfw_enc_theta_q40(c, in->enc_count);
    int32_t theta_q24 = q_sat32(q_rshr64(theta_q40, 16));
    if (theta_q24 < c->theta_min_q24 || theta_q24 > c->theta_max_q24) {
        *out = (jfw_outputs_t){0};
        out->theta_q24 = theta_q24;                     /* why, for the port's EMCY detail */
        return limit_fault(j, out, JFW_E_LIMIT_POSITION);
    }
    /* 2. velocity; the limit is on omega_k, the reported (PD) velocity: |omega_k| == max allowed */
    int32_t omega_pd;
    int32_t omega_obs = jfw_pll_update(c, st, theta_q40, &omega_pd);
    if (omega_pd > c->omega_max_q22 || omega_pd < -c->omega_max_q22) {
        *out = (jfw_outputs_t){0};
        out->theta_q24 = theta_q24;
        out->omega_q22 = omega_pd;
        return limit_fault(j, out, JFW_E_LIMIT_VELOCITY);
    }
    /* 3. observer (10)-(12) */
    int32_t r = jfw_observer_update(c, st, omega_obs);
    /* 4. virtual sensor (13)-(16) */
    uint8_t vs_iter = 0;
    int32_t delta = jfw_vs_update_iter(c, &st->x_q28, &st->delta_prev_q28, r, &vs_iter,
                                       &st->vs_kept);
    /* 3b. the disturbance observer of PD_VS_DOB; off in the other modes (it restarts at d^ = 0
     * when the mode comes back) */
    int32_t tff = in->tau_ff_q16;
    int32_t dob = 0;
    if (in->mode == JFW_MODE_PD_VS_DOB) {
        dob = jfw_dob_update(c, st, omega_obs, in->vel_ref_q22);
        tff = q_sadd(tff, dob);
    } else {
        st->dob_active = 0;
    }
    /* 5. control law and saturation */
    uint8_t sat = 0;
    int32_t u = jfw_control_law(c, in->mode, in->pos_ref_q24, theta_q24, in->vel_ref_q22, omega_pd,
                                delta, tff, &sat);
    /* 6. command history: u_hist[i] = u_{k-1-i} at the next step, and the host's tau_ff beside it.
     * A rotation through both arrays, not the shifted copy: gcc made that two memmove calls, ~60
     * Cortex-M4 instructions per step for the one word of the default delay (issue 12 item 4) */
    int32_t u_in = u, tff_in = in->tau_ff_q16;
    for (int32_t i = 0; i <= c->delay; i++) {
        int32_t u_out = st->u_hist_q16[i], tff_out = st->tff_hist_q16[i];
        st->u_hist_q16[i] = u_in;
        st->tff_hist_q16[i] = tff_in;
        u_in = u_out;
        tff_in = tff_out;
    }
    st->dob_prev_q16 = dob;
    st->omega_prev_q22 = omega_obs;
    st->r_prev_q16 = r;
    st->started = 1;
    j->status = JFW_STATUS_RUNNING;

    *out = (jfw_outputs_t){.tau_cmd_q16 = u, .theta_q24 = theta_q24, .omega_q22 = omega_pd,
                           .tau_obs_q16 = r, .torsion_q28 = delta, .saturated = sat,
                           .status = j->status, .vs_iterations = vs_iter};
    return JFW_OK;
}
