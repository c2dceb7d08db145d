/* nv_regform.h - a controller's feed programs in register form, for the simulator's episode
 * kernel (docs/vm.md "The simulator's register form").
 *
 * The firmware runs each neuron's verified bytecode on the stack machine of nv_vm.c. In the
 * simulator one tick runs 100s of controllers of different random programs, where the stack
 * machine is bound by the chain of its own bookkeeping: every instruction waits for the
 * previous one's opcode to know where the next starts and where the stack top is. The register
 * form is the same programs with that chain taken out. It is made once per controller from the
 * verified bytecode (nv_regform_build): every value of every program gets its own index in one
 * array (a zero, the terminals, the constants, the literals, then one entry per operation), the
 * pushes, TEE and LOAD disappear into operand indices, and what is left is a list of operations
 * "val[first + i] = op(val[a], val[b])". The operations are then ordered by their depth in the
 * data flow (an operation's depth is one more than its deepest operand's) and, within a depth,
 * by kind: a run of one kind is a tight loop of independent operations (no operation of a run
 * reads another's result), so the core overlaps them, and the only branches left are one per
 * run.
 *
 * Each operation computes its value with nv_fixed.h's functions, in the order the stack machine
 * does, so the feeds are the same bits as nv_vm_run's on every verified program
 * (tests/sim/test_regform.py against every loop of nv_vm.c).
 */
#ifndef NV_REGFORM_H
#define NV_REGFORM_H

#include <stdint.h>

#include "nv_ctrl.h"

/* One operation, val[first_op + i] = addsub: a + b (neg 0) or a - b (neg -1); mul: a * b;
 * unary: Max(b) (neg 0) or H(b) (neg -1), which does not read a. */
typedef struct nv_rf_op {
    uint16_t a, b;
    int32_t neg;
} nv_rf_op_t;

enum { NV_RF_ADDSUB = 0, NV_RF_MUL = 1, NV_RF_UNARY = 2 };

/* A run of operations of one kind: ops [previous end, end). */
typedef struct nv_rf_group {
    uint32_t end;
    uint32_t kind;              /* NV_RF_* */
} nv_rf_group_t;

/* The indices are 16-bit: a controller with more values than this (at most 32 programs of
 * 4,096 bytes could have 131,000) is not put in register form, and runs on nv_vm_run. */
#define NV_RF_MAX_VALS 65535u

typedef struct nv_regform {
    uint32_t n_ops;
    uint32_t n_vals;
    uint32_t n_groups;
    uint32_t first_op;          /* val index of operation 0's result */
    uint8_t n_terminals;        /* copied to val[1 ..] every tick */
    uint8_t n_feeds;
    nv_rf_op_t *op;             /* n_ops, malloc'd */
    nv_rf_group_t *group;       /* n_groups, malloc'd */
    q16_t *val;                 /* n_vals, malloc'd: [0] = 0, terminals, consts, literals, ops */
    uint32_t feed_val[NV_MAX_NEURONS]; /* val index of each neuron's feed (0: no program) */
} nv_regform_t;

/* Build rf from c's verified programs (nv_ctrl_init / nv_gait_load verified them). Returns 0;
 * 1 when the programs have more than NV_RF_MAX_VALS values; -1 when memory runs out (rf is
 * then empty, and nv_regform_free-able). */
int nv_regform_build(nv_regform_t *rf, const nv_ctrl_t *c);

void nv_regform_free(nv_regform_t *rf);

/* feed[i] for every neuron i from this tick's terminals: nv_vm_run's values, bit for bit. */
void nv_regform_feed(nv_regform_t *rf, const q16_t *terminals, q16_t *feed);

#endif /* NV_REGFORM_H */
