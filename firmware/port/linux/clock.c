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

/* CLOCK_MONOTONIC and the TSC read as one pair: the TSC on both sides of the system call, their
 * midpoint, retried while the two lie far apart (the process preempted in between would put the
 * anchor, and for a second every reading, off by the preemption). */
#define PAIR_MAX_TICKS 200000u    /* ~70 us at 3 GHz: far above the call's own ~5 us inside UML */

static void pair(int64_t *us, uint64_t *t)
{
    for (int i = 0; i < 8; i++) {
        uint64_t t0 = __rdtsc();
        *us = mono_us();
        uint64_t t1 = __rdtsc();
        *t = t0 + (t1 - t0) / 2u;
        if (t1 >= t0 && t1 - t0 < PAIR_MAX_TICKS) {
            return;
        }
    }
}

/* ticks * 1000 / us without overflowing 64 bits over any baseline (no __int128 in ISO C) */
static uint64_t per_ms(uint64_t ticks, uint64_t us)
{
    return (ticks / us) * 1000u + ((ticks % us) * 1000u) / us;
}

/* The next anchor after as long as the baseline so far, at most ANCHOR_US: the rate's error
 * (the pairs' jitter over the baseline) times the time until the next anchor stays at the jitter,
 * from the 20 ms calibration on, instead of growing for a whole second. */
static void anchor(uint64_t t, int64_t us)
{
    int64_t next_us = us - c.us_start;
    next_us = next_us < CAL_NS / 1000 ? CAL_NS / 1000 : (next_us > ANCHOR_US ? ANCHOR_US : next_us);
    c.tsc_anchor = t;
    c.us_anchor = us;
    c.next_anchor = t + c.ticks_per_ms * (uint64_t)next_us / 1000u;
}

void fj_clock_init(void)
{
    c.tsc = 0;
    if (!invariant_tsc()) {
        return;
    }
    pair(&c.us_start, &c.tsc_start);
    struct timespec ts = {.tv_sec = 0, .tv_nsec = CAL_NS};
    nanosleep(&ts, NULL);
    int64_t us;
    uint64_t t;
    pair(&us, &t);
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
        pair(&us, &t);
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
