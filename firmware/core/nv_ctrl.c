/* nv_ctrl.c - the control tick: feed_i() programs -> one Matsuoka RK4 step -> joint map.
 * The only implementation of the tick, in the firmware and in the simulator alike (README.md); nv_cpg.c holds the network. */
#include "nv_ctrl.h"

#include <string.h>

#include "nv_cpg.h"

q16_t nv_joint_target_rad(const nv_joint_map_t *joint, q16_t signal)
{
    /* s = clamp(gain * signal, -1, 1); target = lo + (hi - lo) (1 + s) / 2 is the same as
     * mid + half * s, but in this form no rounding can leave [lo, hi]: (1 + s) is in [0, 2], so
     * the product is in [0, (hi - lo) * 2^17] and the shift by 17 rounds inside [0, hi - lo]. */
    q16_t s = nv_q16_clamp(nv_q16_mul(joint->gain, signal), -NV_Q16_ONE, NV_Q16_ONE);
    int64_t span = (int64_t)joint->hi_rad - (int64_t)joint->lo_rad;
    int64_t off = (span * ((int64_t)s + NV_Q16_ONE) + ((int64_t)1 << 16)) >> 17;
    int64_t target = (int64_t)joint->lo_rad + off;
    /* a bad map (lo > hi) is refused by nv_ctrl_init; clamp anyway so the promise holds */
    return nv_q16_clamp((q16_t)target, joint->lo_rad, joint->hi_rad);
}

nv_ctrl_err_t nv_ctrl_init(nv_ctrl_t *c, const nv_cpg_params_t *params,
                           const nv_joint_map_t *joints, const q16_t consts[NV_VM_N_CONSTS],
                           const nv_program_t *programs, uint8_t n_terminals)
{
    memset(c, 0, sizeof *c);
    nv_ctrl_err_t err = nv_cpg_init(&c->cpg, params);
    if (err != NV_CTRL_OK) return err;
    const uint8_t n = params->n_neurons;
    const uint8_t n_joints = (uint8_t)(n / 2u);
    if (joints == NULL) err = NV_CTRL_ERR_JOINT;
    for (uint8_t j = 0; err == NV_CTRL_OK && j < n_joints; j++)
        if (joints[j].lo_rad >= joints[j].hi_rad) err = NV_CTRL_ERR_JOINT;
    if (err == NV_CTRL_OK && n_terminals > NV_MAX_TERMINALS) err = NV_CTRL_ERR_TERMINALS;
    for (uint8_t i = 0; err == NV_CTRL_OK && programs != NULL && i < n; i++) {
        if (programs[i].code == NULL) continue;
        if (nv_vm_verify(programs[i].code, programs[i].len, n_terminals, NULL) != NV_VM_OK)
            err = NV_CTRL_ERR_PROGRAM;
    }
    if (err != NV_CTRL_OK) {
        /* leave a controller that ticks to nothing rather than a half-built one */
        memset(c, 0, sizeof *c);
        return err;
    }
    c->n_joints = n_joints;
    c->n_terminals = n_terminals;
    for (uint8_t j = 0; j < n_joints; j++) c->joint[j] = joints[j];
    for (uint8_t k = 0; consts != NULL && k < NV_VM_N_CONSTS; k++) c->consts[k] = consts[k];
    for (uint8_t i = 0; programs != NULL && i < n; i++) c->program[i] = programs[i];
    return NV_CTRL_OK;
}

void nv_ctrl_reset(nv_ctrl_t *c)
{
    nv_cpg_reset(&c->cpg);
    memset(c->feed, 0, sizeof c->feed);
}

/* one CPG step on c->feed, then each joint's target from its extensor/flexor pair */
static void step_and_map(nv_ctrl_t *c, q16_t *targets_rad)
{
    nv_cpg_step(&c->cpg, c->feed);
    if (targets_rad == NULL) return;
    for (uint8_t j = 0; j < c->n_joints; j++)
        targets_rad[j] = nv_joint_target_rad(&c->joint[j], nv_ctrl_unit_output(c, j));
}

void nv_ctrl_tick(nv_ctrl_t *c, const q16_t *terminals, q16_t *targets_rad)
{
    const uint8_t n = c->cpg.n;
    /* feed_i() once per tick, from this tick's terminals, held over the RK4 stages */
    for (uint8_t i = 0; i < n; i++) {
        const nv_program_t *p = &c->program[i];
        c->feed[i] = p->code != NULL ? nv_vm_run(p->code, p->len, terminals, c->consts) : 0;
    }
    step_and_map(c, targets_rad);
}

void nv_ctrl_tick_feed(nv_ctrl_t *c, const q16_t *feed, q16_t *targets_rad)
{
    const uint8_t n = c->cpg.n;
    if (feed != c->feed) memcpy(c->feed, feed, sizeof(q16_t) * n);
    step_and_map(c, targets_rad);
}

q16_t nv_ctrl_unit_output(const nv_ctrl_t *c, uint8_t joint)
{
    if (joint >= c->n_joints) return 0;
    return nv_q16_sub(nv_cpg_output(&c->cpg, (uint8_t)(2u * joint)),
                      nv_cpg_output(&c->cpg, (uint8_t)(2u * joint + 1u)));
}

const char *nv_ctrl_strerror(nv_ctrl_err_t err)
{
    switch (err) {
    case NV_CTRL_OK: return "ok";
    case NV_CTRL_ERR_NEURONS:
        return "neuron count must be even, non-zero and at most NV_MAX_NEURONS (32)";
    case NV_CTRL_ERR_TIME_CONST:
        return "every tau and T must be > 0 and give 0 < h/tau, h/T < 2 (lengthen tau/T or shorten the step)";
    case NV_CTRL_ERR_STEP: return "step_us must be between 1 and NV_MAX_STEP_US (1000000)";
    case NV_CTRL_ERR_WEIGHT: return "weights must be >= 0 and every self-weight w[i][i] must be 0";
    case NV_CTRL_ERR_JOINT: return "every joint needs lo_rad < hi_rad";
    case NV_CTRL_ERR_TERMINALS: return "n_terminals is above NV_MAX_TERMINALS (128)";
    case NV_CTRL_ERR_PROGRAM: return "a feed program fails nv_vm_verify (see nv_vm_strerror)";
    }
    return "unknown controller error";
}
