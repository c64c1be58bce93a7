/* can_udp_gateway.c - a CAN interface joined to python-can's udp_multicast bus, as a CAN adapter
 * joins an operator's PC to a robot's bus: frames whose id passes an --up filter go from the CAN
 * side to the UDP group, frames of the group whose id passes a --down filter go to the CAN side.
 *
 *   can_udp_gateway --iface vcan0 --group 239.77.0.1:47000 --up 0x700/0x780 ... --down 0x000/0x7FF ...
 *                   [--period-ms 20] [--loop]
 *
 * The filters are not this program's: `python -m host.drive.bridge` computes them from the DBC
 * (host.drive.api.receive_filters of the drives' status and a tool's requests) and execs this
 * program with them. Why C when the same gateway exists in Python (host.drive.bridge.Bridge):
 * inside User Mode Linux the gateway shares the one virtual CPU with the plant, the bus master and
 * the drives, and the Python one cost the lockstep HIL 0.84 of its rate with the dashboard
 * attached (issue 22 asks 0.9). Here the kernel's CAN filters wake the gateway only for the frames
 * it forwards, and one recvmmsg and one sendmmsg move a whole batch.
 *
 * The UDP payload is python-can's: one msgpack map per frame with the keys of
 * can.interfaces.udp_multicast.utils.pack_message (a receiver replaces "timestamp" by its socket's
 * own). IPv4 groups only; TTL 1, as python-can's default. The group is not looped back to this
 * host's own sockets unless --loop (a tool on the same host would then see what the gateway sends,
 * and so would the gateway, which then drops it by its filter at the cost of a wake-up a frame).
 *
 * Exit 0 on SIGINT/SIGTERM with the counts on stdout, 1 on a setup error, 2 when a side fails.
 */
#define _GNU_SOURCE
#include "socketcan.h"
#include "stop.h"

#include <arpa/inet.h>
#include <errno.h>
#include <linux/can.h>
#include <net/if.h>
#include <netinet/in.h>
#include <poll.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define BATCH 32
#define MAX_FILTERS 64
#define PACKET_MAX 256          /* a 64-byte CAN FD frame packs to 220 bytes */

struct filters {
    struct can_filter f[MAX_FILTERS];
    size_t n;
};

struct counts {
    unsigned long long up, down, up_lost, down_lost, down_filtered, down_bad;
};

/* --- msgpack, the part pack_message writes ----------------------------------------------------- */

struct out {
    uint8_t *p;
    size_t n, cap;
    int overflow;
};

static void put(struct out *o, const void *src, size_t len)
{
    if (o->n + len > o->cap) {
        o->overflow = 1;
        return;
    }
    memcpy(o->p + o->n, src, len);
    o->n += len;
}

static void put_u8(struct out *o, uint8_t b) { put(o, &b, 1); }

static void put_key(struct out *o, const char *k)
{
    size_t len = strlen(k);          /* every key is shorter than 32: a fixstr */
    put_u8(o, (uint8_t)(0xA0u | len));
    put(o, k, len);
}

static void put_bool(struct out *o, int v) { put_u8(o, v ? 0xC3 : 0xC2); }

static void put_uint(struct out *o, uint32_t v)
{
    uint8_t b[5] = {0xCE, (uint8_t)(v >> 24), (uint8_t)(v >> 16), (uint8_t)(v >> 8), (uint8_t)v};
    if (v < 128) {
        put_u8(o, (uint8_t)v);
    } else {
        put(o, b, sizeof b);
    }
}

static void put_double(struct out *o, double d)
{
    uint64_t u;
    memcpy(&u, &d, sizeof u);
    uint8_t b[9] = {0xCB};
    for (int i = 0; i < 8; i++) {
        b[1 + i] = (uint8_t)(u >> (56 - 8 * i));
    }
    put(o, b, sizeof b);
}

/* One frame as pack_message packs a can.Message; the length, or 0 if it did not fit. */
static size_t pack_frame(const struct canfd_frame *f, int fd_frame, double t_s, uint8_t *buf, size_t cap)
{
    struct out o = {buf, 0, cap, 0};
    int eff = (f->can_id & CAN_EFF_FLAG) != 0;
    uint8_t len = f->len > CANFD_MAX_DLEN ? CANFD_MAX_DLEN : f->len;
    put_u8(&o, 0x80 | 11);
    put_key(&o, "timestamp");
    put_double(&o, t_s);
    put_key(&o, "arbitration_id");
    put_uint(&o, f->can_id & (eff ? CAN_EFF_MASK : CAN_SFF_MASK));
    put_key(&o, "is_extended_id");
    put_bool(&o, eff);
    put_key(&o, "is_remote_frame");
    put_bool(&o, (f->can_id & CAN_RTR_FLAG) != 0);
    put_key(&o, "is_error_frame");
    put_bool(&o, (f->can_id & CAN_ERR_FLAG) != 0);
    put_key(&o, "channel");
    put_u8(&o, 0xC0);
    put_key(&o, "dlc");
    put_uint(&o, len);
    put_key(&o, "data");
    put_u8(&o, 0xC4);
    put_u8(&o, len);
    put(&o, f->data, len);
    put_key(&o, "is_fd");
    put_bool(&o, fd_frame);
    put_key(&o, "bitrate_switch");
    put_bool(&o, fd_frame && (f->flags & CANFD_BRS) != 0);
    put_key(&o, "error_state_indicator");
    put_bool(&o, fd_frame && (f->flags & CANFD_ESI) != 0);
    return o.overflow ? 0 : o.n;
}

/* --- msgpack, what a sender may write for those keys (any packer's choice of widths) ---------- */

struct in {
    const uint8_t *p;
    size_t n, i;
};

enum kind { K_BAD, K_NIL, K_BOOL, K_UINT, K_INT, K_FLOAT, K_STR, K_BIN };

struct value {
    enum kind kind;
    uint64_t u;                 /* bool, uint; int's bits */
    const uint8_t *bytes;       /* str, bin */
    size_t len;
};

static int take(struct in *in, size_t len, const uint8_t **at)
{
    if (in->n - in->i < len) {
        return 0;
    }
    *at = in->p + in->i;
    in->i += len;
    return 1;
}

static uint64_t be(const uint8_t *b, size_t len)
{
    uint64_t v = 0;
    for (size_t i = 0; i < len; i++) {
        v = (v << 8) | b[i];
    }
    return v;
}

static struct value next_value(struct in *in)
{
    struct value v = {K_BAD, 0, NULL, 0};
    const uint8_t *b;
    if (!take(in, 1, &b)) {
        return v;
    }
    uint8_t t = b[0];
    size_t w = 0, lw = 0;               /* width of a number; width of a length */
    if (t <= 0x7F) {
        v.kind = K_UINT;
        v.u = t;
        return v;
    }
    if (t >= 0xE0) {
        v.kind = K_INT;
        v.u = (uint64_t)(int64_t)(int8_t)t;
        return v;
    }
    if ((t & 0xE0) == 0xA0) {
        v.kind = K_STR;
        v.len = t & 0x1Fu;
    } else if (t == 0xC0) {
        v.kind = K_NIL;
        return v;
    } else if (t == 0xC2 || t == 0xC3) {
        v.kind = K_BOOL;
        v.u = t == 0xC3;
        return v;
    } else if (t >= 0xCC && t <= 0xCF) {
        v.kind = K_UINT;
        w = (size_t)1 << (t - 0xCC);
    } else if (t >= 0xD0 && t <= 0xD3) {
        v.kind = K_INT;
        w = (size_t)1 << (t - 0xD0);
    } else if (t == 0xCA || t == 0xCB) {
        v.kind = K_FLOAT;
        w = t == 0xCA ? 4 : 8;
    } else if (t >= 0xD9 && t <= 0xDB) {
        v.kind = K_STR;
        lw = (size_t)1 << (t - 0xD9);
    } else if (t >= 0xC4 && t <= 0xC6) {
        v.kind = K_BIN;
        lw = (size_t)1 << (t - 0xC4);
    } else {
        return v;                       /* arrays, maps, ext: no key of a frame has them */
    }
    if (w > 0) {
        if (!take(in, w, &b)) {
            v.kind = K_BAD;
            return v;
        }
        v.u = be(b, w);
        if (v.kind == K_INT && w < 8) {  /* sign-extend */
            uint64_t sign = (uint64_t)1 << (8 * w - 1);
            v.u = (v.u ^ sign) - sign;
        }
        return v;
    }
    if (lw > 0) {
        if (!take(in, lw, &b)) {
            v.kind = K_BAD;
            return v;
        }
        v.len = (size_t)be(b, lw);
    }
    if (!take(in, v.len, &v.bytes)) {
        v.kind = K_BAD;
    }
    return v;
}

static int key_is(const struct value *k, const char *name)
{
    return k->kind == K_STR && k->len == strlen(name) && memcmp(k->bytes, name, k->len) == 0;
}

static int is_true(const struct value *v)
{
    return v->kind == K_BOOL && v->u != 0;
}

/* A packet of the group as a frame for the CAN side; 0 = CAN_MTU or CANFD_MTU to write, -1 = not
 * a frame this gateway sends (malformed, an error or remote frame, a data length CAN cannot carry). */
static int unpack_frame(const uint8_t *p, size_t n, struct canfd_frame *f)
{
    struct in in = {p, n, 0};
    const uint8_t *b;
    if (!take(&in, 1, &b)) {
        return -1;
    }
    size_t entries;
    if ((b[0] & 0xF0) == 0x80) {
        entries = b[0] & 0x0Fu;
    } else if (b[0] == 0xDE && take(&in, 2, &b)) {
        entries = (size_t)be(b, 2);
    } else {
        return -1;
    }
    memset(f, 0, sizeof *f);
    int have_id = 0, eff = 0, fd = 0, brs = 0, esi = 0, bad = 0;
    uint64_t id = 0;
    const uint8_t *data = NULL;
    size_t len = 0;
    for (size_t e = 0; e < entries; e++) {
        struct value k = next_value(&in);
        struct value v = next_value(&in);
        if (k.kind == K_BAD || v.kind == K_BAD) {
            return -1;
        }
        if (key_is(&k, "arbitration_id")) {
            have_id = v.kind == K_UINT;
            id = v.u;
        } else if (key_is(&k, "is_extended_id")) {
            eff = is_true(&v);
        } else if (key_is(&k, "is_remote_frame") || key_is(&k, "is_error_frame")) {
            bad |= is_true(&v);
        } else if (key_is(&k, "is_fd")) {
            fd = is_true(&v);
        } else if (key_is(&k, "bitrate_switch")) {
            brs = is_true(&v);
        } else if (key_is(&k, "error_state_indicator")) {
            esi = is_true(&v);
        } else if (key_is(&k, "data")) {
            if (v.kind != K_BIN) {
                return -1;
            }
            data = v.bytes;
            len = v.len;
        }
    }
    static const uint8_t fd_lengths[] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64};
    int len_ok = 0;
    for (size_t i = 0; i < sizeof fd_lengths; i++) {
        len_ok |= len == fd_lengths[i] && (fd || len <= CAN_MAX_DLEN);
    }
    if (!have_id || bad || !len_ok || id > (eff ? CAN_EFF_MASK : CAN_SFF_MASK)) {
        return -1;
    }
    f->can_id = (canid_t)id | (eff ? CAN_EFF_FLAG : 0u);
    f->len = (uint8_t)len;
    f->flags = (uint8_t)((fd && brs ? CANFD_BRS : 0) | (fd && esi ? CANFD_ESI : 0));
    if (len > 0) {
        memcpy(f->data, data, len);
    }
    return fd ? CANFD_MTU : CAN_MTU;
}

/* --- the two sides ---------------------------------------------------------------------------- */

static int passes(const struct filters *fs, canid_t id)
{
    for (size_t i = 0; i < fs->n; i++) {
        if (((id ^ fs->f[i].can_id) & fs->f[i].can_mask) == 0) {
            return 1;
        }
    }
    return 0;
}

/* "0x700/0x780": a standard id and its mask, as python-can's can_id/can_mask. Only standard data
 * frames pass (the mask includes CAN_EFF_FLAG and CAN_RTR_FLAG): the DBC has no extended id and no
 * remote frame, where the Python gateway would carry a remote frame too. */
static int parse_filter(const char *s, struct filters *fs)
{
    char *end;
    unsigned long id = strtoul(s, &end, 0);
    if (end == s || *end != '/' || fs->n == MAX_FILTERS) {
        return -1;
    }
    const char *m = end + 1;
    unsigned long mask = strtoul(m, &end, 0);
    if (end == m || *end != '\0' || id > CAN_SFF_MASK || mask > CAN_SFF_MASK) {
        return -1;
    }
    fs->f[fs->n].can_id = (canid_t)id;
    fs->f[fs->n].can_mask = (canid_t)mask | CAN_EFF_FLAG | CAN_RTR_FLAG;
    fs->n++;
    return 0;
}

static int open_group(const char *spec, int loop, struct sockaddr_in *dst)
{
    char host[64];
    const char *colon = strrchr(spec, ':');
    if (colon == NULL || (size_t)(colon - spec) >= sizeof host) {
        return -EINVAL;
    }
    memcpy(host, spec, (size_t)(colon - spec));
    host[colon - spec] = '\0';
    char *end;
    unsigned long port = strtoul(colon + 1, &end, 10);
    memset(dst, 0, sizeof *dst);
    dst->sin_family = AF_INET;
    dst->sin_port = htons((uint16_t)port);
    if (*end != '\0' || port == 0 || port > 65535 || inet_pton(AF_INET, host, &dst->sin_addr) != 1 ||
        !IN_MULTICAST(ntohl(dst->sin_addr.s_addr))) {
        return -EINVAL;
    }
    int s = socket(AF_INET, SOCK_DGRAM, 0);
    if (s < 0) {
        return -errno;
    }
    int one = 1;
    unsigned char ttl = 1, lp = loop ? 1 : 0;
    struct sockaddr_in any = {.sin_family = AF_INET, .sin_port = dst->sin_port, .sin_addr = {htonl(INADDR_ANY)}};
    struct ip_mreq mreq = {.imr_multiaddr = dst->sin_addr, .imr_interface = {htonl(INADDR_ANY)}};
    if (setsockopt(s, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof ttl) != 0 ||
        setsockopt(s, IPPROTO_IP, IP_MULTICAST_LOOP, &lp, sizeof lp) != 0 ||
        setsockopt(s, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) != 0 ||
        setsockopt(s, SOL_SOCKET, SO_REUSEPORT, &one, sizeof one) != 0 ||
        bind(s, (struct sockaddr *)&any, sizeof any) != 0 ||
        setsockopt(s, IPPROTO_IP, IP_ADD_MEMBERSHIP, &mreq, sizeof mreq) != 0) {
        int e = errno;
        close(s);
        return -e;
    }
    return s;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

/* up to BATCH CAN frames queued: to the group in one sendmmsg. How many were taken, or -errno when
 * the CAN side failed */
static int forward_up(int can_fd, int udp_fd, const struct sockaddr_in *dst, struct counts *c)
{
    static struct canfd_frame frames[BATCH];
    static struct iovec iov[BATCH], out_iov[BATCH];
    static struct mmsghdr msgs[BATCH], out[BATCH];
    static uint8_t packets[BATCH][PACKET_MAX];
    sc_mmsg_prepare(msgs, iov, frames, BATCH, NULL, 0);
    int n = recvmmsg(can_fd, msgs, BATCH, MSG_DONTWAIT, NULL);
    if (n <= 0) {
        return n == 0 || errno == EAGAIN || errno == EINTR ? 0 : -errno;
    }
    double t_s = now_s();
    unsigned m = 0;
    for (int i = 0; i < n; i++) {
        size_t len = pack_frame(&frames[i], msgs[i].msg_len == CANFD_MTU, t_s, packets[m], PACKET_MAX);
        if (len == 0) {
            c->up_lost++;
            continue;
        }
        out_iov[m].iov_base = packets[m];
        out_iov[m].iov_len = len;
        memset(&out[m].msg_hdr, 0, sizeof out[m].msg_hdr);
        out[m].msg_hdr.msg_name = (void *)dst;
        out[m].msg_hdr.msg_namelen = sizeof *dst;
        out[m].msg_hdr.msg_iov = &out_iov[m];
        out[m].msg_hdr.msg_iovlen = 1;
        m++;
    }
    unsigned sent = 0;
    while (sent < m) {
        int k = sendmmsg(udp_fd, out + sent, m - sent, 0);
        if (k <= 0) {
            if (k < 0 && errno == EINTR) {
                continue;
            }
            if (k < 0 && errno != ENOBUFS && errno != EAGAIN && errno != EWOULDBLOCK) {
                return -errno;             /* no route, the link gone: the gateway stops, saying why */
            }
            c->up_lost += m - sent;        /* the queue full: lost, as on a bus */
            break;
        }
        sent += (unsigned)k;
    }
    c->up += sent;
    return n;
}

/* up to BATCH packets of the group queued: to the CAN side when its id passes. How many were
 * taken, or -errno */
static int forward_down(int udp_fd, int can_fd, const struct filters *down, struct counts *c)
{
    static uint8_t packets[BATCH][PACKET_MAX * 4];
    static struct iovec iov[BATCH];
    static struct mmsghdr msgs[BATCH];
    for (int i = 0; i < BATCH; i++) {
        iov[i].iov_base = packets[i];
        iov[i].iov_len = sizeof packets[i];
        memset(&msgs[i].msg_hdr, 0, sizeof msgs[i].msg_hdr);
        msgs[i].msg_hdr.msg_iov = &iov[i];
        msgs[i].msg_hdr.msg_iovlen = 1;
    }
    int n = recvmmsg(udp_fd, msgs, BATCH, MSG_DONTWAIT, NULL);
    if (n <= 0) {
        return n == 0 || errno == EAGAIN || errno == EINTR ? 0 : -errno;
    }
    for (int i = 0; i < n; i++) {
        struct canfd_frame f;
        int mtu = (msgs[i].msg_hdr.msg_flags & MSG_TRUNC) ? -1 : unpack_frame(packets[i], msgs[i].msg_len, &f);
        if (mtu < 0) {
            c->down_bad++;
        } else if (!passes(down, f.can_id)) {
            c->down_filtered++;
        } else if (write(can_fd, &f, (size_t)mtu) == mtu) {
            c->down++;
        } else if (errno == ENOBUFS || errno == EAGAIN || errno == EWOULDBLOCK) {
            c->down_lost++;                /* the CAN side's queue full: lost, as on a bus */
        } else if (errno == EINVAL) {
            c->down_bad++;                 /* a CAN FD frame for an interface without FD: not its frame */
        } else {
            return -errno;                 /* the interface gone: the gateway stops, saying why */
        }
    }
    return n;
}

static int usage(const char *argv0, int rc)
{
    fprintf(rc ? stderr : stdout,
            "usage: %s --iface IFACE --group ADDR:PORT [--up ID/MASK]... [--down ID/MASK]... [--period-ms N]\n"
            "          [--loop]\n"
            "  frames of IFACE passing an --up filter to python-can's udp_multicast group ADDR:PORT\n"
            "  (IPv4), the group's frames passing a --down filter to IFACE; --loop: the group's\n"
            "  packets also reach this host's own sockets; --period-ms: what queued is moved every N ms\n"
            "  (default 20; 0: at every frame). Normally run by python -m host.drive.bridge.\n",
            argv0);
    return rc;
}

int main(int argc, char **argv)
{
    const char *iface = NULL, *group = NULL;
    static struct filters up, down;
    int loop = 0;
    long period_ms = 20;
    for (int i = 1; i < argc; i++) {
        int more = i + 1 < argc;
        if (strcmp(argv[i], "--iface") == 0 && more) {
            iface = argv[++i];
        } else if (strcmp(argv[i], "--group") == 0 && more) {
            group = argv[++i];
        } else if ((strcmp(argv[i], "--up") == 0 || strcmp(argv[i], "--down") == 0) && more) {
            struct filters *fs = argv[i][2] == 'u' ? &up : &down;
            if (parse_filter(argv[++i], fs) != 0) {
                fprintf(stderr, "can_udp_gateway: %s: a filter is ID/MASK of standard ids, e.g. 0x700/0x780 (at most %d)\n",
                        argv[i], MAX_FILTERS);
                return 1;
            }
        } else if (strcmp(argv[i], "--period-ms") == 0 && more) {
            char *end;
            period_ms = strtol(argv[++i], &end, 10);
            if (*end != '\0' || period_ms < 0 || period_ms > 1000) {
                fprintf(stderr, "can_udp_gateway: --period-ms is 0..1000 (0: woken by every frame)\n");
                return 1;
            }
        } else if (strcmp(argv[i], "--loop") == 0) {
            loop = 1;
        } else if (strcmp(argv[i], "--help") == 0 || strcmp(argv[i], "-h") == 0) {
            return usage(argv[0], 0);
        } else {
            return usage(argv[0], 1);
        }
    }
    if (iface == NULL || group == NULL || strlen(iface) >= IFNAMSIZ || up.n == 0) {
        return usage(argv[0], 1);
    }
    int can_fd = sc_open(iface, up.f, up.n, 1);
    if (can_fd < 0) {
        fprintf(stderr, "can_udp_gateway: cannot open %s: %s\n", iface, strerror(-can_fd));
        return 1;
    }
    struct sockaddr_in dst;
    int udp_fd = open_group(group, loop, &dst);
    if (udp_fd < 0) {
        fprintf(stderr, "can_udp_gateway: cannot join %s: %s (an IPv4 multicast ADDR:PORT, e.g. "
                        "239.77.0.1:47000, with a route for it)\n", group, strerror(-udp_fd));
        close(can_fd);
        return 1;
    }
    /* SIGINT and SIGTERM are let in only inside ppoll: one that came between the test of
     * stop_requested and a blocking wait (--period-ms 0, an idle bus) would otherwise be missed */
    sigset_t stops, waiting;
    sigemptyset(&stops);
    sigaddset(&stops, SIGINT);
    sigaddset(&stops, SIGTERM);
    if (stop_on_signals() != 0 || sigprocmask(SIG_BLOCK, &stops, &waiting) != 0) {
        perror("can_udp_gateway: signals");
        return 1;
    }
    sigdelset(&waiting, SIGINT);
    sigdelset(&waiting, SIGTERM);
    printf("bridge: socketcan:%s <-> udp_multicast:%s (native, %zu up and %zu down filters)\n", iface, group,
           up.n, down.n);
    fflush(stdout);

    struct counts c = {0};
    int rc = 0;
    struct pollfd fds[2] = {{can_fd, POLLIN, 0}, {udp_fd, POLLIN, 0}};
    const struct timespec nap = {period_ms / 1000, (long)(period_ms % 1000) * 1000000L};
    while (!stop_requested) {
        /* Woken by every frame, the gateway would run between a drive's TRACE and the next frame
         * of the lockstep chain, a context switch in the middle of every period that carries one
         * (measured inside UML: the rate fell more than with the Python gateway). It sleeps a
         * period instead and moves what queued meanwhile: a tool's view is late by at most
         * period_ms, a person's request too; the kernel's queue (SC_RCVBUF_BYTES) holds the frames. */
        if (period_ms > 0 && nanosleep(&nap, NULL) != 0 && errno != EINTR) {
            perror("can_udp_gateway: nanosleep");
            rc = 2;
            break;
        }
        const struct timespec now = {0, 0};
        int r = ppoll(fds, 2, period_ms > 0 ? &now : NULL, &waiting);
        if (r < 0) {
            if (errno == EINTR) {
                continue;
            }
            perror("can_udp_gateway: ppoll");
            rc = 2;
            break;
        }
        int e = 0;
        if (fds[0].revents & (POLLIN | POLLERR)) {
            while ((e = forward_up(can_fd, udp_fd, &dst, &c)) == BATCH) {
            }
        }
        if (e >= 0 && (fds[1].revents & (POLLIN | POLLERR))) {
            while ((e = forward_down(udp_fd, can_fd, &down, &c)) == BATCH) {
            }
        }
        if (e < 0 || (fds[0].revents | fds[1].revents) & (POLLHUP | POLLNVAL)) {
            fprintf(stderr, "can_udp_gateway: a side failed: %s\n", e ? strerror(-e) : "hung up");
            rc = 2;
            break;
        }
    }
    printf("bridge: forwarded {'up': %llu, 'down': %llu}, lost {'up': %llu, 'down': %llu}; "
           "not forwarded down: %llu by the filters, %llu not a frame\n",
           c.up, c.down, c.up_lost, c.down_lost, c.down_filtered, c.down_bad);
    fflush(stdout);
    close(udp_fd);
    close(can_fd);
    return rc;
}
