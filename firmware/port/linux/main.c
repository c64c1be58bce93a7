/* joint_fw - one joint driver as a Linux process on a SocketCAN bus (issue 4).
 *
 *   joint_fw --iface vcan0 --node N (--keys FILE | --no-auth) [--params FILE] [--paced]
 *            [--period-us 1000] [--grouped] [--io-iface vcan1] [--telemetry-us 100000] [--verbose]
 *
 * The node (state machine, parameter server, E2E, watchdog, control step, every frame sent) is
 * the portable node layer (firmware/include/jfw_node.h) around the core (jointfw.h); this file
 * is the command line, the clock and the two run loops, node_bus.c the socket, param_file.c the
 * parameter file. The file is the driver's parameter storage (CANopen style): booted at start and
 * on NMT RESET_NODE (parsed into a scratch block, taken only if the whole file parsed, else EMCY
 * 105 and the block held is kept), written atomically on PARAM STORE. Without --params the driver
 * boots the factory block (configured entirely over CAN) and STORE answers STORAGE_ERROR.
 *
 * Timing: lockstep (default) runs one jfw_step per SYNC, on the ENCODER and SETPOINT frames of the
 * same cycle, and answers with TORQUE: deterministic, as fast as the bus allows. --paced runs on
 * its own clock (clock_nanosleep, absolute deadlines) on the latest frames, as a drive does, and
 * counts the periods that started late. --grouped (layout 2): the CYCLE of the node's group, its
 * slot of that frame (lockstep: one step per CYCLE; paced: the newest inputs); TORQUE_SLIM back,
 * TELEMETRY_STEP in place of TELEMETRY.
 * --io-iface: the drive reads its encoder on its own board, here over the plant I/O link on that
 * interface (board_io.c, firmware/dbc/plant_io.dbc), and writes its torque there too; the control
 * bus then carries no count (no ENCODER frame, CYCLE's encoder slots unread).
 *
 * --keys: the drive authenticates its bus (issue 23, firmware/dbc/README.md "Authentication"; layout
 * 2 only) with the keys of the file (key_file.h), its first session above every earlier power-up's
 * (FILE.session, written at each start); --no-auth
 * runs without, and one of the two must be given: no drive runs unauthenticated by default.
 *
 * Errors are values inside; only main() decides the exit status: 0 after SIGINT/SIGTERM, 1 on a
 * bus error, 2 on a usage or parameter-file error (one line naming the problem).
 */
#define _GNU_SOURCE   /* clock_nanosleep, sigaction with -std=c11 */
#include <errno.h>
#include <inttypes.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "board_io.h"
#include "clock.h"
#include "jfw_node.h"
#include "key_file.h"
#include "node_bus.h"
#include "param_file.h"
#include "stop.h"


typedef struct {
    const char *iface;
    int node;
    const char *params_path;
    int paced;
    int64_t period_ns;
    int grouped;
    uint32_t telemetry_us;
    int verbose;
    const char *io_iface;   /* the plant I/O link of the board; NULL: the encoder over the bus */
    const char *keys_path;  /* --keys; NULL with no_auth */
    int no_auth;
} options_t;

typedef struct {
    int sock;
    bio_t io;                 /* the board over the plant I/O link (--io-iface) */
    const options_t *opt;
    jfw_node_t node;
    jfw_node_state_t state_seen;   /* for --verbose */
} fw_t;

static int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + (int64_t)ts.tv_nsec;
}

static int64_t now_us(void)
{
    return now_ns() / 1000;
}

static void note_state(fw_t *fw)
{
    jfw_node_state_t s = jfw_node_state(&fw->node);
    if (s != fw->state_seen) {
        if (fw->opt->verbose) {
            fprintf(stderr, "joint_fw[%d]: state %d -> %d\n", fw->opt->node, (int)fw->state_seen, (int)s);
        }
        fw->state_seen = s;
    }
}


/* The node's parameter storage (jfw_node_storage_t): PARAM STORE writes the held block into the
 * --params file, NMT RESET_NODE parses the file again over the factory block (without --params:
 * nothing stored, the factory block boots). */
static jfw_err_t store_block(void *ctx, const jfw_params_t *block, uint32_t *detail)
{
    const fw_t *fw = ctx;
    char err[512];
    if (fw->opt->params_path == NULL) {
        fprintf(stderr, "joint_fw[%d]: store: no --params file to store into\n", fw->opt->node);
        return JFW_E_PARAM_STORE;
    }
    int rc = pf_store_file(fw->opt->params_path, block, err, sizeof err);
    if (rc == 0) {
        return JFW_OK;
    }
    fprintf(stderr, "joint_fw[%d]: store: %s\n", fw->opt->node, err);
    /* detail: errno of the failed call, or 0x10000 + the field that would not load back */
    *detail = rc > 0 ? (uint32_t)rc : 0x10000u + (uint32_t)(-rc - 1);
    return JFW_E_PARAM_STORE;
}

static jfw_err_t load_block(void *ctx, jfw_params_t *block, uint32_t *detail)
{
    const fw_t *fw = ctx;
    char err[512];
    if (fw->opt->params_path == NULL) {
        return JFW_OK;                  /* *block is the factory block of this mode */
    }
    const jfw_params_t defaults = *block;
    int rc = pf_load_file(fw->opt->params_path, &defaults, block, err, sizeof err);
    if (rc == 0) {
        return JFW_OK;
    }
    fprintf(stderr, "joint_fw[%d]: reset: %s (parameters kept)\n", fw->opt->node, err);
    *detail = rc > 0 ? (uint32_t)rc : 0u;
    return JFW_E_PARAM_FILE;
}

static int drain(fw_t *fw, int64_t t_us)
{
    int d = nb_drain(fw->sock, &fw->node, t_us);
    note_state(fw);
    return d;
}

static int run_lockstep(fw_t *fw)
{
    /* One clock reading per pass, taken when the wait returns and used by everything in the pass
     * (SYNC time, SYNC watchdog, heartbeat, telemetry), and one blocking recvmmsg as the wait:
     * inside UML each system call of a driver (~5 us alone, more with the switches around it) is
     * the whole rig's time, and a pass was poll(), clock_gettime, recvmmsg and the send; now it is
     * the recvmmsg and the send, the clock being the TSC where it can (clock.h). The next wait's
     * timeout is computed from that reading, late by the pass's own few microseconds. */
    nb_waiter_t w = {.sock = fw->sock, .rcvtimeo_us = 0};
    int64_t t = fj_clock_us();
    while (!stop_requested) {
        int64_t wait_us = jfw_node_next_deadline_us(&fw->node) - t;
        int n = nb_wait_drain(&w, &fw->node, wait_us, fj_clock_us, &t);
        if (n < 0) {
            return n;
        }
        note_state(fw);
        /* after the frames: a SYNC that waited in the socket through a stall of this process
         * counts as arrived */
        jfw_node_process(&fw->node, t);
        nb_flush(fw->sock, &fw->node);
        note_state(fw);
    }
    return 0;
}

static int run_paced(fw_t *fw)
{
    struct timespec next;
    clock_gettime(CLOCK_MONOTONIC, &next);
    while (!stop_requested) {
        int64_t ns = (int64_t)next.tv_nsec + fw->opt->period_ns;
        next.tv_sec += (time_t)(ns / 1000000000LL);
        next.tv_nsec = (long)(ns % 1000000000LL);
        int sr = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
        if (sr == EINTR) {
            continue;
        }
        int64_t t_now = now_ns();
        int64_t late = t_now - ((int64_t)next.tv_sec * 1000000000LL + next.tv_nsec);
        if (late > 10 * fw->opt->period_ns) {
            /* far behind (the process was stopped): restart the clock instead of bursting */
            clock_gettime(CLOCK_MONOTONIC, &next);
        } else if (late >= fw->opt->period_ns) {
            /* the deadlines passed meanwhile are skipped, not caught up with a burst of steps:
             * this period runs one step on the newest inputs, the next deadline stays on the grid */
            int64_t skip = (late / fw->opt->period_ns) * fw->opt->period_ns;
            int64_t sn = (int64_t)next.tv_nsec + skip;
            next.tv_sec += (time_t)(sn / 1000000000LL);
            next.tv_nsec = (long)(sn % 1000000000LL);
        }
        int d = drain(fw, t_now / 1000);
        if (d < 0) {
            return d;
        }
        jfw_node_period(&fw->node, t_now / 1000, late / 1000);
        nb_flush(fw->sock, &fw->node);
        note_state(fw);
    }
    return 0;
}

/* the units for --help, from the one table (the core keeps no unit strings: flash) */
static const char *const PARAM_UNITS[JFW_N_PARAMS] = {
#define JFW_PARAM(name, unit, min_micro, max_micro, integer, default_micro, toml_key) unit,
#include "jfw_params.def"
#undef JFW_PARAM
};

static void usage(FILE *out)
{
    fprintf(out,
            "usage: joint_fw --iface IFACE --node N (--keys FILE | --no-auth) [--params FILE] [--paced]\n"
            "                [--period-us US] [--grouped] [--io-iface IFACE] [--telemetry-us US] [--verbose]\n"
            "  One joint driver on a SocketCAN bus (frames and protocol: firmware/dbc/flexjoint.dbc,\n"
            "  firmware/dbc/README.md).\n"
            "  --iface IFACE    CAN interface (e.g. vcan0)\n"
            "  --node N         node id %d..%d: CAN id = base + N\n"
            "  --keys FILE      authenticate the bus (layout 2: --grouped) with this drive's keys:\n"
            "                   'drive_key = HEX' and 'cycle_key = HEX', 32 hex digits each, the file\n"
            "                   readable by its owner only (firmware/dbc/README.md \"Authentication\")\n"
            "  --no-auth        run without authentication: any node on the bus can command the joint.\n"
            "                   One of --keys and --no-auth is required\n"
            "  --params FILE    the driver's parameter storage: booted at start and on NMT RESET_NODE,\n"
            "                   written (atomically, every field) on PARAM STORE. Without it the driver\n"
            "                   boots out of the box: the factory block (defaults, control parameters 0),\n"
            "                   configured entirely over CAN; STORE then answers STORAGE_ERROR.\n"
            "  --paced          run on the own clock (clock_nanosleep) instead of one step per SYNC\n"
            "  --period-us US   control period in paced mode (default 1000; must equal ts_s)\n"
            "  --grouped        layout 2 of the cyclic wire: the CYCLE frame of the node's\n"
            "                   group of 3, its slot; TORQUE_SLIM and TELEMETRY_STEP (firmware/dbc/README.md)\n"
            "  --io-iface IFACE the drive's own encoder and power stage: read each cycle's count from and\n"
            "                   write the torque to the plant I/O link on IFACE (firmware/dbc/plant_io.dbc);\n"
            "                   the control bus then carries no count (default: the counts in ENCODER\n"
            "                   frames or in the CYCLE's encoder slots)\n"
            "  --telemetry-us US  TELEMETRY (layout 2: TELEMETRY_STEP) period of the own clock\n"
            "                   (default 100000: 10 Hz)\n"
            "  --verbose        state changes on stderr\n"
            "  Parameter file: one 'name value' per line ('=' allowed between), '#' comments, decimal\n"
            "  values with at most 6 decimals, each name at most once, each value within its range.\n"
            "  Index, name, unit, and whether the file must give it (else: the default):\n",
            JFW_NODE_ID_MIN, JFW_NODE_ID_MAX);
    for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
        int64_t d = 0;
        bool has = jfw_param_default(i, &d);
        uint64_t a = d < 0 ? (uint64_t)0 - (uint64_t)d : (uint64_t)d;
        if (has) {
            fprintf(out, "    %2d %-28s [%s] optional, default %s%" PRIu64 ".%06" PRIu64 "\n", (int)i,
                    jfw_param_name(i), PARAM_UNITS[i], d < 0 ? "-" : "", a / 1000000u, a % 1000000u);
        } else {
            fprintf(out, "    %2d %-28s [%s] required\n", (int)i, jfw_param_name(i), PARAM_UNITS[i]);
        }
    }
    fprintf(out, "  Exits 0 on SIGINT/SIGTERM, 1 on a bus error, 2 on a usage or parameter-file error\n"
                 "  (a missing or bad --params file at start: one line naming the problem).\n");
}

static int parse_int(const char *s, long lo, long hi, long *out)
{
    char *end = NULL;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (errno != 0 || end == s || *end != '\0' || v < lo || v > hi) {
        return -1;
    }
    *out = v;
    return 0;
}

/* 0 ok, 1 help printed, 2 usage error printed. */
static int parse_args(int argc, char **argv, options_t *o)
{
    memset(o, 0, sizeof *o);
    o->period_ns = 1000000;
    o->node = -1;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        long x;
        if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
            usage(stdout);
            return 1;
        } else if (strcmp(a, "--iface") == 0 && v != NULL) {
            o->iface = v;
            i++;
        } else if (strcmp(a, "--node") == 0 && v != NULL) {
            if (parse_int(v, JFW_NODE_ID_MIN, JFW_NODE_ID_MAX, &x) != 0) {
                fprintf(stderr, "joint_fw: --node must be an integer in %d..%d, got %s\n", JFW_NODE_ID_MIN,
                        JFW_NODE_ID_MAX, v);
                return 2;
            }
            o->node = (int)x;
            i++;
        } else if (strcmp(a, "--params") == 0 && v != NULL) {
            o->params_path = v;
            i++;
        } else if (strcmp(a, "--period-us") == 0 && v != NULL) {
            if (parse_int(v, 100, 1000000, &x) != 0) {
                fprintf(stderr, "joint_fw: --period-us must be an integer in 100..1000000, got %s\n", v);
                return 2;
            }
            o->period_ns = (int64_t)x * 1000;
            i++;
        } else if (strcmp(a, "--paced") == 0) {
            o->paced = 1;
        } else if (strcmp(a, "--grouped") == 0) {
            o->grouped = 1;
        } else if (strcmp(a, "--telemetry-us") == 0 && v != NULL) {
            if (parse_int(v, 1000, 10000000, &x) != 0) {
                fprintf(stderr, "joint_fw: --telemetry-us must be an integer in 1000..10000000, got %s\n", v);
                return 2;
            }
            o->telemetry_us = (uint32_t)x;
            i++;
        } else if (strcmp(a, "--io-iface") == 0 && v != NULL) {
            o->io_iface = v;
            i++;
        } else if (strcmp(a, "--verbose") == 0) {
            o->verbose = 1;
        } else if (strcmp(a, "--keys") == 0 && v != NULL) {
            o->keys_path = v;
            i++;
        } else if (strcmp(a, "--no-auth") == 0) {
            o->no_auth = 1;
        } else {
            fprintf(stderr, "joint_fw: unknown or incomplete argument %s (see --help)\n", a);
            return 2;
        }
    }
    if (o->iface == NULL || o->node < 0) {
        fprintf(stderr, "joint_fw: --iface and --node are required (see --help)\n");
        return 2;
    }
    if ((o->keys_path != NULL) == (o->no_auth != 0)) {
        fprintf(stderr, "joint_fw: give one of --keys FILE (an authenticated bus) and --no-auth (see --help)\n");
        return 2;
    }
    if (o->keys_path != NULL && !o->grouped) {
        fprintf(stderr, "joint_fw: --keys needs --grouped: layout 1's frames carry no MAC\n");
        return 2;
    }
    return 0;
}

int main(int argc, char **argv)
{
    options_t opt;
    int pa = parse_args(argc, argv, &opt);
    if (pa != 0) {
        return pa == 1 ? 0 : 2;
    }
    static fw_t fw;
    memset(&fw, 0, sizeof fw);
    fw.opt = &opt;
    const jfw_node_storage_t storage = {.store = store_block, .load = load_block, .ctx = &fw};
    if (opt.io_iface != NULL) {
        int e = bio_open(&fw.io, opt.io_iface, opt.node, opt.paced != 0);
        if (e < 0) {
            fprintf(stderr, "joint_fw: cannot open the plant I/O link %s: %s\n", opt.io_iface, strerror(-e));
            return 1;
        }
    }
    const jfw_board_t board = bio_board(&fw.io);
    static jfw_node_keys_t keys;
    uint32_t session_seed = 0;
    if (opt.keys_path != NULL) {
        char kerr[512];
        if (kf_load_file(opt.keys_path, &keys, kerr, sizeof kerr) != 0) {
            fprintf(stderr, "joint_fw: %s\n", kerr);
            return 2;
        }
        /* the first session: above every one an earlier power-up used (key_file.h); each later
         * boot, RESET_NODE, takes the next one */
        if (kf_next_session(opt.keys_path, &session_seed, kerr, sizeof kerr) != 0) {
            fprintf(stderr, "joint_fw: %s\n", kerr);
            return 2;
        }
    }
    const jfw_node_config_t cfg = {.node_id = (uint8_t)opt.node, .paced = opt.paced ? 1u : 0u,
                                   .period_us = (uint32_t)(opt.period_ns / 1000), .clock_ns = now_ns,
                                   .grouped = opt.grouped ? 1u : 0u, .telemetry_period_us = opt.telemetry_us,
                                   .storage = &storage, .board = opt.io_iface != NULL ? &board : NULL,
                                   .keys = opt.keys_path != NULL ? &keys : NULL, .session_seed = session_seed};
    if (jfw_node_init(&fw.node, &cfg) != JFW_OK) {
        fprintf(stderr, "joint_fw: bad node configuration\n");
        return 2;
    }
    jfw_params_t scratch;
    jfw_params_t defaults;
    char err[512];
    jfw_node_params_defaults(&cfg, &defaults);   /* the factory block of this mode (paced: wd 50) */
    if (opt.params_path == NULL) {
        scratch = defaults;   /* out of the box: configured over CAN */
    } else if (pf_load_file(opt.params_path, &defaults, &scratch, err, sizeof err) != 0) {
        fprintf(stderr, "joint_fw: %s\n", err);
        return 2;
    }
    if (stop_on_signals() != 0) {
        perror("joint_fw: sigaction");
        return 1;
    }

    if (!opt.paced) {
        fj_clock_init();   /* the lockstep loop's clock (clock.h): 20 ms of calibration where it is the TSC */
    }
    fw.sock = nb_open(opt.iface, &cfg);
    if (fw.sock < 0) {
        fprintf(stderr, "joint_fw: cannot open %s: %s\n", opt.iface, strerror(-fw.sock));
        return 1;
    }
    (void)jfw_node_boot(&fw.node, &scratch, JFW_OK, 0, now_us());
    nb_flush(fw.sock, &fw.node);
    note_state(&fw);
    int rc = opt.paced ? run_paced(&fw) : run_lockstep(&fw);
    jfw_node_state_t s = jfw_node_state(&fw.node);
    if (s == JFW_NODE_OPERATIONAL || s == JFW_NODE_FAULT) {
        jfw_node_send_telemetry(&fw.node, now_us());   /* the final counters into the log */
        nb_flush(fw.sock, &fw.node);
    }
    close(fw.sock);
    if (opt.io_iface != NULL) {
        fprintf(stderr, "joint_fw[%d]: I/O link: %" PRIu32 " steps without a count, %" PRIu32 " bad frames, %" PRIu32
                " torques not sent\n", opt.node, fw.io.lost, fw.io.rx_bad, fw.io.tx_failed);
        close(fw.io.sock);
    }
    /* one line for the rig's log: what was discarded, and what could not be sent */
    jfw_node_counters_t c;
    jfw_node_counters(&fw.node, &c);
    fprintf(stderr, "joint_fw[%d]: exit: state %d error %d e2e_errors %u rx_rejects %u tx_dropped %" PRIu32
            " deadline_misses %u auth_fails %u\n", opt.node, (int)s, (int)jfw_node_error_code(&fw.node),
            (unsigned)c.e2e_errors, (unsigned)c.rx_rejects, c.tx_dropped, (unsigned)c.deadline_misses,
            (unsigned)c.auth_fails);
    if (rc < 0) {
        fprintf(stderr, "joint_fw: bus error: %s\n", strerror(-rc));
        return 1;
    }
    return 0;
}
