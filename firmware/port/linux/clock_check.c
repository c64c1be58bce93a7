/* clock_check - fj_clock_us against CLOCK_MONOTONIC over `seconds` (default 2.5, so that the
 * clock re-anchors twice): prints "source tsc|syscall max_dev_us N backwards N reads N" and exits
 * 0 (tests/test_procs.py judges the numbers). */
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "clock.h"

static long long mono_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000000 + ts.tv_nsec / 1000;
}

int main(int argc, char **argv)
{
    double seconds = argc > 1 ? atof(argv[1]) : 2.5;
    fj_clock_init();
    long long end = mono_us() + (long long)(seconds * 1e6);
    long long max_dev = 0, backwards = 0, reads = 0, last = 0;
    while (mono_us() < end) {
        long long a = mono_us();
        long long t = (long long)fj_clock_us();
        long long b = mono_us();
        /* t must lie within [a, b]: any deviation outside it is the clock's error */
        long long dev = t < a ? a - t : (t > b ? t - b : 0);
        max_dev = dev > max_dev ? dev : max_dev;
        backwards += t < last;
        last = t;
        reads++;
        struct timespec ts = {.tv_sec = 0, .tv_nsec = 1000000};
        nanosleep(&ts, NULL);
    }
    printf("source %s max_dev_us %lld backwards %lld reads %lld\n", fj_clock_is_tsc() ? "tsc" : "syscall",
           max_dev, backwards, reads);
    return 0;
}
