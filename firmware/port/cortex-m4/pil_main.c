/* pil_main.c - the Cortex-M4 port's application for processor-in-the-loop (issue 12): it runs
 * the core's step (and its blocks) on vectors recorded on the build machine and returns every
 * output, with the cost of each step measured on the board's period timer.
 *
 * The vector stream (host/pil/vectors.py writes and reads it; little-endian 32-bit words, an
 * int64 as two words, low first):
 *   in:  magic PIL_MAGIC, n_cases, then per case its kind and body:
 *     PIL_CALIB  n_loops                      out: kind, n_loops, ticks of a 2-instruction loop
 *                                                  run n_loops times, ticks of PIL_CALIB_REPS
 *                                                  empty measured calls (the measurement's cost)
 *     PIL_STEP   n_joints, n_steps, reps, period_us, n_joints x jfw_params_t (JFW_N_PARAMS int64),
 *                then per step n_joints x (enc_count, pos_ref_q24, vel_ref_q22, tau_ff_q16, mode)
 *                                             out: kind, n_joints, n_steps, reps, then per joint
 *                                                  jfw_configure's error, then per step and
 *                                                  joint PIL_STEP_OUT_WORDS (below)
 *     PIL_BLOCK  block id, n_calls, jfw_params_t, n_calls x the block's input words
 *                                             out: kind, id, n_calls, n_in, n_out, load error,
 *                                                  sizeof(jfw_config_t) / 4, the jfw_config_t,
 *                                                  n_calls x the block's output words
 *     PIL_NODE   node_id, n_events, flags (PIL_NODE_AUTH: then 4 words of drive key, 4 of cycle
 *                key and the session seed, the node authenticates; PIL_NODE_BOARD: the node has a board; PIL_NODE_GROUPED:
 *                layout 2), then per event: type, now_us (int64), with a board the encoder reads
 *                the event answers (n, then n x (valid, count)), and for PIL_EV_RX the frame
 *                (can_id, len, fd, 16 data words)
 *                                             out: kind, node_id, n_events, flags, jfw_node_init's
 *                                                  error, then per event: the outbox's frame
 *                                                  count, the ticks of the call, the frames, and
 *                                                  with a board the cycle of each encoder read
 *                                                  (n, n x k) and each torque written (n, n x
 *                                                  (k, tau_cmd_q16))
 *                The node layer as a port drives it (port/linux/main.c's order): PIL_EV_BOOT boots
 *                the block that follows its time (JFW_N_PARAMS int64) with jfw_node_boot;
 *                PIL_EV_RX is jfw_node_rx then jfw_node_process, PIL_EV_PROCESS jfw_node_process
 *                alone; the outbox after each event is its answer (after a boot it stays for the
 *                next event, as the Linux port sends it with its next wake-up). A STORE or RESET_NODE request
 *                is answered by no storage (the recorded sessions have none).
 * One control period per step: the step waits for the period timer (SysTick), then runs each
 * joint's jfw_step `reps` times from the same state (the state is restored before each) between
 * two stamps, so the stamp's resolution (40 instructions on the emulated board) is divided by
 * reps; the last run's outputs are kept. A step whose measurement saw a timer interrupt (the
 * period overran) reports PIL_TICKS_INVALID. */
#include <stdint.h>
#include <string.h>

#include "blocks.h"
#include "board.h"
#include "jfw_node.h"
#include "jointfw.h"

#define PIL_MAGIC 0x314C4950u                 /* "PIL1" */
#define PIL_CALIB 3u
#define PIL_STEP 1u
#define PIL_BLOCK 2u
#define PIL_NODE 4u
#define PIL_NODE_BOARD 1u
#define PIL_NODE_GROUPED 2u
#define PIL_NODE_AUTH 4u                      /* keys follow the header: the node authenticates */
#define PIL_MAX_IO 8u                         /* board calls recorded per event */
#define PIL_EV_BOOT 0u
#define PIL_EV_RX 1u
#define PIL_EV_PROCESS 2u
#define PIL_FRAME_WORDS (3u + JFW_FRAME_MAX_DATA / 4u)
#define PIL_CALIB_REPS 1024u
#define PIL_MAX_JOINTS 8u
#define PIL_TICKS_INVALID 0xFFFFFFFFu
#define PIL_STEP_IN_WORDS 5u
/* err, tau_cmd, theta, omega, tau_obs, torsion, saturated, status, vs_iterations, ticks */
#define PIL_STEP_OUT_WORDS 10u
#define PIL_BLOCK_MAX_WORDS 8u

enum { PIL_OK = 0, PIL_E_IO = 2, PIL_E_MAGIC = 3, PIL_E_FORMAT = 4, PIL_E_TIMER = 5 };

typedef jfw_err_t (*step_fn_t)(jfw_joint_t *j, const jfw_inputs_t *in, jfw_outputs_t *out);

static int read_words(uint32_t *w, size_t n)
{
    return board_read(w, n * sizeof *w) == n * sizeof *w ? 0 : -1;
}

static int write_words(const uint32_t *w, size_t n)
{
    return board_write(w, n * sizeof *w);
}

static int read_params(jfw_params_t *p)
{
    uint32_t w[2u * JFW_N_PARAMS];
    if (read_words(w, 2u * JFW_N_PARAMS) != 0) {
        return -1;
    }
    for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
        uint64_t v = (uint64_t)w[2 * i] | ((uint64_t)w[2 * i + 1] << 32);
        (void)jfw_param_set(p, i, (int64_t)v);
    }
    return 0;
}

/* the empty step of the calibration: what the measurement costs without jfw_step */
__attribute__((noinline)) static jfw_err_t null_step(jfw_joint_t *j, const jfw_inputs_t *in, jfw_outputs_t *out)
{
    (void)j;
    (void)in;
    (void)out;
    return JFW_OK;
}

/* reps runs of fn from *saved (restored before each) between two stamps: the ticks, or
 * PIL_TICKS_INVALID if the period timer interrupted (its count moved) */
__attribute__((noinline)) static uint32_t measure(step_fn_t fn, const jfw_joint_t *saved, jfw_joint_t *work,
                                                  const jfw_inputs_t *in, jfw_outputs_t *out, uint32_t reps,
                                                  jfw_err_t *err)
{
    uint32_t p0 = board_periods();
    uint32_t t0 = board_stamp();
    jfw_err_t e = JFW_OK;
    for (uint32_t r = 0; r < reps; r++) {
        memcpy(work, saved, sizeof *work);
        e = fn(work, in, out);
    }
    uint32_t t1 = board_stamp();
    *err = e;
    if (board_periods() != p0) {
        return PIL_TICKS_INVALID;
    }
    uint32_t m = board_stamp_modulus();
    return (t1 + m - t0) % m;
}

static int run_calib(void)
{
    uint32_t n;
    if (read_words(&n, 1) != 0) {
        return PIL_E_FORMAT;
    }
    if (board_period_start(1000u) != 0) {
        return PIL_E_TIMER;
    }
    board_wait_period();
    uint32_t p0 = board_periods();
    uint32_t t0 = board_stamp();
    uint32_t c = n;
#if defined(__arm__)
    __asm volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(c) : : "cc");
#else
    for (volatile uint32_t v = c; v != 0u; v = v - 1u) {
    }
#endif
    uint32_t t1 = board_stamp();
    uint32_t m = board_stamp_modulus();
    uint32_t loop_ticks = board_periods() == p0 ? (t1 + m - t0) % m : PIL_TICKS_INVALID;
    static jfw_joint_t saved, work;
    jfw_inputs_t in = {0};
    jfw_outputs_t out;
    jfw_err_t e;
    board_wait_period();
    uint32_t empty_ticks = measure(null_step, &saved, &work, &in, &out, PIL_CALIB_REPS, &e);
    uint32_t o[4] = {PIL_CALIB, n, loop_ticks, empty_ticks};
    return write_words(o, 4) == 0 ? PIL_OK : PIL_E_IO;
}

static int run_steps(void)
{
    uint32_t h[4];
    if (read_words(h, 4) != 0) {
        return PIL_E_FORMAT;
    }
    uint32_t nj = h[0], n = h[1], reps = h[2], period_us = h[3];
    if (nj == 0u || nj > PIL_MAX_JOINTS || reps == 0u) {
        return PIL_E_FORMAT;
    }
    static jfw_joint_t joint[PIL_MAX_JOINTS], work;
    uint32_t o[4u + PIL_MAX_JOINTS] = {PIL_STEP, nj, n, reps};
    for (uint32_t j = 0; j < nj; j++) {
        jfw_params_t p;
        memset(&p, 0, sizeof p);
        if (read_params(&p) != 0) {
            return PIL_E_FORMAT;
        }
        int32_t bad;
        jfw_init(&joint[j]);
        o[4u + j] = (uint32_t)jfw_configure(&joint[j], &p, &bad);
    }
    if (write_words(o, 4u + nj) != 0) {
        return PIL_E_IO;
    }
    if (board_period_start(period_us) != 0) {
        return PIL_E_TIMER;
    }
    for (uint32_t k = 0; k < n; k++) {
        uint32_t w[PIL_MAX_JOINTS * PIL_STEP_IN_WORDS];
        if (read_words(w, nj * PIL_STEP_IN_WORDS) != 0) {
            return PIL_E_FORMAT;
        }
        uint32_t r[PIL_MAX_JOINTS * PIL_STEP_OUT_WORDS];
        board_wait_period();
        for (uint32_t j = 0; j < nj; j++) {
            const uint32_t *wi = &w[j * PIL_STEP_IN_WORDS];
            jfw_inputs_t in = {(int32_t)wi[0], (int32_t)wi[1], (int32_t)wi[2], (int32_t)wi[3], (uint8_t)wi[4]};
            jfw_outputs_t out;
            jfw_err_t e;
            uint32_t ticks = measure(jfw_step, &joint[j], &work, &in, &out, reps, &e);
            memcpy(&joint[j], &work, sizeof work);
            uint32_t *ro = &r[j * PIL_STEP_OUT_WORDS];
            ro[0] = (uint32_t)e;
            ro[1] = (uint32_t)out.tau_cmd_q16;
            ro[2] = (uint32_t)out.theta_q24;
            ro[3] = (uint32_t)out.omega_q22;
            ro[4] = (uint32_t)out.tau_obs_q16;
            ro[5] = (uint32_t)out.torsion_q28;
            ro[6] = out.saturated;
            ro[7] = out.status;
            ro[8] = out.vs_iterations;
            ro[9] = ticks;
        }
        if (write_words(r, nj * PIL_STEP_OUT_WORDS) != 0) {
            return PIL_E_IO;
        }
    }
    return PIL_OK;
}

/* --- the blocks of core/blocks.h, one call per vector -------------------------------------------- */

typedef struct {
    uint8_t n_in, n_out;
} block_shape_t;

/* index = block id (host/pil/vectors.py BLOCKS names them in this order) */
static const block_shape_t BLOCK_SHAPES[] = {
    {0, 0},   /* 0: none */
    {1, 2},   /* 1 enc_theta_q40: count -> int64 */
    {1, 2},   /* 2 pll (state): count -> omega_obs, omega_pd */
    {1, 1},   /* 3 sigmoid_q30: omega -> s */
    {1, 1},   /* 4 stribeck_exp_q30: omega -> e */
    {1, 1},   /* 5 friction_q16: omega -> f */
    {2, 1},   /* 6 observer (state): omega, u_applied -> r */
    {2, 2},   /* 7 alpha_q16: int64 d -> int64 */
    {1, 4},   /* 8 vs (state): r -> D, x, delta, iterations */
    {7, 2},   /* 9 control_law: mode, pos_ref, theta, vel_ref, omega, torsion, tau_ff -> u, sat */
    {3, 1},   /* 10 q_log2_q24: uint64 v, frac -> l */
    {2, 2},   /* 11 q_exp2_q24: y, out_frac -> int64 */
    {2, 2},   /* 12 q_pow_abs_q30: x, eta -> int64 */
    {2, 1},   /* 13 q_sadd */
    {2, 1},   /* 14 q_ssub */
    {3, 1},   /* 15 q_smul: a, b, s */
    {1, 1},   /* 16 q_sabs */
    {1, 1},   /* 17 q_sneg */
    {4, 1},   /* 18 dob (state): omega, vel_ref, u_applied, tau_ff_applied -> d^ (issue 11) */
    {1, 2},   /* 19 q_pow15_abs_q30: x -> int64 (eta = 1.5, issue 12 item 4) */
    {1, 1},   /* 20 q_recip_u32: d -> 2^63/d (issue 12 item 4, fourth round) */
    {3, 1},   /* 21 q_udiv_u64_u32_soft: uint64 n, d -> n / d (issue 12 item 4, fifth round) */
    {4, 2},   /* 22 q_div_s64_32bit: int64 num, int64 den -> int64 num / den (the same) */
};
#define N_BLOCKS (sizeof BLOCK_SHAPES / sizeof BLOCK_SHAPES[0])

static void put64(uint32_t *o, int64_t v)
{
    o[0] = (uint32_t)((uint64_t)v & 0xFFFFFFFFu);
    o[1] = (uint32_t)((uint64_t)v >> 32);
}

static int64_t get64(const uint32_t *w)
{
    return (int64_t)((uint64_t)w[0] | ((uint64_t)w[1] << 32));
}

typedef struct {
    jfw_state_t st;
    int32_t x, delta;
} block_state_t;

static void call_block(uint32_t id, const jfw_config_t *c, block_state_t *s, const uint32_t *w, uint32_t *o)
{
    int32_t a = (int32_t)w[0];
    switch (id) {
    case 1u:
        put64(o, jfw_enc_theta_q40(c, a));
        break;
    case 2u: {
        int32_t pd;
        o[0] = (uint32_t)jfw_pll_update(c, &s->st, jfw_enc_theta_q40(c, a), &pd);
        o[1] = (uint32_t)pd;
        s->st.started = 1;
        break;
    }
    case 3u:
        o[0] = (uint32_t)jfw_sigmoid_q30(c, a);
        break;
    case 4u:
        o[0] = (uint32_t)jfw_stribeck_exp_q30(c, a);
        break;
    case 5u:
        o[0] = (uint32_t)jfw_friction_q16(c, a);
        break;
    case 6u: {
        s->st.u_hist_q16[c->delay] = (int32_t)w[1];
        int32_t r = jfw_observer_update(c, &s->st, a);
        s->st.started = 1;
        s->st.omega_prev_q22 = a;
        s->st.r_prev_q16 = r;
        o[0] = (uint32_t)r;
        break;
    }
    case 7u:
        put64(o, jfw_alpha_q16(c, get64(w)));
        break;
    case 8u: {
        uint8_t it;
        o[0] = (uint32_t)jfw_vs_update_iter(c, &s->x, &s->delta, a, &it, NULL);
        o[1] = (uint32_t)s->x;
        o[2] = (uint32_t)s->delta;
        o[3] = it;
        break;
    }
    case 9u: {
        uint8_t sat;
        o[0] = (uint32_t)jfw_control_law(c, (uint8_t)w[0], (int32_t)w[1], (int32_t)w[2], (int32_t)w[3],
                                         (int32_t)w[4], (int32_t)w[5], (int32_t)w[6], &sat);
        o[1] = sat;
        break;
    }
    case 10u:
        o[0] = (uint32_t)jfw_q_log2_q24((uint64_t)get64(w), w[2]);
        break;
    case 11u:
        put64(o, jfw_q_exp2_q24(a, w[1]));
        break;
    case 12u:
        put64(o, jfw_q_pow_abs_q30(a, (int32_t)w[1]));
        break;
    case 13u:
        o[0] = (uint32_t)jfw_q_sadd(a, (int32_t)w[1]);
        break;
    case 14u:
        o[0] = (uint32_t)jfw_q_ssub(a, (int32_t)w[1]);
        break;
    case 15u:
        o[0] = (uint32_t)jfw_q_smul(a, (int32_t)w[1], w[2]);
        break;
    case 16u:
        o[0] = (uint32_t)jfw_q_sabs(a);
        break;
    case 17u:
        o[0] = (uint32_t)jfw_q_sneg(a);
        break;
    case 18u: {
        s->st.u_hist_q16[c->delay] = (int32_t)w[2];
        s->st.tff_hist_q16[c->delay] = (int32_t)w[3];
        int32_t d = jfw_dob_update(c, &s->st, a, (int32_t)w[1]);
        s->st.dob_prev_q16 = d;
        o[0] = (uint32_t)d;
        break;
    }
    case 19u:
        put64(o, jfw_q_pow15_abs_q30(a));
        break;
    case 20u:
        o[0] = jfw_q_recip_u32(w[0]);
        break;
    case 21u:
        o[0] = jfw_q_udiv_u64_u32_soft(((uint64_t)w[1] << 32) | w[0], w[2]);
        break;
    case 22u:
        put64(o, jfw_q_div_s64_32bit(get64(w), get64(w + 2)));
        break;
    default:
        break;
    }
}

static int run_block(void)
{
    uint32_t h[2];
    if (read_words(h, 2) != 0) {
        return PIL_E_FORMAT;
    }
    uint32_t id = h[0], n = h[1];
    if (id == 0u || id >= N_BLOCKS) {
        return PIL_E_FORMAT;
    }
    jfw_params_t p;
    memset(&p, 0, sizeof p);
    if (read_params(&p) != 0) {
        return PIL_E_FORMAT;
    }
    static jfw_config_t cfg;
    memset(&cfg, 0, sizeof cfg);
    int32_t bad;
    jfw_err_t e = jfw_params_load(&cfg, &p, &bad);
    uint32_t n_in = BLOCK_SHAPES[id].n_in, n_out = BLOCK_SHAPES[id].n_out;
    uint32_t o[7] = {PIL_BLOCK, id, n, n_in, n_out, (uint32_t)e, (uint32_t)(sizeof cfg / 4u)};
    if (write_words(o, 7) != 0 || write_words((const uint32_t *)(const void *)&cfg, sizeof cfg / 4u) != 0) {
        return PIL_E_IO;
    }
    static block_state_t s;
    memset(&s, 0, sizeof s);
    for (uint32_t k = 0; k < n; k++) {
        uint32_t w[PIL_BLOCK_MAX_WORDS] = {0}, r[PIL_BLOCK_MAX_WORDS] = {0};
        if (read_words(w, n_in) != 0) {
            return PIL_E_FORMAT;
        }
        call_block(id, &cfg, &s, w, r);
        if (write_words(r, n_out) != 0) {
            return PIL_E_IO;
        }
    }
    return PIL_OK;
}

/* --- the node layer, one recorded event per period ---------------------------------------------- */

/* the outbox after an event; after a boot it is left for the next event (the port sends it
 * with the first frames of its next wake-up, as host/hil/virtual.py does) */
static int write_outbox(jfw_node_t *node, uint32_t ticks, int keep)
{
    const jfw_frame_t *out = NULL;
    const int count = jfw_node_outbox(node, &out);
    uint32_t h[2] = {keep ? 0u : (uint32_t)count, ticks};
    if (keep) {
        return write_words(h, 2);
    }
    if (write_words(h, 2) != 0) {
        return -1;
    }
    for (int i = 0; i < count; i++) {
        const jfw_frame_t *f = &out[i];
        uint32_t w[PIL_FRAME_WORDS] = {f->can_id, f->len, f->fd};
        memcpy(&w[3], f->data, JFW_FRAME_MAX_DATA);
        if (write_words(w, PIL_FRAME_WORDS) != 0) {
            return -1;
        }
    }
    jfw_node_outbox_done(node, 0u);
    return 0;
}

/* The image has no parameter storage: a STORE is answered STORAGE_ERROR (EMCY 106), a RESET_NODE
 * keeps the block held (EMCY 105), as a board without flash would answer. */
static jfw_err_t no_store(void *ctx, const jfw_params_t *block, uint32_t *detail)
{
    (void)ctx;
    (void)block;
    (void)detail;
    return JFW_E_PARAM_STORE;
}

static jfw_err_t no_load(void *ctx, jfw_params_t *block, uint32_t *detail)
{
    (void)ctx;
    (void)block;
    (void)detail;
    return JFW_E_PARAM_FILE;
}

static const jfw_node_storage_t NO_STORAGE = {.store = no_store, .load = no_load, .ctx = NULL};

/* The board of a recorded session (jfw_board_t): the encoder answers each event what the build
 * machine's board answered in it, in order; every read's cycle and every torque written are the
 * event's output, so the host compares them with the recording. A read beyond the recorded ones
 * answers "no count" and is output all the same (its cycle), so the comparison sees it. */
typedef struct {
    uint32_t n_answers, valid[PIL_MAX_IO];
    int32_t count[PIL_MAX_IO];
    uint32_t n_reads, read_k[PIL_MAX_IO];
    uint32_t n_writes, write_k[PIL_MAX_IO];
    int32_t write_tau[PIL_MAX_IO];
} pil_io_t;

static pil_io_t pil_io;

static bool pil_encoder_read(void *ctx, uint32_t k, int32_t *count)
{
    pil_io_t *io = ctx;
    const uint32_t i = io->n_reads;
    if (i < PIL_MAX_IO) {
        io->read_k[i] = k;
    }
    io->n_reads++;
    if (i >= io->n_answers) {
        return false;
    }
    *count = io->count[i];
    return io->valid[i] != 0u;
}

static void pil_torque_write(void *ctx, uint32_t k, int32_t tau_cmd_q16)
{
    pil_io_t *io = ctx;
    if (io->n_writes < PIL_MAX_IO) {
        io->write_k[io->n_writes] = k;
        io->write_tau[io->n_writes] = tau_cmd_q16;
    }
    io->n_writes++;
}

static const jfw_board_t PIL_BOARD = {.encoder_read = pil_encoder_read, .torque_write = pil_torque_write,
                                      .ctx = &pil_io};

static int read_answers(void)
{
    uint32_t n;
    if (read_words(&n, 1) != 0 || n > PIL_MAX_IO) {
        return -1;
    }
    pil_io.n_answers = n;
    for (uint32_t i = 0; i < n; i++) {
        uint32_t w[2];
        if (read_words(w, 2) != 0) {
            return -1;
        }
        pil_io.valid[i] = w[0];
        pil_io.count[i] = (int32_t)w[1];
    }
    pil_io.n_reads = 0u;
    pil_io.n_writes = 0u;
    return 0;
}

/* The event's board calls: more than PIL_MAX_IO of a kind is a format error of the session. */
static int write_board_calls(void)
{
    if (pil_io.n_reads > PIL_MAX_IO || pil_io.n_writes > PIL_MAX_IO) {
        return -1;
    }
    if (write_words(&pil_io.n_reads, 1) != 0 || write_words(pil_io.read_k, pil_io.n_reads) != 0 ||
        write_words(&pil_io.n_writes, 1) != 0) {
        return -1;
    }
    for (uint32_t i = 0; i < pil_io.n_writes; i++) {
        uint32_t w[2] = {pil_io.write_k[i], (uint32_t)pil_io.write_tau[i]};
        if (write_words(w, 2) != 0) {
            return -1;
        }
    }
    return 0;
}

static int run_node(void)
{
    uint32_t h[3];
    if (read_words(h, 3) != 0) {
        return PIL_E_FORMAT;
    }
    static jfw_node_t node;
    static jfw_node_keys_t keys;
    uint32_t kw[9] = {0};
    const int authed = (h[2] & PIL_NODE_AUTH) != 0u;
    if (authed) {
        if (read_words(kw, 9) != 0) {
            return PIL_E_FORMAT;
        }
        memcpy(keys.drive_key, &kw[0], sizeof keys.drive_key);
        memcpy(keys.cycle_key, &kw[4], sizeof keys.cycle_key);
    }
    const int board = (h[2] & PIL_NODE_BOARD) != 0u;
    memset(&pil_io, 0, sizeof pil_io);
    jfw_node_config_t cfg = {.node_id = (uint8_t)h[0], .paced = 0u, .period_us = 0u, .clock_ns = NULL,
                             .grouped = (h[2] & PIL_NODE_GROUPED) != 0u ? 1u : 0u, .storage = &NO_STORAGE,
                             .board = board ? &PIL_BOARD : NULL, .keys = authed ? &keys : NULL,
                             .session_seed = kw[8]};
    uint32_t n = h[1];
    uint32_t o[5] = {PIL_NODE, h[0], n, h[2], (uint32_t)jfw_node_init(&node, &cfg)};
    if (write_words(o, 5) != 0) {
        return PIL_E_IO;
    }
    if (board_period_start(1000u) != 0) {
        return PIL_E_TIMER;
    }
    for (uint32_t k = 0; k < n; k++) {
        uint32_t e[3];
        if (read_words(e, 3) != 0) {
            return PIL_E_FORMAT;
        }
        int64_t now = get64(&e[1]);
        static jfw_params_t block;
        static jfw_frame_t f;
        if (board && read_answers() != 0) {
            return PIL_E_FORMAT;
        }
        if (e[0] == PIL_EV_BOOT) {
            memset(&block, 0, sizeof block);
            if (read_params(&block) != 0) {
                return PIL_E_FORMAT;
            }
        } else if (e[0] == PIL_EV_RX) {
            uint32_t w[PIL_FRAME_WORDS];
            if (read_words(w, PIL_FRAME_WORDS) != 0 || w[1] > JFW_FRAME_MAX_DATA) {
                return PIL_E_FORMAT;
            }
            f.can_id = w[0];
            f.len = (uint8_t)w[1];
            f.fd = (uint8_t)w[2];
            memcpy(f.data, &w[3], JFW_FRAME_MAX_DATA);
        } else if (e[0] != PIL_EV_PROCESS) {
            return PIL_E_FORMAT;
        }
        board_wait_period();
        uint32_t p0 = board_periods();
        uint32_t t0 = board_stamp();
        if (e[0] == PIL_EV_BOOT) {
            (void)jfw_node_boot(&node, &block, JFW_OK, 0u, now);
        } else {
            if (e[0] == PIL_EV_RX) {
                jfw_node_rx(&node, &f, now);
            }
            jfw_node_process(&node, now);
        }
        uint32_t t1 = board_stamp();
        uint32_t m = board_stamp_modulus();
        uint32_t ticks = board_periods() == p0 ? (t1 + m - t0) % m : PIL_TICKS_INVALID;
        if (write_outbox(&node, ticks, e[0] == PIL_EV_BOOT) != 0) {
            return PIL_E_IO;
        }
        if (board && write_board_calls() != 0) {
            return PIL_E_FORMAT;
        }
    }
    return PIL_OK;
}

int pil_run(void);
int pil_run(void)
{
    if (board_open_vectors() != 0) {
        board_log("pil: cannot open the vector files");
        return PIL_E_IO;
    }
    uint32_t h[2];
    int rc = PIL_OK;
    if (read_words(h, 2) != 0 || h[0] != PIL_MAGIC) {
        rc = PIL_E_MAGIC;
    }
    for (uint32_t c = 0; rc == PIL_OK && c < h[1]; c++) {
        uint32_t kind;
        if (read_words(&kind, 1) != 0) {
            rc = PIL_E_FORMAT;
        } else if (kind == PIL_STEP) {
            rc = run_steps();
        } else if (kind == PIL_BLOCK) {
            rc = run_block();
        } else if (kind == PIL_CALIB) {
            rc = run_calib();
        } else if (kind == PIL_NODE) {
            rc = run_node();
        } else {
            rc = PIL_E_FORMAT;
        }
    }
    board_close_vectors();
    board_log(rc == PIL_OK ? "pil: done" : "pil: failed");
    return rc;
}

#ifndef PIL_HOST_MAIN
int main(void) { return pil_run(); }
#endif
