/* jfw_secoc.h - the authenticator of a bus frame in the manner of AUTOSAR SecOC (issue 23): a
 * truncated AES-CMAC over the frame's data id, its payload and a freshness value, and the keys of
 * a session and of a run derived from a provisioned one.
 *
 *   MAC  = the first JFW_SECOC_MAC_BYTES of AES-CMAC(key, data_id (2 bytes, big endian)
 *                                                      || payload || freshness (4 bytes, big endian))
 *
 * The data id is the frame's CAN id: a frame replayed under another id or node fails. The
 * freshness makes a recorded frame worthless later: for the cyclic frames it is the cycle index
 * (CYCLE carries it whole; TORQUE_SLIM's is the step's, which its receiver, the master, knows); for
 * the requests (NMT, PARAM_REQUEST) and the drive's HEARTBEAT and EMCY a 32-bit count per sender,
 * carried whole (secoc_fresh), taken only above the last one accepted. Whole, not its low bits
 * with a reconstruction as SecOC's profiles do: 3 more bytes in frames sent a few times a second
 * (CYCLE and TORQUE_SLIM carry none), and no resynchronisation after a run of lost frames. Keys
 * are derived per boot (the session) and per run (firmware/dbc/README.md "Authentication"), so a
 * count or a cycle index that starts again at a reboot or a new run is fresh under a new key.
 *
 * Why 32 bits of MAC: the most a forger can try is what the bus carries, about 10^4 frames a second
 * on a 1/5 Mbit/s CAN FD bus given to nothing else; at 2^-32 a try one forgery is expected after
 * ~5 days of a saturated bus, while a receiver that counts every failed frame and reports them
 * (EMCY JFW_E_AUTH, at most one a second: jfw_node.h) sees the attack within the first second. A
 * 64-bit MAC would cost four more bytes in every authenticated frame (the 1 kHz TORQUE_SLIM and
 * CYCLE among them) for margin a saturating attack does not need; SecOC's profiles for CAN use 24
 * to 64 bits.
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
#define JFW_SECOC_PAYLOAD_MAX 64

/* The truncated MAC of (data_id, payload[0..len), freshness); false (mac untouched) when len
 * exceeds JFW_SECOC_PAYLOAD_MAX. */
bool jfw_secoc_mac(const jfw_cmac_t *key, uint16_t data_id, const uint8_t *payload, size_t len,
                   uint32_t freshness, uint8_t mac[JFW_SECOC_MAC_BYTES]);

/* true iff mac is the truncated MAC of (data_id, payload, freshness). */
bool jfw_secoc_verify(const jfw_cmac_t *key, uint16_t data_id, const uint8_t *payload, size_t len,
                      uint32_t freshness, const uint8_t mac[JFW_SECOC_MAC_BYTES]);

/* The key derived from `master` for one session or run: AES-CMAC(master, label (4 bytes) ||
 * value (4 bytes, big endian)) as a key, its subkeys set (jfw_cmac_init). */
void jfw_secoc_derive(jfw_cmac_t *out, const jfw_cmac_t *master, const uint8_t label[4], uint32_t value);

#endif
