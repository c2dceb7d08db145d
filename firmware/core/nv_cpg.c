/* nv_cpg.c - the Matsuoka network of docs/thesis.md section 1 (thesis 3.3.2, eq. 3.2-3.3):
 *
 *     tau_i dx_i/dt = -x_i - sum_j w_ij y_j - b v_i + u0 + feed_i
 *     T_i   dv_i/dt = -v_i + y_i,        y_i = max(0, x_i)
 *
 * integrated with classical RK4 at h = step_us, feed held over the four stages (the thesis
 * integrates with RK4 at the physics step). Integer only; docs/cpg.md and docs/fixed_point.md
 * give the formats and the accuracy measured against a real-valued reference.
 *
 * Formats inside a step:
 *   - the derivative terms f = tau dx/dt and g = T dv/dt are Q16, saturated (nv_fixed.h);
 *   - the stage increments k = (h/tau) f are kept in Q30 (int64): Q2.30 * Q16 = Q46, >> 16;
 *   - the state is Q16 plus a Q30 rest (x_frac), so increments below one Q16 LSB accumulate.
 */
#include "nv_cpg.h"

#include <string.h>

/* every extensor's x at reset: 0.1 * 65536 = 6553.6, rounded to nearest. */
#define NV_CPG_X0_Q16 ((q16_t)6554)

/* round(2^32 / 6): RK4's final 1/6 as a multiply (6 * R = 2^32 + 2, 5e-10 relative high). */
#define NV_CPG_RECIP6_Q32 UINT64_C(715827883)

/* Q30 <-> Q16 of the state: 14 bits. */
#define NV_CPG_FRAC_BITS 14

/* The stage's ARMv6-M form (nv_cpg_stage_split) is what nv_cpg_step runs on ARMv6-M, where
 * 64-bit arithmetic is a sequence of 32-bit instructions; elsewhere nv_cpg_stage, the reference.
 * NV_FIXED_SPLIT_MUL selects the split form on any target, as in nv_fixed.h. */
#if defined(__ARM_ARCH_6M__) || defined(NV_FIXED_SPLIT_MUL)
#define NV_CPG_SPLIT 1
#else
#define NV_CPG_SPLIT 0
#endif

/* The split stage's range: |x|, |v|, |u0| and |feed| up to 2^27 (Q16 2048.0). */
#define NV_CPG_SPLIT_RANGE ((uint32_t)1 << 27)

static int64_t nv_rshift_round(int64_t v, unsigned bits)
{
    /* nearest, ties toward +infinity, as nv_q16_mul; needs arithmetic >> (see nv_fixed.h) */
    return (v + ((int64_t)1 << (bits - 1))) >> bits;
}

/* s / 6 rounded to nearest (ties away from zero), |s| < 2^63, with no division instruction:
 * |s| * R / 2^32 split into the high and low 32-bit halves of |s| so no product overflows. */
static int64_t nv_div6(int64_t s)
{
    uint64_t m = s < 0 ? (uint64_t)0 - (uint64_t)s : (uint64_t)s;
    uint64_t q = nv_umul64((uint32_t)(m >> 32), (uint32_t)NV_CPG_RECIP6_Q32)
               + ((nv_umul64((uint32_t)m, (uint32_t)NV_CPG_RECIP6_Q32) + (UINT64_C(1) << 31)) >> 32);
    return s < 0 ? -(int64_t)q : (int64_t)q;
}

/* h / t in Q2.30 from h in microseconds and t in Q16 seconds:
 *   h/t = (step_us / 1e6) / (t_q16 / 2^16) = step_us * 2^46 / (t_q16 * 1e6)
 *       = step_us * 2^40 / (t_q16 * 15625)          (1e6 = 2^6 * 15625)
 * step_us <= NV_MAX_STEP_US < 2^20 keeps the numerator below 2^60. Returns 0 when t <= 0, the
 * coefficient is >= 2 (outside Q2.30's positive range; RK4 goes unstable near 2.8 anyway), or
 * it rounds to 0. */
static q30_t nv_step_coeff(uint32_t step_us, q16_t t_q16)
{
    if (t_q16 <= 0) return 0;
    uint64_t num = (uint64_t)step_us << 40;
    uint64_t den = (uint64_t)t_q16 * UINT64_C(15625);
    uint64_t q = (num + den / 2u) / den;
    if (q >= (UINT64_C(1) << 31)) return 0;
    return (q30_t)q;
}

/* The link lists and the range of the split stage (docs/fixed_point.md "The network's tick on a
 * Cortex-M0+"): the largest power of two B <= 2^27 such that, with every stage |x_j| and |v_j|
 * below B, the row sums of w_ij y_j stay at or below 2^46 - 2^20 (so each coupling product is
 * below 2^46, nv_q16_mul_nonneg_small, and their rounded sum below 2^30) and |b v| below 2^45
 * (nv_q16_mul_small). 0 when |u0| > 2^27: the split stage is then never taken. */
static void nv_cpg_split_limits(nv_cpg_t *cpg)
{
    uint16_t k = 0;
    uint64_t w_max = 0;
    for (uint8_t i = 0; i < cpg->n; i++) {
        uint64_t row = 0;
        for (uint8_t j = 0; j < cpg->n; j++) {
            if (cpg->w[i][j] == 0) continue;
            cpg->link_j[k++] = j;
            row += (uint64_t)cpg->w[i][j];
        }
        cpg->link_end[i] = k;
        if (row > w_max) w_max = row;
    }
    const uint64_t b_abs = cpg->b < 0 ? (uint64_t)0 - (uint64_t)cpg->b : (uint64_t)cpg->b;
    uint64_t bound = NV_CPG_SPLIT_RANGE;
    while (bound > 1u && (bound * w_max > (UINT64_C(1) << 46) - (UINT64_C(1) << 20)
                          || bound * b_abs >= (UINT64_C(1) << 45)))
        bound >>= 1;
    const int in_range = cpg->u0 >= -(q16_t)NV_CPG_SPLIT_RANGE && cpg->u0 <= (q16_t)NV_CPG_SPLIT_RANGE;
    cpg->split_bound = in_range ? (q16_t)bound : 0;
}

/* |feed_i| <= 2^27 for every i (or no feed): the split stage's other range. */
static int nv_cpg_feed_in_range(const nv_cpg_t *cpg, const q16_t *feed)
{
    if (feed == NULL) return 1;
    uint32_t bad = 0;
    for (uint8_t i = 0; i < cpg->n; i++)
        bad |= (uint32_t)feed[i] + NV_CPG_SPLIT_RANGE > 2u * NV_CPG_SPLIT_RANGE;
    return !bad;
}

void nv_cpg_reset(nv_cpg_t *cpg)
{
    memset(cpg->x, 0, sizeof cpg->x);
    memset(cpg->v, 0, sizeof cpg->v);
    memset(cpg->x_frac, 0, sizeof cpg->x_frac);
    memset(cpg->v_frac, 0, sizeof cpg->v_frac);
    /* Every unit, not only the first: a unit that the evolved topology leaves uncoupled from
     * the others would otherwise sit on its symmetric rest point for ever. */
    for (uint8_t i = 0; i < cpg->n; i += 2) cpg->x[i] = NV_CPG_X0_Q16;
}

nv_ctrl_err_t nv_cpg_init(nv_cpg_t *cpg, const nv_cpg_params_t *p)
{
    memset(cpg, 0, sizeof *cpg);
    if (p->n_neurons == 0 || p->n_neurons > NV_MAX_NEURONS || (p->n_neurons & 1u) != 0)
        return NV_CTRL_ERR_NEURONS;
    if (p->step_us == 0 || p->step_us > NV_MAX_STEP_US) return NV_CTRL_ERR_STEP;
    const uint8_t n = p->n_neurons;
    for (uint8_t i = 0; i < n; i++) {
        q30_t ht = nv_step_coeff(p->step_us, p->tau_s[i]);
        q30_t hT = nv_step_coeff(p->step_us, p->T_s[i]);
        if (ht == 0 || hT == 0) {
            memset(cpg, 0, sizeof *cpg);
            return NV_CTRL_ERR_TIME_CONST;
        }
        cpg->h_over_tau[i] = ht;
        cpg->h_over_T[i] = hT;
        for (uint8_t j = 0; j < n; j++) {
            if (p->w[i][j] < 0 || (i == j && p->w[i][j] != 0)) {
                memset(cpg, 0, sizeof *cpg);
                return NV_CTRL_ERR_WEIGHT;
            }
            cpg->w[i][j] = p->w[i][j];
        }
    }
    cpg->b = p->b;
    cpg->u0 = p->u0;
    cpg->n = n;
    nv_cpg_split_limits(cpg);
    nv_cpg_reset(cpg);
    return NV_CTRL_OK;
}

/* One RK4 stage: the increments kx = (h/tau)(tau dx/dt), kv = (h/T)(T dv/dt) in Q30 at the
 * stage state (xs, vs). Silent neurons (y_j = 0) are skipped in the coupling sum: about half the
 * network at any time, and they contribute nothing. */
static void nv_cpg_stage(const nv_cpg_t *cpg, const q16_t *xs, const q16_t *vs,
                         const q16_t *feed, int64_t *kx, int64_t *kv)
{
    const uint8_t n = cpg->n;
    q16_t y[NV_MAX_NEURONS];
    uint8_t active[NV_MAX_NEURONS];
    uint8_t n_active = 0;
    for (uint8_t j = 0; j < n; j++) {
        y[j] = nv_q16_relu(xs[j]);
        if (y[j] != 0) active[n_active++] = j;
    }
    for (uint8_t i = 0; i < n; i++) {
        /* each product is saturated Q16, the sum is exact in 64 bits, then saturated once */
        int64_t f = (int64_t)cpg->u0 - xs[i] - nv_q16_mul(cpg->b, vs[i]);
        if (feed != NULL) f += feed[i];
        const q16_t *w = cpg->w[i];
        for (uint8_t a = 0; a < n_active; a++) {
            uint8_t j = active[a];
            if (w[j] != 0) f -= nv_q16_mul_nonneg(w[j], y[j]);   /* an absent link costs nothing */
        }
        q16_t f_q16 = nv_q16_sat64(f);
        q16_t g_q16 = nv_q16_sub(y[i], vs[i]);
        kx[i] = nv_rshift_round(nv_smul64(cpg->h_over_tau[i], f_q16), 16);
        kv[i] = nv_rshift_round(nv_smul64(cpg->h_over_T[i], g_q16), 16);
    }
}

static const q16_t nv_cpg_no_feed[NV_MAX_NEURONS];

/* nv_cpg_stage with 32-bit work where that gives the same bits, for ARMv6-M: returns 0 and
 * writes nothing when a stage |x_j| or |v_j| reaches cpg->split_bound, and the caller then runs
 * nv_cpg_stage; the caller has checked |feed_i| <= 2^27. Inside these ranges nothing
 * saturates: each coupling product is below 2^46 before its shift, their sum s below 2^30,
 * |b v| below 2^29 and |u0|, |x|, |feed| at most 2^27, so f = u0 - x - b v + feed - s stays
 * inside int32 and is the reference's f exactly; |y - v| < 2^28 likewise. The increments are
 * the reference's 64-bit values (nv_mul_r16_wide). */
static int nv_cpg_stage_split(const nv_cpg_t *cpg, const q16_t *xs, const q16_t *vs,
                              const q16_t *feed, int64_t *kx, int64_t *kv)
{
    const uint8_t n = cpg->n;
    const uint32_t bound = (uint32_t)cpg->split_bound;
    q16_t y[NV_MAX_NEURONS];
    if (feed == NULL) feed = nv_cpg_no_feed;
    /* each of x + B, v + B is in [0, 2B) iff |x|, |v| < B (B = 2^k): then so is their OR */
    uint32_t any = 0;
    for (uint8_t j = 0; j < n; j++) {
        const q16_t x = xs[j];
        any |= ((uint32_t)x + bound) | ((uint32_t)vs[j] + bound);
        y[j] = nv_q16_relu(x);
    }
    if (bound == 0 || any >= 2u * bound) return 0;
    const q16_t b = cpg->b, u0 = cpg->u0;
    const uint8_t *link = cpg->link_j;
    for (uint8_t i = 0; i < n; i++) {
        const q16_t *w = cpg->w[i];
        uint32_t s = 0;
        for (const uint8_t *end = cpg->link_j + cpg->link_end[i]; link < end; link++) {
            const uint8_t j = *link;
            const q16_t yj = y[j];
            if (yj != 0) s += (uint32_t)nv_q16_mul_nonneg_small(w[j], yj);
        }
        const q16_t v = vs[i];
        const int32_t f = u0 - xs[i] - nv_q16_mul_small(b, v) - (int32_t)s + feed[i];
        kx[i] = nv_mul_r16_wide(cpg->h_over_tau[i], f);
        kv[i] = nv_mul_r16_wide(cpg->h_over_T[i], y[i] - v);
    }
    return 1;
}

/* The full state in Q30. */
static int64_t nv_q30_state(q16_t v, int16_t frac)
{
    return (int64_t)v * ((int64_t)1 << NV_CPG_FRAC_BITS) + frac;
}

/* The Q16 stage states the next stage evaluates, from the state (v, frac) and an increment k:
 * X + k/2 rounded as (2X + k) / 2 (one rounding instead of halving k first), and X + k. With
 * X = v 2^14 + frac, the multiple of the shift's unit, v, comes out of the rounding shift
 * unchanged, so it is added after it: the same bits as shifting the whole Q30 sum, and on
 * ARMv6-M a 64-bit add and shift fewer. */
static q16_t nv_stage_half(q16_t v, int16_t frac, int64_t k)
{
    /* (2X + k + 2^14) >> 15 = v + ((k + 2 frac + 2^14) >> 15) */
    return nv_q16_sat64(v + ((k + (2 * frac + (1 << NV_CPG_FRAC_BITS))) >> (NV_CPG_FRAC_BITS + 1)));
}

static q16_t nv_stage_full(q16_t v, int16_t frac, int64_t k)
{
    /* (X + k + 2^13) >> 14 = v + ((k + frac + 2^13) >> 14) */
    return nv_q16_sat64(v + ((k + (frac + (1 << (NV_CPG_FRAC_BITS - 1)))) >> NV_CPG_FRAC_BITS));
}

/* Store a Q30 state as Q16 + rest; at saturation the rest is dropped so the state stays at the
 * bound instead of creeping past it. */
static void nv_store_state(int64_t s_q30, q16_t *out, int16_t *frac)
{
    int64_t r = nv_rshift_round(s_q30, NV_CPG_FRAC_BITS);
    if (r >= NV_Q16_MAX) {
        *out = NV_Q16_MAX;
        *frac = 0;
    } else if (r <= NV_Q16_MIN) {
        *out = NV_Q16_MIN;
        *frac = 0;
    } else {
        *out = (q16_t)r;
        *frac = (int16_t)(s_q30 - r * ((int64_t)1 << NV_CPG_FRAC_BITS));
    }
}

/* One stage, in the form `split` selects. */
static void nv_cpg_stage_in(const nv_cpg_t *cpg, const q16_t *xs, const q16_t *vs,
                            const q16_t *feed, int64_t *kx, int64_t *kv, int split)
{
    if (split && nv_cpg_stage_split(cpg, xs, vs, feed, kx, kv)) return;
    nv_cpg_stage(cpg, xs, vs, feed, kx, kv);
}

static void nv_cpg_rk4(nv_cpg_t *cpg, const q16_t *feed_q16, int split)
{
    split = split && nv_cpg_feed_in_range(cpg, feed_q16);
    const uint8_t n = cpg->n;
    /* ~1.4 KB of stack at NV_MAX_NEURONS; the start state X (Q30) is rebuilt from x, x_frac
     * where needed rather than stored */
    int64_t sx[NV_MAX_NEURONS], sv[NV_MAX_NEURONS];   /* k1 + 2 k2 + 2 k3 + k4, Q30 */
    int64_t kx[NV_MAX_NEURONS], kv[NV_MAX_NEURONS];
    q16_t xs[NV_MAX_NEURONS] = {0}, vs[NV_MAX_NEURONS] = {0};   /* {0}: quiets -Wmaybe-uninitialized past n */

    /* k1 at the start state (its Q16 part: the rest is below one LSB) */
    nv_cpg_stage_in(cpg, cpg->x, cpg->v, feed_q16, kx, kv, split);
    for (uint8_t i = 0; i < n; i++) {
        sx[i] = kx[i];
        sv[i] = kv[i];
        xs[i] = nv_stage_half(cpg->x[i], cpg->x_frac[i], kx[i]);
        vs[i] = nv_stage_half(cpg->v[i], cpg->v_frac[i], kv[i]);
    }
    /* k2 at X + k1/2 */
    nv_cpg_stage_in(cpg, xs, vs, feed_q16, kx, kv, split);
    for (uint8_t i = 0; i < n; i++) {
        sx[i] += 2 * kx[i];
        sv[i] += 2 * kv[i];
        xs[i] = nv_stage_half(cpg->x[i], cpg->x_frac[i], kx[i]);
        vs[i] = nv_stage_half(cpg->v[i], cpg->v_frac[i], kv[i]);
    }
    /* k3 at X + k2/2 */
    nv_cpg_stage_in(cpg, xs, vs, feed_q16, kx, kv, split);
    for (uint8_t i = 0; i < n; i++) {
        sx[i] += 2 * kx[i];
        sv[i] += 2 * kv[i];
        xs[i] = nv_stage_full(cpg->x[i], cpg->x_frac[i], kx[i]);
        vs[i] = nv_stage_full(cpg->v[i], cpg->v_frac[i], kv[i]);
    }
    /* k4 at X + k3, then X + (k1 + 2 k2 + 2 k3 + k4) / 6 */
    nv_cpg_stage_in(cpg, xs, vs, feed_q16, kx, kv, split);
    for (uint8_t i = 0; i < n; i++) {
        sx[i] += kx[i];
        sv[i] += kv[i];
        nv_store_state(nv_q30_state(cpg->x[i], cpg->x_frac[i]) + nv_div6(sx[i]), &cpg->x[i],
                       &cpg->x_frac[i]);
        nv_store_state(nv_q30_state(cpg->v[i], cpg->v_frac[i]) + nv_div6(sv[i]), &cpg->v[i],
                       &cpg->v_frac[i]);
    }
}

void nv_cpg_step(nv_cpg_t *cpg, const q16_t *feed_q16) { nv_cpg_rk4(cpg, feed_q16, NV_CPG_SPLIT); }
void nv_cpg_step_reference(nv_cpg_t *cpg, const q16_t *feed_q16) { nv_cpg_rk4(cpg, feed_q16, 0); }
void nv_cpg_step_split(nv_cpg_t *cpg, const q16_t *feed_q16) { nv_cpg_rk4(cpg, feed_q16, 1); }
