/* q.h - fixed-point primitives of the core: saturation, rounding shifts, saturating add/mul.
 *
 * Rules (FIXED_POINT.md "Rounding"): every narrowing right shift rounds to nearest, ties towards
 * +inf ((x + 2^(s-1)) >> s); every narrowing to 32 bit saturates. No signed overflow: operands of
 * additions are widened to 64 bit first; no left shift of a negative value: scaling up is a
 * multiplication by 2^s on int64 (callers keep |x| 2^s below 2^63, stated at each use).
 * Right shift of a negative value is implementation-defined in C11; the core requires the
 * arithmetic shift every target compiler (gcc, clang, arm-none-eabi-gcc) implements.
 */
#ifndef JFW_Q_H
#define JFW_Q_H

#include <stdbool.h>
#include <stdint.h>

_Static_assert((-1 >> 1) == -1, "the core needs an arithmetic right shift of signed values");
_Static_assert(((int64_t)-5 >> 1) == -3, "the core needs an arithmetic right shift of int64");
_Static_assert((int32_t)(int64_t)0x1ffffffffLL == -1, "the core needs the modulo conversion to int32");

#define Q_INT32_MAX ((int32_t)0x7fffffff)
#define Q_INT32_MIN ((int32_t)(-0x7fffffff - 1))

/* in range iff the low word, sign-extended, is x: one compare of the high word with the low
 * word's sign on Cortex-M4 instead of two 64-bit compares (issue 12 item 4: q_sat32 is in every
 * narrowing). (int32_t)x out of range is implementation-defined; the core requires the modulo
 * conversion gcc, clang and arm-none-eabi-gcc implement (asserted above), and its value is then
 * only compared. An unsigned form, x + 2^31 < 2^32, was 23 instructions per step dearer. */
static inline int32_t q_sat32(int64_t x)
{
    int32_t lo = (int32_t)x;
    if ((int64_t)lo == x) {
        return lo;
    }
    return x < 0 ? Q_INT32_MIN : Q_INT32_MAX;
}

/* x * 2^-s rounded to nearest (ties up); s in 1..62 and |x| < 2^63 - 2^(s-1). */
static inline int64_t q_rshr64(int64_t x, unsigned s)
{
    return (x + ((int64_t)1 << (s - 1u))) >> s;
}

/* x * 2^s for |x| 2^s < 2^63 (a multiplication, so negative x is defined). */
static inline int64_t q_lsh64(int64_t x, unsigned s)
{
    return x * ((int64_t)1 << s);
}

static inline int32_t q_sadd(int32_t a, int32_t b) { return q_sat32((int64_t)a + b); }
static inline int32_t q_ssub(int32_t a, int32_t b) { return q_sat32((int64_t)a - b); }
static inline int32_t q_sneg(int32_t a) { return q_sat32(-(int64_t)a); }
static inline int32_t q_sabs(int32_t a) { return q_sat32(a < 0 ? -(int64_t)a : (int64_t)a); }

/* a * b * 2^-s rounded, saturated: the product of a Qa and a Qb value as Q(a+b-s). s in 1..62. */
static inline int32_t q_smul(int32_t a, int32_t b, unsigned s)
{
    return q_sat32(q_rshr64((int64_t)a * b, s));
}

/* leading zeros of v != 0: one CLZ on Cortex-M4 (and x86-64's LZCNT/BSR) */
static inline unsigned q_clz32(uint32_t v)
{
#if defined(__GNUC__) || defined(__clang__)
    return (unsigned)__builtin_clz(v);
#else
    unsigned n = 0;
    while (!(v & 0x80000000u)) { v <<= 1; n++; }
    return n;
#endif
}

static inline int64_t q_abs64(int64_t x) { return x < 0 ? -x : x; }   /* |x| < 2^63 */

static inline int64_t q_clamp64(int64_t x, int64_t lo, int64_t hi)
{
    return x < lo ? lo : (x > hi ? hi : x);
}

#endif
