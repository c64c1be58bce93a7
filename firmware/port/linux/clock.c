/* clock.c - see clock.h. */
#define _GNU_SOURCE   /* nanosleep with -std=c11 */
#include "clock.h"

#include <time.h>

#if defined(__x86_64__)
#include <cpuid.h>
#include <x86intrin.h>
#endif

static int64_t mono_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000 + (int64_t)(ts.tv_nsec / 1000);
}

#if defined(__x86_64__)

#define CAL_NS 20000000L        /* the first rate's interval */
#define ANCHOR_US 1000000       /* CLOCK_MONOTONIC read again after this much TSC time */

static struct {
    int tsc;
    uint64_t tsc_start;         /* the rate's baseline: the first anchor */
    int64_t us_start;
    uint64_t tsc_anchor;        /* the latest anchor */
    int64_t us_anchor;
    uint64_t ticks_per_ms;
    uint64_t next_anchor;       /* the TSC value that triggers the next anchor */
    int64_t last_us;
} c;

static int invariant_tsc(void)
{
    unsigned a, b, cx, d;
    if (__get_cpuid_max(0x80000000u, NULL) < 0x80000007u) {
        return 0;
    }
    __cpuid(0x80000007u, a, b, cx, d);
    return (int)((d >> 8) & 1u);
}

/* ticks * 1000 / us without overflowing 64 bits over any baseline (no __int128 in ISO C) */
static uint64_t per_ms(uint64_t ticks, uint64_t us)
{
    return (ticks / us) * 1000u + ((ticks % us) * 1000u) / us;
}

static void anchor(uint64_t t, int64_t us)
{
    c.tsc_anchor = t;
    c.us_anchor = us;
    c.next_anchor = t + c.ticks_per_ms * (ANCHOR_US / 1000);
}

void fj_clock_init(void)
{
    c.tsc = 0;
    if (!invariant_tsc()) {
        return;
    }
    c.us_start = mono_us();
    c.tsc_start = __rdtsc();
    struct timespec ts = {.tv_sec = 0, .tv_nsec = CAL_NS};
    nanosleep(&ts, NULL);
    int64_t us = mono_us();
    uint64_t t = __rdtsc();
    if (us - c.us_start < CAL_NS / 2000 || t <= c.tsc_start) {
        return;       /* the sleep was cut short or the TSC did not move: keep the system clock */
    }
    c.ticks_per_ms = per_ms(t - c.tsc_start, (uint64_t)(us - c.us_start));
    if (c.ticks_per_ms == 0) {
        return;
    }
    anchor(t, us);
    c.last_us = us;
    c.tsc = 1;
}

int64_t fj_clock_us(void)
{
    if (!c.tsc) {
        return mono_us();
    }
    uint64_t t = __rdtsc();
    int64_t us;
    if (t < c.tsc_anchor || t >= c.next_anchor) {
        us = mono_us();
        t = __rdtsc();
        if (us > c.us_start && t > c.tsc_start) {
            uint64_t r = per_ms(t - c.tsc_start, (uint64_t)(us - c.us_start));
            if (r > 0) {
                c.ticks_per_ms = r;
            }
        }
        anchor(t, us);
    } else {
        us = c.us_anchor + (int64_t)(((t - c.tsc_anchor) * 1000u) / c.ticks_per_ms);
    }
    if (us < c.last_us) {
        us = c.last_us;     /* a re-anchoring never steps the clock back */
    }
    c.last_us = us;
    return us;
}

int fj_clock_is_tsc(void)
{
    return c.tsc;
}

#else

void fj_clock_init(void) {}

int64_t fj_clock_us(void)
{
    return mono_us();
}

int fj_clock_is_tsc(void)
{
    return 0;
}

#endif
