/* fuzz_param_file.c - libFuzzer harness of joint_fw's parameter-file parser (pf_parse,
 * port/linux/param_file.c): any text either is rejected with a one-line message and the output
 * block untouched, or gives a block whose every field is inside its range, which written back as
 * a file parses to the same block. No input makes it read or write outside its buffers (ASan) or
 * overflow (UBSan). */
#include <inttypes.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "jointfw.h"
#include "param_file.h"

#define CHECK(c) do { if (!(c)) { fprintf(stderr, "fuzz_param_file: check failed at line %d: %s\n", __LINE__, #c); abort(); } } while (0)

/* the block as a file, in the format sim_plant's params_file_text writes */
static size_t write_file(const jfw_params_t *p, char *buf, size_t cap)
{
    size_t n = 0;
    for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
        int64_t v = 0;
        CHECK(jfw_param_get(p, i, &v) == JFW_OK);
        uint64_t a = v < 0 ? (uint64_t)0 - (uint64_t)v : (uint64_t)v;
        int w = snprintf(buf + n, cap - n, "%s %s%" PRIu64 ".%06" PRIu64 "\n", jfw_param_name(i),
                         v < 0 ? "-" : "", a / 1000000u, a % 1000000u);
        CHECK(w > 0 && (size_t)w < cap - n);
        n += (size_t)w;
    }
    return n;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static jfw_params_t out;
    static jfw_params_t canary;
    char err[256];
    memset(&canary, 0xA5, sizeof canary);
    out = canary;
    memset(err, 0, sizeof err);
    int rc = pf_parse((const char *)data, size, "fuzz", NULL, &out, err, sizeof err);
    if (rc != 0) {
        CHECK(memcmp(&out, &canary, sizeof out) == 0);          /* nothing half-written */
        const char *z = memchr(err, '\0', sizeof err);
        CHECK(z != NULL && z != err);                           /* one message, terminated */
        size_t len = (size_t)(z - err);
        CHECK(memchr(err, '\n', len) == NULL);                  /* ... on one line */
        CHECK(rc == -1 || (rc >= 1 && (size_t)rc <= size + 1));
        return 0;
    }
    for (int32_t i = 0; i < JFW_N_PARAMS; i++) {
        int64_t v = 0;
        int64_t lo = 0;
        int64_t hi = 0;
        CHECK(jfw_param_get(&out, i, &v) == JFW_OK && jfw_param_range(i, &lo, &hi) == JFW_OK);
        CHECK(v >= lo && v <= hi);
    }
    static char text[JFW_N_PARAMS * 80];
    size_t n = write_file(&out, text, sizeof text);
    jfw_params_t again;
    CHECK(pf_parse(text, n, "again", NULL, &again, err, sizeof err) == 0);
    CHECK(memcmp(&again, &out, sizeof out) == 0);
    return 0;
}
