/* nv_link_server.c - see nv_link_server.h and docs/host_link.md. */
#include "nv_link_server.h"

#include <string.h>

#include "nv_crc.h"

void nv_link_server_init(nv_link_server_t *s, nv_slots_t *slots, const nv_link_app_t *app)
{
    memset(s, 0, sizeof *s);
    nv_link_rx_init(&s->rx);
    nv_link_session_init(&s->session);
    s->slots = slots;
    if (app) s->app = *app;
}

/* An error reply into s->out (not remembered for repeats: a retry must be acted on). */
static size_t send_error(nv_link_server_t *s, uint16_t seq, uint8_t cmd, nv_link_err_t code,
                         const char *text, const uint8_t **reply)
{
    s->count.errors_sent++;
    *reply = s->out;
    return nv_link_encode_error(s->out, sizeof s->out, seq, cmd, code, text);
}

static nv_link_err_t slots_err(nv_slots_err_t e)
{
    switch (e) {
    case NV_SLOTS_OK: return NV_LINK_OK;
    case NV_SLOTS_ERR_TOO_BIG: return NV_LINK_E_PAYLOAD;
    case NV_SLOTS_ERR_OFFSET: return NV_LINK_E_OFFSET;
    case NV_SLOTS_ERR_VERIFY: return NV_LINK_E_IMAGE;
    case NV_SLOTS_ERR_STATE:
    case NV_SLOTS_ERR_IN_USE:
    case NV_SLOTS_ERR_NO_SLOT: return NV_LINK_E_STATE;
    case NV_SLOTS_ERR_IO:
    case NV_SLOTS_ERR_GEOMETRY: return NV_LINK_E_STORAGE;
    }
    return NV_LINK_E_STORAGE;
}

/* A slot store refusal: its link code, and nv_slots_strerror's text unless the caller has a
 * more precise one. */
static nv_link_err_t slots_fail(nv_slots_err_t e, const char **text)
{
    if (*text == NULL) *text = nv_slots_strerror(e);
    return slots_err(e);
}

/* The gait image's own CRC-32: its last 4 bytes (docs/gait_image.md). The slot header's CRC
 * covers the whole image, CRC included, so it is the CRC-32 residue 0x2144DF1C for every
 * valid gait and cannot tell two gaits apart; this one can (docs/host_link.md "INFO reply").
 * 0 for an empty slot, an image shorter than 4 bytes, or a failed read. */
static uint32_t slot_image_crc(const nv_slots_t *sl, uint8_t k)
{
    uint8_t b[4];
    uint32_t len = sl->hdr[k].len;
    if (!sl->hdr[k].valid || len < 4u) return 0;
    if (nv_slots_read(sl, k, len - 4u, b, 4) != NV_SLOTS_OK) return 0;
    return nv_rd32(b);
}

/* Act on one accepted request; the reply payload goes to p, its length to *n. */
static nv_link_err_t act(nv_link_server_t *s, const nv_link_frame_t *f, uint8_t *p, uint16_t *n,
                         const char **text)
{
    nv_slots_t *sl = s->slots;
    const nv_link_app_t *app = &s->app;
    *n = 0;
    switch (f->cmd) {
    case NV_LINK_INFO: {
        if (f->n != 0) return NV_LINK_E_PAYLOAD;
        nv_link_info_t info;
        memset(&info, 0, sizeof info);
        info.active_slot = NV_SLOTS_NONE;
        if (app->info) app->info(app->ctx, &info);
        info.boot_slot = sl ? nv_slots_boot(sl) : NV_SLOTS_NONE;
        for (size_t k = 0; sl && k < NV_SLOTS_N; k++) {
            info.slot[k].valid = sl->hdr[k].valid;
            info.slot[k].state = !sl->hdr[k].valid     ? NV_LINK_SLOT_EMPTY
                                 : sl->hdr[k].bootable ? NV_LINK_SLOT_BOOTABLE
                                                       : NV_LINK_SLOT_STORED;
            info.slot[k].seq = sl->hdr[k].seq;
            info.slot[k].len = sl->hdr[k].len;
            info.slot[k].crc = slot_image_crc(sl, (uint8_t)k);
        }
        *n = (uint16_t)nv_link_info_pack(p, NV_LINK_MAX_PAYLOAD, &info);
        return NV_LINK_OK;
    }
    case NV_LINK_UPLOAD_BEGIN: {
        if (f->n != 8) return NV_LINK_E_PAYLOAD;
        if (sl == NULL) return NV_LINK_E_STORAGE;
        if (app->busy && app->busy(app->ctx, NV_LINK_UPLOAD_BEGIN)) return NV_LINK_E_BUSY;
        uint32_t len = nv_rd32(f->payload), crc = nv_rd32(f->payload + 4);
        if (len == 0) {
            *text = "empty image: nothing to upload";
            return NV_LINK_E_PAYLOAD;
        }
        if (len > nv_slots_capacity(sl)) {
            *text = "image larger than a storage slot of this board";
            return NV_LINK_E_PAYLOAD;
        }
        uint8_t slot;
        uint8_t running = app->running_slot ? app->running_slot(app->ctx) : NV_SLOTS_NONE;
        nv_slots_err_t se = nv_slots_begin(sl, len, crc, running, &slot);
        if (se != NV_SLOTS_OK) return slots_fail(se, text);
        nv_le16(p, NV_LINK_MAX_CHUNK);
        p[2] = slot;
        *n = 3;
        return NV_LINK_OK;
    }
    case NV_LINK_UPLOAD_CHUNK: {
        if (f->n < 4) return NV_LINK_E_PAYLOAD;
        if (sl == NULL || sl->writing == NV_SLOTS_NONE) {
            *text = "no upload in progress: send UPLOAD_BEGIN first";
            return NV_LINK_E_STATE;
        }
        uint32_t off = nv_rd32(f->payload);
        if (off != sl->w_done) {
            *text = "chunk offset is not the next byte: resend from the offset of the last ack";
            return NV_LINK_E_OFFSET;
        }
        nv_slots_err_t se = nv_slots_write(sl, off, f->payload + 4, (size_t)f->n - 4u);
        if (se == NV_SLOTS_ERR_TOO_BIG) *text = "chunk runs past the size given in UPLOAD_BEGIN";
        if (se != NV_SLOTS_OK) return slots_fail(se, text);
        nv_le32(p, sl->w_done);
        *n = 4;
        return NV_LINK_OK;
    }
    case NV_LINK_UPLOAD_COMMIT: {
        if (f->n != 0) return NV_LINK_E_PAYLOAD;
        if (sl == NULL || sl->writing == NV_SLOTS_NONE) {
            *text = "no upload in progress: send UPLOAD_BEGIN first";
            return NV_LINK_E_STATE;
        }
        if (sl->w_done != sl->w_len) {
            *text = "upload incomplete: send the missing chunks first";
            return NV_LINK_E_OFFSET;
        }
        if (app->verify) {
            nv_link_err_t e = app->verify(app->ctx, sl, sl->w_len, text);
            if (e != NV_LINK_OK) {
                nv_slots_abort(sl);
                return e;
            }
        }
        uint8_t slot;
        uint32_t seq;
        nv_slots_err_t se = nv_slots_commit(sl, &slot, &seq);
        if (se == NV_SLOTS_ERR_VERIFY) *text = "image read back from storage differs from its CRC-32";
        if (se != NV_SLOTS_OK) return slots_fail(se, text);
        p[0] = slot;
        nv_le32(p + 1, seq);
        *n = 5;
        return NV_LINK_OK;
    }
    case NV_LINK_ACTIVATE: {
        if (f->n != 1) return NV_LINK_E_PAYLOAD;
        if (sl == NULL) return NV_LINK_E_STORAGE;
        uint8_t slot = f->payload[0];
        if (slot >= NV_SLOTS_N || !sl->hdr[slot].valid) {
            *text = "no valid gait in that slot";
            return NV_LINK_E_STATE;
        }
        /* Verify first, then take: busy() and the app's check of the gait both come before
         * nv_slots_activate, so a refused ACTIVATE never changes the boot slot (a refused slot
         * left as the boot slot would make boot fall back to the other one, and the next
         * upload, aimed at the slot that is not the newest, overwrite the gait that runs:
         * docs/storage.md "Activating"). */
        if (app->busy && app->busy(app->ctx, NV_LINK_ACTIVATE)) {
            *text = "robot is running: STOP it before ACTIVATE";
            return NV_LINK_E_BUSY;
        }
        if (app->activate_check) {
            nv_link_err_t e = app->activate_check(app->ctx, slot, text);
            if (e != NV_LINK_OK) return e;
        }
        nv_slots_err_t se = nv_slots_activate(sl, slot);
        if (se == NV_SLOTS_ERR_STATE)
            *text = "an upload is in progress: finish it (UPLOAD_COMMIT) before ACTIVATE of "
                    "another slot";
        if (se != NV_SLOTS_OK) return slots_fail(se, text);
        if (app->activate_take) app->activate_take(app->ctx, slot);
        p[0] = slot;
        *n = 1;
        return NV_LINK_OK;
    }
    case NV_LINK_START:
    case NV_LINK_STOP:
    case NV_LINK_ESTOP:
    case NV_LINK_TELEMETRY:
    case NV_LINK_SERVO_MAP_GET:
    case NV_LINK_SERVO_MAP_SET:
    case NV_LINK_STATUS:
        if (app->command == NULL) return NV_LINK_E_COMMAND;
        return app->command(app->ctx, f->cmd, f->payload, f->n, p, NV_LINK_MAX_PAYLOAD, n, text);
    default:
        return NV_LINK_E_COMMAND;
    }
}

/* Act on f and encode its reply (or error reply) into out, which is s->last (kept for
 * retries) or s->out. */
static size_t answer(nv_link_server_t *s, const nv_link_frame_t *f, uint8_t *out,
                     const uint8_t **reply)
{
    uint8_t p[NV_LINK_MAX_PAYLOAD];
    uint16_t n = 0;
    const char *text = NULL;
    nv_link_err_t e = act(s, f, p, &n, &text);
    size_t m;
    if (e == NV_LINK_OK) {
        m = nv_link_encode(out, NV_LINK_MAX_WIRE, NV_LINK_VERSION, (uint8_t)(f->cmd | NV_LINK_REPLY),
                           f->seq, p, n);
    } else {
        s->count.errors_sent++;
        m = nv_link_encode_error(out, NV_LINK_MAX_WIRE, f->seq, f->cmd, e, text);
    }
    *reply = out;
    return m;
}

size_t nv_link_server_feed(nv_link_server_t *s, uint8_t byte, const uint8_t **reply)
{
    nv_link_rx_result_t r = nv_link_rx_feed(&s->rx, byte);
    if (r == NV_LINK_RX_MORE) return 0;
    if (r == NV_LINK_RX_REFUSED) {
        s->count.refused++;
        bool known = nv_link_rx_header_known(&s->rx);
        nv_link_err_t code = nv_link_rx_last_error(&s->rx);
        char text[96];
        const char *t = NULL;
        if (code == NV_LINK_E_VERSION) {
            nv_link_version_text(text, sizeof text, s->rx.frame.version);
            t = text;
        }
        return send_error(s, known ? s->rx.frame.seq : 0, known ? s->rx.frame.cmd : 0, code, t, reply);
    }
    const nv_link_frame_t *f = &s->rx.frame;
    /* a reply or a stream frame echoed back to us is not a request */
    if (f->cmd & NV_LINK_REPLY || f->cmd == NV_LINK_TELEMETRY_DATA)
        return send_error(s, f->seq, f->cmd, NV_LINK_E_COMMAND, "that is a reply code, not a request", reply);
    const uint32_t crc = nv_link_request_crc(f->cmd, f->payload, f->n);
    const nv_link_seq_t sq = nv_link_session_classify(&s->session, f->seq, crc);
    /* ESTOP and STOP are acted on and answered whatever their number: a stop must never be
     * lost to a sequence error, nor taken for the retry of another request. Outside the
     * session's order they leave the session (and the reply kept for retries) as it was. */
    if ((f->cmd == NV_LINK_ESTOP || f->cmd == NV_LINK_STOP) && sq != NV_LINK_SEQ_NEW) {
        s->count.requests++;
        s->count.stops_out_of_order++;
        return answer(s, f, s->out, reply);
    }
    switch (sq) {
    case NV_LINK_SEQ_REPEAT:
        s->count.repeats++;
        *reply = s->last;
        return s->last_n;
    case NV_LINK_SEQ_REUSED:
    case NV_LINK_SEQ_BAD: {
        char text[160];
        size_t k = 0;
        const char *a = sq == NV_LINK_SEQ_REUSED ? "sequence number reused by another request "
                        "(same number, other command or payload): expected "
                        : s->session.open ? "sequence out of order: expected "
                                          : "no session: send sequence 0 first";
        while (*a && k + 1 < sizeof text) text[k++] = *a++;
        if (s->session.open) {
            unsigned v = nv_link_session_expected(&s->session);
            char d[6];
            size_t m = 0;
            do {
                d[m++] = (char)('0' + v % 10u);
                v /= 10u;
            } while (v);
            while (m && k + 1 < sizeof text) text[k++] = d[--m];
            a = " (or 0 to start again)";
            while (*a && k + 1 < sizeof text) text[k++] = *a++;
        }
        text[k] = '\0';
        return send_error(s, f->seq, f->cmd, NV_LINK_E_SEQUENCE, text, reply);
    }
    case NV_LINK_SEQ_NEW: break;
    }
    (void)nv_link_session_check(&s->session, f->seq, crc);
    s->count.requests++;
    /* an accepted request's answer, error or not, is what a retry of it gets again */
    size_t m = answer(s, f, s->last, reply);
    s->last_n = (uint16_t)m;
    return m;
}

size_t nv_link_server_telemetry(nv_link_server_t *s, const uint8_t *payload, size_t n,
                                const uint8_t **frame)
{
    size_t m = nv_link_encode(s->out, sizeof s->out, NV_LINK_VERSION, NV_LINK_TELEMETRY_DATA,
                              s->telemetry_seq, payload, n);
    if (m) s->telemetry_seq++;
    *frame = s->out;
    return m;
}
