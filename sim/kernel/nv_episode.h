/* nv_episode.h - whole evaluation episodes in C: sensors -> terminals -> nv_ctrl_tick ->
 * actuators -> physics -> falls, divergence and fitness accumulators, for every simulation of
 * an mjBatch, without returning to Python (sim/evaluator/episode_kernel.py drives it; docs/simulation.md).
 *
 * It is the C form of the two Python reference loops, step for step and operation for
 * operation, so that both give the same numbers bit for bit (tests/sim/test_episode_kernel.py):
 *   NV_EP_THESIS  sim/evaluator/batch_eval.py PopulationEvaluator.run_images: a tick on every physics
 *                 step, the thesis terminals from MuJoCo sensors (sim/world/terminals.py), the joint
 *                 targets straight into the position actuators;
 *   NV_EP_SERVO   sim/evaluator/servo_eval.py ServoPopulationEvaluator.run_images: a tick every nstep
 *                 physics steps, servo registers with noise and quantisation
 *                 (sim/world/onboard_terminals.py), the bus latency, the firmware's conversions
 *                 (firmware/app/nv_servo_map.c, compiled in), soft start, clamps and goal rate
 *                 limit, the backlash play operator.
 * Stops (sim/evaluator/episode.py): a fall ends a simulation at the state where it is seen; a diverged
 * one (MuJoCo raised, or its bad qpos/qvel/qacc warning count rose) at its last good state.
 *
 * Everything here is per simulation: one simulation's results depend on its own gait, trial
 * and model only, whatever thread runs it and whichever simulations share the batch.
 */
#ifndef NV_EPISODE_H
#define NV_EPISODE_H

#include <stdint.h>

#include <mujoco/mujoco.h>

#include "nv_ctrl.h"
#include "nv_regform.h"
#include "nv_servo_map.h"

enum { NV_EP_THESIS = 0, NV_EP_SERVO = 1 };
/* thesis terminal kinds (sim/world/terminals.py ThesisTerminals.values) */
enum { NV_TERM_COPY = 0, NV_TERM_CONTACT = 1, NV_TERM_ANGLE = 2 };
#define NV_EP_RING 4            /* BusDelay depth: latency 0..3 ticks */
#define NV_EP_MAX_REGS (3 * NV_MAX_JOINTS + 4)
#define NV_EP_MAX_TOUCH 64

/* Read-only description of one run: the same for every simulation but the per-sim arrays. */
typedef struct nv_ep_cfg {
    int mode;                   /* NV_EP_THESIS or NV_EP_SERVO */
    int nj;                     /* joints = actuators, in oscillator order */
    int nt;                     /* sensor terminals the gaits read */
    int nstep;                  /* physics steps per control tick */
    int nticks;                 /* control ticks of a whole episode */
    int stop_on_fall;           /* thesis option (servo: always 1) */
    int energy;                 /* accumulate the energy term */
    int cog_x;                  /* sensordata index of the COG's x */
    int ntouch;
    int touch[NV_EP_MAX_TOUCH]; /* fall rule: contact sensors of the fall bodies */
    int tilt;                   /* sensordata index of the tilt body's quaternion, -1: none */
    double tilt_cos_max;
    /* thesis */
    int term_kind[NV_MAX_TERMINALS], term_a[NV_MAX_TERMINALS], term_b[NV_MAX_TERMINALS];
    int jq_adr[NV_MAX_JOINTS];  /* qpos index of joint j */
    double jlo[NV_MAX_JOINTS], jhi[NV_MAX_JOINTS];
    const double *offsets;      /* (nsim, nj) start-pose offsets, NULL: none */
    int jd_adr[NV_MAX_JOINTS];  /* qvel index of joint j */
    const double *start_qvel;   /* (nsim, nj) start joint velocities, NULL: at rest */
    /* servo */
    int q_adr[NV_MAX_JOINTS], qd_adr[NV_MAX_JOINTS], f_adr[NV_MAX_JOINTS];
    nv_servo_joint_t sj[NV_MAX_JOINTS];
    double direction[NV_MAX_JOINTS], zero[NV_MAX_JOINTS], ticks_per_rad[NV_MAX_JOINTS];
    double vel_unit[NV_MAX_JOINTS], load_unit[NV_MAX_JOINTS], back_emf[NV_MAX_JOINTS];
    int64_t tick_min[NV_MAX_JOINTS], tick_max[NV_MAX_JOINTS];
    int64_t vel_limit[NV_MAX_JOINTS], load_limit[NV_MAX_JOINTS];
    int64_t goal_min[NV_MAX_JOINTS], goal_max[NV_MAX_JOINTS];
    int64_t lo_q16[NV_MAX_JOINTS], hi_q16[NV_MAX_JOINTS];
    int64_t step_q16, soft_q16;
    int loads, imu, imu_quat, imu_gyro;
    double deg16_rad;
    double dt_tick;
    double angle_std, vel_std;  /* noise standard deviations (ticks, rad/s) */
    uint64_t noise_key;         /* nv_ep_noise_key(trial_seed) */
    const int64_t *trial;       /* (nsim,) trial index of each simulation */
    const int64_t *latency;     /* (nsim,) bus latency in ticks */
    const double *half_play;    /* (nsim, nj) half the backlash, rad */
    const int64_t *init_q16;    /* (nsim, nj) the gait's initial pose, clamped */
    const uint8_t *refused;     /* (nsim,) images the firmware refuses: never run */
    int profile;                /* time the parts of each tick (nv_ep_sim_t.ns) */
    int regform;                /* 1: the feeds in register form (nv_regform.h); 0: nv_vm_run */
} nv_ep_cfg_t;

/* One simulation's running episode. */
typedef struct nv_ep_sim {
    nv_ctrl_t ctrl;
    nv_regform_t rf;            /* ctrl's programs in register form, with cfg.regform */
    int started, active, armed, running, in_step, ring_ready, head;
    int next_tick;              /* ticks done so far */
    int warn_seen;
    double x_before;            /* COG x before the step in progress */
    double prev_ctrl[NV_MAX_JOINTS];
    double motor_goal[NV_MAX_JOINTS];
    int64_t goal_q16[NV_MAX_JOINTS];
    int64_t ring[NV_EP_RING][NV_EP_MAX_REGS];
    int64_t ns[3];              /* with cfg.profile: ns in sense, tick, physics */
} nv_ep_sim_t;

/* Per-simulation results, arrays the caller owns (length nsim). */
typedef struct nv_ep_out {
    double *x_start, *x_end, *energy;
    int64_t *steps;
    uint8_t *fell, *diverged, *active;
} nv_ep_out_t;

/* Run ticks [sim->next_tick, until) of simulation s on (m, d); the first call resets d to
 * keyframe 0 and sets the episode up. Returns when the simulation stops or at `until`. A
 * MuJoCo error longjmps out of it (mjb_apply): sim->in_step then says it was in a step. */
void nv_ep_run(const nv_ep_cfg_t *cfg, nv_ep_sim_t *sim, const nv_ep_out_t *out, int s,
               const mjModel *m, mjData *d, int until);

/* After MuJoCo raised in simulation s: it ends as diverged at its last good state. */
void nv_ep_raised(nv_ep_sim_t *sim, const nv_ep_out_t *out, int s);

/* The transcendental functions of the terminals: numpy's own loops (episode_module.c sets
 * them), so that C and numpy agree to the last bit. */
typedef double (*nv_ep_fn2_t)(double, double);
typedef double (*nv_ep_fn1_t)(double);
extern nv_ep_fn2_t nv_ep_atan2;
extern nv_ep_fn1_t nv_ep_asin;

/* The counter-based noise (sim/world/counter_rng.py is its numpy twin, bit for bit). */
uint64_t nv_ep_noise_key(uint64_t trial_seed);
double nv_ep_noise(uint64_t key, uint64_t trial, uint64_t tick, uint64_t lane);

#endif /* NV_EPISODE_H */
