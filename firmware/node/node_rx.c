/* node_rx.c - receive: which ids the node takes (the port's filter) and to which service each goes
 * (node_nmt.c, node_params.c, node_cyclic.c); what no service takes is counted, never dropped
 * silently (jfw_node.h "Receive"). */
#include "node_priv.h"

/* Layout 2: a node's CYCLE is its group's (firmware/dbc/README.md "Layout 2"). */
static uint32_t group_index(const jfw_node_config_t *cfg)
{
    return ((uint32_t)cfg->node_id - JFW_NODE_ID_MIN) / FJ_DBC_CYCLE_SLOTS;
}

int jfw_node_rx_ids(const jfw_node_config_t *cfg, uint32_t *ids, int max)
{
    if (cfg == NULL || cfg->node_id < JFW_NODE_ID_MIN || cfg->node_id > JFW_NODE_ID_MAX) {
        return 0;
    }
    const uint32_t n = cfg->node_id;
    uint32_t all[JFW_NODE_RX_IDS_MAX];
    int count = 0;
    all[count++] = FJ_CAN_NMT_FRAME_ID;
    if (cfg->grouped) {
        all[count++] = FJ_CAN_CYCLE_FRAME_ID + group_index(cfg);
    } else {
        all[count++] = FJ_CAN_SYNC_FRAME_ID;
        if (cfg->board == NULL) {
            all[count++] = FJ_CAN_ENCODER_FRAME_ID + n;   /* with a board the encoder is its own */
        }
        all[count++] = FJ_CAN_SETPOINT_FRAME_ID + n;
    }
    all[count++] = FJ_CAN_PARAM_REQUEST_FRAME_ID + n;
    for (int i = 0; i < count && i < max && ids != NULL; i++) {
        ids[i] = all[i];
    }
    return count;
}

void jfw_node_rx_reject(jfw_node_t *node)
{
    if (node != NULL) {
        node_sat_inc(&node->rx_rejects);
    }
}

#define CAN_SFF_ID_MAX 0x7FFu
#define CAN_CLASSIC_MAX_DLEN 8u

void jfw_node_rx(jfw_node_t *node, const jfw_frame_t *frame, int64_t now_us)
{
    if (node == NULL || frame == NULL) {
        return;
    }
    node->now_us = now_us;
    const uint32_t id = frame->can_id;
    const uint8_t len = frame->len;
    if (id > CAN_SFF_ID_MAX || len > (frame->fd ? JFW_FRAME_MAX_DATA : CAN_CLASSIC_MAX_DLEN)) {
        node_sat_inc(&node->rx_rejects);
        return;
    }
    const uint8_t *d = frame->data;
    const uint32_t n = node->cfg.node_id;
    /* every frame this node receives is CAN FD (the DBC's); a classic one is rejected
     * (rx_reject_count). With keys, NMT, PARAM_REQUEST and CYCLE pass their authentication
     * before their service sees them (node_auth.c) */
    if (id == FJ_CAN_NMT_FRAME_ID) {
        if (!frame->fd) {
            node_sat_inc(&node->rx_rejects);
            return;
        }
        if (node_auth_nmt(node, frame)) {
            node_handle_nmt(node, d, len);
        }
    } else if (node->cfg.grouped && id == FJ_CAN_CYCLE_FRAME_ID + group_index(&node->cfg)) {
        if (node_auth_cycle(node, frame)) {
            node_on_cycle(node, frame);
        }
    } else if (node->cfg.grouped && (id == FJ_CAN_SYNC_FRAME_ID || id == FJ_CAN_ENCODER_FRAME_ID + n ||
                                     id == FJ_CAN_SETPOINT_FRAME_ID + n)) {
        node_sat_inc(&node->rx_rejects);   /* layout 1's streams: not this node's layout */
    } else if (id == FJ_CAN_SYNC_FRAME_ID) {
        node_on_sync(node, frame);
    } else if (id == FJ_CAN_ENCODER_FRAME_ID + n && node->cfg.board == NULL) {
        node_on_encoder(node, frame);
    } else if (id == FJ_CAN_SETPOINT_FRAME_ID + n) {
        node_on_setpoint(node, frame);
    } else if (id == FJ_CAN_PARAM_REQUEST_FRAME_ID + n) {
        if (!frame->fd) {
            node_sat_inc(&node->rx_rejects);
            return;
        }
        if (node_auth_param(node, frame)) {
            node_handle_param(node, d, len);
        }
    } else {
        node_sat_inc(&node->rx_rejects);   /* the port's filter should have kept it out */
    }
}
