/* joint_fw - one joint driver as a Linux process on a SocketCAN bus (issue 4).
 *
 *   joint_fw --iface vcan0 --node N --params FILE [--paced] [--period-us 1000] [--verbose]
 *
 * The control law is the portable core's (jfw_step, firmware/include/jointfw.h); this file is the
 * bus, the clock and the state machine around it. Frames are packed and unpacked by the code
 * cantools generates from firmware/dbc/flexjoint.dbc (fj_can.h), never by hand.
 *
 * State machine (reported in HEARTBEAT every 100 ms and on every change):
 *   BOOT -> PRE_OPERATIONAL   by itself once the parameter file is loaded
 *   PRE_OPERATIONAL -> OPERATIONAL   on NMT START, if jfw_configure accepts the parameters
 *                                    (else EMCY with the error and the field index, stay)
 *   OPERATIONAL -> PRE_OPERATIONAL   on NMT STOP / ENTER_PRE_OPERATIONAL (no torque frames)
 *   any -> FAULT                     when jfw_step reports a fault: TORQUE carries 0, EMCY sent
 *   FAULT -> PRE_OPERATIONAL         on NMT RESET_FAULT (jfw_clear_fault)
 *   any -> BOOT -> PRE_OPERATIONAL   on NMT RESET_NODE (parameters reloaded from the file)
 * Parameters are written over the bus (PARAM_REQUEST) in PRE_OPERATIONAL only, each write checked
 * as the block it produces (jfw_params_load): a write that would overflow a format is refused.
 *
 * Input protection (issue 5): every cyclic stream (SYNC; ENCODER and SETPOINT of this node) goes
 * through the core's E2E receiver (jfw_e2e_check: CRC-8 + rolling counter): a repeated, stale,
 * out-of-sequence or corrupted frame is discarded and counted (TELEMETRY e2e_error_count), a
 * single lost frame is bridged (the last inputs are used), more than the budget latches 320/321.
 * A frame with a wrong DLC, an unknown id, or content outside the limits (a setpoint outside the
 * position/velocity window or the DBC's torque range, an encoder count outside the angle format)
 * is discarded and counted (rx_reject_count, EMCY 203/204 at the first of a run of such frames).
 * The watchdog (jfw_wd_*) is armed on NMT START and fed with every valid ENCODER/SETPOINT: in
 * paced mode it is ticked once per period of the own clock (from the first complete set of inputs
 * on: before that no torque is commanded at all); in lockstep once per SYNC, where a SYNC whose
 * cycle has no fresh ENCODER/SETPOINT is a missed period for that stream. The SYNC stream itself
 * can only be supervised in wall time (lockstep steps only on SYNC): wd_sync_timeout_periods x Ts
 * without a valid SYNC latches 310. Every fault: torque 0 in TORQUE from then on, EMCY with the
 * code, heartbeat state FAULT, latched until NMT RESET_FAULT.
 *
 * Timing: lockstep (default) runs one jfw_step per SYNC, on the ENCODER and SETPOINT frames of the
 * same cycle, and answers with TORQUE: deterministic, as fast as the bus allows. --paced runs on
 * its own clock (clock_nanosleep, absolute deadlines) on the latest frames, as a drive does, and
 * counts the periods that started late.
 *
 * Sends never block: MSG_DONTWAIT, a frame the socket cannot take is dropped and counted (tx_dropped,
 * printed at exit), never retried, so the control loop neither spins nor stalls on the bus.
 *
 * Errors are values inside; only main() decides the exit status: 0 after SIGINT/SIGTERM, 1 on a
 * bus error, 2 on a usage or parameter-file error (one line naming the problem).
 */
#define _GNU_SOURCE   /* recvmmsg */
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

#include "fj_can.h"
#include "socketcan.h"
#include "jfw_e2e.h"
#include "jointfw.h"

#define NODE_MIN 1
#define NODE_MAX 127
#define HEARTBEAT_PERIOD_NS 100000000LL   /* 10 Hz */
#define TELEMETRY_PERIOD_NS 100000000LL   /* 10 Hz */

/* NMT commands and driver states as the DBC names them (VAL_ tables). */
enum { NMT_START = 1, NMT_STOP = 2, NMT_PRE_OP = 128, NMT_RESET_NODE = 129, NMT_RESET_FAULT = 130 };
typedef enum { FW_BOOT = 0, FW_PRE_OP = 1, FW_OPERATIONAL = 2, FW_FAULT = 3 } fw_state_t;
enum { PARAM_READ = 1, PARAM_WRITE = 2 };
enum { PST_OK = 0, PST_UNKNOWN_INDEX = 1, PST_OUT_OF_RANGE = 2, PST_READ_ONLY = 3, PST_WRONG_STATE = 4 };

/* The DBC's allowed range of SETPOINT.tau_ff_nm (+-400 Nm, Q16): the raw int32 reaches +-32768 Nm. */
#define TAU_FF_MAX_Q16 (400 * 65536)

static volatile sig_atomic_t g_stop = 0;

static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
}

typedef struct {
    const char *iface;
    int node;
    const char *params_path;
    int paced;
    int64_t period_ns;
    int verbose;
} options_t;

typedef struct {
    int sock;
    int node;
    const options_t *opt;
    fw_state_t state;
    int32_t error_code;
    jfw_params_t params;
    jfw_joint_t joint;
    /* E2E receivers, per jfw_stream_t (SYNC, ENCODER, SETPOINT) */
    jfw_e2e_rx_t rx[JFW_N_STREAMS];
    int64_t last_sync_ns;        /* lockstep: wall time of the last valid SYNC (SYNC watchdog) */
    int64_t t_ns;                /* the loop's clock reading of this pass (see run_lockstep)   */
    int64_t sync_timeout_ns;     /* wd_sync_timeout_periods x Ts                              */
    int wd_ticking;              /* paced: the watchdog runs from the first complete inputs on */
    int enc_rejecting, sp_rejecting;  /* inside a run of out-of-range frames (one EMCY per run) */
    /* latest cyclic inputs */
    int have_enc, have_sp;
    uint16_t enc_k, sp_k;
    jfw_inputs_t in;
    uint32_t k_last;
    /* transmit state */
    uint8_t ctr_torque, ctr_telem;
    uint8_t emcy_count;
    /* diagnostics (TELEMETRY), saturating */
    uint16_t deadline_misses, e2e_errors, rx_rejects, step_time_max_us;
    uint32_t tx_dropped;
    int32_t omega_q22;
    int64_t next_hb_ns, next_telem_ns;
} fw_t;

static int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + (int64_t)ts.tv_nsec;
}

static void sat_inc(uint16_t *c)
{
    if (*c < UINT16_MAX) {
        (*c)++;
    }
}

static void sat_add(uint16_t *c, uint32_t n)
{
    *c = (uint16_t)((uint32_t)*c + n > UINT16_MAX ? UINT16_MAX : (uint32_t)*c + n);
}

/* Q16 -> Q13 and Q28 -> Q20 for the TORQUE frame: round to nearest, ties up, as everywhere in the
 * core (FIXED_POINT.md); floor((v + 2^(s-1)) / 2^s) without shifting a negative value. */
static int32_t rshift_round(int32_t v, unsigned s)
{
    int64_t d = (int64_t)1 << s;
    int64_t q = (int64_t)v + d / 2;
    return (int32_t)(q >= 0 ? q / d : -((-q + d - 1) / d));
}

static int32_t clamp_i32(int32_t v, int32_t lo, int32_t hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* --- parameter file --------------------------------------------------------------------------
 * One "name value" per line (an '=' between them is allowed), names as jfw_param_name() gives
 * them, values decimal with at most 6 fractional digits ("300", "-2.0", "0.001"); '#' starts a
 * comment. Every field without a default in the core (jfw_param_default) must be given, none
 * twice. Parsed without float: value * 10^6 exactly. */

static int parse_micro(const char *s, int64_t *out)
{
    int neg = 0;
    if (*s == '-' || *s == '+') {
        neg = *s == '-';
        s++;
    }
    if (*s < '0' || *s > '9') {
        return -1;
    }
    int64_t ip = 0;
    while (*s >= '0' && *s <= '9') {
        if (ip > (INT64_MAX / 1000000 - 9) / 10) {
            return -1;
        }
        ip = ip * 10 + (*s - '0');
        s++;
    }
    int64_t frac = 0;
    int digits = 0;
    if (*s == '.') {
        s++;
        while (*s >= '0' && *s <= '9') {
            if (digits < 6) {
                frac = frac * 10 + (*s - '0');
                digits++;
            } else if (*s != '0') {
                return -2;   /* finer than 1e-6: not representable in micro-units */
            }
            s++;
        }
    }
    if (*s != '\0') {
        return -1;
    }
    for (; digits < 6; digits++) {
        frac *= 10;
    }
    int64_t v = ip * 1000000 + frac;
    *out = neg ? -v : v;
    return 0;
}

/* 0 ok; otherwise a one-line message in err. */
static int load_params_file(const char *path, jfw_params_t *p, char *err, size_t errlen)
{
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        snprintf(err, errlen, "cannot open %s: %s", path, strerror(errno));
        return -1;
    }
    int seen[JFW_N_PARAMS];
    memset(seen, 0, sizeof seen);
    jfw_params_defaults(p);   /* limits and watchdog timeouts have defaults; the rest must be given */
    char line[512];
    int lineno = 0;
    int rc = 0;
    while (rc == 0 && fgets(line, sizeof line, f) != NULL) {
        lineno++;
        char *hash = strchr(line, '#');
        if (hash != NULL) {
            *hash = '\0';
        }
        for (char *c = line; *c != '\0'; c++) {
            if (*c == '=' || *c == '\t' || *c == '\r' || *c == '\n') {
                *c = ' ';
            }
        }
        char name[128], value[128], extra[8];
        int n = sscanf(line, "%127s %127s %7s", name, value, extra);
        if (n <= 0) {
            continue;
        }
        if (n != 2) {
            snprintf(err, errlen, "%s:%d: expected 'name value'", path, lineno);
            rc = -1;
            break;
        }
        int32_t idx = -1;
        for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
            const char *nm = jfw_param_name(i);
            if (nm != NULL && strcmp(nm, name) == 0) {
                idx = i;
                break;
            }
        }
        if (idx < 0) {
            snprintf(err, errlen, "%s:%d: unknown parameter %s", path, lineno, name);
            rc = -1;
            break;
        }
        int64_t v;
        int pr = parse_micro(value, &v);
        if (pr != 0) {
            snprintf(err, errlen, "%s:%d: %s = %s: %s", path, lineno, name, value,
                     pr == -2 ? "more than 6 decimals" : "not a decimal number");
            rc = -1;
            break;
        }
        int64_t lo, hi;
        if (jfw_param_range(idx, &lo, &hi) == JFW_OK && (v < lo || v > hi)) {
            snprintf(err, errlen, "%s:%d: %s = %s outside [%" PRId64 ".%06" PRId64 ", %" PRId64
                     ".%06" PRId64 "] (micro-units %" PRId64 "..%" PRId64 ")", path, lineno, name, value,
                     lo / 1000000, (lo < 0 ? -lo : lo) % 1000000, hi / 1000000, (hi < 0 ? -hi : hi) % 1000000,
                     lo, hi);
            rc = -1;
            break;
        }
        if (seen[idx]) {
            snprintf(err, errlen, "%s:%d: %s given twice", path, lineno, name);
            rc = -1;
            break;
        }
        seen[idx] = 1;
        (void)jfw_param_set(p, idx, v);
    }
    fclose(f);
    if (rc != 0) {
        return rc;
    }
    for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
        int64_t dflt;
        if (!seen[i] && !jfw_param_default(i, &dflt)) {
            snprintf(err, errlen, "%s: parameter %s missing", path, jfw_param_name(i));
            return -1;
        }
    }
    return 0;
}

/* --- bus --------------------------------------------------------------------------------------- */

/* Returns the socket or -errno. The kernel filters let only this node's frames and the broadcasts
 * through, so a busy bus costs this process nothing. */
static int open_bus(const char *iface, int node)
{
    const canid_t mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG;
    const canid_t n = (canid_t)node;
    const struct can_filter filt[] = {
        {.can_id = FJ_CAN_NMT_FRAME_ID, .can_mask = mask},
        {.can_id = FJ_CAN_SYNC_FRAME_ID, .can_mask = mask},
        {.can_id = FJ_CAN_ENCODER_FRAME_ID + n, .can_mask = mask},
        {.can_id = FJ_CAN_SETPOINT_FRAME_ID + n, .can_mask = mask},
        {.can_id = FJ_CAN_PARAM_REQUEST_FRAME_ID + n, .can_mask = mask},
    };
    return sc_open(iface, filt, sizeof filt / sizeof filt[0], 1);
}

/* Never blocks: a full socket buffer drops the frame and counts it (the control loop must not
 * stall on the bus). */
static void send_frame(fw_t *fw, uint32_t can_id, const uint8_t *data, int len, int fd_frame)
{
    struct canfd_frame f;
    memset(&f, 0, sizeof f);
    f.can_id = can_id;
    f.len = (uint8_t)len;
    f.flags = fd_frame ? CANFD_BRS : 0u;
    memcpy(f.data, data, (size_t)len);
    size_t sz = fd_frame ? sizeof(struct canfd_frame) : sizeof(struct can_frame);
    ssize_t w = send(fw->sock, &f, sz, MSG_DONTWAIT);
    if (w != (ssize_t)sz && fw->tx_dropped < UINT32_MAX) {
        fw->tx_dropped++;   /* ENOBUFS/EAGAIN: dropped, the next period sends fresh data */
    }
}

static void send_heartbeat(fw_t *fw)
{
    struct fj_can_heartbeat_t m = {.hb_state = (uint8_t)fw->state,
                                   .hb_error_code = (uint16_t)fw->error_code,
                                   .hb_cycle_index = fw->k_last};
    uint8_t b[8];
    int n = fj_can_heartbeat_pack(b, &m, sizeof b);
    if (n > 0) {
        send_frame(fw, FJ_CAN_HEARTBEAT_FRAME_ID + (uint32_t)fw->node, b, n, 0);
    }
    fw->next_hb_ns = now_ns() + HEARTBEAT_PERIOD_NS;
}

static void send_telemetry(fw_t *fw);

static void set_state(fw_t *fw, fw_state_t s)
{
    if (fw->state != s) {
        if (fw->opt->verbose) {
            fprintf(stderr, "joint_fw[%d]: state %d -> %d\n", fw->node, (int)fw->state, (int)s);
        }
        fw->state = s;
        send_heartbeat(fw);
        send_telemetry(fw);   /* the counters at every transition are in the log */
    }
}

static void send_emcy(fw_t *fw, int32_t code, uint32_t detail)
{
    fw->emcy_count++;
    struct fj_can_emcy_t m = {.emcy_error_code = (uint16_t)code, .emcy_state = (uint8_t)fw->state,
                              .emcy_detail = detail, .emcy_count = fw->emcy_count};
    uint8_t b[8];
    int n = fj_can_emcy_pack(b, &m, sizeof b);
    if (n > 0) {
        send_frame(fw, FJ_CAN_EMCY_FRAME_ID + (uint32_t)fw->node, b, n, 0);
    }
}

/* Latches the fault in the core too (jfw_step then returns torque 0 until jfw_clear_fault). */
static void enter_fault(fw_t *fw, int32_t code, uint32_t detail)
{
    if (fw->joint.status != JFW_STATUS_FAULT) {
        jfw_fault(&fw->joint, code);
    }
    fw->error_code = code;
    set_state(fw, FW_FAULT);
    send_emcy(fw, code, detail);
}

static void send_torque(fw_t *fw, const jfw_outputs_t *out, uint32_t k)
{
    /* tau_obs Q16 -> Q13 and torsion Q28 -> Q20 (DBC scales), clamped to the DBC ranges. */
    struct fj_can_torque_t m = {
        .e2e_counter = fw->ctr_torque,
        .tau_cmd_nm = out->tau_cmd_q16,
        .tau_obs_nm = clamp_i32(rshift_round(out->tau_obs_q16, 3), -800 * 8192, 800 * 8192),
        .torsion_est_deg = clamp_i32(rshift_round(out->torsion_q28, 8), -(1 << 20), 1 << 20),
        .cycle_index_lo = (uint16_t)(k & 0xFFFFu),
        .saturated = out->saturated ? 1u : 0u,
    };
    uint8_t b[16];
    int n = fj_can_torque_pack(b, &m, sizeof b);
    if (n > 0) {
        uint32_t id = FJ_CAN_TORQUE_FRAME_ID + (uint32_t)fw->node;
        if (jfw_e2e_protect(id, b, (size_t)n, &fw->ctr_torque) == JFW_OK) {
            send_frame(fw, id, b, n, 1);
        }
    }
}

static void send_telemetry(fw_t *fw)
{
    struct fj_can_telemetry_t m = {
        .e2e_counter = fw->ctr_telem,
        .omega_est_rad_s = fw->omega_q22,
        .deadline_misses = fw->deadline_misses,
        .step_time_max_us = fw->step_time_max_us,
        .e2e_error_count = fw->e2e_errors,
        .rx_reject_count = fw->rx_rejects,
        .cycle_index_lo = (uint16_t)(fw->k_last & 0xFFFFu),
    };
    uint8_t b[16];
    int n = fj_can_telemetry_pack(b, &m, sizeof b);
    if (n > 0) {
        uint32_t id = FJ_CAN_TELEMETRY_FRAME_ID + (uint32_t)fw->node;
        if (jfw_e2e_protect(id, b, (size_t)n, &fw->ctr_telem) == JFW_OK) {
            send_frame(fw, id, b, n, 1);
        }
    }
    fw->step_time_max_us = 0;
    fw->next_telem_ns = now_ns() + TELEMETRY_PERIOD_NS;
}

/* --- control ------------------------------------------------------------------------------------ */

static void control_step(fw_t *fw, uint32_t k)
{
    if (fw->state != FW_OPERATIONAL && fw->state != FW_FAULT) {
        return;
    }
    jfw_outputs_t out;
    memset(&out, 0, sizeof out);
    fw->k_last = k;
    if (fw->state == FW_OPERATIONAL && !(fw->have_enc && fw->have_sp)) {
        /* no measurement or reference yet since START (both lost): a step on nothing would start
         * the PLL at angle 0; torque 0 is sent so a lockstep plant goes on */
        send_torque(fw, &out, k);
        return;
    }
    /* A clock reading costs ~30 us inside UML (no vDSO there): lockstep, where nothing waits on
     * the clock, samples the step's duration every 64th step; paced, where deadlines count,
     * times every step. step_time_max_us is then the largest sampled duration. */
    int timed = fw->opt->paced || (k & 63u) == 0;
    int64_t t0 = timed ? now_ns() : 0;
    jfw_err_t e = jfw_step(&fw->joint, &fw->in, &out);
    if (timed) {
        int64_t dt_us = (now_ns() - t0) / 1000;
        if (dt_us > fw->step_time_max_us) {
            fw->step_time_max_us = (uint16_t)(dt_us > UINT16_MAX ? UINT16_MAX : dt_us);
        }
    }
    fw->omega_q22 = out.omega_q22;
    if (e != JFW_OK && fw->state != FW_FAULT) {
        /* limits (330/331) latch in the core; anything else here (an input error the receive
         * checks did not catch) is latched too: torque off is the safe answer to the unknown */
        enter_fault(fw, e, k);
    }
    if (fw->state == FW_FAULT) {
        out.tau_cmd_q16 = 0;   /* safe torque off, still sent so a lockstep plant goes on */
    }
    send_torque(fw, &out, k);
}

static void e2e_init_all(fw_t *fw)
{
    for (int s = 0; s < JFW_N_STREAMS; s++) {
        (void)jfw_e2e_rx_init(&fw->rx[s], JFW_E2E_MAX_DELTA_DEFAULT, JFW_E2E_MAX_ERRORS_DEFAULT);
    }
}

static void boot(fw_t *fw)
{
    fw->state = FW_BOOT;
    send_heartbeat(fw);
    jfw_init(&fw->joint);
    e2e_init_all(fw);
    fw->have_enc = fw->have_sp = 0;
    fw->error_code = 0;
    set_state(fw, FW_PRE_OP);
}

/* NMT START accepted: new E2E sequences, the watchdog armed, inputs forgotten. */
static void start_operational(fw_t *fw)
{
    fw->error_code = 0;
    fw->have_enc = fw->have_sp = 0;
    fw->enc_rejecting = fw->sp_rejecting = 0;
    fw->wd_ticking = 0;
    for (int s = 0; s < JFW_N_STREAMS; s++) {
        jfw_e2e_rx_reset(&fw->rx[s]);
    }
    /* SYNC is supervised by the port in wall time (lockstep) or not at all (paced: no SYNC);
     * the core counts ENCODER and SETPOINT per control period. */
    (void)jfw_wd_arm(&fw->joint, (1u << JFW_STREAM_ENCODER) | (1u << JFW_STREAM_SETPOINT));
    /* ts_s is in micro-seconds (micro-units of s): x 1000 = ns */
    fw->sync_timeout_ns = (int64_t)fw->joint.cfg.wd_timeout_periods[JFW_STREAM_SYNC] * fw->params.ts_s * 1000;
    fw->last_sync_ns = now_ns();
    set_state(fw, FW_OPERATIONAL);
}

static void handle_nmt(fw_t *fw, const uint8_t *d, int len)
{
    struct fj_can_nmt_t m;
    if (len != FJ_CAN_NMT_LENGTH || fj_can_nmt_unpack(&m, d, (size_t)len) < 0) {
        sat_inc(&fw->rx_rejects);
        return;
    }
    if (m.nmt_node != 0 && m.nmt_node != fw->node) {
        return;
    }
    switch (m.nmt_command) {
    case NMT_START:
        if (fw->state == FW_PRE_OP) {
            int32_t bad = -1;
            jfw_err_t e = jfw_configure(&fw->joint, &fw->params, &bad);
            /* paced, the own clock is the period the PLL and the observer integrate over: a
             * ts_s (field 0, writable over CAN) other than --period-us would rescale both silently */
            if (e == JFW_OK && fw->opt->paced && fw->params.ts_s * 1000 != fw->opt->period_ns) {
                e = JFW_E_PARAM_DERIVED;
                bad = 0;
            }
            if (e != JFW_OK) {
                fw->error_code = e;
                send_emcy(fw, e, (uint32_t)bad);
                send_heartbeat(fw);
            } else {
                start_operational(fw);
            }
        }
        break;
    case NMT_STOP:
    case NMT_PRE_OP:
        if (fw->state == FW_OPERATIONAL) {
            set_state(fw, FW_PRE_OP);
        }
        break;
    case NMT_RESET_FAULT:
        if (fw->state == FW_FAULT) {
            (void)jfw_clear_fault(&fw->joint);
            fw->error_code = 0;
            set_state(fw, FW_PRE_OP);
        }
        break;
    case NMT_RESET_NODE: {
        char err[256];
        if (load_params_file(fw->opt->params_path, &fw->params, err, sizeof err) != 0) {
            fprintf(stderr, "joint_fw[%d]: reset: %s\n", fw->node, err);
        }
        boot(fw);
        break;
    }
    default:
        sat_inc(&fw->rx_rejects);
        break;
    }
}

/* A write is checked as the block it would produce: a value inside its field's range can still
 * overflow a derived constant (L Ts, the PLL gains, x_sat...), which jfw_params_load finds. Such
 * a write is refused (OUT_OF_RANGE, EMCY with the jfw_err_t and the field index, counted), so the
 * block held always loads on START. If the held block is already unloadable (a parameter file
 * with a bad derived constant), only writes whose own field is the culprit are refused, so that
 * the host can still repair it field by field. */
static jfw_err_t check_param_write(fw_t *fw, int32_t idx, int64_t value, int32_t *bad)
{
    jfw_config_t cfg;
    jfw_params_t trial = fw->params;
    int32_t bad_before = -1;
    *bad = -1;
    jfw_err_t before = jfw_params_load(&cfg, &fw->params, &bad_before);
    if (jfw_param_set(&trial, idx, value) != JFW_OK) {
        *bad = idx;
        return JFW_E_PARAM_INDEX;
    }
    jfw_err_t after = jfw_params_load(&cfg, &trial, bad);
    if (after != JFW_OK && (before == JFW_OK || *bad == idx)) {
        return after;
    }
    return JFW_OK;
}

static void handle_param(fw_t *fw, const uint8_t *d, int len)
{
    struct fj_can_param_request_t q;
    if (len != FJ_CAN_PARAM_REQUEST_LENGTH || fj_can_param_request_unpack(&q, d, (size_t)len) < 0) {
        sat_inc(&fw->rx_rejects);
        return;
    }
    struct fj_can_param_response_t r = {.param_op = q.param_op, .param_status = PST_OK,
                                        .param_index = q.param_index, .param_seq = q.param_seq};
    int64_t v = 0;
    int32_t idx = (int32_t)q.param_index;
    if (jfw_param_get(&fw->params, idx, &v) != JFW_OK) {
        r.param_status = PST_UNKNOWN_INDEX;
        sat_inc(&fw->rx_rejects);
    } else if (q.param_op == PARAM_WRITE) {
        int64_t lo, hi;
        int32_t bad = -1;
        jfw_err_t e;
        if (fw->state != FW_PRE_OP) {
            r.param_status = PST_WRONG_STATE;
            sat_inc(&fw->rx_rejects);
        } else if (jfw_param_range(idx, &lo, &hi) != JFW_OK || q.param_value_micro < lo ||
                   q.param_value_micro > hi) {
            r.param_status = PST_OUT_OF_RANGE;
            sat_inc(&fw->rx_rejects);
        } else if ((e = check_param_write(fw, idx, q.param_value_micro, &bad)) != JFW_OK) {
            r.param_status = PST_OUT_OF_RANGE;
            sat_inc(&fw->rx_rejects);
            /* the response has no room for the reason: the EMCY carries it (state unchanged) */
            send_emcy(fw, e, (uint32_t)idx << 16 | (uint32_t)(uint16_t)bad);
        } else {
            (void)jfw_param_set(&fw->params, idx, q.param_value_micro);
            v = q.param_value_micro;
        }
    } else if (q.param_op != PARAM_READ) {
        r.param_status = PST_OUT_OF_RANGE;
        sat_inc(&fw->rx_rejects);
    }
    r.param_value_micro = v;
    uint8_t b[12];
    int n = fj_can_param_response_pack(b, &r, sizeof b);
    if (n > 0) {
        send_frame(fw, FJ_CAN_PARAM_RESPONSE_FRAME_ID + (uint32_t)fw->node, b, n, 1);
    }
}

/* The E2E receive check of one cyclic frame of `stream`: 1 when it is to be used, else 0 (the
 * frame is discarded). A wrong DLC is a malformed frame (rx_reject_count), not an E2E event.
 * Counted in e2e_error_count: every discarded frame (CRC, repeated, out of sequence) and every
 * frame the counter shows lost (bridged). In PRE_OPERATIONAL nothing is supervised: the CRC
 * alone decides. A fault code from the check latches the fault while OPERATIONAL. */
static int rx_cyclic(fw_t *fw, jfw_stream_t stream, uint32_t id, const uint8_t *d, int len, int expect_len)
{
    if (len != expect_len) {
        sat_inc(&fw->rx_rejects);
        return 0;
    }
    if (fw->state != FW_OPERATIONAL && fw->state != FW_FAULT) {
        if (d[0] != jfw_e2e_crc(id, d, (size_t)len)) {
            sat_inc(&fw->e2e_errors);
            return 0;
        }
        return 1;
    }
    jfw_e2e_status_t st = JFW_E2E_CRC_ERROR;
    jfw_err_t e = jfw_e2e_check(&fw->rx[stream], id, d, (size_t)len, &st);
    if (!jfw_e2e_accepted(st)) {
        sat_inc(&fw->e2e_errors);
    } else if (st == JFW_E2E_OK_SOME_LOST) {
        sat_add(&fw->e2e_errors, fw->rx[stream].lost_last);
    }
    if (e != JFW_OK && fw->state == FW_OPERATIONAL) {
        enter_fault(fw, e, id);
    }
    return jfw_e2e_accepted(st) ? 1 : 0;
}

/* Out-of-range content: discarded and counted; one EMCY at the first frame of a run of them (a
 * bad stream must not flood the bus with EMCY); if the run lasts, the watchdog trips. */
static void reject_content(fw_t *fw, int *rejecting, int32_t code, uint32_t id)
{
    sat_inc(&fw->rx_rejects);
    if (!*rejecting && fw->state == FW_OPERATIONAL) {
        send_emcy(fw, code, id);
    }
    *rejecting = 1;
}

static void on_sync(fw_t *fw, uint32_t cycle_index)
{
    fw->last_sync_ns = fw->t_ns;
    if (fw->opt->paced) {
        return;   /* paced runs on its own clock */
    }
    if (fw->state == FW_OPERATIONAL) {
        uint16_t k16 = (uint16_t)(cycle_index & 0xFFFFu);
        int enc_fresh = fw->have_enc && fw->enc_k == k16;
        int sp_fresh = fw->have_sp && fw->sp_k == k16;
        if (enc_fresh) {
            (void)jfw_wd_feed(&fw->joint, JFW_STREAM_ENCODER);
        }
        if (sp_fresh) {
            (void)jfw_wd_feed(&fw->joint, JFW_STREAM_SETPOINT);
        }
        if (!enc_fresh || !sp_fresh) {
            sat_inc(&fw->deadline_misses);   /* lockstep: a period bridged with the last inputs */
        }
        jfw_err_t e = jfw_wd_tick(&fw->joint);
        if (e != JFW_OK) {
            enter_fault(fw, e, cycle_index);
        }
    }
    control_step(fw, cycle_index);
}

static void handle_frame(fw_t *fw, const struct canfd_frame *f)
{
    uint32_t id = f->can_id & CAN_SFF_MASK;
    int len = f->len;
    const uint32_t n = (uint32_t)fw->node;
    if (id == FJ_CAN_NMT_FRAME_ID) {
        handle_nmt(fw, f->data, len);
    } else if (id == FJ_CAN_SYNC_FRAME_ID) {
        struct fj_can_sync_t m;
        if (!rx_cyclic(fw, JFW_STREAM_SYNC, id, f->data, len, FJ_CAN_SYNC_LENGTH) ||
            fj_can_sync_unpack(&m, f->data, (size_t)len) < 0) {
            return;
        }
        on_sync(fw, m.cycle_index);
    } else if (id == FJ_CAN_ENCODER_FRAME_ID + n) {
        struct fj_can_encoder_t m;
        if (!rx_cyclic(fw, JFW_STREAM_ENCODER, id, f->data, len, FJ_CAN_ENCODER_LENGTH) ||
            fj_can_encoder_unpack(&m, f->data, (size_t)len) < 0 || fw->state != FW_OPERATIONAL) {
            return;
        }
        jfw_err_t e = jfw_check_encoder(&fw->joint, m.enc_count);
        if (e != JFW_OK) {
            reject_content(fw, &fw->enc_rejecting, e, id);
            return;
        }
        fw->enc_rejecting = 0;
        fw->in.enc_count = m.enc_count;
        fw->enc_k = m.cycle_index_lo;
        fw->have_enc = 1;
        if (fw->opt->paced) {
            (void)jfw_wd_feed(&fw->joint, JFW_STREAM_ENCODER);
        }
    } else if (id == FJ_CAN_SETPOINT_FRAME_ID + n) {
        struct fj_can_setpoint_t m;
        if (!rx_cyclic(fw, JFW_STREAM_SETPOINT, id, f->data, len, FJ_CAN_SETPOINT_LENGTH) ||
            fj_can_setpoint_unpack(&m, f->data, (size_t)len) < 0 || fw->state != FW_OPERATIONAL) {
            return;
        }
        /* The wire's scales are the core's formats; velocity Q18 -> Q22 (exact: |raw| < 2^23). */
        const int32_t vel_q22 = m.vel_ref_rad_s * 16;
        /* the core's own input checks (jfw_step would reject these), plus the DBC's tau_ff range */
        jfw_err_t e = jfw_check_setpoint(&fw->joint, m.pos_ref_rad, vel_q22, m.mode);
        if (e == JFW_OK && (m.tau_ff_nm > TAU_FF_MAX_Q16 || m.tau_ff_nm < -TAU_FF_MAX_Q16))
            e = JFW_E_INPUT_RANGE;
        if (e != JFW_OK) {
            reject_content(fw, &fw->sp_rejecting, e, id);
            return;
        }
        fw->sp_rejecting = 0;
        fw->in.pos_ref_q24 = m.pos_ref_rad;
        fw->in.vel_ref_q22 = vel_q22;
        fw->in.tau_ff_q16 = m.tau_ff_nm;
        fw->in.mode = m.mode;
        fw->sp_k = m.cycle_index_lo;
        fw->have_sp = 1;
        if (fw->opt->paced) {
            (void)jfw_wd_feed(&fw->joint, JFW_STREAM_SETPOINT);
        }
    } else if (id == FJ_CAN_PARAM_REQUEST_FRAME_ID + n) {
        handle_param(fw, f->data, len);
    } else {
        sat_inc(&fw->rx_rejects);   /* the kernel filter should have kept it out */
    }
}

/* Reads every frame waiting (non-blocking). 0, or -errno on a socket error. */
/* At most this many frames per call: a flood on the driver's own ids (cangen -I 302 -g 0) must
 * not keep it in here; what is left is read on the next pass of the loop, after the control step
 * and the heartbeat had their turn. */
#define DRAIN_MAX_FRAMES 64
#define DRAIN_BATCH 16

static int drain(fw_t *fw)
{
    /* One recvmmsg per batch instead of one recv per frame (and none to learn that the queue is
     * empty when a batch comes back short): inside UML every guest process shares one virtual
     * CPU, so each system call of a driver costs the whole rig's rate. */
    static struct canfd_frame f[DRAIN_BATCH];
    static struct iovec iov[DRAIN_BATCH];
    static struct mmsghdr m[DRAIN_BATCH];
    for (int done = 0; done < DRAIN_MAX_FRAMES;) {
        sc_mmsg_prepare(m, iov, f, DRAIN_BATCH, NULL, 0);
        int n = recvmmsg(fw->sock, m, DRAIN_BATCH, MSG_DONTWAIT, NULL);
        if (n < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
                return 0;
            }
            return -errno;
        }
        for (int i = 0; i < n; i++) {
            size_t r = m[i].msg_len;
            if (r != sizeof(struct canfd_frame) && r != sizeof(struct can_frame)) {
                sat_inc(&fw->rx_rejects);
                continue;
            }
            if ((f[i].can_id & (CAN_ERR_FLAG | CAN_RTR_FLAG | CAN_EFF_FLAG)) ||
                f[i].len > (r == sizeof(struct can_frame) ? CAN_MAX_DLEN : CANFD_MAX_DLEN)) {
                sat_inc(&fw->rx_rejects);
                continue;
            }
            handle_frame(fw, &f[i]);
        }
        done += n;
        if (n < DRAIN_BATCH) {
            return 0;
        }
    }
    return 0;
}

static void periodic(fw_t *fw, int64_t t)
{
    if (t >= fw->next_hb_ns) {
        send_heartbeat(fw);
    }
    if ((fw->state == FW_OPERATIONAL || fw->state == FW_FAULT) && t >= fw->next_telem_ns) {
        send_telemetry(fw);
    }
}

static int run_lockstep(fw_t *fw)
{
    /* One clock reading per pass, taken when poll returns and used by everything in the pass
     * (SYNC time, SYNC watchdog, heartbeat, telemetry): inside UML each reading is a system call
     * of ~30 us, and at ~1,000 cycles/s six of them per driver were a third of the period. The
     * next poll's timeout is computed from it too, late by the pass's own few microseconds. */
    int64_t t = now_ns();
    fw->t_ns = t;
    while (!g_stop) {
        int64_t wait_ns = fw->next_hb_ns - t;
        if (fw->state == FW_OPERATIONAL) {
            int64_t w = fw->last_sync_ns + fw->sync_timeout_ns - t;
            wait_ns = w < wait_ns ? w : wait_ns;
        }
        int timeout_ms = wait_ns <= 0 ? 0 : (int)(wait_ns / 1000000) + 1;
        struct pollfd p = {.fd = fw->sock, .events = POLLIN, .revents = 0};
        int pr = poll(&p, 1, timeout_ms);
        if (pr < 0 && errno != EINTR) {
            return -errno;
        }
        t = now_ns();
        fw->t_ns = t;
        if (pr > 0) {
            int d = drain(fw);
            if (d < 0) {
                return d;
            }
        }
        /* after the drain: a SYNC that waited in the socket through a stall of this process
         * counts as arrived */
        if (fw->state == FW_OPERATIONAL && t - fw->last_sync_ns >= fw->sync_timeout_ns) {
            enter_fault(fw, JFW_E_WATCHDOG_SYNC, fw->k_last);
        }
        periodic(fw, t);
    }
    return 0;
}

static int run_paced(fw_t *fw)
{
    struct timespec next;
    clock_gettime(CLOCK_MONOTONIC, &next);
    uint32_t k = 0;
    while (!g_stop) {
        int64_t ns = (int64_t)next.tv_nsec + fw->opt->period_ns;
        next.tv_sec += (time_t)(ns / 1000000000LL);
        next.tv_nsec = (long)(ns % 1000000000LL);
        int sr = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
        if (sr == EINTR) {
            continue;
        }
        int64_t t_now = now_ns();
        fw->t_ns = t_now;
        int64_t late = t_now - ((int64_t)next.tv_sec * 1000000000LL + next.tv_nsec);
        if (late > fw->opt->period_ns / 2) {
            sat_inc(&fw->deadline_misses);
            if (late > 10 * fw->opt->period_ns) {
                /* far behind (the process was stopped): restart the clock instead of bursting */
                clock_gettime(CLOCK_MONOTONIC, &next);
            }
        }
        int d = drain(fw);
        if (d < 0) {
            return d;
        }
        /* Not before the first ENCODER and SETPOINT after START: a step on no measurement would
         * start the PLL at angle 0 and see the first real count as a jump (a velocity-limit fault).
         * The watchdog counts from then on too: before, no torque is commanded (no TORQUE frame),
         * so a host that takes its time to start streaming is not a fault. */
        if (fw->state == FW_OPERATIONAL && fw->have_enc && fw->have_sp) {
            fw->wd_ticking = 1;
        }
        if (fw->state == FW_OPERATIONAL && fw->wd_ticking) {
            jfw_err_t e = jfw_wd_tick(&fw->joint);   /* one tick per period of the own clock */
            if (e != JFW_OK) {
                enter_fault(fw, e, k);
            }
        }
        if ((fw->state == FW_OPERATIONAL && fw->wd_ticking) || fw->state == FW_FAULT) {
            control_step(fw, k++);
        }
        periodic(fw, fw->t_ns);
    }
    return 0;
}

/* --- main --------------------------------------------------------------------------------------- */

static void usage(FILE *out)
{
    fprintf(out,
            "usage: joint_fw --iface IFACE --node N --params FILE [--paced] [--period-us US] [--verbose]\n"
            "  One joint driver on a SocketCAN bus (frames: firmware/dbc/flexjoint.dbc).\n"
            "  --iface IFACE    CAN interface (e.g. vcan0)\n"
            "  --node N         node id %d..%d: CAN id = base + N\n"
            "  --params FILE    parameter file: one 'name value' per line, names of jointfw.h's\n"
            "                   jfw_params_t (e.g. 'kp_nm_per_rad 1.3'), at most 6 decimals, '#' comments\n"
            "  --paced          run on the own clock (clock_nanosleep) instead of one step per SYNC\n"
            "  --period-us US   control period in paced mode (default 1000)\n"
            "  --verbose        state changes on stderr\n"
            "  Exits 0 on SIGINT/SIGTERM, 1 on a bus error, 2 on a usage or parameter error.\n",
            NODE_MIN, NODE_MAX);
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
            if (parse_int(v, NODE_MIN, NODE_MAX, &x) != 0) {
                fprintf(stderr, "joint_fw: --node must be an integer in %d..%d, got %s\n", NODE_MIN, NODE_MAX, v);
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
        } else if (strcmp(a, "--verbose") == 0) {
            o->verbose = 1;
        } else {
            fprintf(stderr, "joint_fw: unknown or incomplete argument %s (see --help)\n", a);
            return 2;
        }
    }
    if (o->iface == NULL || o->node < 0 || o->params_path == NULL) {
        fprintf(stderr, "joint_fw: --iface, --node and --params are required (see --help)\n");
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
    fw.node = opt.node;
    char err[512];
    if (load_params_file(opt.params_path, &fw.params, err, sizeof err) != 0) {
        fprintf(stderr, "joint_fw: %s\n", err);
        return 2;
    }
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;   /* no SA_RESTART: poll/clock_nanosleep return EINTR and we stop */
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);

    fw.sock = open_bus(opt.iface, opt.node);
    if (fw.sock < 0) {
        fprintf(stderr, "joint_fw: cannot open %s: %s\n", opt.iface, strerror(-fw.sock));
        return 1;
    }
    boot(&fw);
    fw.next_telem_ns = now_ns() + TELEMETRY_PERIOD_NS;
    int rc = opt.paced ? run_paced(&fw) : run_lockstep(&fw);
    if (fw.state == FW_OPERATIONAL || fw.state == FW_FAULT) {
        send_telemetry(&fw);   /* the final counters into the log */
    }
    close(fw.sock);
    /* one line for the rig's log: what was discarded, and what could not be sent */
    fprintf(stderr, "joint_fw[%d]: exit: state %d error %d e2e_errors %u rx_rejects %u tx_dropped %" PRIu32
            " deadline_misses %u\n", fw.node, (int)fw.state, (int)fw.error_code, (unsigned)fw.e2e_errors,
            (unsigned)fw.rx_rejects, fw.tx_dropped, (unsigned)fw.deadline_misses);
    if (rc < 0) {
        fprintf(stderr, "joint_fw: bus error: %s\n", strerror(-rc));
        return 1;
    }
    return 0;
}
