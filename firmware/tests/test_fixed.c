/* test_fixed.c - the split 32 x 32 -> 64 products of nv_fixed.h (the ARMv6-M forms, which have
 * no UMULL/SMULL) give the same bits as the one-line 64-bit products, here forced on every
 * target with NV_FIXED_SPLIT_MUL: edge values crossed with each other, then 2 million pairs
 * from a fixed LCG. The products are checked against plain int64 arithmetic written out here,
 * not against the header's other branch. */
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

static int bad_u, bad_s, bad_q, bad_n;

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
        for (unsigned j = 0; j < n_edge; j++) check_pair(edge[i], edge[j]);
    for (int k = 0; k < 2000000; k++) {
        uint32_t a = lcg(), b = lcg();
        /* also small magnitudes, where the halves are 0 or -1: shift by random amounts */
        check_pair(a >> (lcg() % 32u), b >> (lcg() % 32u));
        check_pair(a, b);
    }
    NV_CHECK_EQ_INT(bad_u, 0);
    NV_CHECK_EQ_INT(bad_s, 0);
    NV_CHECK_EQ_INT(bad_q, 0);
    NV_CHECK_EQ_INT(bad_n, 0);
    /* the saturation edges of the non-negative product */
    NV_CHECK_EQ_INT(nv_q16_mul_nonneg(0x7FFFFFFF, 0x7FFFFFFF), NV_Q16_MAX);
    NV_CHECK_EQ_INT(nv_q16_mul_nonneg(0x00B504F3, 0x00B504F3), 2147483574);   /* just below */
    NV_CHECK_EQ_INT(nv_q16_mul_nonneg(0x00B50500, 0x00B50500), NV_Q16_MAX);   /* just above */
    NV_CHECK_EQ_INT(nv_q16_mul_nonneg(NV_Q16_ONE, 12345), 12345);
    return nv_test_summary("test_fixed");
}
