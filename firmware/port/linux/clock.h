/* clock.h - the lockstep loop's monotonic clock, microseconds.
 *
 * Why not clock_gettime alone: inside User Mode Linux (the HIL rig where the kernel has no CAN)
 * it is a system call of ~5 us, one of the three a lockstep driver makes per pass, and every guest
 * process shares one virtual CPU; on an ordinary host it is a ~20 ns vDSO call. On x86-64 with an
 * invariant TSC (CPUID 0x80000007 EDX bit 8) the clock is the TSC, converted with a rate measured
 * against CLOCK_MONOTONIC over 20 ms at init and re-anchored to CLOCK_MONOTONIC after as long
 * as it has run, at most once a second of TSC time (the rate each time from the whole baseline;
 * each anchor a pair of readings the TSC brackets), never going backwards: within ~10 us of
 * CLOCK_MONOTONIC (clock_check). Elsewhere, or
 * without that CPU feature, it is CLOCK_MONOTONIC. The paced loop keeps CLOCK_MONOTONIC: it
 * sleeps with clock_nanosleep on that clock's absolute deadlines. */
#ifndef FJ_CLOCK_H
#define FJ_CLOCK_H

#include <stdint.h>

/* Chooses the source and calibrates it (sleeps 20 ms when the TSC is used). */
void fj_clock_init(void);

/* Microseconds of CLOCK_MONOTONIC's time base, non-decreasing. */
int64_t fj_clock_us(void);

/* 1 when fj_clock_us reads the TSC, 0 when it calls clock_gettime. */
int fj_clock_is_tsc(void);

#endif
