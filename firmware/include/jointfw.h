/* jointfw.h - the seam of the joint-driver control core (one joint per jfw_joint_t).
 *
 * Everything that crosses this header is an integer: the core has no float. Signals are in the
 * Q formats named in their field names (q24 = value * 2^24, ...), see firmware/FIXED_POINT.md.
 * Parameters cross as micro-units (value * 10^6, int64) and are converted and range-checked once,
 * in jfw_configure(); a rejected field is reported by index (jfw_param_name() names it).
 *
 * Call sequence: jfw_init() -> jfw_configure() -> jfw_step() once per control period.
 * Errors are returned as values (jfw_err_t); the library never exits, allocates or blocks.
 *
 * This header is also parsed by cffi (host/control/fw.py) after `gcc -E -P -DJFW_CDEF`: keep it to
 * plain declarations, integer #defines and enums with explicit values (jfw_param_index_t, expanded
 * from jfw_params.def, counts from 0 in table order).
 */
#ifndef JOINTFW_H
#define JOINTFW_H

#ifndef JFW_CDEF
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#endif

#define JFW_API_VERSION 8            /* 2: limits and watchdog fields appended (issue 5);
                                        3: e2e_policy appended, watchdog defaults (issue 9);
                                        4: jfw_outputs_t.vs_iterations appended (issue 12);
                                        5: mode PD_VS_DOB, parameters dob_l_per_s, dob_bw_rad_s (issue 11);
                                        6: parameter trace_period_periods appended (issue 20);
                                        7: TRACE carries the step's torsion and observer torque (issue 22);
                                        8: authenticated frames, jfw_node_config_t.keys (issue 23) */
#define JFW_PARAM_SCALE 1000000      /* parameters are int64 value * 10^6 ("micro-units") */
#define JFW_MAX_DELAY 8              /* largest actuation_delay_periods */
#define JFW_VS_MAX_ITER 40           /* the virtual sensor's cap on Newton/bisection iterations per
                                        step (bisection alone halves 2^30 in 31 steps) */

/* One error enum for the whole driver: 0 = OK; 1xx parameters, 2xx inputs and frames,
 * 3xx runtime faults (310-339 are kept for the watchdog, E2E protection and limits). */
typedef enum {
    JFW_OK = 0,
    JFW_E_PARAM_RANGE = 101,        /* a field is outside its allowed range            */
    JFW_E_PARAM_NOT_INTEGER = 102,  /* an integer field (counts, periods) has a fraction */
    JFW_E_PARAM_DERIVED = 103,      /* a derived constant (L Ts, PLL gains, x_sat...) would overflow its format */
    JFW_E_PARAM_INDEX = 104,        /* no parameter with this index                     */
    JFW_E_PARAM_FILE = 105,         /* the port could not load the parameter block (reset: the old one is kept) */
    JFW_E_PARAM_STORE = 106,        /* the port could not store the held block (PARAM STORE): no storage,
                                       an I/O error, or a block that would not load back */
    JFW_E_INPUT_NULL = 201,         /* a NULL pointer was passed                        */
    JFW_E_INPUT_MODE = 202,         /* mode is not FF_ONLY, PD, PD_VS or PD_VS_DOB      */
    JFW_E_INPUT_ENC_RANGE = 203,    /* encoder count outside the +-127 rad angle format */
    JFW_E_INPUT_RANGE = 204,        /* a setpoint outside its range or format (host side: NaN/inf) */
    JFW_E_INPUT_SEQUENCE = 205,     /* lockstep: a SYNC whose cycle_index does not follow the last one */
    JFW_E_AUTH = 206,               /* a frame failed its authentication (MAC or freshness): dropped */
    JFW_E_NOT_CONFIGURED = 301,     /* jfw_step before a successful jfw_configure       */
    JFW_E_FAULT_ACTIVE = 302,       /* the joint is in fault: torque is off until jfw_clear_fault */
    JFW_E_WATCHDOG_SYNC = 310,      /* no valid SYNC for wd_sync_timeout_periods periods       */
    JFW_E_WATCHDOG_ENCODER = 311,   /* no valid ENCODER for wd_encoder_timeout_periods periods */
    JFW_E_WATCHDOG_SETPOINT = 312,  /* no valid SETPOINT for wd_setpoint_timeout_periods periods */
    JFW_E_E2E_COUNTER = 320,        /* E2E: counter jumped by more than max_delta (several frames
                                       lost in a row), or max_errors repeated/out-of-sequence frames */
    JFW_E_E2E_CRC = 321,            /* E2E: max_errors consecutive frames with a wrong CRC       */
    JFW_E_LIMIT_POSITION = 330,     /* theta outside [theta_min_rad, theta_max_rad]             */
    JFW_E_LIMIT_VELOCITY = 331      /* |omega| > vel_max_rad_s                                  */
} jfw_err_t;

typedef enum {
    JFW_MODE_FF_ONLY = 0,   /* u = tau_ff                                       */
    JFW_MODE_PD = 1,        /* (26): u = Kp e + Kd de + tau_ff                  */
    JFW_MODE_PD_VS = 2,     /* (27) with (17): u = Kp (e + D~) + Kd de + tau_ff */
    JFW_MODE_PD_VS_DOB = 3  /* issue 11: PD_VS with Kp + J w_c^2, Kd + 2 J w_c, + d^ (dob.c) */
} jfw_mode_t;

typedef enum {
    JFW_STATUS_UNCONFIGURED = 0,
    JFW_STATUS_READY = 1,      /* configured, estimators not started yet */
    JFW_STATUS_RUNNING = 2,
    JFW_STATUS_FAULT = 3       /* torque off, latched */
} jfw_status_t;

/* Parameter block as it crosses the seam: each field = value in its unit * 10^6, rounded.
 * The order is the parameter index used by jfw_param_set()/jfw_param_name() (and on the bus).
 * Fields 0-20 and 28-29 are the control parameters (host JointControlParams, no defaults); fields
 * 21-26 are the limits and watchdog timeouts (issue 5), 27 the E2E policy (issue 9); 21-27 have
 * defaults (jfw_params_defaults()); 28-29 (dob_l_per_s, dob_bw_rad_s, issue 11)
 * are appended to keep the indices, and 30 (trace_period_periods, issue 20: the node's TRACE
 * stream, with a default) after them.
 * The table (name, unit, range, integer, default, TOML key) is include/jfw_params.def, once:
 * the struct, the index enum and params.c's table are expanded from it. */
#define JFW_M 1000000LL              /* micro-units per unit, for the ranges in jfw_params.def */
#define JFW_NO_DEFAULT (-9223372036854775807LL - 1)   /* jfw_params.def: the field has no default */
#define JFW_N_CONTROL_PARAMS 23      /* fields without a default: host JointControlParams */
typedef enum {
#define JFW_PARAM(name, unit, min_micro, max_micro, integer, default_micro, toml_key) JFW_PARAM_##name,
#include "jfw_params.def"
#undef JFW_PARAM
    JFW_N_PARAMS                     /* 31 */
} jfw_param_index_t;
typedef struct {
#define JFW_PARAM(name, unit, min_micro, max_micro, integer, default_micro, toml_key) int64_t name;
#include "jfw_params.def"
#undef JFW_PARAM
} jfw_params_t;

/* The input streams the watchdog supervises, in the order of JFW_E_WATCHDOG_* (310 + stream). */
typedef enum {
    JFW_STREAM_SYNC = 0,
    JFW_STREAM_ENCODER = 1,
    JFW_STREAM_SETPOINT = 2
} jfw_stream_t;
#define JFW_N_STREAMS 3
#define JFW_STREAM_MASK_ALL 7        /* bit s = stream s */

/* The converted parameters and the constants derived from them (formats in the names). */
typedef struct {
    int32_t ts_q36;              /* Ts, s                                          */
    int64_t rad_per_count_q48;   /* 2 pi / counts_per_rev, rad                     */
    int32_t count_max;           /* |enc_count| limit that keeps theta within +-127 rad */
    int32_t pll_g1_q30;          /* Ts 2 bw, unitless                              */
    int32_t pll_g2_q16;          /* Ts bw^2, 1/s                                   */
    int32_t pll_kp_q16;          /* 2 bw, 1/s (the PD's velocity: vel + 2 bw e)    */
    int32_t kp_q20;              /* Nm/rad                                         */
    int32_t kd_q20;              /* Nm s/rad                                       */
    int32_t l_q16;               /* 1/s                                            */
    int32_t j_q24;               /* kg m^2                                         */
    int32_t fc_q16, fs_q16;      /* Nm                                             */
    int32_t b_q16;               /* Nm s/rad                                       */
    int32_t mu_q24;              /* unitless                                       */
    int32_t stribeck_lc_q24;     /* -mu log2 V: log2 of V^-mu                       */
    int32_t gamma_log2e_q16;     /* gamma log2(e), s/rad: exp(-gamma w) = 2^(-this w) */
    int32_t k1_q16;              /* Nm/deg                                         */
    int32_t k3_q12;              /* Nm/deg^3                                       */
    int32_t w_q24, one_minus_w_q24;
    int32_t psi_q16, xi_q16;
    int32_t eta_q24;
    int32_t x_sat_q28;           /* (psi+xi)^(-1/eta), deg                         */
    int64_t inv_k1w_q44;         /* ceil(2^60 / (k1 w in Q16)): 1/(k1 w), deg/Nm, the
                                    virtual sensor's bracket without a division    */
    int64_t k1w_x4_q16;          /* 4 k1 w, Nm: a torque step beyond it puts the bracket's
                                    far end at the +-2 deg limit                   */
    int32_t tau_max_q16;         /* Nm                                             */
    int32_t delay;               /* periods                                        */
    int32_t omega_max_q22;       /* |omega| limit, rad/s                           */
    int32_t theta_min_q24;       /* motor angle window, rad                        */
    int32_t theta_max_q24;
    uint16_t wd_timeout_periods[JFW_N_STREAMS]; /* per jfw_stream_t, >= 1           */
    int32_t dob_l_q16;           /* L_d of the disturbance observer, 1/s           */
    int32_t kp_dob_q20;          /* PD_VS_DOB's Kp + J w_c^2, Nm/rad               */
    int32_t kd_dob_q20;          /* PD_VS_DOB's Kd + 2 J w_c, Nm s/rad             */
    uint8_t eta_is_1p5;          /* eta is exactly 1.5 (Table II): |x|^eta as |x| sqrt|x| */
    uint8_t mu_is_m2;            /* mu is exactly -2 (Table II): V^-mu |w|^mu as (V/|w|)^2  */
    uint32_t stribeck_c_m;       /* mu = -2: V sqrt(log2 e) = c_m 2^(62 - stribeck_k_sh), c_m
                                    in [2^31, 2^32)                                */
    int32_t stribeck_k_sh;       /* mu = -2: V sqrt(log2 e) / |w| in Q29 is c_m 2^63/m >>
                                    (this - n) for |w| = m 2^-(22+n), m in [2^31, 2^32) */
    int32_t stribeck_w0_q22;     /* mu = -2: V / sqrt(32 ln 2), rad/s: below it exp(-(V/w)^2)
                                    < 2^-32, 0 in Q30                              */
} jfw_config_t;

/* what the virtual sensor's last solve evaluated at the state (D~_{k-1}, x) and the next solve
 * starts from (issue 12 item 4): its torque for the entry check and k3 D^2, k3 x^2 for the first
 * iteration's F' and F''; all 0 at the zero state */
typedef struct {
    int64_t tau_q16;             /* w alpha(D~_{k-1}) + (1-w) beta(x), Nm          */
    int64_t k3d2_q14;            /* k3 D~_{k-1}^2, Nm/deg                          */
    int64_t k3x2_q14;            /* k3 x^2, Nm/deg                                 */
} jfw_vs_kept_t;

typedef struct {
    int64_t pll_pos_q40;         /* PLL position, rad                              */
    int64_t pll_vel_q40;         /* PLL velocity, rad/s                            */
    int32_t pll_vel_q22;         /* pll_vel_q40 rounded to Q22 and saturated, rad/s: the next
                                    prediction's velocity without its rounding again */
    int64_t p_obs_q40;           /* generalized momentum estimate p~, N m s (10)   */
    int32_t omega_prev_q22;      /* omega_obs_{k-1}, rad/s                         */
    int32_t r_prev_q16;          /* r_{k-1}, Nm                                    */
    int32_t delta_prev_q28;      /* D~_{k-1}, deg                                  */
    int32_t x_q28;               /* hysteresis state x, deg (16)                   */
    jfw_vs_kept_t vs_kept;       /* the virtual sensor's torque and k3 D^2, k3 x^2 at the state:
                                    its entry check and first iteration without an evaluation */
    int32_t u_hist_q16[JFW_MAX_DELAY + 1]; /* u_hist[i] = u_{k-1-i}, Nm            */
    int32_t tff_hist_q16[JFW_MAX_DELAY + 1]; /* the host's tau_ff beside u_hist, Nm  */
    int64_t dob_p_q40;           /* disturbance observer: momentum of the tracking error, N m s */
    int32_t dob_prev_q16;        /* d^_{k-1}, Nm                                   */
    uint8_t dob_active;          /* the observer ran in the last step (PD_VS_DOB)  */
    uint8_t started;
} jfw_state_t;

typedef struct {
    int32_t enc_count;           /* c_k, counts                                    */
    int32_t pos_ref_q24;         /* theta_r or q_r, rad                            */
    int32_t vel_ref_q22;         /* rad/s                                          */
    int32_t tau_ff_q16;          /* Nm                                             */
    uint8_t mode;                /* jfw_mode_t                                     */
} jfw_inputs_t;

typedef struct {
    int32_t tau_cmd_q16;         /* saturated u_k, Nm                              */
    int32_t theta_q24;           /* rad                                            */
    int32_t omega_q22;           /* rad/s                                          */
    int32_t tau_obs_q16;         /* observer residual r_k, Nm                      */
    int32_t torsion_q28;         /* virtual-sensor D~_k, deg                       */
    uint8_t saturated;
    uint8_t status;              /* jfw_status_t after the step                    */
    uint8_t vs_iterations;       /* iterations of the virtual sensor's bracketed Newton solve
                                    of eq. (13) in this step (0: dtau = 0), <= JFW_VS_MAX_ITER;
                                    the step's worst-case cost follows it (issue 12)  */
} jfw_outputs_t;

typedef struct {
    jfw_config_t cfg;
    jfw_state_t st;
    uint8_t status;              /* jfw_status_t                                   */
    uint8_t configured;          /* cfg holds a block that passed jfw_params_load  */
    int32_t last_error;          /* jfw_err_t of the last failed call; in FAULT the fault's cause */
    /* watchdog (jfw_wd_*): consecutive control periods without a valid frame, per stream */
    uint16_t wd_missed_periods[JFW_N_STREAMS];
    uint8_t wd_armed_mask;       /* streams supervised (bit s = jfw_stream_t s)    */
    uint8_t wd_fed_mask;         /* streams fed since the last jfw_wd_tick         */
} jfw_joint_t;

/* Puts the joint in UNCONFIGURED with zero state. */
void jfw_init(jfw_joint_t *j);

/* Converts and checks a raw block into cfg (nothing else touched). On error *bad_field (if not
 * NULL) is the index of the offending field, -1 if none applies. */
jfw_err_t jfw_params_load(jfw_config_t *cfg, const jfw_params_t *p, int32_t *bad_field);

/* jfw_params_load into the joint and, if it succeeds, resets the state (status READY). A failed
 * call leaves the joint's configuration and state as they were. */
jfw_err_t jfw_configure(jfw_joint_t *j, const jfw_params_t *p, int32_t *bad_field);

/* Writes one field of a raw block by index (for parameter writes over the bus); no checks of
 * the value here, they happen in jfw_params_load. */
jfw_err_t jfw_param_set(jfw_params_t *p, int32_t index, int64_t value_micro);
jfw_err_t jfw_param_get(const jfw_params_t *p, int32_t index, int64_t *value_micro);
const char *jfw_param_name(int32_t index);   /* NULL for an unknown index */

/* Allowed range of a field in micro-units (inclusive); derived limits are checked on top. */
jfw_err_t jfw_param_range(int32_t index, int64_t *min_micro, int64_t *max_micro);

/* The default of a field (micro-units): true for the fields that have one (21..27: limits,
 * watchdog, E2E policy), false (and *value_micro untouched) for the control parameters and unknown indices. */
bool jfw_param_default(int32_t index, int64_t *value_micro);
/* Writes the default into every field that has one; the control parameters are not touched.
 * Call it on a block before filling it, so that a block without the issue-5 fields still loads. */
void jfw_params_defaults(jfw_params_t *p);

/* CRC-32/IEEE 802.3 (zlib's crc32: reflected poly 0xEDB88320, init and final xor 0xFFFFFFFF) of
 * the block: the int64 micro-unit values of indices 0..JFW_N_PARAMS-1, each as 8 little-endian
 * bytes (HEARTBEAT hb_param_crc32). 0 for NULL. */
uint32_t jfw_params_crc32(const jfw_params_t *p);

/* Restart the estimators and the command history (status READY); keeps the configuration. */
jfw_err_t jfw_reset(jfw_joint_t *j);

/* Latch a fault (torque off) with an error code; jfw_clear_fault() resets and re-arms. */
void jfw_fault(jfw_joint_t *j, int32_t code);
jfw_err_t jfw_clear_fault(jfw_joint_t *j);

/* One control period (ARCHITECTURE.md "The joint step"). On an input error the state is not
 * touched and out->tau_cmd_q16 = 0; in fault out->tau_cmd_q16 = 0 and JFW_E_FAULT_ACTIVE.
 * Setpoints outside the limits (pos_ref outside [theta_min, theta_max], |vel_ref| > vel_max) are
 * input errors (JFW_E_INPUT_RANGE). Limits on the measured state: theta_k outside the window
 * -> JFW_E_LIMIT_POSITION, |omega_k| > vel_max -> JFW_E_LIMIT_VELOCITY; both latch the fault
 * (jfw_fault), out->tau_cmd_q16 = 0, out->theta_q24 / omega_q22 carry the offending values. */
jfw_err_t jfw_step(jfw_joint_t *j, const jfw_inputs_t *in, jfw_outputs_t *out);

/* jfw_step's own input checks, for a port that receives the inputs in separate frames and checks
 * each before it takes it (the joint must be configured): an encoder count beyond count_max ->
 * JFW_E_INPUT_ENC_RANGE; a mode > PD_VS_DOB -> JFW_E_INPUT_MODE; pos_ref outside the window or
 * |vel_ref| > vel_max -> JFW_E_INPUT_RANGE. Nothing is changed. */
jfw_err_t jfw_check_encoder(const jfw_joint_t *j, int32_t enc_count);
jfw_err_t jfw_check_setpoint(const jfw_joint_t *j, int32_t pos_ref_q24, int32_t vel_ref_q22, uint8_t mode);

/* --- watchdog of the input streams (issue 5) ---------------------------------------------------
 * Counts, per armed stream, the consecutive control periods in which no valid frame was fed:
 * the N-th such period (N = wd_*_timeout_periods) latches the fault 310 + stream; N - 1 does not.
 * Frames fed between two ticks count for the next tick. jfw_configure and jfw_init disarm every
 * stream; jfw_reset and jfw_clear_fault keep the armed streams and restart their counts (so a
 * cleared fault re-arms: with the stream still silent it trips again N periods later). */

/* Supervise the streams in mask (bit s = jfw_stream_t s; others are disarmed) from now, counts
 * at 0. The port arms when it enters operational (e.g. without SYNC in paced mode).
 * JFW_E_NOT_CONFIGURED before jfw_configure, JFW_E_INPUT_RANGE for bits beyond the streams. */
jfw_err_t jfw_wd_arm(jfw_joint_t *j, uint32_t stream_mask);
/* A valid frame (E2E accepted, decoded, in range) of stream s arrived. JFW_E_INPUT_RANGE for an
 * unknown stream. Feeding a disarmed stream is allowed and has no effect. */
jfw_err_t jfw_wd_feed(jfw_joint_t *j, uint32_t stream);
/* Once per control period. Returns the 31x code on the one tick that latches the fault (the
 * port sends its EMCY then), JFW_OK otherwise: also while in fault (nothing is counted there)
 * and when unconfigured. Several streams expiring in the same tick: the lowest stream's code. */
jfw_err_t jfw_wd_tick(jfw_joint_t *j);

#endif /* JOINTFW_H */
