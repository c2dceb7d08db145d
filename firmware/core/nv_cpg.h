/* nv_cpg.h - the Matsuoka network alone: coefficients, state, one RK4 step (docs/cpg.md).
 *
 * nv_ctrl.c builds the controller on these; tests and tools may use them directly. The types
 * (nv_cpg_params_t, nv_cpg_t, q30_t) live in nv_ctrl.h so that nv_ctrl_t stays one plain struct.
 */
#ifndef NV_CPG_H
#define NV_CPG_H

#include "nv_ctrl.h"

/* Check params and precompute h/tau_i and h/T_i in Q2.30 (the only divisions, 64-bit integer).
 * Returns NV_CTRL_ERR_NEURONS, _STEP, _TIME_CONST or _WEIGHT on bad parameters, leaving cpg
 * with n = 0 (a step then does nothing). On success the state is reset (nv_cpg_reset). */
nv_ctrl_err_t nv_cpg_init(nv_cpg_t *cpg, const nv_cpg_params_t *params);

/* The documented initial state: every extensor x[2j] = 0.1, every other x and v 0 (a small
 * asymmetry in each unit, so a symmetric unit leaves its unstable rest point). */
void nv_cpg_reset(nv_cpg_t *cpg);

/* One classical RK4 step of h = step_us with feed_q16[i] held constant over the four stages.
 * feed_q16 has cpg->n entries, or is NULL for feed = 0. No division, no floating point. */
void nv_cpg_step(nv_cpg_t *cpg, const q16_t *feed_q16);

/* nv_cpg_step in one form on any target, for tests: the portable reference (what nv_cpg_step is
 * except on ARMv6-M) and the fused 32-bit step (what it is on ARMv6-M), which hands over to the
 * reference outside its ranges; it returns 1 when the fused step ran, 0 when it handed over.
 * Both give the same bits. */
void nv_cpg_step_reference(nv_cpg_t *cpg, const q16_t *feed_q16);
int nv_cpg_step_split(nv_cpg_t *cpg, const q16_t *feed_q16);

/* y_i = max(0, x_i), the firing rate of neuron i. */
static inline q16_t nv_cpg_output(const nv_cpg_t *cpg, uint8_t i) { return nv_q16_relu(cpg->x[i]); }

#endif /* NV_CPG_H */
