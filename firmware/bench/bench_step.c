/* bench_step.c - runs N control steps of one joint in one mode, for callgrind.
 *
 *   bench_step MODE N [dump]   MODE 0 = FF_ONLY, 1 = PD, 2 = PD_VS, 3 = PD_VS_DOB (issue 11)
 *
 * Parameters are Table II / Table I (plant.toml, control.toml defaults) in micro-units. The
 * encoder follows a 0.5 Hz, 1 rad sine plus a 2 Hz ripple so the PLL, the friction (velocity
 * through zero) and the hysteresis (reversals) take their usual paths; the inputs are computed
 * before the timed loop, and run_bench.py counts only inside jfw_step (--toggle-collect).
 * With "dump", callgrind writes its counts after every step (a client request, a no-op outside
 * valgrind): run_bench.py reads each step's cost from them, for the worst step.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include <valgrind/callgrind.h>

#include "jointfw.h"
#include "toml_defaults.h"   /* generated from the TOML files (firmware/tools/gen_params_header.py) */


int main(int argc, char **argv)
{
    if (argc != 3 && argc != 4) {
        fprintf(stderr, "usage: %s MODE N [dump]\n", argv[0]);
        return 2;
    }
    int mode = atoi(argv[1]);
    long n = atol(argv[2]);
    int dump = argc == 4;
    if (mode < 0 || mode > 3 || n <= 0) {
        return 2;
    }
    jfw_inputs_t *in = calloc((size_t)n, sizeof *in);
    if (!in) {
        return 1;
    }
    const double pi = 3.14159265358979323846;
    for (long k = 0; k < n; k++) {
        double t = (double)k * 1e-3;
        double th = sin(2 * pi * 0.5 * t) + 0.05 * sin(2 * pi * 2.0 * t);
        in[k].enc_count = (int32_t)floor(th / (2 * pi) * 16384.0);
        in[k].pos_ref_q24 = (int32_t)lround(sin(2 * pi * 0.5 * t) * 16777216.0);
        in[k].vel_ref_q22 = (int32_t)lround(pi * cos(2 * pi * 0.5 * t) * 4194304.0);
        in[k].tau_ff_q16 = (int32_t)lround(100.0 * sin(2 * pi * 0.5 * t) * 65536.0);
        in[k].mode = (uint8_t)mode;
    }
    jfw_joint_t j;
    jfw_init(&j);
    int32_t bad;
    jfw_params_t p = JFW_TOML_DEFAULTS;
    jfw_params_defaults(&p);               /* limits and watchdog fields (issue 5) */
    if (jfw_configure(&j, &p, &bad) != JFW_OK) {
        fprintf(stderr, "configure failed at field %d\n", bad);
        return 1;
    }
    jfw_outputs_t out;
    long long chk = 0;
    for (long k = 0; k < n; k++) {
        if (jfw_step(&j, &in[k], &out) != JFW_OK) {
            return 1;
        }
        chk += out.tau_cmd_q16;
        if (dump) {
            CALLGRIND_DUMP_STATS;
        }
    }
    printf("steps %ld mode %d checksum %lld sizeof(jfw_joint_t) %zu\n", n, mode, chk, sizeof j);
    free(in);
    return 0;
}
