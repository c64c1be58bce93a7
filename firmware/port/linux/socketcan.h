/* socketcan.h - the SocketCAN plumbing the port's programs share (joint_fw, can_log,
 * can_pingpong): one place that opens a raw CAN socket, and one that prepares a recvmmsg batch. */
#ifndef FJ_SOCKETCAN_H
#define FJ_SOCKETCAN_H

#include <linux/can.h>
#include <stddef.h>
#include <sys/socket.h>

struct mmsghdr;   /* a GNU extension: only the programs that batch define _GNU_SOURCE */

/* receive queue of every socket sc_open opens, bytes (about 1,000 CAN FD frames in the kernel) */
#define SC_RCVBUF_BYTES (1 << 20)
struct iovec;

/* A raw CAN socket bound to iface: kernel filters (none = every frame), CAN FD frames if
 * fd_frames. Returns the socket or -errno (nothing left open on failure). */
int sc_open(const char *iface, const struct can_filter *filters, size_t n_filters, int fd_frames);

/* msgs[i] receives into frames[i]; ctrl (n blocks of ctrl_len bytes, may be NULL) holds each
 * message's control data (timestamps, drop counts). Call before every recvmmsg: the kernel
 * overwrites the lengths. */
void sc_mmsg_prepare(struct mmsghdr *msgs, struct iovec *iov, struct canfd_frame *frames, size_t n,
                     char *ctrl, size_t ctrl_len);

#endif
