/* test_link_server.c - the firmware end of the host link: an upload into the A/B slots with
 * a lost reply and a retry, and a corpus of bad frames fed between control ticks, each
 * answered with its error code while the running gait keeps running. */
#include <string.h>

#include "nv_crc.h"
#include "nv_link_server.h"
#include "nv_test.h"

/* ---- RAM storage ---- */
static uint8_t mem[4096];
static bool st_read(void *ctx, uint32_t off, uint8_t *buf, size_t len)
{
    (void)ctx;
    if (off > sizeof mem || len > sizeof mem - off) return false;
    memcpy(buf, mem + off, len);
    return true;
}
static bool st_write(void *ctx, uint32_t off, const uint8_t *data, size_t len)
{
    (void)ctx;
    if (off > sizeof mem || len > sizeof mem - off) return false;
    memcpy(mem + off, data, len);
    return true;
}
static bool st_write_fails(void *ctx, uint32_t off, const uint8_t *data, size_t len)
{
    (void)ctx;
    (void)off;
    (void)data;
    (void)len;
    return false;
}

/* ---- a pretend control loop ---- */
typedef struct robot {
    bool running;
    uint32_t ticks;
    int starts, stops, estops, activations, checks;
    bool reject_image;
    uint8_t refuse_slot;          /* activate_check refuses this slot (0xFF: none) */
    uint8_t boot_slot_at_check, boot_slot_at_take, taken_slot;
    bool uploads_while_running;   /* false: a flash that stalls the loop (uploads BUSY too) */
    uint8_t loaded_slot;          /* the slot the running gait came from (0xFF: none) */
    int busy_asked;
} robot_t;

static nv_link_err_t app_command(void *ctx, uint8_t cmd, const uint8_t *payload, uint16_t n,
                                 uint8_t *reply, uint16_t cap, uint16_t *reply_n, const char **text)
{
    robot_t *r = ctx;
    (void)payload;
    (void)cap;
    *reply_n = 0;
    if (n != 0 && cmd != NV_LINK_TELEMETRY && cmd != NV_LINK_SERVO_MAP_SET) return NV_LINK_E_PAYLOAD;
    switch (cmd) {
    case NV_LINK_START: r->running = true; r->starts++; return NV_LINK_OK;
    case NV_LINK_STOP: r->running = false; r->stops++; return NV_LINK_OK;
    case NV_LINK_ESTOP: r->running = false; r->estops++; return NV_LINK_OK;
    case NV_LINK_STATUS: reply[0] = r->running ? 2 : 0; *reply_n = 1; return NV_LINK_OK;
    default: *text = "not in this test"; return NV_LINK_E_COMMAND;
    }
}
static void app_info(void *ctx, nv_link_info_t *info)
{
    robot_t *r = ctx;
    info->run_state = r->running ? 2 : 0;
    strcpy(info->board, "test");
}
static bool app_busy(void *ctx, uint8_t cmd)
{
    robot_t *r = ctx;
    r->busy_asked++;
    if (!r->running) return false;
    return cmd == NV_LINK_ACTIVATE || !r->uploads_while_running;
}
static nv_link_err_t app_verify(void *ctx, const nv_slots_t *s, uint32_t len, const char **text)
{
    robot_t *r = ctx;
    uint8_t first[4];
    if (len < 4 || nv_slots_read_pending(s, 0, first, 4) != NV_SLOTS_OK) return NV_LINK_E_STORAGE;
    if (r->reject_image || memcmp(first, "NVGI", 4) != 0) {
        *text = "not a gait image (magic)";
        return NV_LINK_E_IMAGE;
    }
    return NV_LINK_OK;
}
/* The app's check of a slot at ACTIVATE: refuses slot `refuse_slot` as a gait that fails
 * nv_gait_load would be, and records the boot slot storage held while it was asked. */
static nv_slots_t slots;
static nv_link_err_t app_activate_check(void *ctx, uint8_t slot, const char **text)
{
    robot_t *r = ctx;
    r->checks++;
    r->boot_slot_at_check = nv_slots_pick(&slots, NV_SLOTS_NONE);
    if (r->refuse_slot == slot) {
        *text = "gait image CRC-32 does not match (a test refusal)";
        return NV_LINK_E_IMAGE;
    }
    return NV_LINK_OK;
}
static void app_activate_take(void *ctx, uint8_t slot)
{
    robot_t *r = ctx;
    r->activations++;
    r->taken_slot = slot;
    r->loaded_slot = slot;
    r->boot_slot_at_take = nv_slots_pick(&slots, NV_SLOTS_NONE);
}

static uint8_t app_running_slot(void *ctx)
{
    robot_t *r = ctx;
    return r->loaded_slot;
}

static robot_t robot;
static nv_link_server_t srv;
static nv_link_rx_t host;           /* the host's decoder of the replies */
static uint16_t seq;

/* Send wire bytes, one control tick per byte; decode the replies that come back. */
static int replies;
static nv_link_frame_t last;
static uint8_t last_payload[NV_LINK_MAX_PAYLOAD];

static void send_wire(const uint8_t *w, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        if (robot.running) robot.ticks++;
        const uint8_t *rep;
        size_t m = nv_link_server_feed(&srv, w[i], &rep);
        for (size_t k = 0; k < m; k++) {
            if (nv_link_rx_feed(&host, rep[k]) == NV_LINK_RX_FRAME) {
                replies++;
                last = host.frame;
                memcpy(last_payload, host.frame.payload, host.frame.n);
                last.payload = last_payload;
            }
        }
    }
}

static void request(uint8_t cmd, uint16_t s, const uint8_t *p, size_t n)
{
    uint8_t w[NV_LINK_MAX_WIRE];
    size_t m = nv_link_encode(w, sizeof w, NV_LINK_VERSION, cmd, s, p, n);
    send_wire(w, m);
}

static int is_error(uint8_t code) { return last.cmd == NV_LINK_ERROR && last.payload[0] == code; }

static void setup(void)
{
    memset(mem, 0xFF, sizeof mem);
    memset(&robot, 0, sizeof robot);
    robot.refuse_slot = 0xFF;
    robot.loaded_slot = 0xFF;
    nv_storage_t st = {.ctx = NULL, .size = sizeof mem, .read = st_read, .write = st_write};
    nv_slots_init(&slots, &st, 1);
    nv_link_app_t app = {.ctx = &robot, .command = app_command, .info = app_info, .busy = app_busy,
                         .running_slot = app_running_slot,
                         .verify = app_verify, .activate_check = app_activate_check,
                         .activate_take = app_activate_take};
    nv_link_server_init(&srv, &slots, &app);
    nv_link_rx_init(&host);
    seq = 0;
}

static uint8_t image[700];

static void test_upload(void)
{
    setup();
    memcpy(image, "NVGI", 4);
    for (size_t i = 4; i < sizeof image; i++) image[i] = (uint8_t)(i * 13);
    request(NV_LINK_INFO, seq, NULL, 0);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_INFO | NV_LINK_REPLY);
    nv_link_info_t info;
    NV_CHECK(nv_link_info_unpack(last.payload, last.n, &info));
    NV_CHECK(!info.slot[0].valid && !info.slot[1].valid);
    NV_CHECK(strcmp(info.board, "test") == 0);

    uint8_t p[NV_LINK_MAX_PAYLOAD];
    nv_le32(p, sizeof image);
    nv_le32(p + 4, nv_crc32(0, image, sizeof image));
    request(NV_LINK_UPLOAD_BEGIN, ++seq, p, 8);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_UPLOAD_BEGIN | NV_LINK_REPLY);
    uint16_t chunk = nv_rd16(last.payload);
    NV_CHECK_EQ_INT(chunk, NV_LINK_MAX_CHUNK);
    for (uint32_t off = 0; off < sizeof image; off += chunk) {
        uint32_t m = sizeof image - off < chunk ? (uint32_t)(sizeof image - off) : chunk;
        nv_le32(p, off);
        memcpy(p + 4, image + off, m);
        request(NV_LINK_UPLOAD_CHUNK, ++seq, p, 4 + m);
        NV_CHECK_EQ_INT(nv_rd32(last.payload), off + m);
        if (off == 0) {
            /* the reply was "lost": the host retries the same seq; the firmware answers the
             * same ack and does not write the chunk twice */
            int before = replies;
            request(NV_LINK_UPLOAD_CHUNK, seq, p, 4 + m);
            NV_CHECK_EQ_INT(replies, before + 1);
            NV_CHECK_EQ_INT(nv_rd32(last.payload), off + m);
            NV_CHECK_EQ_INT(srv.count.repeats, 1);
            /* a chunk at the wrong offset is refused with the offset error */
            nv_le32(p, 5);
            request(NV_LINK_UPLOAD_CHUNK, ++seq, p, 10);
            NV_CHECK(is_error(NV_LINK_E_OFFSET));
        }
    }
    request(NV_LINK_UPLOAD_COMMIT, ++seq, NULL, 0);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_UPLOAD_COMMIT | NV_LINK_REPLY);
    NV_CHECK_EQ_INT(last.payload[0], 0);
    NV_CHECK_EQ_INT(nv_rd32(last.payload + 1), 1);
    uint8_t back[sizeof image];
    NV_CHECK_EQ_INT(nv_slots_read(&slots, 0, 0, back, sizeof back), NV_SLOTS_OK);
    NV_CHECK(memcmp(back, image, sizeof image) == 0);

    /* an image the verifier refuses is not sealed; slot 0 stays the boot gait */
    robot.reject_image = true;
    nv_le32(p, 8);
    nv_le32(p + 4, nv_crc32(0, image, 8));
    request(NV_LINK_UPLOAD_BEGIN, ++seq, p, 8);
    nv_le32(p, 0);
    memcpy(p + 4, image, 8);
    request(NV_LINK_UPLOAD_CHUNK, ++seq, p, 12);
    request(NV_LINK_UPLOAD_COMMIT, ++seq, NULL, 0);
    NV_CHECK(is_error(NV_LINK_E_IMAGE));
    NV_CHECK(slots.hdr[0].valid && !slots.hdr[1].valid);
    /* committed is stored: no boot slot until ACTIVATE */
    NV_CHECK_EQ_INT(nv_slots_boot(&slots), NV_SLOTS_NONE);
    request(NV_LINK_UPLOAD_COMMIT, ++seq, NULL, 0);
    NV_CHECK(is_error(NV_LINK_E_STATE));

    request(NV_LINK_ACTIVATE, ++seq, (const uint8_t[]){0}, 1);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_ACTIVATE | NV_LINK_REPLY);
    NV_CHECK_EQ_INT(robot.activations, 1);
    request(NV_LINK_ACTIVATE, ++seq, (const uint8_t[]){1}, 1);
    NV_CHECK(is_error(NV_LINK_E_STATE));

    /* while running, uploads are refused as busy */
    request(NV_LINK_START, ++seq, NULL, 0);
    NV_CHECK(robot.running);
    nv_le32(p, 8);
    request(NV_LINK_UPLOAD_BEGIN, ++seq, p, 8);
    NV_CHECK(is_error(NV_LINK_E_BUSY));
    request(NV_LINK_INFO, ++seq, NULL, 0);
    NV_CHECK(nv_link_info_unpack(last.payload, last.n, &info));
    NV_CHECK(info.slot[0].valid && info.slot[0].len == sizeof image && info.run_state == 2);
    NV_CHECK_EQ_INT(info.slot[0].state, NV_LINK_SLOT_BOOTABLE);
    NV_CHECK_EQ_INT(info.slot[1].state, NV_LINK_SLOT_EMPTY);
    NV_CHECK_EQ_INT(info.boot_slot, 0);
}

/* Bad frames while the robot runs: each gets its error, the robot keeps ticking. */
static void test_bad_frames_while_running(void)
{
    setup();
    request(NV_LINK_START, 0, NULL, 0);
    NV_CHECK(robot.running);
    static uint8_t raw[400], w[500];
    uint32_t ticks0 = robot.ticks;
    int errors = 0, right = 0;

    /* build raw frames by hand */
#define RAW(ver, cmd, s, lenf, npay)                                                   \
    do {                                                                               \
        raw[0] = 'N'; raw[1] = 'L'; raw[2] = (ver); raw[3] = (cmd);                    \
        nv_le16(raw + 4, (s)); nv_le16(raw + 6, (lenf));                               \
        memset(raw + 8, 0x11, (npay));                                                 \
        nv_le32(raw + 8 + (npay), nv_crc32(0, raw, 8 + (npay)));                       \
    } while (0)
    for (int c = 0; c < 9; c++) {
        uint8_t code = 0;
        size_t n = 0;
        switch (c) {
        case 0: RAW(NV_LINK_VERSION, NV_LINK_INFO, 1, 4, 4); n = nv_cobs_encode(w, sizeof w, raw, 10); code = NV_LINK_E_TRUNCATED; break;
        case 1: RAW(NV_LINK_VERSION, NV_LINK_INFO, 1, 300, 300); n = nv_cobs_encode(w, sizeof w, raw, 312); code = NV_LINK_E_OVERSIZE; break;
        case 2: RAW(NV_LINK_VERSION, NV_LINK_INFO, 1, 0, 0); raw[9] ^= 1; n = nv_cobs_encode(w, sizeof w, raw, 12); code = NV_LINK_E_CRC; break;
        case 3: RAW(3, NV_LINK_INFO, 0, 0, 0); n = nv_cobs_encode(w, sizeof w, raw, 12); code = NV_LINK_E_VERSION; break;
        case 4: RAW(NV_LINK_VERSION, NV_LINK_INFO, 9, 0, 0); n = nv_cobs_encode(w, sizeof w, raw, 12); code = NV_LINK_E_SEQUENCE; break;
        case 5: RAW(NV_LINK_VERSION, 0x33, 1, 0, 0); n = nv_cobs_encode(w, sizeof w, raw, 12); code = NV_LINK_E_COMMAND; break;
        case 6: RAW(NV_LINK_VERSION, NV_LINK_INFO, 2, 3, 3); n = nv_cobs_encode(w, sizeof w, raw, 15); code = NV_LINK_E_PAYLOAD; break;
        case 7: RAW(NV_LINK_VERSION, NV_LINK_INFO, 3, 2, 4); n = nv_cobs_encode(w, sizeof w, raw, 16); code = NV_LINK_E_LENGTH; break;
        case 8: RAW(NV_LINK_VERSION, NV_LINK_INFO, 3, 0, 0); raw[0] = 'X'; n = nv_cobs_encode(w, sizeof w, raw, 12); code = NV_LINK_E_MAGIC; break;
        }
        w[n++] = 0;
        int before = replies;
        send_wire(w, n);
        if (replies == before + 1 && last.cmd == NV_LINK_ERROR) errors++;
        if (is_error(code)) right++;
        if (code == NV_LINK_E_VERSION) {
            const char *t = (const char *)last.payload + 2;
            NV_CHECK(last.n > 2 && memcmp(t, "host speaks link protocol 3, this firmware speaks 2", 51) == 0);
        }
    }
    NV_CHECK_EQ_INT(errors, 9);
    NV_CHECK_EQ_INT(right, 9);
    /* random bytes too: answered or ignored, never acted on */
    uint32_t rng = 99;
    int acted0 = (int)srv.count.requests;
    for (int i = 0; i < NV_TEST_ITERS(20000); i++) {
        rng ^= rng << 13;
        rng ^= rng >> 17;
        rng ^= rng << 5;
        uint8_t b = (uint8_t)rng;
        if ((rng >> 8) % 50 == 0) b = 0;
        send_wire(&b, 1);
    }
    NV_CHECK_EQ_INT((int)srv.count.requests, acted0);
    NV_CHECK(robot.running);
    NV_CHECK_EQ_INT(robot.stops + robot.estops, 0);
    NV_CHECK(robot.ticks > ticks0);
    /* and the session still works: seqs 1 and 2 were taken by the unknown command and the
     * bad INFO payload (accepted frames, answered with errors), so STOP is 3 */
    const uint8_t flush = 0;   /* ends whatever the noise left half-decoded, as a host does */
    send_wire(&flush, 1);
    request(NV_LINK_STOP, 3, NULL, 0);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_STOP | NV_LINK_REPLY);
    NV_CHECK(!robot.running);
    /* an ESTOP out of order is still acted on and answered, and leaves the session alone */
    request(NV_LINK_ESTOP, 5, NULL, 0);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_ESTOP | NV_LINK_REPLY);
    NV_CHECK_EQ_INT(last.seq, 5);
    NV_CHECK_EQ_INT(robot.estops, 1);
    request(NV_LINK_STATUS, 4, NULL, 0);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_STATUS | NV_LINK_REPLY);

    /* a telemetry frame carries its own counter */
    const uint8_t *fr;
    size_t m = nv_link_server_telemetry(&srv, (const uint8_t *)"abc", 3, &fr);
    for (size_t k = 0; k < m; k++) nv_link_rx_feed(&host, fr[k]);
    NV_CHECK_EQ_INT(host.frame.cmd, NV_LINK_TELEMETRY_DATA);
    NV_CHECK_EQ_INT(host.frame.seq, 0);
    m = nv_link_server_telemetry(&srv, (const uint8_t *)"abc", 3, &fr);
    for (size_t k = 0; k < m; k++) nv_link_rx_feed(&host, fr[k]);
    NV_CHECK_EQ_INT(host.frame.seq, 1);
}

/* Upload n bytes of img with fresh sequence numbers; returns the slot or 0xFF. */
static uint8_t upload_image(const uint8_t *img, uint32_t n)
{
    uint8_t p[NV_LINK_MAX_PAYLOAD];
    nv_le32(p, n);
    nv_le32(p + 4, nv_crc32(0, img, n));
    request(NV_LINK_UPLOAD_BEGIN, ++seq, p, 8);
    for (uint32_t off = 0; off < n; off += NV_LINK_MAX_CHUNK) {
        uint32_t m = n - off < NV_LINK_MAX_CHUNK ? n - off : NV_LINK_MAX_CHUNK;
        nv_le32(p, off);
        memcpy(p + 4, img + off, m);
        request(NV_LINK_UPLOAD_CHUNK, ++seq, p, 4 + m);
    }
    request(NV_LINK_UPLOAD_COMMIT, ++seq, NULL, 0);
    return last.cmd == (NV_LINK_UPLOAD_COMMIT | NV_LINK_REPLY) ? last.payload[0] : 0xFFu;
}

/* Bug: busy() was one callback for uploads and ACTIVATE, and a refusal by the app's activate
 * callback came after nv_slots_activate had already made the slot the boot slot. Now busy(ctx,
 * cmd) is asked first: uploads go on while running, ACTIVATE is refused and storage untouched. */
static void test_refused_activate_leaves_the_boot_slot(void)
{
    setup();
    robot.uploads_while_running = true;
    static uint8_t a[300], b[300];
    memcpy(a, "NVGI", 4);
    memcpy(b, "NVGI", 4);
    for (size_t i = 4; i < sizeof a; i++) {
        a[i] = (uint8_t)(i * 3);
        b[i] = (uint8_t)(i * 5 + 1);
    }
    request(NV_LINK_INFO, seq, NULL, 0);
    NV_CHECK_EQ_INT(upload_image(a, sizeof a), 0);
    request(NV_LINK_ACTIVATE, ++seq, (const uint8_t[]){0}, 1);
    NV_CHECK_EQ_INT(robot.activations, 1);
    request(NV_LINK_START, ++seq, NULL, 0);
    NV_CHECK(robot.running);
    NV_CHECK_EQ_INT(upload_image(b, sizeof b), 1);   /* allowed while running */
    /* COMMIT did not make it the boot slot (the bug: it did, with ACTIVATE then refused) */
    NV_CHECK_EQ_INT(nv_slots_pick(&slots, NV_SLOTS_NONE), 0);
    uint8_t hdr1[20];
    NV_CHECK(st_read(NULL, slots.slot_bytes, hdr1, sizeof hdr1));
    int asked = robot.busy_asked;
    request(NV_LINK_ACTIVATE, ++seq, (const uint8_t[]){1}, 1);
    NV_CHECK(is_error(NV_LINK_E_BUSY));
    NV_CHECK(last.n > 2 && strstr((const char *)last.payload + 2, "STOP") != NULL);
    NV_CHECK_EQ_INT(robot.busy_asked, asked + 1);
    NV_CHECK_EQ_INT(robot.activations, 1);
    /* nothing written: slot 1's header is as it was, and a reboot still picks slot 0 */
    uint8_t now1[20];
    NV_CHECK(st_read(NULL, slots.slot_bytes, now1, sizeof now1));
    NV_CHECK(memcmp(hdr1, now1, sizeof hdr1) == 0);
    nv_storage_t st = {.ctx = NULL, .size = sizeof mem, .read = st_read, .write = st_write};
    nv_slots_t again;
    nv_slots_init(&again, &st, 1);
    NV_CHECK_EQ_INT(nv_slots_pick(&again, NV_SLOTS_NONE), 0);
    /* a second upload during the same run goes to slot 1 again, never to the running slot 0 */
    static uint8_t slot0[sizeof mem / 2];
    memcpy(slot0, mem, sizeof slot0);
    NV_CHECK_EQ_INT(upload_image(a, sizeof a), 1);
    NV_CHECK(memcmp(slot0, mem, sizeof slot0) == 0);
    request(NV_LINK_INFO, ++seq, NULL, 0);
    nv_link_info_t info;
    NV_CHECK(nv_link_info_unpack(last.payload, last.n, &info));
    NV_CHECK_EQ_INT(info.boot_slot, 0);
    NV_CHECK_EQ_INT(info.slot[0].state, NV_LINK_SLOT_BOOTABLE);
    NV_CHECK_EQ_INT(info.slot[1].state, NV_LINK_SLOT_STORED);
    /* stopped, ACTIVATE of the stored slot goes through and sticks */
    request(NV_LINK_STOP, ++seq, NULL, 0);
    request(NV_LINK_ACTIVATE, ++seq, (const uint8_t[]){1}, 1);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_ACTIVATE | NV_LINK_REPLY);
    nv_slots_init(&again, &st, 1);
    NV_CHECK_EQ_INT(nv_slots_pick(&again, NV_SLOTS_NONE), 1);
    /* STATUS is the application's command */
    request(NV_LINK_STATUS, ++seq, NULL, 0);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_STATUS | NV_LINK_REPLY);
}

/* Bug: the server made the slot the boot slot (nv_slots_activate) before the app checked its
 * gait, and the app undid that when the check failed: a second header write, and a window in
 * which the refused slot was the boot slot. Now ACTIVATE is verify first, then take: the
 * check runs while the previous boot slot is still the boot slot, a refusal writes nothing,
 * and the gait is taken only after the slot became the boot slot. */
static void test_activate_checks_the_gait_before_the_slot_becomes_the_boot_slot(void)
{
    setup();
    static uint8_t a[300], b[300];
    memcpy(a, "NVGI", 4);
    memcpy(b, "NVGI", 4);
    for (size_t i = 4; i < sizeof a; i++) {
        a[i] = (uint8_t)(i * 7);
        b[i] = (uint8_t)(i * 9 + 2);
    }
    request(NV_LINK_INFO, seq, NULL, 0);
    NV_CHECK_EQ_INT(upload_image(a, sizeof a), 0);
    request(NV_LINK_ACTIVATE, ++seq, (const uint8_t[]){0}, 1);
    robot.loaded_slot = 0xFF;                          /* nothing runs */
    NV_CHECK_EQ_INT(upload_image(b, sizeof b), 1);
    request(NV_LINK_ACTIVATE, ++seq, (const uint8_t[]){1}, 1);
    NV_CHECK_EQ_INT(nv_slots_pick(&slots, NV_SLOTS_NONE), 1);
    robot.checks = robot.activations = 0;
    /* the app refuses slot 0's gait: an error with the app's text, storage byte for byte as
     * it was, the gait never taken, slot 1 still the boot slot after a reboot */
    static uint8_t before[sizeof mem];
    memcpy(before, mem, sizeof mem);
    robot.refuse_slot = 0;
    request(NV_LINK_ACTIVATE, ++seq, (const uint8_t[]){0}, 1);
    NV_CHECK(is_error(NV_LINK_E_IMAGE));
    NV_CHECK(last.n > 2 && strstr((const char *)last.payload + 2, "CRC-32") != NULL);
    NV_CHECK_EQ_INT(robot.checks, 1);
    NV_CHECK_EQ_INT(robot.boot_slot_at_check, 1);
    NV_CHECK_EQ_INT(robot.activations, 0);
    NV_CHECK(memcmp(before, mem, sizeof mem) == 0);
    nv_storage_t st = {.ctx = NULL, .size = sizeof mem, .read = st_read, .write = st_write};
    nv_slots_t again;
    nv_slots_init(&again, &st, 1);
    NV_CHECK_EQ_INT(nv_slots_pick(&again, NV_SLOTS_NONE), 1);
    /* accepted: checked while slot 1 boots, taken once slot 0 is the boot slot */
    robot.refuse_slot = 0xFF;
    request(NV_LINK_ACTIVATE, ++seq, (const uint8_t[]){0}, 1);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_ACTIVATE | NV_LINK_REPLY);
    NV_CHECK_EQ_INT(robot.checks, 2);
    NV_CHECK_EQ_INT(robot.boot_slot_at_check, 1);
    NV_CHECK_EQ_INT(robot.activations, 1);
    NV_CHECK_EQ_INT(robot.taken_slot, 0);
    NV_CHECK_EQ_INT(robot.boot_slot_at_take, 0);
    nv_slots_init(&again, &st, 1);
    NV_CHECK_EQ_INT(nv_slots_pick(&again, NV_SLOTS_NONE), 0);
    /* a slot the store refuses (never written) is refused before the app is asked */
    setup();
    request(NV_LINK_INFO, seq, NULL, 0);
    request(NV_LINK_ACTIVATE, ++seq, (const uint8_t[]){1}, 1);
    NV_CHECK(is_error(NV_LINK_E_STATE));
    NV_CHECK_EQ_INT(robot.checks, 0);
}

/* A slot store error reaches the host with nv_slots_strerror's text, not the link's generic
 * one for its code. */
static void test_slot_store_errors_carry_their_text(void)
{
    setup();
    request(NV_LINK_INFO, seq, NULL, 0);
    uint8_t p[8] = {0};
    nv_le32(p, 10);
    request(NV_LINK_UPLOAD_BEGIN, ++seq, p, 8);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_UPLOAD_BEGIN | NV_LINK_REPLY);
    /* storage that fails under UPLOAD_BEGIN's header write: the store's IO text */
    slots.st.write = st_write_fails;
    request(NV_LINK_UPLOAD_BEGIN, ++seq, p, 8);
    NV_CHECK(is_error(NV_LINK_E_STORAGE));
    NV_CHECK(last.n > 2 && memcmp(last.payload + 2, nv_slots_strerror(NV_SLOTS_ERR_IO),
                                  strlen(nv_slots_strerror(NV_SLOTS_ERR_IO))) == 0);
    /* every slot store code has its own text */
    for (int e = NV_SLOTS_OK; e <= NV_SLOTS_ERR_IN_USE; e++)
        for (int f = e + 1; f <= NV_SLOTS_ERR_IN_USE; f++)
            NV_CHECK(strcmp(nv_slots_strerror((nv_slots_err_t)e), nv_slots_strerror((nv_slots_err_t)f)) != 0);
    NV_CHECK(strstr(nv_slots_strerror(NV_SLOTS_ERR_STATE), "upload") != NULL);
}

/* Bug: INFO's slot CRC was the CRC-32 over the whole image, trailing CRC included: the residue
 * 0x2144DF1C for every valid gait. It is now the image's own CRC, its last 4 bytes. */
static void test_info_slot_crc_is_the_image_crc(void)
{
    setup();
    static uint8_t g[200], h[264];
    memcpy(g, "NVGI", 4);
    memcpy(h, "NVGI", 4);
    for (size_t i = 4; i < sizeof g - 4; i++) g[i] = (uint8_t)(i * 7);
    for (size_t i = 4; i < sizeof h - 4; i++) h[i] = (uint8_t)(i * 11);
    nv_le32(g + sizeof g - 4, nv_crc32(0, g, sizeof g - 4));   /* a gait image ends in its CRC */
    nv_le32(h + sizeof h - 4, nv_crc32(0, h, sizeof h - 4));
    request(NV_LINK_INFO, seq, NULL, 0);
    NV_CHECK_EQ_INT(upload_image(g, sizeof g), 0);
    NV_CHECK_EQ_INT(upload_image(h, sizeof h), 1);
    request(NV_LINK_INFO, ++seq, NULL, 0);
    nv_link_info_t info;
    NV_CHECK(nv_link_info_unpack(last.payload, last.n, &info));
    NV_CHECK_EQ_INT(info.slot[0].crc, nv_crc32(0, g, sizeof g - 4));
    NV_CHECK_EQ_INT(info.slot[1].crc, nv_crc32(0, h, sizeof h - 4));
    NV_CHECK(info.slot[0].crc != info.slot[1].crc);
    /* committed, never activated: stored, and no boot slot */
    NV_CHECK_EQ_INT(info.slot[0].state, NV_LINK_SLOT_STORED);
    NV_CHECK_EQ_INT(info.slot[1].state, NV_LINK_SLOT_STORED);
    NV_CHECK_EQ_INT(info.boot_slot, NV_SLOTS_NONE);
    NV_CHECK(info.slot[0].crc != 0x2144DF1Cu);
    NV_CHECK_EQ_INT(nv_crc32(0, g, sizeof g), 0x2144DF1Cu);   /* what it used to report */
}

/* The retry rule. Bug: a request that reused the last accepted sequence number was taken for
 * a retry whatever its command: INFO seq 0, STATUS seq 1, then ESTOP seq 1 was answered with
 * the STATUS reply (0x8C) and the robot kept running. Two host programs on one port make this
 * reachable. Now a retry is the same number with the same command and payload; ESTOP and
 * STOP are acted on and answered whatever their number. */
static void test_estop_with_a_reused_sequence_number_stops(void)
{
    setup();
    request(NV_LINK_INFO, 0, NULL, 0);
    request(NV_LINK_START, 1, NULL, 0);
    request(NV_LINK_STATUS, 2, NULL, 0);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_STATUS | NV_LINK_REPLY);
    NV_CHECK(robot.running);
    uint32_t t0 = robot.ticks;
    request(NV_LINK_ESTOP, 2, NULL, 0);                 /* another program, the same number */
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_ESTOP | NV_LINK_REPLY);
    NV_CHECK_EQ_INT(last.seq, 2);
    NV_CHECK_EQ_INT(robot.estops, 1);
    NV_CHECK(!robot.running);
    uint32_t t1 = robot.ticks;
    request(NV_LINK_STATUS, 3, NULL, 0);
    NV_CHECK_EQ_INT(robot.ticks, t1);                   /* the ticks stopped advancing */
    NV_CHECK(t1 >= t0);
    /* the exact sequence: INFO 0, STATUS 1, ESTOP 1 */
    setup();
    request(NV_LINK_START, 0, NULL, 0);
    request(NV_LINK_INFO, 0, NULL, 0);
    request(NV_LINK_STATUS, 1, NULL, 0);
    request(NV_LINK_ESTOP, 1, NULL, 0);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_ESTOP | NV_LINK_REPLY);
    NV_CHECK(!robot.running);
    NV_CHECK_EQ_INT(robot.estops, 1);
    /* a real retry of STATUS still gets its reply again, the session was left as it was */
    request(NV_LINK_STATUS, 1, NULL, 0);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_STATUS | NV_LINK_REPLY);
    NV_CHECK_EQ_INT(srv.count.repeats, 1);
    /* STOP too, with no session at all (the board rebooted) and with a skipped number */
    setup();
    request(NV_LINK_START, 0, NULL, 0);
    nv_link_session_init(&srv.session);
    request(NV_LINK_STOP, 77, NULL, 0);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_STOP | NV_LINK_REPLY);
    NV_CHECK(!robot.running);
    NV_CHECK_EQ_INT(robot.stops, 1);
    /* any other command with a reused number is refused, saying so, and not acted on */
    setup();
    request(NV_LINK_INFO, 0, NULL, 0);
    request(NV_LINK_STATUS, 1, NULL, 0);
    request(NV_LINK_START, 1, NULL, 0);
    NV_CHECK(is_error(NV_LINK_E_SEQUENCE));
    NV_CHECK(strstr((const char *)last.payload + 2, "reused") != NULL);
    NV_CHECK(strstr((const char *)last.payload + 2, "expected 2") != NULL);
    NV_CHECK_EQ_INT(robot.starts, 0);
    /* the same command with another payload is another request too */
    uint8_t p[12] = {0};
    nv_le32(p, 10);
    request(NV_LINK_UPLOAD_BEGIN, 2, p, 8);
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_UPLOAD_BEGIN | NV_LINK_REPLY);
    nv_le32(p, 0);
    memcpy(p + 4, "NVGI", 4);
    request(NV_LINK_UPLOAD_CHUNK, 3, p, 8);
    NV_CHECK_EQ_INT(nv_rd32(last.payload), 4);
    nv_le32(p, 4);
    request(NV_LINK_UPLOAD_CHUNK, 3, p, 8);             /* next chunk, old number */
    NV_CHECK(is_error(NV_LINK_E_SEQUENCE));
    NV_CHECK_EQ_INT(slots.w_done, 4);                   /* not written */
    nv_le32(p, 0);
    request(NV_LINK_UPLOAD_CHUNK, 3, p, 8);             /* the real retry */
    NV_CHECK_EQ_INT(last.cmd, NV_LINK_UPLOAD_CHUNK | NV_LINK_REPLY);
    NV_CHECK_EQ_INT(slots.w_done, 4);
}

int main(void)
{
    test_estop_with_a_reused_sequence_number_stops();
    test_upload();
    test_refused_activate_leaves_the_boot_slot();
    test_activate_checks_the_gait_before_the_slot_becomes_the_boot_slot();
    test_slot_store_errors_carry_their_text();
    test_info_slot_crc_is_the_image_crc();
    test_bad_frames_while_running();
    return nv_test_summary("test_link_server");
}
