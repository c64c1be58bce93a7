/* board_io.h - the drive's board on the Linux port (jfw_node.h jfw_board_t): its encoder and its
 * power stage over the plant I/O link, a SocketCAN bus of its own (--io-iface), in the frames of
 * firmware/dbc/plant_io.dbc: IO_ENCODER in (the plant's count of each cycle for this node),
 * IO_TORQUE out (the step's command). */
#ifndef FJ_BOARD_IO_H
#define FJ_BOARD_IO_H

#include <stdbool.h>
#include <stdint.h>

#include "jfw_node.h"

typedef struct {
    int sock;
    int node;
    uint32_t k;            /* the cycle of the latest count received */
    int32_t count;
    bool have;             /* a count received since start */
    uint32_t rx_bad;       /* frames of the wrong size on the link (counted, never used) */
    uint32_t tx_failed;    /* IO_TORQUE frames the socket refused */
    uint32_t lost;         /* steps the link had no count of their cycle for */
    bool paced;            /* the drive runs on its own clock: the newest count, if it is new */
    bool fresh;            /* paced: a count arrived since the last read */
} bio_t;

/* A raw CAN socket on iface filtered to this node's IO_ENCODER. 0, or -errno. paced: the drive
 * steps on its own clock, whose period numbers are not the plant's cycles: a read takes the
 * newest count if one arrived since the last read (as a timer-encoder latched at the period's
 * tick), and a period without one is bridged, counting toward the encoder watchdog. */
int bio_open(bio_t *b, const char *iface, int node, bool paced);

/* The jfw_board_t of b (ctx = b): encoder_read drains the link without blocking and answers
 * with the count of cycle k if that is the latest received (lockstep: the plant sends it before
 * the master's SYNC or CYCLE of k; that it is then waiting here rests on the kernel's vcan, which
 * queues a frame at every receiving socket within the send call: an assumption of the HIL, which
 * its bit-identity checks would catch failing, not a property of a real bus; paced: the newest,
 * if new); torque_write
 * sends IO_TORQUE without blocking. */
jfw_board_t bio_board(bio_t *b);

#endif
