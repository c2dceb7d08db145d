/* nv_regform.c - the register form of a controller's feed programs (nv_regform.h). */
#include "nv_regform.h"

#include <stdlib.h>
#include <string.h>

#include "nv_vm.h"

static int32_t read_i32(const uint8_t *p)
{
    const uint32_t u = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
                       ((uint32_t)p[3] << 24);
    return u <= (uint32_t)INT32_MAX ? (int32_t)u : -(int32_t)(~u) - 1;
}

static unsigned operand_bytes(uint8_t op)
{
    return op == NV_OP_PUSH_IMM ? 4u : (op >> 4) == 1u ? 0u : 1u;
}

void nv_regform_free(nv_regform_t *rf)
{
    free(rf->op);
    free(rf->group);
    free(rf->val);
    memset(rf, 0, sizeof *rf);
}

/* The operations in program order, before the ordering by depth and kind. */
typedef struct {
    uint16_t a, b;
    int32_t neg;
    uint32_t kind;
} raw_op_t;

int nv_regform_build(nv_regform_t *rf, const nv_ctrl_t *c)
{
    memset(rf, 0, sizeof *rf);
    const uint8_t n = c->cpg.n, nt = c->n_terminals;
    /* pass 1: how many literals and operations */
    uint32_t n_imm = 0, n_ops = 0;
    for (uint8_t i = 0; i < n; i++) {
        const nv_program_t *p = &c->program[i];
        if (p->code == NULL) continue;
        for (size_t pc = 0; pc < p->len; pc += 1u + operand_bytes(p->code[pc])) {
            const uint8_t op = p->code[pc];
            n_imm += op == NV_OP_PUSH_IMM;
            n_ops += (op >> 4) == 1u;
        }
    }
    const uint32_t first_imm = 1u + nt + NV_VM_N_CONSTS, first_op = first_imm + n_imm;
    if (first_op + n_ops > NV_RF_MAX_VALS) return 1;
    const size_t cap = n_ops > 0 ? n_ops : 1u;
    raw_op_t *raw = malloc(cap * sizeof *raw);
    uint32_t *depth = calloc(first_op + cap, sizeof *depth);  /* by value index */
    uint32_t *pos = malloc(cap * sizeof *pos);
    rf->val = calloc(first_op + cap, sizeof *rf->val);
    rf->op = malloc(cap * sizeof *rf->op);
    rf->group = malloc(cap * sizeof *rf->group);
    if (raw == NULL || depth == NULL || pos == NULL || rf->val == NULL || rf->op == NULL ||
        rf->group == NULL) {
        free(raw);
        free(depth);
        free(pos);
        nv_regform_free(rf);
        return -1;
    }
    rf->n_terminals = nt;
    rf->n_feeds = n;
    rf->first_op = first_op;
    rf->n_vals = first_op + n_ops;
    rf->n_ops = n_ops;
    memcpy(rf->val + 1u + nt, c->consts, sizeof(q16_t) * NV_VM_N_CONSTS);
    /* pass 2: run each program's stack over value indices */
    uint32_t imm = first_imm, k = 0, max_depth = 0;
    for (uint8_t i = 0; i < n; i++) {
        const nv_program_t *p = &c->program[i];
        rf->feed_val[i] = 0;
        if (p->code == NULL) continue;
        uint16_t stack[NV_VM_STACK_MAX], slot[NV_VM_SLOTS];
        unsigned sp = 0;
        for (size_t pc = 0; pc < p->len; pc += 1u + operand_bytes(p->code[pc])) {
            const uint8_t op = p->code[pc], arg = pc + 1u < p->len ? p->code[pc + 1u] : 0u;
            raw_op_t *o = &raw[k];
            switch (op) {
            case NV_OP_PUSH_TERM: stack[sp++] = (uint16_t)(1u + arg); continue;
            case NV_OP_PUSH_CONST: stack[sp++] = (uint16_t)(1u + nt + arg); continue;
            case NV_OP_PUSH_IMM:
                rf->val[imm] = read_i32(p->code + pc + 1u);
                stack[sp++] = (uint16_t)imm++;
                continue;
            case NV_OP_TEE: slot[arg] = stack[sp - 1u]; continue;
            case NV_OP_LOAD: stack[sp++] = slot[arg]; continue;
            case NV_OP_ADD:
            case NV_OP_SUB:
            case NV_OP_MUL:
                o->b = stack[--sp];
                o->a = stack[--sp];
                o->kind = op == NV_OP_MUL ? NV_RF_MUL : NV_RF_ADDSUB;
                o->neg = op == NV_OP_SUB ? -1 : 0;
                break;
            default: /* STEP, RELU: the verifier knows no other opcode */
                o->b = stack[--sp];
                o->a = 0;
                o->kind = NV_RF_UNARY;
                o->neg = op == NV_OP_STEP ? -1 : 0;
                break;
            }
            const uint32_t d = 1u + (depth[o->a] > depth[o->b] ? depth[o->a] : depth[o->b]);
            depth[first_op + k] = d;
            if (d > max_depth) max_depth = d;
            stack[sp++] = (uint16_t)(first_op + k++);
        }
        rf->feed_val[i] = stack[0];
    }
    /* order by (depth, kind), stably: a counting sort; runs of one key are the groups */
    const uint32_t nkeys = 3u * (max_depth + 1u);
    uint32_t *count = calloc(nkeys + 1u, sizeof *count);
    if (count == NULL) {
        free(raw);
        free(depth);
        free(pos);
        nv_regform_free(rf);
        return -1;
    }
    for (k = 0; k < n_ops; k++) count[3u * depth[first_op + k] + raw[k].kind + 1u]++;
    for (uint32_t key = 0; key < nkeys; key++) {
        if (count[key + 1u] > 0) {
            rf->group[rf->n_groups].kind = key % 3u;
            rf->group[rf->n_groups].end = count[key] + count[key + 1u];
            rf->n_groups++;
        }
        count[key + 1u] += count[key];
    }
    for (k = 0; k < n_ops; k++) pos[k] = count[3u * depth[first_op + k] + raw[k].kind]++;
#define NV_RF_MOVED(v) ((v) >= first_op ? (uint16_t)(first_op + pos[(v) - first_op]) : (v))
    for (k = 0; k < n_ops; k++) {
        nv_rf_op_t *o = &rf->op[pos[k]];
        o->a = NV_RF_MOVED(raw[k].a);
        o->b = NV_RF_MOVED(raw[k].b);
        o->neg = raw[k].neg;
    }
    for (uint8_t i = 0; i < n; i++) rf->feed_val[i] = NV_RF_MOVED(rf->feed_val[i]);
#undef NV_RF_MOVED
    free(count);
    free(raw);
    free(depth);
    free(pos);
    return 0;
}

void nv_regform_feed(nv_regform_t *rf, const q16_t *terminals, q16_t *feed)
{
    q16_t *const v = rf->val;
    memcpy(v + 1, terminals, sizeof(q16_t) * rf->n_terminals);
    q16_t *const out = v + rf->first_op;
    const nv_rf_op_t *const op = rf->op;
    uint32_t i = 0;
    /* nv_fixed.h's nv_q16_add / nv_q16_sub, nv_q16_mul, nv_q16_relu / nv_q16_step */
    for (uint32_t g = 0; g < rf->n_groups; g++) {
        const uint32_t end = rf->group[g].end;
        switch (rf->group[g].kind) {
        case NV_RF_ADDSUB:
            for (; i < end; i++) {
                const int64_t a = v[op[i].a], b = v[op[i].b], neg = op[i].neg;
                out[i] = nv_q16_sat64(a + ((b ^ neg) - neg));
            }
            break;
        case NV_RF_MUL:
            for (; i < end; i++) out[i] = nv_q16_mul(v[op[i].a], v[op[i].b]);
            break;
        default:
            for (; i < end; i++) {
                const q16_t b = v[op[i].b];
                const int32_t nonneg = ~(b >> 31);   /* -1 if b >= 0 */
                const int32_t h = nonneg & NV_Q16_ONE, max = nonneg & b;
                out[i] = max ^ ((h ^ max) & op[i].neg);
            }
            break;
        }
    }
    for (uint8_t i = 0; i < rf->n_feeds; i++) feed[i] = v[rf->feed_val[i]];
}
