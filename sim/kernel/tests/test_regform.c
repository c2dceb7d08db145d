/* test_regform.c - the register form of the feed programs (sim/kernel/nv_regform.c) gives the
 * stack machine's values, bit for bit: random controllers of random trees (with shared
 * subtrees through TEE/LOAD, NULL programs, literals), terminals at the edges of Q16.16 so that
 * every saturation is taken, the ordering by depth and kind, and the size limit. Part of
 * `make ctest`, under AddressSanitizer and UBSan. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "nv_regform.h"
#include "nv_test.h"
#include "nv_vm.h"

static uint64_t rng_state = 0x9E3779B97F4A7C15ull;
static uint32_t rnd_below(uint32_t n)
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (uint32_t)((rng_state * 0x2545F4914F6CDD1Dull) >> 32) % n;
}

static q16_t rnd_value(void)
{
    static const q16_t edge[] = {0, 1, -1, NV_Q16_ONE, -NV_Q16_ONE, NV_Q16_HALF, NV_Q16_MAX,
                                 NV_Q16_MIN, NV_Q16_MAX - 1, NV_Q16_MIN + 1, 1 << 24, -(1 << 24)};
    if (rnd_below(3) == 0) return edge[rnd_below(sizeof edge / sizeof edge[0])];
    return (q16_t)(rnd_below(1u << 31) - (1u << 30)) >> rnd_below(16);
}

/* a grow-method tree in postfix; *tees counts the slots written so far */
static void grow(uint8_t *code, size_t *n, unsigned height, uint8_t n_terms, unsigned *tees)
{
    if (height <= 1 || rnd_below(6) == 0) {
        const uint32_t r = rnd_below(100);
        if (r < 60 || (r >= 90 && *tees == 0)) {
            code[(*n)++] = NV_OP_PUSH_TERM;
            code[(*n)++] = (uint8_t)rnd_below(n_terms);
        } else if (r < 75) {
            code[(*n)++] = NV_OP_PUSH_CONST;
            code[(*n)++] = (uint8_t)rnd_below(NV_VM_N_CONSTS);
        } else if (r < 90) {
            const uint32_t v = (uint32_t)rnd_value();
            code[(*n)++] = NV_OP_PUSH_IMM;
            for (int b = 0; b < 4; b++) code[(*n)++] = (uint8_t)(v >> (8 * b));
        } else {
            code[(*n)++] = NV_OP_LOAD;
            code[(*n)++] = (uint8_t)rnd_below(*tees);
        }
        return;
    }
    const uint32_t f = rnd_below(100);
    if (f < 70) {
        grow(code, n, height - 1, n_terms, tees);
        grow(code, n, height - 1, n_terms, tees);
        code[(*n)++] = (uint8_t)(NV_OP_ADD + rnd_below(3));
    } else {
        grow(code, n, height - 1, n_terms, tees);
        code[(*n)++] = f < 85 ? NV_OP_STEP : NV_OP_RELU;
    }
    if (*tees < NV_VM_SLOTS && rnd_below(10) == 0) {
        code[(*n)++] = NV_OP_TEE;
        code[(*n)++] = (uint8_t)(*tees)++;
    }
}

static int disagreements;

/* every feed of c against nv_vm_run_switch, for several terminal vectors */
static void check_controller(const nv_ctrl_t *c)
{
    nv_regform_t rf;
    NV_CHECK_EQ_INT(nv_regform_build(&rf, c), 0);
    q16_t terms[NV_MAX_TERMINALS], feed[NV_MAX_NEURONS];
    for (int t = 0; t < 8; t++) {
        for (unsigned k = 0; k < c->n_terminals; k++) terms[k] = rnd_value();
        nv_regform_feed(&rf, terms, feed);
        for (unsigned i = 0; i < c->cpg.n; i++) {
            const nv_program_t *p = &c->program[i];
            const q16_t want = p->code != NULL
                ? nv_vm_run_switch(p->code, p->len, terms, c->consts) : 0;
            if (feed[i] != want) {
                if (disagreements++ < 5)
                    fprintf(stderr, "neuron %u: register form %ld, stack machine %ld\n", i,
                            (long)feed[i], (long)want);
            }
        }
    }
    nv_regform_free(&rf);
}

static void test_random_controllers(void)
{
    static uint8_t code[NV_MAX_NEURONS][NV_VM_MAX_BYTES + 64];
    int controllers = 0;
    for (int round = 0; round < NV_TEST_ITERS(2000); round++) {
        nv_ctrl_t c;
        memset(&c, 0, sizeof c);
        c.cpg.n = (uint8_t)(2u * (1u + rnd_below(NV_MAX_NEURONS / 2u)));
        c.n_terminals = (uint8_t)(1u + rnd_below(NV_MAX_TERMINALS));
        for (int k = 0; k < (int)NV_VM_N_CONSTS; k++) c.consts[k] = rnd_value();
        for (unsigned i = 0; i < c.cpg.n; i++) {
            if (rnd_below(8) == 0) continue;   /* no program: feed 0 */
            for (;;) {
                size_t n = 0;
                unsigned tees = 0;
                grow(code[i], &n, 1u + rnd_below(10), c.n_terminals, &tees);
                if (nv_vm_verify(code[i], n, c.n_terminals, NULL) != NV_VM_OK) continue;
                c.program[i].code = code[i];
                c.program[i].len = (uint16_t)n;
                break;
            }
        }
        check_controller(&c);
        controllers++;
    }
    NV_CHECK_EQ_INT(disagreements, 0);
    NV_CHECK(controllers > 0);
}

/* Max(t0 - 0.5) x c1 with t0 - 0.5 shared: TEE 0, then LOAD 0 + (a literal) */
static void test_example(void)
{
    static const uint8_t prog[] = {0x01, 0x00, 0x03, 0x00, 0x80, 0x00, 0x00, 0x11, 0x20, 0x00,
                                   0x14, 0x02, 0x01, 0x12, 0x21, 0x00, 0x10};
    NV_CHECK_EQ_INT(nv_vm_verify(prog, sizeof prog, 1, NULL), NV_VM_OK);
    nv_ctrl_t c;
    memset(&c, 0, sizeof c);
    c.cpg.n = 2;
    c.n_terminals = 1;
    c.consts[1] = 2 * NV_Q16_ONE;
    c.program[1].code = prog;
    c.program[1].len = sizeof prog;
    nv_regform_t rf;
    NV_CHECK_EQ_INT(nv_regform_build(&rf, &c), 0);
    NV_CHECK_EQ_INT(rf.n_ops, 4);           /* SUB, RELU, MUL, ADD: the pushes, TEE and LOAD vanish */
    const q16_t t = 3 * NV_Q16_ONE;
    q16_t feed[2];
    nv_regform_feed(&rf, &t, feed);
    NV_CHECK_EQ_INT(feed[0], 0);
    /* Max(2.5) * 2 + 2.5 = 7.5 */
    NV_CHECK_EQ_INT(feed[1], 7 * NV_Q16_ONE + NV_Q16_HALF);
    nv_regform_free(&rf);
}

/* More values than 16-bit indices reach: refused (the kernel then runs nv_vm_run) */
static void test_size_limit(void)
{
    static uint8_t chain[NV_VM_MAX_BYTES];
    chain[0] = NV_OP_PUSH_TERM;
    chain[1] = 0;
    memset(chain + 2, NV_OP_RELU, sizeof chain - 2);
    NV_CHECK_EQ_INT(nv_vm_verify(chain, sizeof chain, 1, NULL), NV_VM_OK);
    nv_ctrl_t c;
    memset(&c, 0, sizeof c);
    c.cpg.n = NV_MAX_NEURONS;
    c.n_terminals = 1;
    for (unsigned i = 0; i < c.cpg.n; i++) {
        c.program[i].code = chain;
        c.program[i].len = sizeof chain;
    }
    nv_regform_t rf;
    NV_CHECK_EQ_INT(nv_regform_build(&rf, &c), 1);
    NV_CHECK(rf.val == NULL && rf.op == NULL);
    nv_regform_free(&rf);
    c.cpg.n = 2;    /* 2 x 4,094 operations fit */
    check_controller(&c);
    NV_CHECK_EQ_INT(disagreements, 0);
}

int main(void)
{
    test_example();
    test_random_controllers();
    test_size_limit();
    return nv_test_summary("test_regform");
}
