/* test_fixed.c - the split 32 x 32 -> 64 products of nv_fixed.h (the ARMv6-M forms, which have
 * no UMULL/SMULL) give the same bits as the one-line 64-bit products, here forced on every
 * target with NV_FIXED_SPLIT_MUL: edge values crossed with each other, then 2 million pairs
 * from a fixed LCG. The products are checked against plain int64 arithmetic written out here,
 * not against the header's other branch; the CPG's ranged forms (nv_q16_mul_nonneg_small,
 * nv_q16_mul_small, nv_mul_r16_wide, nv_round16, and the fused step's nv_mul_r16_q14,
 * nv_div6_small, nv_div6_q14) likewise, at their ranges' edges too. */
#define NV_FIXED_SPLIT_MUL 1
#include "nv_fixed.h"
#include "nv_test.h"

static int64_t ref_sat(int64_t v)
{
    return v > INT32_MAX ? INT32_MAX : (v < -INT32_MAX ? -INT32_MAX : v);
}

static uint32_t lcg_state = 2463534242u;
static uint32_t lcg(void)
{
    lcg_state = lcg_state * 1664525u + 1013904223u;
    return lcg_state;
}

static int bad_u, bad_s, bad_q, bad_a, bad_n, bad_r, bad_ns, bad_ms, bad_w, bad_w14, bad_d6, n_ns,
    n_ms, n_w14, n_d6;

/* RK4's 1/6 as nv_cpg.c's int64 nv_div6 defines it, written out: |s| R / 2^32 rounded,
 * R = 715827883, through the 32-bit halves of |s| so no product overflows, the sign put back. */
static int64_t ref_div6(int64_t s)
{
    const uint64_t m = s < 0 ? (uint64_t)0 - (uint64_t)s : (uint64_t)s, r = 715827883u;
    const uint64_t q = (m >> 32) * r + (((m & 0xFFFFFFFFu) * r + (UINT64_C(1) << 31)) >> 32);
    return s < 0 ? -(int64_t)q : (int64_t)q;
}

/* nv_div6_q14 on s = sh 2^14 + sl wherever its range holds (|sh| < 2^29, 0 <= sl < 6 2^14). */
static void check_div6(int32_t sh, uint32_t sl)
{
    if (sh <= -(1 << 29) || sh >= (1 << 29) || sl >= 6u << 14) return;
    n_d6++;
    int32_t qh, ql;
    nv_div6_q14(sh, sl, &qh, &ql);
    const int64_t q = ref_div6((int64_t)sh * 16384 + sl);
    if ((int64_t)qh * 16384 + ql != q || ql <= -16384 || ql >= 16384 || (q > 0 && ql < 0) ||
        (q < 0 && ql > 0))
        bad_d6++;
}

static int64_t ref_abs(int32_t v) { return v < 0 ? -(int64_t)v : (int64_t)v; }

/* The CPG's ranged forms, each wherever its range holds (nv_fixed.h states them). */
static void check_ranged(uint32_t ua, uint32_t ub)
{
    int32_t a = (int32_t)ua, b = (int32_t)ub;
    if (nv_round16(ua) != (uint32_t)(((uint64_t)ua + 32768u) >> 16)) bad_r++;
    if (a >= 0 && b >= 0 && (int64_t)a * b < ((int64_t)1 << 46)) {
        n_ns++;
        if (nv_q16_mul_nonneg_small(a, b) != ((int64_t)a * b + 32768) >> 16) bad_ns++;
    }
    if (ref_abs(b) < ((int64_t)1 << 27) && ref_abs(a) * ref_abs(b) < ((int64_t)1 << 45)) {
        n_ms++;
        if (nv_q16_mul_small(a, b) != ((int64_t)a * b + 32768) >> 16) bad_ms++;
    }
    if (a >= 0 && nv_mul_r16_wide(a, b) != ((int64_t)a * b + 32768) >> 16) bad_w++;
    if (a >= 0) {
        int32_t h;
        uint32_t l;
        const int64_t k = ((int64_t)a * b + 32768) >> 16;
        const int32_t hi = nv_mul_r16_q14(a, b, &h, &l);
        /* hi is nv_mul_r16_wide's high value: k - hi 2^16 in [0, 2^32) */
        if (k - (int64_t)hi * 65536 < 0 || k - (int64_t)hi * 65536 >= ((int64_t)1 << 32)) bad_w14++;
        if (hi > -(1 << 24) && hi < (1 << 24)) {
            n_w14++;
            if ((int64_t)h * 16384 + l != k || l >= 16384u) bad_w14++;
        }
    }
    check_div6(a >> (ub % 32u), ub % (6u << 14));
}

static void check_pair(uint32_t ua, uint32_t ub)
{
    int32_t a = (int32_t)ua, b = (int32_t)ub;
    if (nv_umul64(ua, ub) != (uint64_t)ua * ub) bad_u++;
    if (nv_smul64(a, b) != (int64_t)a * b) bad_s++;
    if (a != INT32_MIN && b != INT32_MIN &&
        nv_q16_mul(a, b) != ref_sat(((int64_t)a * b + 32768) >> 16))
        bad_q++;
    if (nv_q16_add(a, b) != ref_sat((int64_t)a + b)) bad_a++;
    if (nv_q16_sub(a, b) != ref_sat((int64_t)a - b)) bad_a++;
    if (a >= 0 && b >= 0 && nv_q16_mul_nonneg(a, b) != ref_sat(((int64_t)a * b + 32768) >> 16))
        bad_n++;
}

int main(void)
{
    static const uint32_t edge[] = {0u, 1u, 2u, 0x7FFFu, 0x8000u, 0xFFFFu, 0x10000u, 0x10001u,
                                    0x17FFFu, 0x7FFF7FFFu, 0x7FFFFFFFu, 0x80000000u, 0x80000001u,
                                    0xFFFF0000u, 0xFFFF8000u, 0xFFFFFFFFu, 0xFFFFFFFEu,
                                    0x00B504F3u, 0x0000B505u, 0x00008001u, 0x40000000u};
    const unsigned n_edge = sizeof edge / sizeof edge[0];
    for (unsigned i = 0; i < n_edge; i++)
        for (unsigned j = 0; j < n_edge; j++) {
            check_pair(edge[i], edge[j]);
            check_ranged(edge[i], edge[j]);
        }
    /* the ranges' own edges: w y just below 2^46, |b v| just below 2^45, |v| up to 2^27 */
    static const int32_t w_edge[] = {0x7FFFFFFF, 0x40000000, 0x00400000, 0x003FFFFF, 0x0000FFFF};
    for (unsigned i = 0; i < sizeof w_edge / sizeof w_edge[0]; i++) {
        int64_t y64 = (((int64_t)1 << 46) - 1) / w_edge[i];
        int32_t y = y64 > INT32_MAX ? INT32_MAX : (int32_t)y64;
        check_ranged((uint32_t)w_edge[i], (uint32_t)y);
        int32_t v = (int32_t)((((int64_t)1 << 45) - 1) / w_edge[i]);
        if (v >= (1 << 27)) v = (1 << 27) - 1;
        check_ranged((uint32_t)w_edge[i], (uint32_t)v);
        check_ranged((uint32_t)w_edge[i], (uint32_t)-v);
        check_ranged((uint32_t)-w_edge[i], (uint32_t)v);
        check_ranged((uint32_t)-w_edge[i], (uint32_t)-v);
    }
    /* nv_div6_small over its whole range, against the division */
    int bad_d6s = 0;
    for (uint32_t t = 0; t < 6u << 14; t++)
        if (nv_div6_small(t) != t / 6u) bad_d6s++;
    NV_CHECK_EQ_INT(bad_d6s, 0);
    /* nv_div6_q14 at its edges: sh at 0, +-1 and the range's ends, sl at 0, 1, 2^14 - 1, 2^14
     * and its end, and around the multiples of 6 and of 2^31 where the rounding turns */
    static const int32_t sh_edge[] = {0, 1, -1, 2, -2, 3, -3, 5, -5, 6, -6, 131071, 131072,
                                      -131072, -131073, (1 << 29) - 1, -(1 << 29) + 1,
                                      (1 << 28), -(1 << 28), 357913941, -357913941};
    static const uint32_t sl_edge[] = {0u, 1u, 2u, 3u, 4u, 5u, 6u, 16383u, 16384u, 16385u,
                                       (6u << 14) - 1u, (6u << 14) - 6u, 65535u, 65536u};
    for (unsigned i = 0; i < sizeof sh_edge / sizeof sh_edge[0]; i++)
        for (unsigned j = 0; j < sizeof sl_edge / sizeof sl_edge[0]; j++) check_div6(sh_edge[i], sl_edge[j]);
    for (int64_t m = 0; m < 100000; m++) {           /* every s near 0 and near +-2^31 k */
        check_div6((int32_t)(m / 16384), (uint32_t)(m % 16384));
        check_div6((int32_t)(-m / 16384) - 1, (uint32_t)(16384 - m % 16384));
        for (int64_t c = 1; c <= 4; c++) {
            const int64_t s = c * ((int64_t)1 << 31) * 1000 + m - 50000;
            check_div6((int32_t)(s >> 14), (uint32_t)(s & 0x3FFF));
            check_div6((int32_t)(-s >> 14), (uint32_t)(-s & 0x3FFF));
        }
    }
    for (int k = 0; k < 2000000; k++) {
        uint32_t a = lcg(), b = lcg();
        /* also small magnitudes, where the halves are 0 or -1: shift by random amounts */
        check_pair(a >> (lcg() % 32u), b >> (lcg() % 32u));
        check_pair(a, b);
        /* signed values of random magnitude, so the ranged forms' ranges are hit often */
        uint32_t sa = (a >> (lcg() % 32u)) * (lcg() >> 31 ? 1u : UINT32_MAX);
        uint32_t sb = (b >> (lcg() % 32u)) * (lcg() >> 31 ? 1u : UINT32_MAX);
        check_ranged(sa, sb);
        check_ranged(a, b);
    }
    NV_CHECK_EQ_INT(bad_u, 0);
    NV_CHECK_EQ_INT(bad_s, 0);
    NV_CHECK_EQ_INT(bad_q, 0);
    NV_CHECK_EQ_INT(bad_a, 0);
    NV_CHECK_EQ_INT(bad_n, 0);
    NV_CHECK_EQ_INT(bad_r, 0);
    NV_CHECK_EQ_INT(bad_ns, 0);
    NV_CHECK_EQ_INT(bad_ms, 0);
    NV_CHECK_EQ_INT(bad_w, 0);
    NV_CHECK_EQ_INT(bad_w14, 0);
    NV_CHECK_EQ_INT(bad_d6, 0);
    printf("test_fixed: ranged forms in range: %d, %d, %d, %d pairs\n", n_ns, n_ms, n_w14, n_d6);
    /* the ranged forms were exercised */
    NV_CHECK(n_ns > 100000 && n_ms > 100000 && n_w14 > 100000 && n_d6 > 1000000);
    /* the saturation edges of the non-negative product */
    NV_CHECK_EQ_INT(nv_q16_mul_nonneg(0x7FFFFFFF, 0x7FFFFFFF), NV_Q16_MAX);
    NV_CHECK_EQ_INT(nv_q16_mul_nonneg(0x00B504F3, 0x00B504F3), 2147483574);   /* just below */
    NV_CHECK_EQ_INT(nv_q16_mul_nonneg(0x00B50500, 0x00B50500), NV_Q16_MAX);   /* just above */
    NV_CHECK_EQ_INT(nv_q16_mul_nonneg(NV_Q16_ONE, 12345), 12345);
    return nv_test_summary("test_fixed");
}
