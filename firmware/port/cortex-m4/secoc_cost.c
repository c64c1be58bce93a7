/* secoc_cost.c - what the bus authentication costs the Cortex-M4 (issue 23): the instructions of
 * jfw_cmac_init (once per key: at boot and when a key is provisioned), and of jfw_secoc_mac and
 * jfw_secoc_verify per frame at the payload lengths of the frames it would protect, each the mean
 * of REPS calls, the cost of reading the stamp subtracted. Counted on QEMU's mps2-an386 with
 * -icount shift=0: one SysTick tick is 40 instructions (board_mps2_an386.c), so the mean over REPS
 * calls has a resolution of 40 / REPS instructions. One line per figure on the console:
 *
 *   secoc: cmac_init instructions=N
 *   secoc: mac len=L instructions=N
 *   secoc: verify len=L instructions=N
 *   secoc: done
 *
 * host/pil/secoc_cost.py runs it and writes out/bench/secoc.json. */
#include "board.h"
#include "jfw_secoc.h"

#include <stdio.h>

#define REPS 200u
/* NMT and HEARTBEAT-sized, TORQUE (layout 2), TRACE, CYCLE of layout 2 with 6 joints, the most */
static const size_t LENGTHS[] = {2u, 8u, 12u, 24u, 48u, 64u};

static volatile uint32_t sink;

static uint32_t elapsed(uint32_t a, uint32_t b)
{
    return b >= a ? b - a : b + board_stamp_modulus() - a;
}

static void report(const char *what, size_t len, uint32_t ticks_total, uint32_t overhead_total)
{
    char line[96];
    uint32_t ticks = ticks_total > overhead_total ? ticks_total - overhead_total : 0u;
    /* instructions = ticks x 40, per call: the mean over REPS */
    unsigned long instr = (unsigned long)(((uint64_t)ticks * 40u + REPS / 2u) / REPS);
    if (len == (size_t)-1) {
        (void)snprintf(line, sizeof line, "secoc: %s instructions=%lu", what, instr);
    } else {
        (void)snprintf(line, sizeof line, "secoc: %s len=%u instructions=%lu", what, (unsigned)len, instr);
    }
    board_log(line);
}

int main(void)
{
    static const uint8_t key[JFW_AES128_KEY_BYTES] = {0x2b, 0x7e, 0x15, 0x16, 0x28, 0xae, 0xd2, 0xa6,
                                                      0xab, 0xf7, 0x15, 0x88, 0x09, 0xcf, 0x4f, 0x3c};
    static jfw_cmac_t k;
    static uint8_t payload[JFW_SECOC_PAYLOAD_MAX];
    uint8_t mac[JFW_SECOC_MAC_BYTES];
    board_init();
    /* 0.5 s periods (12.5 M ticks, under SysTick's 24 bits): a call never spans two wraps */
    if (board_period_start(500000u) != 0) {
        board_exit(BOARD_EXIT_FAULT);
    }
    uint32_t overhead = 0u, t;
    for (uint32_t r = 0; r < REPS; r++) {
        t = board_stamp();
        sink = sink + r;
        overhead += elapsed(t, board_stamp());
    }
    uint32_t total = 0u;
    for (uint32_t r = 0; r < REPS; r++) {
        t = board_stamp();
        jfw_cmac_init(&k, key);
        sink = sink + r;
        total += elapsed(t, board_stamp());
    }
    report("cmac_init", (size_t)-1, total, overhead);
    for (size_t i = 0; i < sizeof LENGTHS / sizeof LENGTHS[0]; i++) {
        size_t len = LENGTHS[i];
        uint32_t mac_total = 0u, verify_total = 0u;
        for (uint32_t r = 0; r < REPS; r++) {
            payload[r % len] = (uint8_t)r;        /* another message every call */
            t = board_stamp();
            (void)jfw_secoc_mac(&k, 0x181u, payload, len, r, mac);
            sink = sink + r;
            mac_total += elapsed(t, board_stamp());
            t = board_stamp();
            bool ok = jfw_secoc_verify(&k, 0x181u, payload, len, r, mac);
            sink = sink + r;
            verify_total += elapsed(t, board_stamp());
            if (!ok) {
                board_log("secoc: FAIL: a MAC it made did not verify");
                board_exit(BOARD_EXIT_FAULT);
            }
        }
        report("mac", len, mac_total, overhead);
        report("verify", len, verify_total, overhead);
    }
    board_log("secoc: done");
    board_exit(0);
}
