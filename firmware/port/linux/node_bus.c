/* node_bus.c - see node_bus.h. */
#define _GNU_SOURCE   /* recvmmsg */
#include "node_bus.h"

#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <string.h>
#include <sys/socket.h>

#include "socketcan.h"

int nb_open(const char *iface, const jfw_node_config_t *cfg)
{
    const canid_t mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG;
    uint32_t ids[JFW_NODE_RX_IDS_MAX];
    int n = jfw_node_rx_ids(cfg, ids, JFW_NODE_RX_IDS_MAX);
    if (n <= 0 || n > JFW_NODE_RX_IDS_MAX) {
        return -EINVAL;
    }
    /* the node's own list (its layout's cyclic frames): the filter cannot disagree with jfw_node_rx */
    struct can_filter filt[JFW_NODE_RX_IDS_MAX];
    for (int i = 0; i < n; i++) {
        filt[i] = (struct can_filter){.can_id = (canid_t)ids[i], .can_mask = mask};
    }
    return sc_open(iface, filt, (size_t)n, 1);
}

void nb_flush(int sock, jfw_node_t *node)
{
    for (uint8_t i = 0; i < node->tx_count; i++) {
        const jfw_frame_t *t = &node->tx[i];
        struct canfd_frame f;
        memset(&f, 0, sizeof f);
        f.can_id = t->can_id;
        f.len = t->len;
        f.flags = t->fd ? CANFD_BRS : 0u;
        memcpy(f.data, t->data, t->len);
        size_t sz = t->fd ? sizeof(struct canfd_frame) : sizeof(struct can_frame);
        ssize_t w = send(sock, &f, sz, MSG_DONTWAIT);
        if (w != (ssize_t)sz && node->tx_dropped < UINT32_MAX) {
            node->tx_dropped++;   /* ENOBUFS/EAGAIN: dropped, never retried */
        }
    }
    node->tx_count = 0;
}

/* At most this many frames per call: a flood on the driver's own ids (cangen -I 302 -g 0) must
 * not keep it in here; what is left is read on the next pass of the loop, after the control step
 * and the heartbeat had their turn. */
#define NB_DRAIN_MAX_FRAMES 64
#define NB_DRAIN_BATCH 16

int nb_drain(int sock, jfw_node_t *node, int64_t now_us, nb_request_fn on_request, void *ctx)
{
    /* One recvmmsg per batch instead of one recv per frame (and none to learn that the queue is
     * empty when a batch comes back short): inside UML every guest process shares one virtual
     * CPU, so each system call of a driver costs the whole rig's rate. */
    static struct canfd_frame f[NB_DRAIN_BATCH];
    static struct iovec iov[NB_DRAIN_BATCH];
    static struct mmsghdr m[NB_DRAIN_BATCH];
    for (int done = 0; done < NB_DRAIN_MAX_FRAMES;) {
        sc_mmsg_prepare(m, iov, f, NB_DRAIN_BATCH, NULL, 0);
        int n = recvmmsg(sock, m, NB_DRAIN_BATCH, MSG_DONTWAIT, NULL);
        if (n < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
                return 0;
            }
            return -errno;
        }
        for (int i = 0; i < n; i++) {
            size_t r = m[i].msg_len;
            if (r != sizeof(struct canfd_frame) && r != sizeof(struct can_frame)) {
                jfw_node_rx_reject(node);
                continue;
            }
            /* the flag bits (error, remote, extended) keep the id above 0x7FF: the node rejects it */
            jfw_frame_t fr;
            fr.can_id = f[i].can_id;
            fr.fd = r == sizeof(struct canfd_frame) ? 1u : 0u;
            fr.len = f[i].len;
            memcpy(fr.data, f[i].data, f[i].len <= CANFD_MAX_DLEN ? f[i].len : CANFD_MAX_DLEN);
            jfw_node_rx(node, &fr, now_us);
            nb_flush(sock, node);
            if (jfw_node_store_requested(node) || jfw_node_reset_requested(node)) {
                on_request(node, now_us, ctx);   /* the frames behind it reach the stored/rebooted node */
                nb_flush(sock, node);
            }
        }
        done += n;
        if (n < NB_DRAIN_BATCH) {
            return 0;
        }
    }
    return 0;
}
