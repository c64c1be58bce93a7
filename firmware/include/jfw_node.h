/* jfw_node.h - the CAN node around one joint (issue 8): NMT state machine, parameter server,
 * cyclic receive with E2E and content checks, watchdog, control step, and the scheduling of
 * TORQUE, HEARTBEAT, TELEMETRY and EMCY. Portable like the core (no OS, float, malloc): a port
 * (firmware/port/linux, or an MCU's) owns the CAN driver, the clock and the parameter storage and
 * drives this layer with frames and the time. Frames are packed and unpacked by the code cantools
 * generates from firmware/dbc/flexjoint.dbc (fj_can.h), never by hand.
 *
 * Time is passed in, never read: every call that may send or time out takes now_us, the port's
 * monotonic clock in microseconds (any origin; differences only). Frames go out through the
 * outbox: after every call the port sends jfw_node_outbox's frames in order and calls
 * jfw_node_outbox_done. A frame that does not fit the outbox (JFW_NODE_TX_MAX) is dropped and
 * counted in tx_dropped, as are the frames the port's own driver could not send. The port's
 * services come in through the configuration, as the time does: cfg.storage, the parameter
 * storage (a file, a flash page), cfg.board, the drive's own encoder and power stage (optional:
 * without it the encoder arrives over the bus), and cfg.clock_ns, a clock for the step's duration.
 *
 * Call sequence:
 *   jfw_node_init(node, &cfg)                       once (state BOOT, nothing sent)
 *   port loads the parameter block (file, flash...) into a scratch jfw_params_t, then
 *   jfw_node_boot(node, &scratch, JFW_OK, 0, now)   BOOT -> PRE_OPERATIONAL (HEARTBEAT BOOT,
 *                                                   HEARTBEAT + TELEMETRY PRE_OPERATIONAL)
 *   loop:
 *     jfw_node_rx(node, &frame, now)                every received frame; a PARAM STORE or NMT
 *                                                   RESET_NODE is served through cfg.storage
 *                                                   within the call
 *     jfw_node_period(node, now, late_us)           paced only: once per period of the own clock,
 *                                                   after the frames received up to then
 *     jfw_node_process(node, now)                   timers: SYNC watchdog (lockstep), HEARTBEAT,
 *                                                   TELEMETRY; at the latest at
 *                                                   jfw_node_next_deadline_us(node)
 *     jfw_node_outbox / jfw_node_outbox_done        after each of these calls: send, then empty
 * Without cfg.storage (a port whose storage completes later, e.g. a flash erase, or a test) the
 * port answers the requests itself: if jfw_node_store_requested(node), it stores
 * jfw_node_params(node) and calls jfw_node_store_done(node, err, detail, now); if
 * jfw_node_reset_requested(node), it loads the block into a scratch block and calls
 * jfw_node_boot(node, &scratch, err, detail, now) (err != JFW_OK: loading failed).
 *
 * Parameter lifecycle (CANopen style, issue 9): node->params is the held block, volatile, written
 * over CAN in PRE_OPERATIONAL; PARAM STORE asks the port to store it; RESET_NODE boots the stored
 * block; RESTORE_DEFAULTS makes the held block the factory block (jfw_node_params_defaults: the
 * core's defaults, per mode, control parameters 0: START refused until written). HEARTBEAT hb_param_crc32 is jfw_params_crc32 of
 * the held block, and a HEARTBEAT goes out at once when the held block changes.
 *
 * States (HEARTBEAT hb_state, EMCY emcy_state; equal to the DBC's hb_state table):
 *   BOOT -> PRE_OPERATIONAL     jfw_node_boot
 *   PRE_OPERATIONAL -> OPERATIONAL   NMT START if jfw_configure accepts the block (and, paced,
 *                               ts_s equals the port's period); else EMCY (code, bad field index)
 *                               and HEARTBEAT with the code, state unchanged
 *   OPERATIONAL -> PRE_OPERATIONAL   NMT STOP / ENTER_PRE_OPERATIONAL (no TORQUE from then on;
 *                               a board's torque_write gets 0 at once)
 *   OPERATIONAL -> FAULT        a fault latched in the core (jfw_fault: status FAULT, last_error)
 *   FAULT -> PRE_OPERATIONAL    NMT RESET_FAULT (jfw_clear_fault)
 *   any -> BOOT -> PRE_OPERATIONAL   NMT RESET_NODE: the stored block loaded through cfg.storage
 *                               and booted (jfw_node_boot) within the call; if the storage could
 *                               not load one, the block held before is kept with EMCY
 *                               JFW_E_PARAM_FILE (detail: the port's, e.g. the line number).
 *                               Without cfg.storage nothing changes until the port calls
 *                               jfw_node_boot
 * One latch: FAULT is the core's status (jfw_joint_t.status == JFW_STATUS_FAULT) and the fault's
 * code is the core's last_error; the node keeps only BOOT / PRE_OPERATIONAL / OPERATIONAL.
 * HEARTBEAT's error code: the fault's code in FAULT (and in the BOOT of a reset from FAULT), the
 * code of a refused START or of a failed reload after one, else 0. Every change of state sends
 * HEARTBEAT and TELEMETRY at once.
 *
 * EMCY (emcy_error_code, emcy_detail; emcy_count counts every EMCY sent, wrapping):
 *   1xx, bad field index       START refused by jfw_configure (or 103, field 0: paced period
 *                              other than ts_s)
 *   1xx, index << 16 | field   PARAM_REQUEST write refused because the block it would produce
 *                              does not load (response OUT_OF_RANGE)
 *   105 JFW_E_PARAM_FILE, port's detail   reset: the port could not load the block
 *   106 JFW_E_PARAM_STORE, port's detail  STORE: the port could not store the block
 *   205, cycle_index           lockstep: first of a run of SYNCs out of sequence (not stepped on)
 *   203 / 204, CAN id          first of a run of ENCODER / SETPOINT frames with content out of
 *                              range (OPERATIONAL; discarded, counted in rx_reject_count); 203
 *                              with detail 0: a board's count out of range
 *   310, cycle index           SYNC watchdog: lockstep, wd_sync_timeout_periods x ts_s without a
 *                              valid SYNC (checked in jfw_node_process)
 *   311 / 312, cycle index     ENCODER / SETPOINT watchdog (jfw_wd_tick per SYNC or per period)
 *   320 / 321, CAN id          E2E counter / CRC fault of a cyclic stream (jfw_e2e_check)
 *   330 / 331, cycle index     position / velocity limit (jfw_step), and any other step error
 * Every fault: TORQUE carries 0 from then on (still sent, so a lockstep plant goes on), latched;
 * a board's torque_write gets 0 at the fault itself.
 *
 * Receive: NMT (own node, or broadcast without keys), SYNC, and this node's ENCODER, SETPOINT,
 * PARAM_REQUEST. Counted in rx_reject_count: a wrong DLC, an unknown id, the wrong frame type
 * (every frame CAN FD, NMT too since issue 23), a cyclic frame with the reserved high nibble of byte 1 set, a bad NMT command,
 * a PARAM_REQUEST of the wrong length or with an unknown op (answered BAD_REQUEST), a lockstep
 * SYNC whose cycle_index is not the last accepted + 1 (+ the SYNCs its E2E counter shows lost).
 * Cyclic frames go through the core's E2E receiver while OPERATIONAL or FAULT, with the policy
 * e2e_policy of the block (set at START; discarded, repeated, corrupted and bridged-lost frames
 * count in e2e_error_count), in PRE_OPERATIONAL only their CRC is checked.
 * Content before commit (jfw_e2e.h "Judge and commit"): while OPERATIONAL a frame the E2E would
 * accept is checked on content first: SYNC its cycle_index sequence (lockstep), ENCODER/SETPOINT
 * under AVAILABILITY in lockstep after the first SYNC their cycle_index_lo, which must be the
 * last SYNC's k + 1 (or up to k + max_delta of the SYNC stream: SYNCs it may still show lost).
 * A frame that passes is committed to the E2E receiver; one that fails is counted in
 * rx_reject_count (EMCY 205 for SYNC) and, under AVAILABILITY, leaves the receiver as it was;
 * under SAFETY_FIRST it counts as a corrupted frame (e2e_error_count, toward max_errors: 321).
 * The value range checks (203/204) come after the commit, as they did.
 * HEARTBEAT and EMCY are CAN FD with the E2E header and their own counters, like TORQUE and
 * TELEMETRY.
 * Authentication (cfg.keys; firmware/dbc/README.md "Authentication"): before any service sees it,
 * an NMT addressed to this node (a broadcast one is refused: a MAC is one drive's), a
 * PARAM_REQUEST, and a CYCLE once a START keyed the run, must carry the truncated AES-CMAC of its
 * key and a freshness above the last one accepted (requests: secoc_fresh, one count for both;
 * CYCLE: its cycle_index). A frame that fails is dropped, reaches no E2E receiver and no service,
 * and counts in auth_fails (TELEMETRY_STEP auth_fail_count, since START), with EMCY JFW_E_AUTH
 * (detail: CAN id << 16 | auth_fails) at most once per JFW_NODE_AUTH_EMCY_PERIOD_US; it changes
 * nothing else. HEARTBEAT, EMCY (session key, secoc_fresh) and TORQUE_SLIM (run key, freshness the
 * last verified CYCLE's index, its low 16 bits in secoc_fresh_lo) carry the MAC; the E2E CRC is
 * computed last, over the MAC too.
 * Lockstep: received ENCODER/SETPOINT content is staged (in_rx); SYNC(k) takes it into the step's
 * inputs (in) only if its cycle_index_lo is k & 0xFFFF, else the period is bridged on the last
 * inputs that were fresh at a SYNC (deadline_misses); one jfw_step per SYNC, answered with
 * TORQUE. Residual risk: a CRC-valid junk frame with the genuine next counter, the next cycle's
 * index and in-range content, arriving before the genuine one, is the cycle's input (odds per
 * random junk frame ~ 1/256 x 2/15 x 2/65536). Paced: one step per jfw_node_period on the latest
 * inputs, from the first encoder count (ENCODER, a CYCLE slot or the board) and setpoint (SETPOINT
 * or a CYCLE slot) after START on; a CYCLE is then data, not the step's trigger (its E2E is
 * checked, its sequence not); no SYNC, so no cycle window: any
 * CRC-valid junk frame with an in-window counter (~ 1/256 x 2/15 = 1/1920 per junk frame) and
 * in-range content is taken as the newest input (one period; the E2E counter and the limits are
 * the only checks).
 *
 * TELEMETRY deadline_misses and late_max_us count the run: both are reset at NMT START (a
 * PRE_OPERATIONAL's parameter writes or a STORE's fsync are no control period). deadline_misses
 * (saturating) counts from START: lockstep, SYNCs stepped without a fresh ENCODER and SETPOINT
 * of their cycle (bridged on the last fresh inputs); paced, periods started more than half a
 * period late. late_max_us: paced, the latest period start since the last TELEMETRY or START.
 * TELEMETRY step_time_max_us: the largest step duration measured with cfg.clock_ns (optional,
 * NULL: 0 is reported), every step when paced and every 64th step in lockstep (a clock reading
 * can cost more than the step, inside UML ~30 us); reset after each TELEMETRY.
 *
 * This header is parsed by cffi after `gcc -E -P -DJFW_CDEF`: plain declarations.
 */
#ifndef JFW_NODE_H
#define JFW_NODE_H

#ifndef JFW_CDEF
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#endif
#include "jfw_cmac.h"
#include "jfw_e2e.h"
#include "jointfw.h"

#define JFW_NODE_ID_MIN 1
#define JFW_NODE_ID_MAX 127
#define JFW_NODE_TX_MAX 8                 /* outbox: the most one call sends is 6 frames */
#define JFW_FRAME_MAX_DATA 64
#define JFW_NODE_HEARTBEAT_PERIOD_US 100000   /* 10 Hz */
#define JFW_NODE_TELEMETRY_PERIOD_US 100000   /* 10 Hz: the default of cfg.telemetry_period_us */
#define JFW_NODE_STEP_TIMING_STRIDE 64    /* lockstep: every 64th step is timed */
/* The ENCODER / SETPOINT watchdog of a paced node's factory block (jfw_node_params_defaults),
 * in periods: paced counts them on the driver's own clock, and a Python host inside UML is late
 * by tens of periods now and then (issue 9); lockstep keeps the table's 10 (jfw_params.def), as
 * there the watchdog is the only check of a loss the E2E counter cannot see. */
#define JFW_NODE_PACED_WD_PERIODS 50

/* == the DBC's hb_state / emcy_state table (checked against fj_can.h in node.c) */
typedef enum {
    JFW_NODE_BOOT = 0,
    JFW_NODE_PRE_OPERATIONAL = 1,
    JFW_NODE_OPERATIONAL = 2,
    JFW_NODE_FAULT = 3
} jfw_node_state_t;

/* One CAN frame: an 11-bit id (a value above 0x7FF, e.g. an extended, remote or error frame with
 * the port's flag bits, is rejected), len data bytes, fd = 1 for a CAN FD frame (sent with
 * bit-rate switch). */
typedef struct {
    uint32_t can_id;
    uint8_t len;
    uint8_t fd;
    uint8_t data[JFW_FRAME_MAX_DATA];
} jfw_frame_t;

/* The port's parameter storage (the Linux port's parameter file, an MCU's flash page): what PARAM
 * STORE writes and NMT RESET_NODE boots. Both run within jfw_node_rx, so each must complete
 * there; a storage that cannot (a flash erase of tens of ms in the control loop) is left out of
 * the configuration and answered through jfw_node_store_done / jfw_node_boot instead. */
typedef struct {
    /* Writes *block where load finds it. JFW_OK, or JFW_E_PARAM_STORE and *detail for the EMCY
     * (the port's: e.g. an errno). */
    jfw_err_t (*store)(void *ctx, const jfw_params_t *block, uint32_t *detail);
    /* *block holds the factory block of the node's configuration on entry (the values of the
     * fields the storage does not hold); the stored block into it and JFW_OK, or the reason
     * (JFW_E_PARAM_FILE) and *detail (e.g. the line number): the block held is kept. */
    jfw_err_t (*load)(void *ctx, jfw_params_t *block, uint32_t *detail);
    void *ctx;
} jfw_node_storage_t;

/* The drive's own board: the encoder it reads and the power stage it drives, as an MCU port
 * implements them with its timer-encoder and its PWM or current loop (the Linux port: over the
 * plant I/O link, a second bus that is not the control bus). With a board the control bus carries
 * no encoder: ENCODER frames are not this node's (not in jfw_node_rx_ids; rx_reject_count), a
 * CYCLE's encoder slots and enc_valid bits are not read; the count of cycle k is read at its step
 * (lockstep: the SYNC or CYCLE of k; paced: each period of the port's clock, k the node's own
 * period count), range-checked as an ENCODER's content (203, detail 0), and a cycle without one is
 * bridged on the last count as a missing ENCODER is (lockstep: deadline_misses; both: the encoder
 * watchdog, 311). Every torque the node commands goes to torque_write, and 0 at once on every
 * transition out of OPERATIONAL (STOP, FAULT, RESET_NODE), not only at the next step. Both
 * functions run within the node's calls and must not block. */
typedef struct {
    /* The count of cycle k: true and *count, or false (none for this cycle: an I/O link frame
     * lost, an encoder error). */
    bool (*encoder_read)(void *ctx, uint32_t k, int32_t *count);
    /* The torque command of cycle k's step, Q16 Nm: 0 in FAULT and before the first step of a run
     * (safe torque off). TORQUE on the control bus carries the same value, as telemetry. */
    void (*torque_write)(void *ctx, uint32_t k, int32_t tau_cmd_q16);
    void *ctx;
} jfw_board_t;

/* The keys of an authenticating node (issue 23; firmware/dbc/README.md "Authentication"),
 * provisioned per drive and kept where the port keeps its parameter block (an MCU: the same flash
 * page, outside the block's CRC; the Linux port: joint_fw --keys FILE), never on the bus.
 *   drive_key: this drive's own. Its session key, derived at every boot from it and the session
 *              (HEARTBEAT secoc_session), authenticates NMT and PARAM_REQUEST to this drive and
 *              its HEARTBEAT and EMCY.
 *   cycle_key: the robot's, shared by the bus master and its drives. The run key, derived at NMT
 *              START from it and the START's nmt_run_id, authenticates CYCLE and TORQUE_SLIM. */
typedef struct {
    uint8_t drive_key[JFW_AES128_KEY_BYTES];
    uint8_t cycle_key[JFW_AES128_KEY_BYTES];
} jfw_node_keys_t;

/* At most one EMCY JFW_E_AUTH a second: an attacker's flood is reported, not relayed. */
#define JFW_NODE_AUTH_EMCY_PERIOD_US 1000000

typedef struct {
    uint8_t node_id;         /* JFW_NODE_ID_MIN..MAX: CAN id = base + node_id */
    uint8_t paced;           /* 0: lockstep (one step per SYNC); 1: paced (jfw_node_period) */
    uint32_t period_us;      /* paced: the port's period; START requires ts_s == period_us */
    int64_t (*clock_ns)(void);   /* optional (NULL): step duration for step_time_max_us */
    uint8_t grouped;         /* 0: layout 1 (SYNC, ENCODER, SETPOINT per node; TORQUE, TELEMETRY);
                                1: layout 2 (the CYCLE frame of the node's group, its slot; the
                                slim TORQUE_SLIM; TELEMETRY_STEP in place of TELEMETRY:
                                firmware/dbc/README.md "Layout 2"). Lockstep: the CYCLE is the
                                step's trigger; paced: its slot is the newest input, the step
                                runs on the port's clock */
    uint32_t telemetry_period_us;   /* TELEMETRY (layout 2: TELEMETRY_STEP) period of the node's
                                       clock; 0: JFW_NODE_TELEMETRY_PERIOD_US */
    const jfw_node_storage_t *storage;   /* optional (NULL: the port answers STORE and RESET_NODE
                                            through jfw_node_store_done and jfw_node_boot); kept
                                            as a pointer: *storage must outlive the node */
    const jfw_board_t *board;   /* optional (NULL: the encoder arrives in ENCODER frames or CYCLE
                                   slots, the torque leaves in TORQUE only); *board outlives the node */
    const jfw_node_keys_t *keys;   /* NULL: no authentication (chosen explicitly by the port:
                                      joint_fw --no-auth); else the node authenticates (layout 2
                                      only: jfw_node_init refuses keys with grouped 0) and *keys
                                      outlives the node */
    uint32_t session_seed;   /* with keys: the first boot's session (the port's random value at
                                power-up); every later boot (RESET_NODE) takes the next one */
} jfw_node_config_t;

typedef struct {
    jfw_node_config_t cfg;
    jfw_joint_t joint;           /* the core: FAULT and its code are latched here only */
    jfw_params_t params;         /* the block held (written over the bus in PRE_OPERATIONAL) */
    jfw_e2e_rx_t rx[JFW_N_STREAMS];   /* E2E receivers per jfw_stream_t */
    uint8_t state;               /* BOOT / PRE_OPERATIONAL / OPERATIONAL (FAULT: the core's) */
    uint8_t state_sent;          /* the state the last HEARTBEAT reported */
    uint8_t reset_requested;     /* NMT RESET_NODE received, jfw_node_boot not yet called */
    uint8_t store_requested;     /* PARAM STORE received, jfw_node_store_done not yet called */
    uint8_t store_index, store_seq;   /* the STORE request's, echoed in its response */
    int32_t pre_op_error;        /* HEARTBEAT's code in PRE_OPERATIONAL: a refused START's or a
                                    failed reload's jfw_err_t, 0 otherwise */
    int64_t now_us;              /* the time of the current call */
    int64_t last_sync_us;        /* lockstep: the last valid SYNC (SYNC watchdog) */
    int64_t sync_timeout_us;     /* wd_sync_timeout_periods x ts_s */
    int64_t next_hb_us, next_telem_us;
    uint8_t wd_ticking;          /* paced: the watchdog runs from the first complete inputs on */
    uint8_t enc_rejecting, sp_rejecting;   /* inside a run of out-of-range frames */
    uint8_t have_enc, have_sp;   /* inputs received (staged in in_rx) since START */
    uint16_t enc_k, sp_k;        /* their cycle_index_lo */
    jfw_inputs_t in_rx;          /* staging: the latest valid ENCODER / SETPOINT content */
    uint8_t in_enc, in_sp;       /* `in` holds an ENCODER / SETPOINT (lockstep: one fresh at a SYNC) */
    jfw_inputs_t in;             /* the step's inputs: lockstep, taken from in_rx at SYNC(k) only if
                                    its cycle_index_lo is k's, else the last fresh ones (bridged);
                                    paced, the newest valid frame's */
    uint32_t k_last;             /* cycle index of the last step */
    uint32_t k_paced;            /* paced: periods stepped */
    uint8_t ctr_torque, ctr_telem;   /* E2E counters of the sent cyclic frames */
    uint8_t ctr_trace;           /* E2E counter of TRACE (issue 20) */
    uint16_t trace_period;       /* TRACE every n-th step, 0 off: trace_period_periods taken at START */
    uint8_t ctr_hb, ctr_emcy;    /* E2E counters of HEARTBEAT and EMCY (issue 9) */
    uint32_t hb_crc_sent;        /* hb_param_crc32 of the last HEARTBEAT */
    int64_t boot_us;             /* now_us of the last jfw_node_boot: HEARTBEAT hb_uptime_s */
    uint32_t params_crc;         /* jfw_params_crc32(&params), cached: recomputed when the block
                                    changes (init, boot, write, RESTORE_DEFAULTS) only. A port
                                    that writes params itself must boot it (jfw_node_boot). */
    uint8_t have_sync;           /* lockstep: a SYNC accepted since START */
    uint8_t sync_rejecting;      /* inside a run of out-of-sequence SYNCs (EMCY 205 once) */
    uint32_t sync_k;             /* cycle_index of the last accepted SYNC */
    uint8_t emcy_count;
    /* diagnostics (TELEMETRY), saturating */
    uint16_t deadline_misses;    /* since NMT START: lockstep, SYNCs stepped without a fresh ENCODER
                                    and SETPOINT (bridged); paced, periods started more than half a
                                    period late */
    uint16_t e2e_errors, rx_rejects, step_time_max_us;
    uint16_t late_max_us;        /* paced: the latest period start since the last TELEMETRY or NMT
                                    START, whichever was later */
    uint32_t tx_dropped;
    int32_t omega_q22;           /* the last step's velocity */
    int32_t tau_obs_q16;         /* the last step's observer residual (layout 2's TELEMETRY_STEP) */
    int32_t torsion_q28;         /* the last step's virtual-sensor torsion (TELEMETRY_STEP) */
    /* authentication (cfg.keys != NULL; node_auth.c) */
    jfw_cmac_t k_drive, k_cycle;  /* the provisioned keys, expanded at init */
    jfw_cmac_t k_session;        /* this boot's, from k_drive and session */
    jfw_cmac_t k_run;            /* this run's, from k_cycle and the START's run id */
    uint8_t run_keyed;           /* k_run holds a START's key: CYCLE is verified (OPERATIONAL, FAULT) */
    uint8_t run_fresh_any;       /* a CYCLE verified in this run (run_fresh_last is valid) */
    uint32_t run_fresh_last;     /* the last verified CYCLE's cycle_index */
    uint32_t run_id;             /* the START's run id k_run is of */
    uint32_t session, session_next;
    uint32_t req_fresh_last;     /* the last accepted NMT / PARAM_REQUEST freshness of the session */
    uint32_t tx_fresh_hb, tx_fresh_emcy;   /* the last HEARTBEAT / EMCY freshness sent (a count each) */
    uint16_t auth_fails;         /* since START, saturating (TELEMETRY_STEP auth_fail_count) */
    uint8_t auth_emcy_sent;      /* an EMCY JFW_E_AUTH was sent at auth_emcy_us */
    int64_t auth_emcy_us;
    /* outbox */
    uint8_t tx_count;
    jfw_frame_t tx[JFW_NODE_TX_MAX];
} jfw_node_t;

/* The factory block of a node with this configuration: every field 0, then the table's defaults
 * (jfw_params_defaults: the control parameters stay 0, so START is refused until they are
 * written), then, paced (cfg->paced), wd_encoder/setpoint_timeout_periods raised to
 * JFW_NODE_PACED_WD_PERIODS. The one source of defaults: jfw_node_init, PARAM RESTORE_DEFAULTS
 * and the port's boot without a parameter file and its parameter-file parser (fields the file
 * omits) all use it. Nothing done if cfg or p is NULL. */
void jfw_node_params_defaults(const jfw_node_config_t *cfg, jfw_params_t *p);

/* Zeroes the node, state BOOT, the parameter block the factory block of cfg
 * (jfw_node_params_defaults; START is refused until a block is booted). JFW_E_INPUT_NULL, or
 * JFW_E_INPUT_RANGE for a node id outside 1..127, a paced period of 0, grouped other than
 * 0/1, a storage
 * without both its store and its load (a request it could not serve would wait forever), or a
 * board without both its encoder_read and its torque_write. */
jfw_err_t jfw_node_init(jfw_node_t *node, const jfw_node_config_t *cfg);

/* The CAN ids a node of this configuration receives (NMT, its layout's cyclic frames, its
 * PARAM_REQUEST): the port's receive filter. Writes at most max ids; returns how many there are,
 * 0 for a NULL or invalid configuration. */
#define JFW_NODE_RX_IDS_MAX 5
int jfw_node_rx_ids(const jfw_node_config_t *cfg, uint32_t *ids, int max);

/* (Re)boot: HEARTBEAT BOOT, the joint re-initialised (jfw_init), the E2E receivers reset, then
 * PRE_OPERATIONAL. err == JFW_OK: *scratch becomes the block held, before the BOOT heartbeat, which
 * carries its CRC (every heartbeat carries the CRC of the block the node holds and will run). err != JFW_OK (the port could
 * not load a block; scratch is ignored and may be NULL): the block held before is kept and, once
 * PRE_OPERATIONAL, EMCY with code err and detail is sent, and HEARTBEAT reports err until the next
 * START (the Linux port passes JFW_E_PARAM_FILE and the file's line). Clears reset_requested.
 * Returns JFW_E_INPUT_NULL (node NULL, or scratch NULL with err == JFW_OK: nothing done). */
jfw_err_t jfw_node_boot(jfw_node_t *node, const jfw_params_t *scratch, jfw_err_t err,
                        uint32_t detail, int64_t now_us);

/* One received frame (see "Receive" above). */
void jfw_node_rx(jfw_node_t *node, const jfw_frame_t *frame, int64_t now_us);
/* A frame the port's driver received damaged (wrong size): counted in rx_reject_count. */
void jfw_node_rx_reject(jfw_node_t *node);

/* Paced: one period of the port's clock, started late_us after its deadline (<= 0: on time).
 * late_us goes into TELEMETRY late_max_us (the worst since the last TELEMETRY, saturating);
 * late_us > period_us / 2 counts in deadline_misses. A late period still runs exactly one step
 * on the newest inputs: the port must not catch up on missed deadlines with a burst of calls
 * (the Linux port skips them, and re-anchors its clock beyond 10 periods). Lateness alone is no
 * fault: stale inputs are the watchdog's, a runaway the limits'. Ticks the watchdog and steps
 * once the first complete inputs after START arrived (or in FAULT: TORQUE 0), then does
 * jfw_node_process's timers. Nothing in lockstep. */
void jfw_node_period(jfw_node_t *node, int64_t now_us, int64_t late_us);

/* Timers: the SYNC watchdog (lockstep, OPERATIONAL), HEARTBEAT every 100 ms, TELEMETRY (layout 2:
 * TELEMETRY_STEP) every cfg.telemetry_period_us (default 100 ms) in OPERATIONAL and FAULT. Call after the frames of a wake-up were received. */
void jfw_node_process(jfw_node_t *node, int64_t now_us);

/* The earliest time jfw_node_process has something to do (for the port's poll timeout). */
int64_t jfw_node_next_deadline_us(const jfw_node_t *node);

/* The state HEARTBEAT reports (FAULT whenever the core has latched a fault) and its error code. */
jfw_node_state_t jfw_node_state(const jfw_node_t *node);
int32_t jfw_node_error_code(const jfw_node_t *node);

/* NMT RESET_NODE was received and is not served yet (only without cfg.storage: the port loads
 * the block and calls jfw_node_boot). */
bool jfw_node_reset_requested(const jfw_node_t *node);

/* PARAM STORE was accepted (PRE_OPERATIONAL) and is not answered yet (only without cfg.storage:
 * the port writes jfw_node_params(node) into its storage, the block RESET_NODE boots, and calls
 * jfw_node_store_done). One STORE at a time: a STORE
 * received while one is pending is answered BAD_REQUEST at once (rx_reject_count), the pending
 * one keeps its index and seq. */
bool jfw_node_store_requested(const jfw_node_t *node);
/* The port's answer to a STORE: PARAM_RESPONSE op STORE with the request's index and seq, value
 * the CRC-32 of the held block, status OK (err == JFW_OK) or STORAGE_ERROR, then EMCY with err
 * (JFW_E_PARAM_STORE) and the port's detail. JFW_E_INPUT_RANGE (nothing sent) if no STORE is
 * pending, JFW_E_INPUT_NULL. */
jfw_err_t jfw_node_store_done(jfw_node_t *node, jfw_err_t err, uint32_t detail, int64_t now_us);

/* The TELEMETRY frame now, out of schedule (the port sends it at exit: the final counters). */
void jfw_node_send_telemetry(jfw_node_t *node, int64_t now_us);

/* The outbox: the frames the last calls queued, oldest first (*frames valid until the next call
 * into the node); returns how many. 0 and *frames NULL for a NULL node. */
int jfw_node_outbox(const jfw_node_t *node, const jfw_frame_t **frames);
/* The outbox was sent: empties it; `dropped` of its frames the port's driver could not send
 * (counted in tx_dropped, saturating). */
void jfw_node_outbox_done(jfw_node_t *node, uint32_t dropped);

/* The block held (what a STORE writes; HEARTBEAT's CRC is its jfw_params_crc32). */
const jfw_params_t *jfw_node_params(const jfw_node_t *node);

/* The diagnostic counters TELEMETRY carries (since START where jfw_node.h says so). */
typedef struct {
    uint16_t e2e_errors, rx_rejects, deadline_misses;
    uint32_t tx_dropped;
    uint16_t auth_fails;
} jfw_node_counters_t;
void jfw_node_counters(const jfw_node_t *node, jfw_node_counters_t *out);

#endif /* JFW_NODE_H */
