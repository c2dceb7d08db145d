/* test_cpg.c - the Matsuoka network (nv_cpg.c) and nv_ctrl_init's parameter checks.
 * Accuracy against float64 is tested in tests/host/test_cpg_reference.py; here: coefficients,
 * the documented start, bounds the equations guarantee, saturation, and every init error. */
#include <string.h>

#include "nv_cpg.h"
#include "nv_ctrl.h"
#include "nv_test.h"

#define Q(x) ((q16_t)((x) * 65536.0 + ((x) >= 0 ? 0.5 : -0.5)))   /* test-side literals only */

/* The figure-3.5 unit with w = 2 (docs/thesis.md section 1), h = 10 ms. */
static nv_cpg_params_t unit_params(void)
{
    nv_cpg_params_t p;
    memset(&p, 0, sizeof p);
    p.n_neurons = 2;
    p.step_us = 10000;
    p.tau_s[0] = p.tau_s[1] = Q(1.0);
    p.T_s[0] = p.T_s[1] = Q(12.0);
    p.w[0][1] = p.w[1][0] = Q(2.0);
    p.b = Q(2.5);
    p.u0 = Q(1.0);
    return p;
}

static const nv_joint_map_t joint_pm1[NV_MAX_JOINTS] = {
    {-65536, 65536, 65536}, {-65536, 65536, 65536}, {-65536, 65536, 65536}, {-65536, 65536, 65536},
    {-65536, 65536, 65536}, {-65536, 65536, 65536}, {-65536, 65536, 65536}, {-65536, 65536, 65536},
    {-65536, 65536, 65536}, {-65536, 65536, 65536}, {-65536, 65536, 65536}, {-65536, 65536, 65536},
    {-65536, 65536, 65536}, {-65536, 65536, 65536}, {-65536, 65536, 65536}, {-65536, 65536, 65536},
};

static nv_ctrl_err_t init_with(const nv_cpg_params_t *p)
{
    static nv_ctrl_t c;
    return nv_ctrl_init(&c, p, joint_pm1, NULL, NULL, 0);
}

static void test_coefficients_and_start(void)
{
    nv_cpg_params_t p = unit_params();
    nv_cpg_t cpg;
    NV_CHECK_EQ_INT(nv_cpg_init(&cpg, &p), NV_CTRL_OK);
    /* h/tau = 0.01 -> 0.01 * 2^30 = 10737418.24; h/T = 0.01/12 -> 894784.85 */
    NV_CHECK_EQ_INT(cpg.h_over_tau[0], 10737418);
    NV_CHECK_EQ_INT(cpg.h_over_T[1], 894785);
    /* documented start: x[0] = 0.1 (6553.6 rounded), everything else 0 */
    NV_CHECK_EQ_INT(cpg.x[0], 6554);
    NV_CHECK_EQ_INT(cpg.x[1], 0);
    NV_CHECK_EQ_INT(cpg.v[0], 0);
    NV_CHECK_EQ_INT(cpg.v[1], 0);
    /* h = 1 ms, T = 12 s: 0.001/12 * 2^30 = 89478.49 (the Q2.30 example in nv_ctrl.h) */
    p.step_us = 1000;
    NV_CHECK_EQ_INT(nv_cpg_init(&cpg, &p), NV_CTRL_OK);
    NV_CHECK_EQ_INT(cpg.h_over_T[0], 89478);
}

/* Regression: only x[0] was pushed at reset, so a unit the evolved weights left uncoupled from
 * unit 0 sat on its symmetric rest point and its joint never moved. */
static void test_every_uncoupled_unit_starts_oscillating(void)
{
    nv_cpg_params_t p = unit_params();
    p.n_neurons = 6; /* three units, no weights between units */
    for (int i = 0; i < 6; i++) {
        p.tau_s[i] = Q(1.0);
        p.T_s[i] = Q(12.0);
    }
    p.w[2][3] = p.w[3][2] = Q(2.0);
    p.w[4][5] = p.w[5][4] = Q(2.0);
    nv_cpg_t cpg;
    NV_CHECK_EQ_INT(nv_cpg_init(&cpg, &p), NV_CTRL_OK);
    for (int i = 0; i < 6; i++) NV_CHECK_EQ_INT(cpg.x[i], (i % 2 == 0) ? 6554 : 0);
    /* after 100 s (h = 10 ms) each unit's output y_ext - y_flex has changed sign: it oscillates */
    int sign_changes[3] = {0, 0, 0};
    int last_sign[3] = {1, 1, 1};
    for (int k = 0; k < 10000; k++) {
        nv_cpg_step(&cpg, NULL);
        for (int j = 0; j < 3; j++) {
            q16_t y_ext = cpg.x[2 * j] > 0 ? cpg.x[2 * j] : 0;
            q16_t y_flex = cpg.x[2 * j + 1] > 0 ? cpg.x[2 * j + 1] : 0;
            int sign = (y_ext - y_flex) >= 0 ? 1 : -1;
            if (sign != last_sign[j]) sign_changes[j]++;
            last_sign[j] = sign;
        }
    }
    for (int j = 0; j < 3; j++) NV_CHECK(sign_changes[j] >= 6);
}

static void test_reset_and_determinism(void)
{
    nv_cpg_params_t p = unit_params();
    nv_cpg_t a, b;
    nv_cpg_init(&a, &p);
    nv_cpg_init(&b, &p);
    for (int k = 0; k < 3000; k++) nv_cpg_step(&a, NULL);
    NV_CHECK(a.x[0] != 6554 || a.x[1] != 0);
    nv_cpg_reset(&a);
    NV_CHECK(memcmp(&a, &b, sizeof a) == 0);
    for (int k = 0; k < 3000; k++) {
        nv_cpg_step(&a, NULL);
        nv_cpg_step(&b, NULL);
    }
    NV_CHECK(memcmp(&a, &b, sizeof a) == 0);
}

/* The equations bound the state: with w, b, y, v >= 0 and feed 0, tau dx/dt <= u0 - x, so x never
 * rises above max(x(0), u0); dv/dt has v follow y >= 0, so 0 <= v <= max y; and the inhibition
 * is at most (w + b) * u0, so x >= u0 - (w + b) u0. Checked over 400 s, plus a few LSB for
 * rounding. Also: the unit oscillates (both neurons fire in turn). */
static void test_unit_stays_in_bounds(void)
{
    nv_cpg_params_t p = unit_params();
    nv_cpg_t c;
    nv_cpg_init(&c, &p);
    const int32_t tol = 8;
    q16_t x_max = p.u0, x_min = p.u0 - nv_q16_mul(p.w[0][1] + p.b, p.u0);
    int ok_x = 1, ok_v = 1, fired0 = 0, fired1 = 0;
    q16_t y_max = 0;
    for (int k = 0; k < 40000; k++) {
        nv_cpg_step(&c, NULL);
        for (int i = 0; i < 2; i++) {
            if (c.x[i] > x_max + tol || c.x[i] < x_min - tol) ok_x = 0;
            q16_t y = nv_cpg_output(&c, (uint8_t)i);
            if (y > y_max) y_max = y;
            if (c.v[i] < -tol || c.v[i] > y_max + tol) ok_v = 0;
        }
        if (k > 20000 && nv_cpg_output(&c, 0) > Q(0.3)) fired0 = 1;
        if (k > 20000 && nv_cpg_output(&c, 1) > Q(0.3)) fired1 = 1;
    }
    NV_CHECK(ok_x);
    NV_CHECK(ok_v);
    NV_CHECK(fired0 && fired1);
}

/* A coarse step stays bounded while RK4 is stable on the network's fastest mode: with both
 * neurons firing the unit's linearisation has eigenvalue -(1 + w)/tau, so h (1 + w)/tau must stay
 * below RK4's 2.78 (docs/cpg.md); h/tau = 0.9 gives 2.7. The unit must neither blow up nor
 * saturate. (h/tau < 2, nv_ctrl_init's rule, is the Q2.30 range, not a stability guarantee.) */
static void test_large_step_stays_bounded(void)
{
    nv_cpg_params_t p = unit_params();
    p.step_us = 90000;                    /* h = 0.09 s, tau = 0.1 s: h/tau = 0.9 */
    p.tau_s[0] = p.tau_s[1] = Q(0.1);
    nv_cpg_t c;
    NV_CHECK_EQ_INT(nv_cpg_init(&c, &p), NV_CTRL_OK);
    int ok = 1;
    for (int k = 0; k < 5000; k++) {
        nv_cpg_step(&c, NULL);
        for (int i = 0; i < 2; i++)
            if (c.x[i] > Q(4.0) || c.x[i] < Q(-4.0) || c.v[i] > Q(4.0) || c.v[i] < Q(-4.0)) ok = 0;
    }
    NV_CHECK(ok);
}

/* A runaway feed saturates the state at the Q16 bounds and holds it there: it never wraps to
 * the opposite sign (docs/fixed_point.md). b = w = 0, so x -> u0 + feed, past NV_Q16_MAX. */
static void test_saturation_holds_at_bounds(void)
{
    nv_cpg_params_t p = unit_params();
    p.w[0][1] = p.w[1][0] = 0;
    p.b = 0;
    p.step_us = 100000;                   /* h/tau = 0.1: reach the bound in a few hundred steps */
    nv_cpg_t c;
    nv_cpg_init(&c, &p);
    const q16_t feed[2] = {NV_Q16_MAX, NV_Q16_MIN};
    int monotone = 1;
    q16_t prev = c.x[0];
    for (int k = 0; k < 3000; k++) {
        nv_cpg_step(&c, feed);
        if (c.x[0] < prev) monotone = 0;
        prev = c.x[0];
    }
    NV_CHECK(monotone);
    NV_CHECK_EQ_INT(c.x[0], NV_Q16_MAX);
    NV_CHECK_EQ_INT(c.x_frac[0], 0);
    NV_CHECK_EQ_INT(c.v[0], NV_Q16_MAX);  /* v follows y = x to the bound */
    /* x1 -> u0 + MIN = 1 - 32768 (inside the range: no saturation), y1 = 0, v1 -> 0 */
    NV_CHECK(c.x[1] < Q(-32766.0) && c.x[1] > NV_Q16_MIN);
    NV_CHECK_EQ_INT(c.v[1], 0);
    /* and the neurons stay there */
    for (int k = 0; k < 100; k++) nv_cpg_step(&c, feed);
    NV_CHECK_EQ_INT(c.x[0], NV_Q16_MAX);
    /* the worst case for the stages: h/tau just below 2, full-scale opposite feeds, weights at
     * the maximum: every value must stay in range and nothing may trap (UBSan runs this) */
    p.step_us = 199000;
    p.tau_s[0] = p.tau_s[1] = Q(0.1);
    p.T_s[0] = p.T_s[1] = Q(0.1);
    p.w[0][1] = p.w[1][0] = NV_Q16_MAX;
    p.b = NV_Q16_MAX;
    p.u0 = NV_Q16_MAX;
    NV_CHECK_EQ_INT(nv_cpg_init(&c, &p), NV_CTRL_OK);
    for (int k = 0; k < 1000; k++) nv_cpg_step(&c, feed);
    /* saturation is symmetric: INT32_MIN (outside [NV_Q16_MIN, NV_Q16_MAX]) never appears */
    for (int i = 0; i < 2; i++) {
        NV_CHECK(c.x[i] != INT32_MIN);
        NV_CHECK(c.v[i] != INT32_MIN);
    }
}

static uint32_t lcg_state = 12345u;
static uint32_t lcg(void)
{
    lcg_state = lcg_state * 1664525u + 1013904223u;
    return lcg_state >> 8;   /* the low bits of a power-of-two LCG have short periods */
}
static q16_t lcg_q16(q16_t lo, q16_t hi)
{
    return (q16_t)((uint32_t)lo + (uint32_t)(((uint64_t)lcg() << 8 | (lcg() & 0xFFu)) % (uint64_t)((int64_t)hi - lo)));
}

/* nv_cpg_step_split (nv_cpg_step on ARMv6-M) gives the bits of nv_cpg_step_reference: random
 * networks of every size, with weights, gains, tonic inputs and feeds mostly of the shipped
 * gaits' size and sometimes far outside the fused step's ranges (so it hands over to the
 * reference, also mid-step), compared after every step. */
static void test_split_matches_reference(void)
{
    static nv_cpg_t a, b;
    int mismatches = 0, split_trials = 0, outside = 0, steps = 0, fused = 0;
    for (int trial = 0; trial < NV_TEST_ITERS(300); trial++) {
        nv_cpg_params_t p;
        memset(&p, 0, sizeof p);
        p.n_neurons = (uint8_t)(2u + 2u * (lcg() % (NV_MAX_NEURONS / 2u)));
        p.step_us = 1000u + lcg() % 20000u;
        const int wild = lcg() % 4u == 0;          /* a quarter far outside the ranges */
        for (uint8_t i = 0; i < p.n_neurons; i++) {
            p.tau_s[i] = lcg_q16(Q(0.02), Q(1.0));
            p.T_s[i] = lcg_q16(Q(0.04), Q(12.0));
            for (uint8_t j = 0; j < p.n_neurons; j++)
                if (i != j && lcg() % 2u)
                    p.w[i][j] = wild && lcg() % 4u == 0 ? lcg_q16(0, INT32_MAX) : lcg_q16(0, Q(12.0));
        }
        p.b = wild && lcg() % 2u ? lcg_q16(-INT32_MAX, INT32_MAX) : lcg_q16(Q(-2.0), Q(12.0));
        p.u0 = wild && lcg() % 2u ? lcg_q16(-INT32_MAX, INT32_MAX) : lcg_q16(0, Q(15.0));
        if (nv_cpg_init(&a, &p) != NV_CTRL_OK) continue;
        nv_cpg_init(&b, &p);
        split_trials += a.split_bound > 0;
        q16_t feed[NV_MAX_NEURONS];
        for (int k = 0; k < 200; k++) {
            const int big = wild && lcg() % 8u == 0;
            for (uint8_t i = 0; i < p.n_neurons; i++)
                feed[i] = big ? lcg_q16(-INT32_MAX, INT32_MAX) : lcg_q16(Q(-4.0), Q(4.0));
            const q16_t *f = k % 5 == 0 ? NULL : feed;
            nv_cpg_step_reference(&a, f);
            fused += nv_cpg_step_split(&b, f);
            steps++;
            if (memcmp(&a, &b, sizeof a) != 0) {
                mismatches++;
                b = a;
            }
            for (uint8_t i = 0; i < p.n_neurons; i++)
                if (a.split_bound == 0 || a.x[i] >= a.split_bound || a.x[i] <= -a.split_bound ||
                    a.v[i] >= a.split_bound || a.v[i] <= -a.split_bound) {
                    outside++;
                    break;
                }
        }
    }
    printf("test_cpg: split vs reference: %d steps, %d networks in the split range, %d steps "
           "with a state outside it, %d fused steps\n", steps, split_trials, outside, fused);
    NV_CHECK_EQ_INT(mismatches, 0);
    NV_CHECK(split_trials > NV_TEST_ITERS(300) / 2);
    NV_CHECK(outside > 0 && outside < steps / 2);
    /* both ways were taken often: the fused step, and the hand-over (outside the state's range
     * or with an increment too large) */
    NV_CHECK(fused > steps / 4 && steps - fused > steps / 20);
}

/* The fused step's other range: states inside the bound, but increments too large for its
 * 32-bit grouping (|hi| >= 2^24: h/tau = 1 and f near u0 = 2047, so the increment is near 2^41
 * in Q30 at the start). The first step hands over to the reference, with the reference's bits
 * (x is then near u0 and the next steps' increments are small again); the same network at
 * u0 = 2 stays fused. */
static void test_split_hands_over_large_increments(void)
{
    static nv_cpg_t a, b;
    nv_cpg_params_t p = unit_params();
    p.tau_s[0] = p.tau_s[1] = Q(0.01);     /* h/tau = 1 at 10 ms */
    p.w[0][1] = p.w[1][0] = Q(0.5);
    p.b = Q(0.5);
    p.u0 = Q(2047.0);
    NV_CHECK_EQ_INT(nv_cpg_init(&a, &p), NV_CTRL_OK);
    nv_cpg_init(&b, &p);
    NV_CHECK(a.split_bound > a.x[0] && a.split_bound > a.u0 / 2);
    int fused = 0, mismatches = 0;
    for (int k = 0; k < 20; k++) {
        nv_cpg_step_reference(&a, NULL);
        const int f = nv_cpg_step_split(&b, NULL);
        if (k == 0) NV_CHECK_EQ_INT(f, 0);
        mismatches += memcmp(&a, &b, sizeof a) != 0;
    }
    NV_CHECK_EQ_INT(mismatches, 0);
    p.u0 = Q(2.0);
    nv_cpg_init(&a, &p);
    nv_cpg_init(&b, &p);
    fused = 0;
    for (int k = 0; k < 20; k++) {
        nv_cpg_step_reference(&a, NULL);
        fused += nv_cpg_step_split(&b, NULL);
        mismatches += memcmp(&a, &b, sizeof a) != 0;
    }
    NV_CHECK_EQ_INT(fused, 20);
    NV_CHECK_EQ_INT(mismatches, 0);
}

static void test_init_errors(void)
{
    nv_cpg_params_t p = unit_params();
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_OK);

    p = unit_params(); p.n_neurons = 0;
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_ERR_NEURONS);
    p = unit_params(); p.n_neurons = 3;
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_ERR_NEURONS);
    p = unit_params(); p.n_neurons = NV_MAX_NEURONS + 2;
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_ERR_NEURONS);
    p = unit_params(); p.n_neurons = NV_MAX_NEURONS;   /* 32 is allowed */
    for (unsigned i = 0; i < NV_MAX_NEURONS; i++) { p.tau_s[i] = Q(1.0); p.T_s[i] = Q(12.0); }
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_OK);

    p = unit_params(); p.step_us = 0;
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_ERR_STEP);
    p = unit_params(); p.step_us = NV_MAX_STEP_US + 1;
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_ERR_STEP);

    p = unit_params(); p.tau_s[1] = 0;
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_ERR_TIME_CONST);
    p = unit_params(); p.T_s[0] = Q(-1.0);
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_ERR_TIME_CONST);
    p = unit_params(); p.tau_s[0] = 327;     /* 0.00499 s: h/tau = 2.004, outside Q2.30 */
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_ERR_TIME_CONST);
    p = unit_params(); p.tau_s[0] = 328;     /* 0.00500 s: h/tau = 1.998, the largest allowed */
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_OK);
    p = unit_params(); p.step_us = 1; p.T_s[1] = Q(32000.0);   /* h/T = 3e-11: rounds to 0 */
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_ERR_TIME_CONST);

    p = unit_params(); p.w[0][1] = -1;
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_ERR_WEIGHT);
    p = unit_params(); p.w[1][1] = Q(0.5);
    NV_CHECK_EQ_INT(init_with(&p), NV_CTRL_ERR_WEIGHT);

    static nv_ctrl_t c;
    p = unit_params();
    nv_joint_map_t bad[1] = {{Q(0.5), Q(0.5), Q(1.0)}};
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, bad, NULL, NULL, 0), NV_CTRL_ERR_JOINT);
    bad[0].lo_rad = Q(0.6);
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, bad, NULL, NULL, 0), NV_CTRL_ERR_JOINT);
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, NULL, NULL, NULL, 0), NV_CTRL_ERR_JOINT);
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, joint_pm1, NULL, NULL, NV_MAX_TERMINALS + 1),
                    NV_CTRL_ERR_TERMINALS);
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, joint_pm1, NULL, NULL, NV_MAX_TERMINALS), NV_CTRL_OK);

    /* a refused controller is left empty: a tick does nothing, writes no target */
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, bad, NULL, NULL, 0), NV_CTRL_ERR_JOINT);
    q16_t target = 12345;
    nv_ctrl_tick(&c, NULL, &target);
    NV_CHECK_EQ_INT(target, 12345);
    NV_CHECK_EQ_INT(c.cpg.n, 0);

    /* every code has a text */
    for (int e = NV_CTRL_OK; e <= NV_CTRL_ERR_PROGRAM; e++)
        NV_CHECK(strcmp(nv_ctrl_strerror((nv_ctrl_err_t)e), "unknown controller error") != 0);
}

int main(void)
{
    test_coefficients_and_start();
    test_every_uncoupled_unit_starts_oscillating();
    test_reset_and_determinism();
    test_unit_stays_in_bounds();
    test_large_step_stays_bounded();
    test_saturation_holds_at_bounds();
    test_init_errors();
    test_split_matches_reference();
    test_split_hands_over_large_increments();
    return nv_test_summary("test_cpg");
}
