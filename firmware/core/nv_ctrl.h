/* nv_ctrl.h - one whole controller: the Matsuoka network, its feed_i() programs, the joint map,
 * and the control tick. This is the only implementation of the tick; the simulator runs it
 * through nervo._nvcore and the firmware calls it directly.
 *
 * Neuron order: joint j owns neurons 2j (extensor) and 2j+1 (flexor). Joint j's signal is
 * y[2j] - y[2j+1] (docs/thesis.md section 1).
 *
 * Everything in nv_ctrl_t is plain data (no pointers but the programs'), so a controller can be
 * copied, and a batch of them stored in one array.
 */
#ifndef NV_CTRL_H
#define NV_CTRL_H

#include <stdbool.h>
#include <stdint.h>

#include "nv_fixed.h"
#include "nv_vm.h"

/* Most joints a gait may have: 16 here, on the PC and in the Python extension. A board short of
 * RAM builds with less (-DNV_MAX_JOINTS=12 on the OpenRB-150, docs/boards/openrb150.md): every
 * controller holds a NV_MAX_NEURONS^2 weight matrix, so this sets most of the firmware's RAM,
 * and a larger gait is refused by nv_gait_load with "this firmware takes 1 to N joints". */
#ifndef NV_MAX_JOINTS
#define NV_MAX_JOINTS     16u
#endif
#if NV_MAX_JOINTS < 1 || NV_MAX_JOINTS > 16
#error "NV_MAX_JOINTS must be 1 to 16 (the gait image and the servo map have at most 16 joints)"
#endif
#define NV_MAX_NEURONS    (2u * NV_MAX_JOINTS)
/* sensor terminals, without the 4 constants (those are PUSH_CONST in the VM) */
#define NV_MAX_TERMINALS  128u
/* Longest integration step: a control period above 1 s is not a gait, and the bound keeps the
 * init-time division step_us * 2^40 inside 64 bits. */
#define NV_MAX_STEP_US    1000000u

/* The evolved parameters, in engineering units, as the gait image carries them. */
typedef struct nv_cpg_params {
    uint8_t n_neurons;                          /* 2 * joints, <= NV_MAX_NEURONS */
    uint32_t step_us;                           /* integration step h = control period */
    q16_t tau_s[NV_MAX_NEURONS];                /* tau_i, seconds, > 0 */
    q16_t T_s[NV_MAX_NEURONS];                  /* T_i, seconds, > 0 */
    q16_t w[NV_MAX_NEURONS][NV_MAX_NEURONS];    /* w[i][j] >= 0: inhibition of i by y_j; w[i][i] = 0 */
    q16_t b;                                    /* adaptation gain */
    q16_t u0;                                   /* tonic input */
} nv_cpg_params_t;

/* Joint map (docs/joint_map.md): target = mid + half * clamp(gain * (y_ext - y_flex), -1, 1),
 * with mid = (lo + hi) / 2 and half = (hi - lo) / 2, so the target is always inside [lo, hi]. */
typedef struct nv_joint_map {
    q16_t lo_rad;
    q16_t hi_rad;
    q16_t gain;                                 /* per unit of (y_ext - y_flex) */
} nv_joint_map_t;

typedef struct nv_program {
    const uint8_t *code;                        /* verified bytecode; NULL means feed = 0 */
    uint16_t len;
} nv_program_t;

/* Q2.30: the format of the step coefficients h/tau and h/T. In Q16.16, h/T = 0.001/12 would be
 * 5/65536, 8 % off; in Q2.30 it is 89478/2^30, 1e-5 off. RK4 is unstable for h/tau >= 2.8
 * anyway, so the range [-2, 2) loses nothing. */
typedef int32_t q30_t;

/* The running network: coefficients precomputed at init so the tick does no division. */
typedef struct nv_cpg {
    uint8_t n;
    q30_t h_over_tau[NV_MAX_NEURONS];           /* h / tau_i, Q2.30, in (0, 2) */
    q30_t h_over_T[NV_MAX_NEURONS];             /* h / T_i, Q2.30, in (0, 2) */
    q16_t w[NV_MAX_NEURONS][NV_MAX_NEURONS];
    q16_t b;
    q16_t u0;
    q16_t x[NV_MAX_NEURONS];                    /* membrane state, Q16 */
    q16_t v[NV_MAX_NEURONS];                    /* adaptation state, Q16 */
    /* The state's rest below one Q16 LSB, in units of 2^-30 (|frac| <= 2^13): the full state is
     * x + x_frac / 2^14. At h = 1 ms and T = 12 s, v moves about 5 LSB a step; rounding the
     * state to Q16 every step made the figure-3.5 unit's period 6 % long, carrying the rest
     * brings it to 2e-6 (docs/fixed_point.md, docs/cpg.md). */
    int16_t x_frac[NV_MAX_NEURONS];
    int16_t v_frac[NV_MAX_NEURONS];
    /* For the ARMv6-M step (nv_cpg.c, docs/fixed_point.md): the non-zero links of each neuron,
     * the i with w_ij != 0 of column j in link_i[link_end[j - 1] .. link_end[j]), and the range
     * inside which the step's 32-bit forms give the same bits. */
    uint8_t link_i[NV_MAX_NEURONS * (NV_MAX_NEURONS - 1u)];
    uint16_t link_end[NV_MAX_NEURONS];
    q16_t split_bound;                          /* a power of two: needs |x_j|, |v_j| < it; 0 never */
} nv_cpg_t;

typedef struct nv_ctrl {
    nv_cpg_t cpg;
    uint8_t n_joints;
    uint8_t n_terminals;                        /* sensor terminals the programs may read */
    nv_joint_map_t joint[NV_MAX_JOINTS];
    q16_t consts[NV_VM_N_CONSTS];
    nv_program_t program[NV_MAX_NEURONS];
    q16_t feed[NV_MAX_NEURONS];                 /* last feed_i() values, for telemetry */
} nv_ctrl_t;

typedef enum nv_ctrl_err {
    NV_CTRL_OK = 0,
    NV_CTRL_ERR_NEURONS,      /* n_neurons odd, zero or above NV_MAX_NEURONS */
    NV_CTRL_ERR_TIME_CONST,   /* a tau or T not > 0, h/tau or h/T >= 2 (the Q2.30 range; RK4
                                 stability needs more, docs/cpg.md), or so small that it
                                 rounds to 0 in Q2.30 */
    NV_CTRL_ERR_STEP,         /* step_us zero or above NV_MAX_STEP_US */
    NV_CTRL_ERR_WEIGHT,       /* a negative weight or a non-zero self-weight */
    NV_CTRL_ERR_JOINT,        /* lo >= hi */
    NV_CTRL_ERR_TERMINALS,    /* n_terminals above NV_MAX_TERMINALS */
    NV_CTRL_ERR_PROGRAM,      /* a program fails nv_vm_verify */
} nv_ctrl_err_t;

/* Precompute coefficients, verify every program, reset the state. Programs are referenced, not
 * copied: their bytes must outlive the controller. joints has params->n_neurons / 2 entries,
 * programs has params->n_neurons entries (an entry with code NULL feeds 0; programs NULL: every
 * feed 0); consts NULL means all 0. On an error c is left zeroed (n = 0: a tick does nothing). */
nv_ctrl_err_t nv_ctrl_init(nv_ctrl_t *c, const nv_cpg_params_t *params,
                           const nv_joint_map_t *joints, const q16_t consts[NV_VM_N_CONSTS],
                           const nv_program_t *programs, uint8_t n_terminals);

/* Documented initial state: each unit's extensor x[2j] = 0.1, everything else 0 (a small
 * asymmetry in every unit, whether or not the evolved weights couple it to the others). */
void nv_ctrl_reset(nv_ctrl_t *c);

/* One control tick: feed_i() of every neuron from terminals (n_terminals values), held
 * constant over one RK4 step of h, then the joint map. targets_rad gets n_joints values (NULL:
 * step only). No division, no floating point (nv_cpg.c). */
void nv_ctrl_tick(nv_ctrl_t *c, const q16_t *terminals, q16_t *targets_rad);

/* nv_ctrl_tick with feed_i() already computed (n neuron values, as nv_vm_run gives them): for a
 * host that runs the programs another way (the simulator's register form, docs/vm.md). The same
 * step and joint map, so the same state and targets as nv_ctrl_tick for the same feeds. The
 * firmware does not call it (its linker drops it). */
void nv_ctrl_tick_feed(nv_ctrl_t *c, const q16_t *feed, q16_t *targets_rad);

/* The joint map (docs/joint_map.md), the only one: signal = y_ext - y_flex, Q16;
 * returns lo + (hi - lo) * (1 + clamp(gain * signal, -1, 1)) / 2, rounded, always in [lo, hi]. */
q16_t nv_joint_target_rad(const nv_joint_map_t *joint, q16_t signal);

/* Joint j's oscillator output y[2j] - y[2j+1] from the current state (for telemetry). */
q16_t nv_ctrl_unit_output(const nv_ctrl_t *c, uint8_t joint);

const char *nv_ctrl_strerror(nv_ctrl_err_t err);

#endif /* NV_CTRL_H */
