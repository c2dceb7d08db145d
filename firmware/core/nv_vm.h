/* nv_vm.h - the feed_i() stack machine (docs/thesis.md section 2) and its verifier.
 *
 * A program is a byte string, executed left to right, that leaves exactly one q16_t on the
 * stack: the value of feed_i(). All arithmetic is nv_fixed.h's, saturating.
 *
 * Encoding (little-endian operands):
 *   0x01 PUSH_TERM  u8 idx     push terminals[idx]           (idx < n_terminals)
 *   0x02 PUSH_CONST u8 k       push the gait's constant k    (k < NV_VM_N_CONSTS)
 *   0x03 PUSH_IMM   i32 value  push a literal q16_t          (folded constants)
 *   0x10 ADD                   b = pop, a = pop, push a + b
 *   0x11 SUB                   push a - b
 *   0x12 MUL                   push a * b
 *   0x13 STEP                  H(x):   x = pop, push (x >= 0 ? 1 : 0)
 *   0x14 RELU                  Max(x): x = pop, push (x >= 0 ? x : 0)
 *   0x20 TEE   u8 slot         copy the top of stack into slot (no pop)   (slot < NV_VM_SLOTS)
 *   0x21 LOAD  u8 slot         push slot; the verifier requires a TEE to that slot earlier
 *
 * The function-gene order of the thesis, "+,-,*,H,Max", is 0x10 + gene.
 * TEE/LOAD let the GP compiler compute a repeated subtree once.
 *
 * The verifier (nv_vm_verify) must accept a program before nv_vm_run may be called on it.
 * It checks: length within NV_VM_MAX_BYTES, every opcode known, every operand complete and in
 * range, no stack underflow, stack depth never above NV_VM_STACK_MAX, slots loaded only after
 * being written, and exactly one value left at the end. It also refuses a PUSH_IMM of INT32_MIN,
 * the one int32 outside [NV_Q16_MIN, NV_Q16_MAX], so a program only ever sees values that
 * nv_fixed.h could have produced. nv_vm_run then does no checks.
 *
 * Error offsets (nv_vm_info_t.error_offset): the offset of the opcode byte of the instruction
 * at fault; 0 for EMPTY; NV_VM_MAX_BYTES for TOO_LONG; len for RESULT.
 */
#ifndef NV_VM_H
#define NV_VM_H

#include <stddef.h>
#include <stdint.h>

#include "nv_fixed.h"

#define NV_VM_N_CONSTS   4u
#define NV_VM_SLOTS      16u
#define NV_VM_STACK_MAX  32u
#define NV_VM_MAX_BYTES  4096u

enum nv_vm_op {
    NV_OP_PUSH_TERM  = 0x01,
    NV_OP_PUSH_CONST = 0x02,
    NV_OP_PUSH_IMM   = 0x03,
    NV_OP_ADD        = 0x10,
    NV_OP_SUB        = 0x11,
    NV_OP_MUL        = 0x12,
    NV_OP_STEP       = 0x13,
    NV_OP_RELU       = 0x14,
    NV_OP_TEE        = 0x20,
    NV_OP_LOAD       = 0x21,
};

typedef enum nv_vm_err {
    NV_VM_OK = 0,
    NV_VM_ERR_EMPTY,          /* zero-length program */
    NV_VM_ERR_TOO_LONG,       /* more than NV_VM_MAX_BYTES */
    NV_VM_ERR_BAD_OPCODE,     /* unknown opcode byte */
    NV_VM_ERR_TRUNCATED,      /* operand runs past the end */
    NV_VM_ERR_TERM_RANGE,     /* PUSH_TERM index >= n_terminals */
    NV_VM_ERR_CONST_RANGE,    /* PUSH_CONST index >= NV_VM_N_CONSTS */
    NV_VM_ERR_SLOT_RANGE,     /* TEE/LOAD slot >= NV_VM_SLOTS */
    NV_VM_ERR_SLOT_UNSET,     /* LOAD of a slot no TEE wrote before */
    NV_VM_ERR_UNDERFLOW,      /* an op pops more than the stack holds */
    NV_VM_ERR_OVERFLOW,       /* depth above NV_VM_STACK_MAX */
    NV_VM_ERR_RESULT,         /* stack depth at the end is not exactly 1 */
    NV_VM_ERR_IMM_RANGE,      /* PUSH_IMM literal INT32_MIN: nv_fixed.h never produces it */
} nv_vm_err_t;

typedef struct nv_vm_info {
    uint16_t n_ops;           /* instructions executed per run (fixed: no branches) */
    uint8_t max_depth;        /* deepest stack reached */
    uint16_t error_offset;    /* byte offset of the first error, when verification fails */
} nv_vm_info_t;

/* Check a program against the rules above. info may be NULL. */
nv_vm_err_t nv_vm_verify(const uint8_t *code, size_t len, uint8_t n_terminals, nv_vm_info_t *info);

/* Run a verified program. Undefined on a program nv_vm_verify did not accept. */
q16_t nv_vm_run(const uint8_t *code, size_t len, const q16_t *terminals, const q16_t *consts);

/* Interpreter loops. nv_vm_run is one of these, chosen at compile time by NV_VM_LOOP (pass
 * -DNV_VM_LOOP=... to override); each gives the same result, bit for bit, on every verified
 * program (firmware/tests/test_vm.c checks every loop that is built). docs/vm.md has timings.
 *   NV_VM_LOOP_SWITCH    portable C11, a switch per instruction; always built.
 *   NV_VM_LOOP_THREADED  computed goto (GNU C: gcc, clang, arm-none-eabi-gcc): fastest where
 *                        the branch predictor can learn the programs (one robot's gait), and
 *                        on microcontrollers. Default under __GNUC__ except on x86-64.
 *   NV_VM_LOOP_FLAT      portable C11, branchless dispatch: fastest on out-of-order cores
 *                        running many different programs (the simulator's population: random
 *                        trees defeat the branch predictor). Default on x86-64. Slower on a
 *                        microcontroller (it computes every operation's result each step). */
#define NV_VM_LOOP_SWITCH   1
#define NV_VM_LOOP_THREADED 2
#define NV_VM_LOOP_FLAT     3
#ifndef NV_VM_LOOP
#if defined(__x86_64__) || defined(_M_X64)
#define NV_VM_LOOP NV_VM_LOOP_FLAT
#elif defined(__GNUC__)
#define NV_VM_LOOP NV_VM_LOOP_THREADED
#else
#define NV_VM_LOOP NV_VM_LOOP_SWITCH
#endif
#endif
/* the threaded loop needs GNU C; the flat one is built where it is the default (x86-64: the
 * host tests cover it) or when asked for, so firmware objects do not carry it */
#if defined(__GNUC__)
#define NV_VM_HAVE_THREADED 1
#else
#define NV_VM_HAVE_THREADED 0
#endif
#if NV_VM_LOOP == NV_VM_LOOP_FLAT
#define NV_VM_HAVE_FLAT 1
#else
#define NV_VM_HAVE_FLAT 0
#endif
#if NV_VM_LOOP == NV_VM_LOOP_THREADED && !NV_VM_HAVE_THREADED
#error "NV_VM_LOOP_THREADED needs GNU C (computed goto); use NV_VM_LOOP_SWITCH"
#endif

q16_t nv_vm_run_switch(const uint8_t *code, size_t len, const q16_t *terminals,
                       const q16_t *consts);
#if NV_VM_HAVE_THREADED
q16_t nv_vm_run_threaded(const uint8_t *code, size_t len, const q16_t *terminals,
                         const q16_t *consts);
#endif
#if NV_VM_HAVE_FLAT
q16_t nv_vm_run_flat(const uint8_t *code, size_t len, const q16_t *terminals,
                     const q16_t *consts);
#endif

/* A short English text for an error code; never NULL. */
const char *nv_vm_strerror(nv_vm_err_t err);

#endif /* NV_VM_H */
