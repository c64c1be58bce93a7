/* node_cyclic.c - the cyclic streams: SYNC, ENCODER, SETPOINT (layout 1) and the group's CYCLE
 * (layout 2), each through E2E and the content checks, the inputs staged and the step run on the
 * SYNC (jfw_node.h "Receive"), or on the port's period (paced); with a board (cfg.board) the
 * encoder of each cycle read from it instead of the bus. */
#include "node_priv.h"

/* The SETPOINT's scales are the core's formats except the velocity (Q18 on the wire, Q22 in the
 * core: exact, |raw| < 2^23). */
#define CORE_Q_ANGLE 24
#define CORE_Q_VEL 22
_Static_assert(FJ_DBC_SETPOINT_POS_REF_RAD_BP == CORE_Q_ANGLE, "pos_ref is the core's Q24");
_Static_assert(FJ_DBC_SETPOINT_TAU_FF_NM_BP == 16, "tau_ff is the core's Q16");
_Static_assert(FJ_DBC_SETPOINT_VEL_REF_RAD_S_BP <= CORE_Q_VEL, "vel_ref is scaled up");
#define VEL_UP (1 << (CORE_Q_VEL - FJ_DBC_SETPOINT_VEL_REF_RAD_S_BP))
_Static_assert((int64_t)FJ_DBC_SETPOINT_VEL_REF_RAD_S_RAW_MAX * VEL_UP < INT32_MAX, "vel_ref fits Q22");

/* Layout 2 (firmware/dbc/README.md "Layout 2"): a node reads slot (id - 1) % SLOTS + 1 of its
 * group's CYCLE; the slot tables below are written for the DBC's 3 slots, and the slots carry
 * SETPOINT's scales (so VEL_UP and the core's checks apply unchanged). */
#define GROUP_SLOTS FJ_DBC_CYCLE_SLOTS
_Static_assert(GROUP_SLOTS == 3, "the slot tables of on_cycle");
_Static_assert(FJ_DBC_CYCLE_POS_REF_RAD_1_BP == FJ_DBC_SETPOINT_POS_REF_RAD_BP &&
               FJ_DBC_CYCLE_TAU_FF_NM_1_BP == FJ_DBC_SETPOINT_TAU_FF_NM_BP &&
               FJ_DBC_CYCLE_VEL_REF_RAD_S_1_BP == FJ_DBC_SETPOINT_VEL_REF_RAD_S_BP, "SETPOINT's scales");
#define K16_MASK 0xFFFFu          /* ENCODER, SETPOINT: k mod 2^16; CYCLE's k staged so */

static uint32_t slot_index(const jfw_node_config_t *cfg)
{
    return ((uint32_t)cfg->node_id - JFW_NODE_ID_MIN) % GROUP_SLOTS;
}

/* What the receive check of a cyclic frame says (rx_cyclic). */
typedef enum {
    RX_DROP = 0,      /* discarded: malformed, or its E2E verdict (committed) discards it */
    RX_USE = 1,       /* to be used: PRE_OPERATIONAL or FAULT (CRC only), or committed */
    RX_PENDING = 2    /* OPERATIONAL, the E2E would accept it: the caller checks the content and
                         calls rx_settle once, which commits the verdict or not */
} rx_verdict_t;

static void count_accepted(jfw_node_t *node, jfw_stream_t stream, jfw_e2e_status_t st)
{
    if (st == JFW_E2E_OK_SOME_LOST) {
        node_sat_add(&node->e2e_errors, node->rx[stream].lost_last);
    }
}

/* The E2E receive check of one cyclic frame of `stream`. A wrong DLC is a malformed frame
 * (rx_reject_count), not an E2E event. Counted in e2e_error_count: every discarded frame (CRC,
 * repeated, out of sequence) and every frame the counter shows lost (bridged). In
 * PRE_OPERATIONAL and FAULT nothing is supervised: the CRC alone decides. A fault code from the check
 * latches the fault while OPERATIONAL. While OPERATIONAL a frame the E2E would accept is only
 * judged here (RX_PENDING): its verdict moves the receiver only once its content passed too
 * (rx_settle), so a lucky CRC-valid junk frame cannot become the stream's reference. */
static rx_verdict_t rx_cyclic(jfw_node_t *node, jfw_stream_t stream, const jfw_frame_t *f, uint8_t expect_len)
{
    const uint32_t id = f->can_id;
    const uint8_t *d = f->data;
    const uint8_t len = f->len;
    /* malformed before E2E (rx_reject_count, never toward max_errors): the wrong length, a
     * classic frame where the DBC says CAN FD, or the reserved high nibble of byte 1 set */
    if (len != expect_len || !f->fd || (d[1] & 0xF0u) != 0u) {
        node_sat_inc(&node->rx_rejects);
        return RX_DROP;
    }
    jfw_node_state_t s = jfw_node_state(node);
    bool crc_ok = false;
    const uint32_t counter = jfw_e2e_frame_counter(id, d, len, &crc_ok);
    if (s != JFW_NODE_OPERATIONAL) {
        /* PRE_OPERATIONAL and FAULT: the CRC alone decides, the receiver is not moved. In FAULT
         * the node only answers SYNC with torque 0, and START resets the receivers anyway;
         * committing there let a lucky CRC-valid junk frame (1 in 4,096 random frames on the
         * SYNC id) become the reference, and the genuine SYNCs after it were dropped as out of
         * sequence: the faulted node went silent instead of sending its torque 0 (seen in CI). */
        if (!crc_ok) {
            node_sat_inc(&node->e2e_errors);
            return RX_DROP;
        }
        return RX_USE;
    }
    jfw_e2e_status_t st = JFW_E2E_CRC_ERROR;
    if (jfw_e2e_judge(&node->rx[stream], counter, crc_ok, &st, NULL) == JFW_OK && jfw_e2e_accepted(st)) {
        return RX_PENDING;
    }
    jfw_err_t e = jfw_e2e_commit(&node->rx[stream], counter, crc_ok, &st);
    if (!jfw_e2e_accepted(st)) {
        node_sat_inc(&node->e2e_errors);
    } else {
        count_accepted(node, stream, st);
    }
    if (e != JFW_OK) {
        node_enter_fault(node, (int32_t)e, id);
    }
    return jfw_e2e_accepted(st) ? RX_USE : RX_DROP;
}

/* The content check's answer to an RX_PENDING frame. content_ok: its verdict is committed (the
 * stream's reference moves on). Else, AVAILABILITY: the receiver stays as it was (the frame
 * counts only where the caller counts it, rx_reject_count and its EMCY); SAFETY_FIRST: the frame
 * counts as a corrupted one (its integrity failed where the CRC could not see it), toward
 * max_errors (fault 321 at the max_errors-th discarded frame in a row), in e2e_error_count. */
static bool rx_settle(jfw_node_t *node, jfw_stream_t stream, const jfw_frame_t *f, bool content_ok)
{
    bool crc_ok = false;
    const uint32_t counter = jfw_e2e_frame_counter(f->can_id, f->data, f->len, &crc_ok);
    jfw_e2e_status_t st = JFW_E2E_CRC_ERROR;
    jfw_e2e_rx_t *rx = &node->rx[stream];
    if (content_ok) {
        (void)jfw_e2e_commit(rx, counter, crc_ok, &st);   /* accepted (judged so): no fault code */
        count_accepted(node, stream, st);
        return true;
    }
    if (rx->policy != JFW_E2E_POLICY_AVAILABILITY) {
        jfw_err_t e = jfw_e2e_commit(rx, 0u, false, &st);
        node_sat_inc(&node->e2e_errors);
        if (e != JFW_OK) {
            node_enter_fault(node, (int32_t)e, f->can_id);
        }
    }
    return false;
}

/* The frames an OK_SOME_LOST verdict on this RX_PENDING frame shows lost (0 otherwise). */
static uint32_t rx_pending_lost(const jfw_node_t *node, jfw_stream_t stream, const jfw_frame_t *f)
{
    bool crc_ok = false;
    const uint32_t counter = jfw_e2e_frame_counter(f->can_id, f->data, f->len, &crc_ok);
    jfw_e2e_status_t st = JFW_E2E_CRC_ERROR;
    uint32_t lost = 0;
    (void)jfw_e2e_judge(&node->rx[stream], counter, crc_ok, &st, &lost);
    return lost;
}

/* Lockstep, AVAILABILITY, after a SYNC: whether an ENCODER / SETPOINT's cycle_index_lo is one
 * the next SYNC may carry, the last SYNC's k + 1 (+ the SYNCs the SYNC stream may still show lost
 * and bridge: up to its max_delta - 1). Any other is a content reject (not committed to the
 * E2E): a stale frame or junk. Before the first SYNC after START any index is taken. */
static bool cycle_window_ok(const jfw_node_t *node, uint16_t k_lo, uint32_t mask)
{
    if (node->cfg.paced || !node->have_sync || node->rx[JFW_STREAM_SYNC].policy != JFW_E2E_POLICY_AVAILABILITY) {
        return true;
    }
    uint32_t ahead = ((uint32_t)k_lo - (node->sync_k + 1u)) & mask;
    return ahead < node->rx[JFW_STREAM_SYNC].max_delta;
}

/* Out-of-range content: discarded and counted; one EMCY at the first frame of a run of them (a
 * bad stream must not flood the bus with EMCY); if the run lasts, the watchdog trips. */
static void reject_content(jfw_node_t *node, uint8_t *rejecting, jfw_err_t code, uint32_t id)
{
    node_sat_inc(&node->rx_rejects);
    if (!*rejecting && jfw_node_state(node) == JFW_NODE_OPERATIONAL) {
        node_send_emcy(node, (int32_t)code, id);
    }
    *rejecting = 1;
}

/* A SYNC (or CYCLE) whose E2E verdict is pending (rx == RX_PENDING) or taken (RX_USE): the
 * sequence check; true when the step of cycle_index is to run. */
static bool sync_settle(jfw_node_t *node, const jfw_frame_t *f, rx_verdict_t rx, uint32_t cycle_index)
{
    if (node->cfg.paced) {
        if (rx == RX_PENDING) {
            (void)rx_settle(node, JFW_STREAM_SYNC, f, true);
        }
        node->last_sync_us = node->now_us;
        return false;   /* paced runs on the port's clock */
    }
    if (rx == RX_PENDING) {
        /* Lockstep, OPERATIONAL: after the first SYNC after START, cycle_index must be the last
         * accepted + 1 (+ the SYNCs the E2E counter shows lost and bridged). Any other is not
         * stepped on, does not feed the SYNC watchdog and is not committed to the E2E receiver
         * (rx_settle); EMCY 205 at the first of a run. */
        uint32_t expect = node->sync_k + 1u + rx_pending_lost(node, JFW_STREAM_SYNC, f);
        if (node->have_sync && cycle_index != expect) {
            node_sat_inc(&node->rx_rejects);
            if (!node->sync_rejecting) {
                node_send_emcy(node, JFW_E_INPUT_SEQUENCE, cycle_index);
            }
            node->sync_rejecting = 1;
            (void)rx_settle(node, JFW_STREAM_SYNC, f, false);
            return false;
        }
        (void)rx_settle(node, JFW_STREAM_SYNC, f, true);
        node->have_sync = 1;
        node->sync_rejecting = 0;
        node->sync_k = cycle_index;
    }
    node->last_sync_us = node->now_us;
    return true;
}

static void stage_encoder(jfw_node_t *node, int32_t count, uint16_t k_lo, uint32_t id);

/* The step of an accepted SYNC / CYCLE of cycle_index. */
static void sync_step(jfw_node_t *node, uint32_t cycle_index)
{
    if (node->cfg.board != NULL && jfw_node_state(node) == JFW_NODE_OPERATIONAL) {
        node_board_encoder(node, cycle_index);   /* the count of this cycle, from the board */
    }
    if (jfw_node_state(node) == JFW_NODE_OPERATIONAL) {
        /* the staged inputs of this cycle become the step's; a missing or stale one is bridged
         * on the last inputs that were fresh at a SYNC */
        bool enc_fresh = node->have_enc && node->enc_k == (uint16_t)(cycle_index & K16_MASK);
        bool sp_fresh = node->have_sp && node->sp_k == (uint16_t)(cycle_index & K16_MASK);
        if (enc_fresh) {
            node->in.enc_count = node->in_rx.enc_count;
            node->in_enc = 1;
            (void)jfw_wd_feed(&node->joint, JFW_STREAM_ENCODER);
        }
        if (sp_fresh) {
            node->in.pos_ref_q24 = node->in_rx.pos_ref_q24;
            node->in.vel_ref_q22 = node->in_rx.vel_ref_q22;
            node->in.tau_ff_q16 = node->in_rx.tau_ff_q16;
            node->in.mode = node->in_rx.mode;
            node->in_sp = 1;
            (void)jfw_wd_feed(&node->joint, JFW_STREAM_SETPOINT);
        }
        if (!enc_fresh || !sp_fresh) {
            node_sat_inc(&node->deadline_misses);   /* lockstep: a period bridged with the last inputs */
        }
        jfw_err_t e = jfw_wd_tick(&node->joint);
        if (e != JFW_OK) {
            node_enter_fault(node, (int32_t)e, cycle_index);
        }
    }
    node_control_step(node, cycle_index);
}


/* A SYNC of layout 1: E2E, the sequence check, then the step. */
void node_on_sync(jfw_node_t *node, const jfw_frame_t *f)
{
    struct fj_can_sync_t m;
    rx_verdict_t rx = rx_cyclic(node, JFW_STREAM_SYNC, f, FJ_CAN_SYNC_LENGTH);
    if (rx == RX_DROP) {
        return;
    }
    if (fj_can_sync_unpack(&m, f->data, f->len) < 0) {
        if (rx == RX_PENDING) {
            (void)rx_settle(node, JFW_STREAM_SYNC, f, false);   /* unreadable content */
        }
        return;
    }
    if (sync_settle(node, f, rx, m.cycle_index)) {
        sync_step(node, m.cycle_index);
    }
}

/* An ENCODER / SETPOINT's sequence content (cycle_index_lo) settles a pending E2E verdict: true
 * when the frame is to be used. Out of the window: a content reject, counted. */
static bool settle_cyclic_input(jfw_node_t *node, jfw_stream_t stream, const jfw_frame_t *f, rx_verdict_t rx,
                                uint16_t k_lo, uint32_t mask)
{
    if (rx != RX_PENDING) {
        return rx == RX_USE;
    }
    bool ok = cycle_window_ok(node, k_lo, mask);
    if (!ok) {
        node_sat_inc(&node->rx_rejects);
    }
    return rx_settle(node, stream, f, ok);
}

/* An encoder count that passed the frame's checks, of cycle k_lo (k mod 2^16): content-checked
 * and staged (paced: the step's input at once). */
static void stage_encoder(jfw_node_t *node, int32_t count, uint16_t k_lo, uint32_t id)
{
    jfw_err_t e = jfw_check_encoder(&node->joint, count);
    if (e != JFW_OK) {
        reject_content(node, &node->enc_rejecting, e, id);
        return;
    }
    node->enc_rejecting = 0;
    node->in_rx.enc_count = count;
    node->enc_k = k_lo;
    node->have_enc = 1;
    if (node->cfg.paced) {
        /* paced has no SYNC to tell a fresh input from junk: the newest valid frame is the input */
        node->in.enc_count = count;
        node->in_enc = 1;
        (void)jfw_wd_feed(&node->joint, JFW_STREAM_ENCODER);
    }
}

void node_board_encoder(jfw_node_t *node, uint32_t k)
{
    const jfw_board_t *board = node->cfg.board;
    int32_t count = 0;
    if (board->encoder_read(board->ctx, k, &count)) {
        /* EMCY 203's detail 0 (no CAN id): the board's own encoder */
        stage_encoder(node, count, (uint16_t)(k & K16_MASK), 0u);
    }
}

/* Setpoints that passed the frame's checks (raw wire values: SETPOINT's scales), of cycle k_lo:
 * content-checked and staged (paced: the step's input at once). */
static void stage_setpoint(jfw_node_t *node, int32_t pos_q24, int32_t vel_wire, int32_t tau_q16, uint8_t mode,
                           uint16_t k_lo, uint32_t id)
{
    const int32_t vel_q22 = vel_wire * VEL_UP;
    /* the core's own input checks (jfw_step would reject these), plus the DBC's tau_ff range */
    jfw_err_t e = jfw_check_setpoint(&node->joint, pos_q24, vel_q22, mode);
    if (e == JFW_OK && !fj_can_setpoint_tau_ff_nm_is_in_range(tau_q16)) {
        e = JFW_E_INPUT_RANGE;
    }
    if (e != JFW_OK) {
        reject_content(node, &node->sp_rejecting, e, id);
        return;
    }
    node->sp_rejecting = 0;
    node->in_rx.pos_ref_q24 = pos_q24;
    node->in_rx.vel_ref_q22 = vel_q22;
    node->in_rx.tau_ff_q16 = tau_q16;
    node->in_rx.mode = mode;
    node->sp_k = k_lo;
    node->have_sp = 1;
    if (node->cfg.paced) {
        node->in.pos_ref_q24 = pos_q24;
        node->in.vel_ref_q22 = vel_q22;
        node->in.tau_ff_q16 = tau_q16;
        node->in.mode = mode;
        node->in_sp = 1;
        (void)jfw_wd_feed(&node->joint, JFW_STREAM_SETPOINT);
    }
}

void node_on_encoder(jfw_node_t *node, const jfw_frame_t *f)
{
    struct fj_can_encoder_t m;
    const uint32_t id = f->can_id;
    rx_verdict_t rx = rx_cyclic(node, JFW_STREAM_ENCODER, f, FJ_CAN_ENCODER_LENGTH);
    if (rx == RX_DROP) {
        return;
    }
    if (fj_can_encoder_unpack(&m, f->data, f->len) < 0) {
        if (rx == RX_PENDING) {
            (void)rx_settle(node, JFW_STREAM_ENCODER, f, false);   /* unreadable content */
        }
        return;
    }
    if (!settle_cyclic_input(node, JFW_STREAM_ENCODER, f, rx, m.cycle_index_lo, K16_MASK) ||
        jfw_node_state(node) != JFW_NODE_OPERATIONAL) {
        return;
    }
    stage_encoder(node, m.enc_count, m.cycle_index_lo, id);
}

void node_on_setpoint(jfw_node_t *node, const jfw_frame_t *f)
{
    struct fj_can_setpoint_t m;
    const uint32_t id = f->can_id;
    rx_verdict_t rx = rx_cyclic(node, JFW_STREAM_SETPOINT, f, FJ_CAN_SETPOINT_LENGTH);
    if (rx == RX_DROP) {
        return;
    }
    if (fj_can_setpoint_unpack(&m, f->data, f->len) < 0) {
        if (rx == RX_PENDING) {
            (void)rx_settle(node, JFW_STREAM_SETPOINT, f, false);   /* unreadable content */
        }
        return;
    }
    if (!settle_cyclic_input(node, JFW_STREAM_SETPOINT, f, rx, m.cycle_index_lo, K16_MASK) ||
        jfw_node_state(node) != JFW_NODE_OPERATIONAL) {
        return;
    }
    stage_setpoint(node, m.pos_ref_rad, m.vel_ref_rad_s, m.tau_ff_nm, m.mode, m.cycle_index_lo, id);
}

/* Layout 2: the group's CYCLE, the SYNC of the group with each slot's encoder count and
 * references. One E2E stream (SYNC's receiver) and SYNC's sequence check; the node's slot is
 * staged as an ENCODER if its enc_valid bit is set and as a SETPOINT if its sp_valid bit is set,
 * then the step runs (a clear bit: that stream missing for the cycle, its watchdog counts).
 * Paced: the slot is the newest input (as ENCODER and SETPOINT frames are), the step runs on the
 * port's clock (jfw_node_period), not on the CYCLE. */
void node_on_cycle(jfw_node_t *node, const jfw_frame_t *f)
{
    struct fj_can_cycle_t m;
    rx_verdict_t rx = rx_cyclic(node, JFW_STREAM_SYNC, f, FJ_CAN_CYCLE_LENGTH);
    if (rx == RX_DROP) {
        return;
    }
    if (fj_can_cycle_unpack(&m, f->data, f->len) < 0) {
        if (rx == RX_PENDING) {
            (void)rx_settle(node, JFW_STREAM_SYNC, f, false);   /* unreadable content */
        }
        return;
    }
    const bool step = sync_settle(node, f, rx, m.cycle_index);
    if (!step && !node->cfg.paced) {
        return;   /* lockstep: out of sequence, not stepped on and not taken */
    }
    if (jfw_node_state(node) == JFW_NODE_OPERATIONAL) {
        const uint32_t slot = slot_index(&node->cfg);
        const uint16_t k_lo = (uint16_t)(m.cycle_index & K16_MASK);
        const int16_t count[GROUP_SLOTS] = {m.enc_count_1, m.enc_count_2, m.enc_count_3};
        const int32_t pos[GROUP_SLOTS] = {m.pos_ref_rad_1, m.pos_ref_rad_2, m.pos_ref_rad_3};
        const int32_t vel[GROUP_SLOTS] = {m.vel_ref_rad_s_1, m.vel_ref_rad_s_2, m.vel_ref_rad_s_3};
        const int32_t tau[GROUP_SLOTS] = {m.tau_ff_nm_1, m.tau_ff_nm_2, m.tau_ff_nm_3};
        const uint8_t mode[GROUP_SLOTS] = {m.mode_1, m.mode_2, m.mode_3};
        if (node->cfg.board == NULL && (((uint32_t)m.enc_valid >> slot) & 1u) != 0u) {
            stage_encoder(node, count[slot], k_lo, f->can_id);
        }
        if ((((uint32_t)m.sp_valid >> slot) & 1u) != 0u) {
            stage_setpoint(node, pos[slot], vel[slot], tau[slot], mode[slot], k_lo, f->can_id);
        }
    }
    if (step) {
        sync_step(node, m.cycle_index);
    }
}

/* Paced: the step trigger is the port's own clock (jfw_node.h jfw_node_period). */
void jfw_node_period(jfw_node_t *node, int64_t now_us, int64_t late_us)
{
    if (node == NULL || !node->cfg.paced) {
        return;
    }
    node->now_us = now_us;
    /* A late period still runs exactly one step on the newest inputs (the port does not burst
     * through the deadlines it missed). Lateness alone is no fault: what it breaks, stale inputs
     * or a runaway, the watchdog and the limits catch. */
    if (late_us > (int64_t)node->late_max_us) {
        node->late_max_us = (uint16_t)(late_us > UINT16_MAX ? UINT16_MAX : late_us);
    }
    if (late_us > (int64_t)(node->cfg.period_us / 2u)) {
        node_sat_inc(&node->deadline_misses);
    }
    if (node->cfg.board != NULL && jfw_node_state(node) == JFW_NODE_OPERATIONAL) {
        node_board_encoder(node, node->k_paced);   /* this period's count, from the board */
    }
    /* Not before the first ENCODER and SETPOINT after START: a step on no measurement would
     * start the PLL at angle 0 and see the first real count as a jump (a velocity-limit fault).
     * The watchdog counts from then on too: before, no torque is commanded (no TORQUE frame),
     * so a host that takes its time to start streaming is not a fault. */
    if (jfw_node_state(node) == JFW_NODE_OPERATIONAL && node->have_enc && node->have_sp) {
        node->wd_ticking = 1;
    }
    if (jfw_node_state(node) == JFW_NODE_OPERATIONAL && node->wd_ticking) {
        jfw_err_t e = jfw_wd_tick(&node->joint);   /* one tick per period of the own clock */
        if (e != JFW_OK) {
            node_enter_fault(node, (int32_t)e, node->k_paced);
        }
    }
    jfw_node_state_t s = jfw_node_state(node);
    if ((s == JFW_NODE_OPERATIONAL && node->wd_ticking) || s == JFW_NODE_FAULT) {
        node_control_step(node, node->k_paced++);
    }
    node_periodic(node);
}
