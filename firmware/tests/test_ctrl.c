/* test_ctrl.c - the control tick (nv_ctrl.c): feed programs, the RK4 step, the joint map. */
#include <string.h>

#include "nv_cpg.h"
#include "nv_ctrl.h"
#include "nv_test.h"

#define Q(x) ((q16_t)((x) * 65536.0 + ((x) >= 0 ? 0.5 : -0.5)))   /* test-side literals only */

/* Two joints, four neurons: two figure-3.5 units (w = 2) with weak cross-inhibition. */
static nv_cpg_params_t two_joint_params(void)
{
    nv_cpg_params_t p;
    memset(&p, 0, sizeof p);
    p.n_neurons = 4;
    p.step_us = 1000;
    for (int i = 0; i < 4; i++) {
        p.tau_s[i] = Q(0.1);
        p.T_s[i] = Q(0.4);
    }
    p.w[0][1] = p.w[1][0] = p.w[2][3] = p.w[3][2] = Q(2.0);
    p.w[0][2] = p.w[2][1] = Q(0.3);
    p.b = Q(2.5);
    p.u0 = Q(1.0);
    return p;
}

static const nv_joint_map_t joints2[2] = {
    {Q(-1.5), Q(1.5), Q(2.0)},   /* humanoid waist limits (docs/thesis.md section 4) */
    {Q(0.1), Q(2.5), Q(1.0)},    /* knee */
};

/* feed_0 = terminal 0, feed_1 = const 1, feed_2 = terminal 1 * const 0, feed_3 = NULL (0) */
static const uint8_t prog_t0[] = {NV_OP_PUSH_TERM, 0};
static const uint8_t prog_c1[] = {NV_OP_PUSH_CONST, 1};
static const uint8_t prog_mul[] = {NV_OP_PUSH_TERM, 1, NV_OP_PUSH_CONST, 0, NV_OP_MUL};

static void test_tick_equals_step_with_program_feeds(void)
{
    nv_cpg_params_t p = two_joint_params();
    const nv_program_t progs[4] = {{prog_t0, sizeof prog_t0}, {prog_c1, sizeof prog_c1},
                                   {prog_mul, sizeof prog_mul}, {NULL, 0}};
    const q16_t consts[NV_VM_N_CONSTS] = {Q(0.5), Q(-0.25), 0, 0};
    static nv_ctrl_t c;
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, joints2, consts, progs, 2), NV_CTRL_OK);
    NV_CHECK_EQ_INT(c.n_joints, 2);
    nv_cpg_t ref;
    NV_CHECK_EQ_INT(nv_cpg_init(&ref, &p), NV_CTRL_OK);
    int same = 1, inside = 1;
    for (int k = 0; k < 5000; k++) {
        /* terminals that change every tick, as sensors do */
        const q16_t terms[2] = {(q16_t)((k % 200) * 300 - 30000), Q(0.8)};
        q16_t targets[2];
        nv_ctrl_tick(&c, terms, targets);
        const q16_t feed[4] = {terms[0], consts[1], nv_q16_mul(terms[1], consts[0]), 0};
        nv_cpg_step(&ref, feed);
        if (memcmp(c.feed, feed, sizeof feed) != 0) same = 0;
        if (memcmp(c.cpg.x, ref.x, sizeof ref.x) != 0 || memcmp(c.cpg.v, ref.v, sizeof ref.v) != 0)
            same = 0;
        for (uint8_t j = 0; j < 2; j++) {
            if (targets[j] < joints2[j].lo_rad || targets[j] > joints2[j].hi_rad) inside = 0;
            if (targets[j] != nv_joint_target_rad(&joints2[j], nv_ctrl_unit_output(&c, j)))
                same = 0;
        }
    }
    NV_CHECK(same);
    NV_CHECK(inside);
    NV_CHECK_EQ_INT(c.feed[2], 26215);   /* 52429 * 32768 / 65536 = 26214.5, ties up */
    /* reset: back to the documented start, feeds cleared */
    nv_ctrl_reset(&c);
    NV_CHECK_EQ_INT(c.cpg.x[0], 6554);
    NV_CHECK_EQ_INT(c.cpg.x[1], 0);
    NV_CHECK_EQ_INT(c.feed[0], 0);
}

/* nv_ctrl_tick_feed with the feeds nv_vm_run gives: the same state, feeds and targets as
 * nv_ctrl_tick (the simulator computes its feeds another way and calls it) */
static void test_tick_feed_equals_tick(void)
{
    nv_cpg_params_t p = two_joint_params();
    const nv_program_t progs[4] = {{prog_t0, sizeof prog_t0}, {prog_c1, sizeof prog_c1},
                                   {prog_mul, sizeof prog_mul}, {NULL, 0}};
    const q16_t consts[NV_VM_N_CONSTS] = {Q(0.5), Q(-0.25), 0, 0};
    static nv_ctrl_t a, b;
    NV_CHECK_EQ_INT(nv_ctrl_init(&a, &p, joints2, consts, progs, 2), NV_CTRL_OK);
    NV_CHECK_EQ_INT(nv_ctrl_init(&b, &p, joints2, consts, progs, 2), NV_CTRL_OK);
    int same = 1;
    for (int k = 0; k < 3000; k++) {
        const q16_t terms[2] = {(q16_t)((k % 150) * 400 - 30000), (q16_t)(k * 37 % 90000)};
        q16_t ta[2], tb[2], feed[4];
        nv_ctrl_tick(&a, terms, ta);
        for (int i = 0; i < 4; i++)
            feed[i] = progs[i].code != NULL
                ? nv_vm_run(progs[i].code, progs[i].len, terms, consts) : 0;
        nv_ctrl_tick_feed(&b, feed, k % 2 ? tb : NULL);
        if (k % 2 == 0) memcpy(tb, ta, sizeof tb);   /* targets NULL: step only */
        if (memcmp(&a.cpg, &b.cpg, sizeof a.cpg) != 0 || memcmp(a.feed, b.feed, sizeof a.feed) != 0
            || memcmp(ta, tb, sizeof ta) != 0)
            same = 0;
    }
    NV_CHECK(same);
    NV_CHECK(a.cpg.x[0] != 6554);   /* it moved */
}

static void test_unit_output(void)
{
    nv_cpg_params_t p = two_joint_params();
    static nv_ctrl_t c;
    nv_ctrl_init(&c, &p, joints2, NULL, NULL, 0);
    c.cpg.x[2] = Q(0.7);
    c.cpg.x[3] = Q(-0.2);   /* y = 0 */
    NV_CHECK_EQ_INT(nv_ctrl_unit_output(&c, 1), Q(0.7));
    c.cpg.x[3] = Q(0.9);
    NV_CHECK_EQ_INT(nv_ctrl_unit_output(&c, 1), Q(0.7) - Q(0.9));
    NV_CHECK_EQ_INT(nv_ctrl_unit_output(&c, 2), 0);   /* no such joint */
}

static void test_program_errors(void)
{
    nv_cpg_params_t p = two_joint_params();
    static nv_ctrl_t c;
    const uint8_t bad_op[] = {0xFF};
    const uint8_t term_range[] = {NV_OP_PUSH_TERM, 2};   /* n_terminals = 2: index 2 is out */
    const uint8_t two_left[] = {NV_OP_PUSH_TERM, 0, NV_OP_PUSH_TERM, 1};
    nv_program_t progs[4] = {{NULL, 0}, {NULL, 0}, {NULL, 0}, {NULL, 0}};
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, joints2, NULL, progs, 2), NV_CTRL_OK);
    progs[3] = (nv_program_t){bad_op, sizeof bad_op};
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, joints2, NULL, progs, 2), NV_CTRL_ERR_PROGRAM);
    progs[3] = (nv_program_t){term_range, sizeof term_range};
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, joints2, NULL, progs, 2), NV_CTRL_ERR_PROGRAM);
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, joints2, NULL, progs, 3), NV_CTRL_OK);
    progs[3] = (nv_program_t){two_left, sizeof two_left};
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, joints2, NULL, progs, 2), NV_CTRL_ERR_PROGRAM);
    progs[3] = (nv_program_t){prog_t0, 0};                /* code but no bytes */
    NV_CHECK_EQ_INT(nv_ctrl_init(&c, &p, joints2, NULL, progs, 2), NV_CTRL_ERR_PROGRAM);
    NV_CHECK_EQ_INT(c.cpg.n, 0);
    NV_CHECK(c.program[0].code == NULL);
}

/* The joint map's promise: inside [lo, hi] for every signal and gain, including the extremes. */
static void test_joint_map(void)
{
    const nv_joint_map_t pm1 = {Q(-1.0), Q(1.0), Q(1.0)};
    NV_CHECK_EQ_INT(nv_joint_target_rad(&pm1, 0), 0);
    NV_CHECK_EQ_INT(nv_joint_target_rad(&pm1, Q(0.5)), Q(0.5));
    NV_CHECK_EQ_INT(nv_joint_target_rad(&pm1, Q(-0.25)), Q(-0.25));
    NV_CHECK_EQ_INT(nv_joint_target_rad(&pm1, Q(1.0)), Q(1.0));
    NV_CHECK_EQ_INT(nv_joint_target_rad(&pm1, Q(7.0)), Q(1.0));
    NV_CHECK_EQ_INT(nv_joint_target_rad(&pm1, NV_Q16_MIN), Q(-1.0));
    const nv_joint_map_t knee = {Q(0.1), Q(2.5), Q(0.5)};
    NV_CHECK_EQ_INT(nv_joint_target_rad(&knee, 0), (Q(0.1) + Q(2.5)) / 2);   /* mid */
    NV_CHECK_EQ_INT(nv_joint_target_rad(&knee, Q(2.0)), Q(2.5));             /* gain * 2 = 1 */
    NV_CHECK_EQ_INT(nv_joint_target_rad(&knee, Q(-3.0)), Q(0.1));
    const nv_joint_map_t flipped = {Q(0.1), Q(2.5), Q(-0.5)};                /* sign per joint */
    NV_CHECK_EQ_INT(nv_joint_target_rad(&flipped, Q(2.0)), Q(0.1));

    const q16_t extremes[] = {NV_Q16_MIN, NV_Q16_MIN + 1, -NV_Q16_ONE - 1, -NV_Q16_ONE, -1, 0, 1,
                              NV_Q16_ONE, NV_Q16_ONE + 1, NV_Q16_MAX - 1, NV_Q16_MAX};
    const nv_joint_map_t maps[] = {
        {NV_Q16_MIN, NV_Q16_MAX, NV_Q16_MAX}, {NV_Q16_MIN, NV_Q16_MAX, NV_Q16_MIN},
        {NV_Q16_MAX - 1, NV_Q16_MAX, 1}, {NV_Q16_MIN, NV_Q16_MIN + 1, NV_Q16_ONE},
        {Q(-0.9), Q(0.5), 0}, {Q(-2.2), 0, Q(3.0)}, {0, 1, NV_Q16_MAX},
    };
    int inside = 1, monotone = 1;
    for (size_t m = 0; m < sizeof maps / sizeof maps[0]; m++) {
        q16_t prev = 0;
        for (size_t e = 0; e < sizeof extremes / sizeof extremes[0]; e++) {
            q16_t t = nv_joint_target_rad(&maps[m], extremes[e]);
            if (t < maps[m].lo_rad || t > maps[m].hi_rad) inside = 0;
            /* the target moves with the signal in the direction of the gain's sign */
            if (e > 0 && maps[m].gain > 0 && t < prev) monotone = 0;
            if (e > 0 && maps[m].gain < 0 && t > prev) monotone = 0;
            prev = t;
        }
    }
    NV_CHECK(inside);
    NV_CHECK(monotone);
    /* a sweep over signals for a realistic map: inside, and both ends reached */
    const nv_joint_map_t ankle = {Q(-0.9), Q(0.5), Q(1.3)};
    int lo_hit = 0, hi_hit = 0;
    inside = 1;
    for (int32_t s = -200000; s <= 200000; s += 7) {
        q16_t t = nv_joint_target_rad(&ankle, s);
        if (t < ankle.lo_rad || t > ankle.hi_rad) inside = 0;
        lo_hit |= t == ankle.lo_rad;
        hi_hit |= t == ankle.hi_rad;
    }
    NV_CHECK(inside && lo_hit && hi_hit);
}

int main(void)
{
    test_tick_equals_step_with_program_feeds();
    test_tick_feed_equals_tick();
    test_unit_output();
    test_program_errors();
    test_joint_map();
    return nv_test_summary("test_ctrl");
}
