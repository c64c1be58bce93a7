/* jfw_secoc.h - the authenticator of a bus frame in the manner of AUTOSAR SecOC (issue 23): a
 * truncated AES-CMAC over the frame's data id, its payload and a freshness value, and the
 * receiver's reconstruction of a freshness value sent truncated.
 *
 *   MAC  = the first JFW_SECOC_MAC_BYTES of AES-CMAC(key, data_id (2 bytes, big endian)
 *                                                      || payload || freshness (4 bytes, big endian))
 *
 * The data id is the frame's CAN id: a frame replayed under another id or node fails. The
 * freshness makes a recorded frame worthless later: for the cyclic frames it is the cycle index
 * (which they carry already, whole or its low bits); for the event frames (NMT, PARAM_REQUEST,
 * HEARTBEAT, EMCY) a 32-bit counter per sender and message, starting at 1 (a receiver's `last`
 * starts at 0, so 0 is never taken), of which the frame carries the low JFW_SECOC_FV_TX_BITS. A
 * 32-bit freshness wraps (the cycle index after 49.7 days at 1 kHz): a key must be replaced before,
 * or the oldest recorded frames become fresh again.
 *
 * Why 32 bits of MAC: the most a forger can try is what the bus carries, about 10^4 frames a second
 * on a 1/5 Mbit/s CAN FD bus given to nothing else; at 2^-32 a try one forgery is expected after
 * ~5 days of a saturated bus, while a receiver that counts every failed frame and reports them
 * (EMCY, rate limited: the policy the wiring is to add, not built yet) sees the attack within the
 * first second. A 64-bit MAC would cost four more
 * bytes in every authenticated frame (the 1 kHz TORQUE and CYCLE among them) for margin a
 * saturating attack does not need; SecOC's profiles for CAN use 24 to 64 bits.
 *
 * Freshness reconstruction (SecOC's): the receiver keeps the last accepted value; the candidate
 * for received low bits r is (last's high bits, r) if that is above last, else (last's high bits
 * + 1, r). A frame is accepted only if its MAC verifies for the candidate, and only then does the
 * candidate become the last value: a replayed or reordered frame has a candidate whose MAC fails
 * (its own freshness is at or below last); the candidates are last + 1 .. last + 2^N
 * (N = JFW_SECOC_FV_TX_BITS), so after more than 2^N frames lost in a row the next cannot be
 * reconstructed: the sender must then resynchronise (the wiring's to define; not built yet).
 *
 * Portable C for the node layer (no malloc, no float); the comparison of a received MAC is
 * constant-time (jfw_ct_equal). Bit for bit host/canbus/secoc.py (tests/test_fw_secoc.py).
 *
 * This header is parsed by cffi (host/control/fw.py) after `gcc -E -P -DJFW_CDEF`: plain declarations.
 */
#ifndef JFW_SECOC_H
#define JFW_SECOC_H

#include "jfw_cmac.h"

#ifndef JFW_CDEF
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#endif

#define JFW_SECOC_MAC_BYTES 4
#define JFW_SECOC_FV_TX_BITS 8
#define JFW_SECOC_PAYLOAD_MAX 64

/* The truncated MAC of (data_id, payload[0..len), freshness); false (mac untouched) when len
 * exceeds JFW_SECOC_PAYLOAD_MAX. */
bool jfw_secoc_mac(const jfw_cmac_t *key, uint16_t data_id, const uint8_t *payload, size_t len,
                   uint32_t freshness, uint8_t mac[JFW_SECOC_MAC_BYTES]);

/* true iff mac is the truncated MAC of (data_id, payload, freshness). */
bool jfw_secoc_verify(const jfw_cmac_t *key, uint16_t data_id, const uint8_t *payload, size_t len,
                      uint32_t freshness, const uint8_t mac[JFW_SECOC_MAC_BYTES]);

/* The receiver's freshness of one sender's message. */
typedef struct {
    uint32_t last;               /* the last accepted freshness value */
} jfw_secoc_fresh_t;

/* The freshness a frame with low bits fv_low stands for (see above). */
uint32_t jfw_secoc_fresh_candidate(const jfw_secoc_fresh_t *f, uint32_t fv_low);

/* A frame whose MAC verified for `candidate` was accepted: it is the last value from now on. */
void jfw_secoc_fresh_accept(jfw_secoc_fresh_t *f, uint32_t candidate);

#endif
