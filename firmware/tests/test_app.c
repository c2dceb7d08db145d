/* test_app.c - the firmware application (firmware/app) against a fake board: simulated
 * X-series servos on the bus (written here, Protocol 2.0, with Fast Sync Read), a fake host on
 * the link, RAM storage and a clock the test owns. Covers: upload + activate + start, soft
 * start, joint-limit and speed clamps, every stop reason, a corrupt upload refused while the
 * gait keeps running, bad link bytes, boot fallback past a gait that fails nv_gait_load,
 * Sync Read fallback for a servo without Fast Sync Read, and the unit conversions. */
#include <stdlib.h>
#include <string.h>

#include "hal.h"
#include "nv_app.h"
#include "nv_crc.h"
#include "nv_test.h"

/* ================================ fake board ================================ */

static uint32_t now_us;
static uint32_t watchdog_kicks;

#define STORAGE_BYTES 32768u
static uint8_t storage[STORAGE_BYTES];

bool hal_init(void) { return true; }
uint32_t hal_time_us(void) { return now_us; }
void hal_wait_until_us(uint32_t deadline_us)
{
    if ((int32_t)(deadline_us - now_us) > 0) now_us = deadline_us;
}
void hal_watchdog_start(uint32_t timeout_ms) { (void)timeout_ms; }
void hal_watchdog_kick(void) { watchdog_kicks++; }
const char *hal_board_name(void) { return "test"; }

/* the IMU: absent unless a test fits one; fake_imu_ok false makes every read fail */
static bool fake_imu_fitted, fake_imu_ok = true;
static int16_t fake_imu_deg16[4];
static uint32_t fake_imu_reads;
bool hal_imu_present(void) { return fake_imu_fitted; }
bool hal_imu_read(int16_t out_deg16[4])
{
    fake_imu_reads++;
    if (!fake_imu_fitted || !fake_imu_ok) return false;
    memcpy(out_deg16, fake_imu_deg16, sizeof fake_imu_deg16);
    return true;
}
uint32_t hal_storage_size(void) { return STORAGE_BYTES; }
bool hal_storage_read(uint32_t off, uint8_t *buf, size_t len)
{
    if (off > STORAGE_BYTES || len > STORAGE_BYTES - off) return false;
    memcpy(buf, storage + off, len);
    return true;
}
bool hal_storage_write(uint32_t off, const uint8_t *d, size_t len)
{
    if (off > STORAGE_BYTES || len > STORAGE_BYTES - off) return false;
    memcpy(storage + off, d, len);
    return true;
}

/* ---- the link: host -> firmware and firmware -> host byte queues ---- */
static uint8_t to_fw[8192];
static size_t to_fw_n, to_fw_pos;
static uint8_t from_fw[65536];
static size_t from_fw_n;

size_t hal_link_read(uint8_t *buf, size_t cap)
{
    size_t n = to_fw_n - to_fw_pos;
    if (n > cap) n = cap;
    memcpy(buf, to_fw + to_fw_pos, n);
    to_fw_pos += n;
    if (to_fw_pos == to_fw_n) to_fw_pos = to_fw_n = 0;
    return n;
}
size_t hal_link_write(const uint8_t *data, size_t len)
{
    if (len > sizeof from_fw - from_fw_n) len = sizeof from_fw - from_fw_n;
    memcpy(from_fw + from_fw_n, data, len);
    from_fw_n += len;
    return len;
}

/* ---- simulated servos: X-series control table, answers as the e-manual says ---- */
#define N_SERVOS 2
typedef struct fake_servo {
    uint8_t id;
    uint8_t table[160];
    bool silent;             /* never answers */
    bool no_fast;            /* ignores Fast Sync Read (older firmware) */
    bool alert;              /* hardware error: Alert bit in every status */
    uint32_t goal_writes;
} fake_servo_t;
static fake_servo_t servo[N_SERVOS];
static nv_dxl_rx_t servo_rx;           /* the servos' side of the wire */
static uint8_t fake_proto = 2;         /* 1: the servos are AX-12A on Protocol 1.0 */
static uint8_t to_master[4096];
static size_t to_master_n, to_master_pos;
static uint32_t baud_set;

/* every goal the master wrote, per servo, for the clamp checks */
#define MAX_LOG 4096
static int32_t goal_log[N_SERVOS][MAX_LOG];
static size_t goal_log_n[N_SERVOS];

static uint32_t rd32(const uint8_t *p) { return nv_rd32(p); }

static fake_servo_t *find_servo(uint8_t id)
{
    for (int k = 0; k < N_SERVOS; k++)
        if (servo[k].id == id) return &servo[k];
    return NULL;
}

static void emit(const uint8_t *p, size_t n)
{
    if (n > sizeof to_master - to_master_n) n = sizeof to_master - to_master_n;
    memcpy(to_master + to_master_n, p, n);
    to_master_n += n;
}

/* A servo follows its goal within one read when torque is on (an ideal position loop), and
 * reports velocity as the change since the last read in 0.229 rpm units (any scale will do
 * for these tests: the loop's own clamps are what is checked). */
static void servo_refresh(fake_servo_t *s)
{
    if (!s->table[64]) return;
    int32_t goal = (int32_t)rd32(s->table + 116), pos = (int32_t)rd32(s->table + 132);
    nv_le32(s->table + 128, (uint32_t)(goal - pos));
    nv_le32(s->table + 132, (uint32_t)goal);
}

static uint8_t err_byte(const fake_servo_t *s) { return s->alert ? NV_DXL2_ERR_ALERT : 0u; }

static void servo_status(fake_servo_t *s, const uint8_t *data, size_t n)
{
    uint8_t pkt[300];
    size_t m = nv_dxl2_status(pkt, sizeof pkt, s->id, err_byte(s), data, n);
    emit(pkt, m);
}

static void servo_write(fake_servo_t *s, uint16_t addr, const uint8_t *d, size_t n)
{
    if ((size_t)addr + n > sizeof s->table) return;
    memcpy(s->table + addr, d, n);
    if (addr == 116 && s->goal_writes < UINT32_MAX) {
        int k = (int)(s - servo);
        if (goal_log_n[k] < MAX_LOG) goal_log[k][goal_log_n[k]++] = (int32_t)rd32(s->table + 116);
        s->goal_writes++;
    }
}

static void servo_handle(const nv_dxl_frame_t *f)
{
    const uint8_t *p = f->params;
    if (f->inst == NV_DXL_INST_SYNC_WRITE && f->id == NV_DXL_BROADCAST_ID && f->n_params >= 4) {
        uint16_t addr = nv_rd16(p), len = nv_rd16(p + 2);
        for (size_t off = 4; off + 1u + len <= f->n_params; off += 1u + len) {
            fake_servo_t *s = find_servo(p[off]);
            if (s && !s->silent) servo_write(s, addr, p + off + 1, len);
        }
        return;
    }
    if ((f->inst == NV_DXL_INST_SYNC_READ || f->inst == NV_DXL_INST_FAST_SYNC_READ) &&
        f->id == NV_DXL_BROADCAST_ID && f->n_params >= 5) {
        uint16_t addr = nv_rd16(p), len = nv_rd16(p + 2);
        size_t n = f->n_params - 4u;
        const uint8_t *ids = p + 4;
        if (len > 16 || n > N_SERVOS) return;
        if (f->inst == NV_DXL_INST_SYNC_READ) {
            for (size_t k = 0; k < n; k++) {
                fake_servo_t *s = find_servo(ids[k]);
                if (s == NULL || s->silent) continue;
                servo_refresh(s);
                servo_status(s, s->table + addr, len);
            }
            return;
        }
        /* Fast Sync Read: one chained reply, or nothing if a servo in the chain cannot take
         * part (silent, or without the instruction) */
        uint8_t errors[N_SERVOS], data[N_SERVOS * 16];
        for (size_t k = 0; k < n; k++) {
            fake_servo_t *s = find_servo(ids[k]);
            if (s == NULL || s->silent || s->no_fast) return;
            servo_refresh(s);
            errors[k] = err_byte(s);
            memcpy(data + k * len, s->table + addr, len);
        }
        uint8_t pkt[300];
        size_t m = nv_dxl2_fast_reply(pkt, sizeof pkt, ids, errors, n, data, len);
        emit(pkt, m);
        return;
    }
    fake_servo_t *s = f->id == NV_DXL_BROADCAST_ID ? NULL : find_servo(f->id);
    if (f->id == NV_DXL_BROADCAST_ID && f->inst == NV_DXL_INST_WRITE && f->n_params >= 2) {
        for (int k = 0; k < N_SERVOS; k++)
            if (!servo[k].silent) servo_write(&servo[k], nv_rd16(p), p + 2, f->n_params - 2u);
        return;
    }
    if (s == NULL || s->silent) return;
    switch (f->inst) {
    case NV_DXL_INST_PING: {
        uint8_t d[3] = {0xB0, 0x04, 0x26}; /* model 1200 (XL330-M288), firmware 0x26 */
        servo_status(s, d, 3);
        break;
    }
    case NV_DXL_INST_READ:
        if (f->n_params == 4 && nv_rd16(p) + nv_rd16(p + 2) <= sizeof s->table) {
            servo_refresh(s);
            servo_status(s, s->table + nv_rd16(p), nv_rd16(p + 2));
        }
        break;
    case NV_DXL_INST_WRITE:
        if (f->n_params >= 2) {
            servo_write(s, nv_rd16(p), p + 2, f->n_params - 2u);
            servo_status(s, NULL, 0);
        }
        break;
    default: break;
    }
}

bool hal_bus_set_baud(uint32_t baud)
{
    baud_set = baud;
    return true;
}
/* AX-12A (Protocol 1.0) control table: Torque Enable 24, Goal Position 30 (2 B), Present
 * Position 36 (2 B), Present Speed 38, Present Load 40. Errors are bits: overload 0x20. */
static void servo1_handle(const nv_dxl_frame_t *f)
{
    const uint8_t *p = f->params;
    uint8_t pkt[64];
    if (f->inst == NV_DXL_INST_SYNC_WRITE && f->id == NV_DXL_BROADCAST_ID && f->n_params >= 2) {
        uint8_t addr = p[0], len = p[1];
        for (size_t off = 2; off + 1u + len <= f->n_params; off += 1u + len) {
            fake_servo_t *s = find_servo(p[off]);
            if (s == NULL || s->silent) continue;
            memcpy(s->table + addr, p + off + 1, len);
            if (addr == 30) {
                int k = (int)(s - servo);
                if (goal_log_n[k] < MAX_LOG) goal_log[k][goal_log_n[k]++] = nv_rd16(s->table + 30);
            }
        }
        return;
    }
    fake_servo_t *s = find_servo(f->id);
    if (s == NULL || s->silent) return;
    uint8_t err = s->alert ? NV_DXL1_ERR_OVERLOAD : 0u;
    if (f->inst == NV_DXL_INST_READ && f->n_params == 2 && p[0] + p[1] <= 64) {
        if (s->table[24]) memcpy(s->table + 36, s->table + 30, 2);   /* follows its goal */
        emit(pkt, nv_dxl1_status(pkt, sizeof pkt, s->id, err, s->table + p[0], p[1]));
    } else if (f->inst == NV_DXL_INST_WRITE && f->n_params >= 1) {
        memcpy(s->table + p[0], p + 1, f->n_params - 1u);
        emit(pkt, nv_dxl1_status(pkt, sizeof pkt, s->id, err, NULL, 0));
    }
}

void hal_bus_write(const uint8_t *data, size_t len)
{
    for (size_t k = 0; k < len; k++) {
        if (nv_dxl_rx_feed(&servo_rx, data[k]) != NV_DXL_RX_FRAME) continue;
        if (fake_proto == 1) {
            servo1_handle(&servo_rx.frame);
        } else {
            servo_handle(&servo_rx.frame);
        }
    }
}
size_t hal_bus_read(uint8_t *buf, size_t cap)
{
    size_t n = to_master_n - to_master_pos;
    if (n > cap) n = cap;
    memcpy(buf, to_master + to_master_pos, n);
    to_master_pos += n;
    if (to_master_pos == to_master_n) to_master_pos = to_master_n = 0;
    return n;
}

static void servos_reset(int32_t pos0, int32_t pos1)
{
    memset(servo, 0, sizeof servo);
    servo[0].id = 1;
    servo[1].id = 2;
    nv_le32(servo[0].table + 132, (uint32_t)pos0);
    nv_le32(servo[1].table + 132, (uint32_t)pos1);
    fake_proto = 2;
    nv_dxl_rx_init(&servo_rx, NV_DXL_PROTO_2);
    to_master_n = to_master_pos = 0;
    memset(goal_log_n, 0, sizeof goal_log_n);
}

/* ================================ fake host ================================ */

static nv_app_t app;
static const nv_app_config_t CFG = {.storage_erase_block = 1, .bus_margin_us = 500,
                                    .idle_us = 1000, .upload_while_running = true};
static nv_link_rx_t host_rx;
static uint16_t host_seq;
static bool host_open;

typedef struct reply {
    uint8_t cmd;             /* request | 0x80, or 0xFF */
    uint8_t err;             /* error code for 0xFF */
    uint16_t n;
    uint8_t p[NV_LINK_MAX_PAYLOAD];
} reply_t;

static uint8_t telem[64][NV_LINK_MAX_PAYLOAD];
static uint16_t telem_n[64];
static size_t n_telem;

static void poll_n(int n)
{
    for (int k = 0; k < n; k++) nv_app_poll(&app);
}

/* Decode what the firmware sent; telemetry goes to telem[], the first reply to *r. */
static bool take_reply(reply_t *r)
{
    bool got = false;
    size_t k = 0;
    for (; k < from_fw_n && !got; k++) {
        if (nv_link_rx_feed(&host_rx, from_fw[k]) != NV_LINK_RX_FRAME) continue;
        const nv_link_frame_t *f = &host_rx.frame;
        if (f->cmd == NV_LINK_TELEMETRY_DATA) {
            size_t t = n_telem < 64 ? n_telem++ : 63;
            memcpy(telem[t], f->payload, f->n);
            telem_n[t] = f->n;
            continue;
        }
        r->cmd = f->cmd;
        r->n = f->n;
        memcpy(r->p, f->payload, f->n);
        r->err = f->cmd == NV_LINK_ERROR && f->n ? f->payload[0] : 0;
        got = true;
    }
    memmove(from_fw, from_fw + k, from_fw_n - k);
    from_fw_n -= k;
    return got;
}

static void send_raw(const uint8_t *d, size_t n)
{
    memcpy(to_fw + to_fw_n, d, n);
    to_fw_n += n;
}

/* One request; polls until its reply comes. Returns 0 on success, else the error code. */
static int request(uint8_t cmd, const uint8_t *payload, size_t n, reply_t *r)
{
    uint16_t seq = host_open ? (uint16_t)(host_seq + 1u) : 0u;
    host_open = true;
    host_seq = seq;
    uint8_t wire[NV_LINK_MAX_WIRE];
    size_t m = nv_link_encode(wire, sizeof wire, NV_LINK_VERSION, cmd, seq, payload, n);
    send_raw(wire, m);
    for (int k = 0; k < 50; k++) {
        nv_app_poll(&app);
        if (take_reply(r)) return r->cmd == NV_LINK_ERROR ? r->err : 0;
    }
    return -1;
}

static void drain_telemetry(void)
{
    reply_t r;
    while (take_reply(&r)) {
    }
}

static void boot(void)
{
    nv_app_init(&app, &CFG);
    nv_link_rx_init(&host_rx);
    host_open = false;
    from_fw_n = 0;
    to_fw_n = to_fw_pos = 0;
    n_telem = 0;
}

/* ================================ gait images ================================ */

static void put32(uint8_t *p, uint32_t v) { nv_le32(p, v); }
static uint32_t q16(double v) { return (uint32_t)(int32_t)(v * 65536.0 + (v >= 0 ? 0.5 : -0.5)); }

/* Two joints on servos 1 and 2, a Matsuoka pair each (tau 0.25 s, T 3 s, w 2.5 between the
 * pair, b 2.5, u0 1, h 10 ms), joint ranges [-0.5, 0.5] and [-0.3, 0.6] rad with gain 4 so the
 * targets reach the limits, n_terminals terminals; neuron 0's feed is terminal `term` * c0
 * (PUSH_TERM term, PUSH_CONST 0, MUL). Returns the length (docs/gait_image.md). */
static size_t build_gait_reading(uint8_t *img, const char *name, uint8_t n_terminals,
                                 uint8_t term)
{
    enum { J = 2, N = 4 };
    size_t name_len = strlen(name);
    memset(img, 0, 1024);
    size_t off = 64;
    size_t name_off = off;
    memcpy(img + off, name, name_len);
    off = (off + name_len + 3) & ~(size_t)3;
    size_t servo_off = off;
    img[off] = 1;
    img[off + 1] = 2;
    off += 4;
    size_t cpg_off = off;
    uint8_t *c = img + off;
    for (int i = 0; i < N; i++) {
        put32(c + 4 * i, q16(0.25));
        put32(c + 4 * (N + i), q16(3.0));
    }
    uint8_t *w = c + 4 * 2 * N;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) put32(w + 4 * (i * N + j), (i / 2 == j / 2 && i != j) ? q16(2.5) : 0);
    put32(w + 4 * N * N, q16(2.5));
    put32(w + 4 * N * N + 4, q16(1.0));
    off += 4 * (2 * N + N * N + 2);
    size_t joints_off = off;
    const double lo[J] = {-0.5, -0.3}, hi[J] = {0.5, 0.6};
    for (int j = 0; j < J; j++) {
        put32(img + off, q16(lo[j]));
        put32(img + off + 4, q16(hi[j]));
        put32(img + off + 8, q16(4.0));
        off += 12;
    }
    size_t consts_off = off;
    put32(img + off, q16(0.5));
    put32(img + off + 4, q16(-1.0));
    put32(img + off + 8, q16(2.0));
    put32(img + off + 12, q16(0.125));
    off += 16;
    size_t programs_off = off;
    const uint8_t prog0[] = {0x01, term, 0x02, 0x00, 0x12};
    nv_le16(img + off, sizeof prog0);
    off += 2 * N;
    memcpy(img + off, prog0, sizeof prog0);
    off += sizeof prog0;
    off = (off + 3) & ~(size_t)3;
    size_t total = off + 4;
    memcpy(img, "NVGI", 4);
    nv_le16(img + 4, 1);
    nv_le16(img + 6, 64);
    put32(img + 8, (uint32_t)total);
    put32(img + 12, nv_crc32(0, (const uint8_t *)name, name_len));
    img[16] = J;
    img[17] = n_terminals;
    img[18] = (uint8_t)name_len;
    put32(img + 20, 10000);
    put32(img + 24, (uint32_t)name_off);
    put32(img + 28, (uint32_t)servo_off);
    put32(img + 32, (uint32_t)cpg_off);
    put32(img + 36, (uint32_t)joints_off);
    put32(img + 40, (uint32_t)consts_off);
    put32(img + 44, (uint32_t)programs_off);
    put32(img + off, nv_crc32(0, img, off));
    return total;
}

/* The 2J-terminal gait most tests run: feed 0 reads joint 0's angle. */
static size_t build_gait(uint8_t *img, const char *name) { return build_gait_reading(img, name, 4, 0); }

static reply_t upload_reply;

static int upload(const uint8_t *img, size_t len, uint8_t *slot_out)
{
    reply_t r;
    uint8_t p[NV_LINK_MAX_PAYLOAD];
    put32(p, (uint32_t)len);
    put32(p + 4, nv_crc32(0, img, len));
    int e = request(NV_LINK_UPLOAD_BEGIN, p, 8, &r);
    if (e) return e;
    for (size_t off = 0; off < len; off += 100) {
        size_t m = len - off < 100 ? len - off : 100;
        put32(p, (uint32_t)off);
        memcpy(p + 4, img + off, m);
        e = request(NV_LINK_UPLOAD_CHUNK, p, 4 + m, &r);
        if (e) return e;
    }
    e = request(NV_LINK_UPLOAD_COMMIT, NULL, 0, &r);
    upload_reply = r;
    if (e == 0 && slot_out) *slot_out = r.p[0];
    return e;
}

/* Write img straight into the slot store, past the link server's checks (as a firmware
 * without them, or another firmware version, would have left it), while the gait of slot
 * `running` runs; made bootable too if `bootable`. Returns the slot written. */
static uint8_t seal_raw(const uint8_t *img, size_t len, uint8_t running, bool bootable)
{
    uint8_t k = 0xFF, k2 = 0xFF;
    uint32_t seq;
    NV_CHECK_EQ_INT(nv_slots_begin(&app.slots, (uint32_t)len, nv_crc32(0, img, len), running, &k),
                    NV_SLOTS_OK);
    NV_CHECK_EQ_INT(nv_slots_write(&app.slots, 0, img, len), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(nv_slots_commit(&app.slots, &k2, &seq), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(k2, k);
    if (bootable) NV_CHECK_EQ_INT(nv_slots_activate(&app.slots, k2), NV_SLOTS_OK);
    return k2;
}

/* ================================ servo map ================================ */

/* X series, zero at 2048, max speed 2 rad/s, soft start 1 rad/s; tick limits the gait's joint
 * limits (build_gait: [-0.5, 0.5] and [-0.3, 0.6] rad) at 4096 ticks a turn, rounded outward,
 * as `nervo servo-map set --from-manifest` derives them: the firmware refuses a map wider than
 * the gait (docs/servo_map.md "Limits") */
static size_t build_map(uint8_t *p, uint8_t stop_mode, int8_t dir1)
{
    nv_servo_map_t m;
    memset(&m, 0, sizeof m);
    m.n_joints = 2;
    m.stop_mode = stop_mode;
    m.max_speed_rad_s = (q16_t)q16(2.0);
    m.soft_start_speed_rad_s = (q16_t)q16(1.0);
    m.bus_fail_limit = 3;
    m.watchdog_ms = 100;
    m.return_delay_us = 0;
    const int16_t lo[2] = {1722, dir1 > 0 ? 1852 : 1656}, hi[2] = {2374, dir1 > 0 ? 2440 : 2244};
    for (int j = 0; j < 2; j++) {
        m.joint[j] = (nv_servo_joint_t){.servo_id = (uint8_t)(j + 1), .direction = j ? dir1 : 1,
                                        .proto = 2, .baud_code = 3, .model = 1200,
                                        .zero_ticks = 2048, .min_ticks = lo[j], .max_ticks = hi[j]};
    }
    return nv_servo_map_encode(&m, p, NV_SERVO_MAP_MAX_BYTES);
}

/* ================================ tests ================================ */

static uint8_t gait[1024];
static size_t gait_len;

static void test_conversions(void)
{
    nv_servo_joint_t x = {.servo_id = 1, .direction = 1, .proto = 2, .baud_code = 3,
                          .model = 1200, .zero_ticks = 2048, .min_ticks = 0, .max_ticks = 4095};
    /* a quarter turn is 1024 ticks = pi/2 rad */
    NV_CHECK(abs(nv_servo_ticks_to_rad(&x, 2048 + 1024) - (q16_t)q16(1.5707963)) <= 1);
    NV_CHECK_EQ_INT(nv_servo_rad_to_ticks(&x, (q16_t)q16(1.5707963)), 3072);
    x.direction = -1;
    NV_CHECK(abs(nv_servo_ticks_to_rad(&x, 2048 + 1024) + (q16_t)q16(1.5707963)) <= 1);
    NV_CHECK_EQ_INT(nv_servo_rad_to_ticks(&x, (q16_t)q16(1.5707963)), 1024);
    /* every tick maps back to itself through radians */
    int bad = 0;
    for (int32_t t = 0; t < 4096; t += 7) bad += nv_servo_rad_to_ticks(&x, nv_servo_ticks_to_rad(&x, t)) != t;
    NV_CHECK_EQ_INT(bad, 0);
    /* 100 velocity units = 22.9 rpm = 2.398 rad/s */
    x.direction = 1;
    NV_CHECK(abs(nv_servo_velocity_to_rad_s(&x, 100) - (q16_t)q16(2.3980824)) <= 2);
    /* AX-12A: 512 is the middle, 1024 ticks over 300 degrees; speed bit 10 = clockwise */
    nv_servo_joint_t ax = {.servo_id = 3, .direction = 1, .proto = 1, .baud_code = 3,
                           .model = 12, .zero_ticks = 512, .min_ticks = 0, .max_ticks = 1023};
    /* 204 ticks = 204 * 300 / 1024 = 59.765625 degrees = 1.0431086 rad */
    NV_CHECK(abs(nv_servo_ticks_to_rad(&ax, 512 + 204) - (q16_t)q16(1.0431086)) <= 2);
    uint8_t blk[6] = {0x00, 0x02, 0x0A, 0x04, 0, 0};   /* pos 512, speed 10 clockwise */
    int32_t ticks, vel;
    int16_t load;
    nv_servo_decode_present(&ax, blk, &ticks, &vel, &load);
    NV_CHECK_EQ_INT(ticks, 512);
    NV_CHECK_EQ_INT(vel, -10);
    NV_CHECK_EQ_INT(load, 0);
    /* Present Load (e-manual): 0..1023 counter-clockwise, 1024..2047 clockwise, bits 0-9 the
     * magnitude; clockwise comes out negative, as Present Speed does */
    const struct { uint16_t wire; int16_t want; } loads[] = {
        {100, 100}, {1023, 1023}, {0x400 | 100, -100}, {2047, -1023}, {0x400, 0}, {1, 1},
    };
    for (size_t k = 0; k < sizeof loads / sizeof loads[0]; k++) {
        blk[4] = (uint8_t)(loads[k].wire & 0xFF);
        blk[5] = (uint8_t)(loads[k].wire >> 8);
        nv_servo_decode_present(&ax, blk, &ticks, &vel, &load);
        NV_CHECK_EQ_INT(load, loads[k].want);
        NV_CHECK_EQ_INT(ticks, 512);    /* the neighbours are untouched */
        NV_CHECK_EQ_INT(vel, -10);
    }
    /* the X series' Present Current/Load is two's complement: -7 stays -7 */
    uint8_t xblk[10] = {0xF9, 0xFF, 0, 0, 0, 0, 0x00, 0x08, 0, 0};
    nv_servo_decode_present(&x, xblk, &ticks, &vel, &load);
    NV_CHECK_EQ_INT(load, -7);
    NV_CHECK_EQ_INT(ticks, 2048);
}

/* The load terminal (docs/firmware.md "Units"): load = sat((direction * raw * load_unit_q32 +
 * 2^15) >> 16) N m, with the same load units as sim/world/onboard_terminals.py. The expected values
 * are worked by hand from the datasheet figures in nv_servo_map.c. */
static void test_load_conversion(void)
{
    nv_servo_joint_t x = {.servo_id = 1, .direction = 1, .proto = 2, .baud_code = 3,
                          .model = 1200, .zero_ticks = 2048, .min_ticks = 0, .max_ticks = 4095};
    /* XL330-M288 Present Current, 1 mA: 100 mA of 1470 mA at 0.52 N m = 0.035374 N m */
    NV_CHECK_EQ_INT(nv_servo_model_find(1200)->load_unit_q32, 1519308);
    NV_CHECK_EQ_INT(nv_servo_load_to_nm(&x, 100), 2318);           /* 0.035370 N m in Q16 */
    NV_CHECK_EQ_INT(nv_servo_load_to_nm(&x, -1750), -40570);       /* 1.2 x stall, -0.619 N m */
    NV_CHECK_EQ_INT(nv_servo_load_to_nm(&x, 0), 0);
    NV_CHECK_EQ_INT(nv_servo_load_to_nm(&x, 32767), 759631);       /* the register's extremes */
    NV_CHECK_EQ_INT(nv_servo_load_to_nm(&x, -32768), -759654);
    /* from the wire: the current is two's complement at block offset 0; a mirrored servo */
    uint8_t xblk[10] = {0xF9, 0xFF, 0, 0, 0, 0, 0x00, 0x08, 0, 0};   /* -7 mA */
    int32_t ticks, vel;
    int16_t load;
    x.direction = -1;
    nv_servo_decode_present(&x, xblk, &ticks, &vel, &load);
    NV_CHECK_EQ_INT(nv_servo_load_to_nm(&x, load), 162);           /* +7 mA on the joint */
    /* XL430-W250 Present Load, 0.1 % of 1.4 N m: 100 % is 1.4 N m = 91750.4 in Q16 */
    nv_servo_joint_t w = x;
    w.model = 1060;
    w.direction = 1;
    NV_CHECK_EQ_INT(nv_servo_load_to_nm(&w, 1000), 91750);
    /* AX-12A Present Load: bits 0-9 the magnitude (1023 = 1.5 N m), bit 10 = clockwise */
    nv_servo_joint_t ax = {.servo_id = 3, .direction = 1, .proto = 1, .baud_code = 3,
                           .model = 12, .zero_ticks = 512, .min_ticks = 0, .max_ticks = 1023};
    const struct { uint16_t wire; int8_t dir; q16_t want; } ax_loads[] = {
        {1023, 1, 98304},            /* 1.5 N m counter-clockwise: exactly 1.5 in Q16 */
        {0x400 | 1023, 1, -98304},   /* the same clockwise */
        {0x400 | 100, 1, -9609},     /* -0.146628 N m */
        {0x400 | 100, -1, 9609},     /* mirrored: the joint sees the opposite sign */
        {0x400, 1, 0},               /* clockwise zero */
        {100, 1, 9609},
    };
    for (size_t k = 0; k < sizeof ax_loads / sizeof ax_loads[0]; k++) {
        uint8_t blk[6] = {0x00, 0x02, 0, 0, (uint8_t)(ax_loads[k].wire & 0xFF),
                          (uint8_t)(ax_loads[k].wire >> 8)};
        ax.direction = ax_loads[k].dir;
        nv_servo_decode_present(&ax, blk, &ticks, &vel, &load);
        NV_CHECK_EQ_INT(nv_servo_load_to_nm(&ax, load), ax_loads[k].want);
    }
    /* a model without a datasheet load unit in this firmware reads 0 */
    nv_servo_joint_t xm = x;
    xm.model = 1020;
    NV_CHECK_EQ_INT(nv_servo_model_find(1020)->load_unit_q32, 0);
    NV_CHECK_EQ_INT(nv_servo_load_to_nm(&xm, 500), 0);
}

static void test_servo_map_codec(void)
{
    uint8_t p[NV_SERVO_MAP_MAX_BYTES];
    size_t n = build_map(p, NV_STOP_HOLD, 1);
    nv_servo_map_t m;
    const char *why = NULL;
    NV_CHECK(nv_servo_map_decode(p, n, &m, &why));
    uint8_t q[NV_SERVO_MAP_MAX_BYTES];
    NV_CHECK_EQ_INT(nv_servo_map_encode(&m, q, sizeof q), n);
    NV_CHECK(memcmp(p, q, n) == 0);
    /* each refusal names the field */
    uint8_t b[NV_SERVO_MAP_MAX_BYTES];
    memcpy(b, p, n);
    b[20 + 1] = 0;                                /* direction 0 */
    NV_CHECK(!nv_servo_map_decode(b, n, &m, &why) && strstr(why, "direction"));
    memcpy(b, p, n);
    b[20 + 12] = 1;                               /* joint 1 on servo 1 too */
    NV_CHECK(!nv_servo_map_decode(b, n, &m, &why) && strstr(why, "same servo ID"));
    memcpy(b, p, n);
    nv_le16(b + 20 + 4, 4242);                    /* unknown model */
    NV_CHECK(!nv_servo_map_decode(b, n, &m, &why) && strstr(why, "model"));
    memcpy(b, p, n);
    b[20 + 12 + 3] = 1;                           /* second joint at another baud */
    NV_CHECK(!nv_servo_map_decode(b, n, &m, &why) && strstr(why, "one bus"));
    NV_CHECK(!nv_servo_map_decode(p, n - 1, &m, &why) && strstr(why, "length"));
    /* random payloads (mostly mutations of a good one): never a crash, every refusal has a
     * text, and whatever is accepted encodes to a payload that decodes to the same map */
    uint32_t rng = 12345u, accepted = 0, bad_text = 0, unstable = 0;
    for (int it = 0; it < NV_TEST_ITERS(20000); it++) {
        size_t len = n;
        memcpy(b, p, n);
        int flips = 1 + (int)((rng = rng * 1103515245u + 12345u) >> 16) % 4;
        for (int f = 0; f < flips; f++) {
            rng = rng * 1103515245u + 12345u;
            b[(rng >> 8) % n] = (uint8_t)(rng >> 24);
        }
        if (((rng >> 4) & 7u) == 0) len = (rng >> 12) % sizeof b;
        why = NULL;
        nv_servo_map_t m1, m2;
        if (!nv_servo_map_decode(b, len, &m1, &why)) {
            bad_text += why == NULL || why[0] == '\0';
            continue;
        }
        accepted++;
        uint8_t e[NV_SERVO_MAP_MAX_BYTES];
        size_t k = nv_servo_map_encode(&m1, e, sizeof e);
        unstable += !nv_servo_map_decode(e, k, &m2, &why) || memcmp(&m1, &m2, sizeof m1) != 0;
    }
    NV_CHECK_EQ_INT(bad_text, 0);
    NV_CHECK_EQ_INT(unstable, 0);
    NV_CHECK(accepted > 0);
}

static void fresh_board(void)
{
    memset(storage, 0xFF, sizeof storage);
    servos_reset(2048 + 300, 2048 - 150);   /* inside the tick limits of build_map */
    now_us = 1000;
    boot();
}

/* a fresh board with the servo map set and the gait uploaded and activated */
static void setup_activated(uint8_t stop_mode)
{
    reply_t r;
    uint8_t p[NV_SERVO_MAP_MAX_BYTES];
    fresh_board();
    size_t n = build_map(p, stop_mode, 1);
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_SET, p, n, &r), 0);
    uint8_t slot = 0xFF;
    NV_CHECK_EQ_INT(upload(gait, gait_len, &slot), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
}

static void setup_running(uint8_t stop_mode)
{
    reply_t r;
    setup_activated(stop_mode);
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), 0);
}

static void run_ms(uint32_t ms)
{
    uint32_t end = now_us + ms * 1000u;
    while ((int32_t)(now_us - end) < 0) nv_app_poll(&app);
}

/* The ticks of a START fall on multiples of the control period of the board's clock, however
 * far into a period the host's START arrived: the first within one period of it, none late. */
static void test_ticks_fall_on_the_periods_grid(void)
{
    const uint32_t into_us[] = {0u, 1u, 1234u, 9999u};
    for (size_t i = 0; i < sizeof into_us / sizeof into_us[0]; i++) {
        reply_t r;
        setup_activated(NV_STOP_HOLD);
        /* START is taken at a time into_us[i] past a multiple of the period (10 ms) */
        now_us = 1000000u + into_us[i];
        NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), 0);
        run_ms(300);
        NV_CHECK(app.armed);
        NV_CHECK_EQ_INT(app.overruns, 0);
        NV_CHECK(app.ticks >= 29);
        /* no overrun: the ticks ran at first_us + k * 10 ms, k < ticks */
        uint32_t first_us = app.next_tick_us - app.ticks * 10000u;
        NV_CHECK_EQ_INT(first_us % 10000u, 0);
        /* at or after START (whose probes of the servos take well under 2 ms), within a period */
        NV_CHECK(first_us >= 1000000u + into_us[i]);
        NV_CHECK(first_us < 1000000u + into_us[i] + 10000u + 2000u);
    }
}

static void test_info_and_refusals(void)
{
    reply_t r;
    fresh_board();
    NV_CHECK_EQ_INT(request(NV_LINK_INFO, NULL, 0, &r), 0);
    nv_link_info_t info;
    NV_CHECK(nv_link_info_unpack(r.p, r.n, &info));
    NV_CHECK_EQ_INT(info.run_state, NV_RUN_IDLE);
    NV_CHECK_EQ_INT(info.active_slot, 0xFF);
    NV_CHECK(strcmp(info.board, "test") == 0);
    NV_CHECK_EQ_INT(info.fw_minor, NV_APP_FW_MINOR);
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), NV_LINK_E_STATE);
    NV_CHECK(r.n > 2 && strstr((const char *)r.p + 2, "no gait") != NULL);
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_GET, NULL, 0, &r), NV_LINK_E_STATE);
    uint8_t slot;
    NV_CHECK_EQ_INT(upload(gait, gait_len, &slot), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), NV_LINK_E_STATE);
    NV_CHECK(strstr((const char *)r.p + 2, "servo map") != NULL);
    uint8_t p[NV_SERVO_MAP_MAX_BYTES];
    size_t n = build_map(p, NV_STOP_HOLD, 1);
    p[20] = 7;                                   /* joint 0 on servo 7: not the gait's servo 1 */
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_SET, p, n, &r), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), NV_LINK_E_STATE);
    NV_CHECK(strstr((const char *)r.p + 2, "servo IDs") != NULL);
    p[21] = 0;                                   /* direction 0 */
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_SET, p, n, &r), NV_LINK_E_PAYLOAD);
    n = build_map(p, NV_STOP_HOLD, 1);
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_SET, p, n, &r), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_GET, NULL, 0, &r), 0);
    NV_CHECK(r.n == n && memcmp(r.p, p, n) == 0);
    NV_CHECK_EQ_INT(baud_set, 1000000);
    NV_CHECK_EQ_INT(request(NV_LINK_INFO, NULL, 0, &r), 0);
    NV_CHECK(nv_link_info_unpack(r.p, r.n, &info));
    NV_CHECK_EQ_INT(info.active_slot, slot);
    NV_CHECK_EQ_INT(info.n_joints, 2);
    NV_CHECK_EQ_INT(info.body_name_hash, nv_crc32(0, (const uint8_t *)"biped2", 6));
    /* a power cycle keeps the servo map and the gait */
    boot();
    NV_CHECK(app.map_valid && app.gait_loaded && app.active_slot == slot);
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), 0);
}

/* goal positions in ticks that the servos received, checked against the limits and the speed */
static void check_goal_log(q16_t speed_rad_s, uint32_t period_us, int k, int32_t lo, int32_t hi)
{
    /* speed * period in ticks (4096 per turn), plus one for rounding */
    int32_t max_step = (int32_t)((int64_t)speed_rad_s * period_us / 1000000 * 4096 / 411775) + 1;
    int out = 0, fast = 0;
    for (size_t i = 0; i < goal_log_n[k]; i++) {
        out += goal_log[k][i] < lo || goal_log[k][i] > hi;
        if (i > 0) fast += abs(goal_log[k][i] - goal_log[k][i - 1]) > max_step;
    }
    NV_CHECK_EQ_INT(out, 0);
    NV_CHECK_EQ_INT(fast, 0);
}

static void test_soft_start_and_clamps(void)
{
    reply_t r;
    setup_running(NV_STOP_HOLD);
    NV_CHECK_EQ_INT(app.state, NV_RUN_SOFT_START);
    /* soft start: 1 rad/s from (300, -150) ticks off zero, i.e. 0.46 and -0.23 rad, to the
     * initial pose takes about a second; the oscillators must not have started before */
    run_ms(300);
    NV_CHECK_EQ_INT(app.state, NV_RUN_SOFT_START);
    NV_CHECK(app.armed);
    NV_CHECK_EQ_INT(servo[0].table[64], 1);                 /* torque on */
    NV_CHECK(goal_log_n[0] > 10);
    /* the first goal was the present pose: no jump at torque on */
    NV_CHECK_EQ_INT(goal_log[0][0], 2048 + 300);
    NV_CHECK_EQ_INT(goal_log[1][0], 2048 - 150);
    check_goal_log((q16_t)q16(1.0), 10000, 0, 1722, 2374);
    size_t soft_n = goal_log_n[0];
    run_ms(1500);
    NV_CHECK_EQ_INT(app.state, NV_RUN_RUNNING);
    /* the end of the soft start is the gait's initial pose */
    NV_CHECK(app.ticks > 150);
    run_ms(5000);
    NV_CHECK_EQ_INT(app.state, NV_RUN_RUNNING);
    /* joint 0's range is [-0.5, 0.5] rad = [2048 - 326, 2048 + 326] ticks; joint 1's
     * [-0.3, 0.6] = [2048 - 196, 2048 + 391]; gain 4 drives the targets onto the limits */
    int32_t lo0 = 2048 - 326, hi0 = 2048 + 326;
    int32_t mn = 5000, mx = -5000;
    for (size_t i = soft_n + 150; i < goal_log_n[0]; i++) {
        if (goal_log[0][i] < mn) mn = goal_log[0][i];
        if (goal_log[0][i] > mx) mx = goal_log[0][i];
    }
    NV_CHECK(mn >= lo0 && mx <= hi0);
    NV_CHECK(mx - mn > 200);                                /* it oscillates */
    check_goal_log((q16_t)q16(2.0), 10000, 0, 1722, 2374);
    check_goal_log((q16_t)q16(2.0), 10000, 1, 1852, 2440);
    /* the oscillator moves faster than 2 rad/s at gain 4: the speed clamp is what held it */
    int32_t max_seen = 0;
    for (size_t i = soft_n + 150; i < goal_log_n[0]; i++) {
        int32_t d = abs(goal_log[0][i] - goal_log[0][i - 1]);
        if (d > max_seen) max_seen = d;
    }
    NV_CHECK(max_seen >= 12);   /* 2 rad/s * 10 ms = 13 ticks: the clamp is reached */
    /* telemetry: samples with both joints, and the stream's tick counter grows */
    NV_CHECK_EQ_INT(request(NV_LINK_TELEMETRY, (const uint8_t[]){50, 0}, 2, &r), 0);
    run_ms(200);
    drain_telemetry();
    NV_CHECK(n_telem >= 3);
    NV_CHECK_EQ_INT(telem[0][0], NV_TELEM_SAMPLE);
    NV_CHECK_EQ_INT(telem[0][3], 2);
    NV_CHECK_EQ_INT(telem_n[0], NV_TELEM_SAMPLE_HEADER + 2 * NV_TELEM_SAMPLE_JOINT);
    NV_CHECK(nv_rd32(telem[n_telem - 1] + 4) > nv_rd32(telem[0] + 4));
    int32_t goal0 = (int32_t)nv_rd32(telem[n_telem - 1] + NV_TELEM_SAMPLE_HEADER);
    NV_CHECK(goal0 >= (q16_t)q16(-0.5) && goal0 <= (q16_t)q16(0.5));
    /* STOP with hold: torque stays on, the goal is the last pose read */
    n_telem = 0;
    NV_CHECK_EQ_INT(request(NV_LINK_STOP, NULL, 0, &r), 0);
    NV_CHECK_EQ_INT(app.state, NV_RUN_STOPPED);
    NV_CHECK_EQ_INT(app.stop_reason, NV_STOP_HOST);
    NV_CHECK_EQ_INT(servo[0].table[64], 1);
    NV_CHECK_EQ_INT(rd32(servo[0].table + 116), (uint32_t)app.present_ticks[0]);
    uint32_t t = app.ticks;
    run_ms(100);
    NV_CHECK_EQ_INT(app.ticks, t);                          /* nothing runs once stopped */
    NV_CHECK_EQ_INT(request(NV_LINK_INFO, NULL, 0, &r), 0);
    NV_CHECK_EQ_INT(r.p[4], NV_RUN_STOPPED);
    NV_CHECK_EQ_INT(r.p[5], NV_STOP_HOST);
    /* the stop record says why, in words, once */
    run_ms(100);
    drain_telemetry();
    int stop_records = 0;
    for (size_t i = 0; i < n_telem; i++)
        if (telem[i][0] == NV_TELEM_STOP && telem[i][2] == NV_STOP_HOST &&
            memcmp(telem[i] + 8, "stopped by the host", 19) == 0)
            stop_records++;
    NV_CHECK_EQ_INT(stop_records, 1);
    NV_CHECK(watchdog_kicks > 100);
}

static void test_mirrored_joint(void)
{
    /* joint 1 mirrored: the same gait, its goals reflected about the zero */
    reply_t r;
    fresh_board();
    uint8_t p[NV_SERVO_MAP_MAX_BYTES];
    size_t n = build_map(p, NV_STOP_HOLD, -1);
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_SET, p, n, &r), 0);
    uint8_t slot;
    NV_CHECK_EQ_INT(upload(gait, gait_len, &slot), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), 0);
    run_ms(4000);
    NV_CHECK_EQ_INT(app.state, NV_RUN_RUNNING);
    /* joint 1 in [-0.3, 0.6] rad mirrored: ticks in [2048 - 391, 2048 + 196] */
    int bad = 0;
    for (size_t i = goal_log_n[1] - 100; i < goal_log_n[1]; i++)
        bad += goal_log[1][i] < 2048 - 392 || goal_log[1][i] > 2048 + 197;
    NV_CHECK_EQ_INT(bad, 0);
    NV_CHECK_EQ_INT(app.goal_ticks[1], nv_servo_rad_to_ticks(&app.map.joint[1], app.goal_rad[1]));
    NV_CHECK(app.goal_ticks[1] - 2048 == -(nv_servo_rad_to_ticks(&app.map.joint[0], app.goal_rad[1]) - 2048));
}

static void test_estop(void)
{
    reply_t r;
    setup_running(NV_STOP_HOLD);
    run_ms(500);
    NV_CHECK_EQ_INT(request(NV_LINK_ESTOP, NULL, 0, &r), 0);
    NV_CHECK_EQ_INT(app.state, NV_RUN_ESTOPPED);
    NV_CHECK_EQ_INT(app.stop_reason, NV_STOP_ESTOP);
    /* ESTOP is torque off even when the map says hold */
    NV_CHECK_EQ_INT(servo[0].table[64], 0);
    NV_CHECK_EQ_INT(servo[1].table[64], 0);
    /* START again after an ESTOP begins with a new soft start */
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), 0);
    NV_CHECK_EQ_INT(app.state, NV_RUN_SOFT_START);
    NV_CHECK_EQ_INT(app.stop_reason, NV_STOP_NONE);
}

static void test_servo_alert(void)
{
    reply_t r;
    setup_running(NV_STOP_TORQUE_OFF);
    run_ms(500);
    NV_CHECK(app.armed);
    servo[1].alert = true;
    run_ms(50);
    NV_CHECK_EQ_INT(app.state, NV_RUN_STOPPED);
    NV_CHECK_EQ_INT(app.stop_reason, NV_STOP_SERVO_ALERT);
    NV_CHECK_EQ_INT(app.stop_servo_id, 2);
    NV_CHECK(app.stop_error_byte & NV_DXL2_ERR_ALERT);
    NV_CHECK(strstr(app.stop_text, "servo ID 2") != NULL);
    /* the map says torque off for faults */
    NV_CHECK_EQ_INT(servo[0].table[64], 0);
    NV_CHECK_EQ_INT(request(NV_LINK_INFO, NULL, 0, &r), 0);
    NV_CHECK_EQ_INT(r.p[5], NV_STOP_SERVO_ALERT);
}

static void test_bus_silent(void)
{
    setup_running(NV_STOP_HOLD);
    run_ms(300);
    uint32_t t = app.ticks;
    servo[0].silent = true;
    /* two failed reads are ridden out (last values stand in), the third stops */
    run_ms(20);
    NV_CHECK(app.ticks >= t + 2);
    NV_CHECK_EQ_INT(app.state, NV_RUN_SOFT_START);
    run_ms(100);
    NV_CHECK_EQ_INT(app.state, NV_RUN_STOPPED);
    NV_CHECK_EQ_INT(app.stop_reason, NV_STOP_BUS_SILENT);
    NV_CHECK_EQ_INT(app.stop_servo_id, 1);
    /* hold: the servo that still answers got its present pose as goal, torque on */
    NV_CHECK_EQ_INT(servo[1].table[64], 1);
    NV_CHECK_EQ_INT(rd32(servo[1].table + 116), rd32(servo[1].table + 132));
}

static void test_watchdog(void)
{
    setup_running(NV_STOP_HOLD);
    run_ms(300);
    NV_CHECK_EQ_INT(app.state, NV_RUN_SOFT_START);
    now_us += 250000;   /* the loop was stalled 250 ms (watchdog 100 ms) */
    poll_n(2);
    NV_CHECK_EQ_INT(app.state, NV_RUN_STOPPED);
    NV_CHECK_EQ_INT(app.stop_reason, NV_STOP_WATCHDOG);
    /* a short stall is an overrun, not a stop */
    reply_t r;
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), 0);
    run_ms(100);
    now_us += 30000;
    run_ms(50);
    NV_CHECK_EQ_INT(app.state, NV_RUN_SOFT_START);
    NV_CHECK(app.overruns >= 1);
}

static void test_no_fast_servo(void)
{
    setup_running(NV_STOP_HOLD);
    servo[1].no_fast = true;    /* answers Sync Read only */
    run_ms(2000);
    NV_CHECK(app.state == NV_RUN_SOFT_START || app.state == NV_RUN_RUNNING);
    NV_CHECK(app.ticks > 150);
    NV_CHECK_EQ_INT(app.present_ticks[1], (int32_t)rd32(servo[1].table + 132));
}

static void test_corrupt_upload_while_running(void)
{
    reply_t r;
    setup_running(NV_STOP_HOLD);
    run_ms(2000);
    NV_CHECK_EQ_INT(app.state, NV_RUN_RUNNING);
    uint8_t slot0 = app.active_slot;
    uint32_t t0 = app.ticks;
    /* a byte changed after the gait's CRC was computed, with a slot CRC that matches the bad
     * bytes (as if the host computed it over a damaged file): the slot layer accepts it, the
     * gait verifier must refuse it */
    uint8_t bad[1024];
    memcpy(bad, gait, gait_len);
    bad[100] ^= 0x40;
    NV_CHECK_EQ_INT(upload(bad, gait_len, NULL), NV_LINK_E_IMAGE);
    NV_CHECK(strstr((const char *)upload_reply.p + 2, "CRC-32 mismatch") != NULL);
    NV_CHECK_EQ_INT(app.state, NV_RUN_RUNNING);
    NV_CHECK_EQ_INT(app.active_slot, slot0);
    /* an image of another format version: refused with its own text */
    memcpy(bad, gait, gait_len);
    bad[4] = 9;
    nv_le32(bad + gait_len - 4, nv_crc32(0, bad, gait_len - 4));
    uint8_t p[8];
    put32(p, (uint32_t)gait_len);
    put32(p + 4, nv_crc32(0, bad, gait_len));
    NV_CHECK_EQ_INT(request(NV_LINK_UPLOAD_BEGIN, p, 8, &r), 0);
    for (size_t off = 0; off < gait_len; off += 200) {
        uint8_t c[204];
        size_t m = gait_len - off < 200 ? gait_len - off : 200;
        put32(c, (uint32_t)off);
        memcpy(c + 4, bad + off, m);
        NV_CHECK_EQ_INT(request(NV_LINK_UPLOAD_CHUNK, c, 4 + m, &r), 0);
    }
    NV_CHECK_EQ_INT(request(NV_LINK_UPLOAD_COMMIT, NULL, 0, &r), NV_LINK_E_IMAGE);
    NV_CHECK(strstr((const char *)r.p + 2, "version 9") != NULL);
    /* bad bytes on the line: an error reply each, the gait runs on */
    static const uint8_t junk[] = {0x05, 0x4E, 0x4C, 0x01, 0x01, 0x00, 0x11, 0x22, 0x00,
                                   0x03, 0x99, 0x98, 0x00, 0xFF, 0xFE, 0x00};
    send_raw(junk, sizeof junk);
    int errors = 0;
    for (int k = 0; k < 20; k++) {
        nv_app_poll(&app);
        while (take_reply(&r)) errors += r.cmd == NV_LINK_ERROR;
    }
    NV_CHECK(errors >= 2);
    run_ms(200);
    NV_CHECK_EQ_INT(app.state, NV_RUN_RUNNING);
    NV_CHECK(app.ticks > t0 + 20);
    /* ACTIVATE while running is refused; a good upload while running is fine */
    uint8_t s2;
    NV_CHECK_EQ_INT(upload(gait, gait_len, &s2), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &s2, 1, &r), NV_LINK_E_BUSY);
    NV_CHECK_EQ_INT(app.state, NV_RUN_RUNNING);
    NV_CHECK_EQ_INT(app.active_slot, slot0);
}

/* Bug: the app allowed uploads while running through the one busy() callback, so the server
 * went on to nv_slots_activate before the app refused ACTIVATE: the refused slot had already
 * become the boot slot. Then (the second bug) UPLOAD_COMMIT itself made the upload the boot
 * slot, with ACTIVATE refused (BUSY), a second upload during the same run overwrote the slot
 * the running gait came from, INFO named the new image as active, and a reset booted a gait
 * nobody activated. Now only ACTIVATE changes the boot slot, uploads never write the running
 * gait's slot, and INFO tells the running gait, the boot slot and each slot's state apart. */
static void test_refused_activate_while_running_keeps_the_boot_slot(void)
{
    reply_t r;
    setup_running(NV_STOP_HOLD);
    run_ms(500);
    NV_CHECK(app.state == NV_RUN_SOFT_START || app.state == NV_RUN_RUNNING);
    uint8_t slot_a = app.active_slot;
    const uint32_t crc_a = rd32(gait + gait_len - 4);
    /* a second gait (same servos), uploaded while running: stored, not the boot gait */
    static uint8_t other[1024], third[1024];
    size_t other_len = build_gait(other, "other7");
    size_t third_len = build_gait(third, "third9");
    uint8_t slot_b = 0xFF;
    NV_CHECK_EQ_INT(upload(other, other_len, &slot_b), 0);
    NV_CHECK(slot_b != slot_a && slot_b != 0xFF);
    NV_CHECK_EQ_INT(nv_slots_pick(&app.slots, NV_SLOTS_NONE), slot_a);
    /* ACTIVATE while running: refused, nothing changes */
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot_b, 1, &r), NV_LINK_E_BUSY);
    NV_CHECK(strstr((const char *)r.p + 2, "STOP") != NULL);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot_a, 1, &r), NV_LINK_E_BUSY);
    NV_CHECK(app.state == NV_RUN_SOFT_START || app.state == NV_RUN_RUNNING);
    NV_CHECK_EQ_INT(nv_slots_pick(&app.slots, NV_SLOTS_NONE), slot_a);
    /* a second upload during the same run goes to slot_b again, never to the running slot */
    uint8_t slot_c = 0xFF;
    NV_CHECK_EQ_INT(upload(third, third_len, &slot_c), 0);
    NV_CHECK_EQ_INT(slot_c, slot_b);
    NV_CHECK_EQ_INT(nv_slots_pick(&app.slots, NV_SLOTS_NONE), slot_a);
    /* INFO: the running gait, the boot slot and every slot as they are */
    NV_CHECK_EQ_INT(request(NV_LINK_INFO, NULL, 0, &r), 0);
    nv_link_info_t info;
    NV_CHECK(nv_link_info_unpack(r.p, r.n, &info));
    NV_CHECK_EQ_INT(info.active_slot, slot_a);
    NV_CHECK_EQ_INT(info.active_crc, crc_a);
    NV_CHECK_EQ_INT(info.boot_slot, slot_a);
    NV_CHECK_EQ_INT(info.slot[slot_a].crc, crc_a);
    NV_CHECK_EQ_INT(info.slot[slot_a].state, NV_LINK_SLOT_BOOTABLE);
    NV_CHECK_EQ_INT(info.slot[slot_b].crc, rd32(third + third_len - 4));
    NV_CHECK_EQ_INT(info.slot[slot_b].state, NV_LINK_SLOT_STORED);
    NV_CHECK(info.slot[slot_a].crc != info.slot[slot_b].crc);
    /* power cycle on the same storage: the gait that was activated boots */
    boot();
    NV_CHECK(app.gait_loaded);
    NV_CHECK_EQ_INT(app.active_slot, slot_a);
    NV_CHECK_EQ_INT(app.body.name_hash, nv_crc32(0, (const uint8_t *)"biped2", 6));
    /* stopped, ACTIVATE makes the stored gait the running and the boot gait */
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot_b, 1, &r), 0);
    NV_CHECK_EQ_INT(app.active_slot, slot_b);
    NV_CHECK_EQ_INT(nv_slots_pick(&app.slots, NV_SLOTS_NONE), slot_b);
    NV_CHECK_EQ_INT(app.body.name_hash, nv_crc32(0, (const uint8_t *)"third9", 6));
}

/* Bug: the firmware never checked a gait's body signature against its servo map: a biped gait
 * sent raw, bypassing the host's check, was committed as the quadruped's boot gait. Now a gait
 * whose joint count or servo IDs differ from the map's is refused at UPLOAD_COMMIT, ACTIVATE
 * and boot, naming the joint; so is a map for the loaded gait wider than its joint limits. */
static void test_gait_for_another_body_is_refused(void)
{
    reply_t r;
    setup_running(NV_STOP_HOLD);
    NV_CHECK_EQ_INT(request(NV_LINK_STOP, NULL, 0, &r), 0);
    uint8_t slot_a = app.active_slot;
    static uint8_t other[1024];
    size_t other_len = build_gait(other, "quad9");
    /* joint 1 on servo 9: the servo IDs section is 4 bytes after the name */
    size_t servo_off = rd32(other + 28);
    other[servo_off + 1] = 9;
    put32(other + other_len - 4, nv_crc32(0, other, other_len - 4));
    uint8_t s = 0xFF;
    NV_CHECK_EQ_INT(upload(other, other_len, &s), NV_LINK_E_IMAGE);
    NV_CHECK(strstr((const char *)upload_reply.p + 2, "servo IDs at joint 1") != NULL);
    NV_CHECK(strstr((const char *)upload_reply.p + 2, "(map 2, gait 9)") != NULL);
    NV_CHECK_EQ_INT(app.active_slot, slot_a);
    /* sealed raw into the other slot and made bootable (as a firmware without this check did):
     * ACTIVATE refuses it, and boot falls back to the gait that fits */
    uint8_t k2 = seal_raw(other, other_len, slot_a, false);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &k2, 1, &r), NV_LINK_E_IMAGE);
    NV_CHECK(strstr((const char *)r.p + 2, "servo IDs at joint 1") != NULL);
    NV_CHECK_EQ_INT(nv_slots_pick(&app.slots, NV_SLOTS_NONE), slot_a);
    NV_CHECK_EQ_INT(nv_slots_activate(&app.slots, k2), NV_SLOTS_OK);
    boot();
    NV_CHECK(app.gait_loaded);
    NV_CHECK_EQ_INT(app.active_slot, slot_a);
    NV_CHECK_EQ_INT(app.load_err, NV_GAIT_ERR_BODY);
    /* a map wider than the loaded gait's joint limits is refused, naming the joint */
    uint8_t p[NV_SERVO_MAP_MAX_BYTES];
    size_t n = build_map(p, NV_STOP_HOLD, 1);
    nv_le16(p + 20 + 12 + 8, 1000);                /* joint 1 min_ticks 1000 < 1852 */
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_SET, p, n, &r), NV_LINK_E_PAYLOAD);
    NV_CHECK(strstr((const char *)r.p + 2, "servo map joint 1 (servo ID 2): tick limits 1000..2440 "
                                              "lie outside the gait's joint limits, 1852..2439 ticks") != NULL);
    /* and one outside the servo model's range whatever the gait, naming the joint */
    nv_le16(p + 20 + 8, (uint16_t)-30000);
    nv_le16(p + 20 + 10, 30000);
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_SET, p, n, &r), NV_LINK_E_PAYLOAD);
    NV_CHECK(strstr((const char *)r.p + 2, "range 0..4095 (joint 0, servo ID 1)") != NULL);
    NV_CHECK_EQ_INT(app.map.joint[0].min_ticks, 1722);   /* the stored map stays */
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), 0);
}

/* Bug: INFO carries the stop reason's code only. STATUS adds the text (and the servo). */
static void test_status_gives_the_stop_text(void)
{
    reply_t r;
    fresh_board();
    NV_CHECK_EQ_INT(request(NV_LINK_STATUS, NULL, 0, &r), 0);
    NV_CHECK_EQ_INT(r.cmd, NV_LINK_STATUS | NV_LINK_REPLY);
    NV_CHECK(r.n >= 8 && r.p[0] == NV_RUN_IDLE && r.p[1] == NV_STOP_NONE && r.p[2] == 0xFF);
    NV_CHECK(r.n - 8 == strlen("not stopped") && memcmp(r.p + 8, "not stopped", r.n - 8u) == 0);
    NV_CHECK_EQ_INT(request(NV_LINK_STATUS, (const uint8_t *)"x", 1, &r), NV_LINK_E_PAYLOAD);
    setup_running(NV_STOP_HOLD);
    run_ms(300);
    servo[0].alert = true;
    run_ms(50);
    NV_CHECK_EQ_INT(app.stop_reason, NV_STOP_SERVO_ALERT);
    drain_telemetry();
    NV_CHECK_EQ_INT(request(NV_LINK_STATUS, NULL, 0, &r), 0);
    NV_CHECK_EQ_INT(r.p[0], NV_RUN_STOPPED);
    NV_CHECK_EQ_INT(r.p[1], NV_STOP_SERVO_ALERT);
    NV_CHECK_EQ_INT(r.p[2], 1);
    NV_CHECK_EQ_INT(rd32(r.p + 4), app.ticks);
    char text[NV_LINK_MAX_PAYLOAD];
    memcpy(text, r.p + 8, r.n - 8u);
    text[r.n - 8u] = '\0';
    NV_CHECK(strstr(text, "hardware error") != NULL && strstr(text, "servo ID 1") != NULL);
    servo[0].alert = false;
}

static void test_boot_fallback(void)
{
    reply_t r;
    fresh_board();
    uint8_t slot;
    NV_CHECK_EQ_INT(upload(gait, gait_len, &slot), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
    /* write a bad gait straight into the other slot, sealed with a good slot CRC and a newer
     * sequence: only nv_gait_load can tell */
    uint8_t bad[1024];
    memcpy(bad, gait, gait_len);
    bad[gait_len - 1] ^= 1;                     /* the gait's own CRC */
    uint8_t s2 = seal_raw(bad, gait_len, NV_SLOTS_NONE, true);
    NV_CHECK(s2 != slot);
    boot();
    NV_CHECK(app.gait_loaded);
    NV_CHECK_EQ_INT(app.active_slot, slot);
    NV_CHECK_EQ_INT(app.load_err, NV_GAIT_ERR_CRC);   /* the newest slot was tried and refused */
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &s2, 1, &r), NV_LINK_E_IMAGE);
    NV_CHECK(strstr((const char *)r.p + 2, "CRC") != NULL);
    NV_CHECK_EQ_INT(app.active_slot, slot);
}

/* Bug: ACTIVATE of the slot that is already the boot slot (and runs) was refused with a bare
 * STATE error after an upload had been begun and never committed (a cable pulled, a host that
 * gave up): nv_slots_activate refused every slot while an upload was open. */
static void test_activate_the_boot_slot_after_an_abandoned_upload(void)
{
    reply_t r;
    fresh_board();
    uint8_t slot = 0xFF;
    NV_CHECK_EQ_INT(upload(gait, gait_len, &slot), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);     /* again: idempotent */
    NV_CHECK_EQ_INT(r.p[0], slot);
    /* a second gait's upload stops after its first chunk */
    static uint8_t other[1024];
    size_t other_len = build_gait(other, "other7");
    uint8_t p[NV_LINK_MAX_PAYLOAD];
    put32(p, (uint32_t)other_len);
    put32(p + 4, nv_crc32(0, other, other_len));
    NV_CHECK_EQ_INT(request(NV_LINK_UPLOAD_BEGIN, p, 8, &r), 0);
    NV_CHECK(r.p[2] != slot);
    put32(p, 0);
    memcpy(p + 4, other, 100);
    NV_CHECK_EQ_INT(request(NV_LINK_UPLOAD_CHUNK, p, 104, &r), 0);
    /* the running, booting gait can still be activated */
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
    NV_CHECK_EQ_INT(r.cmd, NV_LINK_ACTIVATE | NV_LINK_REPLY);
    NV_CHECK_EQ_INT(app.active_slot, slot);
    NV_CHECK_EQ_INT(nv_slots_pick(&app.slots, NV_SLOTS_NONE), slot);
    /* the half-written slot is not a gait */
    uint8_t half = slot == 0 ? 1u : 0u;
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &half, 1, &r), NV_LINK_E_STATE);
    NV_CHECK(r.n > 2 && strstr((const char *)r.p + 2, "no valid gait") != NULL);
    /* a fresh upload of the second gait goes through, then back to the first and again */
    uint8_t s2 = 0xFF;
    NV_CHECK_EQ_INT(upload(other, other_len, &s2), 0);
    NV_CHECK_EQ_INT(s2, half);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &s2, 1, &r), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
    NV_CHECK_EQ_INT(app.active_slot, slot);
    NV_CHECK_EQ_INT(app.body.name_hash, nv_crc32(0, (const uint8_t *)"biped2", 6));
    boot();
    NV_CHECK_EQ_INT(app.active_slot, slot);
}

/* Bug: the link server makes the slot the boot slot before the app verifies its gait, so a
 * valid slot whose gait nv_gait_load refuses (sealed by another firmware version, here a bad
 * image sealed directly) stayed the boot slot after ACTIVATE was refused. Boot fell back to the
 * other slot, and the next upload, aimed at the slot that is not the newest, overwrote the
 * running gait's slot: a cut in it left no gait to boot. */
static void test_refused_activate_keeps_the_boot_slot(void)
{
    reply_t r;
    fresh_board();
    uint8_t good = 0xFF;
    NV_CHECK_EQ_INT(upload(gait, gait_len, &good), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &good, 1, &r), 0);
    uint8_t bad[1024];
    memcpy(bad, gait, gait_len);
    bad[gait_len - 1] ^= 1;                     /* the gait's own CRC */
    uint8_t b = seal_raw(bad, gait_len, NV_SLOTS_NONE, true);
    NV_CHECK(b != good);
    /* roll back to the good gait: it is the boot slot again */
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &good, 1, &r), 0);
    NV_CHECK_EQ_INT(nv_slots_pick(&app.slots, NV_SLOTS_NONE), good);
    /* ACTIVATE of the bad slot: refused, and the boot slot is still the good one */
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &b, 1, &r), NV_LINK_E_IMAGE);
    NV_CHECK(strstr((const char *)r.p + 2, "CRC") != NULL);
    NV_CHECK_EQ_INT(app.active_slot, good);
    NV_CHECK_EQ_INT(nv_slots_pick(&app.slots, NV_SLOTS_NONE), good);
    boot();
    NV_CHECK_EQ_INT(app.active_slot, good);
    NV_CHECK_EQ_INT(app.load_err, NV_GAIT_OK);       /* the good slot booted first time */
    /* the next upload goes over the refused slot, never over the running gait's */
    static uint8_t other[1024];
    size_t other_len = build_gait(other, "other7");
    uint8_t s3 = 0xFF;
    NV_CHECK_EQ_INT(upload(other, other_len, &s3), 0);
    NV_CHECK_EQ_INT(s3, b);
    NV_CHECK_EQ_INT(request(NV_LINK_INFO, NULL, 0, &r), 0);
    nv_link_info_t info;
    NV_CHECK(nv_link_info_unpack(r.p, r.n, &info));
    NV_CHECK(info.slot[good].valid);
    NV_CHECK_EQ_INT(info.slot[good].crc, rd32(gait + gait_len - 4));
}

/* Bug (issue: load terminals on the firmware): nv_app_start refused every gait reading more
 * than 2J terminals, so a gait evolved with the loads (nervo evolve-servo --loads, 3J
 * terminals) could not run on the board. Now the tick builds terminals 2J..3J-1 from each
 * servo's Present Current/Load; 3J + the IMU's 4 (or 2J + 4) is still refused, by name. */
static void test_a_gait_that_reads_the_loads_runs(void)
{
    reply_t r;
    static uint8_t g[1024];
    uint8_t p[NV_SERVO_MAP_MAX_BYTES];
    /* 3J = 6 terminals, neuron 0 fed by joint 0's load (terminal 4) */
    size_t g_len = build_gait_reading(g, "biped2", 6, 4);
    fresh_board();
    size_t n = build_map(p, NV_STOP_HOLD, -1);      /* joint 1 mirrored */
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_SET, p, n, &r), 0);
    uint8_t slot = 0xFF;
    NV_CHECK_EQ_INT(upload(g, g_len, &slot), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
    NV_CHECK_EQ_INT(app.ctrl.n_terminals, 6);
    nv_le16(servo[0].table + 126, (uint16_t)-300);   /* Present Current -300 mA */
    nv_le16(servo[1].table + 126, 420);
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), 0);
    run_ms(4000);
    NV_CHECK_EQ_INT(app.state, NV_RUN_RUNNING);
    /* -300 mA * 0.52 / 1470 N m = -0.106122 N m; joint 1 is mirrored: -(420 mA) */
    NV_CHECK_EQ_INT(app.terminals[4], -6955);
    NV_CHECK_EQ_INT(app.terminals[5], -9737);
    NV_CHECK_EQ_INT(app.terminals[4], nv_servo_load_to_nm(&app.map.joint[0], -300));
    /* the angle and velocity terminals are where they were */
    NV_CHECK_EQ_INT(app.terminals[0], app.present_rad[0]);
    NV_CHECK_EQ_INT(app.terminals[3], app.present_rad_s[1]);
    /* the load reaches the network: neuron 0's feed is load * c0 = -0.106 * 0.5 N m */
    NV_CHECK_EQ_INT(app.ctrl.feed[0], nv_q16_mul(-6955, (q16_t)q16(0.5)));
    NV_CHECK_EQ_INT(request(NV_LINK_STOP, NULL, 0, &r), 0);

    /* a count that is no onboard set (5, 7, 9, 11): refused with the sets there are */
    const uint8_t refused[] = {5, 7, 9, 11};
    for (size_t k = 0; k < sizeof refused; k++) {
        g_len = build_gait_reading(g, "biped2", refused[k], 0);
        NV_CHECK_EQ_INT(upload(g, g_len, &slot), 0);
        NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
        NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), NV_LINK_E_STATE);
        char text[NV_LINK_MAX_PAYLOAD + 1], want[32];
        memcpy(text, r.p + 2, r.n - 2u);
        text[r.n - 2u] = '\0';
        NV_CHECK(strstr(text, "angle, velocity and load") != NULL && strstr(text, "IMU") != NULL);
        memcpy(want, "reads 1 terminals", 18);
        want[6] = (char)('0' + refused[k] % 10);
        if (refused[k] >= 10) memcpy(want, "reads 11 terminals", 19);
        NV_CHECK(strstr(text, want) != NULL);
        NV_CHECK(strstr(text, "(4, 6, 8 or 10)") != NULL);
    }
    /* 3J + 4 (loads and the IMU) and 2J + 4 (the IMU alone) on a board without an IMU:
     * refused, saying so */
    const uint8_t imu_sets[] = {10, 8};
    for (size_t k = 0; k < sizeof imu_sets; k++) {
        g_len = build_gait_reading(g, "biped2", imu_sets[k], 0);
        NV_CHECK_EQ_INT(upload(g, g_len, &slot), 0);
        NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
        NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), NV_LINK_E_STATE);
        char text[NV_LINK_MAX_PAYLOAD + 1];
        memcpy(text, r.p + 2, r.n - 2u);
        text[r.n - 2u] = '\0';
        NV_CHECK(strstr(text, "(test) has no IMU") != NULL &&
                 strstr(text, "angle, velocity and load") != NULL);
        NV_CHECK(strstr(text, imu_sets[k] == 10 ? "reads 10 terminals" : "reads 8 terminals")
                 != NULL);
    }
    /* 3J on a servo model without a load unit here (XM430-W350): refused, naming the joint */
    g_len = build_gait_reading(g, "biped2", 6, 4);
    NV_CHECK_EQ_INT(upload(g, g_len, &slot), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
    n = build_map(p, NV_STOP_HOLD, 1);
    nv_le16(p + 20 + 12 + 4, 1020);                 /* joint 1 an XM430-W350 */
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_SET, p, n, &r), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), NV_LINK_E_STATE);
    NV_CHECK(strstr((const char *)r.p + 2, "no load unit") != NULL &&
             strstr((const char *)r.p + 2, "joint 1") != NULL);
    /* ... where the same servos run a 2J gait */
    g_len = build_gait_reading(g, "biped2", 4, 0);
    NV_CHECK_EQ_INT(upload(g, g_len, &slot), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), 0);
}

/* The IMU terminals (BNO055 units, 1/16 degree and degree/s) in Q16 rad: the values of
 * sim/world/onboard_terminals.py (raw * DEG16_Q32 + 2^15) >> 16, worked out by hand from
 * DEG16_Q32 = round(pi / 180 / 16 * 2^32) = 4685083. */
static void test_imu_conversion(void)
{
    NV_CHECK_EQ_INT(NV_IMU_DEG16_Q32, 4685083);
    NV_CHECK_EQ_INT(nv_imu_deg16_to_q16(0), 0);
    NV_CHECK_EQ_INT(nv_imu_deg16_to_q16(1), 71);
    NV_CHECK_EQ_INT(nv_imu_deg16_to_q16(-1), -71);
    NV_CHECK_EQ_INT(nv_imu_deg16_to_q16(160), 11438);      /* 10 degrees = 0.174533 rad */
    NV_CHECK_EQ_INT(nv_imu_deg16_to_q16(-80), -5719);
    NV_CHECK_EQ_INT(nv_imu_deg16_to_q16(32767), 2342470);  /* the register's ends */
    NV_CHECK_EQ_INT(nv_imu_deg16_to_q16(-32768), -2342541);
}

static void start_gait_reading(uint8_t n_terminals, uint8_t term, int8_t dir1)
{
    reply_t r;
    static uint8_t g[1024];
    uint8_t p[NV_SERVO_MAP_MAX_BYTES];
    size_t g_len = build_gait_reading(g, "biped2", n_terminals, term);
    fresh_board();
    size_t n = build_map(p, NV_STOP_HOLD, dir1);
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_SET, p, n, &r), 0);
    uint8_t slot = 0xFF;
    NV_CHECK_EQ_INT(upload(g, g_len, &slot), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), 0);
}

/* Issue (IMU terminals on the firmware): nv_app_start refused every gait evolved with --imu.
 * On a board with an IMU, 2J + 4 and 3J + 4 run: the tick reads the IMU once after the servos
 * and puts pitch, roll, pitch rate and roll rate after the velocities (or the loads); a failed
 * read holds the last good values, bus_fail_limit (3) failures in a row stop the loop. */
static void test_a_gait_that_reads_the_imu_runs(void)
{
    fake_imu_fitted = true;
    fake_imu_ok = true;
    const int16_t v0[4] = {160, -80, 320, -16};
    memcpy(fake_imu_deg16, v0, sizeof v0);
    /* 2J + 4 = 8: neuron 0 fed by the pitch (terminal 4); joint 1 mirrored, which the IMU
     * terminals do not see */
    fake_imu_reads = 0;
    start_gait_reading(8, 4, -1);
    NV_CHECK(app.imu_used);
    NV_CHECK_EQ_INT(app.imu_base, 4);
    run_ms(4000);
    NV_CHECK_EQ_INT(app.state, NV_RUN_RUNNING);
    /* one read per tick, soft start included */
    NV_CHECK_EQ_INT(fake_imu_reads, app.ticks);
    NV_CHECK_EQ_INT(app.terminals[4], 11438);
    NV_CHECK_EQ_INT(app.terminals[5], -5719);
    NV_CHECK_EQ_INT(app.terminals[6], 22876);
    NV_CHECK_EQ_INT(app.terminals[7], -1144);
    NV_CHECK_EQ_INT(app.terminals[0], app.present_rad[0]);
    NV_CHECK_EQ_INT(app.terminals[3], app.present_rad_s[1]);
    /* the pitch reaches the network: feed 0 = pitch * c0 */
    NV_CHECK_EQ_INT(app.ctrl.feed[0], nv_q16_mul(11438, (q16_t)q16(0.5)));

    /* failed reads: the last good values stand in, and the loop runs on ... */
    fake_imu_ok = false;
    fake_imu_deg16[0] = 1600;
    uint32_t t = app.ticks;
    while (app.ticks < t + 2u && app.state == NV_RUN_RUNNING) nv_app_poll(&app);
    NV_CHECK_EQ_INT(app.state, NV_RUN_RUNNING);
    NV_CHECK_EQ_INT(app.imu_fail_run, 2);
    NV_CHECK_EQ_INT(app.terminals[4], 11438);
    /* ... a good read in between starts the count again ... */
    fake_imu_ok = true;
    t = app.ticks;
    while (app.ticks < t + 1u) nv_app_poll(&app);
    NV_CHECK_EQ_INT(app.imu_fail_run, 0);
    NV_CHECK_EQ_INT(app.imu_fails, 2);
    NV_CHECK_EQ_INT(app.terminals[4], nv_imu_deg16_to_q16(1600));
    /* the telemetry carries the IMU record after each sample: the held reading and the counts */
    reply_t tr;
    n_telem = 0;
    NV_CHECK_EQ_INT(request(NV_LINK_TELEMETRY, (const uint8_t[]){20, 0}, 2, &tr), 0);
    fake_imu_ok = false;
    t = app.ticks;
    while (app.ticks < t + 1u) nv_app_poll(&app);
    poll_n(20);
    drain_telemetry();
    NV_CHECK_EQ_INT(request(NV_LINK_TELEMETRY, (const uint8_t[]){0, 0}, 2, &tr), 0);
    size_t imu_rec = 64;
    for (size_t i = 0; i < n_telem; i++)
        if (telem[i][0] == NV_TELEM_IMU) imu_rec = i;
    NV_CHECK(imu_rec < n_telem && imu_rec > 0 && telem[imu_rec - 1][0] == NV_TELEM_SAMPLE);
    if (imu_rec < n_telem) {
        const uint8_t *q = telem[imu_rec];
        NV_CHECK_EQ_INT(telem_n[imu_rec], NV_TELEM_IMU_BYTES);
        NV_CHECK_EQ_INT((int16_t)nv_rd16(q + 8), 1600);
        NV_CHECK_EQ_INT((int16_t)nv_rd16(q + 10), -80);
        NV_CHECK_EQ_INT((int16_t)nv_rd16(q + 14), -16);
        /* the failures since START: the 2 earlier ones, then this run */
        NV_CHECK(nv_rd16(q + 20) >= 1);
        NV_CHECK_EQ_INT(nv_rd32(q + 16), 2u + nv_rd16(q + 20));
    }
    /* ... and bus_fail_limit in a row stop it, holding the pose, naming the IMU */
    run_ms(100);
    NV_CHECK_EQ_INT(app.state, NV_RUN_STOPPED);
    NV_CHECK_EQ_INT(app.stop_reason, NV_STOP_IMU_SILENT);
    NV_CHECK_EQ_INT(app.stop_servo_id, 0xFF);
    NV_CHECK_EQ_INT(app.imu_fails, 5);
    n_telem = 0;
    NV_CHECK(strstr(app.stop_text, "IMU") != NULL);
    NV_CHECK_EQ_INT(servo[0].table[64], 1);
    NV_CHECK_EQ_INT(rd32(servo[0].table + 116), rd32(servo[0].table + 132));
    reply_t r;
    NV_CHECK_EQ_INT(request(NV_LINK_STATUS, NULL, 0, &r), 0);
    NV_CHECK_EQ_INT(r.p[1], NV_STOP_IMU_SILENT);

    /* 3J + 4 = 10: loads at 4..5, the IMU at 6..9; neuron 0 fed by the roll rate */
    fake_imu_ok = true;
    memcpy(fake_imu_deg16, v0, sizeof v0);
    start_gait_reading(10, 9, 1);
    nv_le16(servo[0].table + 126, (uint16_t)-300);
    run_ms(4000);
    NV_CHECK_EQ_INT(app.state, NV_RUN_RUNNING);
    NV_CHECK_EQ_INT(app.imu_base, 6);
    NV_CHECK_EQ_INT(app.terminals[4], nv_servo_load_to_nm(&app.map.joint[0], -300));
    NV_CHECK_EQ_INT(app.terminals[6], 11438);
    NV_CHECK_EQ_INT(app.terminals[9], -1144);
    NV_CHECK_EQ_INT(app.ctrl.feed[0], nv_q16_mul(-1144, (q16_t)q16(0.5)));
    /* a gait without the IMU never reads it */
    start_gait_reading(4, 0, 1);
    uint32_t reads0 = fake_imu_reads;
    run_ms(500);
    NV_CHECK(!app.imu_used && app.ticks > 10u);
    NV_CHECK_EQ_INT(fake_imu_reads, reads0);
    fake_imu_fitted = false;
}

static void test_protocol1_ax12(void)
{
    /* two AX-12A on Protocol 1.0 at 1 Mbps: zero 512, ticks [414, 610] and [453, 630] (the
     * gait's joint limits), torque off on faults */
    reply_t r;
    fresh_board();
    fake_proto = 1;
    nv_dxl_rx_init(&servo_rx, NV_DXL_PROTO_1);
    nv_le16(servo[0].table + 36, 512 + 90);
    nv_le16(servo[1].table + 36, 512 - 50);
    nv_servo_map_t m;
    memset(&m, 0, sizeof m);
    m.n_joints = 2;
    m.stop_mode = NV_STOP_TORQUE_OFF;
    m.max_speed_rad_s = (q16_t)q16(2.0);
    m.soft_start_speed_rad_s = (q16_t)q16(1.0);
    m.bus_fail_limit = 3;
    m.watchdog_ms = 100;
    const int16_t lo[2] = {414, 453}, hi[2] = {610, 630};   /* [-0.5, 0.5], [-0.3, 0.6] rad */
    for (int j = 0; j < 2; j++)
        m.joint[j] = (nv_servo_joint_t){.servo_id = (uint8_t)(j + 1), .direction = 1, .proto = 1,
                                        .baud_code = 3, .model = 12, .zero_ticks = 512,
                                        .min_ticks = lo[j], .max_ticks = hi[j]};
    uint8_t p[NV_SERVO_MAP_MAX_BYTES];
    size_t n = nv_servo_map_encode(&m, p, sizeof p);
    NV_CHECK_EQ_INT(request(NV_LINK_SERVO_MAP_SET, p, n, &r), 0);
    NV_CHECK_EQ_INT(app.bus.proto, NV_DXL_PROTO_1);
    uint8_t slot;
    NV_CHECK_EQ_INT(upload(gait, gait_len, &slot), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_ACTIVATE, &slot, 1, &r), 0);
    NV_CHECK_EQ_INT(request(NV_LINK_START, NULL, 0, &r), 0);
    run_ms(4000);
    NV_CHECK_EQ_INT(app.state, NV_RUN_RUNNING);
    NV_CHECK_EQ_INT(servo[0].table[24], 1);
    NV_CHECK_EQ_INT(goal_log[0][0], 602);                 /* armed at the present pose */
    /* joint 0 in [-0.5, 0.5] rad = 512 -+ 97.8 ticks (1024 per 300 degrees); 2 rad/s at
     * 10 ms is 3.9 ticks a tick */
    int out = 0, fast = 0;
    for (size_t i = 1; i < goal_log_n[0]; i++) {
        /* the soft start begins at 602, then moves at the soft-start speed */
        if (i > 10) out += goal_log[0][i] < 512 - 98 || goal_log[0][i] > 512 + 98;
        fast += abs(goal_log[0][i] - goal_log[0][i - 1]) > 4;
    }
    NV_CHECK_EQ_INT(fast, 0);
    NV_CHECK_EQ_INT(out, 0);
    NV_CHECK(app.present_ticks[0] >= 512 - 98 && app.present_ticks[0] <= 512 + 98);
    /* an overload bit is a hardware error on 1.0 */
    servo[0].alert = true;
    run_ms(50);
    NV_CHECK_EQ_INT(app.stop_reason, NV_STOP_SERVO_ALERT);
    NV_CHECK_EQ_INT(app.stop_servo_id, 1);
    NV_CHECK_EQ_INT(servo[1].table[24], 0);
}

int main(void)
{
    gait_len = build_gait(gait, "biped2");
    nv_ctrl_t check;
    NV_CHECK_EQ_INT(nv_gait_load(gait, gait_len, NULL, &check), NV_GAIT_OK);
    test_conversions();
    test_load_conversion();
    test_servo_map_codec();
    test_info_and_refusals();
    test_soft_start_and_clamps();
    test_ticks_fall_on_the_periods_grid();
    test_mirrored_joint();
    test_estop();
    test_servo_alert();
    test_bus_silent();
    test_watchdog();
    test_no_fast_servo();
    test_corrupt_upload_while_running();
    test_refused_activate_while_running_keeps_the_boot_slot();
    test_gait_for_another_body_is_refused();
    test_status_gives_the_stop_text();
    test_boot_fallback();
    test_activate_the_boot_slot_after_an_abandoned_upload();
    test_refused_activate_keeps_the_boot_slot();
    test_a_gait_that_reads_the_loads_runs();
    test_imu_conversion();
    test_a_gait_that_reads_the_imu_runs();
    test_protocol1_ax12();
    return nv_test_summary("test_app");
}
