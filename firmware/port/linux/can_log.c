/* can_log.c - record every frame of a CAN interface in candump's log format (`candump -L`).
 *
 *   can_log --iface vcan0 [--rcvbuf BYTES] > run.log
 *
 * Why not candump itself: it takes one select() and one recvmsg() per frame. Inside User Mode
 * Linux, which runs every guest process on one virtual CPU, a lockstep HIL period puts 7 frames on
 * the bus and candump's 14 system calls per period cost the rig ~40 % of its rate (measured:
 * ~500 cycles/s with candump, ~800 without). This logger drains whatever has queued with one
 * recvmmsg() per wake-up. The output is the same format ("(sec.usec) iface ID#DATA", CAN FD as
 * "ID##<flags>DATA"), which `python -m cantools decode` reads; frames the kernel dropped for a
 * full receive buffer are counted (SO_RXQ_OVFL) and reported on stderr at exit, so a short log
 * never passes silently. Exit 0 on SIGINT/SIGTERM after flushing, 1 on a setup error.
 */
#define _GNU_SOURCE
#include "socketcan.h"
#include "stop.h"

#include <errno.h>
#include <linux/can.h>
#include <net/if.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#define BATCH 64


static int usage(const char *argv0)
{
    fprintf(stderr, "usage: %s --iface IFACE [--rcvbuf BYTES]\n"
                    "  writes every frame of IFACE to stdout in candump -L format\n", argv0);
    return 1;
}

int main(int argc, char **argv)
{
    const char *iface = NULL;
    int rcvbuf = 8 << 20;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--iface") == 0 && i + 1 < argc) {
            iface = argv[++i];
        } else if (strcmp(argv[i], "--rcvbuf") == 0 && i + 1 < argc) {
            rcvbuf = atoi(argv[++i]);
        } else if (strcmp(argv[i], "--help") == 0 || strcmp(argv[i], "-h") == 0) {
            usage(argv[0]);
            return 0;
        } else {
            return usage(argv[0]);
        }
    }
    if (iface == NULL || strlen(iface) >= IFNAMSIZ || rcvbuf <= 0) {
        return usage(argv[0]);
    }

    int fd = sc_open(iface, NULL, 0, 1);
    if (fd < 0) {
        fprintf(stderr, "can_log: cannot open %s: %s\n", iface, strerror(-fd));
        return 1;
    }
    int one = 1;
    if (setsockopt(fd, SOL_SOCKET, SO_TIMESTAMP, &one, sizeof one) != 0 ||
        setsockopt(fd, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one) != 0) {
        perror("can_log: setsockopt");
        return 1;
    }
    /* FORCE needs CAP_NET_ADMIN (root, as inside UML); otherwise the capped size is still better */
    if (setsockopt(fd, SOL_SOCKET, SO_RCVBUFFORCE, &rcvbuf, sizeof rcvbuf) != 0) {
        (void)setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
    }

    if (stop_on_signals() != 0) {
        perror("can_log: sigaction");
        return 1;
    }

    static struct canfd_frame frames[BATCH];
    static struct iovec iov[BATCH];
    static char ctrl[BATCH][CMSG_SPACE(sizeof(struct timeval)) + CMSG_SPACE(sizeof(uint32_t))];
    static struct mmsghdr msgs[BATCH];
    static char line[200];
    unsigned long long logged = 0;
    uint32_t dropped = 0;

    while (!stop_requested) {
        sc_mmsg_prepare(msgs, iov, frames, BATCH, &ctrl[0][0], sizeof ctrl[0]);
        int n = recvmmsg(fd, msgs, BATCH, MSG_WAITFORONE, NULL);
        if (n < 0) {
            if (errno == EINTR) {
                continue;
            }
            perror("can_log: recvmmsg");
            break;
        }
        for (int i = 0; i < n; i++) {
            struct timeval tv = {0, 0};
            for (struct cmsghdr *c = CMSG_FIRSTHDR(&msgs[i].msg_hdr); c != NULL;
                 c = CMSG_NXTHDR(&msgs[i].msg_hdr, c)) {
                if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_TIMESTAMP) {
                    memcpy(&tv, CMSG_DATA(c), sizeof tv);
                } else if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL) {
                    memcpy(&dropped, CMSG_DATA(c), sizeof dropped);
                }
            }
            const struct canfd_frame *f = &frames[i];
            int fd_frame = msgs[i].msg_len == CANFD_MTU;
            int eff = (f->can_id & CAN_EFF_FLAG) != 0;
            int pos = snprintf(line, sizeof line, "(%lld.%06ld) %s %0*X#%s", (long long)tv.tv_sec,
                               (long)tv.tv_usec, iface, eff ? 8 : 3,
                               (unsigned)(f->can_id & (eff ? CAN_EFF_MASK : CAN_SFF_MASK)),
                               fd_frame ? "#" : "");
            if (fd_frame) {
                pos += snprintf(line + pos, sizeof line - (size_t)pos, "%X", f->flags & 0xFu);
            }
            for (unsigned b = 0; b < f->len && b < CANFD_MAX_DLEN; b++) {
                pos += snprintf(line + pos, sizeof line - (size_t)pos, "%02X", f->data[b]);
            }
            line[pos++] = '\n';
            fwrite(line, 1, (size_t)pos, stdout);
            logged++;
        }
    }
    fflush(stdout);
    fprintf(stderr, "can_log: %llu frames logged, %u dropped by the kernel\n", logged, dropped);
    close(fd);
    return dropped == 0 ? 0 : 2;
}
