/* board_io.c - the drive's board over the plant I/O link (board_io.h). */
#define _GNU_SOURCE
#include "board_io.h"

#include <errno.h>
#include <linux/can.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "fj_io.h"
#include "socketcan.h"

int bio_open(bio_t *b, const char *iface, int node, bool paced)
{
    memset(b, 0, sizeof *b);
    b->node = node;
    b->paced = paced;
    /* standard data frames of that id only: an extended or remote frame with the same low bits is
     * not a count */
    const struct can_filter f = {.can_id = (canid_t)(FJ_IO_IO_ENCODER_FRAME_ID + (uint32_t)node),
                                 .can_mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG};
    b->sock = sc_open(iface, &f, 1, 0);
    return b->sock < 0 ? b->sock : 0;
}

#define BIO_BATCH 8

/* Every IO_ENCODER waiting, the newest kept: the link carries one count per cycle. One recvmmsg
 * per batch, not one recv per frame and another to learn the queue is empty: inside UML each
 * system call of a drive costs the whole rig's rate (node_bus.c drains the control bus so). */
static void drain(bio_t *b)
{
    struct canfd_frame f[BIO_BATCH];
    struct iovec iov[BIO_BATCH];
    struct mmsghdr m[BIO_BATCH];
    for (;;) {
        sc_mmsg_prepare(m, iov, f, BIO_BATCH, NULL, 0);
        int n = recvmmsg(b->sock, m, BIO_BATCH, MSG_DONTWAIT, NULL);
        if (n <= 0) {
            return;   /* EAGAIN: nothing more; another error: the count stays the last one */
        }
        for (int i = 0; i < n; i++) {
            const struct canfd_frame *fr = &f[i];
            struct fj_io_io_encoder_t enc;
            if (m[i].msg_len != sizeof(struct can_frame) ||
                (fr->can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) != 0u ||
                fr->len != FJ_IO_IO_ENCODER_LENGTH || fj_io_io_encoder_unpack(&enc, fr->data, fr->len) < 0) {
                b->rx_bad++;
                continue;
            }
            b->count = enc.enc_count;
            b->k = enc.cycle_index;
            b->have = true;
            b->fresh = true;
        }
        if (n < BIO_BATCH) {
            return;
        }
    }
}

static bool encoder_read(void *ctx, uint32_t k, int32_t *count)
{
    bio_t *b = ctx;
    drain(b);
    if (b->paced) {
        bool fresh = b->fresh;
        b->fresh = false;
        if (!fresh) {
            b->lost++;
            return false;
        }
        *count = b->count;
        return true;
    }
    if (!b->have || b->k != k) {
        b->lost++;
        return false;
    }
    *count = b->count;
    return true;
}

static void torque_write(void *ctx, uint32_t k, int32_t tau_cmd_q16)
{
    bio_t *b = ctx;
    const struct fj_io_io_torque_t m = {.tau_cmd_nm = tau_cmd_q16, .cycle_index = k};
    struct can_frame fr = {.can_id = (canid_t)(FJ_IO_IO_TORQUE_FRAME_ID + (uint32_t)b->node),
                           .can_dlc = FJ_IO_IO_TORQUE_LENGTH};
    (void)fj_io_io_torque_pack(fr.data, &m, sizeof fr.data);
    if (send(b->sock, &fr, sizeof fr, MSG_DONTWAIT) != (ssize_t)sizeof fr) {
        b->tx_failed++;
    }
}

jfw_board_t bio_board(bio_t *b)
{
    return (jfw_board_t){.encoder_read = encoder_read, .torque_write = torque_write, .ctx = b};
}
