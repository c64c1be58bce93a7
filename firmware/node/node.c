/* node.c - the node's state, its timers, the outbox and the control step (jfw_node.h). It calls
 * none of the services (node_priv.h): receive is node_rx.c, NMT node_nmt.c, the parameter server
 * node_params.c, the cyclic streams node_cyclic.c. */
#include "node_priv.h"

/* The node's states are the DBC's hb_state and emcy_state tables, so they go on the wire as is. */
_Static_assert(JFW_NODE_BOOT == FJ_CAN_HEARTBEAT_HB_STATE_BOOT_CHOICE, "hb_state BOOT");
_Static_assert(JFW_NODE_PRE_OPERATIONAL == FJ_CAN_HEARTBEAT_HB_STATE_PRE_OPERATIONAL_CHOICE, "hb_state PRE_OP");
_Static_assert(JFW_NODE_OPERATIONAL == FJ_CAN_HEARTBEAT_HB_STATE_OPERATIONAL_CHOICE, "hb_state OPERATIONAL");
_Static_assert(JFW_NODE_FAULT == FJ_CAN_HEARTBEAT_HB_STATE_FAULT_CHOICE, "hb_state FAULT");
_Static_assert(JFW_NODE_FAULT == FJ_CAN_EMCY_EMCY_STATE_FAULT_CHOICE, "emcy_state FAULT");
_Static_assert(JFW_NODE_PRE_OPERATIONAL == FJ_CAN_EMCY_EMCY_STATE_PRE_OPERATIONAL_CHOICE, "emcy_state PRE_OP");

/* The TORQUE frame carries the core's signals in coarser formats (DBC scales): the shift from the
 * core's format (jointfw.h field names: torque Q16, torsion Q28) to the DBC's binary point. */
#define CORE_Q_TORQUE 16
#define CORE_Q_TORSION 28
#define TAU_OBS_SHIFT (CORE_Q_TORQUE - FJ_DBC_TORQUE_TAU_OBS_NM_BP)
#define TORSION_SHIFT (CORE_Q_TORSION - FJ_DBC_TORQUE_TORSION_EST_DEG_BP)
_Static_assert(TAU_OBS_SHIFT > 0 && TORSION_SHIFT > 0, "TORQUE telemetry is narrower than the core");
_Static_assert(FJ_DBC_TORQUE_TAU_CMD_NM_BP == CORE_Q_TORQUE, "tau_cmd goes on the wire in the core's Q16");
_Static_assert(FJ_DBC_TELEMETRY_OMEGA_EST_RAD_S_BP == 22, "omega goes on the wire in the core's Q22");
/* Layout 2: TORQUE_SLIM carries TORQUE's tau_cmd, TELEMETRY_STEP TORQUE's telemetry and TELEMETRY's
 * signals, at the same scales (the shifts above apply unchanged). */
_Static_assert(FJ_DBC_TORQUE_SLIM_TAU_CMD_NM_BP == CORE_Q_TORQUE, "TORQUE_SLIM's tau_cmd is the core's Q16");
_Static_assert(FJ_DBC_TRACE_TAU_CMD_NM_BP == CORE_Q_TORQUE, "TRACE's tau_cmd is the core's Q16");
_Static_assert(FJ_DBC_TELEMETRY_STEP_TAU_OBS_NM_BP == FJ_DBC_TORQUE_TAU_OBS_NM_BP &&
               FJ_DBC_TELEMETRY_STEP_TORSION_EST_DEG_BP == FJ_DBC_TORQUE_TORSION_EST_DEG_BP &&
               FJ_DBC_TELEMETRY_STEP_OMEGA_EST_RAD_S_BP == 22, "TELEMETRY_STEP has TORQUE's and TELEMETRY's scales");
#define TORQUE_SLIM_K_MASK 1u   /* TORQUE_SLIM.cycle_index_lo is k mod 2 (the one stale frame a lockstep plant meets is k - 1's) */
_Static_assert(FJ_DBC_TORQUE_SLIM_CYCLE_INDEX_LO_RAW_MAX == TORQUE_SLIM_K_MASK, "k mod 2");

void node_sat_inc(uint16_t *c)
{
    if (*c < UINT16_MAX) {
        (*c)++;
    }
}

void node_sat_add(uint16_t *c, uint32_t n)
{
    *c = (uint16_t)((uint32_t)*c + n > UINT16_MAX ? UINT16_MAX : (uint32_t)*c + n);
}

/* round to nearest, ties up, as everywhere in the core (FIXED_POINT.md); floor((v + 2^(s-1)) /
 * 2^s) without shifting a negative value */
static int32_t rshift_round(int32_t v, unsigned s)
{
    int64_t d = (int64_t)1 << s;
    int64_t q = (int64_t)v + d / 2;
    return (int32_t)(q >= 0 ? q / d : -((-q + d - 1) / d));
}

static int32_t clamp_i32(int32_t v, int32_t lo, int32_t hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

void node_send(jfw_node_t *node, uint32_t base_id, const uint8_t *data, int len, bool fd)
{
    if (len <= 0 || len > JFW_FRAME_MAX_DATA) {
        return;
    }
    if (node->tx_count >= JFW_NODE_TX_MAX) {
        if (node->tx_dropped < UINT32_MAX) {
            node->tx_dropped++;   /* the port did not empty the outbox: dropped, never blocks */
        }
        return;
    }
    jfw_frame_t *f = &node->tx[node->tx_count++];
    f->can_id = base_id + node->cfg.node_id;
    f->len = (uint8_t)len;
    f->fd = fd ? 1u : 0u;
    for (int i = 0; i < len; i++) {
        f->data[i] = data[i];
    }
    for (int i = len; i < JFW_FRAME_MAX_DATA; i++) {
        f->data[i] = 0;
    }
}

jfw_node_state_t jfw_node_state(const jfw_node_t *node)
{
    if (node == NULL) {
        return JFW_NODE_BOOT;
    }
    /* BOOT first: the BOOT heartbeat of a reset from FAULT reports BOOT (with the fault's code) */
    if (node->state == JFW_NODE_BOOT) {
        return JFW_NODE_BOOT;
    }
    if (node->joint.status == JFW_STATUS_FAULT) {
        return JFW_NODE_FAULT;
    }
    return (jfw_node_state_t)node->state;
}

int32_t jfw_node_error_code(const jfw_node_t *node)
{
    if (node == NULL) {
        return JFW_OK;
    }
    return node->joint.status == JFW_STATUS_FAULT ? node->joint.last_error : node->pre_op_error;
}

bool jfw_node_reset_requested(const jfw_node_t *node)
{
    return node != NULL && node->reset_requested != 0;
}

bool jfw_node_store_requested(const jfw_node_t *node)
{
    return node != NULL && node->store_requested != 0;
}

/* Whole seconds since the last boot, saturating at the signal's maximum (2^24 - 1 s). */
static uint32_t uptime_s(const jfw_node_t *node)
{
    const int64_t up_us = node->now_us - node->boot_us;
    if (up_us <= 0) {
        return 0u;
    }
    const int64_t s = up_us / 1000000;
    return s > (int64_t)FJ_DBC_HEARTBEAT_HB_UPTIME_S_RAW_MAX ? (uint32_t)FJ_DBC_HEARTBEAT_HB_UPTIME_S_RAW_MAX : (uint32_t)s;
}

void node_send_heartbeat(jfw_node_t *node)
{
    jfw_node_state_t s = jfw_node_state(node);
    uint32_t crc = node->params_crc;
    struct fj_can_heartbeat_t m = {.e2e_counter = node->ctr_hb,
                                   .hb_state = (uint8_t)s,
                                   .hb_error_code = (uint16_t)jfw_node_error_code(node),
                                   .hb_cycle_index = node->k_last,
                                   .hb_param_crc32 = crc,
                                   .hb_uptime_s = uptime_s(node),
                                   .secoc_session = node->session,
                                   .secoc_req_fresh = node->req_fresh_last,
                                   .secoc_fresh = node_auth_next_fresh(node, false)};
    uint8_t b[FJ_CAN_HEARTBEAT_LENGTH];
    int n = fj_can_heartbeat_pack(b, &m, sizeof b);
    if (n > 0) {
        uint32_t id = FJ_CAN_HEARTBEAT_FRAME_ID + node->cfg.node_id;
        if (jfw_e2e_protect(id, b, (size_t)n, &node->ctr_hb) == JFW_OK) {
            node_seal(node, id, b, n, false, m.secoc_fresh);
            node_send(node, FJ_CAN_HEARTBEAT_FRAME_ID, b, n, true);
        }
    }
    node->state_sent = (uint8_t)s;
    node->hb_crc_sent = crc;
    node->next_hb_us = node->now_us + JFW_NODE_HEARTBEAT_PERIOD_US;
}

void node_params_changed(jfw_node_t *node)
{
    /* the CRC-32 of ~220 bytes once per change of the block, not in every HEARTBEAT (after a
     * control step) or PARAM answer */
    node->params_crc = jfw_params_crc32(&node->params);
}

void node_note_params(jfw_node_t *node)
{
    /* a host sees the new held block at once, not 100 ms later */
    if (node->params_crc != node->hb_crc_sent) {
        node_send_heartbeat(node);
    }
}

static int32_t tau_obs_wire(int32_t tau_obs_q16)
{
    return clamp_i32(rshift_round(tau_obs_q16, TAU_OBS_SHIFT), FJ_DBC_TORQUE_TAU_OBS_NM_RAW_MIN,
                     FJ_DBC_TORQUE_TAU_OBS_NM_RAW_MAX);
}

static int32_t torsion_wire(int32_t torsion_q28)
{
    return clamp_i32(rshift_round(torsion_q28, TORSION_SHIFT), FJ_DBC_TORQUE_TORSION_EST_DEG_RAW_MIN,
                     FJ_DBC_TORQUE_TORSION_EST_DEG_RAW_MAX);
}

/* A packed cyclic frame of DBC message `base` from this node (n bytes, n <= 0: pack failed),
 * E2E-protected with the stream's counter *ctr, sent as CAN FD. */
static void send_protected(jfw_node_t *node, uint32_t base, uint8_t *b, int n, uint8_t *ctr)
{
    if (n > 0 && jfw_e2e_protect(base + node->cfg.node_id, b, (size_t)n, ctr) == JFW_OK) {
        node_send(node, base, b, n, true);
    }
}

/* TELEMETRY's signals, which TELEMETRY_STEP carries at the same names and bits. */
#define TELEMETRY_SIGNALS(node)                                                                 \
    .e2e_counter = (node)->ctr_telem, .omega_est_rad_s = (node)->omega_q22,                      \
    .deadline_misses = (node)->deadline_misses, .step_time_max_us = (node)->step_time_max_us,   \
    .e2e_error_count = (node)->e2e_errors, .rx_reject_count = (node)->rx_rejects,               \
    .cycle_index_lo = (uint16_t)((node)->k_last & 0xFFFFu), .late_max_us = (node)->late_max_us

void jfw_node_send_telemetry(jfw_node_t *node, int64_t now_us)
{
    if (node == NULL) {
        return;
    }
    node->now_us = now_us;
    if (node->cfg.grouped) {
        /* layout 2: with the last step's observer residual and torsion */
        struct fj_can_telemetry_step_t m = {TELEMETRY_SIGNALS(node), .tau_obs_nm = tau_obs_wire(node->tau_obs_q16),
                                            .torsion_est_deg = torsion_wire(node->torsion_q28),
                                            .auth_fail_count = node->auth_fails};
        uint8_t b[FJ_CAN_TELEMETRY_STEP_LENGTH];
        send_protected(node, FJ_CAN_TELEMETRY_STEP_FRAME_ID, b, fj_can_telemetry_step_pack(b, &m, sizeof b),
                       &node->ctr_telem);
    } else {
        struct fj_can_telemetry_t m = {TELEMETRY_SIGNALS(node)};
        uint8_t b[FJ_CAN_TELEMETRY_LENGTH];
        send_protected(node, FJ_CAN_TELEMETRY_FRAME_ID, b, fj_can_telemetry_pack(b, &m, sizeof b), &node->ctr_telem);
    }
    node->step_time_max_us = 0;
    node->late_max_us = 0;
    node->next_telem_us = node->now_us + (node->cfg.telemetry_period_us != 0u ? (int64_t)node->cfg.telemetry_period_us
                                                                               : JFW_NODE_TELEMETRY_PERIOD_US);
}

void node_note_state(jfw_node_t *node)
{
    const jfw_node_state_t s = jfw_node_state(node);
    if (s != (jfw_node_state_t)node->state_sent) {
        const jfw_board_t *board = node->cfg.board;
        if (board != NULL && s != JFW_NODE_OPERATIONAL) {
            /* safe torque off at the transition itself: a power stage must not hold the last
             * command until a next step that may never come (STOP, a SYNC watchdog fault) */
            board->torque_write(board->ctx, node->k_last, 0);
        }
        node_send_heartbeat(node);
        jfw_node_send_telemetry(node, node->now_us);   /* the counters at every transition are in the log */
    }
}

void node_set_state(jfw_node_t *node, jfw_node_state_t s)
{
    node->state = (uint8_t)s;
    node_note_state(node);
}

void node_send_emcy(jfw_node_t *node, int32_t code, uint32_t detail)
{
    node->emcy_count++;
    struct fj_can_emcy_t m = {.e2e_counter = node->ctr_emcy, .emcy_error_code = (uint16_t)code,
                              .emcy_state = (uint8_t)jfw_node_state(node), .emcy_detail = detail,
                              .emcy_count = node->emcy_count, .secoc_fresh = node_auth_next_fresh(node, true)};
    uint8_t b[FJ_CAN_EMCY_LENGTH];
    int n = fj_can_emcy_pack(b, &m, sizeof b);
    if (n > 0) {
        uint32_t id = FJ_CAN_EMCY_FRAME_ID + node->cfg.node_id;
        if (jfw_e2e_protect(id, b, (size_t)n, &node->ctr_emcy) == JFW_OK) {
            node_seal(node, id, b, n, false, m.secoc_fresh);
            node_send(node, FJ_CAN_EMCY_FRAME_ID, b, n, true);
        }
    }
}

void node_enter_fault(jfw_node_t *node, int32_t code, uint32_t detail)
{
    /* the core may have latched it already (limits, watchdog): once, and its code stays */
    if (node->joint.status != JFW_STATUS_FAULT) {
        jfw_fault(&node->joint, code);
    }
    node_note_state(node);
    node_send_emcy(node, code, detail);
}

/* Layout 2: the command alone (the step telemetry goes in TELEMETRY_STEP). */
static void send_torque_slim(jfw_node_t *node, const jfw_outputs_t *out, uint32_t k)
{
    struct fj_can_torque_slim_t m = {
        .e2e_counter = node->ctr_torque,
        .tau_cmd_nm = out->tau_cmd_q16,
        .fault = jfw_node_state(node) == JFW_NODE_FAULT ? 1u : 0u,
        .cycle_index_lo = (uint8_t)(k & TORQUE_SLIM_K_MASK),
    };
    /* the run's key, and the cycle index of the last CYCLE verified: the inputs of this step
     * (lockstep: k itself, which the master waits for; paced: the newest cycle, which the master
     * sent some periods before), its low 16 bits in the frame */
    const uint32_t fresh = node->run_fresh_any ? node->run_fresh_last : k;
    m.secoc_fresh_lo = node_auth_on(node) ? (uint16_t)(fresh & 0xFFFFu) : 0u;
    uint8_t b[FJ_CAN_TORQUE_SLIM_LENGTH];
    const int n = fj_can_torque_slim_pack(b, &m, sizeof b);
    const uint32_t id = FJ_CAN_TORQUE_SLIM_FRAME_ID + node->cfg.node_id;
    if (n > 0 && jfw_e2e_protect(id, b, (size_t)n, &node->ctr_torque) == JFW_OK) {
        node_seal(node, id, b, n, true, fresh);
        node_send(node, FJ_CAN_TORQUE_SLIM_FRAME_ID, b, n, true);
    }
}

/* TRACE (issue 20): what an experiment records from the control bus, the count the step read
 * (on the board or from the bus) and the command the power stage got, paired by k; and the
 * step's torsion estimate, observer torque and reference (issue 22), so that the link angle
 * theta - Delta~ and its error are known at the step from this frame alone: a live view reads no
 * TELEMETRY_STEP of another step and not the master's CYCLE at 1 kHz. */
static void send_trace(jfw_node_t *node, int32_t enc_count, const jfw_outputs_t *out, uint32_t k)
{
    struct fj_can_trace_t m = {
        .e2e_counter = node->ctr_trace,
        .cycle_index_lo = (uint16_t)(k & 0xFFFFu),
        .enc_count = enc_count,
        .tau_cmd_nm = out->tau_cmd_q16,
        .torsion_est_deg = torsion_wire(out->torsion_q28),
        .tau_obs_nm = tau_obs_wire(out->tau_obs_q16),
        .pos_ref_rad = clamp_i32(node->in.pos_ref_q24, FJ_DBC_TRACE_POS_REF_RAD_RAW_MIN,
                                 FJ_DBC_TRACE_POS_REF_RAD_RAW_MAX),
    };
    uint8_t b[FJ_CAN_TRACE_LENGTH];
    send_protected(node, FJ_CAN_TRACE_FRAME_ID, b, fj_can_trace_pack(b, &m, sizeof b), &node->ctr_trace);
}

static void send_torque(jfw_node_t *node, const jfw_outputs_t *out, uint32_t k)
{
    const jfw_board_t *board = node->cfg.board;
    if (board != NULL) {
        board->torque_write(board->ctx, k, out->tau_cmd_q16);   /* the power stage first */
    }
    if (node->cfg.grouped) {
        send_torque_slim(node, out, k);
        return;
    }
    struct fj_can_torque_t m = {
        .e2e_counter = node->ctr_torque,
        .tau_cmd_nm = out->tau_cmd_q16,
        .tau_obs_nm = tau_obs_wire(out->tau_obs_q16),
        .torsion_est_deg = torsion_wire(out->torsion_q28),
        .cycle_index_lo = (uint16_t)(k & 0xFFFFu),
        .saturated = out->saturated ? 1u : 0u,
    };
    uint8_t b[FJ_CAN_TORQUE_LENGTH];
    send_protected(node, FJ_CAN_TORQUE_FRAME_ID, b, fj_can_torque_pack(b, &m, sizeof b), &node->ctr_torque);
}

void node_control_step(jfw_node_t *node, uint32_t k)
{
    jfw_node_state_t s = jfw_node_state(node);
    if (s != JFW_NODE_OPERATIONAL && s != JFW_NODE_FAULT) {
        return;
    }
    jfw_outputs_t out = {0};
    node->k_last = k;
    if (s == JFW_NODE_OPERATIONAL && !(node->in_enc && node->in_sp)) {
        /* no measurement or reference yet since START (both lost): a step on nothing would start
         * the PLL at angle 0; torque 0 is sent so a lockstep plant goes on */
        send_torque(node, &out, k);
        return;
    }
    /* lockstep, where nothing waits on the clock, samples every 64th step; paced, where
     * deadlines count, times every step */
    bool timed = node->cfg.clock_ns != NULL &&
                 (node->cfg.paced || (k % JFW_NODE_STEP_TIMING_STRIDE) == 0u);
    int64_t t0 = timed ? node->cfg.clock_ns() : 0;
    jfw_err_t e = jfw_step(&node->joint, &node->in, &out);
    if (timed) {
        int64_t dt_us = (node->cfg.clock_ns() - t0) / 1000;
        if (dt_us > node->step_time_max_us) {
            node->step_time_max_us = (uint16_t)(dt_us > UINT16_MAX ? UINT16_MAX : dt_us);
        }
    }
    node->omega_q22 = out.omega_q22;
    node->tau_obs_q16 = out.tau_obs_q16;
    node->torsion_q28 = out.torsion_q28;
    if (e != JFW_OK && s != JFW_NODE_FAULT) {
        /* limits (330/331) latch in the core; anything else here (an input error the receive
         * checks did not catch) is latched too: torque off is the safe answer to the unknown */
        node_enter_fault(node, (int32_t)e, k);
    }
    if (jfw_node_state(node) == JFW_NODE_FAULT) {
        out.tau_cmd_q16 = 0;   /* safe torque off, still sent so a lockstep plant goes on */
    }
    send_torque(node, &out, k);
    if (node->trace_period != 0u && jfw_node_state(node) == JFW_NODE_OPERATIONAL &&
        k % node->trace_period == 0u) {
        send_trace(node, node->in.enc_count, &out, k);
    }
}

static void e2e_init_all(jfw_node_t *node)
{
    for (int s = 0; s < JFW_N_STREAMS; s++) {
        (void)jfw_e2e_rx_init(&node->rx[s], JFW_E2E_MAX_DELTA_DEFAULT, JFW_E2E_MAX_ERRORS_DEFAULT);
    }
}

void jfw_node_params_defaults(const jfw_node_config_t *cfg, jfw_params_t *p)
{
    if (cfg == NULL || p == NULL) {
        return;
    }
    *p = (jfw_params_t){0};
    jfw_params_defaults(p);
    if (cfg->paced) {
        p->wd_encoder_timeout_periods = (int64_t)JFW_NODE_PACED_WD_PERIODS * JFW_PARAM_SCALE;
        p->wd_setpoint_timeout_periods = (int64_t)JFW_NODE_PACED_WD_PERIODS * JFW_PARAM_SCALE;
    }
}

jfw_err_t jfw_node_init(jfw_node_t *node, const jfw_node_config_t *cfg)
{
    if (node == NULL || cfg == NULL) {
        return JFW_E_INPUT_NULL;
    }
    if (cfg->node_id < JFW_NODE_ID_MIN || cfg->node_id > JFW_NODE_ID_MAX || (cfg->paced && cfg->period_us == 0u) ||
        cfg->grouped > 1u) {
        return JFW_E_INPUT_RANGE;
    }
    if (cfg->storage != NULL && (cfg->storage->store == NULL || cfg->storage->load == NULL)) {
        return JFW_E_INPUT_RANGE;   /* the requests of the missing half would never be served */
    }
    if (cfg->board != NULL && (cfg->board->encoder_read == NULL || cfg->board->torque_write == NULL)) {
        return JFW_E_INPUT_RANGE;   /* a step needs both: its measurement and its actuator */
    }
    if (cfg->keys != NULL && !cfg->grouped) {
        return JFW_E_INPUT_RANGE;   /* layout 1's SYNC, ENCODER, SETPOINT carry no MAC (README "Authentication") */
    }
    *node = (jfw_node_t){0};
    node->cfg = *cfg;
    node_auth_init(node);
    jfw_node_params_defaults(cfg, &node->params);
    node_params_changed(node);
    jfw_init(&node->joint);
    e2e_init_all(node);
    node->state = JFW_NODE_BOOT;
    node->state_sent = JFW_NODE_BOOT;
    return JFW_OK;
}

jfw_err_t jfw_node_boot(jfw_node_t *node, const jfw_params_t *scratch, jfw_err_t err,
                        uint32_t detail, int64_t now_us)
{
    if (node == NULL || (err == JFW_OK && scratch == NULL)) {
        return JFW_E_INPUT_NULL;
    }
    node->now_us = now_us;
    node->boot_us = now_us;
    node->reset_requested = 0;
    node->store_requested = 0;   /* a reboot answers no pending STORE: the host times out and asks again */
    node->state = JFW_NODE_BOOT;
    node_auth_boot(node);   /* before the BOOT heartbeat, which is the new session's first frame */
    /* committed only when the port loaded the whole block: a half-parsed one never runs. Before
     * the BOOT heartbeat, so that it carries the CRC of the block the node will run (it carried
     * the previous one's, and a host comparing CRCs saw the right one only 2-3 ms later) */
    if (err == JFW_OK) {
        node->params = *scratch;
        node_params_changed(node);
    }
    node_send_heartbeat(node);
    jfw_init(&node->joint);
    e2e_init_all(node);
    node->have_enc = 0;
    node->have_sp = 0;
    node->in_enc = 0;
    node->in_sp = 0;
    node->pre_op_error = (int32_t)err;
    node_set_state(node, JFW_NODE_PRE_OPERATIONAL);
    if (err != JFW_OK) {
        node_send_emcy(node, (int32_t)err, detail);
    }
    return JFW_OK;
}

void node_periodic(jfw_node_t *node)
{
    if (node->now_us >= node->next_hb_us) {
        node_send_heartbeat(node);
    }
    jfw_node_state_t s = jfw_node_state(node);
    if ((s == JFW_NODE_OPERATIONAL || s == JFW_NODE_FAULT) && node->now_us >= node->next_telem_us) {
        jfw_node_send_telemetry(node, node->now_us);
    }
}

void jfw_node_process(jfw_node_t *node, int64_t now_us)
{
    if (node == NULL) {
        return;
    }
    node->now_us = now_us;
    /* lockstep steps only on SYNC, so SYNC itself is supervised in time; called after the
     * frames of a wake-up, a SYNC that waited in the driver's queue counts as arrived */
    if (!node->cfg.paced && jfw_node_state(node) == JFW_NODE_OPERATIONAL &&
        now_us - node->last_sync_us >= node->sync_timeout_us) {
        node_enter_fault(node, JFW_E_WATCHDOG_SYNC, node->k_last);
    }
    node_periodic(node);
}

int64_t jfw_node_next_deadline_us(const jfw_node_t *node)
{
    if (node == NULL) {
        return INT64_MAX;
    }
    int64_t t = node->next_hb_us;
    jfw_node_state_t s = jfw_node_state(node);
    if ((s == JFW_NODE_OPERATIONAL || s == JFW_NODE_FAULT) && node->next_telem_us < t) {
        t = node->next_telem_us;
    }
    if (!node->cfg.paced && s == JFW_NODE_OPERATIONAL && node->last_sync_us + node->sync_timeout_us < t) {
        t = node->last_sync_us + node->sync_timeout_us;
    }
    return t;
}

int jfw_node_outbox(const jfw_node_t *node, const jfw_frame_t **frames)
{
    if (node == NULL) {
        if (frames != NULL) {
            *frames = NULL;
        }
        return 0;
    }
    if (frames != NULL) {
        *frames = node->tx;
    }
    return node->tx_count;
}

void jfw_node_outbox_done(jfw_node_t *node, uint32_t dropped)
{
    if (node == NULL) {
        return;
    }
    node->tx_count = 0;
    node->tx_dropped = dropped > UINT32_MAX - node->tx_dropped ? UINT32_MAX : node->tx_dropped + dropped;
}

const jfw_params_t *jfw_node_params(const jfw_node_t *node)
{
    return node == NULL ? NULL : &node->params;
}

void jfw_node_counters(const jfw_node_t *node, jfw_node_counters_t *out)
{
    if (node == NULL || out == NULL) {
        return;
    }
    out->e2e_errors = node->e2e_errors;
    out->rx_rejects = node->rx_rejects;
    out->deadline_misses = node->deadline_misses;
    out->tx_dropped = node->tx_dropped;
    out->auth_fails = node->auth_fails;
}
