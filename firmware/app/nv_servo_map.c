/* nv_servo_map.c - see nv_servo_map.h and docs/firmware.md "Servo map". */
#include "nv_servo_map.h"

#include <string.h>

#include "nv_dxl_models.h"
#include "nv_link.h"

/* The models, their control-table addresses, units and Q0.32 constants: nv_dxl_models.h,
 * generated from host/servo/data/dxl_models.json (the ROBOTIS e-manual's control tables and
 * specification figures), the table the host tools and the simulator read, so the simulator's
 * terminals equal these bit for bit (tests/sim/test_onboard_terminals.py). The X series read
 * one block, Present Current/Load .. Present Position (126..135); the AX-12A's Present Speed
 * and Load are sign-magnitude (bit 10 = clockwise). A model without a load unit (0: the
 * simulator does not model it) refuses, at START, a gait that reads loads. */
static const nv_servo_model_t MODELS[] = {NV_DXL_MODELS};

const nv_servo_model_t *nv_servo_model_find(uint16_t model)
{
    for (size_t k = 0; k < sizeof MODELS / sizeof MODELS[0]; k++)
        if (MODELS[k].model == model) return &MODELS[k];
    return NULL;
}

uint32_t nv_servo_baud_bps(uint8_t code)
{
    static const uint32_t bps[] = NV_DXL_BAUD_BPS;
    return code < sizeof bps / sizeof bps[0] ? bps[code] : 0u;
}

static int16_t rd_i16(const uint8_t *p) { return (int16_t)nv_rd16(p); }

bool nv_servo_map_decode(const uint8_t *p, size_t n, nv_servo_map_t *m, const char **why)
{
    memset(m, 0, sizeof *m);
    m->error_joint = 0xFFu;
    if (n < NV_SERVO_MAP_HEADER_BYTES) {
        *why = "servo map shorter than its 20-byte header";
        return false;
    }
    if (p[0] != NV_SERVO_MAP_FORMAT) {
        *why = "servo map format is not 1: update nervo or the firmware";
        return false;
    }
    m->n_joints = p[1];
    if (m->n_joints == 0 || m->n_joints > NV_MAX_JOINTS) {
        *why = "servo map must have 1 to 16 joints";
        return false;
    }
    if (n != NV_SERVO_MAP_HEADER_BYTES + (size_t)m->n_joints * NV_SERVO_MAP_JOINT_BYTES) {
        *why = "servo map length is not 20 + 12 bytes per joint";
        return false;
    }
    m->stop_mode = p[2];
    if (m->stop_mode > NV_STOP_TORQUE_OFF) {
        *why = "servo map stop mode must be 0 (hold) or 1 (torque off)";
        return false;
    }
    m->max_speed_rad_s = (q16_t)nv_rd32(p + 4);
    m->soft_start_speed_rad_s = (q16_t)nv_rd32(p + 8);
    if (m->max_speed_rad_s <= 0 || m->soft_start_speed_rad_s <= 0 ||
        m->soft_start_speed_rad_s > m->max_speed_rad_s) {
        *why = "servo map speeds must be > 0 with the soft-start speed <= the max joint speed";
        return false;
    }
    m->bus_fail_limit = nv_rd16(p + 12);
    m->watchdog_ms = nv_rd16(p + 14);
    m->return_delay_us = nv_rd16(p + 16);
    if (m->bus_fail_limit == 0 || m->watchdog_ms == 0) {
        *why = "servo map bus fail limit and watchdog must be at least 1";
        return false;
    }
    for (uint8_t j = 0; j < m->n_joints; j++) {
        const uint8_t *q = p + NV_SERVO_MAP_HEADER_BYTES + (size_t)j * NV_SERVO_MAP_JOINT_BYTES;
        nv_servo_joint_t *s = &m->joint[j];
        s->servo_id = q[0];
        s->direction = (int8_t)q[1];
        s->proto = q[2];
        s->baud_code = q[3];
        s->model = nv_rd16(q + 4);
        s->zero_ticks = rd_i16(q + 6);
        s->min_ticks = rd_i16(q + 8);
        s->max_ticks = rd_i16(q + 10);
        const nv_servo_model_t *md = nv_servo_model_find(s->model);
        m->error_joint = j;
        if (s->servo_id > 252u) {
            *why = "servo map: a servo ID is above 252";
            return false;
        }
        for (uint8_t k = 0; k < j; k++) {
            if (m->joint[k].servo_id == s->servo_id) {
                *why = "servo map: two joints use the same servo ID";
                return false;
            }
        }
        if (s->direction != 1 && s->direction != -1) {
            *why = "servo map: direction must be +1 or -1";
            return false;
        }
        if (md == NULL) {
            *why = "servo map: unknown servo model number (known: " NV_DXL_MODEL_NUMBERS_TEXT ")";
            return false;
        }
        if (md->proto != s->proto) {
            *why = "servo map: the protocol does not match the model (AX: 1, X series: 2)";
            return false;
        }
        if (nv_servo_baud_bps(s->baud_code) == 0) {
            *why = "servo map: baud code must be 0..7 (9600 .. 4.5M)";
            return false;
        }
        /* one bus, one protocol, one bit rate: the loop talks to all servos in one packet */
        if (s->proto != m->joint[0].proto || s->baud_code != m->joint[0].baud_code) {
            *why = "servo map: all joints must share one protocol and baud rate (one bus)";
            return false;
        }
        if (s->min_ticks >= s->max_ticks) {
            *why = "servo map: min ticks must be below max ticks";
            return false;
        }
        if (s->min_ticks < md->range_min_ticks || s->max_ticks > md->range_max_ticks) {
            *why = md->range_max_ticks == 1023
                       ? "servo map: tick limits outside the servo model's range 0..1023"
                       : "servo map: tick limits outside the servo model's range 0..4095";
            return false;
        }
    }
    m->error_joint = 0xFFu;
    return true;
}

uint8_t nv_servo_map_check_gait(const nv_servo_map_t *m, const nv_ctrl_t *g)
{
    if (m->n_joints != g->n_joints) return 0xFFu;
    for (uint8_t j = 0; j < m->n_joints; j++) {
        const nv_servo_joint_t *s = &m->joint[j];
        int32_t a = nv_servo_rad_to_ticks(s, g->joint[j].lo_rad);
        int32_t b = nv_servo_rad_to_ticks(s, g->joint[j].hi_rad);
        int32_t lo = (a < b ? a : b) - 1, hi = (a < b ? b : a) + 1;
        if (s->min_ticks < lo || s->max_ticks > hi) return j;
    }
    return 0xFFu;
}

size_t nv_servo_map_encode(const nv_servo_map_t *m, uint8_t *out, size_t cap)
{
    size_t n = NV_SERVO_MAP_HEADER_BYTES + (size_t)m->n_joints * NV_SERVO_MAP_JOINT_BYTES;
    if (cap < n) return 0;
    memset(out, 0, n);
    out[0] = NV_SERVO_MAP_FORMAT;
    out[1] = m->n_joints;
    out[2] = m->stop_mode;
    nv_le32(out + 4, (uint32_t)m->max_speed_rad_s);
    nv_le32(out + 8, (uint32_t)m->soft_start_speed_rad_s);
    nv_le16(out + 12, m->bus_fail_limit);
    nv_le16(out + 14, m->watchdog_ms);
    nv_le16(out + 16, m->return_delay_us);
    for (uint8_t j = 0; j < m->n_joints; j++) {
        uint8_t *q = out + NV_SERVO_MAP_HEADER_BYTES + (size_t)j * NV_SERVO_MAP_JOINT_BYTES;
        const nv_servo_joint_t *s = &m->joint[j];
        q[0] = s->servo_id;
        q[1] = (uint8_t)s->direction;
        q[2] = s->proto;
        q[3] = s->baud_code;
        nv_le16(q + 4, s->model);
        nv_le16(q + 6, (uint16_t)s->zero_ticks);
        nv_le16(q + 8, (uint16_t)s->min_ticks);
        nv_le16(q + 10, (uint16_t)s->max_ticks);
    }
    return n;
}

/* (a * b_q32 + 2^15) >> 16, saturated to Q16: a in ticks or units, b in Q0.32, result Q16. */
static q16_t mul_q32_to_q16(int64_t a, int64_t b_q32)
{
    return nv_q16_sat64((a * b_q32 + (1ll << 15)) >> 16);
}

q16_t nv_servo_ticks_to_rad(const nv_servo_joint_t *j, int32_t ticks)
{
    const nv_servo_model_t *md = nv_servo_model_find(j->model);
    if (md == NULL) return 0;
    return mul_q32_to_q16((int64_t)j->direction * ((int64_t)ticks - j->zero_ticks),
                          md->rad_per_tick_q32);
}

int32_t nv_servo_rad_to_ticks(const nv_servo_joint_t *j, q16_t angle_rad)
{
    const nv_servo_model_t *md = nv_servo_model_find(j->model);
    if (md == NULL) return j->zero_ticks;
    /* |angle| < 2^31 and ticks_per_rad < 2^26 in Q16: the product fits in 64 bits */
    int64_t t = ((int64_t)angle_rad * md->ticks_per_rad_q16 + (1ll << 31)) >> 32;
    t = (int64_t)j->zero_ticks + (int64_t)j->direction * t;
    if (t > INT32_MAX) t = INT32_MAX;
    if (t < INT32_MIN) t = INT32_MIN;
    return (int32_t)t;
}

q16_t nv_servo_velocity_to_rad_s(const nv_servo_joint_t *j, int32_t raw)
{
    const nv_servo_model_t *md = nv_servo_model_find(j->model);
    if (md == NULL) return 0;
    return mul_q32_to_q16((int64_t)j->direction * raw, md->rad_s_per_unit_q32);
}

q16_t nv_servo_load_to_nm(const nv_servo_joint_t *j, int32_t load_raw)
{
    const nv_servo_model_t *md = nv_servo_model_find(j->model);
    if (md == NULL) return 0;
    return mul_q32_to_q16((int64_t)j->direction * load_raw, md->load_unit_q32);
}

q16_t nv_imu_deg16_to_q16(int32_t raw_deg16)
{
    return mul_q32_to_q16(raw_deg16, NV_IMU_DEG16_Q32);
}

/* AX-12A sign-magnitude (e-manual, Present Speed and Present Load): bits 0-9 the magnitude,
 * bit 10 the direction, 1 = clockwise, here negative. Bits 11-15 are unused and ignored. */
static int32_t from_sign_bit10(uint16_t v)
{
    int32_t mag = (int32_t)(v & 0x3FFu);
    return (v & 0x400u) ? -mag : mag;
}

void nv_servo_decode_present(const nv_servo_joint_t *j, const uint8_t *b, int32_t *ticks,
                             int32_t *velocity_raw, int16_t *load_raw)
{
    const nv_servo_model_t *md = nv_servo_model_find(j->model);
    if (md == NULL) {
        *ticks = j->zero_ticks;
        *velocity_raw = 0;
        *load_raw = 0;
        return;
    }
    *ticks = md->position_bytes == 4 ? (int32_t)nv_rd32(b + md->off_position)
                                     : (int32_t)nv_rd16(b + md->off_position);
    if (md->velocity_bytes == 4) {
        *velocity_raw = (int32_t)nv_rd32(b + md->off_velocity);
    } else {
        uint16_t v = nv_rd16(b + md->off_velocity);
        *velocity_raw = md->velocity_sign_bit10 ? from_sign_bit10(v) : (int32_t)(int16_t)v;
    }
    uint16_t ld = nv_rd16(b + md->off_load);
    *load_raw = md->load_sign_bit10 ? (int16_t)from_sign_bit10(ld) : (int16_t)ld;
}

void nv_servo_encode_goal(const nv_servo_joint_t *j, int32_t ticks, uint8_t *out)
{
    const nv_servo_model_t *md = nv_servo_model_find(j->model);
    if (md != NULL && md->goal_bytes == 2) {
        nv_le16(out, (uint16_t)ticks);
    } else {
        nv_le32(out, (uint32_t)ticks);
    }
}
