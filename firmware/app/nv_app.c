/* nv_app.c - storage layout, boot, the link glue and the poll loop. The control tick and the
 * stops are in nv_app_loop.c, the robot commands in nv_app_cmd.c. See nv_app.h and
 * docs/firmware.md. */
#include "nv_app.h"

#include <string.h>

#include "hal.h"
#include "nv_app_internal.h"
#include "nv_crc.h"

/* ---- text helpers (no printf: it would pull a few KB into a small board's image) ---- */

void nv_app_text_clear(char *buf) { buf[0] = '\0'; }

void nv_app_text_add(char *buf, size_t cap, const char *s)
{
    size_t k = strlen(buf);
    while (*s && k + 1 < cap) buf[k++] = *s++;
    buf[k] = '\0';
}

void nv_app_text_uint(char *buf, size_t cap, uint32_t v)
{
    char d[11];
    size_t m = 0;
    do {
        d[m++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    char s[12];
    size_t k = 0;
    while (m) s[k++] = d[--m];
    s[k] = '\0';
    nv_app_text_add(buf, cap, s);
}

void nv_app_text_int(char *buf, size_t cap, int32_t v)
{
    if (v < 0) nv_app_text_add(buf, cap, "-");
    nv_app_text_uint(buf, cap, v < 0 ? 0u - (uint32_t)v : (uint32_t)v);
}

void nv_app_text_hex8(char *buf, size_t cap, uint8_t v)
{
    static const char hex[] = "0123456789ABCDEF";
    char s[5] = {'0', 'x', hex[v >> 4], hex[v & 15u], '\0'};
    nv_app_text_add(buf, cap, s);
}

/* ---- storage: [servo map copy A][servo map copy B][slots ...] ---- */

#define MAP_MAGIC 0x4D53564Eu /* "NVSM" */

static uint32_t map_copy_bytes(const nv_app_t *a)
{
    uint32_t eb = a->cfg.storage_erase_block ? a->cfg.storage_erase_block : 1u;
    uint32_t n = NV_APP_MAP_COPY_BYTES;
    return (n + eb - 1u) / eb * eb;   /* each copy in its own erase blocks */
}

static bool st_read(void *ctx, uint32_t off, uint8_t *buf, size_t len)
{
    nv_app_t *a = ctx;
    if (off > UINT32_MAX - a->slots_offset) return false;
    return hal_storage_read(a->slots_offset + off, buf, len);
}

static bool st_write(void *ctx, uint32_t off, const uint8_t *data, size_t len)
{
    nv_app_t *a = ctx;
    if (off > UINT32_MAX - a->slots_offset) return false;
    return hal_storage_write(a->slots_offset + off, data, len);
}

/* A copy: u32 magic, u16 payload length, u16 0, u32 CRC-32 of bytes 0..7 and the payload,
 * payload. Copy A is written before copy B, so a power cut leaves one of them whole: A
 * (the new map) if the cut hits B, B (the old map) if it hits A. Boot reads A, then B. */
static bool map_load_copy(nv_app_t *a, uint32_t off)
{
    uint8_t b[NV_APP_MAP_COPY_BYTES];
    if (!hal_storage_read(off, b, sizeof b)) return false;
    uint32_t len = nv_rd16(b + 4);
    if (nv_rd32(b) != MAP_MAGIC || len > sizeof b - 12u) return false;
    uint32_t crc = nv_crc32(nv_crc32(0, b, 8), b + 12, len);
    if (crc != nv_rd32(b + 8)) return false;
    const char *why;
    return nv_servo_map_decode(b + 12, len, &a->map, &why);
}

bool nv_app_map_store(nv_app_t *a, const nv_servo_map_t *m)
{
    uint8_t b[NV_APP_MAP_COPY_BYTES];
    memset(b, 0, sizeof b);
    size_t len = nv_servo_map_encode(m, b + 12, sizeof b - 12u);
    if (len == 0) return false;
    nv_le32(b, MAP_MAGIC);
    nv_le16(b + 4, (uint16_t)len);
    nv_le32(b + 8, nv_crc32(nv_crc32(0, b, 8), b + 12, len));
    uint32_t copy = map_copy_bytes(a);
    return hal_storage_write(0, b, sizeof b) && hal_storage_write(copy, b, sizeof b);
}

/* ---- gait loading ---- */

/* The gait against a servo map (docs/servo_map.md "Limits"): the same joint count, the same
 * servo ID at each joint, and every joint's tick limits inside the gait's joint limits
 * converted to ticks. Nothing to compare without a map (map NULL: START refuses to run
 * without one). False with the text in a->text, naming the joint. */
bool nv_app_gait_fits_map(nv_app_t *a, const nv_servo_map_t *map, const nv_ctrl_t *c,
                          const nv_body_sig_t *body)
{
    if (map == NULL) return true;
    nv_app_text_clear(a->text);
    if (map->n_joints != c->n_joints) {
        nv_app_text_add(a->text, sizeof a->text, "the servo map and the gait have different "
                        "numbers of joints (map ");
        nv_app_text_uint(a->text, sizeof a->text, map->n_joints);
        nv_app_text_add(a->text, sizeof a->text, ", gait ");
        nv_app_text_uint(a->text, sizeof a->text, c->n_joints);
        nv_app_text_add(a->text, sizeof a->text, "): a gait for another body");
        return false;
    }
    for (uint8_t j = 0; j < c->n_joints; j++) {
        if (map->joint[j].servo_id == body->servo_id[j]) continue;
        nv_app_text_add(a->text, sizeof a->text, "the servo map and the gait name different "
                        "servo IDs at joint ");
        nv_app_text_uint(a->text, sizeof a->text, j);
        nv_app_text_add(a->text, sizeof a->text, " (map ");
        nv_app_text_uint(a->text, sizeof a->text, map->joint[j].servo_id);
        nv_app_text_add(a->text, sizeof a->text, ", gait ");
        nv_app_text_uint(a->text, sizeof a->text, body->servo_id[j]);
        nv_app_text_add(a->text, sizeof a->text, "): a gait for another body");
        return false;
    }
    uint8_t j = nv_servo_map_check_gait(map, c);
    if (j == 0xFFu) return true;
    const nv_servo_joint_t *s = &map->joint[j];
    int32_t t0 = nv_servo_rad_to_ticks(s, c->joint[j].lo_rad), t1 = nv_servo_rad_to_ticks(s, c->joint[j].hi_rad);
    nv_app_text_add(a->text, sizeof a->text, "servo map joint ");
    nv_app_text_uint(a->text, sizeof a->text, j);
    nv_app_text_add(a->text, sizeof a->text, " (servo ID ");
    nv_app_text_uint(a->text, sizeof a->text, s->servo_id);
    nv_app_text_add(a->text, sizeof a->text, "): tick limits ");
    nv_app_text_int(a->text, sizeof a->text, s->min_ticks);
    nv_app_text_add(a->text, sizeof a->text, "..");
    nv_app_text_int(a->text, sizeof a->text, s->max_ticks);
    nv_app_text_add(a->text, sizeof a->text, " lie outside the gait's joint limits, ");
    nv_app_text_int(a->text, sizeof a->text, t0 < t1 ? t0 : t1);
    nv_app_text_add(a->text, sizeof a->text, "..");
    nv_app_text_int(a->text, sizeof a->text, t0 < t1 ? t1 : t0);
    nv_app_text_add(a->text, sizeof a->text, " ticks: set the map from the body's manifest");
    return false;
}

nv_link_err_t nv_app_stage_image(nv_app_t *a, uint32_t len, const char **text)
{
    nv_gait_detail_t det;
    nv_gait_err_t e = nv_gait_load_ex(a->staging, len, NULL, &a->staging_ctrl, &det, &a->decoded);
    if (e != NV_GAIT_OK) {
        nv_gait_describe(e, &det, a->text, sizeof a->text);
        *text = a->text;
        a->load_err = e;
        return NV_LINK_E_IMAGE;
    }
    /* the body signature and the limits before the gait may be stored, activated or booted */
    if (!nv_app_gait_fits_map(a, a->map_valid ? &a->map : NULL, &a->staging_ctrl, &a->decoded.body)) {
        *text = a->text;
        a->load_err = NV_GAIT_ERR_BODY;
        return NV_LINK_E_IMAGE;
    }
    a->staging_period_us = a->decoded.params.step_us;
    a->staging_len = len;
    return NV_LINK_OK;
}

/* The staged controller becomes the running one; the buffers swap so the programs' bytes
 * stay where they were verified. */
void nv_app_take_staged(nv_app_t *a, uint8_t slot)
{
    uint8_t *t = a->image;
    a->image = a->staging;
    a->staging = t;
    a->ctrl = a->staging_ctrl;
    a->body = a->decoded.body;
    a->period_us = a->staging_period_us;
    a->image_len = a->staging_len;
    a->active_slot = slot;
    a->gait_loaded = true;
}

static bool load_slot(nv_app_t *a, uint8_t slot)
{
    uint32_t len = a->slots.hdr[slot].len;
    const char *text;
    if (len > NV_APP_MAX_IMAGE) {
        a->load_err = NV_GAIT_ERR_LENGTH;
        return false;
    }
    if (nv_slots_read(&a->slots, slot, 0, a->staging, len) != NV_SLOTS_OK) {
        a->load_err = NV_GAIT_ERR_SHORT;
        return false;
    }
    if (nv_app_stage_image(a, len, &text) != NV_LINK_OK) return false;
    nv_app_take_staged(a, slot);
    return true;
}

/* The boot slot, or the other bootable one if the boot slot's gait fails the gait verifier or
 * does not fit the servo map: never run a gait that failed nv_gait_load or the body check. A
 * stored slot (committed, never activated) is never booted. */
static void boot_gait(nv_app_t *a)
{
    uint8_t first = nv_slots_pick(&a->slots, NV_SLOTS_NONE);
    if (first == NV_SLOTS_NONE) return;
    if (load_slot(a, first)) return;
    uint8_t second = nv_slots_pick(&a->slots, first);
    if (second != NV_SLOTS_NONE) (void)load_slot(a, second);
}

/* ---- link server callbacks ---- */

static void cb_info(void *ctx, nv_link_info_t *info)
{
    nv_app_t *a = ctx;
    info->fw_major = NV_APP_FW_MAJOR;
    info->fw_minor = NV_APP_FW_MINOR;
    info->fw_patch = NV_APP_FW_PATCH;
    info->run_state = a->state;
    info->stop_reason = a->stop_reason;
    info->active_slot = a->gait_loaded ? a->active_slot : NV_SLOTS_NONE;
    info->active_crc = a->gait_loaded && a->image_len >= 4u ? nv_rd32(a->image + a->image_len - 4u) : 0u;
    info->body_name_hash = a->gait_loaded ? a->body.name_hash : 0u;
    info->n_joints = a->gait_loaded ? a->ctrl.n_joints : 0u;
    info->n_terminals = a->gait_loaded ? a->ctrl.n_terminals : 0u;
    const char *b = hal_board_name();
    size_t k = 0;
    while (b && b[k] && k + 1 < sizeof info->board) {
        info->board[k] = b[k];
        k++;
    }
    info->board[k] = '\0';
}

static uint8_t cb_running_slot(void *ctx)
{
    nv_app_t *a = ctx;
    return a->gait_loaded ? a->active_slot : NV_SLOTS_NONE;
}

/* Uploads go on while the robot moves unless the board's flash stalls the CPU as it writes;
 * ACTIVATE never does (the running gait would be swapped under the servos). The server asks
 * this before it touches storage, so a refused ACTIVATE leaves the boot slot as it was. */
static bool cb_busy(void *ctx, uint8_t cmd)
{
    nv_app_t *a = ctx;
    if (!nv_app_moving(a)) return false;
    if (cmd == NV_LINK_UPLOAD_BEGIN) return !a->cfg.upload_while_running;
    return true;
}

static nv_link_err_t cb_verify(void *ctx, const nv_slots_t *slots, uint32_t len, const char **text)
{
    nv_app_t *a = ctx;
    if (len > NV_APP_MAX_IMAGE) {
        nv_app_text_clear(a->text);
        nv_app_text_add(a->text, sizeof a->text, "gait image of ");
        nv_app_text_uint(a->text, sizeof a->text, len);
        nv_app_text_add(a->text, sizeof a->text, " bytes is above this firmware's buffer of ");
        nv_app_text_uint(a->text, sizeof a->text, NV_APP_MAX_IMAGE);
        *text = a->text;
        return NV_LINK_E_IMAGE;
    }
    /* the staging buffer is never the running gait's: the gait keeps running meanwhile */
    if (nv_slots_read_pending(slots, 0, a->staging, len) != NV_SLOTS_OK) {
        *text = "could not read the uploaded image back from storage";
        return NV_LINK_E_STORAGE;
    }
    return nv_app_stage_image(a, len, text);
}

/* Load and verify the slot into staging. */
static nv_link_err_t stage_slot(nv_app_t *a, uint8_t slot, const char **text)
{
    if (nv_app_moving(a)) {
        *text = "robot is running: STOP it before ACTIVATE";
        return NV_LINK_E_BUSY;
    }
    uint32_t len = a->slots.hdr[slot].len;
    if (len > NV_APP_MAX_IMAGE) {
        *text = "gait image larger than this firmware's buffer";
        return NV_LINK_E_IMAGE;
    }
    if (nv_slots_read(&a->slots, slot, 0, a->staging, len) != NV_SLOTS_OK) {
        *text = "could not read the slot from storage";
        return NV_LINK_E_STORAGE;
    }
    return nv_app_stage_image(a, len, text);
}

/* ACTIVATE, verify first: the server asks this before nv_slots_activate, so a slot that is
 * valid in storage but fails nv_gait_load (written by another firmware version, or sealed
 * over a bad image) is refused with the boot slot untouched (docs/storage.md "Activating").
 * The running gait keeps running from the other buffer meanwhile. */
static nv_link_err_t cb_activate_check(void *ctx, uint8_t slot, const char **text)
{
    return stage_slot(ctx, slot, text);
}

/* ...then take: the slot is the boot slot now, and the checked gait becomes the running one. */
static void cb_activate_take(void *ctx, uint8_t slot)
{
    nv_app_take_staged(ctx, slot);
}

/* ---- link output queue ---- */

static uint16_t txq_free(const nv_app_t *a) { return (uint16_t)(NV_APP_TXQ_BYTES - a->txq_len); }

bool nv_app_txq_put(nv_app_t *a, const uint8_t *d, size_t n)
{
    if (n > txq_free(a)) return false;
    for (size_t k = 0; k < n; k++)
        a->txq[(a->txq_head + a->txq_len + k) % NV_APP_TXQ_BYTES] = d[k];
    a->txq_len = (uint16_t)(a->txq_len + n);
    return true;
}

static void txq_flush(nv_app_t *a)
{
    while (a->txq_len > 0) {
        size_t run = NV_APP_TXQ_BYTES - a->txq_head;
        if (run > a->txq_len) run = a->txq_len;
        size_t w = hal_link_write(a->txq + a->txq_head, run);
        if (w == 0) return;
        a->txq_head = (uint16_t)((a->txq_head + w) % NV_APP_TXQ_BYTES);
        a->txq_len = (uint16_t)(a->txq_len - w);
    }
}

/* Frames from the host: each byte goes to the server; a byte is taken only while a whole
 * reply still fits the queue, so a host that stops reading slows itself down, never the loop. */
static void service_link(nv_app_t *a)
{
    size_t budget = 512;
    while (budget > 0 && txq_free(a) >= NV_LINK_MAX_WIRE) {
        if (a->rx_pos == a->rx_n) {
            a->rx_pos = 0;
            a->rx_n = (uint8_t)hal_link_read(a->rx_buf, sizeof a->rx_buf);
            if (a->rx_n == 0) return;
        }
        budget--;
        const uint8_t *reply;
        size_t m = nv_link_server_feed(&a->link, a->rx_buf[a->rx_pos++], &reply);
        if (m) (void)nv_app_txq_put(a, reply, m);
    }
}

/* ---- init and poll ---- */

void nv_app_init(nv_app_t *a, const nv_app_config_t *cfg)
{
    memset(a, 0, sizeof *a);
    a->cfg = *cfg;
    if (a->cfg.idle_us == 0) a->cfg.idle_us = 1000u;
    a->image = a->image_buf[0];
    a->staging = a->image_buf[1];
    a->active_slot = NV_SLOTS_NONE;
    a->stop_servo_id = 0xFFu;
    a->state = NV_RUN_IDLE;

    uint32_t copy = map_copy_bytes(a);
    a->slots_offset = 2u * copy;
    uint32_t total = hal_storage_size();
    nv_storage_t st = {.ctx = a,
                       .size = total > a->slots_offset ? total - a->slots_offset : 0u,
                       .read = st_read,
                       .write = st_write};
    nv_slots_init(&a->slots, &st, a->cfg.storage_erase_block ? a->cfg.storage_erase_block : 1u);

    a->map_valid = map_load_copy(a, 0) || map_load_copy(a, copy);
    nv_app_bus_setup(a);
    boot_gait(a);

    nv_link_app_t app = {.ctx = a,
                         .command = nv_app_command,
                         .info = cb_info,
                         .busy = cb_busy,
                         .running_slot = cb_running_slot,
                         .verify = cb_verify,
                         .activate_check = cb_activate_check,
                         .activate_take = cb_activate_take};
    nv_link_server_init(&a->link, &a->slots, &app);
    /* several control periods of slack; the loop's own watchdog (watchdog_ms) stops the
     * robot first, this one restarts a board whose main loop hangs */
    hal_watchdog_start(1000u);
}

void nv_app_poll(nv_app_t *a)
{
    hal_watchdog_kick();
    txq_flush(a);
    service_link(a);
    txq_flush(a);
    uint32_t now = hal_time_us();
    if (nv_app_moving(a) && (int32_t)(now - a->next_tick_us) >= 0) {
        nv_app_tick_due(a, now);
        txq_flush(a);
        now = hal_time_us();
    }
    nv_app_telemetry(a, now);
    txq_flush(a);
    uint32_t wake = now + a->cfg.idle_us;
    if (nv_app_moving(a) && (int32_t)(a->next_tick_us - wake) < 0) wake = a->next_tick_us;
    if (a->txq_len > 0 && (int32_t)(now + NV_APP_BUS_POLL_US - wake) < 0)
        wake = now + NV_APP_BUS_POLL_US;   /* the host is reading slowly: come back soon */
    hal_wait_until_us(wake);
}

const char *nv_app_stop_text(uint8_t reason)
{
    switch (reason) {
    case NV_STOP_NONE: return "not stopped";
    case NV_STOP_HOST: return "stopped by the host (STOP)";
    case NV_STOP_ESTOP: return "emergency stop (ESTOP): torque off";
    case NV_STOP_SERVO_ALERT: return "a servo reported a hardware error (alert bit): read its Hardware Error Status, then reboot it";
    case NV_STOP_BUS_SILENT: return "a servo stopped answering: check its power, wiring, ID and baud rate";
    case NV_STOP_WATCHDOG: return "the control loop missed its deadline by more than the watchdog time";
    case NV_STOP_IMU_SILENT: return "the IMU stopped answering: check its power, its I2C wiring (SDA, SCL) and address (BNO055: 0x28)";
    }
    return "unknown stop reason";
}
