/* node_bus.h - the node layer (jfw_node.h) on a SocketCAN socket: the kernel filters of one
 * node, the outbox sent without blocking, and the receive queue drained in recvmmsg batches. */
#ifndef FJ_NODE_BUS_H
#define FJ_NODE_BUS_H

#include <stdint.h>

#include "jfw_node.h"

/* A raw CAN FD socket on iface that lets only this node's frames and the broadcasts through
 * (jfw_node_rx_ids of cfg). Returns the socket or -errno. */
int nb_open(const char *iface, const jfw_node_config_t *cfg);

/* Sends the node's outbox and empties it. Never blocks: a frame the socket cannot take is
 * dropped and counted in the node's tx_dropped (the next period sends fresh data). */
void nb_flush(int sock, jfw_node_t *node);

/* Hands every waiting frame (at most 64 per call) to jfw_node_rx at now_us, flushing the outbox
 * after each (a STORE or RESET_NODE is served within jfw_node_rx, through the node's storage, so
 * the frames behind it reach the stored or rebooted node). 0, or -errno on a socket error. */
int nb_drain(int sock, jfw_node_t *node, int64_t now_us);

/* The receive side of a lockstep loop: one blocking recvmmsg per pass instead of poll() and then
 * recvmmsg (inside UML each system call of a driver costs the whole rig's rate). */
typedef struct {
    int sock;
    int64_t rcvtimeo_us;   /* the SO_RCVTIMEO set, 0 = none yet */
} nb_waiter_t;

/* Waits up to about timeout_us (0 or less: not at all; a longer wait may come back early, never
 * later than 1 ms after it) for frames, reads the clock once (*now_us), and hands what came to
 * jfw_node_rx at that time as nb_drain does. The number of frames of the first batch (0: none
 * came), or -errno on a socket error. */
int nb_wait_drain(nb_waiter_t *w, jfw_node_t *node, int64_t timeout_us, int64_t (*clock_us)(void),
                  int64_t *now_us);

#endif
