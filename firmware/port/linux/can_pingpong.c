/* can_pingpong - raw SocketCAN round-trip benchmark: the bus's own speed limit, measured beside
 * the HIL so that a slow HIL can be told apart from a slow bus.
 *
 *   can_pingpong --mode echo --iface vcan0 [--fd]               answer every ping until SIGINT/SIGTERM
 *   can_pingpong --mode ping --iface vcan0 [--fd] [--duration-s 2] [--json]
 *
 * The ping carries a sequence number; a round trip counts only when the echo of that very number
 * comes back, so a lost or stale frame cannot inflate the rate. Both ends set CAN_RAW_FILTER to
 * the one id they read, so the kernel drops everything else (also their own loopback echo).
 */
#define _POSIX_C_SOURCE 200809L
#include "socketcan.h"
#include "stop.h"
#include <errno.h>
#include <inttypes.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

/* Function code 15 (id bits 10..7 = 0xF): no flexjoint message uses it (firmware/dbc). */
#define PING_ID 0x7E0u
#define PONG_ID 0x7E8u


typedef struct {
    const char *iface;
    int echo;            /* 1 echo, 0 ping */
    int fd_frames;       /* CAN FD 16-byte frames instead of classic 8-byte */
    double duration_s;
    int json;
} options_t;

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* Returns the socket or -errno. */
static int open_can(const char *iface, canid_t rx_id, int fd_frames)
{
    const struct can_filter filt = {.can_id = rx_id, .can_mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG};
    return sc_open(iface, &filt, 1, fd_frames);
}

static size_t frame_size(int fd_frames)
{
    return fd_frames ? sizeof(struct canfd_frame) : sizeof(struct can_frame);
}

/* 0 on success, -errno on failure, 1 when stopped by a signal. */
static int run_echo(int s, int fd_frames)
{
    struct canfd_frame f;
    while (!stop_requested) {
        ssize_t n = read(s, &f, sizeof f);
        if (n < 0) {
            if (errno == EINTR) {
                continue;
            }
            return -errno;
        }
        if ((size_t)n != frame_size(fd_frames) && (size_t)n != sizeof(struct can_frame)) {
            continue;
        }
        f.can_id = PONG_ID;
        if (write(s, &f, (size_t)n) != n) {
            if (errno == EINTR) {
                continue;
            }
            return -errno;
        }
    }
    return 1;
}

typedef struct {
    uint64_t round_trips;
    uint64_t stale;        /* echoes of an older sequence number, skipped */
    double elapsed_s;
    double max_rtt_us;
} ping_result_t;

static int run_ping(int s, const options_t *o, ping_result_t *r)
{
    struct canfd_frame f;
    memset(&f, 0, sizeof f);
    memset(r, 0, sizeof *r);
    size_t sz = frame_size(o->fd_frames);
    uint8_t len = o->fd_frames ? 16u : 8u;
    double t0 = now_s();
    double t_end = t0 + o->duration_s;
    uint32_t seq = 0;
    while (!stop_requested) {
        double t_send = now_s();
        if (t_send >= t_end) {
            break;
        }
        seq++;
        f.can_id = PING_ID;
        f.len = len;
        f.flags = o->fd_frames ? CANFD_BRS : 0u;
        memcpy(f.data, &seq, sizeof seq);
        if (write(s, &f, sz) != (ssize_t)sz) {
            if (errno == EINTR) {
                continue;
            }
            return -errno;
        }
        for (;;) {
            struct pollfd p = {.fd = s, .events = POLLIN, .revents = 0};
            int pr = poll(&p, 1, 1000);
            if (pr < 0) {
                if (errno == EINTR && !stop_requested) {
                    continue;
                }
                return stop_requested ? 1 : -errno;
            }
            if (pr == 0) {
                return -ETIMEDOUT;   /* no echo within 1 s: is the echo running? */
            }
            struct canfd_frame g;
            ssize_t n = read(s, &g, sizeof g);
            if (n < 0) {
                if (errno == EINTR) {
                    continue;
                }
                return -errno;
            }
            uint32_t got;
            memcpy(&got, g.data, sizeof got);
            if (got == seq) {
                double rtt_us = 1e6 * (now_s() - t_send);
                if (rtt_us > r->max_rtt_us) {
                    r->max_rtt_us = rtt_us;
                }
                r->round_trips++;
                break;
            }
            r->stale++;
        }
    }
    r->elapsed_s = now_s() - t0;
    return 0;
}

static void usage(FILE *out)
{
    fprintf(out,
            "usage: can_pingpong --mode echo|ping [--iface vcan0] [--fd] [--duration-s S] [--json]\n"
            "  echo: answer every ping (id 0x%03X) with a pong (id 0x%03X) until SIGINT/SIGTERM\n"
            "  ping: send pings for S seconds (default 2), each after the previous pong, and print\n"
            "        the round trips per second (--json: one JSON object)\n"
            "  --fd: CAN FD frames of 16 bytes with bit-rate switch instead of classic 8-byte frames\n",
            PING_ID, PONG_ID);
}

/* 0 ok, 2 usage error (message printed), 1 --help. */
static int parse_args(int argc, char **argv, options_t *o)
{
    o->iface = "vcan0";
    o->echo = -1;
    o->fd_frames = 0;
    o->duration_s = 2.0;
    o->json = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        int has_val = i + 1 < argc;
        if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
            usage(stdout);
            return 1;
        } else if (strcmp(a, "--mode") == 0 && has_val) {
            const char *m = argv[++i];
            if (strcmp(m, "echo") == 0) {
                o->echo = 1;
            } else if (strcmp(m, "ping") == 0) {
                o->echo = 0;
            } else {
                fprintf(stderr, "can_pingpong: --mode must be echo or ping, not %s\n", m);
                return 2;
            }
        } else if (strcmp(a, "--iface") == 0 && has_val) {
            o->iface = argv[++i];
        } else if (strcmp(a, "--duration-s") == 0 && has_val) {
            char *end = NULL;
            o->duration_s = strtod(argv[++i], &end);
            if (end == NULL || *end != '\0' || !(o->duration_s > 0.0 && o->duration_s <= 3600.0)) {
                fprintf(stderr, "can_pingpong: --duration-s must be in (0, 3600]\n");
                return 2;
            }
        } else if (strcmp(a, "--fd") == 0) {
            o->fd_frames = 1;
        } else if (strcmp(a, "--json") == 0) {
            o->json = 1;
        } else {
            fprintf(stderr, "can_pingpong: unknown or incomplete argument %s\n", a);
            usage(stderr);
            return 2;
        }
    }
    if (o->echo < 0) {
        fprintf(stderr, "can_pingpong: --mode echo|ping is required\n");
        return 2;
    }
    return 0;
}

int main(int argc, char **argv)
{
    options_t o;
    int pa = parse_args(argc, argv, &o);
    if (pa != 0) {
        return pa == 1 ? 0 : 2;
    }
    if (stop_on_signals() != 0) {
        perror("can_pingpong: sigaction");
        return 1;
    }

    int s = open_can(o.iface, o.echo ? PING_ID : PONG_ID, o.fd_frames);
    if (s < 0) {
        fprintf(stderr, "can_pingpong: cannot open %s: %s\n", o.iface, strerror(-s));
        return 1;
    }
    int rc;
    if (o.echo) {
        rc = run_echo(s, o.fd_frames);
        close(s);
        if (rc < 0) {
            fprintf(stderr, "can_pingpong: echo: %s\n", strerror(-rc));
            return 1;
        }
        return 0;
    }
    ping_result_t r;
    rc = run_ping(s, &o, &r);
    close(s);
    if (rc < 0) {
        fprintf(stderr, "can_pingpong: ping: %s\n", strerror(-rc));
        return 1;
    }
    double rate = r.elapsed_s > 0.0 ? (double)r.round_trips / r.elapsed_s : 0.0;
    if (o.json) {
        printf("{\"round_trips\": %" PRIu64 ", \"elapsed_s\": %.6f, \"round_trips_per_s\": %.1f, "
               "\"max_rtt_us\": %.1f, \"stale\": %" PRIu64 ", \"fd\": %s}\n",
               r.round_trips, r.elapsed_s, rate, r.max_rtt_us, r.stale, o.fd_frames ? "true" : "false");
    } else {
        printf("round trips: %" PRIu64 " in %.3f s: %.0f per s (%.1f us each, max %.1f us), %s frames\n",
               r.round_trips, r.elapsed_s, rate, rate > 0.0 ? 1e6 / rate : 0.0, r.max_rtt_us,
               o.fd_frames ? "CAN FD 16-byte" : "classic 8-byte");
    }
    return rc == 1 ? 130 : 0;
}
