/* nv_episode.c - the episode loop of both evaluators in C (nv_episode.h).
 *
 * Compiled with -ffp-contract=off: every floating-point expression below is the one numpy
 * evaluates in sim/evaluator/batch_eval.py, sim/evaluator/servo_eval.py, sim/world/terminals.py, sim/world/fall.py,
 * sim/world/servo_body.py and sim/world/onboard_terminals.py, in the same order, so the results are equal
 * bit for bit. The transcendental functions (the thesis body angles, the IMU's roll and pitch)
 * go through nv_ep_atan2 / nv_ep_asin, which episode_module.c points at numpy's own loops.
 */
#define _POSIX_C_SOURCE 200809L  /* clock_gettime */
#include "nv_episode.h"

#include <math.h>
#include <string.h>
#include <time.h>

static int64_t now_ns(int on)
{
    if (!on) return 0;
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

/* the parts of one tick: sense t0..t1 and t2..t3, the controller t1..t2, physics t3..t4 */
static void add_times(nv_ep_sim_t *sim, int64_t t0, int64_t t1, int64_t t2, int64_t t3,
                      int64_t t4)
{
    sim->ns[0] += (t1 - t0) + (t3 - t2);
    sim->ns[1] += t2 - t1;
    sim->ns[2] += t4 - t3;
}

nv_ep_fn2_t nv_ep_atan2 = NULL;
nv_ep_fn1_t nv_ep_asin = NULL;

/* ---- counter-based noise -------------------------------------------------------------- */
#define GOLDEN 0x9E3779B97F4A7C15ull

static uint64_t mix64(uint64_t z)
{
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

uint64_t nv_ep_noise_key(uint64_t trial_seed) { return mix64(trial_seed ^ 0x5E7A0ull); }

/* A unit-variance value from (key, trial, tick, lane): the sum of four uniforms in [0, 1),
 * centred and scaled by sqrt(3) (Irwin-Hall; only + and *, so numpy gives the same bits). */
double nv_ep_noise(uint64_t key, uint64_t trial, uint64_t tick, uint64_t lane)
{
    const uint64_t h = mix64(mix64(mix64(key + trial * GOLDEN) + tick * GOLDEN) + lane * GOLDEN);
    double s = 0.0;
    for (uint64_t i = 1; i <= 4; i++) s = s + (double)(mix64(h + i * GOLDEN) >> 11) * 0x1.0p-53;
    return (s - 2.0) * 1.7320508075688772;
}

/* ---- numpy's arithmetic ---------------------------------------------------------------- */
/* sim/evaluator/episode.py row_sum: a row's values added left to right */
static double row_sum(const double *a, int n)
{
    double r = a[0];
    for (int i = 1; i < n; i++) r += a[i];
    return r;
}

/* np.clip of floats: minimum(maximum(x, lo), hi), NaN-propagating */
static double np_clip(double x, double lo, double hi)
{
    double r = isnan(x) ? x : (x > lo ? x : lo);
    return isnan(r) ? r : (r < hi ? r : hi);
}

static int64_t clip_i64(int64_t x, int64_t lo, int64_t hi)
{
    const int64_t r = x > lo ? x : lo;
    return r < hi ? r : hi;
}

/* nervo.host.fixed.to_q16 of a finite value: sign(x) floor(|x| 2^16 + 0.5), clipped */
static q16_t to_q16(double x)
{
    const double f = floor(fabs(x) * 65536.0 + 0.5);
    const double s = x > 0 ? f : (x < 0 ? -f : 0.0);
    if (s >= (double)NV_Q16_MAX) return NV_Q16_MAX;
    if (s <= -(double)NV_Q16_MAX) return -NV_Q16_MAX;
    return (q16_t)s;
}

/* numpy's astype(int64) of a rounded finite value */
static int64_t rint_i64(double x) { return (int64_t)rint(x); }

/* ---- the stops (sim/evaluator/episode.py, sim/world/fall.py) ------------------------------------------ */
static void stages_vel(const mjModel *m, mjData *d)
{
    mj_fwdPosition(m, d);
    mj_sensorPos(m, d);
    mj_energyPos(m, d);
    mj_fwdVelocity(m, d);
    mj_sensorVel(m, d);
    mj_energyVel(m, d);
}

static int bad_warnings(const mjData *d)
{
    return d->warning[mjWARN_BADQPOS].number + d->warning[mjWARN_BADQVEL].number +
           d->warning[mjWARN_BADQACC].number;
}

static int all_finite(const mjtNum *v, int n)
{
    for (int i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

/* FallRule.fell (with ServoFallRule's tilt): a fall body's contact, the tilt, or a state
 * that is not finite */
static int fell_now(const nv_ep_cfg_t *c, const mjModel *m, const mjData *d)
{
    const mjtNum *sd = d->sensordata;
    for (int i = 0; i < c->ntouch; i++)
        if (sd[c->touch[i]] > 0) return 1;
    if (c->tilt >= 0) {
        const double x = sd[c->tilt + 1], y = sd[c->tilt + 2];
        if (1.0 - 2.0 * (x * x + y * y) < c->tilt_cos_max) return 1;
    }
    return !all_finite(sd, m->nsensordata) || !all_finite(d->qpos, m->nq);
}

static void end_at(nv_ep_sim_t *sim, const nv_ep_out_t *out, int s, double x, int diverged)
{
    out->fell[s] = 1;
    if (diverged) out->diverged[s] = 1;
    out->x_end[s] = x;
    out->active[s] = 0;
    sim->active = 0;
}

void nv_ep_raised(nv_ep_sim_t *sim, const nv_ep_out_t *out, int s)
{
    if (sim->active) end_at(sim, out, s, sim->in_step ? sim->x_before : out->x_start[s], 1);
    sim->in_step = 0;
}

/* One control period of physics (EpisodeStops.step): the step this tick's ctrl starts
 * (continuing from the stages computed at the last observation), the rest of the period,
 * the observation of the new state. Returns 0 if the simulation diverged (then ended). */
static int physics(const nv_ep_cfg_t *c, nv_ep_sim_t *sim, const nv_ep_out_t *out, int s,
                   const mjModel *m, mjData *d)
{
    sim->x_before = d->sensordata[c->cog_x];
    sim->in_step = 1;
    mj_step2(m, d);
    for (int k = 1; k < c->nstep; k++) mj_step(m, d);
    stages_vel(m, d);
    sim->in_step = 0;
    const int w = bad_warnings(d);
    if (w > sim->warn_seen) {
        end_at(sim, out, s, sim->x_before, 1);
        return 0;
    }
    sim->warn_seen = w;
    out->steps[s] += 1;
    return 1;
}

/* ---- the thesis loop (sim/evaluator/batch_eval.py) ---------------------------------------------- */
static void thesis_terminals(const nv_ep_cfg_t *c, const mjtNum *sd, q16_t *tq)
{
    for (int i = 0; i < c->nt; i++) {
        double v;
        switch (c->term_kind[i]) {
        case NV_TERM_CONTACT: v = sd[c->term_a[i]] > 0 ? 1.0 : 0.0; break;
        case NV_TERM_ANGLE: {
            const double qw = sd[c->term_a[i]], qy = sd[c->term_b[i]];
            v = nv_ep_atan2(2.0 * qw * qy, qw * qw - qy * qy);
            break;
        }
        default: v = sd[c->term_a[i]]; break;
        }
        tq[i] = isfinite(v) ? to_q16(v) : 0;
    }
}

static void thesis_start(const nv_ep_cfg_t *c, nv_ep_sim_t *sim, int s, const mjModel *m,
                         mjData *d)
{
    mj_resetDataKeyframe(m, d, 0);
    if (c->offsets != NULL) {
        for (int j = 0; j < c->nj; j++) {
            const double q = np_clip(d->qpos[c->jq_adr[j]] + c->offsets[s * c->nj + j],
                                     c->jlo[j], c->jhi[j]);
            d->qpos[c->jq_adr[j]] = q;
            d->ctrl[j] = q;
        }
    }
    if (c->start_qvel != NULL)   /* a perturbed trial's start velocities (sim/evaluator/batch_eval.py) */
        for (int j = 0; j < c->nj; j++) d->qvel[c->jd_adr[j]] = c->start_qvel[s * c->nj + j];
    stages_vel(m, d);
    for (int j = 0; j < c->nj; j++) sim->prev_ctrl[j] = d->ctrl[j];
}

/* nv_ctrl_tick, with the feeds from the register form when the simulation has one (cfg.regform,
 * and not too large for it): the same bits */
static void ctrl_tick(nv_ep_sim_t *sim, const q16_t *tq, q16_t *target)
{
    if (sim->rf.val != NULL) {
        /* straight into the controller's own feed array: nv_ctrl_tick_feed then copies nothing */
        nv_regform_feed(&sim->rf, tq, sim->ctrl.feed);
        nv_ctrl_tick_feed(&sim->ctrl, sim->ctrl.feed, target);
    } else {
        nv_ctrl_tick(&sim->ctrl, tq, target);
    }
}

static void thesis_ticks(const nv_ep_cfg_t *c, nv_ep_sim_t *sim, const nv_ep_out_t *out, int s,
                         const mjModel *m, mjData *d, int until)
{
    q16_t tq[NV_MAX_TERMINALS], target[NV_MAX_JOINTS];
    double diff[NV_MAX_JOINTS];
    const int prof = c->profile;
    for (; sim->next_tick < until && sim->active; sim->next_tick++) {
        const int64_t t0 = now_ns(prof);
        const mjtNum *sd = d->sensordata;
        if (fell_now(c, m, d)) {
            out->fell[s] = 1;
            if (c->stop_on_fall) {
                end_at(sim, out, s, sd[c->cog_x], 0);
                break;
            }
        }
        thesis_terminals(c, sd, tq);
        const int64_t t1 = now_ns(prof);
        ctrl_tick(sim, tq, target);
        const int64_t t2 = now_ns(prof);
        for (int j = 0; j < c->nj; j++) d->ctrl[j] = (double)target[j] * (1.0 / 65536.0);
        if (c->energy) {
            for (int j = 0; j < c->nj; j++) diff[j] = fabs(d->ctrl[j] - sim->prev_ctrl[j]);
            out->energy[s] += row_sum(diff, c->nj);
            for (int j = 0; j < c->nj; j++) sim->prev_ctrl[j] = d->ctrl[j];
        }
        const int64_t t3 = now_ns(prof);
        const int ok = physics(c, sim, out, s, m, d);
        if (prof) add_times(sim, t0, t1, t2, t3, now_ns(prof));
        if (!ok) break;
    }
}

/* ---- the servo loop (sim/evaluator/servo_eval.py) ------------------------------------------------ */
/* OnboardTerminals.registers of this tick, with the trial's noise: position ticks,
 * velocity and load raw values (signed), the IMU's 4 values */
static void servo_registers(const nv_ep_cfg_t *c, const nv_ep_sim_t *sim, int s,
                            const mjtNum *sd, int64_t *regs)
{
    const int nj = c->nj;
    const uint64_t trial = (uint64_t)c->trial[s], tick = (uint64_t)sim->next_tick;
    for (int j = 0; j < nj; j++) {
        double q = sd[c->q_adr[j]], qd = sd[c->qd_adr[j]], f = sd[c->f_adr[j]];
        qd = qd + c->vel_std * nv_ep_noise(c->noise_key, trial, tick, (uint64_t)(64 + j));
        q = isfinite(q) ? q : 0.0;
        qd = isfinite(qd) ? qd : 0.0;
        f = isfinite(f) ? f : 0.0;
        const double d_ = c->direction[j];
        double ticks = c->zero[j] + d_ * q * c->ticks_per_rad[j];
        ticks = ticks + c->angle_std * nv_ep_noise(c->noise_key, trial, tick, (uint64_t)j);
        regs[j] = clip_i64(rint_i64(ticks), c->tick_min[j], c->tick_max[j]);
        regs[nj + j] = clip_i64(rint_i64(d_ * qd / c->vel_unit[j]), -c->vel_limit[j],
                                c->vel_limit[j]);
        const double motor = f - c->back_emf[j] * qd;
        regs[2 * nj + j] = c->load_unit[j] != 0.0
            ? clip_i64(rint_i64(d_ * motor / c->load_unit[j]), -c->load_limit[j],
                       c->load_limit[j])
            : 0;   /* no load unit: numpy's raw is meaningless, its terminal is 0 anyway */
    }
    if (c->imu) {
        const double *qt = sd + c->imu_quat;
        const double w = isfinite(qt[0]) ? qt[0] : 0.0, x = isfinite(qt[1]) ? qt[1] : 0.0,
                     y = isfinite(qt[2]) ? qt[2] : 0.0, z = isfinite(qt[3]) ? qt[3] : 0.0;
        const double roll = nv_ep_atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y));
        const double pitch = nv_ep_asin(np_clip(2.0 * (w * y - z * x), -1.0, 1.0));
        const double gx = isfinite(sd[c->imu_gyro]) ? sd[c->imu_gyro] : 0.0;
        const double gy = isfinite(sd[c->imu_gyro + 1]) ? sd[c->imu_gyro + 1] : 0.0;
        const double raw[4] = {pitch, roll, gy, gx};
        for (int i = 0; i < 4; i++)
            regs[3 * nj + i] = clip_i64(rint_i64(raw[i] / c->deg16_rad), -32768, 32767);
    }
}

/* OnboardTerminals.q16 through the firmware's own conversions (nv_servo_map.c) */
static void servo_q16(const nv_ep_cfg_t *c, const int64_t *regs, q16_t *tq)
{
    const int nj = c->nj;
    int k = 0;
    for (int j = 0; j < nj; j++) tq[k++] = nv_servo_ticks_to_rad(&c->sj[j], (int32_t)regs[j]);
    for (int j = 0; j < nj; j++)
        tq[k++] = nv_servo_velocity_to_rad_s(&c->sj[j], (int32_t)regs[nj + j]);
    if (c->loads)
        for (int j = 0; j < nj; j++)
            tq[k++] = nv_servo_load_to_nm(&c->sj[j], (int32_t)regs[2 * nj + j]);
    if (c->imu)
        for (int i = 0; i < 4; i++) tq[k++] = nv_imu_deg16_to_q16((int32_t)regs[3 * nj + i]);
}

static void servo_start(const nv_ep_cfg_t *c, nv_ep_sim_t *sim, const mjModel *m, mjData *d)
{
    mj_resetDataKeyframe(m, d, 0);
    stages_vel(m, d);
    for (int j = 0; j < c->nj; j++) sim->motor_goal[j] = d->ctrl[j];
}

static void servo_ticks(const nv_ep_cfg_t *c, nv_ep_sim_t *sim, const nv_ep_out_t *out, int s,
                        const mjModel *m, mjData *d, int until)
{
    const int nj = c->nj;
    int64_t regs[NV_EP_MAX_REGS];
    q16_t tq[NV_MAX_TERMINALS], target[NV_MAX_JOINTS];
    double p[NV_MAX_JOINTS];
    const int nreg = 3 * nj + 4;
    const int prof = c->profile;
    for (; sim->next_tick < until && sim->active; sim->next_tick++) {
        const int64_t t0 = now_ns(prof);
        const mjtNum *sd = d->sensordata;
        const int bad = !all_finite(d->qpos, m->nq) || !all_finite(d->qvel, m->nv);
        if (fell_now(c, m, d) || bad) {
            end_at(sim, out, s, sd[c->cog_x], bad);
            break;
        }
        servo_registers(c, sim, s, sd, regs);
        /* BusDelay: the first readings fill the line; then the set latency ticks old */
        if (!sim->ring_ready) {
            for (int r = 0; r < NV_EP_RING; r++) memcpy(sim->ring[r], regs, sizeof(int64_t) * nreg);
            sim->head = 0;
            sim->ring_ready = 1;
        }
        sim->head = (sim->head + 1) % NV_EP_RING;
        memcpy(sim->ring[sim->head], regs, sizeof(int64_t) * nreg);
        const int lat = (int)c->latency[s];
        servo_q16(c, sim->ring[((sim->head - lat) % NV_EP_RING + NV_EP_RING) % NV_EP_RING], tq);
        if (!sim->armed) {           /* armed where it stands */
            for (int j = 0; j < nj; j++) sim->goal_q16[j] = tq[j];
            sim->armed = 1;
        }
        /* nv_app_loop.c control_tick: clamp the target, step toward it; or the soft start */
        const int64_t t1 = now_ns(prof);
        if (sim->running) ctrl_tick(sim, tq, target);
        const int64_t t2 = now_ns(prof);
        if (sim->running) {
            for (int j = 0; j < nj; j++) {
                const int64_t t = clip_i64(target[j], c->lo_q16[j], c->hi_q16[j]);
                sim->goal_q16[j] = clip_i64(t, sim->goal_q16[j] - c->step_q16,
                                            sim->goal_q16[j] + c->step_q16);
            }
        } else {
            const int64_t *init = c->init_q16 + (size_t)s * nj;
            int there = 1;
            for (int j = 0; j < nj; j++) {
                sim->goal_q16[j] = clip_i64(init[j], sim->goal_q16[j] - c->soft_q16,
                                            sim->goal_q16[j] + c->soft_q16);
                there &= sim->goal_q16[j] == init[j];
            }
            sim->running = there;
        }
        const double *hp = c->half_play + (size_t)s * nj;
        for (int j = 0; j < nj; j++) {
            /* Goal Position ticks (nv_servo_rad_to_ticks, the tick limits), the angle the
             * servo tracks, then the play operator */
            const int64_t gt = clip_i64(nv_servo_rad_to_ticks(&c->sj[j], (q16_t)sim->goal_q16[j]),
                                        c->goal_min[j], c->goal_max[j]);
            const double goal = ((double)gt - c->zero[j]) / (c->direction[j] * c->ticks_per_rad[j]);
            sim->motor_goal[j] = np_clip(sim->motor_goal[j], goal - hp[j], goal + hp[j]);
            d->ctrl[j] = sim->motor_goal[j];
        }
        if (c->energy) {
            for (int j = 0; j < nj; j++) p[j] = fabs(sd[c->f_adr[j]] * sd[c->qd_adr[j]]);
            out->energy[s] += row_sum(p, nj) * c->dt_tick;
        }
        const int64_t t3 = now_ns(prof);
        const int ok = physics(c, sim, out, s, m, d);
        if (prof) add_times(sim, t0, t1, t2, t3, now_ns(prof));
        if (!ok) break;
    }
}

/* ---- one simulation ------------------------------------------------------------------- */
void nv_ep_run(const nv_ep_cfg_t *c, nv_ep_sim_t *sim, const nv_ep_out_t *out, int s,
               const mjModel *m, mjData *d, int until)
{
    if (!sim->started) {
        sim->started = 1;
        if (c->mode == NV_EP_THESIS) thesis_start(c, sim, s, m, d);
        else servo_start(c, sim, m, d);
        out->x_start[s] = out->x_end[s] = d->sensordata[c->cog_x];
        sim->warn_seen = bad_warnings(d);
        sim->active = !(c->refused != NULL && c->refused[s]);
        out->active[s] = (uint8_t)sim->active;
        out->fell[s] = (uint8_t)!sim->active;
    } else if (sim->active) {
        /* a later chunk: the observation stages again (a batch mjData serves many
         * simulations between calls); the same inputs give the same values */
        stages_vel(m, d);
    }
    if (!sim->active) return;
    if (c->mode == NV_EP_THESIS) thesis_ticks(c, sim, out, s, m, d, until);
    else servo_ticks(c, sim, out, s, m, d, until);
    if (sim->active && sim->next_tick >= c->nticks) {
        /* EpisodeStops.finish: the survivors end here, fallen if the fall rule says so */
        if (fell_now(c, m, d)) out->fell[s] = 1;
        out->x_end[s] = d->sensordata[c->cog_x];
        sim->active = 0;
        out->active[s] = 0;
    }
}
