/* test_vm.c - the feed_i() VM against a tree evaluator, the verifier against a corpus of
 * malformed programs, and a randomized fuzz run of both (under ASan + UBSan via `make ctest`).
 *
 * The tree evaluator is written independently of nv_vm.c: it recurses over an expression tree
 * and calls nv_fixed.h directly, so a bug in the interpreter's stack handling shows as a
 * mismatch. The same trees are compiled to bytecode here, with TEE/LOAD for repeated subtrees
 * as the GP compiler does.
 */
#include <stdlib.h>
#include <string.h>

#include "nv_fixed.h"
#include "nv_test.h"
#include "nv_vm.h"

/* xorshift64*: deterministic, so a failure reproduces */
static uint64_t rng_state = 0x9E3779B97F4A7C15ull;
static uint32_t rnd(void)
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (uint32_t)((rng_state * 0x2545F4914F6CDD1Dull) >> 32);
}
static uint32_t rnd_below(uint32_t n) { return rnd() % n; }

/* a value with a wide spread: small, around one, and huge (to hit saturation) */
static q16_t rnd_q16(void)
{
    switch (rnd_below(5)) {
    case 0: return (q16_t)(rnd_below(1u << 17)) - (1 << 16);           /* |x| < 1 */
    case 1: return (q16_t)(rnd_below(1u << 23)) - (1 << 22);           /* |x| < 64 */
    case 2: return rnd_below(2) ? NV_Q16_MAX - (q16_t)rnd_below(4) : NV_Q16_MIN + (q16_t)rnd_below(4);
    case 3: return 0;
    default: {
        q16_t v = (q16_t)rnd();
        return v == INT32_MIN ? NV_Q16_MIN : v;
    }
    }
}

/* ---- every interpreter loop ----------------------------------------------------------
 * nv_vm_run is one of the loops of nv_vm.h (NV_VM_LOOP); the others that are built here must
 * give the same value on every verified program. run_all returns nv_vm_run's value and counts
 * each loop that disagrees with it in loop_disagreements. The program is run from an exact-size
 * heap copy, so ASan sees any read past its end (the flat loop reads two bytes after each
 * opcode, and must hand the last one or two instructions to its switch). */
static long loop_disagreements;

static q16_t run_all(const uint8_t *code, size_t len, const q16_t *terms, const q16_t *consts)
{
    uint8_t *heap = malloc(len ? len : 1);
    if (heap == NULL) abort();
    memcpy(heap, code, len);
    const q16_t got = nv_vm_run(heap, len, terms, consts);
    if (nv_vm_run_switch(heap, len, terms, consts) != got) loop_disagreements++;
#if NV_VM_HAVE_THREADED
    if (nv_vm_run_threaded(heap, len, terms, consts) != got) loop_disagreements++;
#endif
#if NV_VM_HAVE_FLAT
    if (nv_vm_run_flat(heap, len, terms, consts) != got) loop_disagreements++;
#endif
    free(heap);
    return got;
}

/* ---- expression trees ---------------------------------------------------------------- */
enum { T_TERM, T_CONST, T_IMM, T_ADD, T_SUB, T_MUL, T_STEP, T_RELU };
typedef struct node {
    int kind;
    int32_t val;           /* index or literal */
    int a, b;              /* children */
} node_t;

#define MAX_NODES 512
static node_t nodes[MAX_NODES];
static int n_nodes;

static int gen(int depth, uint8_t n_terms)
{
    int k = n_nodes++;
    node_t *n = &nodes[k];
    if (depth == 0 || rnd_below(4) == 0) {
        int leaf = (int)rnd_below(3);
        n->kind = leaf == 0 ? T_TERM : (leaf == 1 ? T_CONST : T_IMM);
        n->val = leaf == 0 ? (int32_t)rnd_below(n_terms) : (leaf == 1 ? (int32_t)rnd_below(4) : rnd_q16());
        return k;
    }
    n->kind = T_ADD + (int)rnd_below(5);
    int a = gen(depth - 1, n_terms);
    nodes[k].a = a;
    if (nodes[k].kind <= T_MUL) {
        int b = gen(depth - 1, n_terms);
        nodes[k].b = b;
    }
    return k;
}

static q16_t eval(int k, const q16_t *terms, const q16_t *consts)
{
    const node_t *n = &nodes[k];
    switch (n->kind) {
    case T_TERM: return terms[n->val];
    case T_CONST: return consts[n->val];
    case T_IMM: return n->val;
    case T_ADD: return nv_q16_add(eval(n->a, terms, consts), eval(n->b, terms, consts));
    case T_SUB: return nv_q16_sub(eval(n->a, terms, consts), eval(n->b, terms, consts));
    case T_MUL: return nv_q16_mul(eval(n->a, terms, consts), eval(n->b, terms, consts));
    case T_STEP: return nv_q16_step(eval(n->a, terms, consts));
    default: return nv_q16_relu(eval(n->a, terms, consts));
    }
}

/* Compile post-order. The tree's root subtree at `shared` (if >= 0) is computed once, TEE'd
 * into slot 3, and every later occurrence of the same node becomes a LOAD. */
static uint8_t code_buf[NV_VM_MAX_BYTES + 64];
static size_t code_len;
static int shared_node, shared_done;

static void emit(uint8_t b) { code_buf[code_len++] = b; }

static void compile(int k)
{
    const node_t *n = &nodes[k];
    if (k == shared_node && shared_done) {
        emit(NV_OP_LOAD);
        emit(3);
        return;
    }
    switch (n->kind) {
    case T_TERM: emit(NV_OP_PUSH_TERM); emit((uint8_t)n->val); break;
    case T_CONST: emit(NV_OP_PUSH_CONST); emit((uint8_t)n->val); break;
    case T_IMM: {
        uint32_t u = (uint32_t)n->val;
        emit(NV_OP_PUSH_IMM);
        for (int i = 0; i < 4; i++) emit((uint8_t)(u >> (8 * i)));
        break;
    }
    default:
        compile(n->a);
        if (n->kind <= T_MUL) compile(n->b);
        emit((uint8_t)(NV_OP_ADD + (n->kind - T_ADD)));
    }
    if (k == shared_node && !shared_done) {
        emit(NV_OP_TEE);
        emit(3);
        shared_done = 1;
    }
}

static void test_against_trees(void)
{
    int mismatches = 0, rejected = 0, saturated = 0;
    for (int prog = 0; prog < 3000; prog++) {
        uint8_t n_terms = (uint8_t)(1 + rnd_below(40));
        n_nodes = 0;
        int root = gen((int)rnd_below(7), n_terms);
        /* Turn a random subtree into a DAG use: the root becomes ADD(sub, root) so the
         * subtree appears twice, the second time through LOAD. */
        shared_node = -1;
        shared_done = 0;
        if (rnd_below(2) && n_nodes + 1 < MAX_NODES) {
            int sub = (int)rnd_below((uint32_t)n_nodes);
            int top = n_nodes++;
            nodes[top] = (node_t){.kind = T_ADD, .a = root, .b = sub};
            root = top;
            shared_node = sub;
        }
        code_len = 0;
        compile(root);
        nv_vm_info_t info;
        if (nv_vm_verify(code_buf, code_len, n_terms, &info) != NV_VM_OK) {
            rejected++;
            continue;
        }
        for (int trial = 0; trial < 8; trial++) {
            q16_t terms[40], consts[4];
            for (int i = 0; i < 40; i++) terms[i] = rnd_q16();
            for (int i = 0; i < 4; i++) consts[i] = rnd_q16();
            q16_t want = eval(root, terms, consts);
            q16_t got = run_all(code_buf, code_len, terms, consts);
            if (want == NV_Q16_MAX || want == NV_Q16_MIN) saturated++;
            if (want != got) mismatches++;
        }
    }
    NV_CHECK_EQ_INT(mismatches, 0);
    /* trees of depth <= 6 need at most 8 stack slots: all must verify */
    NV_CHECK_EQ_INT(rejected, 0);
    /* the value generator must actually drive results into saturation */
    NV_CHECK(saturated > 100);
}

/* ---- the malformed-program corpus ----------------------------------------------------- */
typedef struct bad_case {
    const char *name;
    uint8_t code[16];
    size_t len;
    nv_vm_err_t want;
    uint16_t want_offset;
} bad_case_t;

static void test_corpus(void)
{
    static const bad_case_t cases[] = {
        {"empty", {0}, 0, NV_VM_ERR_EMPTY, 0},
        {"bad opcode", {0x01, 0x00, 0xFF}, 3, NV_VM_ERR_BAD_OPCODE, 2},
        {"opcode 0x00", {0x00}, 1, NV_VM_ERR_BAD_OPCODE, 0},
        {"truncated PUSH_TERM", {0x01}, 1, NV_VM_ERR_TRUNCATED, 0},
        {"truncated PUSH_IMM", {0x01, 0x00, 0x03, 0x00, 0x00, 0x01}, 6, NV_VM_ERR_TRUNCATED, 2},
        {"truncated TEE", {0x01, 0x00, 0x20}, 3, NV_VM_ERR_TRUNCATED, 2},
        {"terminal out of range", {0x01, 0x05}, 2, NV_VM_ERR_TERM_RANGE, 0},
        {"const out of range", {0x02, 0x04}, 2, NV_VM_ERR_CONST_RANGE, 0},
        {"TEE slot out of range", {0x01, 0x00, 0x20, 0x10}, 4, NV_VM_ERR_SLOT_RANGE, 2},
        {"LOAD slot out of range", {0x21, 0x10}, 2, NV_VM_ERR_SLOT_RANGE, 0},
        {"LOAD unset slot", {0x01, 0x00, 0x20, 0x01, 0x21, 0x02, 0x10}, 7, NV_VM_ERR_SLOT_UNSET, 4},
        {"LOAD before TEE", {0x21, 0x00, 0x01, 0x00, 0x20, 0x00}, 6, NV_VM_ERR_SLOT_UNSET, 0},
        {"binary underflow", {0x01, 0x00, 0x10}, 3, NV_VM_ERR_UNDERFLOW, 2},
        {"unary on empty", {0x13}, 1, NV_VM_ERR_UNDERFLOW, 0},
        {"TEE on empty", {0x20, 0x00}, 2, NV_VM_ERR_UNDERFLOW, 0},
        {"two values left", {0x01, 0x00, 0x01, 0x01}, 4, NV_VM_ERR_RESULT, 4},
        {"PUSH_IMM INT32_MIN", {0x03, 0x00, 0x00, 0x00, 0x80}, 5, NV_VM_ERR_IMM_RANGE, 0},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        nv_vm_info_t info;
        nv_vm_err_t e = nv_vm_verify(cases[i].code, cases[i].len, 4, &info);
        if (e != cases[i].want || info.error_offset != cases[i].want_offset)
            fprintf(stderr, "corpus case '%s': got %d at %u\n", cases[i].name, (int)e,
                    (unsigned)info.error_offset);
        NV_CHECK_EQ_INT(e, cases[i].want);
        NV_CHECK_EQ_INT(info.error_offset, cases[i].want_offset);
        NV_CHECK(strlen(nv_vm_strerror(e)) > 0);
    }

    /* overflow: 33 pushes; the 33rd (offset 64) is the one at fault */
    uint8_t deep[2 * 33 + 32];
    size_t n = 0;
    for (int i = 0; i < 33; i++) { deep[n++] = NV_OP_PUSH_CONST; deep[n++] = 0; }
    for (int i = 0; i < 32; i++) deep[n++] = NV_OP_ADD;
    nv_vm_info_t info;
    NV_CHECK_EQ_INT(nv_vm_verify(deep, n, 1, &info), NV_VM_ERR_OVERFLOW);
    NV_CHECK_EQ_INT(info.error_offset, 64);
    /* exactly 32 deep is allowed, and runs: 32 copies of const 0 summed */
    n = 0;
    for (int i = 0; i < 32; i++) { deep[n++] = NV_OP_PUSH_CONST; deep[n++] = 0; }
    for (int i = 0; i < 31; i++) deep[n++] = NV_OP_ADD;
    NV_CHECK_EQ_INT(nv_vm_verify(deep, n, 0, &info), NV_VM_OK);
    NV_CHECK_EQ_INT(info.max_depth, 32);
    NV_CHECK_EQ_INT(info.n_ops, 63);
    const q16_t consts[4] = {NV_Q16_ONE, 0, 0, 0};
    NV_CHECK_EQ_INT(run_all(deep, n, NULL, consts), 32 * NV_Q16_ONE);

    /* oversized: 4097 bytes refused, 4096 accepted (a chain of RELUs) */
    static uint8_t big[NV_VM_MAX_BYTES + 1];
    big[0] = NV_OP_PUSH_CONST;
    big[1] = 1;
    memset(big + 2, NV_OP_RELU, sizeof big - 2);
    NV_CHECK_EQ_INT(nv_vm_verify(big, NV_VM_MAX_BYTES, 0, &info), NV_VM_OK);
    NV_CHECK_EQ_INT(info.n_ops, NV_VM_MAX_BYTES - 1);
    NV_CHECK_EQ_INT(nv_vm_verify(big, NV_VM_MAX_BYTES + 1, 0, &info), NV_VM_ERR_TOO_LONG);
    NV_CHECK_EQ_INT(info.error_offset, NV_VM_MAX_BYTES);
    NV_CHECK_EQ_INT(nv_vm_verify(NULL, 0, 0, NULL), NV_VM_ERR_EMPTY);

    /* every code has its own text, and unknown codes get a text too */
    for (int e = NV_VM_OK; e <= NV_VM_ERR_IMM_RANGE; e++)
        for (int f = e + 1; f <= NV_VM_ERR_IMM_RANGE; f++)
            NV_CHECK(strcmp(nv_vm_strerror((nv_vm_err_t)e), nv_vm_strerror((nv_vm_err_t)f)) != 0);
    NV_CHECK(nv_vm_strerror((nv_vm_err_t)999) != NULL);
}

/* Small worked examples, including saturation and rounding at the edges. */
static void test_examples(void)
{
    const q16_t terms[3] = {3 * NV_Q16_ONE, -2 * NV_Q16_ONE, NV_Q16_MAX};
    const q16_t consts[4] = {NV_Q16_HALF, NV_Q16_ONE, -NV_Q16_ONE, 7};
    /* (t0 - t1) * c0 = 2.5 */
    const uint8_t p1[] = {0x01, 0, 0x01, 1, 0x11, 0x02, 0, 0x12};
    NV_CHECK_EQ_INT(nv_vm_verify(p1, sizeof p1, 3, NULL), NV_VM_OK);
    NV_CHECK_EQ_INT(run_all(p1, sizeof p1, terms, consts), 5 * NV_Q16_HALF);
    /* t2 + t2 saturates at MAX; then 0 - that is MIN, never INT32_MIN */
    const uint8_t p2[] = {0x03, 0, 0, 0, 0, 0x01, 2, 0x01, 2, 0x10, 0x11};
    NV_CHECK_EQ_INT(nv_vm_verify(p2, sizeof p2, 3, NULL), NV_VM_OK);
    NV_CHECK_EQ_INT(run_all(p2, sizeof p2, terms, consts), NV_Q16_MIN);
    /* H(t1) = 0, Max(t1) = 0, H(0) = 1 */
    const uint8_t p3[] = {0x01, 1, 0x13, 0x01, 1, 0x14, 0x10, 0x13};
    NV_CHECK_EQ_INT(nv_vm_verify(p3, sizeof p3, 3, NULL), NV_VM_OK);
    NV_CHECK_EQ_INT(run_all(p3, sizeof p3, terms, consts), NV_Q16_ONE);
    /* TEE/LOAD: (t0 TEE 5) * LOAD 5 = 9 */
    const uint8_t p4[] = {0x01, 0, 0x20, 5, 0x21, 5, 0x12};
    NV_CHECK_EQ_INT(nv_vm_verify(p4, sizeof p4, 3, NULL), NV_VM_OK);
    NV_CHECK_EQ_INT(run_all(p4, sizeof p4, terms, consts), 9 * NV_Q16_ONE);
    /* c3 * c0 = 7 * 0.5 = 3.5 -> rounds to nearest, tie toward +inf: 4 (raw units) */
    const uint8_t p5[] = {0x02, 3, 0x02, 0, 0x12};
    NV_CHECK_EQ_INT(run_all(p5, sizeof p5, terms, consts), 4);
    /* a negative little-endian literal: -1.5 = 0xFFFE8000 */
    const uint8_t p6[] = {0x03, 0x00, 0x80, 0xFE, 0xFF};
    NV_CHECK_EQ_INT(nv_vm_verify(p6, sizeof p6, 0, NULL), NV_VM_OK);
    NV_CHECK_EQ_INT(run_all(p6, sizeof p6, terms, consts), -3 * NV_Q16_HALF);
}

/* Random bytes and mutations of valid programs: the verifier must never crash, and any program
 * it accepts must run without touching memory outside its arrays (ASan watches). Accepted
 * random programs are also checked against a bounds-checked shadow interpreter. */
static int shadow_run(const uint8_t *code, size_t len, uint8_t n_terms, const q16_t *terms,
                      const q16_t *consts, q16_t *out)
{
    q16_t st[NV_VM_STACK_MAX];
    q16_t sl[NV_VM_SLOTS];
    int set[NV_VM_SLOTS] = {0};
    size_t d = 0, pc = 0;
    while (pc < len) {
        uint8_t op = code[pc++];
        uint8_t arg = 0;
        int32_t imm = 0;
        if (op == 0x01 || op == 0x02 || op == 0x20 || op == 0x21) {
            if (pc >= len) return 0;
            arg = code[pc++];
        } else if (op == 0x03) {
            if (len - pc < 4) return 0;
            uint32_t u = 0;
            for (int i = 0; i < 4; i++) u |= (uint32_t)code[pc + (size_t)i] << (8 * i);
            memcpy(&imm, &u, 4);
            pc += 4;
            if (imm == INT32_MIN) return 0;
        }
        switch (op) {
        case 0x01: if (arg >= n_terms || d >= 32) return 0; st[d++] = terms[arg]; break;
        case 0x02: if (arg >= 4 || d >= 32) return 0; st[d++] = consts[arg]; break;
        case 0x03: if (d >= 32) return 0; st[d++] = imm; break;
        case 0x10: case 0x11: case 0x12: {
            if (d < 2) return 0;
            q16_t b = st[--d], a = st[d - 1];
            st[d - 1] = op == 0x10 ? nv_q16_add(a, b) : (op == 0x11 ? nv_q16_sub(a, b) : nv_q16_mul(a, b));
            break;
        }
        case 0x13: if (d < 1) return 0; st[d - 1] = nv_q16_step(st[d - 1]); break;
        case 0x14: if (d < 1) return 0; st[d - 1] = nv_q16_relu(st[d - 1]); break;
        case 0x20: if (arg >= 16 || d < 1) return 0; sl[arg] = st[d - 1]; set[arg] = 1; break;
        case 0x21: if (arg >= 16 || !set[arg] || d >= 32) return 0; st[d++] = sl[arg]; break;
        default: return 0;
        }
    }
    if (d != 1) return 0;
    *out = st[0];
    return 1;
}

static void test_fuzz(void)
{
    static const uint8_t alphabet[] = {0x01, 0x02, 0x03, 0x10, 0x11, 0x12, 0x13, 0x14, 0x20, 0x21};
    long accepted = 0, disagree = 0, wrong = 0;
    uint8_t buf[96];
    q16_t terms[256], consts[4];
    for (int i = 0; i < 256; i++) terms[i] = rnd_q16();
    for (int i = 0; i < 4; i++) consts[i] = rnd_q16();
    for (long iter = 0; iter < 1000000; iter++) {
        size_t len;
        if (iter & 1) {
            /* random bytes, biased toward valid opcodes and small operands */
            len = rnd_below(sizeof buf + 1);
            for (size_t i = 0; i < len; i++) {
                uint32_t r = rnd_below(10);
                buf[i] = r < 6 ? alphabet[rnd_below(sizeof alphabet)]
                               : (r < 9 ? (uint8_t)rnd_below(20) : (uint8_t)rnd());
            }
        } else {
            /* a valid program from a random tree, then 0-3 mutations: byte overwrite, bit
             * flip, deletion, duplication of a byte, truncation */
            n_nodes = 0;
            shared_node = -1;
            int root = gen((int)rnd_below(5), 8);
            code_len = 0;
            compile(root);
            len = code_len < sizeof buf ? code_len : sizeof buf;
            memcpy(buf, code_buf, len);
            for (uint32_t m = rnd_below(4); m > 0 && len > 0; m--) {
                size_t at = rnd_below((uint32_t)len);
                switch (rnd_below(5)) {
                case 0: buf[at] = (uint8_t)rnd(); break;
                case 1: buf[at] ^= (uint8_t)(1u << rnd_below(8)); break;
                case 2: memmove(buf + at, buf + at + 1, len - at - 1); len--; break;
                case 3:
                    if (len < sizeof buf) { memmove(buf + at + 1, buf + at, len - at); len++; }
                    break;
                default: len = at; break;
                }
            }
        }
        uint8_t n_terms = (uint8_t)(iter & 1 ? rnd_below(256) : rnd_below(12));
        /* the verifier reads exactly len bytes: give it a heap copy so ASan sees overreads */
        uint8_t *heap = malloc(len ? len : 1);
        if (len) memcpy(heap, buf, len);
        nv_vm_info_t info;
        nv_vm_err_t e = nv_vm_verify(heap, len, n_terms, &info);
        q16_t want;
        int ok = shadow_run(heap, len, n_terms, terms, consts, &want);
        if ((e == NV_VM_OK) != ok) disagree++;
        if (e == NV_VM_OK) {
            accepted++;
            if (ok && run_all(heap, len, terms, consts) != want) wrong++;
        } else if (info.error_offset > len) {
            wrong++;
        }
        free(heap);
    }
    NV_CHECK_EQ_INT(disagree, 0);
    NV_CHECK_EQ_INT(wrong, 0);
    NV_CHECK(accepted > 100000);
    printf("test_vm: fuzz 1000000 programs, %ld accepted\n", accepted);
}

/* Where the loops differ in shape: the end of the program (the flat loop stops two bytes
 * early and finishes the last one or two instructions in a switch), a last TEE, PUSH_IMM as
 * the last instruction, the deepest stack with an instruction at full depth, and every opcode
 * directly after every other (from three values on the stack, summed at the end). */
static void test_loop_edges(void)
{
    const q16_t terms[2] = {5 * NV_Q16_ONE, -NV_Q16_ONE};
    const q16_t consts[4] = {NV_Q16_HALF, NV_Q16_ONE, -7, 3};
    const uint8_t just_term[] = {0x01, 1};
    NV_CHECK_EQ_INT(run_all(just_term, sizeof just_term, terms, consts), -NV_Q16_ONE);
    const uint8_t just_imm[] = {0x03, 0x01, 0x00, 0x02, 0x00};
    NV_CHECK_EQ_INT(run_all(just_imm, sizeof just_imm, terms, consts), 0x20001);
    const uint8_t last_tee[] = {0x01, 0, 0x20, 15};
    NV_CHECK_EQ_INT(run_all(last_tee, sizeof last_tee, terms, consts), 5 * NV_Q16_ONE);
    const uint8_t last_imm[] = {0x01, 0, 0x13, 0x03, 0x00, 0x00, 0xFF, 0xFF, 0x11};
    NV_CHECK_EQ_INT(run_all(last_imm, sizeof last_imm, terms, consts), 2 * NV_Q16_ONE);
    for (uint8_t last = NV_OP_ADD; last <= NV_OP_RELU; last++) {
        const uint8_t p[] = {0x01, 1, 0x02, 2, last};
        const size_t len = last <= NV_OP_MUL ? sizeof p : sizeof p - 2;
        uint8_t q[5];
        memcpy(q, p, sizeof p);
        if (len < sizeof p) q[2] = last;    /* unary: t1, op */
        nv_vm_info_t info;
        NV_CHECK_EQ_INT(nv_vm_verify(q, len, 2, &info), NV_VM_OK);
        run_all(q, len, terms, consts);
    }
    /* 32 deep, then RELU and STEP at full depth before the sums */
    uint8_t deep[2 * 32 + 2 + 31];
    size_t n = 0;
    for (int i = 0; i < 32; i++) { deep[n++] = NV_OP_PUSH_TERM; deep[n++] = (uint8_t)(i & 1); }
    deep[n++] = NV_OP_RELU;
    deep[n++] = NV_OP_STEP;
    for (int i = 0; i < 31; i++) deep[n++] = (uint8_t)(NV_OP_ADD + i % 3);
    NV_CHECK_EQ_INT(nv_vm_verify(deep, n, 2, NULL), NV_VM_OK);
    run_all(deep, n, terms, consts);
    /* each pair of opcodes: x OP1 ... with a prefix that makes both valid */
    static const uint8_t ops[] = {0x01, 0x02, 0x03, 0x10, 0x11, 0x12, 0x13, 0x14, 0x20, 0x21};
    int pairs = 0;
    for (size_t i = 0; i < sizeof ops; i++)
        for (size_t j = 0; j < sizeof ops; j++) {
            uint8_t p[32];
            size_t m = 0;
            const uint8_t seq[2] = {ops[i], ops[j]};
            p[m++] = 0x01; p[m++] = 0;                 /* three values, and slot 2 written */
            p[m++] = 0x20; p[m++] = 2;
            p[m++] = 0x02; p[m++] = 1;
            p[m++] = 0x01; p[m++] = 1;
            for (int k = 0; k < 2; k++) {
                p[m++] = seq[k];
                if (seq[k] == 0x03) { p[m++] = 0x00; p[m++] = 0x80; p[m++] = 0x01; p[m++] = 0x00; }
                else if (seq[k] == 0x20 || seq[k] == 0x21) p[m++] = 2;
                else if (seq[k] < 0x10) p[m++] = 1;
            }
            /* reduce to one value: as many ADDs as needed */
            for (int d = 0; d < 4 && nv_vm_verify(p, m, 2, NULL) == NV_VM_ERR_RESULT; d++)
                p[m++] = NV_OP_ADD;
            if (nv_vm_verify(p, m, 2, NULL) != NV_VM_OK) continue;
            run_all(p, m, terms, consts);
            pairs++;
        }
    NV_CHECK_EQ_INT(pairs, (int)(sizeof ops * sizeof ops));
}

int main(void)
{
    test_examples();
    test_corpus();
    test_against_trees();
    test_fuzz();
    test_loop_edges();
    /* every loop built here gave nv_vm_run's value on every program above */
    NV_CHECK_EQ_INT(loop_disagreements, 0);
    printf("test_vm: loops checked against nv_vm_run: switch%s%s\n",
           NV_VM_HAVE_THREADED ? ", threaded" : "", NV_VM_HAVE_FLAT ? ", flat" : "");
    return nv_test_summary("test_vm");
}
