/* fuzz_params.c - libFuzzer harness of the parameter loader (issue 5 item 3): whatever the bus
 * writes into the parameter block, jfw_params_load either rejects it with a 1xx code naming a
 * field and leaves the configuration alone, or accepts a block on which jfw_step runs without
 * undefined behaviour (ASan + UBSan) and keeps |u| <= tau_max.
 *
 * Input: byte 0 selects the shape.
 *   even: the rest is a raw jfw_params_t (little-endian int64s, missing bytes 0) - arbitrary blocks;
 *   odd:  Table I/II defaults, then 10-byte records (index int8, op uint8, value int64 LE):
 *         op even: jfw_param_set(index, value) as a parameter write over the bus does;
 *         op odd:  the value folded into the field's allowed range (reaches accepted blocks,
 *                  where the step's arithmetic is exercised at the edges of every range).
 *   After a successful load: 64 steps on encoder counts, references and modes from the input. */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "jointfw.h"
#include "toml_defaults.h"   /* generated from the TOML files (firmware/tools/gen_params_header.py) */

#define CHECK(c) do { if (!(c)) { fprintf(stderr, "fuzz_params: check failed at line %d: %s\n", __LINE__, #c); abort(); } } while (0)


static int64_t rd64(const uint8_t *p)
{
    uint64_t v = 0;
    for (int i = 7; i >= 0; i--) {
        v = (v << 8) | p[i];
    }
    int64_t s;
    memcpy(&s, &v, sizeof s);
    return s;
}

static void api_edges(void)
{
    int64_t lo, hi, v;
    for (int32_t i = -2; i < JFW_N_PARAMS + 2; i++) {
        const char *nm = jfw_param_name(i);
        jfw_err_t e = jfw_param_range(i, &lo, &hi);
        CHECK((nm != NULL) == (e == JFW_OK));
        CHECK(e != JFW_OK || lo <= hi);
        if (jfw_param_default(i, &v)) {
            CHECK(e == JFW_OK && v >= lo && v <= hi);
        }
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static int once;
    if (!once) { api_edges(); once = 1; }
    if (size < 1) {
        return 0;
    }
    jfw_params_t p;
    size_t pos = 1;
    if ((data[0] & 1u) == 0) {
        memset(&p, 0, sizeof p);
        size_t n = size - 1 < sizeof p ? size - 1 : sizeof p;
        memcpy(&p, data + 1, n);
        pos += n;
    } else {
        p = JFW_TOML_DEFAULTS;
        jfw_params_defaults(&p);
        while (pos + 10 <= size && pos < 1 + 10 * 16) {
            int32_t idx = (int8_t)data[pos];
            uint8_t op = data[pos + 1];
            int64_t v = rd64(data + pos + 2);
            pos += 10;
            int64_t lo, hi;
            if ((op & 1u) && jfw_param_range(idx, &lo, &hi) == JFW_OK) {
                uint64_t span = (uint64_t)hi - (uint64_t)lo + 1u;   /* hi - lo < 2^63: no wrap */
                v = (int64_t)((uint64_t)lo + (uint64_t)v % span);
                if (op & 2u) {
                    v = (op & 4u) ? hi : lo;                 /* the exact edges */
                }
            }
            jfw_err_t e = jfw_param_set(&p, idx, v);
            CHECK((e == JFW_OK) == (idx >= 0 && idx < JFW_N_PARAMS));
            int64_t back;
            if (e == JFW_OK) {
                CHECK(jfw_param_get(&p, idx, &back) == JFW_OK && back == v);
            }
        }
    }

    /* the loader: a rejected block leaves the configuration in use untouched */
    jfw_config_t cfg;
    memset(&cfg, 0xA5, sizeof cfg);
    jfw_config_t before = cfg;
    int32_t bad = 12345;
    jfw_err_t e = jfw_params_load(&cfg, &p, &bad);
    if (e != JFW_OK) {
        CHECK(e == JFW_E_PARAM_RANGE || e == JFW_E_PARAM_NOT_INTEGER || e == JFW_E_PARAM_DERIVED);
        CHECK(bad >= 0 && bad < JFW_N_PARAMS);
        CHECK(memcmp(&cfg, &before, sizeof cfg) == 0);
        return 0;
    }
    CHECK(bad == -1);
    /* An accepted block holds no silently wrapped constant: every gain the parameters make
     * positive is positive in its format (a wrap to negative is what UBSan cannot see, since the
     * narrowing casts are explicit), and the saturation and the state bound are usable. */
    CHECK(cfg.pll_g1_q30 > 0 && cfg.pll_g2_q16 >= 0 && cfg.pll_kp_q16 > 0);
    CHECK(cfg.ts_q36 > 0 && cfg.l_q16 >= 0 && cfg.j_q24 > 0 && cfg.k1_q16 > 0 && cfg.w_q24 > 0);
    CHECK(cfg.kp_q20 >= 0 && cfg.kd_q20 >= 0 && cfg.fc_q16 >= 0 && cfg.fs_q16 >= 0 && cfg.b_q16 >= 0);
    CHECK(cfg.tau_max_q16 > 0 && cfg.x_sat_q28 >= 256 && cfg.count_max > 0);

    jfw_joint_t j;
    jfw_init(&j);
    CHECK(jfw_configure(&j, &p, &bad) == JFW_OK);
    CHECK(jfw_wd_arm(&j, JFW_STREAM_MASK_ALL) == JFW_OK);
    for (int k = 0; k < 64; k++) {
        jfw_inputs_t in;
        uint8_t b[14] = {0};
        for (size_t i = 0; i < sizeof b; i++) {
            b[i] = pos < size ? data[pos++] : (uint8_t)(k * 37 + (int)i);
        }
        int32_t c;
        memcpy(&c, b, 4);
        in.enc_count = c % (j.cfg.count_max + 1);               /* mostly in range */
        memcpy(&in.pos_ref_q24, b + 4, 4);
        in.vel_ref_q22 = (int32_t)((uint32_t)b[8] << 16 | (uint32_t)b[9] << 8) - (1 << 23);
        in.tau_ff_q16 = (int32_t)((uint32_t)b[10] << 16 | (uint32_t)b[11] << 8) - (1 << 23);
        in.mode = (uint8_t)(b[12] % 4u);                        /* 3 is invalid */
        if (b[13] & 1u) {
            in.pos_ref_q24 /= 64;                   /* within the window often */
        }
        jfw_outputs_t out;
        jfw_err_t s = jfw_step(&j, &in, &out);
        CHECK(out.tau_cmd_q16 <= j.cfg.tau_max_q16 && out.tau_cmd_q16 >= -j.cfg.tau_max_q16);
        if (s != JFW_OK) {
            CHECK(out.tau_cmd_q16 == 0);
        }
        if (j.status == JFW_STATUS_FAULT) {
            CHECK(s == JFW_E_FAULT_ACTIVE || s == JFW_E_LIMIT_POSITION || s == JFW_E_LIMIT_VELOCITY);
            CHECK(jfw_clear_fault(&j) == JFW_OK);
        }
        if (b[13] & 2u) {
            (void)jfw_wd_feed(&j, b[13] % 4u);
        }
        (void)jfw_wd_tick(&j);
    }
    return 0;
}
