/* watchdog.c - supervision of the input streams (issue 5 item 1): per stream, the consecutive
 * control periods without a valid frame; the N-th latches the fault (jfw_fault, torque 0 from the
 * next jfw_step on) with the stream's code 310 + s. The counts live in jfw_joint_t so that one
 * object holds everything the port must keep per joint; the timeouts are parameter-block fields
 * (wd_*_timeout_periods, >= 1, checked by jfw_params_load). */
#include <stddef.h>

#include "jointfw.h"

jfw_err_t jfw_wd_arm(jfw_joint_t *j, uint32_t stream_mask)
{
    if (!j) {
        return JFW_E_INPUT_NULL;
    }
    if (!j->configured) {
        return JFW_E_NOT_CONFIGURED;
    }
    if (stream_mask & ~(uint32_t)JFW_STREAM_MASK_ALL) {
        return JFW_E_INPUT_RANGE;
    }
    j->wd_armed_mask = (uint8_t)stream_mask;
    for (int32_t s = 0; s < JFW_N_STREAMS; s++) {
        j->wd_missed_periods[s] = 0;
    }
    j->wd_fed_mask = 0;
    return JFW_OK;
}

jfw_err_t jfw_wd_feed(jfw_joint_t *j, uint32_t stream)
{
    if (!j) {
        return JFW_E_INPUT_NULL;
    }
    if (stream >= JFW_N_STREAMS) {
        return JFW_E_INPUT_RANGE;
    }
    j->wd_fed_mask = (uint8_t)(j->wd_fed_mask | (1u << stream));
    return JFW_OK;
}

jfw_err_t jfw_wd_tick(jfw_joint_t *j)
{
    if (!j) {
        return JFW_E_INPUT_NULL;
    }
    /* in fault the torque is already off and the code reported: nothing more to count; before
     * a configuration there are no timeouts */
    if (!j->configured || j->status == JFW_STATUS_FAULT) {
        j->wd_fed_mask = 0;
        return JFW_OK;
    }
    jfw_err_t trip = JFW_OK;
    for (uint32_t s = 0; s < JFW_N_STREAMS; s++) {
        const uint32_t bit = 1u << s;
        if (!(j->wd_armed_mask & bit)) {
            continue;
        }
        if (j->wd_fed_mask & bit) {
            j->wd_missed_periods[s] = 0;
        } else if (j->wd_missed_periods[s] < UINT16_MAX) {      /* saturating: no wrap to 0 */
            j->wd_missed_periods[s] = (uint16_t)(j->wd_missed_periods[s] + 1u);
        }
        if (trip == JFW_OK && j->wd_missed_periods[s] >= j->cfg.wd_timeout_periods[s]) {
            trip = (jfw_err_t)((uint32_t)JFW_E_WATCHDOG_SYNC + s);
        }
    }
    j->wd_fed_mask = 0;
    if (trip != JFW_OK) {
        jfw_fault(j, (int32_t)trip);
    }
    return trip;
}
