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

/* The ARMv6-M step (nv_cpg_step_fused, 32-bit RK4) is what nv_cpg_step runs on ARMv6-M, where
 * 64-bit arithmetic is a sequence of 32-bit instructions; elsewhere nv_cpg_rk4, the reference.
 * NV_FIXED_SPLIT_MUL selects the fused step on any target, as in nv_fixed.h. */
#if defined(__ARM_ARCH_6M__) || defined(NV_FIXED_SPLIT_MUL)
#define NV_CPG_SPLIT 1
#else
#define NV_CPG_SPLIT 0
#endif

/* The fused step's range: |x|, |v|, |u0| and |feed| up to 2^27 (Q16 2048.0). */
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

/* The link lists and the range of the fused step (docs/fixed_point.md "The network's tick on a
 * Cortex-M0+"): for each neuron j the neurons i it inhibits (w_ij != 0), and the largest power
 * of two B <= 2^27 such that, with every stage |x_j| and |v_j| below B, the row sums of w_ij y_j
 * stay at or below 2^46 - 2^20 (so each coupling product is below 2^46,
 * nv_q16_mul_nonneg_small, and their rounded sum below 2^30) and |b v| below 2^45
 * (nv_q16_mul_small). 0 when |u0| > 2^27: the fused step is then never taken. */
static void nv_cpg_split_limits(nv_cpg_t *cpg)
{
    uint16_t k = 0;
    uint64_t row[NV_MAX_NEURONS] = {0};
    for (uint8_t j = 0; j < cpg->n; j++) {
        for (uint8_t i = 0; i < cpg->n; i++) {
            if (cpg->w[i][j] == 0) continue;
            cpg->link_i[k++] = i;
            row[i] += (uint64_t)cpg->w[i][j];
        }
        cpg->link_end[j] = k;
    }
    uint64_t w_max = 0;
    for (uint8_t i = 0; i < cpg->n; i++)
        if (row[i] > w_max) w_max = row[i];
    const uint64_t b_abs = cpg->b < 0 ? (uint64_t)0 - (uint64_t)cpg->b : (uint64_t)cpg->b;
    uint64_t bound = NV_CPG_SPLIT_RANGE;
    while (bound > 1u && (bound * w_max > (UINT64_C(1) << 46) - (UINT64_C(1) << 20)
                          || bound * b_abs >= (UINT64_C(1) << 45)))
        bound >>= 1;
    const int in_range = cpg->u0 >= -(q16_t)NV_CPG_SPLIT_RANGE && cpg->u0 <= (q16_t)NV_CPG_SPLIT_RANGE;
    cpg->split_bound = in_range ? (q16_t)bound : 0;
}

/* |feed_i| <= 2^27 for every i (or no feed): the fused step's other range. */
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

static void nv_cpg_rk4(nv_cpg_t *cpg, const q16_t *feed_q16)
{
    const uint8_t n = cpg->n;
    /* ~1.4 KB of stack at NV_MAX_NEURONS; the start state X (Q30) is rebuilt from x, x_frac
     * where needed rather than stored */
    int64_t sx[NV_MAX_NEURONS], sv[NV_MAX_NEURONS];   /* k1 + 2 k2 + 2 k3 + k4, Q30 */
    int64_t kx[NV_MAX_NEURONS], kv[NV_MAX_NEURONS];
    q16_t xs[NV_MAX_NEURONS] = {0}, vs[NV_MAX_NEURONS] = {0};   /* {0}: quiets -Wmaybe-uninitialized past n */

    /* k1 at the start state (its Q16 part: the rest is below one LSB) */
    nv_cpg_stage(cpg, cpg->x, cpg->v, feed_q16, kx, kv);
    for (uint8_t i = 0; i < n; i++) {
        sx[i] = kx[i];
        sv[i] = kv[i];
        xs[i] = nv_stage_half(cpg->x[i], cpg->x_frac[i], kx[i]);
        vs[i] = nv_stage_half(cpg->v[i], cpg->v_frac[i], kv[i]);
    }
    /* k2 at X + k1/2 */
    nv_cpg_stage(cpg, xs, vs, feed_q16, kx, kv);
    for (uint8_t i = 0; i < n; i++) {
        sx[i] += 2 * kx[i];
        sv[i] += 2 * kv[i];
        xs[i] = nv_stage_half(cpg->x[i], cpg->x_frac[i], kx[i]);
        vs[i] = nv_stage_half(cpg->v[i], cpg->v_frac[i], kv[i]);
    }
    /* k3 at X + k2/2 */
    nv_cpg_stage(cpg, xs, vs, feed_q16, kx, kv);
    for (uint8_t i = 0; i < n; i++) {
        sx[i] += 2 * kx[i];
        sv[i] += 2 * kv[i];
        xs[i] = nv_stage_full(cpg->x[i], cpg->x_frac[i], kx[i]);
        vs[i] = nv_stage_full(cpg->v[i], cpg->v_frac[i], kv[i]);
    }
    /* k4 at X + k3, then X + (k1 + 2 k2 + 2 k3 + k4) / 6 */
    nv_cpg_stage(cpg, xs, vs, feed_q16, kx, kv);
    for (uint8_t i = 0; i < n; i++) {
        sx[i] += kx[i];
        sv[i] += kv[i];
        nv_store_state(nv_q30_state(cpg->x[i], cpg->x_frac[i]) + nv_div6(sx[i]), &cpg->x[i],
                       &cpg->x_frac[i]);
        nv_store_state(nv_q30_state(cpg->v[i], cpg->v_frac[i]) + nv_div6(sv[i]), &cpg->v[i],
                       &cpg->v_frac[i]);
    }
}

#if defined(__GNUC__)
#define NV_CPG_INLINE static inline __attribute__((always_inline))
#else
#define NV_CPG_INLINE static inline
#endif

/* The fused step's working set: the stage state, the RK4 sums of x and v as h 2^14 + l
 * (nv_mul_r16_q14's grouping; l < 6 2^14), the firing neurons of the stage and the two range
 * accumulators. */
typedef struct nv_cpg_fused_neuron {
    q16_t xs, vs;
    int32_t shx, shv;
    uint32_t slx, slv;
    /* the start state's terms of nv_fused_half and nv_fused_full, and h/tau, h/T */
    q16_t x0, v0;
    uint32_t x_half, v_half, x_full, v_full;
    q30_t h_over_tau, h_over_T;
} nv_cpg_fused_neuron_t;

typedef struct nv_cpg_fused {
    nv_cpg_fused_neuron_t nr[NV_MAX_NEURONS];   /* one record a neuron: one pointer reaches all */
    uint8_t fire[NV_MAX_NEURONS];
    uint8_t n_fire;
    uint32_t range;     /* OR of x + B and v + B over the stage states: < 2B iff all |.| < B */
    uint32_t wide;      /* OR of hi + 2^24 over the increments: < 2^25 iff all |hi| < 2^24 */
} nv_cpg_fused_t;

/* The stage state for the next stage from the start state (v, frac), through the terms
 * 2 frac + 2^14 and frac + 2^13 formed once a step, and an increment k = h 2^14 + l:
 * nv_stage_half and nv_stage_full's bits. The multiple of 2^14 passes through
 * the shift: (k + 2 frac + 2^14) >> 15 = (h + ((l + 2 frac + 2^14) >> 14)) >> 1 (a floor of a
 * floor), and (k + frac + 2^13) >> 14 = h + ((l + frac + 2^13) >> 14); with |frac| <= 2^13 the
 * inner sums are in [0, 3 2^14). No saturation: |v| < B <= 2^27 and |h| < 2^26 + 2^18. */
NV_CPG_INLINE uint32_t nv_fused_half_term(int16_t frac) { return (uint32_t)(2 * frac + (1 << NV_CPG_FRAC_BITS)); }
NV_CPG_INLINE uint32_t nv_fused_full_term(int16_t frac) { return (uint32_t)(frac + (1 << (NV_CPG_FRAC_BITS - 1))); }

NV_CPG_INLINE q16_t nv_fused_half(q16_t v, uint32_t half_term, int32_t h, uint32_t l)
{
    return v + ((h + (int32_t)((l + half_term) >> NV_CPG_FRAC_BITS)) >> 1);
}

NV_CPG_INLINE q16_t nv_fused_full(q16_t v, uint32_t full_term, int32_t h, uint32_t l)
{
    return v + h + (int32_t)((l + full_term) >> NV_CPG_FRAC_BITS);
}

/* The start state plus the RK4 sum s = sh 2^14 + sl over 6 (nv_div6_q14: q = qh 2^14 + ql), stored
 * as nv_store_state does: X + q = (v + qh) 2^14 + (frac + ql), and the rounding shift by 14
 * passes v + qh through. |v + qh + 1| < 2^27 + 2^30: no saturation. */
NV_CPG_INLINE void nv_fused_store(q16_t *v, int16_t *frac, int32_t sh, uint32_t sl)
{
    int32_t qh, ql;
    nv_div6_q14(sh, sl, &qh, &ql);
    const int32_t u = *frac + ql + (1 << (NV_CPG_FRAC_BITS - 1));
    *v += qh + (u >> NV_CPG_FRAC_BITS);
    *frac = (int16_t)((int32_t)((uint32_t)u & 0x3FFFu) - (1 << (NV_CPG_FRAC_BITS - 1)));
}

/* One stage of the fused step (stage 0..3: k1..k4) at the records' xs, vs: the coupling sums over the
 * firing neurons' link lists, then per neuron f, g, the increments, the RK4 sums and the next
 * stage state, written over this one (each neuron reads only its own xs, vs after the coupling
 * sums). Inside the ranges the caller checks f and g are the reference's exactly (see
 * nv_cpg_step_fused) and the increments nv_mul_r16_q14's. */
NV_CPG_INLINE void nv_fused_stage(const nv_cpg_t *cpg, const q16_t *feed, nv_cpg_fused_t *st,
                                  const int stage)
{
    const uint8_t n = cpg->n;
    uint32_t s[NV_MAX_NEURONS];
    memset(s, 0, n * sizeof s[0]);
    /* w_ij y_j for the firing j only: a silent neuron's y is 0, so are its products */
    for (uint8_t a = 0; a < st->n_fire; a++) {
        const uint8_t j = st->fire[a];
        const uint32_t y = (uint32_t)st->nr[j].xs, yl = y & 0xFFFFu, yh = y >> 16;
        const q16_t *wj = &cpg->w[0][j];
        const uint8_t *link = cpg->link_i + (j == 0 ? 0u : cpg->link_end[j - 1]);
        const uint8_t *end = cpg->link_i + cpg->link_end[j];
        for (; link < end; link++) {
            const uint8_t i = *link;
            /* nv_q16_mul_nonneg_small(w_ij, y_j) */
            const uint32_t w = (uint32_t)wj[i * NV_MAX_NEURONS], wl = w & 0xFFFFu, wh = w >> 16;
            s[i] += wh * y + wl * yh + nv_round16(wl * yl);
        }
    }
    const q16_t b = cpg->b, u0 = cpg->u0;
    const uint32_t bound = (uint32_t)cpg->split_bound;
    uint32_t range = 0, wide = 0;
    uint8_t n_fire = 0;
    for (uint8_t i = 0; i < n; i++) {
        nv_cpg_fused_neuron_t *r = &st->nr[i];
        const q16_t x = r->xs, v = r->vs;
        const int32_t f = u0 - x - nv_q16_mul_small(b, v) - (int32_t)s[i] + feed[i];
        const int32_t g = nv_q16_relu(x) - v;
        int32_t hx, hv;
        uint32_t lx, lv;
        wide |= (uint32_t)nv_mul_r16_q14(r->h_over_tau, f, &hx, &lx) + (1u << 24);
        wide |= (uint32_t)nv_mul_r16_q14(r->h_over_T, g, &hv, &lv) + (1u << 24);
        if (stage == 0) {
            r->shx = hx; r->slx = lx;
            r->shv = hv; r->slv = lv;
        } else if (stage == 3) {
            r->shx += hx; r->slx += lx;
            r->shv += hv; r->slv += lv;
        } else {
            r->shx += 2 * hx; r->slx += 2u * lx;
            r->shv += 2 * hv; r->slv += 2u * lv;
        }
        if (stage == 3) continue;
        q16_t xn, vn;
        if (stage == 2) {
            xn = nv_fused_full(r->x0, r->x_full, hx, lx);
            vn = nv_fused_full(r->v0, r->v_full, hv, lv);
        } else {
            xn = nv_fused_half(r->x0, r->x_half, hx, lx);
            vn = nv_fused_half(r->v0, r->v_half, hv, lv);
        }
        r->xs = xn;
        r->vs = vn;
        range |= ((uint32_t)xn + bound) | ((uint32_t)vn + bound);
        if (xn > 0) st->fire[n_fire++] = i;
    }
    st->n_fire = n_fire;
    st->range |= range;
    st->wide |= wide;
}

/* The whole RK4 step in 32-bit work, for ARMv6-M (docs/fixed_point.md "The network's tick on a
 * Cortex-M0+"): the bits of nv_cpg_rk4, or 0 with the state untouched when a value leaves the
 * ranges inside which that holds, checked before each stage uses them: every stage |x_j|, |v_j|
 * below cpg->split_bound and |feed_i| <= 2^27 (then each coupling product is below 2^46, their
 * sum s below 2^30, |b v| below 2^29 and |u0|, |x|, |feed| at most 2^27, so
 * f = u0 - x - b v + feed - s stays inside int32 and nothing saturates: f is the reference's;
 * |y - v| < 2^28 likewise), and every increment's high value |hi| below 2^24 (then the
 * increments are exact as h 2^14 + l with |h| < 2^26 + 2^18, the stage states stay below 2^28
 * and the sums' |sh| below 6 (2^26 + 2^18) < 2^29, as nv_div6_q14 needs). */
static int nv_cpg_step_fused(nv_cpg_t *cpg, const q16_t *feed)
{
    const uint8_t n = cpg->n;
    const uint32_t bound = (uint32_t)cpg->split_bound;
    if (bound == 0 || !nv_cpg_feed_in_range(cpg, feed)) return 0;
    if (feed == NULL) feed = nv_cpg_no_feed;
    nv_cpg_fused_t st;
    st.range = 0;
    st.wide = 0;
    st.n_fire = 0;
    for (uint8_t i = 0; i < n; i++) {
        const q16_t x = cpg->x[i], v = cpg->v[i];
        nv_cpg_fused_neuron_t *r = &st.nr[i];
        r->xs = r->x0 = x;
        r->vs = r->v0 = v;
        r->x_half = nv_fused_half_term(cpg->x_frac[i]);
        r->v_half = nv_fused_half_term(cpg->v_frac[i]);
        r->x_full = nv_fused_full_term(cpg->x_frac[i]);
        r->v_full = nv_fused_full_term(cpg->v_frac[i]);
        r->h_over_tau = cpg->h_over_tau[i];
        r->h_over_T = cpg->h_over_T[i];
        st.range |= ((uint32_t)x + bound) | ((uint32_t)v + bound);
        if (x > 0) st.fire[st.n_fire++] = i;
    }
    const uint32_t range_end = 2u * bound, wide_end = 1u << 25;
    if (st.range >= range_end) return 0;
    nv_fused_stage(cpg, feed, &st, 0);
    if (st.range >= range_end || st.wide >= wide_end) return 0;
    nv_fused_stage(cpg, feed, &st, 1);
    if (st.range >= range_end || st.wide >= wide_end) return 0;
    nv_fused_stage(cpg, feed, &st, 2);
    if (st.range >= range_end || st.wide >= wide_end) return 0;
    nv_fused_stage(cpg, feed, &st, 3);
    if (st.wide >= wide_end) return 0;
    for (uint8_t i = 0; i < n; i++) {
        nv_fused_store(&cpg->x[i], &cpg->x_frac[i], st.nr[i].shx, st.nr[i].slx);
        nv_fused_store(&cpg->v[i], &cpg->v_frac[i], st.nr[i].shv, st.nr[i].slv);
    }
    return 1;
}

void nv_cpg_step(nv_cpg_t *cpg, const q16_t *feed_q16)
{
    if (NV_CPG_SPLIT && nv_cpg_step_fused(cpg, feed_q16)) return;
    nv_cpg_rk4(cpg, feed_q16);
}
void nv_cpg_step_reference(nv_cpg_t *cpg, const q16_t *feed_q16) { nv_cpg_rk4(cpg, feed_q16); }
int nv_cpg_step_split(nv_cpg_t *cpg, const q16_t *feed_q16)
{
    if (nv_cpg_step_fused(cpg, feed_q16)) return 1;
    nv_cpg_rk4(cpg, feed_q16);
    return 0;
}
