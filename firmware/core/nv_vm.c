/* nv_vm.c - the feed_i() stack machine and its verifier (nv_vm.h, docs/thesis.md section 2).
 *
 * The verifier walks the program once, with the same decoding as the interpreter, and tracks
 * the stack depth and the set of written slots. Programs have no branches, so that walk is an
 * exact proof: every instruction the interpreter will execute has been checked. The interpreter
 * can then run with no bounds checks at all (it is in the control tick, once per neuron).
 */
#include "nv_vm.h"

/* Operand bytes after each opcode; -1 for an unknown opcode. */
static int operand_bytes(uint8_t op)
{
    switch (op) {
    case NV_OP_PUSH_TERM:
    case NV_OP_PUSH_CONST:
    case NV_OP_TEE:
    case NV_OP_LOAD:
        return 1;
    case NV_OP_PUSH_IMM:
        return 4;
    case NV_OP_ADD:
    case NV_OP_SUB:
    case NV_OP_MUL:
    case NV_OP_STEP:
    case NV_OP_RELU:
        return 0;
    default:
        return -1;
    }
}

/* Little-endian i32 operand, without relying on host byte order or on the
 * implementation-defined conversion of a uint32_t above INT32_MAX. */
static inline int32_t read_i32(const uint8_t *p)
{
    uint32_t u = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
                 ((uint32_t)p[3] << 24);
    return u <= (uint32_t)INT32_MAX ? (int32_t)u : -(int32_t)(~u) - 1;
}

static nv_vm_err_t fail(nv_vm_info_t *info, nv_vm_err_t err, size_t offset)
{
    if (info != NULL) info->error_offset = (uint16_t)offset;
    return err;
}

nv_vm_err_t nv_vm_verify(const uint8_t *code, size_t len, uint8_t n_terminals, nv_vm_info_t *info)
{
    if (info != NULL) {
        info->n_ops = 0;
        info->max_depth = 0;
        info->error_offset = 0;
    }
    if (len == 0 || code == NULL) return fail(info, NV_VM_ERR_EMPTY, 0);
    /* the offset of the first byte past the limit: where the program stops being acceptable */
    if (len > NV_VM_MAX_BYTES) return fail(info, NV_VM_ERR_TOO_LONG, NV_VM_MAX_BYTES);

    unsigned depth = 0, max_depth = 0, n_ops = 0;
    uint32_t written = 0; /* bit s set once a TEE wrote slot s */
    size_t pc = 0;
    while (pc < len) {
        const size_t at = pc;
        const uint8_t op = code[pc];
        const int nb = operand_bytes(op);
        if (nb < 0) return fail(info, NV_VM_ERR_BAD_OPCODE, at);
        if ((size_t)nb > len - pc - 1) return fail(info, NV_VM_ERR_TRUNCATED, at);
        const uint8_t arg = nb > 0 ? code[pc + 1] : 0;
        unsigned pops = 0, pushes = 0;
        switch (op) {
        case NV_OP_PUSH_TERM:
            if (arg >= n_terminals) return fail(info, NV_VM_ERR_TERM_RANGE, at);
            pushes = 1;
            break;
        case NV_OP_PUSH_CONST:
            if (arg >= NV_VM_N_CONSTS) return fail(info, NV_VM_ERR_CONST_RANGE, at);
            pushes = 1;
            break;
        case NV_OP_PUSH_IMM:
            /* nv_fixed.h never produces INT32_MIN; a literal must not smuggle it in */
            if (read_i32(code + pc + 1) < NV_Q16_MIN) return fail(info, NV_VM_ERR_IMM_RANGE, at);
            pushes = 1;
            break;
        case NV_OP_ADD:
        case NV_OP_SUB:
        case NV_OP_MUL:
            pops = 2;
            pushes = 1;
            break;
        case NV_OP_STEP:
        case NV_OP_RELU:
            pops = 1;
            pushes = 1;
            break;
        case NV_OP_TEE:
            if (arg >= NV_VM_SLOTS) return fail(info, NV_VM_ERR_SLOT_RANGE, at);
            pops = 1; /* needs a value; puts it back */
            pushes = 1;
            break;
        case NV_OP_LOAD:
            if (arg >= NV_VM_SLOTS) return fail(info, NV_VM_ERR_SLOT_RANGE, at);
            if (!(written & (1u << arg))) return fail(info, NV_VM_ERR_SLOT_UNSET, at);
            pushes = 1;
            break;
        default:
            return fail(info, NV_VM_ERR_BAD_OPCODE, at); /* unreachable: operand_bytes knows */
        }
        if (depth < pops) return fail(info, NV_VM_ERR_UNDERFLOW, at);
        depth = depth - pops + pushes;
        if (depth > NV_VM_STACK_MAX) return fail(info, NV_VM_ERR_OVERFLOW, at);
        if (op == NV_OP_TEE) written |= 1u << arg;
        if (depth > max_depth) max_depth = depth;
        n_ops++;
        pc += 1u + (size_t)nb;
    }
    if (info != NULL) {
        info->n_ops = (uint16_t)n_ops;
        info->max_depth = (uint8_t)max_depth;
    }
    if (depth != 1) return fail(info, NV_VM_ERR_RESULT, len);
    return NV_VM_OK;
}

/* ---- the interpreter ------------------------------------------------------------------
 * Three loops compute the same function of a verified program (nv_vm.h, "Interpreter loops";
 * docs/vm.md). All keep the top of the stack in a local (a register) and the values below it
 * in `stack`; none checks a bound, because the verifier proved them: depth <= NV_VM_STACK_MAX
 * after every instruction, at least one value before TEE/STEP/RELU and two before
 * ADD/SUB/MUL, operand indices in range, every slot written before it is loaded.
 *
 * With the top in a local, stack[] holds depth values counting one dead one: the first push
 * stores the (meaningless) initial top below it. That is why the stack never needs more than
 * NV_VM_STACK_MAX entries in run_switch and run_threaded. */

/* The portable loop: C11, one switch per instruction. */
static q16_t run_switch(const uint8_t *code, size_t len, const q16_t *terminals,
                        const q16_t *consts)
{
    q16_t stack[NV_VM_STACK_MAX];
    q16_t slot[NV_VM_SLOTS];
    q16_t *sp = stack; /* one past the value below the top */
    q16_t tos = 0;
    const uint8_t *pc = code;
    const uint8_t *const end = code + len;
    while (pc < end) {
        switch (*pc++) {
        case NV_OP_PUSH_TERM: *sp++ = tos; tos = terminals[*pc++]; break;
        case NV_OP_PUSH_CONST: *sp++ = tos; tos = consts[*pc++]; break;
        case NV_OP_PUSH_IMM: *sp++ = tos; tos = read_i32(pc); pc += 4; break;
        case NV_OP_ADD: tos = nv_q16_add(*--sp, tos); break;
        case NV_OP_SUB: tos = nv_q16_sub(*--sp, tos); break;
        case NV_OP_MUL: tos = nv_q16_mul(*--sp, tos); break;
        case NV_OP_STEP: tos = nv_q16_step(tos); break;
        case NV_OP_RELU: tos = nv_q16_relu(tos); break;
        case NV_OP_TEE: slot[*pc++] = tos; break;
        case NV_OP_LOAD: *sp++ = tos; tos = slot[*pc++]; break;
        default: return 0; /* unreachable for a verified program; stop rather than read garbage */
        }
    }
    return tos;
}

#if NV_VM_HAVE_THREADED
/* Computed goto (a GNU C extension): every handler ends in its own indirect jump, so the
 * branch predictor sees which instruction follows which. About twice the switch's speed on a
 * program it has learned; no gain on a stream of different programs (docs/vm.md). The table
 * ends at LOAD (0x21), the highest opcode: the verifier proved every opcode known, so the
 * opcode indexes the table unchecked, as operands index terminals and slots (a range check
 * per instruction was 2 of the ~9 instructions of a Cortex-M0+ dispatch). */
static q16_t run_threaded(const uint8_t *code, size_t len, const q16_t *terminals,
                          const q16_t *consts)
{
    static const void *const handler[NV_OP_LOAD + 1] = {
        &&bad, &&push_term, &&push_const, &&push_imm, &&bad, &&bad, &&bad, &&bad,
        &&bad, &&bad, &&bad, &&bad, &&bad, &&bad, &&bad, &&bad,
        &&add, &&sub, &&mul, &&step, &&relu, &&bad, &&bad, &&bad,
        &&bad, &&bad, &&bad, &&bad, &&bad, &&bad, &&bad, &&bad,
        &&tee, &&load,
    };
    q16_t stack[NV_VM_STACK_MAX];
    q16_t slot[NV_VM_SLOTS];
    q16_t *sp = stack;
    q16_t tos = 0;
    const uint8_t *pc = code;
    const uint8_t *const end = code + len;
#define NV_VM_NEXT()                                  \
    do {                                              \
        if (pc >= end) return tos;                    \
        const void *const to_ = handler[*pc];         \
        pc++;                                         \
        goto *to_;                                    \
    } while (0)
    NV_VM_NEXT();
push_term: *sp++ = tos; tos = terminals[*pc++]; NV_VM_NEXT();
push_const: *sp++ = tos; tos = consts[*pc++]; NV_VM_NEXT();
push_imm: *sp++ = tos; tos = read_i32(pc); pc += 4; NV_VM_NEXT();
add: tos = nv_q16_add(*--sp, tos); NV_VM_NEXT();
sub: tos = nv_q16_sub(*--sp, tos); NV_VM_NEXT();
mul: tos = nv_q16_mul(*--sp, tos); NV_VM_NEXT();
step: tos = nv_q16_step(tos); NV_VM_NEXT();
relu: tos = nv_q16_relu(tos); NV_VM_NEXT();
tee: slot[*pc++] = tos; NV_VM_NEXT();
load: *sp++ = tos; tos = slot[*pc++]; NV_VM_NEXT();
bad: return 0;
#undef NV_VM_NEXT
}
#endif /* NV_VM_HAVE_THREADED */

#if NV_VM_HAVE_FLAT
/* The branchless loop, for out-of-order cores running many different programs (the
 * simulator's population). There a switch mispredicts about every other instruction: random
 * GP trees give the predictor no pattern, and 100 controllers x 10 programs are far more than
 * it can learn. Here every instruction computes every candidate result (the pushed value, a+b
 * or a-b, a*b, H or Max of the top) into r[], and the opcode only picks one by index. The
 * pick goes through memory on purpose: the load of r[sel] depends only on the store it reads,
 * so an instruction waits for its real operands, not for every candidate, and independent
 * subtrees still overlap. What is left to branch on is rare and predictable: PUSH_IMM, TEE,
 * saturation. */
enum { FLAT_SRC_ZERO, FLAT_SRC_TERM, FLAT_SRC_CONST, FLAT_SRC_SLOT };
enum { FLAT_R_PUSH, FLAT_R_ADD, FLAT_R_MUL, FLAT_R_UN };
typedef struct {
    uint8_t src;        /* FLAT_SRC_*: where a push reads from */
    uint8_t sel;        /* FLAT_R_*: which candidate becomes the top */
    int8_t dsp;         /* stack depth change */
    int32_t neg;        /* -1: SUB (negate b before the add), STEP (not RELU); else 0 */
} flat_op_t;
/* indexed by opcode & 0x3F; opcodes not listed are all-zero entries (push 0, no move),
 * reached only by a program the verifier refused */
static const flat_op_t flat_op[0x40] = {
    [NV_OP_PUSH_TERM] = {FLAT_SRC_TERM, FLAT_R_PUSH, 1, 0},
    [NV_OP_PUSH_CONST] = {FLAT_SRC_CONST, FLAT_R_PUSH, 1, 0},
    [NV_OP_ADD] = {FLAT_SRC_ZERO, FLAT_R_ADD, -1, 0},
    [NV_OP_SUB] = {FLAT_SRC_ZERO, FLAT_R_ADD, -1, -1},
    [NV_OP_MUL] = {FLAT_SRC_ZERO, FLAT_R_MUL, -1, 0},
    [NV_OP_STEP] = {FLAT_SRC_ZERO, FLAT_R_UN, 0, -1},
    [NV_OP_RELU] = {FLAT_SRC_ZERO, FLAT_R_UN, 0, 0},
    [NV_OP_LOAD] = {FLAT_SRC_SLOT, FLAT_R_PUSH, 1, 0},
};
/* what a non-push instruction "pushes": indexed by the byte after its opcode, any u8 */
static const q16_t flat_zeros[256];

static q16_t run_flat(const uint8_t *code, size_t len, const q16_t *terminals,
                      const q16_t *consts)
{
    /* stack[0] is read as the value below the top before the first push (and discarded);
     * every instruction stores the top at *sp, one entry above a full stack at most */
    q16_t stack[NV_VM_STACK_MAX + 2];
    q16_t slot[NV_VM_SLOTS];
    const q16_t *const src[4] = {flat_zeros, terminals, consts, slot};
    q16_t *sp = stack + 1;
    q16_t tos = 0;
    stack[0] = 0;
    const uint8_t *pc = code;
    const uint8_t *const end = code + len;
    /* The two bytes after each opcode are read with it: the next opcode is one of them (after
     * a one-byte or a two-byte instruction), so finding it is a select, not a load that waits
     * for the new pc. The loop therefore runs while two bytes follow the opcode; the last one
     * or two instructions (at most two bytes) go through the switch below. */
    unsigned op = len > 0 ? code[0] : 0;
    while (end - pc > 2) {
        const unsigned b1 = pc[1], b2 = pc[2];
        if (op == NV_OP_PUSH_IMM) {
            *sp++ = tos;
            tos = read_i32(pc + 1);
            pc += 5;
            op = pc < end ? *pc : 0;
            continue;
        }
        if (op == NV_OP_TEE) {
            slot[b1] = tos;
            pc += 2;
            op = b2;
            continue;
        }
        const flat_op_t *d = &flat_op[op & 0x3Fu];
        const int64_t a = sp[-1], b = tos;
        q16_t r[4];
        r[FLAT_R_PUSH] = src[d->src][b1];
        r[FLAT_R_ADD] = nv_q16_sat64(a + ((b ^ d->neg) - d->neg));   /* a + b or a - b */
        r[FLAT_R_MUL] = nv_q16_sat64((a * b + (int64_t)NV_Q16_HALF) >> 16); /* nv_q16_mul */
        const int32_t nonneg = ~(int32_t)(b >> 63);                  /* -1 if b >= 0 */
        const int32_t h = nonneg & NV_Q16_ONE, max = nonneg & (int32_t)b;
        r[FLAT_R_UN] = max ^ ((h ^ max) & d->neg);                    /* STEP: H, RELU: Max */
        *sp = tos;
        tos = r[d->sel];
        sp += d->dsp;
        /* 0x1X: no operand; 0x0X and 0x2X: a u8 (PUSH_IMM and TEE are handled above) */
        const unsigned one_byte = (op >> 4) & 1u;
        pc += 2u - one_byte;
        op = b2 ^ ((b1 ^ b2) & (0u - one_byte));
    }
    while (pc < end) {
        switch (*pc++) {
        case NV_OP_PUSH_TERM: *sp++ = tos; tos = terminals[*pc++]; break;
        case NV_OP_PUSH_CONST: *sp++ = tos; tos = consts[*pc++]; break;
        case NV_OP_ADD: sp--; tos = nv_q16_add(*sp, tos); break;
        case NV_OP_SUB: sp--; tos = nv_q16_sub(*sp, tos); break;
        case NV_OP_MUL: sp--; tos = nv_q16_mul(*sp, tos); break;
        case NV_OP_STEP: tos = nv_q16_step(tos); break;
        case NV_OP_RELU: tos = nv_q16_relu(tos); break;
        case NV_OP_TEE: slot[*pc++] = tos; break;
        case NV_OP_LOAD: *sp++ = tos; tos = slot[*pc++]; break;
        default: return 0; /* PUSH_IMM needs 5 bytes: never here in a verified program */
        }
    }
    return tos;
}
#endif /* NV_VM_HAVE_FLAT */

q16_t nv_vm_run(const uint8_t *code, size_t len, const q16_t *terminals, const q16_t *consts)
{
#if NV_VM_LOOP == NV_VM_LOOP_FLAT
    return run_flat(code, len, terminals, consts);
#elif NV_VM_LOOP == NV_VM_LOOP_THREADED
    return run_threaded(code, len, terminals, consts);
#else
    return run_switch(code, len, terminals, consts);
#endif
}

q16_t nv_vm_run_switch(const uint8_t *code, size_t len, const q16_t *terminals,
                       const q16_t *consts)
{
    return run_switch(code, len, terminals, consts);
}

#if NV_VM_HAVE_THREADED
q16_t nv_vm_run_threaded(const uint8_t *code, size_t len, const q16_t *terminals,
                         const q16_t *consts)
{
    return run_threaded(code, len, terminals, consts);
}
#endif

#if NV_VM_HAVE_FLAT
q16_t nv_vm_run_flat(const uint8_t *code, size_t len, const q16_t *terminals,
                     const q16_t *consts)
{
    return run_flat(code, len, terminals, consts);
}
#endif

const char *nv_vm_strerror(nv_vm_err_t err)
{
    switch (err) {
    case NV_VM_OK: return "ok";
    case NV_VM_ERR_EMPTY: return "empty program (a program must leave one value)";
    case NV_VM_ERR_TOO_LONG: return "program longer than 4096 bytes (NV_VM_MAX_BYTES)";
    case NV_VM_ERR_BAD_OPCODE: return "unknown opcode";
    case NV_VM_ERR_TRUNCATED: return "operand runs past the end of the program";
    case NV_VM_ERR_TERM_RANGE: return "PUSH_TERM index not below the body's terminal count";
    case NV_VM_ERR_CONST_RANGE: return "PUSH_CONST index not below 4 (NV_VM_N_CONSTS)";
    case NV_VM_ERR_SLOT_RANGE: return "TEE/LOAD slot not below 16 (NV_VM_SLOTS)";
    case NV_VM_ERR_SLOT_UNSET: return "LOAD of a slot no earlier TEE wrote";
    case NV_VM_ERR_UNDERFLOW: return "stack underflow: an operation pops more values than the stack holds";
    case NV_VM_ERR_OVERFLOW: return "stack overflow: depth above 32 (NV_VM_STACK_MAX)";
    case NV_VM_ERR_RESULT: return "program does not leave exactly one value on the stack";
    case NV_VM_ERR_IMM_RANGE: return "PUSH_IMM literal is INT32_MIN, outside the Q16.16 range";
    }
    return "unknown VM error code";
}
