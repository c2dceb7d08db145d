/* nv_link.c - see nv_link.h and docs/host_link.md. */
#include "nv_link.h"

#include <string.h>

#include "nv_crc.h"

const char *nv_link_strerror(nv_link_err_t err)
{
    switch (err) {
    case NV_LINK_OK: return "ok";
    case NV_LINK_E_TRUNCATED: return "frame truncated: fewer bytes than its header, length and CRC need";
    case NV_LINK_E_OVERSIZE: return "frame too large for this firmware (payload above 256 bytes)";
    case NV_LINK_E_CRC: return "frame CRC-32 mismatch: bytes were lost or changed on the line";
    case NV_LINK_E_MAGIC: return "not a Nervo link frame (magic 'NL' missing): wrong port or program?";
    case NV_LINK_E_VERSION: return "link protocol version mismatch";
    case NV_LINK_E_LENGTH: return "frame longer than its length field says";
    case NV_LINK_E_SEQUENCE: return "sequence number out of order: start again with 0";
    case NV_LINK_E_COMMAND: return "unknown command";
    case NV_LINK_E_PAYLOAD: return "payload has the wrong size or a bad value";
    case NV_LINK_E_STATE: return "command not valid now";
    case NV_LINK_E_OFFSET: return "upload chunk at the wrong offset";
    case NV_LINK_E_IMAGE: return "uploaded image failed verification";
    case NV_LINK_E_STORAGE: return "storage failed";
    case NV_LINK_E_BUSY: return "robot is running: stop it first";
    }
    return "unknown error";
}

/* ---- COBS (Cheshire & Baker 1999): blocks of up to 254 non-zero bytes, each led by a code
 * byte = block length + 1; a code below 0xFF means a zero followed the block. ---- */

size_t nv_cobs_encode(uint8_t *out, size_t cap, const uint8_t *in, size_t n)
{
    if (cap == 0) return 0;
    size_t code_at = 0, k = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            if (k >= cap) return 0;
            code_at = k++;
            code = 1;
            continue;
        }
        if (k >= cap) return 0;
        out[k++] = in[i];
        if (++code == 0xFF) {
            out[code_at] = code;
            /* a full block: a new code byte follows only if more data does */
            if (i + 1 < n) {
                if (k >= cap) return 0;
                code_at = k++;
                code = 1;
            } else {
                return k;
            }
        }
    }
    out[code_at] = code;
    return k;
}

size_t nv_link_encode(uint8_t *out, size_t cap, uint8_t version, uint8_t cmd, uint16_t seq,
                      const uint8_t *payload, size_t n)
{
    if (n > NV_LINK_MAX_PAYLOAD || (payload == NULL && n > 0) || out == NULL) return 0;
    uint8_t frame[NV_LINK_MAX_FRAME];
    frame[0] = NV_LINK_MAGIC0;
    frame[1] = NV_LINK_MAGIC1;
    frame[2] = version;
    frame[3] = cmd;
    nv_le16(frame + 4, seq);
    nv_le16(frame + 6, (uint16_t)n);
    if (n) memcpy(frame + NV_LINK_HEADER_BYTES, payload, n);
    size_t m = NV_LINK_HEADER_BYTES + n;
    nv_le32(frame + m, nv_crc32(0, frame, m));
    m += NV_LINK_CRC_BYTES;
    size_t k = nv_cobs_encode(out, cap, frame, m);
    if (k == 0 || k >= cap) return 0;
    out[k++] = 0x00;
    return k;
}

size_t nv_link_encode_error(uint8_t *out, size_t cap, uint16_t seq, uint8_t req_cmd,
                            nv_link_err_t code, const char *text)
{
    uint8_t p[NV_LINK_MAX_PAYLOAD];
    p[0] = (uint8_t)code;
    p[1] = req_cmd;
    size_t n = 2;
    if (text == NULL) text = nv_link_strerror(code);
    while (*text && n < sizeof p) p[n++] = (uint8_t)*text++;
    return nv_link_encode(out, cap, NV_LINK_VERSION, NV_LINK_ERROR, seq, p, n);
}

static size_t put_text(char *out, size_t cap, size_t k, const char *s)
{
    while (*s && k + 1 < cap) out[k++] = *s++;
    return k;
}

static size_t put_uint(char *out, size_t cap, size_t k, unsigned v)
{
    char d[10];
    size_t m = 0;
    do {
        d[m++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v && m < sizeof d);
    while (m && k + 1 < cap) out[k++] = d[--m];
    return k;
}

size_t nv_link_version_text(char *out, size_t cap, uint8_t host_version)
{
    if (cap == 0) return 0;
    size_t k = 0;
    k = put_text(out, cap, k, "host speaks link protocol ");
    k = put_uint(out, cap, k, host_version);
    k = put_text(out, cap, k, ", this firmware speaks ");
    k = put_uint(out, cap, k, NV_LINK_VERSION);
    k = put_text(out, cap, k, host_version > NV_LINK_VERSION ? ": update the firmware"
                                                             : ": update nervo on the host");
    out[k] = '\0';
    return k;
}

/* ---- decoder ---- */

void nv_link_rx_init(nv_link_rx_t *rx)
{
    memset(rx, 0, sizeof *rx);
}

static void rx_restart(nv_link_rx_t *rx)
{
    rx->n = 0;
    rx->code = 0;
    rx->left = 0;
    rx->overflow = false;
}

static void rx_emit(nv_link_rx_t *rx, uint8_t b)
{
    if (rx->n < NV_LINK_MAX_FRAME)
        rx->buf[rx->n++] = b;
    else
        rx->overflow = true;
}

static nv_link_rx_result_t refuse(nv_link_rx_t *rx, nv_link_err_t e)
{
    rx->err = (uint8_t)e;
    rx->count.refused++;
    /* what the sender put in bytes 0..5 is meaningful in every version once the magic is
     * right, so the error reply can carry its sequence number */
    rx->header_known = rx->n >= 6u && rx->buf[0] == NV_LINK_MAGIC0 && rx->buf[1] == NV_LINK_MAGIC1;
    if (rx->header_known) {
        rx->frame.version = rx->buf[2];
        rx->frame.cmd = rx->buf[3];
        rx->frame.seq = nv_rd16(rx->buf + 4);
    }
    rx->frame.n = 0;
    rx->frame.payload = rx->buf;
    rx_restart(rx);
    return NV_LINK_RX_REFUSED;
}

static nv_link_rx_result_t rx_check(nv_link_rx_t *rx)
{
    const uint8_t *b = rx->buf;
    size_t n = rx->n;
    /* magic and version first: a future version may change everything after byte 5 */
    if (n >= 2u && (b[0] != NV_LINK_MAGIC0 || b[1] != NV_LINK_MAGIC1)) return refuse(rx, NV_LINK_E_MAGIC);
    if (n < NV_LINK_HEADER_BYTES + NV_LINK_CRC_BYTES) return refuse(rx, NV_LINK_E_TRUNCATED);
    if (b[2] != NV_LINK_VERSION) return refuse(rx, NV_LINK_E_VERSION);
    size_t len = nv_rd16(b + 6);
    if (len > NV_LINK_MAX_PAYLOAD) return refuse(rx, NV_LINK_E_OVERSIZE);
    size_t want = NV_LINK_HEADER_BYTES + len + NV_LINK_CRC_BYTES;
    if (n < want) return refuse(rx, NV_LINK_E_TRUNCATED);
    if (n > want) return refuse(rx, NV_LINK_E_LENGTH);
    if (nv_crc32(0, b, want - 4u) != nv_rd32(b + want - 4u)) return refuse(rx, NV_LINK_E_CRC);
    rx->frame.version = b[2];
    rx->frame.cmd = b[3];
    rx->frame.seq = nv_rd16(b + 4);
    rx->frame.n = (uint16_t)len;
    rx->frame.payload = b + NV_LINK_HEADER_BYTES;
    rx->count.frames++;
    rx->err = NV_LINK_OK;
    /* the frame stays in buf until the next byte starts another */
    rx->n = 0;
    rx->code = 0;
    rx->left = 0;
    return NV_LINK_RX_FRAME;
}

nv_link_rx_result_t nv_link_rx_feed(nv_link_rx_t *rx, uint8_t byte)
{
    if (byte == 0x00) {
        if (rx->overflow) return refuse(rx, NV_LINK_E_OVERSIZE);
        if (rx->n == 0 && rx->code == 0) return NV_LINK_RX_MORE;   /* idle delimiter */
        if (rx->left != 0) return refuse(rx, NV_LINK_E_TRUNCATED);  /* cut inside a block */
        return rx_check(rx);
    }
    if (rx->left == 0) {
        if (rx->code != 0 && rx->code != 0xFF) rx_emit(rx, 0x00);
        rx->code = byte;
        rx->left = (uint8_t)(byte - 1u);
    } else {
        rx_emit(rx, byte);
        rx->left--;
    }
    return NV_LINK_RX_MORE;
}

nv_link_err_t nv_link_rx_last_error(const nv_link_rx_t *rx)
{
    return (nv_link_err_t)rx->err;
}

bool nv_link_rx_header_known(const nv_link_rx_t *rx)
{
    return rx->header_known;
}

/* ---- sequence numbers ---- */

static uint16_t seq_next(uint16_t s) { return s == 0xFFFFu ? 1u : (uint16_t)(s + 1u); }

uint32_t nv_link_request_crc(uint8_t cmd, const uint8_t *payload, size_t n)
{
    return nv_crc32(nv_crc32(0, &cmd, 1), payload, n);
}

void nv_link_session_init(nv_link_session_t *s)
{
    s->open = false;
    s->last_seq = 0;
    s->last_crc = 0;
}

nv_link_seq_t nv_link_session_classify(const nv_link_session_t *s, uint16_t seq, uint32_t crc)
{
    if (seq == 0) return NV_LINK_SEQ_NEW;
    if (!s->open) return NV_LINK_SEQ_BAD;
    if (seq == s->last_seq) return crc == s->last_crc ? NV_LINK_SEQ_REPEAT : NV_LINK_SEQ_REUSED;
    if (seq == seq_next(s->last_seq)) return NV_LINK_SEQ_NEW;
    return NV_LINK_SEQ_BAD;
}

nv_link_seq_t nv_link_session_check(nv_link_session_t *s, uint16_t seq, uint32_t crc)
{
    nv_link_seq_t r = nv_link_session_classify(s, seq, crc);
    if (r == NV_LINK_SEQ_NEW) {
        s->open = true;
        s->last_seq = seq;
        s->last_crc = crc;
    }
    return r;
}

uint16_t nv_link_session_expected(const nv_link_session_t *s)
{
    return s->open ? seq_next(s->last_seq) : 0u;
}

/* ---- payloads ---- */

#define INFO_FIXED 49u

size_t nv_link_info_pack(uint8_t *out, size_t cap, const nv_link_info_t *info)
{
    size_t blen = 0;
    while (blen < sizeof info->board - 1u && info->board[blen] != '\0') blen++;
    if (cap < INFO_FIXED + blen) return 0;
    out[0] = NV_LINK_VERSION;
    out[1] = info->fw_major;
    out[2] = info->fw_minor;
    out[3] = info->fw_patch;
    out[4] = info->run_state;
    out[5] = info->stop_reason;
    out[6] = info->active_slot;
    nv_le32(out + 7, info->body_name_hash);
    out[11] = info->n_joints;
    out[12] = info->n_terminals;
    for (size_t s = 0; s < 2; s++) {
        uint8_t *p = out + 13 + 13 * s;
        p[0] = info->slot[s].valid ? info->slot[s].state : (uint8_t)NV_LINK_SLOT_EMPTY;
        nv_le32(p + 1, info->slot[s].seq);
        nv_le32(p + 5, info->slot[s].len);
        nv_le32(p + 9, info->slot[s].crc);
    }
    nv_le16(out + 39, NV_LINK_MAX_CHUNK);
    nv_le16(out + 41, NV_LINK_MAX_PAYLOAD);
    out[43] = info->boot_slot;
    nv_le32(out + 44, info->active_crc);
    out[48] = (uint8_t)blen;
    memcpy(out + INFO_FIXED, info->board, blen);
    return INFO_FIXED + blen;
}

bool nv_link_info_unpack(const uint8_t *p, size_t n, nv_link_info_t *info)
{
    if (n < INFO_FIXED || p[48] > 16u || n != INFO_FIXED + p[48]) return false;
    if (p[13] > NV_LINK_SLOT_BOOTABLE || p[26] > NV_LINK_SLOT_BOOTABLE) return false;
    memset(info, 0, sizeof *info);
    info->fw_major = p[1];
    info->fw_minor = p[2];
    info->fw_patch = p[3];
    info->run_state = p[4];
    info->stop_reason = p[5];
    info->active_slot = p[6];
    info->body_name_hash = nv_rd32(p + 7);
    info->n_joints = p[11];
    info->n_terminals = p[12];
    for (size_t s = 0; s < 2; s++) {
        const uint8_t *q = p + 13 + 13 * s;
        info->slot[s].state = q[0];
        info->slot[s].valid = q[0] != NV_LINK_SLOT_EMPTY;
        info->slot[s].seq = nv_rd32(q + 1);
        info->slot[s].len = nv_rd32(q + 5);
        info->slot[s].crc = nv_rd32(q + 9);
    }
    info->boot_slot = p[43];
    info->active_crc = nv_rd32(p + 44);
    memcpy(info->board, p + INFO_FIXED, p[48]);
    info->board[p[48]] = '\0';
    return true;
}
