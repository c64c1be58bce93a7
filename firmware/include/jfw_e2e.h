/* jfw_e2e.h - end-to-end protection of the cyclic frames (issue 5 item 2), the receiver side in
 * the style of AUTOSAR E2E profile 1, and the sender's header.
 *
 * The header of a cyclic frame (firmware/dbc/flexjoint.dbc): byte 0 = CRC-8/SAE-J1850 (poly 0x1D,
 * init 0xFF, final xor 0xFF, not reflected) over the CAN id's low byte, its high byte, then data
 * bytes 1..len-1 (byte 1's reserved high nibble included); byte 1 bits 0..3 = rolling counter
 * 0..14 (15 is not a counter value). Bit for bit host/canbus/wire.py's e2e_crc(); the id in the CRC makes
 * a frame replayed under another id or node fail like a corrupted one.
 *
 * One jfw_e2e_rx_t per received stream (SYNC, and per joint ENCODER, SETPOINT). Classification of
 * a frame, delta = (counter - last accepted counter) mod 15:
 *   CRC_ERROR       CRC mismatch or a frame shorter than the 2-byte header: discarded
 *   INITIAL         first good frame after init/reset: accepted, its counter taken
 *   OK              delta 1: accepted
 *   OK_SOME_LOST    delta 2..max_delta: accepted, delta - 1 frames were lost (bridged)
 *   REPEATED        delta 0: discarded (a duplicate, or a sender stuck on old data)
 *   WRONG_SEQUENCE  delta > max_delta (several lost in a row, or a stale frame) or counter 15:
 *                   discarded; the counter is taken as the new reference (resynchronises)
 * Faults (returned as jfw_err_t, the caller latches them with jfw_fault):
 *   JFW_E_E2E_COUNTER  on every WRONG_SEQUENCE, and when max_errors consecutive frames were
 *                      discarded and the last was REPEATED
 *   JFW_E_E2E_CRC      when max_errors consecutive frames were discarded and the last had a CRC error
 * With the defaults (max_delta 2, max_errors 2) one lost or corrupted frame is bridged, two in a
 * row are a fault.
 *
 * Policies (issue 9; jfw_e2e_rx_set_policy, parameter e2e_policy): the above is SAFETY_FIRST (0),
 * the receiver's initial policy. AVAILABILITY (1) judges the stream only on evidence from frames
 * that pass the CRC:
 *   CRC_ERROR, REPEATED, counter 15   discarded and counted, never a fault, never the reference;
 *   WRONG_SEQUENCE (delta > max_delta from the reference)
 *                   discarded, never the reference; the frame's counter becomes the pending
 *                   candidate. The next CRC-valid frame decides: one that continues the reference
 *                   (delta 1..max_delta) is accepted and drops the candidate (a flood's lucky
 *                   CRC-valid junk frame neither resynchronises nor faults the stream); one that
 *                   continues the candidate (delta 1..max_delta from it) confirms a loss beyond the
 *                   budget: WRONG_SEQUENCE and JFW_E_E2E_COUNTER, the candidate's sequence taken as
 *                   the reference (a genuine two-frame loss faults at the second frame after it);
 *                   anything else replaces the candidate.
 *   While a candidate is pending, every CRC-valid frame that does not continue the reference is
 *   first tested against the candidate, the REPEATED one too: a loss of 13 (mod 15) puts the
 *   sender's next frame at delta 14 (the candidate) and the one after at delta 0 from the
 *   reference; that one confirms the loss (WRONG_SEQUENCE, JFW_E_E2E_COUNTER). A frame that
 *   continues both the reference and the candidate is the reference's continuation.
 *   Blind spot of both policies: a loss of 15 m - 1 frames (14, 29, 44...) makes the next frame
 *   delta 0 (REPEATED, discarded) and the one after delta 1 (OK); no counter check can see it,
 *   only the watchdog (one period without a fresh frame: lockstep trips at
 *   wd_*_timeout_periods, not before) and the content (the cycle index) can.
 *
 * Judge and commit (issue 9 review): jfw_e2e_judge gives the verdict on a frame without
 * touching the receiver; jfw_e2e_commit (= jfw_e2e_classify) applies it. The node judges, checks
 * the content of a frame the E2E would accept (SYNC's cycle_index, an ENCODER's range and
 * cycle_index_lo...), and under AVAILABILITY commits only a frame whose content passes: a lucky
 * CRC-valid junk frame with an in-window counter (odds 1/256 x max_delta/15 per junk frame)
 * then cannot move the reference and derail the genuine stream.
 *   Absence of valid frames is the watchdog's to catch (jfw_wd_*, the node's SYNC timeout).
 * consecutive_errors counts under both policies; only SAFETY_FIRST faults on it.
 *
 * This header is parsed by cffi (host/control/fw.py) after `gcc -E -P -DJFW_CDEF`: plain declarations.
 */
#ifndef JFW_E2E_H
#define JFW_E2E_H

#ifndef JFW_CDEF
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include "jointfw.h"
#endif

#define JFW_E2E_COUNTER_MAX 14           /* counters run 0..14 (profile 1: 15 is invalid) */
#define JFW_E2E_COUNTER_MOD 15
#define JFW_E2E_HEADER_BYTES 2
#define JFW_E2E_MAX_DELTA_DEFAULT 2      /* one lost frame bridged */
#define JFW_E2E_MAX_ERRORS_DEFAULT 2     /* two discarded frames in a row are a fault */

typedef enum {
    JFW_E2E_INITIAL = 0,
    JFW_E2E_OK = 1,
    JFW_E2E_OK_SOME_LOST = 2,
    JFW_E2E_REPEATED = 3,
    JFW_E2E_WRONG_SEQUENCE = 4,
    JFW_E2E_CRC_ERROR = 5
} jfw_e2e_status_t;
#define JFW_E2E_N_STATUS 6

typedef enum {
    JFW_E2E_POLICY_SAFETY_FIRST = 0,  /* every discarded frame counts toward max_errors */
    JFW_E2E_POLICY_AVAILABILITY = 1   /* only CRC-valid evidence or absence faults */
} jfw_e2e_policy_t;
#define JFW_E2E_N_POLICIES 2

typedef struct {
    uint8_t max_delta;            /* [1, 14]: largest accepted counter step                  */
    uint8_t max_errors;           /* [1, 255]: consecutive discarded frames that are a fault  */
    uint8_t last_counter;         /* counter of the last accepted (or resync) frame           */
    uint8_t has_last;             /* 0 until the first good frame                             */
    uint8_t consecutive_errors;   /* discarded frames since the last accepted one (saturating) */
    uint8_t lost_last;            /* frames lost before the last accepted one (delta - 1)     */
    uint32_t count[JFW_E2E_N_STATUS]; /* frames per jfw_e2e_status_t, saturating              */
    uint32_t lost_total;          /* sum of the bridged losses, saturating                    */
    uint8_t policy;               /* jfw_e2e_policy_t                                         */
    uint8_t has_candidate;        /* AVAILABILITY: a CRC-valid out-of-sequence frame pending  */
    uint8_t candidate_counter;    /* its counter                                              */
} jfw_e2e_rx_t;

/* CRC-8/SAE-J1850 of data[0..len): jfw_crc8_j1850("123456789", 9) == 0x4B. */
uint8_t jfw_crc8_j1850(const uint8_t *data, size_t len);
/* The E2E CRC of a cyclic frame with this CAN id: over id & 0xFF, (id >> 8) & 0xFF, data[1..len).
 * len < 1 covers only the id. */
uint8_t jfw_e2e_crc(uint32_t can_id, const uint8_t *data, size_t len);
/* 0, 1, ..., 14, 0, ...; an invalid counter (> 14) restarts at 0. */
uint8_t jfw_e2e_next_counter(uint8_t counter);

/* Sender: writes *counter into byte 1's low nibble (the high nibble is kept), then the CRC into
 * byte 0, and advances *counter. JFW_E_INPUT_NULL, or JFW_E_INPUT_RANGE for len < 2 or
 * *counter > 14 (nothing written). */
jfw_err_t jfw_e2e_protect(uint32_t can_id, uint8_t *data, size_t len, uint8_t *counter);

/* Receiver state with max_delta in [1, 14] and max_errors in [1, 255] (JFW_E_PARAM_RANGE
 * otherwise, rx untouched); counts zeroed, waiting for the first frame, policy SAFETY_FIRST. */
jfw_err_t jfw_e2e_rx_init(jfw_e2e_rx_t *rx, uint32_t max_delta, uint32_t max_errors);
/* The policy (jfw_e2e_policy_t): JFW_E_PARAM_RANGE for an unknown one (rx untouched),
 * JFW_E_INPUT_NULL. Drops a pending candidate; keeps the sequence and the counts. */
jfw_err_t jfw_e2e_rx_set_policy(jfw_e2e_rx_t *rx, uint32_t policy);
/* Wait for a new first frame (after a cleared fault or a restart of the sender); keeps the
 * configuration (max_delta, max_errors, policy) and the counts; drops a pending candidate. */
void jfw_e2e_rx_reset(jfw_e2e_rx_t *rx);

/* Checks one received frame: CRC first (a corrupted counter means nothing), then the counter.
 * *status gets the class; the return value is JFW_OK or the fault code (see above).
 * JFW_E_INPUT_NULL if rx or status is NULL, or data is NULL with len > 0 (nothing counted). */
jfw_err_t jfw_e2e_check(jfw_e2e_rx_t *rx, uint32_t can_id, const uint8_t *data, size_t len,
                        jfw_e2e_status_t *status);
/* The counter part alone, for a frame whose CRC was checked by the caller (crc_ok): judge and
 * commit in one. */
jfw_err_t jfw_e2e_classify(jfw_e2e_rx_t *rx, uint32_t counter, bool crc_ok,
                           jfw_e2e_status_t *status);
/* The verdict jfw_e2e_classify would give, without side effects: *status the class, the return
 * value JFW_OK or the fault code, *lost (may be NULL) the frames an OK_SOME_LOST shows lost
 * (0 otherwise). JFW_E_INPUT_NULL if rx or status is NULL. */
jfw_err_t jfw_e2e_judge(const jfw_e2e_rx_t *rx, uint32_t counter, bool crc_ok, jfw_e2e_status_t *status,
                        uint32_t *lost);
/* Applies the verdict on this frame to rx (counts, reference, candidate, consecutive_errors) and
 * returns it as jfw_e2e_judge did: call it with the same frame and no other call on rx between
 * (it is jfw_e2e_classify; the name says where it sits after jfw_e2e_judge). */
jfw_err_t jfw_e2e_commit(jfw_e2e_rx_t *rx, uint32_t counter, bool crc_ok, jfw_e2e_status_t *status);
/* The counter of a received frame (byte 1's low nibble) and whether its CRC holds (*crc_ok, may
 * be NULL): 0 and false for a frame shorter than the header or data NULL. */
uint32_t jfw_e2e_frame_counter(uint32_t can_id, const uint8_t *data, size_t len, bool *crc_ok);
/* Whether a frame of this class is to be used (INITIAL, OK, OK_SOME_LOST). */
bool jfw_e2e_accepted(jfw_e2e_status_t status);

#endif /* JFW_E2E_H */
