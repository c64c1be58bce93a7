/* node_auth.c - the check of a received command frame before any service sees it (issue 23;
 * jfw_node.h "Authentication", firmware/dbc/README.md "Authentication"), and what a frame that
 * fails costs: a count and an EMCY a second at most, nothing else. The keys: node_keys.c. */
#include "jfw_secoc.h"
#include "node_priv.h"

/* Where the DBC puts the freshness of a request (secoc_fresh) and a CYCLE's cycle_index, read as
 * whole bytes before the frame is unpacked (fj_dbc.h's start bits: never retyped here). */
#define NMT_FRESH_BYTE (FJ_DBC_NMT_SECOC_FRESH_START / 8u)
#define PARAM_FRESH_BYTE (FJ_DBC_PARAM_REQUEST_SECOC_FRESH_START / 8u)
#define CYCLE_INDEX_BYTE (FJ_DBC_CYCLE_CYCLE_INDEX_START / 8u)
_Static_assert(FJ_DBC_NMT_SECOC_FRESH_START % 8 == 0 && FJ_DBC_PARAM_REQUEST_SECOC_FRESH_START % 8 == 0 &&
               FJ_DBC_CYCLE_CYCLE_INDEX_START % 8 == 0, "the freshness values are byte-aligned u32s (le32)");
/* the authenticated frames end in their 4-byte MAC: what node_seal writes and the checks read */
#define MAC_LAST(msg) (FJ_DBC_##msg##_SECOC_MAC_START == (FJ_CAN_##msg##_LENGTH - JFW_SECOC_MAC_BYTES) * 8)
_Static_assert(MAC_LAST(NMT) && MAC_LAST(PARAM_REQUEST) && MAC_LAST(CYCLE) && MAC_LAST(TORQUE_SLIM) &&
               MAC_LAST(HEARTBEAT) && MAC_LAST(EMCY), "secoc_mac is the frame's last 4 bytes");

static uint32_t le32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

void node_auth_start(jfw_node_t *node)
{
    node->auth_fails = 0u;
    node->auth_emcy_sent = 0u;
}

/* The frame is dropped: counted, and reported once a period at most (an attacker's flood is not
 * relayed as a flood of EMCY). */
static bool failed(jfw_node_t *node, uint32_t id)
{
    node_sat_inc(&node->auth_fails);
    if (!node->auth_emcy_sent || node->now_us - node->auth_emcy_us >= JFW_NODE_AUTH_EMCY_PERIOD_US) {
        node->auth_emcy_sent = 1u;
        node->auth_emcy_us = node->now_us;
        node_send_emcy(node, JFW_E_AUTH, (id << 16) | node->auth_fails);
    }
    return false;
}

/* A request (NMT, PARAM_REQUEST): no E2E header, the MAC over every byte before it, the freshness
 * above the last one accepted in this session. */
static bool request_ok(jfw_node_t *node, const jfw_frame_t *f, unsigned fresh_byte)
{
    const uint32_t fresh = le32(f->data + fresh_byte);
    const size_t n = (size_t)f->len - JFW_SECOC_MAC_BYTES;
    /* the freshness first: it is public, and a replayed frame costs no MAC */
    if (fresh <= node->req_fresh_last ||
        !jfw_secoc_verify(&node->k_session, (uint16_t)f->can_id, f->data, n, fresh, f->data + n)) {
        return failed(node, f->can_id);
    }
    node->req_fresh_last = fresh;
    return true;
}

/* A frame of the wrong type or length goes on to its service, which rejects it as malformed
 * (rx_reject_count): it was never a frame whose MAC could be checked. */
bool node_auth_nmt(jfw_node_t *node, const jfw_frame_t *f)
{
    if (!node_auth_on(node) || !f->fd || f->len != FJ_CAN_NMT_LENGTH ||
        (f->data[1] != node->cfg.node_id && f->data[1] != 0u)) {
        return true;                     /* malformed, or another drive's: the service sees to it */
    }
    if (f->data[1] == 0u) {
        return failed(node, f->can_id);  /* a broadcast: no MAC can be made with every drive's key */
    }
    return request_ok(node, f, NMT_FRESH_BYTE);
}

bool node_auth_param(jfw_node_t *node, const jfw_frame_t *f)
{
    if (!node_auth_on(node)) {
        return true;
    }
    /* one of another length is no request either: without keys the service answers it
     * BAD_REQUEST with its op and seq, which would let anyone answer a host's pending request
     * through the genuine drive */
    if (!f->fd || f->len != FJ_CAN_PARAM_REQUEST_LENGTH) {
        return failed(node, f->can_id);
    }
    return request_ok(node, f, PARAM_FRESH_BYTE);
}

bool node_auth_cycle(jfw_node_t *node, const jfw_frame_t *f)
{
    /* before a START keyed the run (PRE_OPERATIONAL) a CYCLE is not used for anything: its CRC
     * alone is checked, as without authentication */
    if (!node_auth_on(node) || !f->fd || f->len != FJ_CAN_CYCLE_LENGTH || !node->run_keyed) {
        return true;
    }
    const uint32_t k = le32(f->data + CYCLE_INDEX_BYTE);
    const size_t n = (size_t)f->len - JFW_SECOC_MAC_BYTES;
    /* byte 0, the E2E CRC, is computed over the MAC and so is not under it; a verified CYCLE at or
     * below the last one is a replay (the master sends each cycle once) */
    if ((node->run_fresh_any && k <= node->run_fresh_last) ||
        !jfw_secoc_verify(&node->k_run, (uint16_t)f->can_id, f->data + 1, n - 1u, k, f->data + n)) {
        return failed(node, f->can_id);
    }
    node->run_fresh_any = 1u;
    node->run_fresh_last = k;
    return true;
}

