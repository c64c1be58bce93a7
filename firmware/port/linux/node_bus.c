/* node_bus.c - see node_bus.h. */
#define _GNU_SOURCE   /* recvmmsg */
#include "node_bus.h"

#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>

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
    const jfw_frame_t *out = NULL;
    const int n = jfw_node_outbox(node, &out);
    uint32_t dropped = 0u;
    for (int i = 0; i < n; i++) {
        const jfw_frame_t *t = &out[i];
        struct canfd_frame f;
        memset(&f, 0, sizeof f);
        f.can_id = t->can_id;
        f.len = t->len;
        f.flags = t->fd ? CANFD_BRS : 0u;
        memcpy(f.data, t->data, t->len);
        size_t sz = t->fd ? sizeof(struct canfd_frame) : sizeof(struct can_frame);
        ssize_t w = send(sock, &f, sz, MSG_DONTWAIT);
        if (w != (ssize_t)sz) {
            dropped++;   /* ENOBUFS/EAGAIN: dropped, never retried */
        }
    }
    jfw_node_outbox_done(node, dropped);
}

/* At most this many frames per call: a flood on the driver's own ids (cangen -I 302 -g 0) must
 * not keep it in here; what is left is read on the next pass of the loop, after the control step
 * and the heartbeat had their turn. */
#define NB_DRAIN_MAX_FRAMES 64
#define NB_DRAIN_BATCH 16

/* Hands batch frames f[0..n) to the node at now_us; see nb_drain. */
static void deliver(int sock, jfw_node_t *node, const struct mmsghdr *m, const struct canfd_frame *f, int n,
                    int64_t now_us)
{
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
        jfw_node_rx(node, &fr, now_us);   /* a STORE or RESET_NODE is served within (cfg.storage) */
        nb_flush(sock, node);
    }
}

static struct canfd_frame rx_f[NB_DRAIN_BATCH];
static struct iovec rx_iov[NB_DRAIN_BATCH];
static struct mmsghdr rx_m[NB_DRAIN_BATCH];

/* One recvmmsg: the batch, 0 when nothing came (EAGAIN, EINTR, the receive timeout), or -errno. */
static int receive(int sock, int flags)
{
    sc_mmsg_prepare(rx_m, rx_iov, rx_f, NB_DRAIN_BATCH, NULL, 0);
    int n = recvmmsg(sock, rx_m, NB_DRAIN_BATCH, flags, NULL);
    if (n < 0) {
        return errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR ? 0 : -errno;
    }
    return n;
}

static int drain_rest(int sock, jfw_node_t *node, int done, int64_t now_us)
{
    while (done < NB_DRAIN_MAX_FRAMES) {
        int n = receive(sock, MSG_DONTWAIT);
        if (n <= 0) {
            return n;
        }
        deliver(sock, node, rx_m, rx_f, n, now_us);
        done += n;
        if (n < NB_DRAIN_BATCH) {
            return 0;
        }
    }
    return 0;
}

int nb_drain(int sock, jfw_node_t *node, int64_t now_us)
{
    /* One recvmmsg per batch instead of one recv per frame (and none to learn that the queue is
     * empty when a batch comes back short): inside UML every guest process shares one virtual
     * CPU, so each system call of a driver costs the whole rig's rate. */
    return drain_rest(sock, node, 0, now_us);
}

/* The kernel's receive timeout for a wait of timeout_us: a power of two of microseconds at or
 * below it (from 1,024 us; below that 1,024: late by under 1 ms, as the poll()'s millisecond
 * rounding was), so that a deadline approached by a stream of frames moves the setting a dozen
 * times, not on every pass. A wait cut short comes back to the loop, which waits again. */
static int64_t rcvtimeo_bucket_us(int64_t timeout_us)
{
    int64_t b = 1024;
    while (b * 2 <= timeout_us && b < ((int64_t)1 << 40)) {
        b *= 2;
    }
    return b;
}

int nb_wait_drain(nb_waiter_t *w, jfw_node_t *node, int64_t timeout_us, int64_t (*clock_us)(void),
                  int64_t *now_us)
{
    int flags = MSG_DONTWAIT;
    if (timeout_us > 0) {
        int64_t b = rcvtimeo_bucket_us(timeout_us);
        if (b != w->rcvtimeo_us) {
            struct timeval tv = {.tv_sec = (time_t)(b / 1000000), .tv_usec = (suseconds_t)(b % 1000000)};
            if (setsockopt(w->sock, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv) != 0) {
                return -errno;
            }
            w->rcvtimeo_us = b;
        }
        flags = MSG_WAITFORONE;    /* block for the first frame, take what else is queued */
    }
    int n = receive(w->sock, flags);
    *now_us = clock_us();          /* the one clock reading of the pass: after the wait */
    if (n <= 0) {
        return n;
    }
    deliver(w->sock, node, rx_m, rx_f, n, *now_us);
    if (n < NB_DRAIN_BATCH) {
        return n;
    }
    int r = drain_rest(w->sock, node, n, *now_us);
    return r < 0 ? r : n;
}
