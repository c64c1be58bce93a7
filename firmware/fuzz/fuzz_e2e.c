/* fuzz_e2e.c - libFuzzer harness of the receive path of a frame: the E2E check (include/jfw_e2e.h)
 * and, when built with FJ_HAVE_CAN_GEN, the DBC unpack functions generated from
 * firmware/dbc/flexjoint.dbc into firmware/build/gen/fj_can.c (issue 5 item 3).
 *
 * Input: records (id lo, id hi, len, len bytes of data; len mod 65), one received frame each.
 * Invariants: the counts of each receiver add up to the frames it saw; a frame is accepted only
 * with a matching CRC; a frame protected by jfw_e2e_protect never fails the CRC; unpack either
 * fails or yields a message that packs and unpacks to itself. */
#include <stddef.h>
#include <stdint.h>
#include <stdbool.h>
#include <stdlib.h>
#include <string.h>

#include "jfw_e2e.h"
#ifdef FJ_HAVE_CAN_GEN
#include "fj_can.h"
#endif

#define CHECK(c) do { if (!(c)) { abort(); } } while (0)

#ifdef FJ_HAVE_CAN_GEN
#define ROUNDTRIP(msg, ID)                                                          \
    case FJ_CAN_##ID##_FRAME_ID: {                                                  \
        struct fj_can_##msg##_t m1, m2;                                             \
        memset(&m1, 0, sizeof m1); memset(&m2, 0, sizeof m2);                       \
        if (fj_can_##msg##_unpack(&m1, d, len) != 0) { break; }                   \
        uint8_t buf[64];                                                            \
        memset(buf, 0, sizeof buf);                                                 \
        int n = fj_can_##msg##_pack(buf, &m1, sizeof buf);                          \
        CHECK(n == (int)FJ_CAN_##ID##_LENGTH);                                      \
        CHECK(fj_can_##msg##_unpack(&m2, buf, (size_t)n) == 0);                     \
        CHECK(memcmp(&m1, &m2, sizeof m1) == 0);                                    \
        break;                                                                      \
    }

static void unpack_roundtrip(uint32_t base, const uint8_t *d, size_t len)
{
    switch (base) {
    ROUNDTRIP(nmt, NMT)
    ROUNDTRIP(sync, SYNC)
    ROUNDTRIP(emcy, EMCY)
    ROUNDTRIP(encoder, ENCODER)
    ROUNDTRIP(setpoint, SETPOINT)
    ROUNDTRIP(torque, TORQUE)
    ROUNDTRIP(telemetry, TELEMETRY)
    ROUNDTRIP(param_response, PARAM_RESPONSE)
    ROUNDTRIP(param_request, PARAM_REQUEST)
    ROUNDTRIP(heartbeat, HEARTBEAT)
    default: break;
    }
}
#endif

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    jfw_e2e_rx_t rx[4];
    uint32_t seen[4] = {0};
    uint8_t md = size > 0 ? (uint8_t)(1u + data[0] % 14u) : 2u;
    CHECK(jfw_e2e_rx_init(&rx[0], JFW_E2E_MAX_DELTA_DEFAULT, JFW_E2E_MAX_ERRORS_DEFAULT) == JFW_OK);
    CHECK(jfw_e2e_rx_init(&rx[1], md, 1) == JFW_OK);
    CHECK(jfw_e2e_rx_init(&rx[2], 14, 255) == JFW_OK);
    CHECK(jfw_e2e_rx_init(&rx[3], 1, 3) == JFW_OK);
    /* two receivers under each policy (issue 9) */
    CHECK(jfw_e2e_rx_set_policy(&rx[2], JFW_E2E_POLICY_AVAILABILITY) == JFW_OK);
    CHECK(jfw_e2e_rx_set_policy(&rx[3], JFW_E2E_POLICY_AVAILABILITY) == JFW_OK);
    CHECK(jfw_e2e_rx_set_policy(&rx[0], JFW_E2E_N_POLICIES) == JFW_E_PARAM_RANGE);
    uint8_t tx_counter = 0;
    size_t pos = size > 0 ? 1 : 0;
    while (pos + 3 <= size) {
        uint32_t id = (uint32_t)data[pos] | (uint32_t)(data[pos + 1] & 0x07u) << 8;   /* 11 bit */
        size_t len = data[pos + 2] % 65u;
        pos += 3;
        if (len > size - pos) {
            len = size - pos;
        }
        /* a heap copy of exactly len bytes: ASan sees any read beyond the frame */
        uint8_t *d = malloc(len ? len : 1);
        CHECK(d != NULL);
        if (len) {
            memcpy(d, data + pos, len);
        }
        pos += len;

        uint32_t r = (id >> 7) & 3u;                 /* a receiver per function-code group */
        /* the judge's verdict is the check's, and judging touches nothing */
        bool crc_ok = false;
        uint32_t counter = jfw_e2e_frame_counter(id, d, len, &crc_ok);
        jfw_e2e_rx_t before;
        memcpy(&before, &rx[r], sizeof before);   /* bytes, padding included, for the memcmp */
        jfw_e2e_status_t jst;
        uint32_t lost = 0;
        jfw_err_t je = jfw_e2e_judge(&rx[r], counter, crc_ok, &jst, &lost);
        CHECK(memcmp(&before, &rx[r], sizeof before) == 0);
        jfw_e2e_status_t st;
        jfw_err_t e = jfw_e2e_check(&rx[r], id, d, len, &st);
        CHECK(e == je && st == jst && (st != JFW_E2E_OK_SOME_LOST || lost == rx[r].lost_last));
        seen[r]++;
        CHECK((int)st >= 0 && st < JFW_E2E_N_STATUS);
        CHECK(e == JFW_OK || e == JFW_E_E2E_COUNTER || e == JFW_E_E2E_CRC);
        if (rx[r].policy == JFW_E2E_POLICY_AVAILABILITY) {
            /* only a confirmed CRC-valid jump faults; the frame is never accepted then */
            CHECK(e == JFW_OK || (e == JFW_E_E2E_COUNTER && st == JFW_E2E_WRONG_SEQUENCE));
            CHECK(st != JFW_E2E_CRC_ERROR || e == JFW_OK);
        }
        if (jfw_e2e_accepted(st)) {
            CHECK(len >= 2 && d[0] == jfw_e2e_crc(id, d, len) && (d[1] & 0x0Fu) <= 14u);
            CHECK(rx[r].last_counter == (d[1] & 0x0Fu) && rx[r].consecutive_errors == 0);
            CHECK(e == JFW_OK);
        }
        if (st == JFW_E2E_CRC_ERROR) {
            CHECK(len < 2 || d[0] != jfw_e2e_crc(id, d, len));
        }
        uint32_t sum = 0;
        for (int i = 0; i < JFW_E2E_N_STATUS; i++) {
            sum += rx[r].count[i];
        }
        CHECK(sum == seen[r]);

        /* the sender side: a protected frame has a good CRC whatever its content */
        if (len >= 2) {
            uint8_t c0 = tx_counter;
            CHECK(jfw_e2e_protect(id, d, len, &tx_counter) == JFW_OK);
            CHECK(d[0] == jfw_e2e_crc(id, d, len) && (d[1] & 0x0Fu) == c0);
            CHECK(tx_counter == jfw_e2e_next_counter(c0));
        }
#ifdef FJ_HAVE_CAN_GEN
        /* unpack the original bytes under the message of this id (node bits masked) */
        if (len) {
            memcpy(d, data + pos - len, len);
        }
        unpack_roundtrip(id & 0x780u, d, len);
#endif
        free(d);
    }
    return 0;
}
