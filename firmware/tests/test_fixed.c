/* test_fixed.c - the split 32 x 32 -> 64 products of nv_fixed.h (the ARMv6-M forms, which have
 * no UMULL/SMULL) give the same bits as the one-line 64-bit products, here forced on every
 * target with NV_FIXED_SPLIT_MUL: edge values crossed with each other, then 2 million pairs
 * from a fixed LCG. The products are checked against plain int64 arithmetic written out here,
 * not against the header's other branch; the CPG's ranged forms (nv_q16_mul_nonneg_small,
 * nv_q16_mul_small, nv_mul_r16_wide, nv_round16) likewise, at their ranges' edges too. */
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

static int bad_u, bad_s, bad_q, bad_n, bad_r, bad_ns, bad_ms, bad_w, n_ns, n_ms;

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
}

static void check_pair(uint32_t ua, uint32_t ub)
{
    int32_t a = (int32_t)ua, b = (int32_t)ub;
    if (nv_umul64(ua, ub) != (uint64_t)ua * ub) bad_u++;
    if (nv_smul64(a, b) != (int64_t)a * b) bad_s++;
    if (a != INT32_MIN && b != INT32_MIN &&
        nv_q16_mul(a, b) != ref_sat(((int64_t)a * b + 32768) >> 16))
        bad_q++;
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
    NV_CHECK_EQ_INT(bad_n, 0);
    NV_CHECK_EQ_INT(bad_r, 0);
    NV_CHECK_EQ_INT(bad_ns, 0);
    NV_CHECK_EQ_INT(bad_ms, 0);
    NV_CHECK_EQ_INT(bad_w, 0);
    printf("test_fixed: ranged forms in range: %d, %d pairs\n", n_ns, n_ms);
    NV_CHECK(n_ns > 100000 && n_ms > 100000);   /* the ranged forms were exercised */
    /* the saturation edges of the non-negative product */
    NV_CHECK_EQ_INT(nv_q16_mul_nonneg(0x7FFFFFFF, 0x7FFFFFFF), NV_Q16_MAX);
    NV_CHECK_EQ_INT(nv_q16_mul_nonneg(0x00B504F3, 0x00B504F3), 2147483574);   /* just below */
    NV_CHECK_EQ_INT(nv_q16_mul_nonneg(0x00B50500, 0x00B50500), NV_Q16_MAX);   /* just above */
    NV_CHECK_EQ_INT(nv_q16_mul_nonneg(NV_Q16_ONE, 12345), 12345);
    return nv_test_summary("test_fixed");
}
