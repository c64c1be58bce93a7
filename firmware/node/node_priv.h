/* node_priv.h - what the node's files share; not part of the public API (jfw_node.h). node.c is
 * the node itself (state, timers, outbox, EMCY, the control step) and calls no service; the
 * services (node_nmt.c, node_params.c, node_cyclic.c) call node.c; node_rx.c dispatches a
 * received frame to them. One way: node_rx -> services -> node. */
#ifndef JFW_NODE_PRIV_H
#define JFW_NODE_PRIV_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "fj_can.h"
#include "fj_dbc.h"
#include "jfw_e2e.h"
#include "jfw_node.h"
#include "jointfw.h"

void node_sat_inc(uint16_t *c);
void node_sat_add(uint16_t *c, uint32_t n);

/* Queues one frame in the outbox (dropped and counted in tx_dropped when it is full). */
void node_send(jfw_node_t *node, uint32_t base_id, const uint8_t *data, int len, bool fd);
void node_send_heartbeat(jfw_node_t *node);
/* The held block changed: its cached CRC-32 (params_crc) recomputed. Every change of
 * node->params calls it. */
void node_params_changed(jfw_node_t *node);
/* HEARTBEAT now if the held block's CRC-32 differs from the one the last HEARTBEAT reported. */
void node_note_params(jfw_node_t *node);
void node_send_emcy(jfw_node_t *node, int32_t code, uint32_t detail);
/* Sends HEARTBEAT and TELEMETRY if the reported state changed since the last HEARTBEAT. */
void node_note_state(jfw_node_t *node);
void node_set_state(jfw_node_t *node, jfw_node_state_t s);
/* Latches the fault in the core (once), reports the state, then EMCY with the code. */
void node_enter_fault(jfw_node_t *node, int32_t code, uint32_t detail);
/* One control period: jfw_step on the latest inputs and TORQUE (0 in FAULT). */
void node_control_step(jfw_node_t *node, uint32_t k);
/* The timers of jfw_node_process: HEARTBEAT, TELEMETRY when due. */
void node_periodic(jfw_node_t *node);

/* node_auth.c: authentication (cfg.keys; jfw_node.h "Authentication"). Without keys every check
 * passes and nothing is sealed. */
bool node_auth_on(const jfw_node_t *node);
void node_auth_init(jfw_node_t *node);          /* jfw_node_init: the keys expanded */
void node_auth_boot(jfw_node_t *node);          /* jfw_node_boot: the next session and its key */
void node_auth_run(jfw_node_t *node, uint32_t run_id);   /* an authenticated START: the run key */
void node_auth_start(jfw_node_t *node);         /* START accepted: auth_fails counts from 0 */
uint32_t node_auth_next_fresh(jfw_node_t *node, bool emcy);   /* HEARTBEAT's / EMCY's secoc_fresh (0 without keys) */
/* Whether a received NMT / PARAM_REQUEST / CYCLE goes on to its service; false: it failed its
 * authentication, was counted (and maybe reported) and is dropped. */
bool node_auth_nmt(jfw_node_t *node, const jfw_frame_t *f);
bool node_auth_param(jfw_node_t *node, const jfw_frame_t *f);
bool node_auth_cycle(jfw_node_t *node, const jfw_frame_t *f);
/* An E2E-protected frame b[0..n) of CAN id `id`, packed and protected: its MAC (the session key,
 * or the run key) over bytes 1..n-4 and `fresh` into its last 4 bytes, then its CRC again. */
void node_seal(jfw_node_t *node, uint32_t id, uint8_t *b, int n, bool run_key, uint32_t fresh);

/* node_nmt.c: an NMT frame's data */
void node_handle_nmt(jfw_node_t *node, const uint8_t *d, uint8_t len);
/* node_params.c: a PARAM_REQUEST frame's data */
void node_handle_param(jfw_node_t *node, const uint8_t *d, uint8_t len);
/* node_cyclic.c: the cyclic frames of layout 1 (SYNC, this node's ENCODER and SETPOINT) and of
 * layout 2 (its group's CYCLE) */
void node_on_sync(jfw_node_t *node, const jfw_frame_t *f);
void node_on_encoder(jfw_node_t *node, const jfw_frame_t *f);
void node_on_setpoint(jfw_node_t *node, const jfw_frame_t *f);
void node_on_cycle(jfw_node_t *node, const jfw_frame_t *f);
/* With a board (cfg.board): cycle k's count read from it and staged as an ENCODER's content. */
void node_board_encoder(jfw_node_t *node, uint32_t k);

#endif /* JFW_NODE_PRIV_H */
