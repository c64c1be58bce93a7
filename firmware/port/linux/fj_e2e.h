/* fj_e2e.h - the end-to-end header of cyclic flexjoint frames (firmware/dbc/README.md):
 * byte 0 CRC-8/SAE-J1850 over the CAN id (low, high byte) and bytes 1..len-1; bits 8..11 a rolling
 * counter 0..14. No OS header: this can move into the core when issue 5 checks counters there. */
#ifndef FJ_E2E_H
#define FJ_E2E_H

#include <stddef.h>
#include <stdint.h>

#define FJ_E2E_COUNTER_MAX 14u

/* CRC-8/SAE-J1850: poly 0x1D, init 0xFF, final xor 0xFF; fj_crc8_j1850("123456789") = 0x4B. */
uint8_t fj_crc8_j1850(const uint8_t *data, size_t len);

/* The CRC of a cyclic frame with this CAN id (byte 0 of data is not covered). */
uint8_t fj_e2e_crc(uint32_t can_id, const uint8_t *data, size_t len);

/* The counter after `c`: 0, 1, ..., 14, 0, ... */
uint8_t fj_e2e_next_counter(uint8_t c);

#endif
