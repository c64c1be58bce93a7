/* node_nmt.c - the NMT service: START (the block configured, the streams and the watchdog armed),
 * STOP / ENTER_PRE_OPERATIONAL, RESET_FAULT and RESET_NODE (the stored block booted through the
 * port's storage, jfw_node.h). */
#include "node_priv.h"

/* The wire's table, from the DBC (fj_can.h *_CHOICE): never retyped here. */
#define NMT_START FJ_CAN_NMT_NMT_COMMAND_START_CHOICE
#define NMT_STOP FJ_CAN_NMT_NMT_COMMAND_STOP_CHOICE
#define NMT_PRE_OP FJ_CAN_NMT_NMT_COMMAND_ENTER_PRE_OPERATIONAL_CHOICE
#define NMT_RESET_NODE FJ_CAN_NMT_NMT_COMMAND_RESET_NODE_CHOICE
#define NMT_RESET_FAULT FJ_CAN_NMT_NMT_COMMAND_RESET_FAULT_CHOICE
_Static_assert(JFW_E2E_POLICY_AVAILABILITY == 1 && JFW_E2E_N_POLICIES == 2, "e2e_policy's range is 0..1");

/* RESET_NODE through cfg.storage: the stored block over the factory block, booted; a load that
 * fails keeps the block held (jfw_node_boot's err). Without a storage the port answers
 * (jfw_node_reset_requested, jfw_node_boot). */
static void serve_reset(jfw_node_t *node)
{
    const jfw_node_storage_t *st = node->cfg.storage;
    if (st == NULL) {
        return;
    }
    jfw_params_t scratch;
    uint32_t detail = 0u;
    jfw_node_params_defaults(&node->cfg, &scratch);
    jfw_err_t err = st->load(st->ctx, &scratch, &detail);
    (void)jfw_node_boot(node, err == JFW_OK ? &scratch : NULL, err, detail, node->now_us);
}

/* NMT START accepted: new E2E sequences, the watchdog armed, inputs forgotten. */
static void start_operational(jfw_node_t *node)
{
    node->pre_op_error = 0;
    node->have_enc = 0;
    node->have_sp = 0;
    node->in_enc = 0;
    node->in_sp = 0;
    node->enc_rejecting = 0;
    node->sp_rejecting = 0;
    node->wd_ticking = 0;
    node->have_sync = 0;
    node->sync_rejecting = 0;
    /* the real-time verdict is the run's: PRE_OPERATIONAL's parameter writes and a STORE's fsync
     * delay the loop but are no control period (the START TELEMETRY already carries the zeros) */
    node->deadline_misses = 0;
    node->late_max_us = 0;
    node->step_time_max_us = 0;
    /* the bad-input counters too: "since start" is since this START, so that a flood of an earlier
     * run, which saturates them at 65535, does not hide the next run's frames (issue 23) */
    node->e2e_errors = 0;
    node->rx_rejects = 0;
    node_auth_start(node);
    /* e2e_policy passed jfw_configure (integer 0..1): the receivers judge the streams with it */
    const uint32_t policy = (uint32_t)(node->params.e2e_policy / JFW_PARAM_SCALE);
    for (int s = 0; s < JFW_N_STREAMS; s++) {
        jfw_e2e_rx_reset(&node->rx[s]);
        (void)jfw_e2e_rx_set_policy(&node->rx[s], policy);
    }
    /* the trace a host asked for (integer 0..10000, range-checked at the write) holds for the run */
    node->trace_period = (uint16_t)(node->params.trace_period_periods / JFW_PARAM_SCALE);
    node->ctr_trace = 0;
    /* SYNC is supervised in time here (lockstep) or not at all (paced: no SYNC); the core counts
     * ENCODER and SETPOINT per control period. */
    (void)jfw_wd_arm(&node->joint, (1u << JFW_STREAM_ENCODER) | (1u << JFW_STREAM_SETPOINT));
    /* ts_s is in micro-units of s, i.e. microseconds */
    node->sync_timeout_us = (int64_t)node->joint.cfg.wd_timeout_periods[JFW_STREAM_SYNC] * node->params.ts_s;
    node->last_sync_us = node->now_us;
    node_set_state(node, JFW_NODE_OPERATIONAL);
}

void node_handle_nmt(jfw_node_t *node, const uint8_t *d, uint8_t len)
{
    struct fj_can_nmt_t m;
    if (len != FJ_CAN_NMT_LENGTH || fj_can_nmt_unpack(&m, d, len) < 0) {
        node_sat_inc(&node->rx_rejects);
        return;
    }
    if (m.nmt_node != 0u && m.nmt_node != node->cfg.node_id) {
        return;
    }
    jfw_node_state_t s = jfw_node_state(node);
    switch (m.nmt_command) {
    case NMT_START:
        if (s == JFW_NODE_PRE_OPERATIONAL) {
            int32_t bad = -1;
            jfw_err_t e = jfw_configure(&node->joint, &node->params, &bad);
            /* paced, the port's clock is the period the PLL and the observer integrate over: a
             * ts_s (field 0, writable over CAN) other than it would rescale both silently */
            if (e == JFW_OK && node->cfg.paced && node->params.ts_s != (int64_t)node->cfg.period_us) {
                e = JFW_E_PARAM_DERIVED;
                bad = 0;
            }
            if (e != JFW_OK) {
                node->pre_op_error = (int32_t)e;
                node_send_emcy(node, (int32_t)e, (uint32_t)bad);
                node_send_heartbeat(node);
            } else {
                /* the run's cyclic frames under the key of this START's run id (authenticated:
                 * node_auth_nmt passed it) */
                node_auth_run(node, m.nmt_run_id);
                start_operational(node);
            }
        }
        break;
    case NMT_STOP:
    case NMT_PRE_OP:
        if (s == JFW_NODE_OPERATIONAL) {
            node_set_state(node, JFW_NODE_PRE_OPERATIONAL);
        }
        break;
    case NMT_RESET_FAULT:
        if (s == JFW_NODE_FAULT) {
            (void)jfw_clear_fault(&node->joint);
            node->pre_op_error = 0;
            node_set_state(node, JFW_NODE_PRE_OPERATIONAL);
        }
        break;
    case NMT_RESET_NODE:
        node->reset_requested = 1;
        serve_reset(node);
        break;
    default:
        node_sat_inc(&node->rx_rejects);
        break;
    }
}
