/* nv_fixed.h - signed Q16.16 fixed point, saturating.
 *
 * Format: q16_t is an int32_t holding value * 65536. Range [-32767.99998, +32767.99998],
 * resolution 1/65536 (1.5e-5).
 *
 * Saturation rules (documented in docs/fixed_point.md, relied on by the GP compiler's
 * constant folding in nervo.host, which mirrors these functions bit for bit):
 *   - every result is clamped to [NV_Q16_MIN, NV_Q16_MAX] = [-(2^31 - 1), 2^31 - 1];
 *     INT32_MIN is never produced, so negation never overflows;
 *   - intermediates are 64-bit, so add, sub and mul are exact before the clamp;
 *   - mul rounds to nearest, ties toward +infinity: (a*b + 2^15) >> 16 (arithmetic shift).
 * GP programs multiply freely: saturating keeps a runaway program bounded instead of
 * wrapping it to the opposite sign.
 *
 * Requires arithmetic right shift of negative signed integers (gcc, clang, arm-none-eabi-gcc).
 */
#ifndef NV_FIXED_H
#define NV_FIXED_H

#include <stdint.h>

typedef int32_t q16_t;

#define NV_Q16_ONE  ((q16_t)65536)
#define NV_Q16_HALF ((q16_t)32768)
#define NV_Q16_MAX  ((q16_t)INT32_MAX)
#define NV_Q16_MIN  ((q16_t)(-INT32_MAX))

/* Compile-time conversion of a literal; never used in the control tick. */
#define NV_Q16_FROM_INT(i) ((q16_t)((i) * 65536))

static inline q16_t nv_q16_sat64(int64_t v)
{
    if (v > (int64_t)NV_Q16_MAX) return NV_Q16_MAX;
    if (v < (int64_t)NV_Q16_MIN) return NV_Q16_MIN;
    return (q16_t)v;
}

/* 32 x 32 -> 64-bit products, exact. ARMv6-M (the OpenRB-150's Cortex-M0+) has no UMULL or
 * SMULL: GCC turns (uint64_t)a * b into a call to __aeabi_lmul, a whole 64 x 64 multiply. Four
 * 16 x 16 MULS and the carries give the same 64 bits for about a third of the instructions
 * (docs/fixed_point.md "Products on a Cortex-M0+"). Other targets keep the one instruction;
 * NV_FIXED_SPLIT_MUL forces the split forms anywhere (firmware/tests/test_fixed.c). */
static inline uint64_t nv_umul64(uint32_t a, uint32_t b)
{
#if defined(__ARM_ARCH_6M__) || defined(NV_FIXED_SPLIT_MUL)
    const uint32_t al = a & 0xFFFFu, ah = a >> 16, bl = b & 0xFFFFu, bh = b >> 16;
    const uint32_t ll = al * bl, lh = al * bh, hl = ah * bl, hh = ah * bh;
    const uint32_t mid = lh + hl;                       /* may carry out: weight 2^48 */
    const uint32_t mid_carry = mid < lh ? 0x10000u : 0u;
    const uint32_t lo = ll + (mid << 16);
    const uint32_t hi = hh + (mid >> 16) + mid_carry + (lo < ll ? 1u : 0u);
    return ((uint64_t)hi << 32) | lo;
#else
    return (uint64_t)a * b;
#endif
}

/* Signed: the unsigned product of the two's-complement bits, less 2^32 b for a negative a and
 * 2^32 a for a negative b (mod 2^64). */
static inline int64_t nv_smul64(int32_t a, int32_t b)
{
#if defined(__ARM_ARCH_6M__) || defined(NV_FIXED_SPLIT_MUL)
    const uint64_t p = nv_umul64((uint32_t)a, (uint32_t)b);
    const uint32_t fix = (a < 0 ? (uint32_t)b : 0u) + (b < 0 ? (uint32_t)a : 0u);
    return (int64_t)(p - ((uint64_t)fix << 32));
#else
    return (int64_t)a * (int64_t)b;
#endif
}

#if defined(__ARM_ARCH_6M__) || defined(NV_FIXED_SPLIT_MUL)
/* ARMv6-M: the same bits in 32-bit work. GCC keeps the 64-bit sum of nv_q16_sat64 in a register
 * pair that Thumb-1's eight low registers cannot hold next to the VM's state, and spills it. The
 * wrapped sum r overflowed when a and b have one sign and r the other; a sum of exactly INT32_MIN
 * is below NV_Q16_MIN. */
static inline q16_t nv_q16_from_u32(uint32_t r)
{
    if (r == 0x80000000u) return NV_Q16_MIN;
    return r <= (uint32_t)INT32_MAX ? (q16_t)r : -(q16_t)(~r) - 1;
}
static inline q16_t nv_q16_add(q16_t a, q16_t b)
{
    const uint32_t r = (uint32_t)a + (uint32_t)b;
    if (((r ^ (uint32_t)a) & (r ^ (uint32_t)b)) >> 31) return a < 0 ? NV_Q16_MIN : NV_Q16_MAX;
    return nv_q16_from_u32(r);
}
static inline q16_t nv_q16_sub(q16_t a, q16_t b)
{
    const uint32_t r = (uint32_t)a - (uint32_t)b;
    if ((((uint32_t)a ^ (uint32_t)b) & (r ^ (uint32_t)a)) >> 31)
        return a < 0 ? NV_Q16_MIN : NV_Q16_MAX;
    return nv_q16_from_u32(r);
}

/* min(floor((a b + rc) / 2^16), NV_Q16_MAX) for magnitudes a, b <= 2^31 and rc <= 2^15, in
 * 32-bit work: with 16-bit halves the terms dropped by the shift are multiples of 2^16, so
 *   (a b + rc) >> 16 = ah bh 2^16 + ah bl + al bh + ((al bl + rc) >> 16)
 * exactly, and ah bh >= 2^15 alone is past NV_Q16_MAX. */
static inline uint32_t nv_mag_mul_r16(uint32_t a, uint32_t b, uint32_t rc)
{
    const uint32_t al = a & 0xFFFFu, ah = a >> 16, bl = b & 0xFFFFu, bh = b >> 16;
    const uint32_t hh = ah * bh;
    if (hh >= 0x8000u) return (uint32_t)NV_Q16_MAX;
    const uint32_t r = (hh << 16) + ((al * bl + rc) >> 16);   /* <= 2^31 - 1 */
    const uint32_t c = ah * bl + al * bh;                      /* each < 2^31 */
    return c > (uint32_t)NV_Q16_MAX - r ? (uint32_t)NV_Q16_MAX : r + c;
}

/* The product's magnitude m = |a| |b|: (a b + 2^15) >> 16 is (m + 2^15) >> 16 for a b >= 0 and
 * -((m + 2^15 - 1) >> 16) for a b < 0 (floor of a negative number); either saturates to the
 * same bound as its magnitude, since NV_Q16_MIN = -NV_Q16_MAX. */
static inline q16_t nv_q16_mul(q16_t a, q16_t b)
{
    const uint32_t ma = a < 0 ? 0u - (uint32_t)a : (uint32_t)a;
    const uint32_t mb = b < 0 ? 0u - (uint32_t)b : (uint32_t)b;
    if ((a ^ b) < 0) return -(q16_t)nv_mag_mul_r16(ma, mb, 0x7FFFu);
    return (q16_t)nv_mag_mul_r16(ma, mb, 0x8000u);
}
#else
static inline q16_t nv_q16_add(q16_t a, q16_t b) { return nv_q16_sat64((int64_t)a + (int64_t)b); }
static inline q16_t nv_q16_sub(q16_t a, q16_t b) { return nv_q16_sat64((int64_t)a - (int64_t)b); }

static inline q16_t nv_q16_mul(q16_t a, q16_t b)
{
    return nv_q16_sat64((nv_smul64(a, b) + (int64_t)NV_Q16_HALF) >> 16);
}
#endif

/* nv_q16_mul(a, b) for a >= 0 and b >= 0 (the CPG's coupling products: weights are checked >= 0
 * at init, outputs are rectified): the same bits. On ARMv6-M it is nv_mag_mul_r16 alone, without
 * nv_q16_mul's signs. */
static inline q16_t nv_q16_mul_nonneg(q16_t a, q16_t b)
{
#if defined(__ARM_ARCH_6M__) || defined(NV_FIXED_SPLIT_MUL)
    return (q16_t)nv_mag_mul_r16((uint32_t)a, (uint32_t)b, 0x8000u);
#else
    return nv_q16_mul(a, b);
#endif
}

/* The CPG's ARMv6-M forms (nv_cpg.c, docs/fixed_point.md "The network's tick on a Cortex-M0+"):
 * 32-bit multiplies only, valid inside stated ranges that nv_cpg.c checks before using them.
 * a = ah 2^16 + al and b = bh 2^16 + bl below are 16-bit halves, the high half signed where the
 * value is (arithmetic >> 16), the low half in [0, 2^16). A term that is a multiple of 2^16
 * passes through the rounding shift unchanged, which is what every form rests on. */

/* (p + 2^15) >> 16 for any 32-bit p, as ((p >> 15) + 1) >> 1: the same floor, with no carry out
 * of 32 bits and no constant to hold in a register. */
static inline uint32_t nv_round16(uint32_t p) { return ((p >> 15) + 1u) >> 1; }

/* nv_q16_mul_nonneg(w, y) when w >= 0, y >= 0 and w y < 2^46 (no saturation):
 *   (w y + 2^15) >> 16 = wh y + wl yh + ((wl yl + 2^15) >> 16),
 * where wh y <= w y / 2^16 < 2^30 and wl yh <= y: every term and the sum fit 32 bits. */
static inline q16_t nv_q16_mul_nonneg_small(q16_t w, q16_t y)
{
    const uint32_t wl = (uint32_t)w & 0xFFFFu, wh = (uint32_t)w >> 16;
    const uint32_t yl = (uint32_t)y & 0xFFFFu, yh = (uint32_t)y >> 16;
    return (q16_t)(wh * (uint32_t)y + wl * yh + nv_round16(wl * yl));
}

/* nv_q16_mul(b, v) when |b| |v| < 2^45 and |v| < 2^27 (no saturation, |result| < 2^29):
 *   (b v + 2^15) >> 16 = bh v + bl vh + ((bl vl + 2^15) >> 16),
 * with |bh v| < 2^29 + 2^27 and |bl vh| < 2^27, so every partial sum fits int32. */
static inline q16_t nv_q16_mul_small(q16_t b, q16_t v)
{
    const int32_t bh = b >> 16, vh = v >> 16;
    const uint32_t bl = (uint32_t)b & 0xFFFFu, vl = (uint32_t)v & 0xFFFFu;
    return (q16_t)((uint32_t)bh * (uint32_t)v + bl * (uint32_t)vh + nv_round16(bl * vl));
}

/* (a b + 2^15) >> 16 in 64 bits, exact, for 0 <= a < 2^31 and any b (the CPG's Q2.30 step
 * coefficient times a Q16 derivative, giving a Q30 increment). With d = al bh,
 *   = ah bh 2^16 + d + ah bl + ((al bl + 2^15) >> 16)
 *   = (ah bh + (d >> 16)) 2^16 + ((d & 0xFFFF) + ah bl + ((al bl + 2^15) >> 16)),
 * where |ah bh| < 2^30, |d| < 2^31 and the second bracket is in [0, 2^32): two 32-bit values and
 * one shift into 64 bits, where nv_smul64 builds the whole 64-bit product first. */
static inline int64_t nv_mul_r16_wide(int32_t a, int32_t b)
{
#if defined(__ARM_ARCH_6M__) || defined(NV_FIXED_SPLIT_MUL)
    const int32_t ah = a >> 16, bh = b >> 16;
    const uint32_t al = (uint32_t)a & 0xFFFFu, bl = (uint32_t)b & 0xFFFFu;
    const int32_t d = (int32_t)al * bh;
    const int32_t hi = ah * bh + (d >> 16);
    const uint32_t lo = ((uint32_t)d & 0xFFFFu) + (uint32_t)ah * bl + nv_round16(al * bl);
    return (int64_t)hi * 65536 + lo;
#else
    return ((int64_t)a * b + (int64_t)NV_Q16_HALF) >> 16;
#endif
}

/* nv_mul_r16_wide(a, b), 0 <= a < 2^31, regrouped at bit 14 for the CPG's fused step (nv_cpg.c):
 * the value is *h 2^14 + *l with *l in [0, 2^14). From hi 2^16 + lo (nv_mul_r16_wide's two
 * values, lo in [0, 2^32)), *h = 4 hi + (lo >> 14). Returns hi, |hi| < 2^30 + 2^15, for the
 * caller's range check: *h is the value's only when |hi| < 2^24, and then |*h| < 2^26 + 2^18
 * (outside it 4 hi wraps; unsigned, so without undefined behaviour). 32-bit work on any target. */
static inline int32_t nv_mul_r16_q14(int32_t a, int32_t b, int32_t *h, uint32_t *l)
{
    const int32_t ah = a >> 16, bh = b >> 16;
    const uint32_t al = (uint32_t)a & 0xFFFFu, bl = (uint32_t)b & 0xFFFFu;
    const int32_t d = (int32_t)al * bh;
    const int32_t hi = ah * bh + (d >> 16);
    const uint32_t lo = ((uint32_t)d & 0xFFFFu) + (uint32_t)ah * bl + nv_round16(al * bl);
    *h = (int32_t)(((uint32_t)hi << 2) + (lo >> 14));
    *l = lo & 0x3FFFu;
    return hi;
}

/* floor(t / 6) for 0 <= t < 6 2^14: (t 43691) >> 18, where 6 43691 = 2^18 + 2, so the product
 * is t / 6 + t / (3 2^18) over 2^18, at most 1/8 above t / 6, whose fraction is at most 5/6: the
 * floor is the same; and t 43691 <= 98303 43691 < 2^32. */
static inline uint32_t nv_div6_small(uint32_t t) { return (t * 43691u) >> 18; }

/* RK4's 1/6 (nv_cpg.c's nv_div6: |s| R / 2^32 rounded, R = round(2^32 / 6) = (2^32 + 2) / 6, the
 * sign put back) of s = sh 2^14 + sl, |sh| < 2^29, 0 <= sl < 6 2^14, in 32-bit work: the quotient
 * is *qh 2^14 + *ql with |*ql| < 2^14 and *qh, *ql of the quotient's sign. With m = |s|,
 *   (m R + 2^31) / 2^32 = (m + 3 + m / 2^31) / 6,
 * and its floor is that of n / 6 for the integer n = m + 3 + floor(m / 2^31) (the dropped
 * fraction is below 1, and n / 6 reaches the next integer only at a multiple of 6). n < 2^43 + 2^14
 * is divided by 6 in base 2^14, most significant digit first, each step nv_div6_small. */
static inline void nv_div6_q14(int32_t sh, uint32_t sl, int32_t *qh, int32_t *ql)
{
    int32_t t = sh + (int32_t)(sl >> 14);               /* s = t 2^14 + l */
    uint32_t l = sl & 0x3FFFu;
    const int neg = t < 0;
    uint32_t mh, ml;                                    /* m = mh 2^14 + ml */
    if (neg) {
        mh = (uint32_t)-t - (l != 0u);
        ml = (0x4000u - l) & 0x3FFFu;
    } else {
        mh = (uint32_t)t;
        ml = l;
    }
    ml += 3u + (mh >> 17);                              /* + 3 + floor(m / 2^31) */
    mh += ml >> 14;
    ml &= 0x3FFFu;
    const uint32_t t2 = mh >> 14, q2 = nv_div6_small(t2);               /* t2 < 2^15 + 1 */
    const uint32_t t1 = ((t2 - 6u * q2) << 14) | (mh & 0x3FFFu), q1 = nv_div6_small(t1);
    const uint32_t t0 = ((t1 - 6u * q1) << 14) | ml, q0 = nv_div6_small(t0);
    const int32_t h = (int32_t)((q2 << 14) + q1);
    *qh = neg ? -h : h;
    *ql = neg ? -(int32_t)q0 : (int32_t)q0;
}

/* H(x) of the thesis (table 3.2): 1 if x >= 0 else 0. */
static inline q16_t nv_q16_step(q16_t x) { return x >= 0 ? NV_Q16_ONE : 0; }
/* Max(x) of the thesis: x if x >= 0 else 0 (a rectifier). */
static inline q16_t nv_q16_relu(q16_t x) { return x >= 0 ? x : 0; }

static inline q16_t nv_q16_clamp(q16_t x, q16_t lo, q16_t hi)
{
    return x < lo ? lo : (x > hi ? hi : x);
}

#endif /* NV_FIXED_H */
