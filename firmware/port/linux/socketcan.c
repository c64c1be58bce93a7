/* socketcan.c - see socketcan.h. */
#define _GNU_SOURCE   /* struct mmsghdr */
#include "socketcan.h"

#include <errno.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <string.h>
#include <unistd.h>

static int fail(int s)
{
    int e = errno;
    close(s);
    return -e;
}

int sc_open(const char *iface, const struct can_filter *filters, size_t n_filters, int fd_frames)
{
    int s = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (s < 0) {
        return -errno;
    }
    int on = 1;
    if (n_filters > 0 &&
        setsockopt(s, SOL_CAN_RAW, CAN_RAW_FILTER, filters, (socklen_t)(n_filters * sizeof *filters)) < 0) {
        return fail(s);
    }
    /* A burst on a subscribed id (a flood on the SYNC id, a scheduler stall under load) must not
     * overflow the default ~200-frame queue and drop the genuine frame behind it: a lockstep
     * period whose SYNC is lost has no TORQUE and the rig's wait ends the run. Best effort:
     * FORCE needs CAP_NET_ADMIN, the plain request is capped by net.core.rmem_max. */
    int rcvbuf = SC_RCVBUF_BYTES;
    if (setsockopt(s, SOL_SOCKET, SO_RCVBUFFORCE, &rcvbuf, sizeof rcvbuf) != 0) {
        (void)setsockopt(s, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
    }
    if (fd_frames && setsockopt(s, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on) < 0) {
        return fail(s);
    }
    unsigned int ifindex = if_nametoindex(iface);
    if (ifindex == 0) {
        return fail(s);
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = (int)ifindex;
    if (bind(s, (struct sockaddr *)&addr, sizeof addr) < 0) {
        return fail(s);
    }
    return s;
}

void sc_mmsg_prepare(struct mmsghdr *msgs, struct iovec *iov, struct canfd_frame *frames, size_t n,
                     char *ctrl, size_t ctrl_len)
{
    for (size_t i = 0; i < n; i++) {
        iov[i].iov_base = &frames[i];
        iov[i].iov_len = sizeof frames[i];
        memset(&msgs[i].msg_hdr, 0, sizeof msgs[i].msg_hdr);
        msgs[i].msg_hdr.msg_iov = &iov[i];
        msgs[i].msg_hdr.msg_iovlen = 1;
        if (ctrl != NULL) {
            msgs[i].msg_hdr.msg_control = ctrl + i * ctrl_len;
            msgs[i].msg_hdr.msg_controllen = ctrl_len;
        }
    }
}
