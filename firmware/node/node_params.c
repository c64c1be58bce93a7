/* node_params.c - the parameter server: READ, WRITE (checked as the block it would produce),
 * STORE (through the port's storage, or answered by the port) and RESTORE_DEFAULTS. */
#include "node_priv.h"

/* The wire's tables, from the DBC (fj_can.h *_CHOICE): never retyped here. */
#define PARAM_READ FJ_CAN_PARAM_REQUEST_PARAM_OP_READ_CHOICE
#define PARAM_WRITE FJ_CAN_PARAM_REQUEST_PARAM_OP_WRITE_CHOICE
#define PARAM_STORE FJ_CAN_PARAM_REQUEST_PARAM_OP_STORE_CHOICE
#define PARAM_RESTORE FJ_CAN_PARAM_REQUEST_PARAM_OP_RESTORE_DEFAULTS_CHOICE
#define PARAM_OP_NONE FJ_CAN_PARAM_RESPONSE_PARAM_OP_NONE_CHOICE
#define PST_BAD_REQUEST FJ_CAN_PARAM_RESPONSE_PARAM_STATUS_BAD_REQUEST_CHOICE
#define PST_OK FJ_CAN_PARAM_RESPONSE_PARAM_STATUS_OK_CHOICE
#define PST_UNKNOWN_INDEX FJ_CAN_PARAM_RESPONSE_PARAM_STATUS_UNKNOWN_INDEX_CHOICE
#define PST_OUT_OF_RANGE FJ_CAN_PARAM_RESPONSE_PARAM_STATUS_OUT_OF_RANGE_CHOICE
#define PST_WRONG_STATE FJ_CAN_PARAM_RESPONSE_PARAM_STATUS_WRONG_STATE_CHOICE
_Static_assert(FJ_CAN_PARAM_RESPONSE_PARAM_OP_WRITE_CHOICE == PARAM_WRITE, "one param_op table");
_Static_assert(FJ_CAN_PARAM_RESPONSE_PARAM_OP_RESTORE_DEFAULTS_CHOICE == PARAM_RESTORE, "one param_op table");
#define PST_STORAGE_ERROR FJ_CAN_PARAM_RESPONSE_PARAM_STATUS_STORAGE_ERROR_CHOICE
_Static_assert(FJ_CAN_PARAM_RESPONSE_PARAM_OP_STORE_CHOICE == PARAM_STORE, "one param_op table");

/* A write is checked as the block it would produce: a value inside its field's range can still
 * overflow a derived constant (L Ts, the PLL gains, x_sat...), which jfw_params_load finds. Such
 * a write is refused (OUT_OF_RANGE, EMCY with the jfw_err_t and the field index, counted), so the
 * block held always loads on START. If the held block is already unloadable (a parameter file
 * with a bad derived constant), only writes whose own field is the culprit are refused, so that
 * the host can still repair it field by field. */
static jfw_err_t check_param_write(const jfw_node_t *node, int32_t idx, int64_t value, int32_t *bad)
{
    jfw_config_t cfg;
    jfw_params_t trial = node->params;
    int32_t bad_before = -1;
    *bad = -1;
    jfw_err_t before = jfw_params_load(&cfg, &node->params, &bad_before);
    if (jfw_param_set(&trial, idx, value) != JFW_OK) {
        *bad = idx;
        return JFW_E_PARAM_INDEX;
    }
    jfw_err_t after = jfw_params_load(&cfg, &trial, bad);
    if (after != JFW_OK && (before == JFW_OK || *bad == idx)) {
        return after;
    }
    return JFW_OK;
}

static void param_response(jfw_node_t *node, uint32_t op, uint32_t status, uint32_t index, uint32_t seq,
                           int64_t value)
{
    struct fj_can_param_response_t r = {.param_op = (uint8_t)op, .param_status = (uint8_t)status,
                                        .param_index = (uint8_t)index, .param_seq = (uint8_t)seq,
                                        .param_value_micro = value};
    uint8_t b[FJ_CAN_PARAM_RESPONSE_LENGTH];
    int n = fj_can_param_response_pack(b, &r, sizeof b);
    if (n > 0) {
        node_send(node, FJ_CAN_PARAM_RESPONSE_FRAME_ID, b, n, true);
    }
}

static bool param_op_known(uint32_t op)
{
    return op == PARAM_READ || op == PARAM_WRITE || op == PARAM_STORE || op == PARAM_RESTORE;
}

/* STORE through cfg.storage: the held block written, answered at once. Without a storage the
 * port answers (jfw_node_store_requested, jfw_node_store_done). */
static void serve_store(jfw_node_t *node)
{
    const jfw_node_storage_t *st = node->cfg.storage;
    if (st == NULL) {
        return;
    }
    uint32_t detail = 0u;
    jfw_err_t err = st->store(st->ctx, &node->params, &detail);
    (void)jfw_node_store_done(node, err, detail, node->now_us);
}

void node_handle_param(jfw_node_t *node, const uint8_t *d, uint8_t len)
{
    /* A request of the wrong length or with an unknown op is answered BAD_REQUEST instead of
     * silence, so a client learns what is wrong: unpacked from the bytes it has (the rest read
     * as 0), op echoed if known else 0, index and seq as far as the bytes have them, value 0. */
    uint8_t buf[FJ_CAN_PARAM_REQUEST_LENGTH] = {0};
    for (uint8_t i = 0; i < len && i < FJ_CAN_PARAM_REQUEST_LENGTH; i++) {
        buf[i] = d[i];
    }
    struct fj_can_param_request_t q = {0};
    bool unpacked = fj_can_param_request_unpack(&q, buf, sizeof buf) >= 0;
    if (len != FJ_CAN_PARAM_REQUEST_LENGTH || !unpacked || !param_op_known(q.param_op)) {
        node_sat_inc(&node->rx_rejects);
        param_response(node, param_op_known(q.param_op) ? q.param_op : PARAM_OP_NONE, PST_BAD_REQUEST,
                            q.param_index, q.param_seq, 0);
        return;
    }
    uint32_t status = PST_OK;
    int64_t v = 0;
    int32_t idx = (int32_t)q.param_index;
    const bool pre_op = jfw_node_state(node) == JFW_NODE_PRE_OPERATIONAL;
    if (q.param_op == PARAM_STORE || q.param_op == PARAM_RESTORE) {
        /* index and value ignored; the held block changes only in PRE_OPERATIONAL */
        if (!pre_op) {
            node_sat_inc(&node->rx_rejects);
            param_response(node, q.param_op, PST_WRONG_STATE, q.param_index, q.param_seq, 0);
            return;
        }
        if (q.param_op == PARAM_STORE) {
            /* A second STORE while one is pending is answered BAD_REQUEST at once (counted); the
             * first stays pending and gets the port's answer: one STORE in flight, so each
             * response's index and seq are the request's it answers, and the port never stores
             * twice for one answer. */
            if (node->store_requested) {
                node_sat_inc(&node->rx_rejects);
                param_response(node, q.param_op, PST_BAD_REQUEST, q.param_index, q.param_seq, 0);
                return;
            }
            node->store_requested = 1;
            node->store_index = q.param_index;
            node->store_seq = q.param_seq;
            serve_store(node);
            return;
        }
        jfw_node_params_defaults(&node->cfg, &node->params);   /* the factory block of this mode */
        node_params_changed(node);
        param_response(node, q.param_op, PST_OK, q.param_index, q.param_seq, (int64_t)node->params_crc);
        node_note_params(node);
        return;
    }
    if (jfw_param_get(&node->params, idx, &v) != JFW_OK) {
        status = PST_UNKNOWN_INDEX;
        node_sat_inc(&node->rx_rejects);
    } else if (q.param_op == PARAM_WRITE) {
        int64_t lo;
        int64_t hi;
        int32_t bad = -1;
        jfw_err_t e;
        if (!pre_op) {
            status = PST_WRONG_STATE;
            node_sat_inc(&node->rx_rejects);
        } else if (jfw_param_range(idx, &lo, &hi) != JFW_OK || q.param_value_micro < lo ||
                   q.param_value_micro > hi) {
            status = PST_OUT_OF_RANGE;
            node_sat_inc(&node->rx_rejects);
        } else if ((e = check_param_write(node, idx, q.param_value_micro, &bad)) != JFW_OK) {
            status = PST_OUT_OF_RANGE;
            node_sat_inc(&node->rx_rejects);
            /* the response has no room for the reason: the EMCY carries it (state unchanged) */
            node_send_emcy(node, (int32_t)e, (uint32_t)idx << 16 | (uint32_t)(uint16_t)bad);
        } else {
            (void)jfw_param_set(&node->params, idx, q.param_value_micro);
            v = q.param_value_micro;
            node_params_changed(node);
        }
    }
    param_response(node, q.param_op, status, q.param_index, q.param_seq, v);
    node_note_params(node);
}

jfw_err_t jfw_node_store_done(jfw_node_t *node, jfw_err_t err, uint32_t detail, int64_t now_us)
{
    if (node == NULL) {
        return JFW_E_INPUT_NULL;
    }
    if (!node->store_requested) {
        return JFW_E_INPUT_RANGE;   /* nothing asked for: nothing to answer */
    }
    node->now_us = now_us;
    node->store_requested = 0;
    param_response(node, PARAM_STORE, err == JFW_OK ? PST_OK : PST_STORAGE_ERROR, node->store_index,
                   node->store_seq, (int64_t)node->params_crc);
    if (err != JFW_OK) {
        node_send_emcy(node, (int32_t)err, detail);
    }
    return JFW_OK;
}
