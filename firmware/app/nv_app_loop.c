/* nv_app_loop.c - the control loop: start, soft start, the tick, the stops, telemetry.
 * docs/firmware.md "Control loop" and "Stop reasons". Integer arithmetic only: the divisions
 * below (speed * period) run once per START, never in the tick. */
#include <string.h>

#include "hal.h"
#include "nv_app_internal.h"

/* ---- the bus over hal.h ---- */

static void port_write(void *ctx, const uint8_t *d, size_t n)
{
    (void)ctx;
    hal_bus_write(d, n);
}

/* An empty read idles a little: on a board that is a short busy wait, in a lockstep HIL run it
 * is what lets simulated time reach the bus timeout. */
static size_t port_read(void *ctx, uint8_t *b, size_t cap)
{
    (void)ctx;
    size_t n = hal_bus_read(b, cap);
    if (n == 0) hal_wait_until_us(hal_time_us() + NV_APP_BUS_POLL_US);
    return n;
}

static uint32_t port_time(void *ctx)
{
    (void)ctx;
    return hal_time_us();
}

void nv_app_bus_setup(nv_app_t *a)
{
    nv_dxl_proto_t proto = NV_DXL_PROTO_2;
    uint32_t baud = 1000000u, return_delay_us = 500u;   /* X series factory return delay */
    if (a->map_valid) {
        proto = a->map.joint[0].proto == 1 ? NV_DXL_PROTO_1 : NV_DXL_PROTO_2;
        baud = nv_servo_baud_bps(a->map.joint[0].baud_code);
        return_delay_us = a->map.return_delay_us;
    }
    (void)hal_bus_set_baud(baud);
    nv_dxl_port_t port = {.ctx = a, .write = port_write, .read = port_read, .time_us = port_time};
    nv_dxl_timing_t t = {.baud = baud, .return_delay_us = return_delay_us,
                         .margin_us = a->cfg.bus_margin_us};
    nv_dxl_bus_init(&a->bus, proto, &port, &t);
}

static const nv_servo_model_t *bus_model(const nv_app_t *a)
{
    return nv_servo_model_find(a->map.joint[0].model);
}

static void servo_ids(const nv_app_t *a, uint8_t *ids)
{
    for (uint8_t j = 0; j < a->map.n_joints; j++) ids[j] = a->map.joint[j].servo_id;
}

static void write_torque(nv_app_t *a, uint8_t on)
{
    const nv_servo_model_t *md = bus_model(a);
    uint8_t ids[NV_MAX_JOINTS], data[NV_MAX_JOINTS];
    servo_ids(a, ids);
    memset(data, on, sizeof data);
    (void)nv_dxl_sync_write(&a->bus, md->addr_torque_enable, 1, ids, a->map.n_joints, data);
}

static int32_t clamp_ticks(const nv_servo_joint_t *s, int32_t t)
{
    return t < s->min_ticks ? s->min_ticks : (t > s->max_ticks ? s->max_ticks : t);
}

static void write_goals(nv_app_t *a)
{
    const nv_servo_model_t *md = bus_model(a);
    uint8_t ids[NV_MAX_JOINTS], data[NV_MAX_JOINTS * 4];
    servo_ids(a, ids);
    for (uint8_t j = 0; j < a->map.n_joints; j++)
        nv_servo_encode_goal(&a->map.joint[j], a->goal_ticks[j], data + (size_t)j * md->goal_bytes);
    (void)nv_dxl_sync_write(&a->bus, md->addr_goal_position, md->goal_bytes, ids,
                            a->map.n_joints, data);
}

/* ---- start ---- */

/* The first tick of a START: the next multiple of the control period on the board's clock
 * (now, if it is one). Every tick then falls on that grid, whenever the host's START arrived,
 * so a run's ticks keep one phase against anything else on the same clock: under the lockstep
 * clock (docs/hil_clock.md) the simulator's physics steps, which is what makes two runs of the
 * virtual robot the same. It delays the first tick by less than one period. */
static uint32_t first_tick_us(uint32_t now_us, uint32_t period_us)
{
    uint32_t into_us = now_us % period_us;
    return into_us == 0u ? now_us : now_us + (period_us - into_us);
}

/* speed (Q16 rad/s) * period (us) / 1e6, at least one LSB so a goal can always move */
static q16_t step_per_tick(q16_t speed_rad_s, uint32_t period_us)
{
    int64_t s = (int64_t)speed_rad_s * (int64_t)period_us / 1000000;
    if (s < 1) s = 1;
    return nv_q16_sat64(s);
}

static nv_link_err_t refuse_joint(nv_app_t *a, const char *what, uint8_t j, const char **text)
{
    nv_app_text_clear(a->text);
    nv_app_text_add(a->text, sizeof a->text, what);
    nv_app_text_uint(a->text, sizeof a->text, j);
    *text = a->text;
    return NV_LINK_E_STATE;
}

nv_link_err_t nv_app_start(nv_app_t *a, const char **text)
{
    if (nv_app_moving(a)) {
        *text = "already started: STOP first to start again";
        return NV_LINK_E_STATE;
    }
    if (!a->gait_loaded) {
        *text = "no gait loaded: upload one (nervo upload) and ACTIVATE it";
        return NV_LINK_E_STATE;
    }
    if (!a->map_valid) {
        *text = "no servo map: send SERVO_MAP_SET first";
        return NV_LINK_E_STATE;
    }
    uint8_t n_j = a->ctrl.n_joints;
    /* the body signature and the limits again: the map may have changed since ACTIVATE */
    if (!nv_app_gait_fits_map(a, &a->map, &a->ctrl, &a->body)) {
        *text = a->text;
        return NV_LINK_E_STATE;
    }
    /* The onboard set (docs/firmware.md "Onboard terminal set", host/bodies/servo_manifest.py
     * onboard_terminal_names): 2J terminals (angles, velocities), 3J (and loads), then the
     * IMU's 4 after them: 2J + 4 or 3J + 4, on a board with an IMU. Any other count is a set
     * the board does not build, and reading it would feed the gait the wrong sensor. With 4
     * joints 3J = 2J + 4: that count is the loads (the set without an IMU runs anywhere). */
    uint32_t n_t = a->ctrl.n_terminals;
    bool loads = n_t == 3u * n_j || n_t == 3u * n_j + NV_APP_IMU_TERMINALS;
    bool imu = !loads && n_t == 2u * n_j + NV_APP_IMU_TERMINALS;
    imu = imu || n_t == 3u * n_j + NV_APP_IMU_TERMINALS;
    if (n_t > 2u * n_j && !loads && !imu) {
        nv_app_text_clear(a->text);
        nv_app_text_add(a->text, sizeof a->text, "the gait reads ");
        nv_app_text_uint(a->text, sizeof a->text, n_t);
        nv_app_text_add(a->text, sizeof a->text, " terminals; this firmware reads angle, velocity "
                        "and load per joint, then 4 IMU ones (");
        nv_app_text_uint(a->text, sizeof a->text, 2u * n_j);
        nv_app_text_add(a->text, sizeof a->text, ", ");
        nv_app_text_uint(a->text, sizeof a->text, 3u * n_j);
        nv_app_text_add(a->text, sizeof a->text, ", ");
        nv_app_text_uint(a->text, sizeof a->text, 2u * n_j + NV_APP_IMU_TERMINALS);
        nv_app_text_add(a->text, sizeof a->text, " or ");
        nv_app_text_uint(a->text, sizeof a->text, 3u * n_j + NV_APP_IMU_TERMINALS);
        nv_app_text_add(a->text, sizeof a->text, "): evolve it for this body's set");
        *text = a->text;
        return NV_LINK_E_STATE;
    }
    if (imu && !hal_imu_present()) {
        nv_app_text_clear(a->text);
        nv_app_text_add(a->text, sizeof a->text, "the gait reads ");
        nv_app_text_uint(a->text, sizeof a->text, n_t);
        nv_app_text_add(a->text, sizeof a->text, " terminals, 4 of them an IMU's; this board (");
        nv_app_text_add(a->text, sizeof a->text, hal_board_name());
        nv_app_text_add(a->text, sizeof a->text, ") has no IMU, only angle, velocity and load "
                        "per joint (");
        nv_app_text_uint(a->text, sizeof a->text, 2u * n_j);
        nv_app_text_add(a->text, sizeof a->text, " or ");
        nv_app_text_uint(a->text, sizeof a->text, 3u * n_j);
        nv_app_text_add(a->text, sizeof a->text, "): evolve without --imu, or fit a BNO055");
        *text = a->text;
        return NV_LINK_E_STATE;
    }
    if (loads)
        for (uint8_t j = 0; j < n_j; j++) {
            const nv_servo_model_t *mj = nv_servo_model_find(a->map.joint[j].model);
            if (mj == NULL || mj->load_unit_q32 == 0)
                return refuse_joint(a, "the gait reads servo loads, and this firmware has no "
                                    "load unit for the servo model of joint ", j, text);
        }
    nv_app_bus_setup(a);
    const nv_servo_model_t *md = bus_model(a);
    for (uint8_t j = 0; j < n_j; j++) {
        const nv_servo_joint_t *s = &a->map.joint[j];
        /* the gait's range inside the servo's tick limits (either way round: direction) */
        q16_t t0 = nv_servo_ticks_to_rad(s, s->min_ticks), t1 = nv_servo_ticks_to_rad(s, s->max_ticks);
        q16_t tlo = t0 < t1 ? t0 : t1, thi = t0 < t1 ? t1 : t0;
        a->lo_rad[j] = a->ctrl.joint[j].lo_rad > tlo ? a->ctrl.joint[j].lo_rad : tlo;
        a->hi_rad[j] = a->ctrl.joint[j].hi_rad < thi ? a->ctrl.joint[j].hi_rad : thi;
        if (a->lo_rad[j] > a->hi_rad[j])
            return refuse_joint(a, "the gait's range is outside the servo's tick limits at joint ",
                                j, text);
        if (md->proto == 2) {
            /* one bounded transaction each; 16 silent servos at a long margin add up */
            hal_watchdog_kick();
            (void)nv_dxl_probe_fast(&a->bus, s->servo_id, md->addr_present, md->present_bytes);
        }
        nv_dxl_servo_counters_t *c = nv_dxl_servo(&a->bus, s->servo_id);
        a->alerts_seen[j] = c ? c->alerts : 0u;
    }
    a->max_step_rad = step_per_tick(a->map.max_speed_rad_s, a->period_us);
    a->soft_step_rad = step_per_tick(a->map.soft_start_speed_rad_s, a->period_us);
    nv_ctrl_reset(&a->ctrl);
    /* the initial pose: what the reset network commands, so the oscillators start where the
     * soft start ends (docs/firmware.md "Soft start") */
    for (uint8_t j = 0; j < n_j; j++) {
        q16_t t = nv_joint_target_rad(&a->ctrl.joint[j], nv_ctrl_unit_output(&a->ctrl, j));
        a->init_rad[j] = nv_q16_clamp(t, a->lo_rad[j], a->hi_rad[j]);
        a->osc[j] = 0;
        a->fail_run[j] = 0;
    }
    memset(a->terminals, 0, sizeof a->terminals);
    a->imu_used = imu;
    a->imu_base = (uint8_t)(loads ? 3u * n_j : 2u * n_j);
    memset(a->imu_deg16, 0, sizeof a->imu_deg16);   /* until the first good reading */
    a->imu_fail_run = 0;
    a->imu_fails = 0;
    a->armed = false;
    a->state = NV_RUN_SOFT_START;
    a->stop_reason = NV_STOP_NONE;
    a->stop_servo_id = 0xFFu;
    a->stop_error_byte = 0;
    a->stop_text[0] = '\0';
    a->stop_event_pending = false;
    a->ticks = 0;
    a->overruns = 0;
    a->next_tick_us = first_tick_us(hal_time_us(), a->period_us);
    return NV_LINK_OK;
}

/* ---- stop ---- */

void nv_app_stop(nv_app_t *a, uint8_t reason, uint8_t servo_id, uint8_t error_byte)
{
    bool torque_off = reason == NV_STOP_ESTOP || a->map.stop_mode == NV_STOP_TORQUE_OFF;
    if (a->map_valid) {
        if (torque_off) {
            write_torque(a, 0);
        } else if (a->armed) {
            /* hold: the goal becomes the last pose read, torque stays on */
            for (uint8_t j = 0; j < a->map.n_joints; j++)
                a->goal_ticks[j] = clamp_ticks(&a->map.joint[j], a->present_ticks[j]);
            write_goals(a);
        }
    } else if (reason == NV_STOP_ESTOP) {
        /* no map: torque off to every X series servo on the bus (Torque Enable, address 64) */
        uint8_t zero = 0;
        (void)nv_dxl_write(&a->bus, NV_DXL_BROADCAST_ID, 64, &zero, 1);
    }
    a->state = reason == NV_STOP_ESTOP ? NV_RUN_ESTOPPED : NV_RUN_STOPPED;
    a->stop_reason = reason;
    a->stop_servo_id = servo_id;
    a->stop_error_byte = error_byte;
    a->armed = false;
    char *t = a->stop_text;
    nv_app_text_clear(t);
    nv_app_text_add(t, sizeof a->stop_text, nv_app_stop_text(reason));
    if (servo_id != 0xFFu) {
        nv_app_text_add(t, sizeof a->stop_text, " [servo ID ");
        nv_app_text_uint(t, sizeof a->stop_text, servo_id);
        nv_app_text_add(t, sizeof a->stop_text, ", error byte ");
        nv_app_text_hex8(t, sizeof a->stop_text, error_byte);
        nv_app_text_add(t, sizeof a->stop_text, "]");
    }
    a->stop_event_pending = true;
}

/* ---- the tick ---- */

static q16_t step_toward(q16_t cur, q16_t target, q16_t step)
{
    if ((int64_t)target > (int64_t)cur + step) return nv_q16_add(cur, step);
    if ((int64_t)target < (int64_t)cur - step) return nv_q16_sub(cur, step);
    return target;
}

/* Read every servo's present block; false if the loop stopped (alert or silent bus). */
static bool read_servos(nv_app_t *a, bool *all_ok)
{
    const nv_servo_model_t *md = bus_model(a);
    uint8_t n_j = a->map.n_joints;
    uint8_t ids[NV_MAX_JOINTS];
    uint8_t block[NV_MAX_JOINTS * 10];
    nv_dxl_result_t res[NV_MAX_JOINTS];
    servo_ids(a, ids);
    if (md->proto == 2) {
        (void)nv_dxl_fast_sync_read(&a->bus, md->addr_present, md->present_bytes, ids, n_j, block, res);
    } else {
        /* Protocol 1.0 has no Sync Read: one Read per servo */
        for (uint8_t j = 0; j < n_j; j++)
            res[j] = nv_dxl_read(&a->bus, ids[j], md->addr_present, md->present_bytes,
                                 block + (size_t)j * md->present_bytes);
    }
    /* every good reply first, so a stop below holds each servo at its freshest pose */
    *all_ok = true;
    bool recovered = false;
    for (uint8_t j = 0; j < n_j; j++) {
        const nv_servo_joint_t *s = &a->map.joint[j];
        if (res[j] == NV_DXL_OK) {
            if (a->fail_run[j] > 0) recovered = true;
            int32_t ticks, vel;
            int16_t load;
            nv_servo_decode_present(s, block + (size_t)j * md->present_bytes, &ticks, &vel, &load);
            a->present_ticks[j] = ticks;
            a->present_rad[j] = nv_servo_ticks_to_rad(s, ticks);
            a->present_rad_s[j] = nv_servo_velocity_to_rad_s(s, vel);
            a->load_raw[j] = load;
            a->fail_run[j] = 0;
        } else {
            /* a timeout, a corrupt reply or a refused read: the last good values stand in
             * for this tick; bus_fail_limit of them in a row is a bus that stopped answering */
            *all_ok = false;
            if (a->fail_run[j] < UINT16_MAX) a->fail_run[j]++;
        }
    }
    /* A servo that answers again after failed reads may have browned out and rebooted, which
     * turns its torque off: arm again (goals to the present pose, then Torque Enable), as at
     * START, instead of running on a limp joint. Arming a servo that never lost power is
     * harmless. */
    if (recovered) a->armed = false;
    for (uint8_t j = 0; j < n_j; j++) {
        const nv_servo_joint_t *s = &a->map.joint[j];
        const nv_dxl_servo_counters_t *c = nv_dxl_servo(&a->bus, s->servo_id);
        if (c != NULL && c->alerts != a->alerts_seen[j]) {
            nv_app_stop(a, NV_STOP_SERVO_ALERT, s->servo_id, c->last_error);
            return false;
        }
        if (a->fail_run[j] >= a->map.bus_fail_limit) {
            nv_app_stop(a, NV_STOP_BUS_SILENT, s->servo_id, c ? c->last_error : 0u);
            return false;
        }
    }
    return true;
}

/* Read the IMU once (after the servos: the reading is as fresh as theirs); a failed read keeps
 * the last good values, bus_fail_limit failures in a row stop the loop, as for a servo. false
 * if the loop stopped. */
static bool read_imu(nv_app_t *a)
{
    int16_t r[NV_APP_IMU_TERMINALS];
    if (hal_imu_read(r)) {
        memcpy(a->imu_deg16, r, sizeof r);
        a->imu_fail_run = 0;
        return true;
    }
    a->imu_fails++;
    if (a->imu_fail_run < UINT16_MAX) a->imu_fail_run++;
    if (a->imu_fail_run >= a->map.bus_fail_limit) {
        nv_app_stop(a, NV_STOP_IMU_SILENT, 0xFFu, 0);
        return false;
    }
    return true;
}

static void control_tick(nv_app_t *a)
{
    uint32_t t0 = hal_time_us();
    uint8_t n_j = a->map.n_joints;
    a->tick_start_us = t0;
    bool all_ok;
    if (!read_servos(a, &all_ok)) return;
    if (a->imu_used && !read_imu(a)) return;
    if (!a->armed) {
        /* torque goes on only once every servo's pose is known, with the goal already there */
        if (!all_ok) {
            a->tick_us = hal_time_us() - t0;
            return;
        }
        for (uint8_t j = 0; j < n_j; j++) {
            a->goal_rad[j] = a->present_rad[j];
            a->goal_ticks[j] = clamp_ticks(&a->map.joint[j], a->present_ticks[j]);
        }
        write_goals(a);
        write_torque(a, 1);
        a->armed = true;
    }
    if (a->state == NV_RUN_SOFT_START) {
        bool done = true;
        for (uint8_t j = 0; j < n_j; j++) {
            a->goal_rad[j] = step_toward(a->goal_rad[j], a->init_rad[j], a->soft_step_rad);
            if (a->goal_rad[j] != a->init_rad[j]) done = false;
        }
        if (done) a->state = NV_RUN_RUNNING;   /* the oscillators start at the next tick */
    } else {
        /* onboard terminals: angles 0..J-1, velocities J..2J-1, loads 2J..3J-1 (N m, from
         * Present Current/Load; docs/firmware.md, sim/world/onboard_terminals.py). A gait of 2J
         * terminals never reads the loads; building them anyway keeps the tick's time the
         * same for every gait. */
        for (uint8_t j = 0; j < n_j; j++) {
            a->terminals[j] = a->present_rad[j];
            a->terminals[n_j + j] = a->present_rad_s[j];
            a->terminals[2u * n_j + j] = nv_servo_load_to_nm(&a->map.joint[j], a->load_raw[j]);
        }
        /* then the IMU's pitch, roll, pitch rate, roll rate at 2J or 3J (over the loads when
         * the gait has none), in rad and rad/s as sim/world/onboard_terminals.py converts them */
        if (a->imu_used)
            for (uint8_t k = 0; k < NV_APP_IMU_TERMINALS; k++)
                a->terminals[a->imu_base + k] = nv_imu_deg16_to_q16(a->imu_deg16[k]);
        q16_t target[NV_MAX_JOINTS];
        nv_ctrl_tick(&a->ctrl, a->terminals, target);
        for (uint8_t j = 0; j < n_j; j++) {
            a->osc[j] = nv_ctrl_unit_output(&a->ctrl, j);
            q16_t t = nv_q16_clamp(target[j], a->lo_rad[j], a->hi_rad[j]);
            a->goal_rad[j] = step_toward(a->goal_rad[j], t, a->max_step_rad);
        }
    }
    for (uint8_t j = 0; j < n_j; j++)
        a->goal_ticks[j] = clamp_ticks(&a->map.joint[j],
                                       nv_servo_rad_to_ticks(&a->map.joint[j], a->goal_rad[j]));
    write_goals(a);
    a->ticks++;
    a->tick_us = hal_time_us() - t0;
}

void nv_app_tick_due(nv_app_t *a, uint32_t now_us)
{
    uint32_t late_us = now_us - a->next_tick_us;
    if (late_us > (uint32_t)a->map.watchdog_ms * 1000u) {
        nv_app_stop(a, NV_STOP_WATCHDOG, 0xFFu, 0);
        return;
    }
    if (late_us >= a->period_us) {
        /* a late tick is run once, not caught up: the network steps h per tick regardless */
        a->overruns++;
        a->next_tick_us = now_us + a->period_us;
    } else {
        a->next_tick_us += a->period_us;
    }
    control_tick(a);
}

/* ---- telemetry ---- */

static void send_telemetry(nv_app_t *a, const uint8_t *p, size_t n)
{
    const uint8_t *frame;
    size_t m = nv_link_server_telemetry(&a->link, p, n, &frame);
    /* keep room for one reply: a stream never crowds out an answer */
    if (m == 0 || m + NV_LINK_MAX_WIRE > (size_t)(NV_APP_TXQ_BYTES - a->txq_len) ||
        !nv_app_txq_put(a, frame, m))
        a->telemetry_dropped++;
}

static uint32_t bus_sum(const nv_app_t *a, int which)
{
    uint32_t s = 0;
    for (size_t k = 0; k < a->bus.n_servos; k++) {
        const nv_dxl_servo_counters_t *c = &a->bus.servo[k];
        s += which == 0 ? c->timeouts : which == 1 ? c->corrupt : which == 2 ? c->alerts : c->status_errors;
    }
    return s;
}

static uint16_t sat16(uint32_t v) { return v > 0xFFFFu ? 0xFFFFu : (uint16_t)v; }

void nv_app_telemetry(nv_app_t *a, uint32_t now_us)
{
    if (a->telemetry_period_ms == 0) return;
    uint8_t p[NV_LINK_MAX_PAYLOAD];
    if (a->stop_event_pending) {
        memset(p, 0, 8);
        p[0] = NV_TELEM_STOP;
        p[1] = a->state;
        p[2] = a->stop_reason;
        p[3] = a->stop_servo_id;
        nv_le32(p + 4, a->ticks);
        size_t k = 0;
        while (a->stop_text[k] && 8u + k < sizeof p) {
            p[8 + k] = (uint8_t)a->stop_text[k];
            k++;
        }
        send_telemetry(a, p, 8u + k);
        a->stop_event_pending = false;
    }
    if ((int32_t)(now_us - a->next_telemetry_us) < 0) return;
    a->next_telemetry_us = now_us + (uint32_t)a->telemetry_period_ms * 1000u;
    uint8_t n_j = a->map_valid ? a->map.n_joints : 0u;
    p[0] = NV_TELEM_SAMPLE;
    p[1] = a->state;
    p[2] = a->stop_reason;
    p[3] = n_j;
    nv_le32(p + 4, a->ticks);
    nv_le32(p + 8, a->tick_start_us);
    nv_le16(p + 12, sat16(a->tick_us));
    nv_le16(p + 14, sat16(a->overruns));
    nv_le32(p + 16, bus_sum(a, 0));
    nv_le32(p + 20, bus_sum(a, 1));
    nv_le16(p + 24, sat16(bus_sum(a, 2)));
    nv_le16(p + 26, sat16(bus_sum(a, 3)));
    for (uint8_t j = 0; j < n_j; j++) {
        uint8_t *q = p + NV_TELEM_SAMPLE_HEADER + (size_t)j * NV_TELEM_SAMPLE_JOINT;
        nv_le32(q, (uint32_t)a->goal_rad[j]);
        nv_le32(q + 4, (uint32_t)a->present_rad[j]);
        nv_le32(q + 8, (uint32_t)a->osc[j]);
        nv_le16(q + 12, (uint16_t)a->load_raw[j]);
    }
    send_telemetry(a, p, NV_TELEM_SAMPLE_HEADER + (size_t)n_j * NV_TELEM_SAMPLE_JOINT);
    if (a->imu_used) {
        /* what the gait reads of the IMU, raw (a bench check of the axes and signs reads
         * these), and how its reads fare (docs/firmware.md "Telemetry") */
        memset(p, 0, NV_TELEM_IMU_BYTES);
        p[0] = NV_TELEM_IMU;
        p[1] = a->state;
        nv_le32(p + 4, a->ticks);
        for (uint8_t k = 0; k < NV_APP_IMU_TERMINALS; k++)
            nv_le16(p + 8 + 2u * k, (uint16_t)a->imu_deg16[k]);
        nv_le32(p + 16, a->imu_fails);
        nv_le16(p + 20, a->imu_fail_run);
        send_telemetry(a, p, NV_TELEM_IMU_BYTES);
    }
}
