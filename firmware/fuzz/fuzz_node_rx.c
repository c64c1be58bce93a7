/* fuzz_node_rx.c - libFuzzer harness of the node layer (jfw_node.h) on arbitrary frames and
 * times: whatever arrives, the node never writes beyond its outbox, keeps one fault latch (the
 * reported FAULT and its code are the core's status and last_error), sends torque 0 in FAULT,
 * and every frame it sends unpacks with the DBC's code.
 *
 * Input: byte 0 bit 0 = paced, bit 1 = START right after boot (with the TOML parameters), bit 2
 * = layout 2, bit 3 = the port's storage in the configuration (STORE and RESET_NODE
 * served within jfw_node_rx), bit 4 = that storage fails, bit 5 = a board (jfw_board_t: the
 * encoder read from it, a count on two cycles of three; whenever the node is not OPERATIONAL the
 * last torque written to it must be 0: safe torque off at every transition, not at a next step).
 * Then records, op = byte & 3:
 *   0: a frame: id (2 bytes LE, 0x000-0xFFFF: ids above 0x7FF must be rejected), len (0-255),
 *      fd flag, then min(len, 64) data bytes; the CRC byte is recomputed when the next byte's
 *      bit 7 is set (bits 4..7 are then cleared: the reserved nibble; reaches the accepted paths
 *      despite the E2E check); a STORE the frame asked for is answered at once, OK when
 *      bit 1 of the fd byte is clear, STORAGE_ERROR when set;
 *   1: jfw_node_process after dt us (2 bytes LE);
 *   2: jfw_node_period after dt us (2 bytes LE), late_us = (op >> 2) * 100;
 *   3: jfw_node_boot: a reset with the TOML block (bit 2 clear) or a failed load (set). */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fj_can.h"
#include "jfw_e2e.h"
#include "jfw_node.h"
#include "jfw_secoc.h"
#include "toml_defaults.h"

#define CHECK(c) do { if (!(c)) { fprintf(stderr, "fuzz_node_rx: check failed at line %d: %s\n", __LINE__, #c); abort(); } } while (0)

static int32_t board_last_tau;   /* the last torque the node wrote to the board (input bit 5) */

static void drain_outbox(jfw_node_t *n)
{
    CHECK(n->tx_count <= JFW_NODE_TX_MAX);
    jfw_node_state_t s = jfw_node_state(n);
    /* one latch: FAULT is the core's, and so is its code */
    CHECK((s == JFW_NODE_FAULT) == (n->state != JFW_NODE_BOOT && n->joint.status == JFW_STATUS_FAULT));
    if (s == JFW_NODE_FAULT) {
        CHECK(jfw_node_error_code(n) == n->joint.last_error);
    }
    CHECK(n->params_crc == jfw_params_crc32(&n->params));   /* the cached CRC follows every change */
    /* with a board: outside OPERATIONAL the power stage holds 0, from the transition on */
    CHECK(n->cfg.board == NULL || jfw_node_state(n) == JFW_NODE_OPERATIONAL || board_last_tau == 0);
    /* lockstep steps only on inputs taken at a SYNC: never on a staged frame not yet fresh */
    CHECK(n->cfg.paced || !n->in_enc || n->have_enc);
    const jfw_frame_t *out = NULL;
    const int count = jfw_node_outbox(n, &out);
    CHECK(count == n->tx_count);
    for (int i = 0; i < count; i++) {
        const jfw_frame_t *f = &out[i];
        uint32_t base = f->can_id - n->cfg.node_id;
        CHECK(f->len <= JFW_FRAME_MAX_DATA);
        if (base == FJ_CAN_TORQUE_FRAME_ID) {
            struct fj_can_torque_t m;
            CHECK(!n->cfg.grouped && fj_can_torque_unpack(&m, f->data, f->len) == 0);
            CHECK(f->data[0] == jfw_e2e_crc(f->can_id, f->data, f->len));
            if (s == JFW_NODE_FAULT) {
                CHECK(m.tau_cmd_nm == 0);
            }
        } else if (base == FJ_CAN_TORQUE_SLIM_FRAME_ID) {
            /* layout 2's slim torque: its layout's only; the fault flag is the state */
            struct fj_can_torque_slim_t m;
            CHECK(n->cfg.grouped && fj_can_torque_slim_unpack(&m, f->data, f->len) == 0);
            CHECK(f->fd && f->data[0] == jfw_e2e_crc(f->can_id, f->data, f->len));
            CHECK(m.fault == (s == JFW_NODE_FAULT ? 1u : 0u));
            if (s == JFW_NODE_FAULT) {
                CHECK(m.tau_cmd_nm == 0);
            }
        } else if (base == FJ_CAN_TELEMETRY_STEP_FRAME_ID) {
            struct fj_can_telemetry_step_t m;
            CHECK(n->cfg.grouped && fj_can_telemetry_step_unpack(&m, f->data, f->len) == 0);
        } else if (base == FJ_CAN_HEARTBEAT_FRAME_ID) {
            struct fj_can_heartbeat_t m;
            CHECK(fj_can_heartbeat_unpack(&m, f->data, f->len) == 0 && m.hb_state <= JFW_NODE_FAULT);
            CHECK(f->fd && f->data[0] == jfw_e2e_crc(f->can_id, f->data, f->len));
        } else if (base == FJ_CAN_EMCY_FRAME_ID) {
            struct fj_can_emcy_t m;
            CHECK(fj_can_emcy_unpack(&m, f->data, f->len) == 0 && m.emcy_error_code != 0);
            CHECK(f->fd && f->data[0] == jfw_e2e_crc(f->can_id, f->data, f->len));
        } else if (base == FJ_CAN_TELEMETRY_FRAME_ID) {
            struct fj_can_telemetry_t m;
            CHECK(!n->cfg.grouped && fj_can_telemetry_unpack(&m, f->data, f->len) == 0);
        } else {
            struct fj_can_param_response_t m;
            CHECK(base == FJ_CAN_PARAM_RESPONSE_FRAME_ID && fj_can_param_response_unpack(&m, f->data, f->len) == 0);
        }
    }
    jfw_node_outbox_done(n, 0u);
}

/* The port's storage when the input selects one (data[0] bit 3): a block in memory, whose store
 * and load fail when data[0] bit 4 says so; both are called from inside jfw_node_rx. */
static jfw_params_t stored_block;
static uint8_t storage_fails;

static jfw_err_t fuzz_store(void *ctx, const jfw_params_t *block, uint32_t *detail)
{
    (void)ctx;
    *detail = 3u;
    if (storage_fails) {
        return JFW_E_PARAM_STORE;
    }
    stored_block = *block;
    return JFW_OK;
}

static jfw_err_t fuzz_load(void *ctx, jfw_params_t *block, uint32_t *detail)
{
    (void)ctx;
    *detail = 9u;
    if (storage_fails) {
        return JFW_E_PARAM_FILE;
    }
    *block = stored_block;
    return JFW_OK;
}

static const jfw_node_storage_t FUZZ_STORAGE = {.store = fuzz_store, .load = fuzz_load, .ctx = NULL};

/* The board when the input selects one (data[0] bit 5): counts of a slow ramp, none on every
 * third cycle (a lost I/O link frame); the torque it is given is checked against the state. */
static const jfw_node_t *board_node;

static bool fuzz_encoder_read(void *ctx, uint32_t k, int32_t *count)
{
    (void)ctx;
    *count = (int32_t)(k % 4096u);
    return (k % 3u) != 2u;
}

static void fuzz_torque_write(void *ctx, uint32_t k, int32_t tau_cmd_q16)
{
    (void)ctx;
    (void)k;
    CHECK(jfw_node_state(board_node) != JFW_NODE_FAULT || tau_cmd_q16 == 0);
    board_last_tau = tau_cmd_q16;
}

static const jfw_board_t FUZZ_BOARD = {.encoder_read = fuzz_encoder_read, .torque_write = fuzz_torque_write,
                                       .ctx = NULL};

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1) {
        return 0;
    }
    static jfw_node_t node;
    /* bit 0 paced, bit 2 layout 2: both layouts' receive paths get the frames, in both modes */
    const uint8_t paced = (uint8_t)(data[0] & 1u);
    const bool with_storage = (data[0] & 8u) != 0u;
    storage_fails = (uint8_t)((data[0] & 16u) != 0u);
    /* bit 6 with layout 2: an authenticating node (issue 23), so that arbitrary frames meet the
     * MAC and freshness checks too */
    static const jfw_node_keys_t FUZZ_KEYS = {.drive_key = {1, 2, 3}, .cycle_key = {4, 5, 6}};
    const uint8_t grouped = (uint8_t)((data[0] & 4u) != 0u);
    const bool authed = grouped && (data[0] & 64u) != 0u;
    const jfw_node_config_t cfg = {.node_id = 5, .paced = paced, .period_us = 1000, .clock_ns = NULL,
                                   .grouped = grouped,
                                   .storage = with_storage ? &FUZZ_STORAGE : NULL,
                                   .board = (data[0] & 32u) != 0u ? &FUZZ_BOARD : NULL,
                                   .keys = authed ? &FUZZ_KEYS : NULL, .session_seed = 77u};
    board_node = &node;
    board_last_tau = 0;
    CHECK(jfw_node_init(&node, &cfg) == JFW_OK);
    jfw_params_t block = JFW_TOML_DEFAULTS;
    jfw_params_defaults(&block);
    stored_block = block;
    int64_t t = 1000000;
    CHECK(jfw_node_boot(&node, &block, JFW_OK, 0, t) == JFW_OK);
    drain_outbox(&node);
    if (data[0] & 2u) {
        jfw_frame_t start = {.can_id = FJ_CAN_NMT_FRAME_ID, .len = FJ_CAN_NMT_LENGTH, .fd = 1,
                             .data = {FJ_CAN_NMT_NMT_COMMAND_START_CHOICE, 5}};
        if (authed) {
            /* sealed as the host seals it: freshness 1 under the node's session key */
            start.data[8] = 1u;
            CHECK(jfw_secoc_mac(&node.k_session, FJ_CAN_NMT_FRAME_ID, start.data, FJ_CAN_NMT_LENGTH - 4u, 1u,
                                start.data + FJ_CAN_NMT_LENGTH - 4u));
        }
        jfw_node_rx(&node, &start, t);
        CHECK(jfw_node_state(&node) == JFW_NODE_OPERATIONAL);
        drain_outbox(&node);
    }
    size_t i = 1;
    while (i < size) {
        uint8_t op = data[i++];
        if ((op & 3u) == 0u) {
            if (i + 4 > size) {
                break;
            }
            jfw_frame_t f;
            memset(&f, 0, sizeof f);
            f.can_id = (uint32_t)data[i] | (uint32_t)data[i + 1] << 8;
            f.len = data[i + 2];
            f.fd = data[i + 3] & 1u;
            i += 4;
            size_t n = f.len < JFW_FRAME_MAX_DATA ? f.len : JFW_FRAME_MAX_DATA;
            n = n < size - i ? n : size - i;
            memcpy(f.data, data + i, n);
            i += n;
            const uint8_t store_fails = data[i - 1 - n] & 2u;
            if (f.len >= 2 && f.len <= JFW_FRAME_MAX_DATA && (f.data[1] & 0x80u)) {
                f.data[1] &= 0x0Fu;
                f.data[0] = jfw_e2e_crc(f.can_id, f.data, f.len);
            }
            jfw_node_rx(&node, &f, t);
            if (with_storage) {
                /* served within the call: nothing is ever left for the port */
                CHECK(!jfw_node_store_requested(&node) && !jfw_node_reset_requested(&node));
            }
            if (jfw_node_store_requested(&node)) {
                CHECK(jfw_node_state(&node) == JFW_NODE_PRE_OPERATIONAL);
                drain_outbox(&node);
                CHECK(jfw_node_store_done(&node, store_fails ? JFW_E_PARAM_STORE : JFW_OK, 1, t) == JFW_OK);
                CHECK(!jfw_node_store_requested(&node));
            } else {
                CHECK(jfw_node_store_done(&node, JFW_OK, 0, t) == JFW_E_INPUT_RANGE);
            }
        } else if ((op & 3u) == 3u) {
            if (op & 4u) {
                CHECK(jfw_node_boot(&node, NULL, JFW_E_PARAM_FILE, 7, t) == JFW_OK);
            } else {
                CHECK(jfw_node_boot(&node, &block, JFW_OK, 0, t) == JFW_OK);
            }
        } else {
            if (i + 2 > size) {
                break;
            }
            t += (int64_t)((uint32_t)data[i] | (uint32_t)data[i + 1] << 8);
            i += 2;
            if ((op & 3u) == 1u) {
                jfw_node_process(&node, t);
                CHECK(jfw_node_next_deadline_us(&node) > t);   /* no timer left behind */
            } else {
                jfw_node_period(&node, t, (int64_t)(op >> 2) * 100);
            }
        }
        drain_outbox(&node);
    }
    return 0;
}
